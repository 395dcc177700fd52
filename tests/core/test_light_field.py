"""The light field: flattening in linear light, the mask from the gain, the local-mean baseline."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from caustic_ros.core.light_field import (
    GAIN_THRESHOLD,
    flattened,
    from_linear,
    gain_confidence,
    local_mean_flattened,
    luminance,
    mask_from_gain,
    to_linear,
)
from caustic_ros.errors import ConfigError, ImageEncodingError


@pytest.fixture(scope="module")
def frame():
    from caustic_ros.synth.camera import PinholeCamera
    from caustic_ros.synth.render import render_frame
    from caustic_ros.synth.scene import sample_scene_config

    config = sample_scene_config("pebbles", np.random.default_rng(4))
    return render_frame(config, time_s=2.0, camera=PinholeCamera.from_fov(160, 120), seed=3)


def _error(image: np.ndarray, reference: np.ndarray) -> float:
    return float(np.abs(luminance(to_linear(image)) - luminance(to_linear(reference))).mean())


def test_dividing_the_true_gain_out_gives_the_calm_frame(frame) -> None:
    as_is = _error(frame.image, frame.reference)
    flat = flattened(frame.image, frame.gain)
    assert flat.shape == frame.image.shape and flat.dtype == np.uint8
    # What is left is sensor noise and the clipping of the brightest caustic cores.
    assert _error(flat, frame.reference) < 0.25 * as_is
    caustic = frame.gain >= 1.0 + GAIN_THRESHOLD
    brighter = luminance(to_linear(flat)) > 1.25 * luminance(to_linear(frame.reference))
    assert caustic.any() and brighter[caustic].mean() < 0.05


def test_the_local_mean_removes_light_but_less_well_than_the_field(frame) -> None:
    as_is = _error(frame.image, frame.reference)
    baseline = _error(local_mean_flattened(frame.image), frame.reference)
    assert baseline < as_is
    assert _error(flattened(frame.image, frame.gain), frame.reference) < baseline


def test_a_calm_gain_changes_nothing_and_layouts_are_kept() -> None:
    rng = np.random.default_rng(0)
    for image in (rng.integers(0, 256, (20, 30, 3), dtype=np.uint8), rng.integers(0, 256, (20, 30), dtype=np.uint8),
                  rng.integers(0, 65536, (20, 30, 3), dtype=np.uint16)):
        out = flattened(image, np.ones(image.shape[:2], np.float32))
        assert out.dtype == image.dtype and out.shape == image.shape
        assert np.abs(out.astype(np.int64) - image.astype(np.int64)).max() <= (1 if image.dtype == np.uint8 else 2)
    bgra = rng.integers(0, 256, (20, 30, 4), dtype=np.uint8)
    halved = flattened(bgra, np.full((20, 30), 2.0, np.float32))
    assert np.array_equal(halved[..., 3], bgra[..., 3])  # alpha untouched
    assert (halved[..., :3] <= bgra[..., :3]).all() and (halved[..., :3] < bgra[..., :3]).any()


def test_linear_round_trip_and_gain_twice_halves_the_linear_light() -> None:
    values = np.arange(256, dtype=np.uint8).reshape(16, 16)
    assert np.array_equal(from_linear(to_linear(values)), values)
    halved = to_linear(flattened(values, np.full(values.shape, 2.0, np.float32)))
    assert np.allclose(halved, to_linear(values) / 2.0, atol=0.01)


def test_mask_and_confidence_meet_at_the_threshold() -> None:
    gain = np.array([[1.0, 1.29, 1.31, 3.0]], np.float32)
    assert mask_from_gain(gain).tolist() == [[False, False, True, True]]
    confidence = gain_confidence(np.log(gain))
    assert ((confidence >= 0.5) == mask_from_gain(gain)).all()
    assert gain_confidence(np.log(np.float32([[1.3]])))[0, 0] == pytest.approx(0.5, abs=1e-4)
    assert mask_from_gain(gain, 1.0).tolist() == [[False, False, False, True]]
    with pytest.raises(ConfigError):
        mask_from_gain(gain, 0.0)


def test_a_field_of_another_size_or_a_float_image_is_refused() -> None:
    with pytest.raises(ImageEncodingError, match="gain field"):
        flattened(np.zeros((10, 10, 3), np.uint8), np.ones((10, 12), np.float32))
    with pytest.raises(ImageEncodingError, match="non-finite"):
        flattened(np.zeros((10, 10, 3), np.uint8), np.full((10, 10), np.nan, np.float32))
    with pytest.raises(ImageEncodingError, match="uint8 or uint16"):
        flattened(np.zeros((10, 10, 3), np.float32), np.ones((10, 10), np.float32))


def test_refining_keeps_a_flat_field_flat_and_snaps_a_blurred_edge_to_the_frame() -> None:
    from caustic_ros.core.light_field import refined_gain

    rng = np.random.default_rng(1)
    seabed = rng.integers(60, 200, (40, 60, 3), dtype=np.uint8)  # textured, calm light
    assert np.allclose(refined_gain(seabed, np.ones((40, 60), np.float32)), 1.0, atol=1e-3)
    # A caustic line doubles the light of columns 28..31; the predicted field has it blurred.
    lit = np.full((40, 60), 1.0, np.float32)
    lit[:, 28:32] = 2.0
    frame = flattened(np.full((40, 60, 3), 100, np.uint8), 1.0 / lit)  # the frame as the camera saw it
    blurred = cv2.GaussianBlur(lit, (0, 0), 1.0)
    refined = refined_gain(frame, blurred)
    # The step moves onto the frame's own edge (between columns 27 and 28).
    step_refined, step_blurred = refined[:, 28] - refined[:, 27], blurred[:, 28] - blurred[:, 27]
    assert (step_refined > 1.3 * step_blurred).all()
    assert np.allclose(refined[:, :10], 1.0, atol=0.02) and np.allclose(refined[:, -10:], 1.0, atol=0.02)
