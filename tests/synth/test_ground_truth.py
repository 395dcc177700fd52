"""Ground-truth masks from the difference to the caustic-free reference (paper Sec. 3)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from caustic_ros.errors import ImageEncodingError
from caustic_ros.synth.ground_truth import caustic_ground_truth


def _textured(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = rng.integers(60, 120, (96, 128, 3)).astype(np.uint8)
    return cv2.GaussianBlur(base, (5, 5), 0)


def test_identical_images_give_an_empty_mask() -> None:
    image = _textured(0)
    truth = caustic_ground_truth(image, image.copy())
    assert not truth.mask.any()


def test_a_bright_line_is_caustic_and_a_dark_gap_is_not() -> None:
    reference = _textured(1)
    image = reference.copy()
    cv2.line(image, (10, 20), (118, 30), (230, 240, 235), 4)
    image[60:80, 40:70] = (image[60:80, 40:70] * 0.4).astype(np.uint8)
    truth = caustic_ground_truth(image, reference)
    assert truth.mask[24:27, 30:100].mean() > 200
    assert not truth.mask[62:78, 42:68].any()
    assert truth.mask.mean() / 255 < 0.2
    assert truth.difference.max() == 255


def test_a_one_channel_fringe_counts_as_caustic() -> None:
    reference = _textured(2)
    image = reference.copy()
    image[40:46, :, 2] = 250
    truth = caustic_ground_truth(image, reference)
    assert truth.mask[42, 20:100].all()


def test_mismatched_images_are_refused() -> None:
    with pytest.raises(ImageEncodingError):
        caustic_ground_truth(_textured(0), _textured(0)[:50])
