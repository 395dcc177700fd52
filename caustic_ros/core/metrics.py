"""Segmentation metrics of the paper's Table 1 (Sec. 4.1.2): caustic F1, non-caustic F1,
total accuracy, plus the false-positive rate on bright non-caustic objects, and each F1
again with a boundary tolerance.

The tolerant F1 forgives a mask drawn one pixel off: a caustic line's edge is a gradient
a few pixels wide, and where exactly a threshold cuts it says little about the segmenter.
A predicted caustic pixel is correct when a true caustic pixel lies within
``tolerance_px`` of it (Chebyshev distance: the 3x3 neighbourhood at 1 px), a true caustic
pixel is found when a predicted one does; the non-caustic class the same with both masks'
complements. Precision and recall of each class combine into its F1; at 0 px it is the
exact F1.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

#: Boundary tolerance of the tolerant F1s, pixels.
BOUNDARY_TOLERANCE_PX = 1


def near(mask: np.ndarray, tolerance_px: int = BOUNDARY_TOLERANCE_PX) -> np.ndarray:
    """``(H, W) bool``: the pixels with a pixel of ``mask`` (bool, ``(H, W)``) within
    ``tolerance_px`` (the square neighbourhood of side ``2 * tolerance_px + 1``)."""
    if tolerance_px < 0:
        msg = f"tolerance_px must be >= 0, got {tolerance_px}"
        raise ValueError(msg)
    values = np.asarray(mask, bool)
    if tolerance_px == 0:
        return values
    side = 2 * tolerance_px + 1
    # cv2.dilate ignores pixels beyond the border, so nothing is found outside the frame.
    return cv2.dilate(values.astype(np.uint8), np.ones((side, side), np.uint8)) > 0


@dataclasses.dataclass
class ConfusionCounts:
    """Pixel counts accumulated over any number of frames; caustic is the positive class.

    The ``*_near_*`` counts are those of the tolerant F1s (see the module's docstring), at
    the ``tolerance_px`` every :meth:`add` was given.
    """

    true_positive: int = 0
    false_positive: int = 0
    false_negative: int = 0
    true_negative: int = 0
    bright_pixels: int = 0
    bright_flagged: int = 0
    #: Predicted caustic pixels with a true caustic pixel within the tolerance.
    predicted_near_truth: int = 0
    #: True caustic pixels with a predicted caustic pixel within the tolerance.
    truth_near_predicted: int = 0
    #: Predicted non-caustic pixels with a true non-caustic pixel within the tolerance.
    predicted_clean_near_truth: int = 0
    #: True non-caustic pixels with a predicted non-caustic pixel within the tolerance.
    truth_clean_near_predicted: int = 0

    def add(self, predicted: np.ndarray, truth: np.ndarray, bright_clean: np.ndarray | None = None, *,
            tolerance_px: int = BOUNDARY_TOLERANCE_PX) -> None:
        """Accumulate one frame.

        Args:
            predicted: ``(H, W)`` bool or uint8 (non-zero = caustic).
            truth: ``(H, W)`` same convention.
            bright_clean: ``(H, W)`` bool, pixels of bright non-caustic objects on which no
                caustic falls; the share of them flagged caustic is ``bright_false_positive``.
            tolerance_px: boundary tolerance of the tolerant F1s.
        """
        pred = np.asarray(predicted) > 0
        gt = np.asarray(truth) > 0
        if pred.shape != gt.shape:
            msg = f"prediction {pred.shape} and truth {gt.shape} differ in shape"
            raise ValueError(msg)
        tp = int(np.count_nonzero(pred & gt))
        fp = int(np.count_nonzero(pred & ~gt))
        fn = int(np.count_nonzero(~pred & gt))
        self.true_positive += tp
        self.false_positive += fp
        self.false_negative += fn
        self.true_negative += pred.size - tp - fp - fn
        self.predicted_near_truth += int(np.count_nonzero(pred & near(gt, tolerance_px)))
        self.truth_near_predicted += int(np.count_nonzero(gt & near(pred, tolerance_px)))
        self.predicted_clean_near_truth += int(np.count_nonzero(~pred & near(~gt, tolerance_px)))
        self.truth_clean_near_predicted += int(np.count_nonzero(~gt & near(~pred, tolerance_px)))
        if bright_clean is not None:
            bright = np.asarray(bright_clean, bool)
            self.bright_pixels += int(np.count_nonzero(bright))
            self.bright_flagged += int(np.count_nonzero(bright & pred))

    def merge(self, other: ConfusionCounts) -> None:
        for field in dataclasses.fields(self):
            setattr(self, field.name, getattr(self, field.name) + getattr(other, field.name))

    def scores(self) -> SegmentationScores:
        tp, fp, fn, tn = self.true_positive, self.false_positive, self.false_negative, self.true_negative
        total = tp + fp + fn + tn
        return SegmentationScores(
            caustic_f1=_f1(tp, fp, fn),
            caustic_f1_tolerant=_tolerant_f1(self.predicted_near_truth, tp + fp, self.truth_near_predicted, tp + fn),
            non_caustic_f1=_f1(tn, fn, fp),
            non_caustic_f1_tolerant=_tolerant_f1(self.predicted_clean_near_truth, tn + fn,
                                                 self.truth_clean_near_predicted, tn + fp),
            accuracy=(tp + tn) / total if total else float("nan"),
            caustic_share=(tp + fn) / total if total else float("nan"),
            bright_false_positive=self.bright_flagged / self.bright_pixels if self.bright_pixels else float("nan"),
            pixels=total,
        )


@dataclasses.dataclass(frozen=True)
class SegmentationScores:
    """The paper's metrics in 0..1; ``bright_false_positive`` is NaN when no bright object was seen.

    ``*_tolerant`` are the F1s with the boundary tolerance (module docstring).
    """

    caustic_f1: float
    caustic_f1_tolerant: float
    non_caustic_f1: float
    non_caustic_f1_tolerant: float
    accuracy: float
    caustic_share: float
    bright_false_positive: float
    pixels: int


def _f1(tp: int, fp: int, fn: int) -> float:
    denominator = 2 * tp + fp + fn
    return 2 * tp / denominator if denominator else float("nan")


def _tolerant_f1(correct: int, predicted: int, found: int, true: int) -> float:
    """F1 of precision ``correct / predicted`` and recall ``found / true``; NaN where the class
    is in neither mask, 0 where it is in only one."""
    if predicted == 0 and true == 0:
        return float("nan")
    if predicted == 0 or true == 0:
        return 0.0
    precision, recall = correct / predicted, found / true
    return 2 * precision * recall / (precision + recall) if precision + recall else 0.0


#: Gaussian sigmas (px) of the band-pass that fidelity figures compare: fine texture, not light.
BAND_SIGMAS_PX = (1.0, 4.0)


def band_pass(grey: np.ndarray) -> np.ndarray:
    """``(H, W) float32``: Gaussian :data:`BAND_SIGMAS_PX` [0] minus Gaussian [1] of a luminance plane."""
    fine, coarse = BAND_SIGMAS_PX
    plane = np.asarray(grey, np.float32)
    return cv2.GaussianBlur(plane, (0, 0), fine) - cv2.GaussianBlur(plane, (0, 0), coarse)


def band_pass_correlation(grey: np.ndarray, reference_grey: np.ndarray, inside: np.ndarray) -> float:
    """Pearson correlation of the :func:`band_pass` of two luminance planes over ``inside``'s
    pixels: how well fine texture survived, whatever the light's level. NaN with fewer than
    two pixels or a flat band."""
    inside = np.asarray(inside, bool)
    if np.count_nonzero(inside) < 2:
        return float("nan")
    a = band_pass(grey)[inside].astype(np.float64)
    b = band_pass(reference_grey)[inside].astype(np.float64)
    a -= a.mean()
    b -= b.mean()
    norm = float(np.sqrt(float(a @ a) * float(b @ b)))
    return float(a @ b) / norm if norm > 0 else float("nan")
