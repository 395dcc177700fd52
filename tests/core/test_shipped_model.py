"""The model inside the package: present, documented, following the contract, and good
on scene families it was not trained on."""

from __future__ import annotations

import hashlib
import re

import numpy as np
import pytest

from caustic_ros.evaluation.families import TRAIN_FAMILIES_KEY, held_out_families
from caustic_ros.evaluation.mask_evaluation import render_eval_frames
from caustic_ros.core.metrics import ConfusionCounts
from caustic_ros.core.segmentation import OnnxSegmenter, ThresholdSegmenter, default_model_path, mask_from_probability
from caustic_ros.synth.seabed import SCENE_FAMILIES


@pytest.fixture(scope="module")
def shipped() -> OnnxSegmenter:
    return OnnxSegmenter(threads=2)


def test_the_model_card_names_the_shipped_file_by_its_sha256() -> None:
    path = default_model_path()
    card = path.with_suffix(".md").read_text()
    quoted = re.search(r"sha256[^0-9a-f]*([0-9a-f]{64})", card)
    assert quoted is not None, "the model card must give the file's sha256"
    assert quoted.group(1) == hashlib.sha256(path.read_bytes()).hexdigest()


def test_the_shipped_model_carries_its_contract_and_training_families(shipped: OnnxSegmenter) -> None:
    assert shipped.contract.architecture == "causticnet_gain" and shipped.predicts_gain
    trained = shipped.metadata[TRAIN_FAMILIES_KEY].split(",")
    assert set(trained) < set(SCENE_FAMILIES)
    assert held_out_families(shipped.metadata, SCENE_FAMILIES)  # something is left to evaluate on
    assert not shipped.takes_reference


@pytest.mark.slow
def test_on_held_out_families_the_model_beats_the_threshold_baseline(shipped: OnnxSegmenter) -> None:
    model, baseline = ConfusionCounts(), ConfusionCounts()
    for family in held_out_families(shipped.metadata, SCENE_FAMILIES) + ("mixed_bright",):
        for frame in render_eval_frames(family, 2, 320, 240, seed=424242):
            # The physical truth the light-field model learns: light at least 1.3x the calm light.
            truth = np.where(frame.gain >= 1.3, np.uint8(255), np.uint8(0))
            bright_clean = frame.bright_object_mask & (frame.gain <= 1.0)
            model.add(mask_from_probability(shipped.probability(frame.image)), truth, bright_clean)
            baseline.add(mask_from_probability(ThresholdSegmenter().probability(frame.image)), truth, bright_clean)
    # Regression guards; caustic-ros eval reports the figures.
    assert model.scores().caustic_f1 > 0.6
    assert model.scores().non_caustic_f1 > 0.9
    assert model.scores().caustic_f1 > baseline.scores().caustic_f1
    # What the network is for: bright stones, shells and targets are not caustics.
    assert model.scores().bright_false_positive < 0.1 < 0.3 < baseline.scores().bright_false_positive


@pytest.mark.slow
def test_the_shipped_model_flattens_the_caustic_light_out_of_held_out_frames(shipped: OnnxSegmenter) -> None:
    from caustic_ros.core.light_field import flattened, luminance, refined_gain, to_linear

    before = after = 0.0
    for family in held_out_families(shipped.metadata, SCENE_FAMILIES):
        for frame in render_eval_frames(family, 2, 320, 240, seed=424243):
            gain = np.exp(shipped.log_gain(frame.image))
            flat = flattened(frame.image, refined_gain(frame.image, gain))
            reference = luminance(to_linear(frame.reference))
            before += float(np.abs(luminance(to_linear(frame.image)) - reference).mean())
            after += float(np.abs(luminance(to_linear(flat)) - reference).mean())
    assert after < 0.7 * before
