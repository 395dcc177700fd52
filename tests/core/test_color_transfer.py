"""Reinhard colour transfer in l-alpha-beta (paper Sec. 3.2.1)."""

from __future__ import annotations

import numpy as np
import pytest

from caustic_ros.core.color_transfer import bgr_to_lab, lab_to_bgr, transfer_color_lab
from caustic_ros.errors import ImageEncodingError


def _image(seed: int, low: int, high: int, shape: tuple[int, int] = (40, 50)) -> np.ndarray:
    return np.random.default_rng(seed).integers(low, high, (*shape, 3)).astype(np.uint8)


def test_lab_round_trip_is_lossless_for_8_bit_images() -> None:
    image = _image(0, 1, 256)
    assert np.array_equal(lab_to_bgr(bgr_to_lab(image)), image)


def test_transferring_an_image_onto_itself_changes_nothing() -> None:
    image = _image(1, 20, 230)
    assert np.array_equal(transfer_color_lab(image, image), image)


def test_the_target_takes_the_source_mean_and_spread_in_lab() -> None:
    source = _image(2, 120, 200)
    target = _image(3, 10, 90, (30, 20))
    result = bgr_to_lab(transfer_color_lab(source, target)).reshape(-1, 3)
    reference = bgr_to_lab(source).reshape(-1, 3)
    np.testing.assert_allclose(result.mean(axis=0), reference.mean(axis=0), atol=0.01)
    np.testing.assert_allclose(result.std(axis=0), reference.std(axis=0), rtol=0.1, atol=0.005)


def test_masks_restrict_the_statistics_to_the_selected_pixels() -> None:
    source = _image(4, 100, 140)
    source[:20] = 250
    mask = np.zeros(source.shape[:2], bool)
    mask[20:] = True
    target = _image(5, 20, 60)
    masked = bgr_to_lab(transfer_color_lab(source, target, source_mask=mask))
    np.testing.assert_allclose(masked.reshape(-1, 3).mean(axis=0), bgr_to_lab(source)[20:].reshape(-1, 3).mean(axis=0),
                               atol=0.01)


def test_bad_images_and_masks_are_refused() -> None:
    with pytest.raises(ImageEncodingError):
        transfer_color_lab(np.zeros((4, 4), np.uint8), _image(0, 0, 255))
    with pytest.raises(ImageEncodingError):
        transfer_color_lab(_image(0, 0, 255), _image(1, 0, 255), target_mask=np.ones((3, 3), bool))
    with pytest.raises(ImageEncodingError):
        transfer_color_lab(_image(0, 0, 255), _image(1, 0, 255), source_mask=np.zeros((40, 50), bool))
