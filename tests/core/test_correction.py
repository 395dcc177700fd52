"""Keyframe correction on a rendered moving sequence: placement, the untouched guarantee, bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from caustic_ros.core.correction import CorrectionConfig, Keyframe, correct_keyframe, correct_pair, place_pixels
from caustic_ros.core.correction import _matches as correspondences
from caustic_ros.core.features import detect_prepared, prepare_image
from caustic_ros.errors import ConfigError, ImageEncodingError
from caustic_ros.evaluation.stereo_sequences import stereo_sequence


@pytest.fixture(scope="module")
def sequence():
    return stereo_sequence("pebbles", seconds=1.0, seed=3, rate_hz=10.0, size=(320, 240), seabed_texels=512)


def _keyframe(frame, camera, name: str, *, pose: bool = True) -> Keyframe:
    return Keyframe(frame.image, frame.mask, camera=camera, pose=frame.pose if pose else None, name=name)


def _true_source_pixels(target, source, camera) -> np.ndarray:
    """Where every target pixel's seabed point lies in the source, from depth and poses."""
    height, width = target.mask.shape
    columns, rows = np.meshgrid(np.arange(width), np.arange(height))
    rays = camera.undistort_points(np.stack([columns, rows], -1).reshape(-1, 2).astype(np.float64))
    depth = target.depth.reshape(-1, 1)
    points = np.hstack([rays * depth, depth])
    source_T_target = np.linalg.inv(source.pose) @ target.pose
    moved = points @ source_T_target[:3, :3].T + source_T_target[:3, 3]
    pixels, _ = cv2.projectPoints(moved.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, camera.D)
    return pixels.reshape(height, width, 2)


def test_disparity_places_caustic_pixels_where_the_seabed_point_is(sequence) -> None:
    camera = sequence.left_camera
    target_frame, source_frame = sequence.left_frame(10), sequence.left_frame(5)
    target = _keyframe(target_frame, camera, "t")
    source = _keyframe(source_frame, camera, "s")
    config = CorrectionConfig(geometry="rectified")
    features = config.feature_config()
    prepared = prepare_image(target.image, target.mask, features)
    points_target, points_source = correspondences(target, source, prepared, detect_prepared(prepared, features),
                                                   config)
    placement = place_pixels(target, source, points_target, points_source, config)
    error = np.linalg.norm(placement.coordinates - _true_source_pixels(target_frame, source_frame, camera), axis=-1)
    caustic = (target_frame.mask > 0) & np.isfinite(error)
    assert placement.geometry.kind == "rectified"
    assert np.median(error[caustic]) < 0.6
    assert np.mean(error[caustic] < 2.0) > 0.85
    # Without the disparity (the paper's released code) pixels land further off.
    flat = place_pixels(target, source, points_target, points_source,
                        CorrectionConfig(geometry="rectified", use_disparity=False))
    flat_error = np.linalg.norm(flat.coordinates - _true_source_pixels(target_frame, source_frame, camera), axis=-1)
    assert np.median(flat_error[caustic]) > np.median(error[caustic])


def test_only_caustic_pixels_change_and_the_caustic_light_goes(sequence) -> None:
    camera = sequence.left_camera
    target_frame = sequence.left_frame(10)
    result = correct_keyframe(_keyframe(target_frame, camera, "t"), [_keyframe(sequence.left_frame(5), camera, "s")],
                              CorrectionConfig(margin_px=0, geometry="rectified"))
    changed = (result.corrected != target_frame.image).any(axis=-1)
    replaced = result.correction_mask > 0
    assert result.sources[0].filled > 0 and not result.sources[0].rejected
    assert not (changed & ~replaced).any()  # bit-identical outside the correction mask
    assert not (replaced & (target_frame.mask == 0)).any()  # margin 0: only masked pixels
    grey = cv2.cvtColor(result.corrected, cv2.COLOR_BGR2GRAY).astype(np.float32)
    before = cv2.cvtColor(target_frame.image, cv2.COLOR_BGR2GRAY).astype(np.float32)
    reference = cv2.cvtColor(target_frame.reference, cv2.COLOR_BGR2GRAY).astype(np.float32)
    caustic = target_frame.mask > 0
    residual_before = np.mean(before[caustic] > 1.25 * reference[caustic])
    residual_after = np.mean(grey[caustic] > 1.25 * reference[caustic])
    assert residual_after < 0.5 * residual_before
    assert result.rectified_corrected is not None and result.disparity is not None
    assert np.count_nonzero(result.residual_mask & ~target_frame.mask) == 0


def test_a_pair_is_corrected_both_ways_and_a_hopeless_source_is_reported(sequence) -> None:
    camera = sequence.left_camera
    first = _keyframe(sequence.left_frame(10), camera, "a", pose=False)
    second = _keyframe(sequence.left_frame(5), camera, "b", pose=False)
    one, other = correct_pair(first, second)
    assert one.replaced > 0 and other.replaced > 0
    blank = Keyframe(np.full_like(first.image, 90), np.zeros_like(first.mask), camera=camera, name="blank")
    result = correct_keyframe(first, [blank])
    assert result.replaced == 0
    assert result.sources[0].rejected.startswith("only ")
    assert np.array_equal(result.corrected, first.image)
    assert np.array_equal(result.residual_mask > 0, first.mask > 0)


def test_mismatched_images_masks_and_settings_are_refused(sequence) -> None:
    frame = sequence.left_frame(0)
    with pytest.raises(ImageEncodingError, match="mask"):
        Keyframe(frame.image, frame.mask[:-1])
    with pytest.raises(ImageEncodingError, match="camera model"):
        Keyframe(frame.image[:-2], frame.mask[:-2], camera=sequence.left_camera)
    with pytest.raises(ImageEncodingError, match="must be"):
        Keyframe(frame.image.astype(np.float32), frame.mask)
    with pytest.raises(ConfigError, match="geometry"):
        CorrectionConfig(geometry="magic")
    with pytest.raises(ConfigError, match="descriptor matching"):
        CorrectionConfig(matching="descriptor", detector="shi_tomasi")


def _identity_pair(width: int, height: int, shift: float) -> "PairGeometry":
    """A rectified pair whose canvas is the target itself and the source the canvas shifted by ``shift`` px."""
    from caustic_ros.core.rectification import PairGeometry

    columns, rows = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    grid = np.stack([columns, rows], axis=-1)
    shifted = grid.copy()
    shifted[..., 0] += shift  # source raw x = rectified x + shift
    back = grid.copy()
    back[..., 0] -= shift
    return PairGeometry(kind="rectified", method="uncalibrated", target_size=(width, height),
                        source_size=(width, height), inliers=100, rectified_size=(width, height), target_map=grid,
                        source_map=shifted, target_inverse=grid, source_inverse=back)


def test_the_replacement_equations_on_a_hand_built_disparity() -> None:
    from caustic_ros.core.correction import source_pixels

    geometry = _identity_pair(40, 30, shift=3.0)
    # A seabed sloping away row by row: whole-pixel disparities from 2 to 11.
    disparity = np.repeat((2 + np.arange(30) // 3).astype(np.float32)[:, None], 40, axis=1)
    disparity[10:14, 20:25] = np.nan  # nothing known there
    placed = source_pixels(geometry, disparity)
    columns = np.arange(40, dtype=np.float32)[None, :].repeat(30, axis=0)
    rows = np.arange(30, dtype=np.float32)[:, None].repeat(40, axis=1)
    known = np.isfinite(disparity)
    assert np.isnan(placed[~known]).all()
    known &= columns - np.nan_to_num(disparity) >= 0  # seabed points the source's canvas holds
    # Eq. 1, from the target: x_source = x_target - d on the rectified rows, then the source's table (+3 px).
    assert np.allclose(placed[..., 0][known], (columns - disparity + 3.0)[known], atol=1e-4)
    assert np.allclose(placed[..., 1][known], rows[known], atol=1e-4)
    # Eq. 2, from the source: its disparities (x_source - x_target = -d, at x_target - d) lead back.
    source_disparity = np.full((30, 40), np.nan, np.float32)
    for row, column in zip(*np.nonzero(known)):
        d = disparity[row, column]
        if column - d >= 0:
            source_disparity[row, int(column - d)] = -d
    back = source_pixels(geometry.swapped(), source_disparity)
    for row, column in zip(*np.nonzero(known)):
        source_column = int(column - disparity[row, column] + 3)  # the source's raw pixel of that seabed point
        if 0 <= source_column - 3 and source_column < 40:
            assert back[row, source_column] == pytest.approx([column, row], abs=1e-4)
    # Without the disparity (the released code) every pixel keeps its rectified column.
    assert np.allclose(source_pixels(geometry, None)[..., 0], columns + 3.0)
