"""Stereo visual odometry on caustic-free features (no ROS: numpy in, records out).

Per stereo frame the feature tracker hands over persistent feature ids and the raw
pixel positions of each feature in the left and right images (NaN right rows: no stereo
match). The odometry

1. undistorts, rectifies and triangulates the features on the calibrated rig
   (:mod:`caustic_ros.core.stereo_measurements`);
2. matches them by id to the landmarks of a local map, the fused triangulations of the
   last ``window_keyframes`` keyframes (:mod:`caustic_ros.core.local_map`);
3. finds the pose robustly: RANSAC hypotheses (three-point stereo alignment, or EPnP with
   ``cv2.solvePnPRansac``) scored by MSAC on the stereo reprojection error, then a
   Huber-weighted Gauss-Newton refinement on the left and right reprojection errors
   (:mod:`caustic_ros.core.stereo_pose`);
4. checks how well the inliers constrain the pose (:mod:`caustic_ros.core.pose_degeneracy`):
   a degenerate fit (inliers in few image cells, bunched, or a near-singular fit) is
   reported, its covariance inflated by the spread's shortfall, and taken only where it
   agrees with the constant-velocity prediction within its own and the prediction's
   spread (else the frame is lost); the motion model learns nothing from it;
5. checks the motion against the elapsed time and the speed bounds;
6. makes the frame a keyframe when too few of the last keyframe's landmarks are still
   inliers, when the image has moved by more than the parallax bound, or when the last
   keyframe is too old.

Frames (REP-103 / REP-105): the camera frame is the left camera's optical frame, x right,
y down, z forward. ``pose`` is ``odom_T_camera``: a point ``p_c`` in camera coordinates
lies at ``R p_c + t`` in the odom frame, ``R = pose[:3, :3]``, ``t = pose[:3, 3]``. The odom
frame is the camera frame of the first frame that started a map (identity there).

Losing track: a frame with too few landmarks or inliers, a failed fit, or a motion beyond
``max_speed_mps`` / ``max_angular_speed_rad_s`` times the time since the last good frame
(plus ``motion_tolerance_m`` / ``motion_tolerance_rad``) is reported ``lost`` and never
moves the pose by its own measurement: the pose follows the last good velocity for up to
``max_prediction_s`` and then stays. Tracking resumes against the old map when its
landmarks come back within the bounds; otherwise the next frame with enough stereo
landmarks starts a new map at the current (held or predicted) pose, so the path stays
continuous (``state = initialising``, ``reinitialised = True``).
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from caustic_ros.core.camera_model import StereoCalibration
from caustic_ros.core.local_map import Keyframe, LocalMap
from caustic_ros.core.pose_degeneracy import GRID_COLUMNS, GRID_ROWS, PoseConstraint, pose_constraint
from caustic_ros.core.rigid_motion import (
    advance_pose,
    invert_transform,
    relative_motion,
    rotation_from_rotvec,
    rotvec_from_rotation,
)
from caustic_ros.core.stereo_measurements import StereoMeasurements, measure_stereo_frame
from caustic_ros.core.stereo_pose import (
    HypothesisMethod,
    RectifiedRig,
    StereoPoseFit,
    hypothesise_pose,
    refine_stereo_pose,
)
from caustic_ros.errors import ConfigError, GeometryError

__all__ = ["HypothesisMethod", "OdometryEstimate", "StereoOdometry", "StereoOdometryConfig", "TrackingState"]


class TrackingState(str, enum.Enum):
    """What the odometry could do with a frame (compares equal to its string value)."""

    INITIALISING = "initialising"  # the frame started a map, or no map could be started yet
    TRACKING = "tracking"  # the pose was measured against the map
    LOST = "lost"  # the pose is a prediction or the last good pose held

    def __str__(self) -> str:
        return self.value


@dataclasses.dataclass(frozen=True)
class StereoOdometryConfig:
    """Parameters of :class:`StereoOdometry`; checked on construction.

    Attributes:
        min_inliers: fewest inliers (and map matches) for a frame to count as tracked.
        min_landmarks: fewest stereo landmarks in a frame to start a map with it.
        ransac_iterations: pose hypotheses drawn per frame.
        ransac_reprojection_px: inlier gate on the stereo reprojection error, pixels.
        hypothesis_method: ``stereo_3point`` (fast, default) or ``opencv_pnp``.
        refinement_iterations: Gauss-Newton iterations per refinement pass.
        pixel_sigma_px: smallest feature position noise the covariance assumes.
        max_epipolar_error_px: largest rectified row difference of a stereo match.
        min_depth_m: nearest triangulated depth kept.
        max_depth_m: farthest triangulated depth kept (stereo depth error grows as z^2).
        max_speed_mps: motions faster than this since the last good frame are rejected.
        max_angular_speed_rad_s: rotations faster than this are rejected.
        motion_tolerance_m: translation allowed on top of ``max_speed_mps`` times the
            elapsed time, so that pose noise between frames close in time is no jump.
        motion_tolerance_rad: rotation allowed on top of the angular bound, likewise.
        max_prediction_s: how long a lost track follows the last velocity before holding.
        keyframe_min_tracked_ratio: a new keyframe when fewer of the last keyframe's
            landmarks than this share are inliers.
        keyframe_parallax_px: a new keyframe when the median image motion of the features
            shared with the last keyframe exceeds this.
        keyframe_max_interval_s: a new keyframe at least this often; 0 makes every frame a
            keyframe (with ``window_keyframes = 1``: frame-to-frame odometry).
        window_keyframes: keyframes whose landmarks form the local map.
        degenerate_min_information: a fit is degenerate when, in some direction of the
            pose, it carries less than this share of the information its inliers would
            give spread over the image (:mod:`caustic_ros.core.pose_degeneracy`); the
            default, 1 %, is a standard deviation ten times a spread frame's.
        degenerate_min_cells: a fit is degenerate when its inliers lie in fewer cells of
            the 8x6 image grid; its covariance is inflated by ``min_cells / cells``.
        degenerate_min_hull_share: a fit is degenerate when its inliers' convex hull
            covers less of the image; its covariance is inflated by ``min_share / share``.
        motion_noise_frames: well-constrained frames whose innovations (fit minus
            constant-velocity prediction) the motion model's spread averages.
        motion_gate_chi2: a degenerate fit whose innovation's squared Mahalanobis distance
            (against its own covariance plus the prediction's) exceeds this is not taken;
            the default is the 99.9 % quantile of chi-square with 6 degrees of freedom.
        max_acceleration_mps2, max_angular_acceleration_rad_s2: the motion model's spread
            before any well-constrained frame has shown it: a constant-velocity prediction
            over ``t`` seconds may miss by ``a t^2``.
        seed: seed of the RANSAC sampling (the odometry is deterministic).
    """

    min_inliers: int = 12
    min_landmarks: int = 20
    ransac_iterations: int = 64
    ransac_reprojection_px: float = 2.0
    hypothesis_method: HypothesisMethod = HypothesisMethod.STEREO_3POINT
    refinement_iterations: int = 6
    pixel_sigma_px: float = 0.5
    max_epipolar_error_px: float = 1.5
    min_depth_m: float = 0.1
    max_depth_m: float = 8.0
    max_speed_mps: float = 2.0
    max_angular_speed_rad_s: float = 1.5
    motion_tolerance_m: float = 0.005
    motion_tolerance_rad: float = 0.005
    max_prediction_s: float = 0.5
    keyframe_min_tracked_ratio: float = 0.6
    keyframe_parallax_px: float = 40.0
    keyframe_max_interval_s: float = 1.0
    window_keyframes: int = 5
    degenerate_min_information: float = 0.01
    degenerate_min_cells: int = 12
    degenerate_min_hull_share: float = 0.1
    motion_noise_frames: int = 20
    motion_gate_chi2: float = 22.46
    max_acceleration_mps2: float = 1.0
    max_angular_acceleration_rad_s2: float = 2.0
    seed: int = 0

    def __post_init__(self) -> None:
        try:
            method = HypothesisMethod(self.hypothesis_method)
        except ValueError:
            known = ", ".join(m.value for m in HypothesisMethod)
            msg = f"hypothesis_method must be one of {known}, got {self.hypothesis_method!r}"
            raise ConfigError(msg) from None
        object.__setattr__(self, "hypothesis_method", method)
        counts = {"min_inliers": (self.min_inliers, 4), "min_landmarks": (self.min_landmarks, 4),
                  "ransac_iterations": (self.ransac_iterations, 1),
                  "refinement_iterations": (self.refinement_iterations, 1),
                  "window_keyframes": (self.window_keyframes, 1),
                  "degenerate_min_cells": (self.degenerate_min_cells, 1),
                  "motion_noise_frames": (self.motion_noise_frames, 1)}
        for name, (value, lowest) in counts.items():
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lowest:
                msg = f"{name} must be an integer >= {lowest}, got {value!r}"
                raise ConfigError(msg)
        positive = {"ransac_reprojection_px": self.ransac_reprojection_px, "pixel_sigma_px": self.pixel_sigma_px,
                    "max_epipolar_error_px": self.max_epipolar_error_px, "min_depth_m": self.min_depth_m,
                    "max_depth_m": self.max_depth_m, "max_speed_mps": self.max_speed_mps,
                    "max_angular_speed_rad_s": self.max_angular_speed_rad_s,
                    "keyframe_parallax_px": self.keyframe_parallax_px, "motion_gate_chi2": self.motion_gate_chi2,
                    "max_acceleration_mps2": self.max_acceleration_mps2,
                    "max_angular_acceleration_rad_s2": self.max_angular_acceleration_rad_s2}
        for name, value in positive.items():
            if not _is_real(value) or not 0 < value < math.inf:
                msg = f"{name} must be a finite number > 0, got {value!r}"
                raise ConfigError(msg)
        for name, value in (("max_prediction_s", self.max_prediction_s),
                            ("motion_tolerance_m", self.motion_tolerance_m),
                            ("motion_tolerance_rad", self.motion_tolerance_rad),
                            ("keyframe_max_interval_s", self.keyframe_max_interval_s)):
            if not _is_real(value) or not 0 <= value < math.inf:
                msg = f"{name} must be a finite number >= 0, got {value!r}"
                raise ConfigError(msg)
        if not self.min_depth_m < self.max_depth_m:
            msg = f"min_depth_m ({self.min_depth_m}) must be below max_depth_m ({self.max_depth_m})"
            raise ConfigError(msg)
        if self.degenerate_min_cells > GRID_COLUMNS * GRID_ROWS:
            msg = (f"degenerate_min_cells must be at most the grid's {GRID_COLUMNS * GRID_ROWS} cells, "
                   f"got {self.degenerate_min_cells}")
            raise ConfigError(msg)
        for name, value in (("degenerate_min_information", self.degenerate_min_information),
                            ("degenerate_min_hull_share", self.degenerate_min_hull_share)):
            if not _is_real(value) or not 0 < value <= 1:
                msg = f"{name} must lie in (0, 1], got {value!r}"
                raise ConfigError(msg)
        if not _is_real(self.keyframe_min_tracked_ratio) or not 0 <= self.keyframe_min_tracked_ratio <= 1:
            msg = f"keyframe_min_tracked_ratio must lie in 0..1, got {self.keyframe_min_tracked_ratio!r}"
            raise ConfigError(msg)
        if self.min_landmarks < self.min_inliers:
            msg = f"min_landmarks ({self.min_landmarks}) must be at least min_inliers ({self.min_inliers})"
            raise ConfigError(msg)

    @classmethod
    def frame_to_frame(cls, **overrides: object) -> StereoOdometryConfig:
        """Plain frame-to-frame odometry: every frame a keyframe, the map only the last frame."""
        values: dict[str, object] = {"window_keyframes": 1, "keyframe_max_interval_s": 0.0, **overrides}
        return cls(**values)  # type: ignore[arg-type]


def _is_real(value: object) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


@dataclasses.dataclass(frozen=True, eq=False)
class OdometryEstimate:
    """The odometry's answer for one stereo frame.

    Attributes:
        stamp_s: the frame's time.
        pose: ``(4, 4) float64`` odom_T_camera (left optical frame; REP-103/105).
        linear_velocity: ``(3,) float64`` m/s of the camera, in the camera frame.
        angular_velocity: ``(3,) float64`` rad/s of the camera, in the camera frame.
        covariance: ``(6, 6) float64`` of ``(x, y, z, rotation about x, y, z)``, position
            and small rotation both in the odom frame, as ``nav_msgs/Odometry`` lays out
            ``pose.covariance``. Tracked frames: the Gauss-Newton covariance of the pose
            against the local map, ``sigma^2 (J^T J)^-1`` with ``sigma`` the larger of
            ``pixel_sigma_px`` and the inliers' residual RMS; it grows about as
            ``1 / inliers`` and sharply when the inliers are few or bunched. It is the
            uncertainty of this frame's measurement, not accumulated drift. A degenerate
            frame's is inflated by the spread's shortfall (the larger of
            ``degenerate_min_cells / cells`` and ``degenerate_min_hull_share / share``). Lost and
            re-initialising frames: the last tracked covariance plus
            ``(max_speed_mps * t)^2`` on position and ``(max_angular_speed_rad_s * t)^2`` on
            rotation, ``t`` the time since the last tracked frame. The first map frame:
            zeros (the odom origin by definition).
        inliers: features that agreed with the pose (0 unless tracking).
        tracked: features of the frame that matched a landmark of the map by id.
        state: ``initialising``, ``tracking`` or ``lost``.
        reinitialised: the frame started a new map after tracking had been lost.
        keyframe: the frame became a keyframe (its landmarks joined the map).
        failure_reason: why the frame was not tracked (``too few map matches``, ``no robust
            fit``, ``too few inliers``, ``implausible motion``, ``degenerate fit off the
            motion model``); empty when it was tracked or started a map.
        degenerate: why the frame's pose fit was weak (``inliers in N of 48 image cells``,
            ``inliers bunched over N % of the image``, ``near-singular pose fit``, each with
            the weakest direction's share); empty when the fit constrained the pose well or
            there was no fit. A degenerate fit is tracked where it agrees with the motion
            model, else the frame is lost (``degenerate fit off the motion model``).
        constraint_share: the tracked frame's weakest direction's share of the information
            its inliers would give spread over the image, discounted by their spread (about
            0.5 or more for a well-spread frame; NaN when not tracked).
    """

    stamp_s: float
    pose: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray
    covariance: np.ndarray
    inliers: int
    tracked: int
    state: TrackingState
    reinitialised: bool
    keyframe: bool
    failure_reason: str = ""
    degenerate: str = ""
    constraint_share: float = math.nan


@dataclasses.dataclass(frozen=True, eq=False)
class _Motion:
    """The last pose the odometry stands on (tracked, or where a new map started).

    Attributes:
        stamp_s: its time.
        pose: ``(4, 4)`` odom_T_camera.
        linear_velocity, angular_velocity: ``(3,)`` camera-frame velocity for predictions.
        covariance: ``(6, 6)`` as in :class:`OdometryEstimate`.
        velocity_stamp_s: when that velocity was last measured; a new map started on a
            prediction keeps the old time, so that predictions stop ``max_prediction_s``
            after the last measurement however often the map restarts.
    """

    stamp_s: float
    pose: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray
    covariance: np.ndarray
    velocity_stamp_s: float


class _Failure(enum.Enum):
    """Why a frame was not tracked; the value goes into ``OdometryEstimate.failure_reason``."""

    TOO_FEW_MATCHES = "too few map matches"
    NO_FIT = "no robust fit"
    TOO_FEW_INLIERS = "too few inliers"
    IMPLAUSIBLE_MOTION = "implausible motion"
    DEGENERATE_OFF_MOTION = "degenerate fit off the motion model"


class StereoOdometry:
    """Stereo visual odometry over a calibrated rig; feed it frames in time order.

    Args:
        calibration: the rig (left and right ``CameraModel`` of a rectified pair).
        config: parameters; defaults when omitted.
    """

    def __init__(self, calibration: StereoCalibration, config: StereoOdometryConfig | None = None) -> None:
        self._calibration = calibration
        self._config = config or StereoOdometryConfig()
        self._rig = RectifiedRig.from_calibration(calibration)
        self._left_K = np.array(calibration.left.K)  # noqa: N815
        self._map = LocalMap(self._config.window_keyframes)
        self._rng = np.random.default_rng(self._config.seed)
        self._last_stamp: float | None = None
        self._good: _Motion | None = None
        self._lost = False
        # The motion model's spread per second squared, (6, 6) in the increment, and how
        # many innovations it averages (see _prediction_covariance).
        self._innovation_rate: np.ndarray | None = None
        self._innovation_samples = 0

    @property
    def config(self) -> StereoOdometryConfig:
        """The parameters."""
        return self._config

    @property
    def calibration(self) -> StereoCalibration:
        """The rig."""
        return self._calibration

    @property
    def local_map(self) -> LocalMap:
        """The keyframe window and its fused landmarks."""
        return self._map

    def reset(self) -> None:
        """Forget everything: the next frame starts a new odometry at the identity."""
        self._map.clear()
        self._rng = np.random.default_rng(self._config.seed)
        self._last_stamp = None
        self._good = None
        self._lost = False
        self._innovation_rate = None
        self._innovation_samples = 0

    def process(self, stamp_s: float, ids: np.ndarray, left_uv: np.ndarray, right_uv: np.ndarray) -> OdometryEstimate:
        """Estimate the pose of one stereo frame.

        Args:
            stamp_s: frame time in seconds, later than the previous frame's.
            ids: ``(N,) int`` persistent feature ids, unique within the frame.
            left_uv: ``(N, 2) float`` raw (distorted) left pixel coordinates, finite.
            right_uv: ``(N, 2) float`` raw right pixel coordinates of the same features;
                NaN rows where the stereo match is missing.

        Returns:
            The frame's estimate.

        Raises:
            GeometryError: mismatched or malformed arrays, non-finite coordinates (NaN is
                allowed in ``right_uv`` only), duplicate ids, or a stamp that is not
                finite or not later than the previous one. The odometry's state is left
                as it was, so the caller may skip the frame and go on.
        """
        try:
            stamp = float(stamp_s)
        except (TypeError, ValueError):
            msg = f"frame stamp must be a number of seconds, got {stamp_s!r}"
            raise GeometryError(msg) from None
        if self._last_stamp is not None and not stamp > self._last_stamp:
            msg = f"frame stamp {stamp:.6f} s is not after the previous frame's {self._last_stamp:.6f} s"
            raise GeometryError(msg)
        config = self._config
        frame = measure_stereo_frame(self._calibration, stamp, ids, left_uv, right_uv,
                                     max_epipolar_error_px=config.max_epipolar_error_px,
                                     min_depth_m=config.min_depth_m, max_depth_m=config.max_depth_m)
        self._last_stamp = stamp
        stereo_count = int(np.count_nonzero(frame.stereo_valid))
        if self._map.newest is None:
            if stereo_count >= config.min_landmarks:
                return self._start_map(frame)
            return self._not_tracked(frame, tracked=0, failure=_Failure.TOO_FEW_MATCHES)
        estimate, failure, tracked, degenerate = self._track(frame)
        if estimate is not None:
            return estimate
        if stereo_count >= config.min_landmarks and (failure is _Failure.TOO_FEW_MATCHES or self._lost):
            return self._start_map(frame)
        return self._not_tracked(frame, tracked=tracked, failure=failure, degenerate=degenerate)

    # -- states ---------------------------------------------------------------------

    def _predicted(self, stamp: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose and velocity of constant-velocity motion from the last good frame, capped in time."""
        good = self._good
        if good is None:
            return np.eye(4), np.zeros(3), np.zeros(3)
        horizon = good.velocity_stamp_s + self._config.max_prediction_s  # predictions end here
        ahead = max(min(stamp, horizon) - good.stamp_s, 0.0)
        pose = advance_pose(good.pose, good.linear_velocity, good.angular_velocity, ahead)
        if stamp > horizon:
            return pose, np.zeros(3), np.zeros(3)
        return pose, good.linear_velocity.copy(), good.angular_velocity.copy()

    def _grown_covariance(self, stamp: float) -> np.ndarray:
        if self._good is None:
            return np.zeros((6, 6))
        elapsed = stamp - self._good.stamp_s
        growth = np.array([self._config.max_speed_mps * elapsed] * 3
                          + [self._config.max_angular_speed_rad_s * elapsed] * 3) ** 2
        return self._good.covariance + np.diag(growth)

    def _start_map(self, frame: StereoMeasurements) -> OdometryEstimate:
        """Start a new map with ``frame`` at the current (predicted) pose."""
        reinitialised = self._good is not None
        pose, linear, angular = self._predicted(frame.stamp_s)
        covariance = self._grown_covariance(frame.stamp_s)
        self._map.clear()
        self._map.add_keyframe(self._keyframe(frame, pose))
        velocity_stamp = frame.stamp_s if self._good is None else self._good.velocity_stamp_s
        self._good = _Motion(frame.stamp_s, pose, linear, angular, covariance, velocity_stamp)
        self._lost = False
        return OdometryEstimate(stamp_s=frame.stamp_s, pose=pose.copy(), linear_velocity=linear,
                                angular_velocity=angular, covariance=covariance.copy(), inliers=0, tracked=0,
                                state=TrackingState.INITIALISING, reinitialised=reinitialised, keyframe=True)

    def _not_tracked(self, frame: StereoMeasurements, *, tracked: int, failure: _Failure,
                     degenerate: str = "") -> OdometryEstimate:
        if self._good is None:  # no map yet: nothing to lose, the odom origin waits
            return OdometryEstimate(stamp_s=frame.stamp_s, pose=np.eye(4), linear_velocity=np.zeros(3),
                                    angular_velocity=np.zeros(3), covariance=np.zeros((6, 6)), inliers=0,
                                    tracked=tracked, state=TrackingState.INITIALISING, reinitialised=False,
                                    keyframe=False, failure_reason=failure.value)
        self._lost = True
        pose, linear, angular = self._predicted(frame.stamp_s)
        return OdometryEstimate(stamp_s=frame.stamp_s, pose=pose, linear_velocity=linear, angular_velocity=angular,
                                covariance=self._grown_covariance(frame.stamp_s), inliers=0, tracked=tracked,
                                state=TrackingState.LOST, reinitialised=False, keyframe=False,
                                failure_reason=failure.value, degenerate=degenerate)

    def _track(self, frame: StereoMeasurements) -> tuple[OdometryEstimate | None, _Failure | None, int, str]:
        """Measure the frame's pose against the map.

        Returns:
            ``(estimate, None, tracked, degenerate)`` or ``(None, why, tracked, degenerate)``:
            ``tracked`` the frame's map matches, ``degenerate`` why its fit was weak (empty
            when it was not, or there was none).
        """
        config = self._config
        assert self._good is not None  # a map exists only after a good frame
        feature_index, points_odom = self._map.lookup(frame.ids)
        tracked = int(feature_index.size)
        if tracked < config.min_inliers:
            return None, _Failure.TOO_FEW_MATCHES, tracked, ""
        predicted_pose, _, _ = self._predicted(frame.stamp_s)
        left_rect = frame.left_rect[feature_index]
        right_rect = frame.right_rect[feature_index]
        hypothesis = hypothesise_pose(
            self._rig, points_odom, frame.points_camera[feature_index], left_rect, right_rect,
            frame.left_undistorted_px[feature_index], self._left_K, invert_transform(predicted_pose),
            method=config.hypothesis_method, iterations=config.ransac_iterations,
            gate_px=config.ransac_reprojection_px, rng=self._rng)
        if hypothesis is None:
            return None, _Failure.NO_FIT, tracked, ""
        fit = refine_stereo_pose(self._rig, hypothesis[0], hypothesis[1], points_odom, left_rect, right_rect,
                                 gate_px=config.ransac_reprojection_px, sigma_floor_px=config.pixel_sigma_px,
                                 iterations=config.refinement_iterations)
        if fit is None:
            return None, _Failure.NO_FIT, tracked, ""
        if fit.inlier_count < config.min_inliers:
            return None, _Failure.TOO_FEW_INLIERS, tracked, ""
        elapsed = frame.stamp_s - self._good.stamp_s
        constraint = self._constraint(frame, feature_index, fit, points_odom)
        degenerate = _degenerate_reason(constraint, config)
        # Inliers in few cells rest on few parts of the scene, which a moving object or a
        # shared error can move together: their covariance is inflated by the shortfall.
        increment_covariance = fit.covariance / max(constraint.spread, 1e-6)
        predicted_camera = invert_transform(predicted_pose)
        innovation = _increment(predicted_camera, fit.camera_T_odom)
        if degenerate and not _agrees(innovation, increment_covariance
                                      + self._prediction_covariance(predicted_camera, elapsed),
                                      config.motion_gate_chi2):
            return None, _Failure.DEGENERATE_OFF_MOTION, tracked, degenerate
        pose = invert_transform(fit.camera_T_odom)
        translation, rotation = relative_motion(self._good.pose, pose)
        if (translation > config.max_speed_mps * elapsed + config.motion_tolerance_m
                or rotation > config.max_angular_speed_rad_s * elapsed + config.motion_tolerance_rad):
            return None, _Failure.IMPLAUSIBLE_MOTION, tracked, degenerate
        if not degenerate:
            self._learn_motion_noise(innovation, elapsed)

        # Velocity over the interval since the last measured pose, in the current camera frame.
        linear = pose[:3, :3].T @ (pose[:3, 3] - self._good.pose[:3, 3]) / elapsed
        angular = rotvec_from_rotation(self._good.pose[:3, :3].T @ pose[:3, :3]) / elapsed
        # The fit's increment acts on camera_T_odom; to first order it moves the camera
        # position by -R rho and turns it by -R phi in the odom frame (R = odom_R_camera).
        to_odom = _block_rotation(pose[:3, :3])
        covariance = to_odom @ increment_covariance @ to_odom.T
        covariance = 0.5 * (covariance + covariance.T)
        self._good = _Motion(frame.stamp_s, pose, linear, angular, covariance, frame.stamp_s)
        self._lost = False

        inlier_ids = frame.ids[feature_index[fit.inliers]]
        is_keyframe = self._needs_keyframe(frame, inlier_ids)
        if is_keyframe:
            # An outlier's old triangulations go: its landmark or its track was wrong. Its
            # new triangulation joins the map and is judged on later frames, unless the
            # left track agreed and only the stereo match disagreed: then this frame's
            # match is as suspect as the landmark, and both stay out.
            rejected = frame.ids[feature_index[~fit.inliers]]
            conflicting = np.zeros(frame.count, bool)
            conflicting[feature_index[fit.stereo_conflicts]] = True
            self._map.add_keyframe(self._keyframe(frame, pose, exclude=conflicting), rejected_ids=rejected)
        return OdometryEstimate(stamp_s=frame.stamp_s, pose=pose.copy(), linear_velocity=linear,
                                angular_velocity=angular, covariance=covariance, inliers=fit.inlier_count,
                                tracked=tracked, state=TrackingState.TRACKING, reinitialised=False,
                                keyframe=is_keyframe, degenerate=degenerate,
                                constraint_share=constraint.weakest), None, tracked, degenerate

    def _constraint(self, frame: StereoMeasurements, feature_index: np.ndarray, fit: StereoPoseFit,
                    points_odom: np.ndarray) -> PoseConstraint:
        """How well the fit's inliers constrain the pose (:func:`pose_constraint`)."""
        config = self._config
        camera_T_odom = fit.camera_T_odom  # noqa: N806
        camera_points = points_odom[fit.inliers] @ camera_T_odom[:3, :3].T + camera_T_odom[:3, 3]
        left = self._calibration.left
        return pose_constraint(self._rig, fit.information, frame.left_uv[feature_index[fit.inliers]],
                               camera_points[:, 2],
                               left.width, left.height, min_cells=config.degenerate_min_cells,
                               min_hull_share=config.degenerate_min_hull_share)

    def _prediction_covariance(self, predicted: np.ndarray, elapsed: float) -> np.ndarray:
        """``(6, 6)`` spread of the constant-velocity prediction about the truth, in the increment.

        The last pose's covariance plus the motion model's spread over ``elapsed``: the
        innovations (fit minus prediction) per second of the last ``motion_noise_frames``
        well-constrained frames (adaptive process noise, Mehra 1970), so that it follows a
        hovering rig as it follows a turning one; before any, what the acceleration bounds
        let a constant-velocity prediction miss by (``a t^2``).

        Args:
            predicted: ``(4, 4)`` the predicted camera_T_odom.
            elapsed: seconds since the last good frame.
        """
        config = self._config
        assert self._good is not None
        if self._innovation_rate is not None:
            motion = self._innovation_rate * elapsed**2
        else:
            motion = np.diag([config.max_acceleration_mps2 * elapsed**2] * 3
                             + [config.max_angular_acceleration_rad_s2 * elapsed**2] * 3) ** 2
        from_odom = _block_rotation(predicted[:3, :3])
        return from_odom @ self._good.covariance @ from_odom.T + motion

    def _learn_motion_noise(self, innovation: np.ndarray, elapsed: float) -> None:
        """Average a well-constrained frame's innovation ``(6,)`` per second into the motion model's spread."""
        sample = np.outer(innovation, innovation) / elapsed**2
        self._innovation_samples = min(self._innovation_samples + 1, self._config.motion_noise_frames)
        weight = 1.0 / self._innovation_samples
        self._innovation_rate = sample if self._innovation_rate is None else (
            (1.0 - weight) * self._innovation_rate + weight * sample)

    # -- keyframes ------------------------------------------------------------------

    def _keyframe(self, frame: StereoMeasurements, pose: np.ndarray, *, exclude: np.ndarray | None = None) -> Keyframe:
        valid = frame.stereo_valid if exclude is None else frame.stereo_valid & ~exclude
        return Keyframe.from_triangulation(frame.stamp_s, pose, frame.ids[valid], frame.points_camera[valid],
                                           frame.ids, frame.left_uv)

    def _needs_keyframe(self, frame: StereoMeasurements, inlier_ids: np.ndarray) -> bool:
        """Keyframe rules: age, share of the last keyframe's landmarks still inliers, parallax."""
        newest = self._map.newest
        assert newest is not None
        config = self._config
        if frame.stamp_s - newest.stamp_s >= config.keyframe_max_interval_s:
            return True
        if newest.ids.size and np.isin(newest.ids, inlier_ids).mean() < config.keyframe_min_tracked_ratio:
            return True
        _, in_frame, in_keyframe = np.intersect1d(frame.ids, newest.feature_ids, assume_unique=True,
                                                  return_indices=True)
        if in_frame.size == 0:
            return True
        parallax = np.linalg.norm(frame.left_uv[in_frame] - newest.feature_uv[in_keyframe], axis=1)
        return bool(np.median(parallax) > config.keyframe_parallax_px)


def _block_rotation(rotation: np.ndarray) -> np.ndarray:
    """``(6, 6)`` ``diag(R, R)``: moves a (translation, rotation) covariance by the rotation ``R``."""
    block = np.zeros((6, 6))
    block[:3, :3] = block[3:, 3:] = rotation
    return block


def _increment(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """``(6,)`` ``(rho, phi)`` taking camera_T_odom ``start`` to ``end`` (both ``(4, 4)``), as the fit updates it."""
    phi = rotvec_from_rotation(end[:3, :3] @ start[:3, :3].T)
    rho = end[:3, 3] - rotation_from_rotvec(phi) @ start[:3, 3]
    return np.concatenate([rho, phi])


def _agrees(innovation: np.ndarray, expected: np.ndarray, chi2: float) -> bool:
    """The chi-square test of an innovation ``(6,)`` against its expected covariance ``(6, 6)``."""
    try:
        return float(innovation @ np.linalg.solve(expected, innovation)) <= chi2
    except np.linalg.LinAlgError:
        return False


def _degenerate_reason(constraint: PoseConstraint, config: StereoOdometryConfig) -> str:
    """Why a fit's geometry is weak; empty for a well-constrained fit."""
    weakest = f"weakest direction {100.0 * constraint.weakest:.0f} % of a spread frame's information"
    if constraint.cells < config.degenerate_min_cells:
        return f"inliers in {constraint.cells} of {GRID_COLUMNS * GRID_ROWS} image cells ({weakest})"
    if constraint.hull_share < config.degenerate_min_hull_share:
        return f"inliers bunched over {100.0 * constraint.hull_share:.0f} % of the image ({weakest})"
    if constraint.weakest < config.degenerate_min_information:
        return f"near-singular pose fit ({weakest})"
    return ""
