"""Semi-global matching of a rectified pair and the 8-direction gap fill."""

from __future__ import annotations

import numpy as np
import pytest

from caustic_ros.core.disparity import DisparityConfig, fill_gaps_8_directions, rectified_disparity
from caustic_ros.errors import ConfigError, ImageEncodingError


def test_a_gap_pixel_takes_the_median_of_its_8_neighbours_in_line() -> None:
    values = np.arange(25, dtype=np.float32).reshape(5, 5)
    values[2, 2] = np.nan
    # Left 11, right 13, up 7, down 17, and the four diagonals 6, 8, 16, 18.
    assert fill_gaps_8_directions(values)[2, 2] == pytest.approx(np.median([11, 13, 7, 17, 6, 8, 16, 18]))


def test_the_fill_keeps_valid_disparities_and_a_step_at_an_object_border() -> None:
    values = np.full((40, 40), 5.0, np.float32)
    values[:, 20:] = 12.0
    values[10:30, 14:18] = np.nan  # a gap on the near side of the step
    filled = fill_gaps_8_directions(values)
    assert np.isfinite(filled).all()
    assert np.array_equal(filled[~np.isnan(values)], values[~np.isnan(values)])
    assert np.all(filled[10:30, 14:18] == 5.0)  # the median does not smear the far side in


def test_a_map_with_no_valid_pixel_stays_unknown() -> None:
    assert np.isnan(fill_gaps_8_directions(np.full((4, 4), np.nan, np.float32))).all()


def _textured_pair(shift: int, gain: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    texture = rng.uniform(20, 200, size=(120, 200)).astype(np.float32)
    texture = np.repeat(np.repeat(texture, 2, axis=0), 2, axis=1)[:120, :200]  # 2 px grain
    left = texture[:, shift:]
    right = texture[:, :-shift]
    # The second view is lit differently, as a keyframe of another moment is.
    light = 1.0 + (gain - 1.0) * np.linspace(0, 1, right.shape[1])[None, :]
    return left.clip(0, 255).astype(np.uint8), (right * light).clip(0, 255).astype(np.uint8)


def test_a_constant_shift_is_found_under_different_light() -> None:
    left, right = _textured_pair(shift=9, gain=1.6)
    # left(x) = texture(x + 9) = right(x + 9): x_left - x_right = -9.
    result = rectified_disparity(left, right, disparity_range=(-12.0, -6.0))
    inner = result.left[10:-10, 30:-30]
    assert np.nanmedian(inner) == pytest.approx(-9.0, abs=0.25)
    assert np.mean(np.abs(inner + 9.0) < 1.0) > 0.9


def test_invalid_pixels_are_filled_from_their_neighbours() -> None:
    left, right = _textured_pair(shift=9, gain=1.0)
    invalid = np.zeros(left.shape, bool)
    invalid[40:70, 60:100] = True  # a caustic blob of the left view
    result = rectified_disparity(left, right, disparity_range=(-12.0, -6.0), left_invalid=invalid)
    assert not result.left_matched[invalid].any()
    assert np.nanmedian(result.left[invalid]) == pytest.approx(-9.0, abs=0.25)


def test_bad_inputs_are_refused() -> None:
    left, right = _textured_pair(shift=9, gain=1.0)
    with pytest.raises(ImageEncodingError, match="differ in size"):
        rectified_disparity(left, right[:, :-1], disparity_range=(-12.0, -6.0))
    with pytest.raises(ImageEncodingError, match="invalid mask"):
        rectified_disparity(left, right, disparity_range=(-12.0, -6.0), left_invalid=np.zeros((3, 3), bool))
    with pytest.raises(ConfigError, match="P1 must be > 0 and below P2"):
        DisparityConfig(p1=400, p2=100)


def test_the_rank_transform_ignores_any_monotonic_change_of_light() -> None:
    from caustic_ros.core.disparity import rank_transform

    rng = np.random.default_rng(1)
    grey = rng.permutation(np.arange(64 * 48) % 200).reshape(48, 64).astype(np.uint8) + 20
    brighter = (grey.astype(np.float32) * 1.1 + 5).astype(np.uint8)  # brighter, and still strictly monotonic
    assert np.array_equal(rank_transform(grey)[3:-3, 3:-3], rank_transform(brighter)[3:-3, 3:-3])
    assert rank_transform(np.full((10, 10), 7, np.uint8)).max() == 0
