"""The evaluation-only weak seabed: low contrast, one strong object in view, never in the training world."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.synth.dataset import write_image_dataset
from caustic_ros.synth.render import render_frame
from caustic_ros.synth.scene import evaluation_scene_config, sample_scene_config
from caustic_ros.synth.seabed import EVALUATION_FAMILIES, KNOWN_FAMILIES, SCENE_FAMILIES, SeabedSpec, build_seabed
from caustic_ros.evaluation.stereo_sequences import stereo_sequence

SIZE = (320, 240)


def _local_contrast(grey: np.ndarray, where: np.ndarray) -> float:
    """Standard deviation of the detail finer than about 10 px, relative to the mean level."""
    detail = grey - cv2.GaussianBlur(grey, (0, 0), 5.0)
    return float(detail[where].std() / grey.mean())


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2, 5])
def test_the_weak_seabed_is_low_contrast_with_one_strong_object_in_view(seed: int) -> None:
    sequence = stereo_sequence("weak_seabed", seconds=1.0, seed=seed, size=SIZE, jpeg_quality=None,
                               seabed_texels=512)
    for index in (0, len(sequence) - 1):
        frame = sequence.left_frame(index)
        grey = cv2.cvtColor(frame.reference, cv2.COLOR_BGR2GRAY).astype(np.float32)
        objects, _ = cv2.connectedComponents(frame.bright_object_mask.astype(np.uint8))
        assert objects - 1 == 1, "exactly one object in view, all along the lane"
        near_object = cv2.dilate(frame.bright_object_mask.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        assert near_object.mean() < 0.15
        seabed_contrast = _local_contrast(grey, ~near_object)
        assert seabed_contrast < 0.04
        # The object's corners outshine every corner of the seabed: a threshold relative to
        # the strongest corner of the image keeps the object's alone.
        response = cv2.cornerMinEigenVal(grey, 3)
        assert response[near_object].max() > 5.0 * response[~near_object].max()
    # Caustics still cross it.
    assert frame.mask.mean() > 0.02


def test_the_weak_seabeds_texture_is_fainter_than_sand_and_its_object_lies_at_the_centre() -> None:
    weak = build_seabed(SeabedSpec("weak_seabed", seed=3, texels=256))
    sand = build_seabed(SeabedSpec("sand_ripples", seed=3, texels=256))
    def spread(albedo: np.ndarray) -> float:
        return float(albedo[..., 1].std() / albedo[..., 1].mean())
    outside = weak.bright_object == 0
    assert spread(weak.albedo[outside][None]) < 0.5 * spread(sand.albedo)
    assert np.count_nonzero(weak.bright_object) > 0
    rows, columns = np.nonzero(weak.bright_object)
    centre = 256 / 2
    assert abs(rows.mean() - centre) < 40 and abs(columns.mean() - centre) < 40  # at the tile's centre


def test_the_training_world_never_draws_an_evaluation_family(tmp_path: Path) -> None:
    assert not set(EVALUATION_FAMILIES) & set(SCENE_FAMILIES)
    # The training families keep their places, and so their seabeds' random streams.
    assert KNOWN_FAMILIES[:len(SCENE_FAMILIES)] == SCENE_FAMILIES
    with pytest.raises(ConfigError, match="unknown scene family 'weak_seabed'"):
        sample_scene_config("weak_seabed", np.random.default_rng(0))
    with pytest.raises(ConfigError, match="unknown or no scene families"):
        write_image_dataset(tmp_path / "data", families=("weak_seabed",), count=1, size=(32, 24))
    # Evaluation draws a training family's scene exactly as training does.
    assert evaluation_scene_config("pebbles", np.random.default_rng(4)) == sample_scene_config(
        "pebbles", np.random.default_rng(4))


def test_a_weak_seabed_frame_has_full_truth() -> None:
    config = evaluation_scene_config("weak_seabed", np.random.default_rng(2), depth_range_m=(1.0, 2.0),
                                     seabed_texels=256, camera_tilt_deg=0.0)
    frame = render_frame(config, time_s=1.0, camera=stereo_sequence(
        "weak_seabed", seconds=0.0, seed=0, size=(64, 48), seabed_texels=256).rig.left)
    assert frame.family == "weak_seabed"
    assert frame.mask.shape == frame.depth.shape == (48, 64)
    assert np.all(np.isfinite(frame.depth)) and frame.depth.min() > 0.3
