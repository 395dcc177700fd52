"""How well a frame's inliers constrain the pose: grid cells, hull and information against a spread frame."""

from __future__ import annotations

import numpy as np

from caustic_ros.core.camera_model import StereoCalibration
from caustic_ros.core.pose_degeneracy import (
    hull_share,
    occupied_cells,
    pose_constraint,
    spread_reference,
)
from caustic_ros.core.stereo_pose import RectifiedRig, stereo_information
from caustic_ros.synth.camera import PinholeCamera

WIDTH, HEIGHT = 640, 480


def _rig() -> RectifiedRig:
    camera = PinholeCamera.from_fov(WIDTH, HEIGHT)
    return RectifiedRig.from_calibration(StereoCalibration.create(camera.to_camera_model(),
                                                                  camera.to_camera_model(tx_m=0.12)))


def _points_seen_at(rig: RectifiedRig, uv: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """``(N, 3)`` points in the left optical frame that the rectified left camera sees at ``uv`` ``(N, 2)``."""
    k = rig.K
    rect = np.stack([(uv[:, 0] - k[0, 2]) / k[0, 0] * depth_m, (uv[:, 1] - k[1, 2]) / k[1, 1] * depth_m, depth_m],
                    axis=1)
    return rect @ rig.left_R


def test_cells_and_hull_measure_the_spread_over_the_image() -> None:
    corners = np.array([[0.0, 0.0], [639.0, 0.0], [0.0, 479.0], [639.0, 479.0]])
    assert occupied_cells(corners, WIDTH, HEIGHT) == 4
    assert hull_share(corners, WIDTH, HEIGHT) > 0.99
    patch = np.array([[10.0, 10.0], [70.0, 10.0], [10.0, 70.0], [70.0, 70.0], [40.0, 40.0]])  # one 80x80 cell
    assert occupied_cells(patch, WIDTH, HEIGHT) == 1
    np.testing.assert_allclose(hull_share(patch, WIDTH, HEIGHT), 60.0 * 60.0 / (WIDTH * HEIGHT))
    assert occupied_cells(np.zeros((0, 2)), WIDTH, HEIGHT) == 0 and hull_share(patch[:2], WIDTH, HEIGHT) == 0.0


def test_the_spread_reference_itself_has_every_share_one() -> None:
    rig = _rig()
    reference = spread_reference(rig, WIDTH, HEIGHT, 1.5, 48)
    u = (np.arange(8) + 0.5) * WIDTH / 8
    v = (np.arange(6) + 0.5) * HEIGHT / 6
    uv = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    constraint = pose_constraint(rig, reference, uv, np.full(48, 1.5), WIDTH, HEIGHT, min_cells=12,
                                 min_hull_share=0.1)
    np.testing.assert_allclose(constraint.ratios, 1.0, rtol=1e-6)
    assert constraint.cells == 48 and constraint.spread == 1.0


def test_a_patch_is_weak_in_one_direction_and_discounted_by_its_spread() -> None:
    rig = _rig()
    rng = np.random.default_rng(0)
    count = 200
    depth = rng.uniform(1.2, 1.8, count)
    everywhere = rng.uniform([0, 0], [WIDTH, HEIGHT], (count, 2))
    patch = rng.uniform([300, 200], [380, 280], (count, 2))
    spread_fit = pose_constraint(rig, stereo_information(rig, _points_seen_at(rig, everywhere, depth),
                                                         np.ones(count, bool)),
                                 everywhere, depth, WIDTH, HEIGHT, min_cells=12, min_hull_share=0.1)
    patch_fit = pose_constraint(rig, stereo_information(rig, _points_seen_at(rig, patch, depth), np.ones(count, bool)),
                                patch, depth, WIDTH, HEIGHT, min_cells=12, min_hull_share=0.1)
    assert spread_fit.weakest > 0.5 and spread_fit.spread == 1.0
    assert patch_fit.cells <= 4 and patch_fit.hull_share < 0.03
    np.testing.assert_allclose(patch_fit.spread, min(patch_fit.cells / 12, patch_fit.hull_share / 0.1))
    # Strong along the patch's own directions (as many landmarks), weak in one:
    assert patch_fit.ratios[-1] > 0.3 and patch_fit.ratios[0] < 0.05
    assert patch_fit.weakest < 0.02 * spread_fit.weakest
    # Left-only landmarks carry less than stereo ones.
    left_only = pose_constraint(rig, stereo_information(rig, _points_seen_at(rig, everywhere, depth),
                                                        np.zeros(count, bool)),
                                everywhere, depth, WIDTH, HEIGHT, min_cells=12, min_hull_share=0.1)
    assert left_only.weakest < spread_fit.weakest
