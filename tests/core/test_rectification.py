"""Rectification of two views with known geometry, and pairs that cannot be rectified."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.core.rectification import pair_geometry, rectify_calibrated, rectify_uncalibrated
from caustic_ros.errors import GeometryError

K = np.array([[400.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]])
SIZE = (640, 480)


def _two_view_scene(translation: np.ndarray, count: int = 300, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of random seabed points (1.2-2 m away, with relief) in a target and a moved source camera."""
    rng = np.random.default_rng(seed)
    pixels = rng.uniform([20, 20], [620, 460], size=(count, 2))
    depth = rng.uniform(1.2, 2.0, size=count)
    rays = np.linalg.solve(K, np.hstack([pixels, np.ones((count, 1))]).T).T
    points = rays * depth[:, None]  # (N, 3) in the target frame
    rotation, _ = cv2.Rodrigues(np.array([0.02, -0.01, 0.03]))
    moved = points @ rotation.T + translation
    projected = moved @ K.T
    source = projected[:, :2] / projected[:, 2:3]
    return pixels.astype(np.float32), source.astype(np.float32)


def test_uncalibrated_rectification_puts_matches_on_one_row() -> None:
    target, source = _two_view_scene(np.array([0.15, 0.02, 0.0]))
    fundamental, _ = cv2.findFundamentalMat(target, source, cv2.FM_8POINT)
    geometry = rectify_uncalibrated(fundamental, target, source, SIZE, SIZE)
    rows_target = cv2.remap(geometry.target_inverse, target[:, 0], target[:, 1], cv2.INTER_LINEAR)
    rows_source = cv2.remap(geometry.source_inverse, source[:, 0], source[:, 1], cv2.INTER_LINEAR)
    assert geometry.kind == "rectified"
    assert geometry.row_error_px < 0.5
    assert np.median(np.abs(rows_target[..., 1] - rows_source[..., 1])) < 0.5
    # The forward and inverse tables undo each other.
    back = cv2.remap(geometry.target_map, rows_target[..., 0].reshape(1, -1), rows_target[..., 1].reshape(1, -1),
                     cv2.INTER_LINEAR).reshape(-1, 2)
    assert np.median(np.linalg.norm(back - target, axis=1)) < 0.05


def test_calibrated_rectification_with_a_known_pose_aligns_rows_for_a_vertical_baseline() -> None:
    camera = CameraModel.create(*SIZE, K.ravel())
    translation = np.array([0.01, -0.12, 0.005])  # the rig moved along the image's rows
    target, source = _two_view_scene(translation)
    rotation, _ = cv2.Rodrigues(np.array([0.02, -0.01, 0.03]))
    geometry = rectify_calibrated(camera, camera, rotation, translation, target, source)
    assert geometry.method == "calibrated"
    assert geometry.row_error_px < 0.1
    low, high = geometry.disparity_range
    assert high - low < 120


def test_forward_motion_is_refused_with_the_reason() -> None:
    target, source = _two_view_scene(np.array([0.0, 0.0, 0.2]))
    fundamental, _ = cv2.findFundamentalMat(target, source, cv2.FM_8POINT)
    with pytest.raises(GeometryError, match="forward motion"):
        rectify_uncalibrated(fundamental, target, source, SIZE, SIZE)
    camera = CameraModel.create(*SIZE, K.ravel())
    rotation, _ = cv2.Rodrigues(np.array([0.02, -0.01, 0.03]))
    with pytest.raises(GeometryError, match="forward motion"):
        rectify_calibrated(camera, camera, rotation, np.array([0.0, 0.0, 0.2]), target, source)


def test_too_few_matches_are_refused() -> None:
    target, source = _two_view_scene(np.array([0.15, 0.0, 0.0]), count=10)
    with pytest.raises(GeometryError, match="only 10 matches"):
        pair_geometry(target, source, SIZE, SIZE)


def test_a_hovering_camera_gets_a_homography() -> None:
    target, source = _two_view_scene(np.zeros(3))  # rotation only: no parallax at all
    geometry = pair_geometry(target, source, SIZE, SIZE)
    assert geometry.kind == "homography"
    coordinates = geometry.source_coordinates()
    placed = coordinates[np.rint(target[:, 1]).astype(int), np.rint(target[:, 0]).astype(int)]
    rounded = np.rint(target) - target  # the table is sampled at whole pixels
    assert np.median(np.linalg.norm(placed - source - rounded, axis=1)) < 1.0
