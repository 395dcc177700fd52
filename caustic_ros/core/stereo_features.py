"""Right-image points for left features of a calibrated stereo rig.

A synchronised rig sees the same caustics in both cameras at the same instant, so the
right image of a seabed point is found by following the left feature into the right
image with pyramidal Lucas–Kanade (forward–backward checked), then keeping only
correspondences that a rectified pair allows: the same rectified row within
``max_row_error_px`` and a positive disparity below ``max_disparity_px``. Right points
whose KLT support touches a caustic of the right mask are dropped like temporal tracks.

numpy/cv2 only.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from caustic_ros.core.camera_model import StereoCalibration
from caustic_ros.core.photometric import check_mask
from caustic_ros.core.features import (
    FeatureConfig,
    Features,
    prepare_image,
    support_radii,
    track_points_lk,
    tracks_return,
)
from caustic_ros.errors import GeometryError


@dataclasses.dataclass(frozen=True, eq=False)
class StereoFeatures:
    """Left features and where each one lies in the right image.

    Attributes:
        left: the left camera's features, ``N`` of them.
        right_points: ``(N, 2) float32`` raw right pixel coordinates, NaN where unmatched.
        disparities: ``(N,) float32`` rectified disparity ``u_left - u_right`` in pixels,
            NaN where unmatched; depth is ``fx' * baseline / disparity``.
        left_rectified, right_rectified: ``(N, 2) float64`` the matched points in the
            rectified pair's pixels (what the disparity was measured on), NaN where
            unmatched; None where not kept.
    """

    left: Features
    right_points: np.ndarray
    disparities: np.ndarray
    left_rectified: np.ndarray | None = None
    right_rectified: np.ndarray | None = None

    @property
    def matched(self) -> np.ndarray:
        """``(N,) bool``: True where a right point was found."""
        return np.isfinite(self.disparities)


def stereo_correspondences(left_image: np.ndarray, right_image: np.ndarray, left_features: Features,
                           calibration: StereoCalibration, *, left_mask: np.ndarray | None = None,
                           right_mask: np.ndarray | None = None,
                           config: FeatureConfig = FeatureConfig()) -> StereoFeatures:
    """Find each left feature in the right image of a calibrated pair.

    Args:
        left_image, right_image: ``(H, W)`` mono or ``(H, W, 3)`` BGR uint8, one instant.
        left_features: features of ``left_image`` (e.g. from a tracker).
        calibration: the rig (sizes must equal the images').
        left_mask, right_mask: ``(H, W) uint8`` caustic masks, 255 = caustic, or None.
        config: KLT window, forward–backward limit, margins, stereo limits.

    Returns:
        Right points and disparities, NaN where no consistent correspondence exists.

    Raises:
        GeometryError: images of different sizes, or not the calibration's size.
        ImageEncodingError, ConfigError: as :func:`~caustic_ros.core.features.prepare_image`.
    """
    # Both cameras see the same caustic light at the same instant, so nothing needs dividing
    # out; and a high-passed image leaves the coarse pyramid levels that large disparities
    # need without texture (measured: 4 of 250 features matched instead of 156).
    plain = dataclasses.replace(config, normalise=False)
    # Only the right image's caustics matter here (the left features are off the left
    # ones already): the left mask is checked for its size, not turned into distances.
    # The right one is only asked about the supports of the matches: no distance map either.
    left = prepare_image(left_image, None, plain)
    check_mask(left_mask, left.shape)
    right = prepare_image(right_image, right_mask, plain, distances=False)
    size = (calibration.left.height, calibration.left.width)
    if left.shape != right.shape or left.shape != size:
        msg = (f"stereo images {left.shape[1]}x{left.shape[0]} and {right.shape[1]}x{right.shape[0]} do not fit "
               f"the calibration's {size[1]}x{size[0]}")
        raise GeometryError(msg)
    count = len(left_features)
    right_points = np.full((count, 2), np.nan, np.float32)
    disparities = np.full(count, np.nan, np.float32)
    left_rectified = np.full((count, 2), np.nan)
    right_rectified = np.full((count, 2), np.nan)
    if count == 0:
        return StereoFeatures(left=left_features, right_points=right_points, disparities=disparities,
                              left_rectified=left_rectified, right_rectified=right_rectified)
    # Enough pyramid levels that the coarsest one sees the largest disparity inside its window.
    half_window = config.klt_window_px // 2
    levels = max(config.klt_levels, math.ceil(math.log2(max(config.max_disparity_px / half_window, 1.0))))
    points, ok = track_points_lk(left.grey, right.grey, left_features.points, window_px=config.klt_window_px,
                                 levels=levels)
    ok &= right.support_is_clean(points, support_radii(left_features.sizes, config))
    if ok.any():
        left_rect = calibration.left.rectify_points(left_features.points[ok].astype(np.float64))
        right_rect = calibration.right.rectify_points(points[ok].astype(np.float64))
        disparity = left_rect[:, 0] - right_rect[:, 0]
        row_error = np.abs(left_rect[:, 1] - right_rect[:, 1])
        good = (row_error <= config.max_row_error_px) & (disparity > 0) & (disparity <= config.max_disparity_px)
        # The forward-backward check last, on what the rig's geometry allows (its backward
        # tracks cost as much as the forward ones): the same matches as checking it first.
        candidates = np.zeros(count, bool)
        candidates[np.flatnonzero(ok)[good]] = True
        returned = tracks_return(left.grey, right.grey, left_features.points, points, candidates,
                                 window_px=config.klt_window_px, levels=levels, fb_max_px=config.fb_max_px)
        good &= returned[ok]
        index = np.flatnonzero(ok)[good]
        right_points[index] = points[index]
        disparities[index] = disparity[good].astype(np.float32)
        left_rectified[index] = left_rect[good]
        right_rectified[index] = right_rect[good]
    return StereoFeatures(left=left_features, right_points=right_points, disparities=disparities,
                          left_rectified=left_rectified, right_rectified=right_rectified)
