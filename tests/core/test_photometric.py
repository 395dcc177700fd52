"""Clean pixels of a caustic mask and the locally normalised grey image."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from caustic_ros.core.photometric import NORMALISED_MEAN_LEVEL, check_mask, clean_pixels, local_mean, \
    locally_normalised
from caustic_ros.errors import ConfigError


def _mask(shape: tuple[int, int] = (48, 64)) -> np.ndarray:
    rng = np.random.default_rng(2)
    return np.where(rng.random(shape) > 0.7, np.uint8(255), np.uint8(0))


def test_clean_pixels_are_255_where_the_mask_is_zero_for_uint8_and_bool_masks() -> None:
    mask = _mask()
    mask[0, 0] = 1  # any non-zero value is caustic
    expected = np.where(mask == 0, 255, 0).astype(np.uint8)
    for given in (mask, mask > 0, np.asfortranarray(mask)):
        clean = clean_pixels(given, mask.shape)
        assert clean is not None and clean.dtype == np.uint8 and clean.flags.c_contiguous
        np.testing.assert_array_equal(clean, expected)
    assert clean_pixels(None, mask.shape) is None


def test_masks_of_another_size_or_type_are_refused() -> None:
    mask = _mask()
    assert check_mask(mask, mask.shape) is mask
    for bad in (mask[:-1], mask.astype(np.float32), mask[..., None]):
        with pytest.raises(ConfigError):
            clean_pixels(bad, mask.shape)
        with pytest.raises(ConfigError):
            check_mask(bad, mask.shape)


def test_the_normalised_image_is_the_grey_over_its_floored_local_mean_rounded() -> None:
    rng = np.random.default_rng(3)
    grey = cv2.GaussianBlur((rng.random((120, 160)) * 255).astype(np.uint8), (0, 0), 1.0)
    grey[:10] = 0  # black border: the floor of the mean keeps it black
    for sigma in (2.56, 20.0):
        mean = local_mean(grey, None, sigma).astype(np.float64)
        expected = np.clip(np.rint(NORMALISED_MEAN_LEVEL * grey / np.maximum(mean, 8.0)), 0, 255)
        result = locally_normalised(grey, None, sigma)
        assert result.dtype == np.uint8
        assert np.abs(result.astype(int) - expected).max() <= 1
        assert (result != expected).mean() < 0.01
    with pytest.raises(ConfigError):
        locally_normalised(grey, None, 0.0)
