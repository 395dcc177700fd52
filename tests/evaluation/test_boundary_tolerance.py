"""The boundary-tolerant F1s of ``core.metrics``: a mask one pixel off is forgiven, two pixels off is not."""

from __future__ import annotations

import numpy as np
import pytest

from caustic_ros.core.metrics import ConfusionCounts, near


def _blob() -> np.ndarray:
    truth = np.zeros((20, 24), bool)
    truth[6:12, 5:15] = True
    return truth


def _shifted(mask: np.ndarray, dy: int, dx: int) -> np.ndarray:
    # The blob lies away from the border, so rolling never wraps caustic pixels around.
    return np.roll(mask, (dy, dx), axis=(0, 1))


def test_a_mask_one_pixel_off_scores_tolerant_f1_one_but_exact_f1_below_one() -> None:
    truth = _blob()
    counts = ConfusionCounts()
    counts.add(_shifted(truth, 1, 1), truth)
    scores = counts.scores()
    assert scores.caustic_f1_tolerant == 1.0 and scores.non_caustic_f1_tolerant == 1.0
    assert scores.caustic_f1 < 0.85 and scores.non_caustic_f1 < 1.0


def test_a_mask_two_pixels_off_is_not_forgiven() -> None:
    truth = _blob()
    counts = ConfusionCounts()
    counts.add(_shifted(truth, 0, 2), truth)
    scores = counts.scores()
    # The 6x10 blob moved right by 2: 6x1 columns on each side lie 2 px away, 54 of 60 within 1 px.
    assert scores.caustic_f1_tolerant == pytest.approx(54 / 60)
    assert scores.caustic_f1 == pytest.approx(2 * 48 / (2 * 48 + 12 + 12))


def test_at_zero_pixels_the_tolerant_f1_is_the_exact_one() -> None:
    rng = np.random.default_rng(3)
    truth, predicted = rng.random((30, 40)) > 0.7, rng.random((30, 40)) > 0.6
    counts = ConfusionCounts()
    counts.add(predicted, truth, tolerance_px=0)
    scores = counts.scores()
    assert scores.caustic_f1_tolerant == pytest.approx(scores.caustic_f1)
    assert scores.non_caustic_f1_tolerant == pytest.approx(scores.non_caustic_f1)


def test_a_missed_thin_line_is_still_missed_and_spurious_dots_still_count() -> None:
    truth = np.zeros((16, 16), bool)
    truth[8, 2:14] = True  # a line 12 px long, 1 px wide
    predicted = np.zeros_like(truth)
    predicted[2, 2], predicted[8, 5] = True, True  # one dot far from it, one on it
    counts = ConfusionCounts()
    counts.add(predicted, truth)
    scores = counts.scores()
    # Precision 1/2 (one dot is near the line), recall 3/12 (the line's pixels next to the dot on it).
    assert scores.caustic_f1_tolerant == pytest.approx(2 * 0.5 * 0.25 / 0.75)


def test_near_stops_at_the_frame_border_and_refuses_a_negative_tolerance() -> None:
    mask = np.zeros((5, 5), bool)
    mask[0, 0] = True
    assert near(mask).sum() == 4 and near(mask, 0).sum() == 1 and near(mask, 2).sum() == 9
    with pytest.raises(ValueError, match="tolerance_px"):
        near(mask, -1)
