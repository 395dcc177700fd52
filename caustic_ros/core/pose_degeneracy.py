"""How well one frame's inliers constrain the rig's pose: spread over the image and conditioning.

A pose fit on inliers bunched in one part of the image is weak in some directions: the
classic case is a sideways translation and a turn about the image's vertical axis, which
move a small patch of the image alike (the bas-relief ambiguity); the Gauss-Newton
information ``J^T J`` then has a small eigenvalue. The information is compared with a
reference, the information the same number of landmarks would give spread evenly over
the image at the same depth and seen by both cameras: the generalised eigenvalues of the
pair (``I v = lambda I_ref v``) say, direction by direction, which share of a spread
frame's information the fit carries. They need no units and no scale between metres and
radians; a well-spread frame has all of them about 0.5 or above (features missing in
some cells, or seen by the left camera only, lower them; relief raises them).

The spread of the inliers over the image (cells of a grid, area of their convex hull)
discounts that share: a fit resting on a few patches of the scene cannot outvote an
object that moves or an error its neighbouring features share, however well its
geometry conditions the normal equations.

:class:`~caustic_ros.core.stereo_odometry.StereoOdometry` calls a fit degenerate when its
inliers fill too few cells, bunch, or its discounted weakest share is small, and says why.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from caustic_ros.core.stereo_pose import RectifiedRig, stereo_information

#: The grid the spread is counted on, as the feature detector buckets its corners.
GRID_COLUMNS = 8
GRID_ROWS = 6


@dataclasses.dataclass(frozen=True, eq=False)
class PoseConstraint:
    """How well one fit constrains the pose.

    Attributes:
        cells: grid cells (of ``GRID_COLUMNS x GRID_ROWS``) holding at least one inlier.
        hull_share: area of the inliers' convex hull over the image's area, 0..1.
        spread: the spread's discount, ``min(1, cells / min_cells, hull_share / min_hull_share)``.
        ratios: ``(6,)`` ascending generalised eigenvalues of the fit's information against
            the spread reference: each direction's share of a spread frame's information.
    """

    cells: int
    hull_share: float
    spread: float
    ratios: np.ndarray

    @property
    def weakest(self) -> float:
        """The smallest share, discounted by the spread: ``spread * ratios[0]``."""
        return float(self.spread * self.ratios[0])


def occupied_cells(uv: np.ndarray, width: int, height: int) -> int:
    """Cells of the ``GRID_COLUMNS x GRID_ROWS`` grid over a ``width x height`` image holding a point of ``uv`` ``(N, 2)``."""
    if uv.shape[0] == 0:
        return 0
    column = np.clip((uv[:, 0] * GRID_COLUMNS / width).astype(np.int64), 0, GRID_COLUMNS - 1)
    row = np.clip((uv[:, 1] * GRID_ROWS / height).astype(np.int64), 0, GRID_ROWS - 1)
    return int(np.unique(row * GRID_COLUMNS + column).size)


def hull_share(uv: np.ndarray, width: int, height: int) -> float:
    """Area of the convex hull of ``uv`` ``(N, 2)`` over the image's area (0 for fewer than three points)."""
    if uv.shape[0] < 3:
        return 0.0
    hull = cv2.convexHull(np.ascontiguousarray(uv, dtype=np.float32).reshape(-1, 1, 2))
    return float(min(cv2.contourArea(hull) / (width * height), 1.0))


def spread_reference(rig: RectifiedRig, width: int, height: int, depth_m: float, landmarks: int) -> np.ndarray:
    """``(6, 6)`` information of ``landmarks`` seen by both cameras, spread over the image at ``depth_m``.

    The landmarks stand at the centres of the grid's cells of the rectified image, in a
    plane ``depth_m`` in front of the rectified left camera; the information is scaled to
    ``landmarks`` of them.
    """
    k = rig.K
    u = (np.arange(GRID_COLUMNS) + 0.5) * width / GRID_COLUMNS
    v = (np.arange(GRID_ROWS) + 0.5) * height / GRID_ROWS
    uu, vv = np.meshgrid(u, v)
    rect = np.stack([(uu.ravel() - k[0, 2]) / k[0, 0] * depth_m, (vv.ravel() - k[1, 2]) / k[1, 1] * depth_m,
                     np.full(uu.size, depth_m)], axis=1)  # (cells, 3) in the rectified left frame
    camera_points = rect @ rig.left_R  # back into the left optical frame
    information = stereo_information(rig, camera_points, np.ones(camera_points.shape[0], bool))
    return information * (landmarks / camera_points.shape[0])


def pose_constraint(rig: RectifiedRig, information: np.ndarray, inlier_uv: np.ndarray, inlier_depth_m: np.ndarray,
                    width: int, height: int, *, min_cells: int, min_hull_share: float) -> PoseConstraint:
    """Measure how well a fit constrains the pose.

    Args:
        rig: rectified geometry.
        information: ``(6, 6)`` the fit's ``J^T J`` over its inliers (no noise scaling).
        inlier_uv: ``(M, 2)`` raw left pixels of the inliers.
        inlier_depth_m: ``(M,)`` their depths in the camera frame.
        width, height: the image's size.
        min_cells: fewest occupied cells with no discount.
        min_hull_share: smallest hull share with no discount.

    Returns:
        The constraint (ratios of a singular reference are not expected: the reference
        has every landmark in both cameras over the whole image).
    """
    cells = occupied_cells(inlier_uv, width, height)
    share = hull_share(inlier_uv, width, height)
    spread = min(1.0, cells / min_cells, share / min_hull_share)
    depth = float(np.median(inlier_depth_m))
    reference = spread_reference(rig, width, height, depth, inlier_uv.shape[0])
    inverse_lower = np.linalg.inv(np.linalg.cholesky(reference))  # reference = L L^T
    whitened = inverse_lower @ information @ inverse_lower.T
    ratios = np.linalg.eigvalsh(0.5 * (whitened + whitened.T))
    return PoseConstraint(cells=cells, hull_share=share, spread=spread, ratios=np.maximum(ratios, 0.0))
