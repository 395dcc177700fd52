"""The paper's segmentation metrics."""

import numpy as np
import pytest

from caustic_ros.core.metrics import ConfusionCounts


def test_scores_match_hand_counted_confusion() -> None:
    truth = np.array([[1, 1, 0, 0]], bool)
    predicted = np.array([[1, 0, 1, 0]], bool)
    counts = ConfusionCounts()
    counts.add(predicted, truth, bright_clean=np.array([[0, 0, 1, 1]], bool))
    scores = counts.scores()
    assert scores.caustic_f1 == pytest.approx(0.5)
    assert scores.non_caustic_f1 == pytest.approx(0.5)
    assert scores.accuracy == pytest.approx(0.5)
    assert scores.bright_false_positive == pytest.approx(0.5)


def test_perfect_prediction_scores_one_and_counts_merge() -> None:
    truth = np.random.default_rng(1).random((30, 40)) > 0.7
    a, b = ConfusionCounts(), ConfusionCounts()
    a.add(truth, truth)
    b.add(truth, truth)
    a.merge(b)
    assert a.scores().caustic_f1 == 1.0 and a.scores().non_caustic_f1 == 1.0
    assert a.scores().pixels == 2 * truth.size


def test_shape_mismatch_is_refused() -> None:
    with pytest.raises(ValueError):
        ConfusionCounts().add(np.zeros((2, 2)), np.zeros((2, 3)))
