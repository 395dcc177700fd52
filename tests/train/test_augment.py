"""Augmentation moves image and mask together and changes only the image's look otherwise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from caustic_ros.train.augment import AugmentConfig, augmented_patch, photometric


def _striped() -> tuple[np.ndarray, np.ndarray]:
    mask = np.zeros((200, 240), bool)
    mask[:, 100:104] = True
    image = np.full((200, 240, 3), 60, np.uint8)
    image[mask] = 230
    return image, mask


def test_geometric_augmentation_keeps_the_mask_on_the_bright_pixels() -> None:
    image, mask = _striped()
    rng = np.random.default_rng(0)
    geometric_only = AugmentConfig(colour_probability=0, exposure_probability=0, haze_probability=0,
                                   blur_probability=0, noise_probability=0, jpeg_probability=0)
    seen_caustic = 0
    for _ in range(30):
        patch, patch_mask = augmented_patch(image, mask, 64, rng, geometric_only)
        assert patch.shape == (64, 64, 3) and patch.dtype == np.uint8
        assert patch_mask.shape == (64, 64) and patch_mask.dtype == bool
        if patch_mask.any():
            seen_caustic += 1
            assert patch[patch_mask].mean() > 150
        assert patch[~patch_mask].mean() < 120
    assert seen_caustic > 0


def test_zooming_out_makes_lines_thinner() -> None:
    image, mask = _striped()
    widths = {}
    for scale in (0.5, 2.0):
        config = dataclasses.replace(AugmentConfig.none(), scale_range=(scale, scale))
        rng = np.random.default_rng(5)
        for _ in range(100):
            _, patch_mask = augmented_patch(image, mask, 64, rng, config)
            if patch_mask.any():
                widths[scale] = patch_mask.any(axis=0).sum()
                break
    assert widths[0.5] == pytest.approx(2, abs=1)
    assert widths[2.0] == pytest.approx(8, abs=1)


def test_images_smaller_than_a_patch_are_zoomed_in() -> None:
    image, mask = _striped()
    patch, patch_mask = augmented_patch(image[:50, 80:140], mask[:50, 80:140], 128, np.random.default_rng(0))
    assert patch.shape == (128, 128, 3) and patch_mask.shape == (128, 128)


def test_photometric_changes_the_look_and_repeats_with_the_seed() -> None:
    image, _ = _striped()
    first = photometric(image, np.random.default_rng(7))
    again = photometric(image, np.random.default_rng(7))
    assert np.array_equal(first, again)
    changed = [not np.array_equal(photometric(image, np.random.default_rng(s)), image) for s in range(10)]
    assert sum(changed) >= 8


def test_no_augmentation_is_a_plain_crop() -> None:
    image, mask = _striped()
    patch, patch_mask = augmented_patch(image, mask, 64, np.random.default_rng(2), AugmentConfig.none())
    values = {tuple(v) for v in patch.reshape(-1, 3)}
    assert values <= {(60, 60, 60), (230, 230, 230)}
    assert np.array_equal(patch_mask, patch[..., 0] == 230)
