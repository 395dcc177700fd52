"""The caustic light field: how much light the waves add at each pixel, and the frame without it.

Caustics are a multiplicative field on the seabed: a pixel receives ``G`` times the light a
calm surface would give it (``G > 1`` on the bright lines, ``G < 1`` in the dark cells
between them, from which the focused light came). ``G`` is the gain of the light the camera
sees, luminance-weighted and in linear light, so dividing it out of the frame's linear
intensities gives the frame under a calm surface: the flattened image. The mask is
``G >= 1 + gain_threshold``.

Images are display-encoded (gamma about 2.2, what camera drivers publish); the division
happens after decoding to linear light and the result is encoded back.

:func:`local_mean_flattened` is the baseline a field estimate has to beat: the frame divided
by its own local mean luminance, which removes the light but also the seabed's coarse
texture.

numpy/cv2 only.
"""

from __future__ import annotations

import cv2
import numpy as np

from caustic_ros.errors import ConfigError, ImageEncodingError

#: Default ``gain_threshold``: a pixel lit by at least 1.3x the calm light is caustic.
GAIN_THRESHOLD = 0.3
#: Display gamma of camera images (sRGB is close to it).
DISPLAY_GAMMA = 2.2
#: Gains are kept in this range: a field estimate far outside it is noise, and dividing by
#: a gain near zero would blow a dark pixel up to white.
GAIN_RANGE = (0.05, 20.0)
#: A light-field network's mask confidence is ``sigmoid((log G - log(1 + gain_threshold)) /
#: GAIN_LOGIT_SCALE)``: 0.5 exactly at the threshold, 0.73 / 0.27 a tenth of a log unit
#: (about 10 %) above / below it. Training and inference share it.
GAIN_LOGIT_SCALE = 0.1
#: BGR luminance weights (Rec. 601, as OpenCV's grey conversion).
LUMA_BGR = (0.114, 0.587, 0.299)

_LEVELS = 65536


def _decode_lut(peak: int) -> np.ndarray:
    return ((np.arange(peak + 1, dtype=np.float32) / np.float32(peak)) ** np.float32(DISPLAY_GAMMA)).astype(np.float32)


_DECODE_8 = _decode_lut(255)
_DECODE_16 = _decode_lut(_LEVELS - 1)


def to_linear(image: np.ndarray) -> np.ndarray:
    """A display-encoded ``uint8`` or ``uint16`` image as linear intensities in 0..1 (float32)."""
    array = np.asarray(image)
    if array.dtype == np.uint8:
        return _DECODE_8[array]
    if array.dtype == np.uint16:
        return _DECODE_16[array]
    msg = f"expected a uint8 or uint16 image, got {array.dtype}"
    raise ImageEncodingError(msg)


def from_linear(linear: np.ndarray, dtype: np.dtype | type = np.uint8) -> np.ndarray:
    """Linear intensities in 0..1 back to a display-encoded image of ``dtype`` (uint8 or uint16)."""
    peak = 255.0 if np.dtype(dtype) == np.uint8 else float(_LEVELS - 1)
    encoded = np.clip(linear, 0.0, 1.0) ** np.float32(1.0 / DISPLAY_GAMMA)
    return (encoded * np.float32(peak) + np.float32(0.5)).astype(dtype)


def check_gain(gain: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``gain`` as ``(H, W) float32`` of the image's size, clipped to :data:`GAIN_RANGE`.

    Raises:
        ImageEncodingError: another size or non-finite values.
    """
    field = np.asarray(gain, dtype=np.float32)
    if field.shape != tuple(shape):
        msg = f"the gain field is {field.shape[1::-1] if field.ndim == 2 else field.shape}, the image " \
              f"{shape[1]}x{shape[0]}"
        raise ImageEncodingError(msg)
    if not np.isfinite(field).all():
        msg = "the gain field has non-finite values"
        raise ImageEncodingError(msg)
    return np.clip(field, *GAIN_RANGE)


def flattened(image: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """The frame with the light field divided out, in the input's layout and dtype.

    Args:
        image: ``(H, W)`` mono or ``(H, W, C)`` (BGR, RGB, BGRA...) display-encoded uint8 or
            uint16; every colour channel is divided by the same gain (an alpha plane is kept).
        gain: ``(H, W)`` the light relative to a calm surface.

    Raises:
        ImageEncodingError: a float image, or a field of another size.
    """
    array = np.asarray(image)
    field = check_gain(gain, array.shape[:2])
    colour = array if array.ndim == 2 else array[..., :3]
    divided = from_linear(to_linear(colour) / (field if colour.ndim == 2 else field[..., None]), array.dtype)
    if array.ndim == 3 and array.shape[2] > 3:
        divided = np.dstack([divided, array[..., 3:]])
    return divided


#: Guided-filter window radius (px) and regulariser (in log-luminance units squared) of
#: :func:`refined_gain`.
REFINE_RADIUS_PX = 2
REFINE_EPS = 0.01


def refined_gain(image: np.ndarray, gain: np.ndarray, *, radius_px: int = REFINE_RADIUS_PX,
                 eps: float = REFINE_EPS) -> np.ndarray:
    """A predicted gain field snapped to the frame's own light edges, for flattening.

    A guided filter (He et al., 2010) of the log gain with the frame's log linear luminance as
    the guide: within each small window the log gain becomes a linear function of the log
    luminance, so where the frame's brightness changes because of a caustic edge the field
    changes with it, and where the field is flat (calm light, shade) it stays flat whatever
    the seabed's texture. Measured on frames of training families with a light-field model:
    the band-passed fidelity of the flattened frame rose from 0.61 to 0.66, residual and
    error unchanged. The mask stays on the unrefined field.

    Args:
        image: the frame (any layout :func:`flattened` takes).
        gain: ``(H, W)`` the predicted gain.

    Returns:
        ``(H, W) float32``, clipped to :data:`GAIN_RANGE`.
    """
    array = np.asarray(image)
    field = check_gain(gain, array.shape[:2])
    colour = array if array.ndim == 2 else array[..., :3]
    guide = np.log(np.maximum(luminance(to_linear(colour)), np.float32(1e-4))).astype(np.float32)
    source = np.log(field).astype(np.float32)
    size = (2 * radius_px + 1, 2 * radius_px + 1)

    def mean(plane: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(plane, -1, size, borderType=cv2.BORDER_REFLECT)

    mean_guide, mean_source = mean(guide), mean(source)
    slope = (mean(guide * source) - mean_guide * mean_source) / (mean(guide * guide) - mean_guide**2 + np.float32(eps))
    offset = mean_source - slope * mean_guide
    refined = mean(slope) * guide + mean(offset)
    return np.clip(np.exp(refined), *GAIN_RANGE).astype(np.float32)


def mask_from_gain(gain: np.ndarray, gain_threshold: float = GAIN_THRESHOLD) -> np.ndarray:
    """``(H, W) bool``: the pixels lit by at least ``1 + gain_threshold`` times the calm light."""
    if not gain_threshold > 0.0:
        msg = f"gain_threshold must be > 0, got {gain_threshold}"
        raise ConfigError(msg)
    return np.asarray(gain) >= np.float32(1.0 + gain_threshold)


def gain_confidence(log_gain: np.ndarray, gain_threshold: float = GAIN_THRESHOLD) -> np.ndarray:
    """The mask confidence (0..1, float32) of a log-gain field: 0.5 at ``1 + gain_threshold``."""
    logit = (np.asarray(log_gain, np.float32) - np.float32(np.log1p(gain_threshold))) / np.float32(GAIN_LOGIT_SCALE)
    return (0.5 * (1.0 + np.tanh(0.5 * logit))).astype(np.float32)


def luminance(linear_bgr: np.ndarray) -> np.ndarray:
    """Luminance of linear BGR intensities (``(H, W, 3)`` -> ``(H, W)``); a mono plane is its own."""
    if linear_bgr.ndim == 2:
        return linear_bgr.astype(np.float32, copy=False)
    weights = np.asarray(LUMA_BGR, np.float32)
    return (linear_bgr[..., :3] @ weights).astype(np.float32)


def local_mean_gain(image: np.ndarray, *, fine_sigma_px: float = 3.0, coarse_sigma_px: float = 25.0) -> np.ndarray:
    """The baseline's field estimate: the linear luminance blurred by ``fine_sigma_px`` over the
    same blurred by ``coarse_sigma_px``."""
    luma = luminance(to_linear(np.asarray(image)))
    fine = cv2.GaussianBlur(luma, (0, 0), fine_sigma_px, borderType=cv2.BORDER_REFLECT)
    coarse = cv2.GaussianBlur(luma, (0, 0), coarse_sigma_px, borderType=cv2.BORDER_REFLECT)
    return np.clip(fine / np.maximum(coarse, 1e-6), *GAIN_RANGE).astype(np.float32)


def local_mean_flattened(image: np.ndarray) -> np.ndarray:
    """The baseline flattening: :func:`flattened` with :func:`local_mean_gain` as the field."""
    return flattened(image, local_mean_gain(image))
