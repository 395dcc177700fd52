"""Ground-truth caustic masks made the way R-CAUSTIC's were (paper Sec. 3, "Reference and
Ground Truth Image Generation").

1. Colour transfer from the caustic image to its caustic-free reference (Sec. 3.2.1), so
   that exposure and white balance differences do not show up as differences.
2. Per-pixel difference image minus reference. Only brightening counts: caustics add
   light, and the dark gaps between caustic lines (where the focused light came from)
   are not caustic pixels. The channel maximum keeps the coloured fringes, where only
   one or two channels brighten.
3. Gaussian pre-filter (paper: 3x3 to 7x7) against noise.
4. Scaling to 0..255 by the minimum and maximum.
5. Threshold.

Step 4 normalises any difference, however small; a difference whose range never exceeds
``min_contrast`` grey levels is noise, and the mask is empty then (an image with a calm
surface has no caustics).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from caustic_ros.core.color_transfer import transfer_color_lab
from caustic_ros.errors import ImageEncodingError

#: Threshold on the 0..255 scaled difference. Chosen by inspecting the synthetic scenes
#: and checking against the true irradiance: at 40, nine in ten mask pixels are lit by
#: at least 1.26x the calm-surface light (or are a coloured fringe next to such light),
#: nine in ten pixels outside receive at most the calm light (the dark cells), and the
#: masks cover 13-29 % of a frame (mean 21 %) over all families and depths. Higher
#: thresholds drop the fainter lines and their fringes; lower ones let the blur of the
#: pre-filter spill into the dark cells.
CAUSTIC_MASK_THRESHOLD = 40
#: Gaussian pre-filter kernel size in pixels (the paper's range is 3..7).
PREFILTER_KERNEL_PX = 5
#: Smallest difference range (grey levels) that counts as caustics rather than noise.
MIN_CONTRAST_GREY_LEVELS = 16.0


@dataclass(frozen=True)
class CausticGroundTruth:
    """A ground-truth mask and the difference image it was thresholded from.

    Attributes:
        mask: ``(H, W) uint8``, 255 = caustic, 0 = clean.
        difference: ``(H, W) uint8``, the pre-filtered, min/max-scaled difference.
    """

    mask: np.ndarray
    difference: np.ndarray


def caustic_ground_truth(image_bgr: np.ndarray, reference_bgr: np.ndarray, *,
                         threshold: float = CAUSTIC_MASK_THRESHOLD,
                         kernel_px: int = PREFILTER_KERNEL_PX,
                         min_contrast: float = MIN_CONTRAST_GREY_LEVELS) -> CausticGroundTruth:
    """Threshold the colour-matched difference of a caustic image and its reference.

    Args:
        image_bgr: ``(H, W, 3) uint8`` BGR frame with caustics.
        reference_bgr: ``(H, W, 3) uint8`` BGR caustic-free frame from the same pose.
        threshold: threshold on the 0..255 scaled difference.
        kernel_px: odd Gaussian kernel size of the pre-filter.
        min_contrast: smallest range of the filtered difference, in grey levels, that is
            scaled at all; below it the mask is empty.

    Returns:
        The mask and the scaled difference image.

    Raises:
        ImageEncodingError: the images are not 3-channel uint8 or differ in size.
    """
    if image_bgr.shape != reference_bgr.shape:
        msg = f"image {image_bgr.shape} and reference {reference_bgr.shape} differ in shape"
        raise ImageEncodingError(msg)
    if kernel_px < 1 or kernel_px % 2 == 0:
        msg = f"the pre-filter kernel must be odd and positive, got {kernel_px}"
        raise ImageEncodingError(msg)
    matched = transfer_color_lab(image_bgr, reference_bgr)
    brightening = image_bgr.astype(np.int16) - matched.astype(np.int16)
    difference = np.clip(brightening.max(axis=2), 0, 255).astype(np.float32)
    difference = cv2.GaussianBlur(difference, (kernel_px, kernel_px), 0)
    low, high = float(difference.min()), float(difference.max())
    if high - low < min_contrast:
        empty = np.zeros(image_bgr.shape[:2], np.uint8)
        return CausticGroundTruth(mask=empty, difference=empty.copy())
    scaled = ((difference - low) * (255.0 / (high - low)) + 0.5).astype(np.uint8)
    mask = np.where(scaled >= threshold, np.uint8(255), np.uint8(0))
    return CausticGroundTruth(mask=mask, difference=scaled)
