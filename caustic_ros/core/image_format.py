"""Bring any decoded camera image to the one layout the algorithms work on."""

from __future__ import annotations

import cv2
import numpy as np

from caustic_ros.errors import ImageEncodingError


def to_bgr8(image: np.ndarray) -> np.ndarray:
    """Return an ``(H, W, 3) uint8`` BGR view or copy of ``image``.

    Args:
        image: ``(H, W)`` mono or ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA; uint8, uint16
            (scaled by 1/257) or float (0..1 expected, clipped).

    Raises:
        ImageEncodingError: the array has a shape or dtype no camera produces.
    """
    if image.ndim not in (2, 3) or image.size == 0:
        msg = f"expected an (H, W) or (H, W, C) image, got shape {image.shape}"
        raise ImageEncodingError(msg)
    if image.dtype == np.uint16:
        image = (image.astype(np.uint32) * 255 // 65535).astype(np.uint8)
    elif image.dtype.kind == "f":
        image = (np.clip(np.nan_to_num(image), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    elif image.dtype != np.uint8:
        msg = f"unsupported image dtype {image.dtype}"
        raise ImageEncodingError(msg)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    channels = image.shape[2]
    if channels == 3:
        return image
    if channels == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if channels == 1:
        return cv2.cvtColor(image[:, :, 0], cv2.COLOR_GRAY2BGR)
    msg = f"unsupported channel count {channels}"
    raise ImageEncodingError(msg)
