"""Pose of a calibrated stereo rig from known landmarks: robust hypotheses and refinement.

Two hypothesis generators, both scored by MSAC (Torr & Zisserman 2000) on the stereo
reprojection error:

* ``stereo_3point`` (default): three landmarks triangulated in the current frame and the
  same three in the map give a rigid motion in closed form (Arun et al. 1987, Umeyama
  1991), vectorised over all hypotheses at once, as in StereoScan (Geiger et al. 2011).
* ``opencv_pnp``: ``cv2.solvePnPRansac`` with EPnP (Lepetit et al. 2009) on the left image
  only; on opencv-python 4.12 it measured 7-16 ms for 300 points against under 1 ms on
  OpenCV 4.6, too slow for the frame budget, so it is the alternative.

The best hypothesis is refined by Gauss-Newton on the left and right reprojection errors
in the rectified images with a Huber weight (Hartley & Zisserman, App. 6), re-selecting
inliers once (LO-RANSAC, Chum et al. 2003). The covariance is the Gauss-Newton one,
``sigma^2 (J^T J)^-1``, so it grows as inliers become fewer or worse spread.

Pose convention: ``camera_T_odom`` maps landmarks in the odom frame to the left optical
frame (x right, y down, z forward); the update is ``R <- Exp(phi) R, t <- Exp(phi) t + rho``
for the increment ``(rho, phi)``.
"""

from __future__ import annotations

import dataclasses
import enum

import cv2
import numpy as np

from caustic_ros.core.camera_model import StereoCalibration
from caustic_ros.core.rigid_motion import (
    rotation_from_rotvec,
    rotvec_from_rotation,
    transform_from_rotation_translation,
)

_MIN_DEPTH_M = 1e-3  # a landmark closer than this to the camera plane cannot be projected


class HypothesisMethod(str, enum.Enum):
    """How RANSAC draws pose hypotheses."""

    STEREO_3POINT = "stereo_3point"
    OPENCV_PNP = "opencv_pnp"


@dataclasses.dataclass(frozen=True, eq=False)
class RectifiedRig:
    """What projection into the rectified pair needs, taken once from a calibration.

    Attributes:
        K: ``(3, 3)`` rectified intrinsics shared by both cameras.
        left_R: ``(3, 3)`` rotation from the left optical frame to the rectified frame.
        baseline_m: distance between the optical centres along the rectified x axis.
    """

    K: np.ndarray  # noqa: N815 - the conventional name of the intrinsic matrix
    left_R: np.ndarray  # noqa: N815
    baseline_m: float

    @classmethod
    def from_calibration(cls, calibration: StereoCalibration) -> RectifiedRig:
        """The rectified geometry of ``calibration``."""
        return cls(K=np.array(calibration.rectified_K), left_R=np.array(calibration.left.R),
                   baseline_m=float(calibration.baseline_m))


@dataclasses.dataclass(frozen=True, eq=False)
class StereoPoseFit:
    """A refined rig pose.

    Attributes:
        camera_T_odom: ``(4, 4) float64`` odom -> left optical frame.
        inliers: ``(M,) bool`` landmarks whose left observation, and right one where the
            frame has a stereo match, lie within the inlier gate after refinement.
        stereo_conflicts: ``(M,) bool`` landmarks whose left observation agrees but whose
            right one does not: either this frame's stereo match or the landmark's depth
            is wrong, and one frame cannot tell which.
        covariance: ``(6, 6) float64`` of the increment ``(rho, phi)`` of ``camera_T_odom``
            (translation first), ``sigma^2 (J^T J)^-1`` over the inliers.
        sigma_px: the pixel noise used in ``covariance``: the larger of the configured
            floor and the inliers' residual RMS.
        information: ``(6, 6) float64`` ``J^T J`` over the inliers (squared pixels per
            squared unit of the increment): ``covariance = sigma_px^2 information^-1``.
    """

    camera_T_odom: np.ndarray  # noqa: N815
    inliers: np.ndarray
    stereo_conflicts: np.ndarray
    covariance: np.ndarray
    sigma_px: float
    information: np.ndarray

    @property
    def inlier_count(self) -> int:
        """Number of inliers."""
        return int(np.count_nonzero(self.inliers))


def _project(rig: RectifiedRig, points_rect: np.ndarray) -> np.ndarray:
    """``(..., 2)`` rectified pixels of ``(..., 3)`` points in the rectified left frame."""
    k = rig.K
    z = np.maximum(points_rect[..., 2], _MIN_DEPTH_M)
    u = k[0, 0] * points_rect[..., 0] / z + k[0, 2]
    v = k[1, 1] * points_rect[..., 1] / z + k[1, 2]
    return np.stack([u, v], axis=-1)


def stereo_reprojection_errors(rig: RectifiedRig, rotations: np.ndarray, translations: np.ndarray,
                               points_odom: np.ndarray, left_rect: np.ndarray, right_rect: np.ndarray) -> np.ndarray:
    """Reprojection error of landmarks under candidate poses, the worse of the two cameras.

    Args:
        rig: rectified geometry.
        rotations: ``(H, 3, 3)`` camera_R_odom of ``H`` hypotheses.
        translations: ``(H, 3)`` camera_t_odom.
        points_odom: ``(M, 3)`` landmarks in the odom frame.
        left_rect: ``(M, 2)`` rectified left observations.
        right_rect: ``(M, 2)`` rectified right observations, NaN rows: left only.

    Returns:
        ``(H, M) float64`` pixels; ``inf`` for a landmark behind the camera.
    """
    left_error, right_error = _camera_errors(rig, rotations, translations, points_odom, left_rect, right_rect)
    return np.where(np.isnan(right_error), left_error, np.maximum(left_error, right_error))


def _camera_errors(rig: RectifiedRig, rotations: np.ndarray, translations: np.ndarray, points_odom: np.ndarray,
                   left_rect: np.ndarray, right_rect: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left and right reprojection errors ``(H, M)`` each (right NaN without a match, inf behind the camera)."""
    # (H, M, 3) in the rectified left frame: one product with left_R R per hypothesis.
    rect = points_odom @ np.matmul(rig.left_R, rotations).transpose(0, 2, 1) + (translations @ rig.left_R.T)[:, None]
    in_front = rect[..., 2] > _MIN_DEPTH_M
    left_error = np.sqrt(np.sum((_project(rig, rect) - left_rect) ** 2, axis=-1))
    rect[..., 0] -= rig.baseline_m
    right_error = np.sqrt(np.sum((_project(rig, rect) - right_rect) ** 2, axis=-1))
    return np.where(in_front, left_error, np.inf), np.where(in_front | np.isnan(right_error), right_error, np.inf)


def rigid_motions_from_triplets(points_odom: np.ndarray, points_camera: np.ndarray,
                                samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form rigid motions ``p_camera = R p_odom + t`` from point triplets.

    Arun, Huang & Blostein (1987) / Umeyama (1991) without scale: SVD of the centred
    cross-covariance, with the reflection fix.

    Args:
        points_odom: ``(M, 3)`` landmarks in the odom frame.
        points_camera: ``(M, 3)`` the same landmarks triangulated in the camera frame.
        samples: ``(H, 3) int`` indices of each hypothesis' triplet.

    Returns:
        ``(H, 3, 3)`` rotations and ``(H, 3)`` translations.
    """
    source = points_odom[samples]  # (H, 3, 3): hypothesis, point, xyz
    target = points_camera[samples]
    source_centre = source.mean(axis=1)
    target_centre = target.mean(axis=1)
    cross = np.einsum("hpi,hpj->hij", target - target_centre[:, None], source - source_centre[:, None])  # (H, 3, 3)
    u, _, vt = np.linalg.svd(cross)
    sign = np.sign(np.linalg.det(u @ vt))
    sign[sign == 0] = 1.0
    u[:, :, 2] *= sign[:, None]
    rotations = u @ vt
    translations = target_centre - np.einsum("hij,hj->hi", rotations, source_centre)
    return rotations, translations


def _distinct_triplets(rng: np.random.Generator, candidates: np.ndarray, count: int) -> np.ndarray:
    """``(<= count, 3)`` index triplets into ``candidates``, three distinct entries each."""
    draws = candidates[rng.integers(0, candidates.size, size=(count, 3))]
    distinct = (draws[:, 0] != draws[:, 1]) & (draws[:, 0] != draws[:, 2]) & (draws[:, 1] != draws[:, 2])
    return draws[distinct]


def _msac_cost(errors: np.ndarray, gate_px: float) -> np.ndarray:
    return np.minimum(errors, gate_px) ** 2


def hypothesise_pose(rig: RectifiedRig, points_odom: np.ndarray, points_camera: np.ndarray, left_rect: np.ndarray,
                     right_rect: np.ndarray, left_undistorted_px: np.ndarray, left_K: np.ndarray,  # noqa: N803
                     prior_camera_T_odom: np.ndarray, *, method: HypothesisMethod, iterations: int, gate_px: float,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
    """The best RANSAC pose hypothesis and its inliers.

    The prior (a constant-velocity prediction) competes as one more hypothesis, so a
    frame whose stereo points are too few for triplets can still be tracked.

    Args:
        rig: rectified geometry.
        points_odom: ``(M, 3)`` map landmarks.
        points_camera: ``(M, 3)`` the same features triangulated in this frame, NaN rows
            without stereo.
        left_rect, right_rect: ``(M, 2)`` rectified observations (right NaN: none).
        left_undistorted_px: ``(M, 2)`` undistorted left pixels (for ``opencv_pnp``).
        left_K: ``(3, 3)`` left intrinsics (for ``opencv_pnp``).
        prior_camera_T_odom: ``(4, 4)`` predicted pose.
        method: hypothesis generator.
        iterations: hypotheses drawn.
        gate_px: inlier threshold on the reprojection error.
        rng: random source of the samples.

    Returns:
        ``(camera_T_odom (4, 4), inliers (M,) bool)``, or None when no hypothesis has
        three inliers.
    """
    rotations = [prior_camera_T_odom[None, :3, :3]]
    translations = [prior_camera_T_odom[None, :3, 3]]
    if method is HypothesisMethod.STEREO_3POINT:
        with_stereo = np.flatnonzero(~np.isnan(points_camera[:, 0]))
        if with_stereo.size >= 3:
            samples = _distinct_triplets(rng, with_stereo, iterations)
            sample_rotations, sample_translations = rigid_motions_from_triplets(points_odom, points_camera, samples)
            rotations.append(sample_rotations)
            translations.append(sample_translations)
    elif points_odom.shape[0] >= 6:
        rotvec = rotvec_from_rotation(prior_camera_T_odom[:3, :3]).reshape(3, 1)
        tvec = prior_camera_T_odom[:3, 3].reshape(3, 1).copy()
        try:
            found, rotvec, tvec, _ = cv2.solvePnPRansac(
                points_odom.reshape(-1, 1, 3), left_undistorted_px.reshape(-1, 1, 2), left_K, None, rotvec, tvec,
                useExtrinsicGuess=False, iterationsCount=iterations, reprojectionError=gate_px, confidence=0.999,
                flags=cv2.SOLVEPNP_EPNP)
        except cv2.error:
            found = False
        if found and np.all(np.isfinite(rotvec)) and np.all(np.isfinite(tvec)):
            rotations.append(rotation_from_rotvec(rotvec.ravel())[None])
            translations.append(tvec.reshape(1, 3))
    all_rotations = np.concatenate(rotations)
    all_translations = np.concatenate(translations)
    errors = stereo_reprojection_errors(rig, all_rotations, all_translations, points_odom, left_rect, right_rect)
    best = int(np.argmin(_msac_cost(errors, gate_px).sum(axis=1)))
    inliers = errors[best] <= gate_px
    if np.count_nonzero(inliers) < 3:
        return None
    return transform_from_rotation_translation(all_rotations[best], all_translations[best]), inliers


def _jacobians(rig: RectifiedRig, camera_points: np.ndarray,
               right_offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Predicted rectified pixels ``(M, 2)`` and their Jacobians ``(M, 2, 6)`` w.r.t. ``(rho, phi)``."""
    rect = camera_points @ rig.left_R.T
    rect[:, 0] -= right_offset
    depth = np.maximum(rect[:, 2], _MIN_DEPTH_M)
    fx, fy = rig.K[0, 0], rig.K[1, 1]
    d_pixel = np.zeros((camera_points.shape[0], 2, 3))  # pinhole projection Jacobian d(u, v) / d rect
    d_pixel[:, 0, 0] = fx / depth
    d_pixel[:, 0, 2] = -fx * rect[:, 0] / depth**2
    d_pixel[:, 1, 1] = fy / depth
    d_pixel[:, 1, 2] = -fy * rect[:, 1] / depth**2
    d_camera = d_pixel @ rig.left_R  # (M, 2, 3): d(u, v) / d p_camera
    jacobians = np.empty((camera_points.shape[0], 2, 6))
    # d p_camera / d(rho, phi) = [I, -[p]x], and a row a times -[p]x is p x a.
    jacobians[:, :, :3] = d_camera
    x, y, z = (camera_points[:, axis, None] for axis in range(3))  # (M, 1) each, broadcast over u and v
    a, b, c = d_camera[:, :, 0], d_camera[:, :, 1], d_camera[:, :, 2]
    jacobians[:, :, 3] = y * c - z * b
    jacobians[:, :, 4] = z * a - x * c
    jacobians[:, :, 5] = x * b - y * a
    return _project(rig, rect), jacobians


def stereo_information(rig: RectifiedRig, camera_points: np.ndarray, has_right: np.ndarray) -> np.ndarray:
    """``(6, 6)`` ``J^T J`` of the rectified reprojections of landmarks with respect to ``(rho, phi)``.

    Args:
        rig: rectified geometry.
        camera_points: ``(M, 3)`` landmarks in the left optical frame.
        has_right: ``(M,) bool`` the landmarks also observed in the right image.
    """
    _, left_jac = _jacobians(rig, camera_points, 0.0)
    _, right_jac = _jacobians(rig, camera_points[has_right], rig.baseline_m)
    rows = np.concatenate([left_jac, right_jac]).reshape(-1, 6)
    return rows.T @ rows


def _residuals_and_jacobians(rig: RectifiedRig, camera_T_odom: np.ndarray, points_odom: np.ndarray,  # noqa: N803
                             left_rect: np.ndarray, right_rect: np.ndarray,
                             has_right: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stacked residuals ``(K, 2)``, Jacobians ``(K, 2, 6)`` and landmark index ``(K,)``, left rows then right."""
    camera_points = points_odom @ camera_T_odom[:3, :3].T + camera_T_odom[:3, 3]
    left_pred, left_jac = _jacobians(rig, camera_points, 0.0)
    right_pred, right_jac = _jacobians(rig, camera_points[has_right], rig.baseline_m)
    residuals = np.concatenate([left_pred - left_rect, right_pred - right_rect[has_right]])
    jacobians = np.concatenate([left_jac, right_jac])
    owner = np.concatenate([np.arange(points_odom.shape[0]), np.flatnonzero(has_right)])
    return residuals, jacobians, owner


def _gauss_newton(rig: RectifiedRig, camera_T_odom: np.ndarray, points_odom: np.ndarray,  # noqa: N803
                  left_rect: np.ndarray, right_rect: np.ndarray, has_right: np.ndarray, *, huber_px: float,
                  iterations: int) -> np.ndarray | None:
    """Huber-weighted Gauss-Newton (IRLS) on the stacked stereo residuals; None if singular."""
    pose = camera_T_odom.copy()
    for _ in range(iterations):
        residuals, jacobians, _ = _residuals_and_jacobians(rig, pose, points_odom, left_rect, right_rect, has_right)
        norms = np.sqrt(np.sum(residuals**2, axis=1))
        weights = np.repeat(np.where(norms <= huber_px, 1.0, huber_px / np.maximum(norms, 1e-12)), 2)  # (2K,)
        rows = jacobians.reshape(-1, 6)  # (2K, 6): one row per scalar residual
        weighted = rows.T * weights
        hessian = weighted @ rows
        gradient = weighted @ residuals.reshape(-1)
        try:
            step = -np.linalg.solve(hessian, gradient)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(step)):
            return None
        rotation_step = rotation_from_rotvec(step[3:])
        pose = transform_from_rotation_translation(rotation_step @ pose[:3, :3],
                                                   rotation_step @ pose[:3, 3] + step[:3])
        # Micrometres and microradians: far below what pixel noise lets the pose resolve.
        if np.linalg.norm(step[:3]) < 1e-6 and np.linalg.norm(step[3:]) < 1e-6:
            break
    return pose


def refine_stereo_pose(rig: RectifiedRig, camera_T_odom: np.ndarray, inliers: np.ndarray,  # noqa: N803
                       points_odom: np.ndarray, left_rect: np.ndarray, right_rect: np.ndarray, *, gate_px: float,
                       sigma_floor_px: float, iterations: int) -> StereoPoseFit | None:
    """Refine a hypothesis on its inliers, re-select inliers, refine again, and give the covariance.

    A landmark counts as an inlier only when both its observations agree: keeping the
    left residual of a landmark whose right one disagrees would pull the pose towards
    a landmark of wrong depth as often as it saves a good one.

    Args:
        rig: rectified geometry.
        camera_T_odom: ``(4, 4)`` starting pose.
        inliers: ``(M,) bool`` the hypothesis' inliers.
        points_odom: ``(M, 3)`` landmarks.
        left_rect, right_rect: ``(M, 2)`` rectified observations (right NaN: none).
        gate_px: inlier threshold; the Huber corner sits at half of it.
        sigma_floor_px: smallest pixel noise the covariance assumes.
        iterations: Gauss-Newton iterations per pass.

    Returns:
        The fit, or None when the normal equations are singular.
    """
    has_right = ~np.isnan(right_rect[:, 0])
    pose = camera_T_odom
    selected = inliers
    conflicts = np.zeros_like(inliers)
    for _ in range(2):
        refined = _gauss_newton(rig, pose, points_odom[selected], left_rect[selected], right_rect[selected],
                                has_right[selected], huber_px=0.5 * gate_px, iterations=iterations)
        if refined is None:
            return None
        pose = refined
        left_error, right_error = _camera_errors(rig, pose[None, :3, :3], pose[None, :3, 3], points_odom, left_rect,
                                                 right_rect)
        left_agrees = left_error[0] <= gate_px
        right_disagrees = has_right & ~(right_error[0] <= gate_px)
        selected = left_agrees & ~right_disagrees
        conflicts = left_agrees & right_disagrees
        if np.count_nonzero(selected) < 3:
            return None
    residuals, jacobians, _ = _residuals_and_jacobians(rig, pose, points_odom[selected], left_rect[selected],
                                                       right_rect[selected], has_right[selected])
    rows = jacobians.reshape(-1, 6)
    information = rows.T @ rows
    scalar_count = residuals.size
    residual_rms = float(np.sqrt(np.sum(residuals**2) / max(scalar_count - 6, 1)))
    sigma = max(sigma_floor_px, residual_rms)
    try:
        covariance = sigma**2 * np.linalg.inv(information)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(covariance)):
        return None
    return StereoPoseFit(camera_T_odom=pose, inliers=selected, stereo_conflicts=conflicts,
                         covariance=0.5 * (covariance + covariance.T), sigma_px=sigma,
                         information=0.5 * (information + information.T))
