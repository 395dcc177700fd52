"""Grey images for feature work and the light between caustic lines divided out.

A moving wave surface does not only paint bright caustic lines: it also focuses light
away from the cells between them, so the seabed between the lines darkens and brightens
by tens of per cent from one moment to the next. Masking the lines (Sec. 3.2.2 of the
paper: BRISK only on "non-caustics" pixels) leaves that change in, and it is enough to
move every descriptor's intensity comparisons. The change is smooth over a few pixels,
the seabed's texture is not, so dividing the grey image by its local mean keeps the
texture and removes most of the light. The mean is a normalised convolution over clean
pixels only: a caustic line inside the window would otherwise inflate the mean and
darken its clean neighbours.

numpy/cv2 only; inputs are checked here once, the feature code trusts them.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from caustic_ros.errors import ConfigError, ImageEncodingError

#: The normalised image is scaled so that a pixel at its local mean reads this grey level.
NORMALISED_MEAN_LEVEL = 110.0
#: Local means are taken as at least this many grey levels: black borders and deep shadow
#: would otherwise turn sensor noise into texture.
MIN_LOCAL_MEAN = 8.0
#: Blurs this wide are as well computed on a smaller image: below this ratio of sigma to
#: pixel size the image is first shrunk by 2 per octave.
_SHRINK_SIGMA_PX = 4.0
#: Below this Gaussian weight of clean pixels the local mean is taken as if that were all.
_MIN_CLEAN_WEIGHT = 0.02


def grey_image(image: np.ndarray) -> np.ndarray:
    """The luminance of a camera frame, as feature detectors take it.

    Args:
        image: ``(H, W)`` mono, or ``(H, W, 3)`` BGR / ``(H, W, 4)`` BGRA, uint8 or
            uint16 (scaled to 8 bits) — OpenCV's channel order.

    Returns:
        ``(H, W) uint8``, C-contiguous (a view of ``image`` where it already is one).

    Raises:
        ImageEncodingError: an empty image, a float or other dtype, or a channel count
            other than 1, 3 or 4.
    """
    array = np.asarray(image)
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[..., 0]
    if array.ndim not in (2, 3) or array.shape[0] == 0 or array.shape[1] == 0:
        msg = f"expected an (H, W) or (H, W, C) image, got shape {array.shape}"
        raise ImageEncodingError(msg)
    if array.dtype == np.uint16:
        array = (array >> 8).astype(np.uint8)
    elif array.dtype != np.uint8:
        msg = f"expected a uint8 or uint16 image, got {array.dtype}"
        raise ImageEncodingError(msg)
    if array.ndim == 3:
        if array.shape[2] == 3:
            array = cv2.cvtColor(array, cv2.COLOR_BGR2GRAY)
        elif array.shape[2] == 4:
            array = cv2.cvtColor(array, cv2.COLOR_BGRA2GRAY)
        else:
            msg = f"expected 1, 3 or 4 channels, got {array.shape[2]}"
            raise ImageEncodingError(msg)
    return np.ascontiguousarray(array)


def check_mask(mask: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    """The caustic mask checked against the image, as it is.

    Args:
        mask: ``(H, W)`` uint8 or bool caustic mask (non-zero = caustic), or None.
        shape: ``(H, W)`` of the image it belongs to.

    Returns:
        ``mask`` as an array, or None when it is None.

    Raises:
        ConfigError: the mask is not 2-D, has another size than the image, or is
            neither uint8 nor bool.
    """
    if mask is None:
        return None
    array = np.asarray(mask)
    if array.ndim != 2 or array.shape != tuple(shape):
        msg = f"caustic mask of shape {array.shape} does not fit an image of {shape[0]}x{shape[1]} (H x W)"
        raise ConfigError(msg)
    if array.dtype not in (np.uint8, np.bool_):
        msg = f"caustic mask must be uint8 (255 = caustic) or bool, got {array.dtype}"
        raise ConfigError(msg)
    return array


def clean_pixels(mask: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    """The caustic mask checked against the image and turned into clean pixels.

    Args:
        mask: ``(H, W)`` uint8 or bool caustic mask (non-zero = caustic), or None.
        shape: ``(H, W)`` of the image it belongs to.

    Returns:
        ``(H, W) uint8``, 255 where the pixel is caustic-free, or None when ``mask`` is None.

    Raises:
        ConfigError: the mask is not 2-D, has another size than the image, or is
            neither uint8 nor bool.
    """
    array = check_mask(mask, shape)
    if array is None:
        return None
    if array.dtype == np.bool_:
        array = array.view(np.uint8)
    # 255 where the mask is 0, else 0: one pass, a tenth of numpy's where.
    return cv2.threshold(np.ascontiguousarray(array), 0, 255, cv2.THRESH_BINARY_INV)[1]


def local_mean(grey: np.ndarray, clean: np.ndarray | None, sigma_px: float, *,
               values: np.ndarray | None = None) -> np.ndarray:
    """Gaussian-weighted mean of clean pixels around every pixel (normalised convolution).

    Args:
        grey: ``(H, W) uint8`` luminance.
        clean: ``(H, W) uint8``, 255 = pixel may contribute, or None (all do).
        sigma_px: Gaussian sigma in pixels, > 0.
        values: ``grey`` as float32 where the caller has it already.

    Returns:
        ``(H, W) float32`` local mean; the plain mean when no pixel is clean.
    """
    if values is None:
        values = grey.astype(np.float32)
    if clean is None:
        return _blur(values, sigma_px)
    if not clean.any():
        return _blur(values, sigma_px)
    weight = (clean > 0).astype(np.float32)
    numerator = _blur(cv2.multiply(values, weight), sigma_px)
    denominator = _blur(weight, sigma_px)
    # Deep inside a caustic no clean pixel is within reach; those pixels are masked out of
    # detection anyway, so the floor only has to keep the quotient finite.
    return cv2.divide(numerator, np.maximum(denominator, _MIN_CLEAN_WEIGHT))


def locally_normalised(grey: np.ndarray, clean: np.ndarray | None, sigma_px: float) -> np.ndarray:
    """``grey`` divided by its clean local mean: texture kept, slowly varying light removed.

    Args:
        grey: ``(H, W) uint8`` luminance.
        clean: ``(H, W) uint8``, 255 = caustic-free, or None.
        sigma_px: scale of the light variation to remove, in pixels (> 0); texture much
            finer than this survives.

    Returns:
        ``(H, W) uint8``: ``NORMALISED_MEAN_LEVEL * grey / mean``, clipped to 0..255.
        Caustic pixels come out bright (their light is above the clean mean); they are
        masked out of detection anyway.

    Raises:
        ConfigError: ``sigma_px`` is not positive.
    """
    return local_normalisation(grey, clean, sigma_px)[0]


def local_normalisation(grey: np.ndarray, clean: np.ndarray | None,
                        sigma_px: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`locally_normalised` and the local mean it divided by.

    Args:
        grey, clean, sigma_px: as :func:`locally_normalised`.

    Returns:
        ``(H, W) uint8`` the normalised image and ``(H, W) float32`` the local mean in grey
        levels (at least :data:`MIN_LOCAL_MEAN`): a grey level of the normalised image is
        ``NORMALISED_MEAN_LEVEL / mean`` of the input's, noise included.

    Raises:
        ConfigError: ``sigma_px`` is not positive.
    """
    if not sigma_px > 0:
        msg = f"local normalisation sigma must be > 0 px, got {sigma_px}"
        raise ConfigError(msg)
    values = grey.astype(np.float32)
    mean = local_mean(grey, clean, sigma_px, values=values)
    # The floor keeps black borders and deep shadow from turning sensor noise into texture.
    # Dividing straight into uint8 rounds and saturates as convertScaleAbs would (the ratio
    # is never negative), without a float32 quotient in between.
    np.maximum(mean, np.float32(MIN_LOCAL_MEAN), out=mean)
    return cv2.divide(values, mean, scale=NORMALISED_MEAN_LEVEL, dtype=cv2.CV_8U), mean


def sensor_noise_std(brightness: np.ndarray, mid_grey_std: float) -> np.ndarray:
    """Temporal noise of an 8-bit camera at each brightness, in grey levels.

    A Poisson-Gaussian model (EMVA 1288): a read-noise floor plus shot noise whose variance
    grows with the signal. The read noise is taken as half the noise at mid-grey, so that
    dark pixels are quieter than bright ones as on real sensors; the quantisation of the
    8-bit output (1/12 of a level squared) is added.

    Args:
        brightness: grey levels (any shape), 0..255.
        mid_grey_std: noise standard deviation at grey level 128.

    Returns:
        ``float32`` standard deviations, the shape of ``brightness``.
    """
    level = np.clip(np.asarray(brightness, np.float32), 0.0, 255.0)
    variance = np.float32(mid_grey_std) ** 2 * (np.float32(0.25) + np.float32(0.75 / 128.0) * level)
    return np.sqrt(variance + np.float32(1.0 / 12.0))


def _blur(plane: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur of a float32 plane; wide blurs run on a shrunken copy (same result to
    well under a grey level, several times cheaper)."""
    height, width = plane.shape
    factor = 1
    while sigma_px / (factor * 2) >= _SHRINK_SIGMA_PX and min(height, width) // (factor * 2) >= 16:
        factor *= 2
    if factor == 1:
        # OpenCV's own float kernel reaches 4 sigma; 3 sigma holds 99.7 % of the weight at 2/3 the cost.
        side = 2 * math.ceil(3.0 * sigma_px) + 1
        return cv2.GaussianBlur(plane, (side, side), sigma_px, borderType=cv2.BORDER_REFLECT)
    small = cv2.resize(plane, (max(1, width // factor), max(1, height // factor)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma_px / factor, borderType=cv2.BORDER_REFLECT)
    return cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR)
