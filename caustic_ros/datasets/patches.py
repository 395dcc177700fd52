"""Where to cut training and validation patches out of an image (paper Sec. 4.1.1).

The paper trains and tests on 128 x 128 patches from a sliding window of stride 32;
random crops are the alternative that keeps an epoch's sample count independent of the
image sizes.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from caustic_ros.datasets.errors import DatasetError

#: The paper's patch size and sliding-window stride (Sec. 4.1.1).
PATCH_SIZE = 128
PATCH_STRIDE = 32


@dataclasses.dataclass(frozen=True)
class PatchCorner:
    """Top-left corner ``(y, x)`` of a square patch of side ``size`` in image ``index``."""

    index: int
    y: int
    x: int
    size: int


def window_starts(length: int, window: int, stride: int) -> list[int]:
    """Starts of windows covering ``0..length`` with the last one flush with the end."""
    if window > length:
        msg = f"a {window} px window does not fit a {length} px image side"
        raise DatasetError(msg)
    if stride < 1:
        msg = f"stride must be >= 1, got {stride}"
        raise DatasetError(msg)
    starts = list(range(0, length - window + 1, stride))
    if starts[-1] != length - window:
        starts.append(length - window)
    return starts


def sliding_window_corners(index: int, height: int, width: int, *, size: int = PATCH_SIZE,
                           stride: int = PATCH_STRIDE) -> list[PatchCorner]:
    """The paper's sliding-window patches of one ``height x width`` image, row by row.

    Raises:
        DatasetError: the image is smaller than a patch or the stride is not positive.
    """
    return [PatchCorner(index, y, x, size) for y in window_starts(height, size, stride)
            for x in window_starts(width, size, stride)]


def random_crop_corner(index: int, height: int, width: int, size: int, rng: np.random.Generator) -> PatchCorner:
    """One uniformly random ``size``-px crop of a ``height x width`` image.

    Raises:
        DatasetError: the image is smaller than the crop.
    """
    if size > height or size > width:
        msg = f"a {size} px crop does not fit a {width}x{height} image"
        raise DatasetError(msg)
    return PatchCorner(index, int(rng.integers(0, height - size + 1)), int(rng.integers(0, width - size + 1)), size)
