"""The keyframe corrector's evaluation: its figures on hand-built images, and one tiny run."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.correction_evaluation import (
    ALL_FAMILIES,
    DEFAULT_CONDITION,
    DEFAULT_CONDITIONS,
    TRUTH,
    UNCORRECTED,
    CorrectionEvaluation,
    CorrectionEvaluationConfig,
    CorrectionRow,
    CorrectionTiming,
    KeyframeScore,
    fidelity,
    residual_share,
    score_keyframe,
    untouched_share,
    write_sheets,
)
from caustic_ros.evaluation.stereo_sequences import stereo_sequence

SIZE = (320, 240)


@pytest.fixture(scope="module")
def scene():
    """A textured seabed, caustic light added inside a blob mask only: (image, reference, mask)."""
    rng = np.random.default_rng(0)
    height, width = SIZE[1], SIZE[0]
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (height, width)).astype(np.float32), (0, 0), 2.0)
    texture = cv2.normalize(texture, None, 40, 160, cv2.NORM_MINMAX)
    reference = np.dstack([texture * 0.8, texture, texture * 0.9]).astype(np.uint8)
    mask = np.zeros((height, width), np.uint8)
    cv2.circle(mask, (100, 120), 30, 255, -1)
    cv2.rectangle(mask, (200, 40), (260, 70), 255, -1)
    image = reference.astype(np.float32)
    image[mask > 0] = np.clip(image[mask > 0] * 1.6 + 30, 0, 255)
    return reference, image.astype(np.uint8), mask


def test_the_uncorrected_frame_is_untouched_and_still_lit(scene) -> None:
    reference, image, mask = scene
    score = score_keyframe(image, image, reference, mask)
    assert score.untouched == 1.0 == untouched_share(image, image, mask)
    assert score.residual == 1.0 == residual_share(image, reference, mask)
    assert score.caustic_pixels == np.count_nonzero(mask)
    assert score.clean_pixels + score.caustic_pixels == mask.size
    assert (score.replaced, score.sources_tried) == (0, 0)


def test_pasting_the_reference_leaves_no_residual_and_full_fidelity(scene) -> None:
    reference, image, mask = scene
    pasted = image.copy()
    pasted[mask > 0] = reference[mask > 0]
    score = score_keyframe(pasted, image, reference, mask)
    assert score.residual == 0.0
    assert score.fidelity == pytest.approx(1.0, abs=1e-6)
    assert score.untouched == 1.0
    # Half the caustic pixels pasted: half the residual; a flat fill loses the texture.
    half = image.copy()
    rows, columns = np.nonzero(mask)
    keep = slice(0, rows.size // 2)
    half[rows[keep], columns[keep]] = reference[rows[keep], columns[keep]]
    assert residual_share(half, reference, mask) == pytest.approx(0.5, abs=1 / rows.size)
    flat = image.copy()
    flat[mask > 0] = reference[mask > 0].mean(axis=0).astype(np.uint8)
    assert fidelity(flat, reference, mask) < 0.5 < fidelity(image, reference, mask)


def test_changed_clean_pixels_count_against_untouched(scene) -> None:
    reference, image, mask = scene
    changed = image.copy()
    clean_rows, clean_columns = np.nonzero(mask == 0)
    changed[clean_rows[:100], clean_columns[:100], 1] ^= 1  # one channel, one grey level
    changed[mask > 0] = 0  # caustic pixels do not count
    assert untouched_share(changed, image, mask) == pytest.approx(1.0 - 100 / clean_rows.size)
    assert math.isnan(residual_share(image, reference, np.zeros_like(mask)))
    assert math.isnan(fidelity(image, reference, np.zeros_like(mask)))


def test_rows_pool_pixels_and_average_fidelity() -> None:
    scores = (KeyframeScore(caustic_pixels=100, residual_pixels=10, clean_pixels=900, untouched_pixels=900,
                            fidelity=0.9, sources_used=1, sources_tried=2),
              KeyframeScore(caustic_pixels=300, residual_pixels=0, clean_pixels=700, untouched_pixels=693,
                            fidelity=0.7, sources_used=2, sources_tried=2))
    row = CorrectionRow("seagrass", DEFAULT_CONDITION, scores)
    assert row.residual == pytest.approx(10 / 400)
    assert row.untouched == pytest.approx(1593 / 1600)
    assert row.fidelity == pytest.approx(0.8)
    assert row.sources == "3/4"
    assert row.targets_met(0.5) == {"residual": True, "fidelity": True, "untouched": True}
    assert not row.targets_met(0.85)["fidelity"]
    assert CorrectionTiming(size=(1280, 960), seconds=(2.5, 1.5, 1.0), replaced=0).target_s == pytest.approx(2.0)


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ConfigError):
        CorrectionEvaluationConfig(sequences=0)
    with pytest.raises(ConfigError):
        CorrectionEvaluationConfig(target_index=8, source_offsets=(5, 10))
    with pytest.raises(ConfigError):
        CorrectionEvaluationConfig(target_index=10, source_offsets=(5,), sfm_keyframes=4)


def test_a_tiny_run_scores_every_condition_and_writes_a_sheet(tmp_path) -> None:
    conditions = tuple(c for c in DEFAULT_CONDITIONS
                       if c.name in (UNCORRECTED, DEFAULT_CONDITION) or (c.masks == TRUTH and "default" in c.name))
    config = CorrectionEvaluationConfig(families=("seagrass",), size=SIZE, target_index=10, source_offsets=(5,),
                                        seabed_texels=512, conditions=conditions, reconstruction=False,
                                        timing_sizes=(SIZE,), timing_repeats=1, examples=True)
    evaluation = CorrectionEvaluation(config)
    result = evaluation.run()
    assert {row.family for row in result.rows} == {"seagrass", ALL_FAMILIES}
    assert len(result.rows) == 2 * len(conditions)
    uncorrected = result.row("seagrass", UNCORRECTED)
    assert uncorrected.untouched == 1.0 and uncorrected.residual > 0.1
    default = result.row(ALL_FAMILIES, DEFAULT_CONDITION)
    assert default.keyframes == 1 and 0.0 <= default.residual <= uncorrected.residual
    assert default.sources.endswith("/2")  # left and right 0.5 s before
    assert result.meets_targets in (True, False)
    assert result.timing is not None and result.timing.rows[0].size == SIZE
    text = "\n".join(result.lines())
    assert "residual (<= 0.05)" in text and "keyframe corrector time" in text
    report = result.report()
    assert len(report["rows"]) == len(result.rows) and report["timing"]["rows"][0]["target_s"] == 0.125
    (path,) = write_sheets(result.examples, tmp_path)
    sheet = cv2.imread(str(path))
    assert path.name == "correction_seagrass.png" and sheet.shape == (SIZE[1], 4 * SIZE[0], 3)
    # The hand-built figures on a rendered frame: its reference pasted into its true mask.
    frame = stereo_sequence("seagrass", seconds=0.0, seed=config.seed, size=SIZE, seabed_texels=512).left_frame(0)
    pasted = frame.image.copy()
    pasted[frame.mask > 0] = frame.reference[frame.mask > 0]
    score = score_keyframe(pasted, frame.image, frame.reference, frame.mask)
    assert score.residual == 0.0 and score.fidelity > 0.9 and score.untouched == 1.0
    assert dataclasses.replace(config, sequences=2).seeds() == (config.seed, config.seed + 1)
