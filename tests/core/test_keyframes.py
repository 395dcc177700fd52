"""Ranking source keyframes by the caustic pixels they are predicted to see clean."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.core.correction import Keyframe
from caustic_ros.core.keyframes import plane_homography, rank_sources

CAMERA = CameraModel.create(320, 240, [300.0, 0, 160.0, 0, 300.0, 120.0, 0, 0, 1])


def _pose(x_m: float) -> np.ndarray:
    pose = np.eye(4)
    pose[0, 3] = x_m
    return pose


def _keyframe(mask: np.ndarray, x_m: float, stamp_s: float) -> Keyframe:
    return Keyframe(np.zeros((240, 320, 3), np.uint8), mask, stamp_s=stamp_s, camera=CAMERA, pose=_pose(x_m),
                    name=f"{stamp_s}")


def test_the_plane_homography_moves_pixels_by_the_parallax_of_the_plane() -> None:
    target, source = _keyframe(np.zeros((240, 320), np.uint8), 0.0, 1.0), _keyframe(np.zeros((240, 320), np.uint8),
                                                                                     0.1, 0.5)
    homography = plane_homography(target, source, depth_m=1.5)
    moved = cv2.perspectiveTransform(np.array([[[160.0, 120.0]]]), homography)[0, 0]
    # The source sits 0.1 m to the right: a point 1.5 m away appears 300 * 0.1 / 1.5 = 20 px further left.
    assert moved == pytest.approx([140.0, 120.0], abs=1e-6)
    with pytest.raises(ValueError, match="depth"):
        plane_homography(target, source, depth_m=0.0)


def test_the_source_whose_clean_pixels_cover_the_caustics_comes_first() -> None:
    caustic = np.zeros((240, 320), np.uint8)
    caustic[100:140, 100:220] = 255
    target = _keyframe(caustic, 0.0, 2.0)
    same_place = _keyframe(caustic, 0.0, 1.5)  # its caustics lie where the target's are
    moved_on = _keyframe(np.roll(caustic, 80, axis=0), 0.0, 1.0)  # the network has moved
    far = _keyframe(np.zeros_like(caustic), 5.0, 1.7)  # clean, but sees another patch of seabed
    ranks = rank_sources(target, [same_place, moved_on, far], depth_m=1.5)
    assert [rank.keyframe.name for rank in ranks] == ["1.0", "1.5"]  # far is out: no overlap
    assert ranks[0].clean_share == pytest.approx(1.0) and ranks[1].clean_share == pytest.approx(0.0)


def test_without_poses_or_depth_the_newest_candidate_comes_first() -> None:
    mask = np.zeros((240, 320), np.uint8)
    candidates = [_keyframe(mask, 0.0, stamp) for stamp in (0.5, 1.5, 1.0)]
    assert [r.keyframe.stamp_s for r in rank_sources(_keyframe(mask, 0.0, 2.0), candidates)] == [1.5, 1.0, 0.5]
