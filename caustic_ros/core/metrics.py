"""Segmentation metrics of the paper's Table 1 (Sec. 4.1.2): caustic F1, non-caustic F1,
total accuracy, plus the false-positive rate on bright non-caustic objects."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class ConfusionCounts:
    """Pixel counts accumulated over any number of frames; caustic is the positive class."""

    true_positive: int = 0
    false_positive: int = 0
    false_negative: int = 0
    true_negative: int = 0
    bright_pixels: int = 0
    bright_flagged: int = 0

    def add(self, predicted: np.ndarray, truth: np.ndarray, bright_clean: np.ndarray | None = None) -> None:
        """Accumulate one frame.

        Args:
            predicted: ``(H, W)`` bool or uint8 (non-zero = caustic).
            truth: ``(H, W)`` same convention.
            bright_clean: ``(H, W)`` bool, pixels of bright non-caustic objects on which no
                caustic falls; the share of them flagged caustic is ``bright_false_positive``.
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
            non_caustic_f1=_f1(tn, fn, fp),
            accuracy=(tp + tn) / total if total else float("nan"),
            caustic_share=(tp + fn) / total if total else float("nan"),
            bright_false_positive=self.bright_flagged / self.bright_pixels if self.bright_pixels else float("nan"),
            pixels=total,
        )


@dataclasses.dataclass(frozen=True)
class SegmentationScores:
    """The paper's metrics in 0..1; ``bright_false_positive`` is NaN when no bright object was seen."""

    caustic_f1: float
    non_caustic_f1: float
    accuracy: float
    caustic_share: float
    bright_false_positive: float
    pixels: int


def _f1(tp: int, fp: int, fn: int) -> float:
    denominator = 2 * tp + fp + fn
    return 2 * tp / denominator if denominator else float("nan")
