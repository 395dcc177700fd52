"""Colour transfer in the CIE l-alpha-beta space (paper Sec. 3.2.1; Reinhard et al. 2001).

The l-alpha-beta space of Ruderman et al. decorrelates the three channels of natural
images, so matching each channel's mean and standard deviation separately moves the
colour statistics of one image onto another without cross-channel artefacts. The paper
uses it twice: to make a caustic image and its reference comparable before taking their
difference (Sec. 3, ground truth), and to blend replaced pixels into a keyframe.
"""

from __future__ import annotations

import cv2
import numpy as np

from caustic_ros.errors import ImageEncodingError

# RGB -> LMS and LMS -> RGB of Reinhard et al. (their Eq. 4 and 9); the inverse is the
# exact matrix inverse so that a transfer between identical statistics is the identity.
_RGB_TO_LMS = np.array([[0.3811, 0.5783, 0.0402],
                        [0.1967, 0.7244, 0.0782],
                        [0.0241, 0.1288, 0.8444]], dtype=np.float64)
_LMS_TO_RGB = np.linalg.inv(_RGB_TO_LMS)
# log-LMS -> l-alpha-beta (their Eq. 6): an orthonormal-scaled opponent transform.
_LMS_TO_LAB = (np.diag([1.0 / np.sqrt(3.0), 1.0 / np.sqrt(6.0), 1.0 / np.sqrt(2.0)])
               @ np.array([[1.0, 1.0, 1.0], [1.0, 1.0, -2.0], [1.0, -1.0, 0.0]]))
_LAB_TO_LMS = np.linalg.inv(_LMS_TO_LAB)
# Zero pixels have no logarithm; one grey level of 8-bit data bounds the floor.
_LMS_FLOOR = 1.0 / 255.0


def bgr_to_lab(image_bgr: np.ndarray) -> np.ndarray:
    """Convert ``(H, W, 3) uint8`` BGR to ``(H, W, 3) float32`` l-alpha-beta."""
    # BGR order and the 1/255 scale are folded into the matrix: one pass over the pixels.
    bgr_to_lms = (_RGB_TO_LMS[:, ::-1] / 255.0).astype(np.float32)
    lms = cv2.transform(image_bgr.astype(np.float32), bgr_to_lms)
    np.maximum(lms, np.float32(_LMS_FLOOR), out=lms)
    return cv2.transform(np.log10(lms), _LMS_TO_LAB.astype(np.float32))


def lab_to_bgr(image_lab: np.ndarray) -> np.ndarray:
    """Convert ``(H, W, 3)`` l-alpha-beta back to ``(H, W, 3) uint8`` BGR (rounded, saturated)."""
    lms = np.power(np.float32(10.0), cv2.transform(image_lab.astype(np.float32), _LAB_TO_LMS.astype(np.float32)))
    lms_to_bgr = (_LMS_TO_RGB[::-1, :] * 255.0).astype(np.float32)
    return cv2.transform(lms, lms_to_bgr).round().clip(0, 255).astype(np.uint8)


def _channel_statistics(image_lab: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    if mask is not None and int(np.count_nonzero(mask)) < 2:
        msg = "a colour-transfer mask selects fewer than two pixels"
        raise ImageEncodingError(msg)
    mean, std = cv2.meanStdDev(image_lab, mask=None if mask is None else mask.astype(np.uint8))
    return mean.ravel().astype(np.float64), std.ravel().astype(np.float64)


def _check_bgr(name: str, image: np.ndarray) -> None:
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8 or image.size == 0:
        msg = f"{name} must be an (H, W, 3) uint8 BGR image, got shape {image.shape} dtype {image.dtype}"
        raise ImageEncodingError(msg)


def _check_mask(name: str, mask: np.ndarray | None, image: np.ndarray) -> np.ndarray | None:
    if mask is None:
        return None
    if mask.shape != image.shape[:2]:
        msg = f"{name} has shape {mask.shape}, its image is {image.shape[:2]}"
        raise ImageEncodingError(msg)
    return mask.astype(bool)


def transfer_color_lab(source_bgr: np.ndarray, target_bgr: np.ndarray, *,
                       source_mask: np.ndarray | None = None,
                       target_mask: np.ndarray | None = None) -> np.ndarray:
    """Give ``target_bgr`` the colour statistics of ``source_bgr`` (paper Sec. 3.2.1).

    In l-alpha-beta, every channel of the target is centred on its mean, scaled by the
    ratio of the source's to the target's standard deviation and shifted to the source's
    mean; the result goes back to BGR through log-LMS and LMS.

    Args:
        source_bgr: ``(Hs, Ws, 3) uint8`` BGR image whose statistics are taken.
        target_bgr: ``(Ht, Wt, 3) uint8`` BGR image that is recoloured.
        source_mask: optional ``(Hs, Ws)`` bool, the source pixels to take statistics
            from (e.g. the caustic-free ones); default all.
        target_mask: optional ``(Ht, Wt)`` bool, the target pixels to take statistics
            from; the transform is applied to every target pixel.

    Returns:
        ``(Ht, Wt, 3) uint8`` BGR, the recoloured target.

    Raises:
        ImageEncodingError: an image is not 3-channel uint8, a mask does not match its
            image, or a mask selects fewer than two pixels.
    """
    _check_bgr("source_bgr", source_bgr)
    _check_bgr("target_bgr", target_bgr)
    source_mask = _check_mask("source_mask", source_mask, source_bgr)
    target_mask = _check_mask("target_mask", target_mask, target_bgr)
    source_lab = bgr_to_lab(source_bgr)
    target_lab = bgr_to_lab(target_bgr)
    source_mean, source_std = _channel_statistics(source_lab, source_mask)
    target_mean, target_std = _channel_statistics(target_lab, target_mask)
    # A flat target channel has no spread to scale; keep it flat rather than divide by 0.
    scale = np.where(target_std > 1e-9, source_std / np.maximum(target_std, 1e-9), 1.0).astype(np.float32)
    shift = (source_mean - target_mean * scale).astype(np.float32)
    return lab_to_bgr(target_lab * scale + shift)
