"""The stereo odometry stage: the features stage's ids and stereo points in, odometry and path out.

It publishes ``<rig>/odometry`` (``nav_msgs/Odometry``, ``odom_frame`` -> the left camera's
optical frame) for each pair (:class:`caustic_ros.core.stereo_odometry.StereoOdometry`) and
``<rig>/path`` (``nav_msgs/Path``) once a second of stamps. A pair the odometry could not
track carries the held or predicted pose with its grown covariance, never a jump.

The path keeps a pose each ``PATH_STEP_M`` of travel, at most ``PATH_MAX_POSES`` of them:
a path of every 10 Hz estimate, sent with every estimate, would grow a bag by the square
of the dive's length.

Time going back (a bag played in a loop, a simulator reset: the stamps start again)
resets the odometry and the path, as tf's buffer and robot_localization do, and goes on
from the identity: the frame is counted in ``time_jumps`` with a reason in
``last_time_jump``, for the caller to log. A stamp equal to the last one is a duplicate
and refused as bad input. A gap forward resets nothing: the odometry follows its last
velocity for ``max_prediction_s``, then holds, its covariance growing with the gap by the
speed bounds, and either tracks its old landmarks again within those bounds or starts a
new map where the pose was held, so the path stays continuous.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from caustic_ros.core.camera_model import CameraModel, StereoCalibration
from caustic_ros.core.stereo_odometry import OdometryEstimate, StereoOdometry, StereoOdometryConfig, TrackingState
from caustic_ros.errors import GeometryError
from caustic_ros.pipeline.stage import ODOMETRY, PATH, OdometryPose, Output, PathPoses, StageResult, StereoFrame

#: The odometry's frame unless configured.
DEFAULT_ODOM_FRAME = "odom"
#: Seconds of stamps between two path messages.
PATH_PERIOD_S = 1.0
#: Travel between two poses the path keeps, and how many it keeps (the newest).
PATH_STEP_M = 0.02
PATH_MAX_POSES = 5000


@dataclasses.dataclass
class OdometryCounts:
    """What the stage did over a run, for summaries and diagnostics.

    Attributes:
        pairs: pairs the odometry answered.
        tracked: pairs whose pose was measured against the map (degenerate ones included).
        lost: pairs whose pose was predicted or held.
        reinitialised: maps started again after tracking was lost.
        degenerate: pairs whose pose fit was degenerate (tracked or not).
        time_jumps: resets because a stamp went back.
        inliers_sum: inliers over the tracked pairs.
        path_length_m: distance along the estimates, over every reset.
        last_state: the last pair's state (``initialising``, ``tracking``, ``lost``).
        last_failure: why the last pair was not tracked; empty when it was.
        last_degenerate_reason: why the last degenerate fit was weak; kept until the next one.
        last_degenerate_stamp_ns: that pair's stamp; 0 before any.
        last_time_jump: what the last reset on a stamp going back was; empty before any.
    """

    pairs: int = 0
    tracked: int = 0
    lost: int = 0
    reinitialised: int = 0
    degenerate: int = 0
    time_jumps: int = 0
    inliers_sum: int = 0
    path_length_m: float = 0.0
    last_state: str = ""
    last_failure: str = ""
    last_degenerate_reason: str = ""
    last_degenerate_stamp_ns: int = 0
    last_time_jump: str = ""


class OdometryStage:
    """Stereo visual odometry over the features stage (paper Sec. 1.1.1: odometry that does not
    drift when the sun comes out, on caustic-free features).

    Args:
        namespace: the rig's namespace its topics go under (``/stereo``).
        config: the odometry's parameters.
        odom_frame: ``header.frame_id`` of the odometry and the path.
        features_stage: the name of the stage whose value carries ``ids``, ``left_uv`` and
            ``right_uv`` (see :class:`caustic_ros.pipeline.feature_stage.StereoFeatureSet`).
    """

    name: ClassVar[str] = "odometry"

    def __init__(self, namespace: str, config: StereoOdometryConfig | None = None, *,
                 odom_frame: str = DEFAULT_ODOM_FRAME, features_stage: str = "features") -> None:
        self.namespace = namespace
        self.config = config or StereoOdometryConfig()
        self.odom_frame = odom_frame
        self.features_stage = features_stage
        self.counts = OdometryCounts()
        self._odometry: StereoOdometry | None = None
        self._stamps: list[int] = []
        self._poses: list[np.ndarray] = []
        self._path_stamps: list[int] = []
        self._path_poses: list[np.ndarray] = []
        self._last_path_ns: int | None = None

    def outputs(self) -> dict[str, str]:
        return {"odometry": ODOMETRY, "path": PATH}

    @property
    def poses(self) -> tuple[tuple[int, ...], np.ndarray]:
        """Every estimate since the start or the last time jump: stamps (ns) and ``(N, 4, 4)`` odom_T_camera."""
        return tuple(self._stamps), (np.stack(self._poses) if self._poses else np.zeros((0, 4, 4)))

    def _extend_path(self, stamp_ns: int, pose: np.ndarray) -> None:
        if self._path_poses and np.linalg.norm(pose[:3, 3] - self._path_poses[-1][:3, 3]) < PATH_STEP_M:
            return
        self._path_stamps.append(stamp_ns)
        self._path_poses.append(pose)
        del self._path_stamps[:-PATH_MAX_POSES], self._path_poses[:-PATH_MAX_POSES]

    def process(self, pair: StereoFrame, upstream: Mapping[str, StageResult]) -> StageResult:
        """Estimate the left camera's pose for one pair.

        Raises:
            GeometryError: no features stage result, a pair without camera_info, a
                calibration that is not a rectified stereo pair, or a stamp repeated.
        """
        features = upstream.get(self.features_stage)
        if features is None:
            msg = f"the odometry needs the {self.features_stage} stage before it"
            raise GeometryError(msg)
        value = features.value
        return self.update(pair.stamp_ns, pair.left.frame_id, value.ids, value.left_uv, value.right_uv,
                           (pair.left.camera, pair.left.camera_model), (pair.right.camera, pair.right.camera_model))

    def update(self, stamp_ns: int, camera_frame: str, ids: np.ndarray, left_uv: np.ndarray, right_uv: np.ndarray,
               left: tuple[str, CameraModel | None], right: tuple[str, CameraModel | None]) -> StageResult:
        """The same from the parts of a pair: what :meth:`process` does, and what a node that
        receives features as messages calls.

        Args:
            stamp_ns: the left image's stamp.
            camera_frame: the left camera's optical frame (the odometry's child frame).
            ids, left_uv, right_uv: ``(N,)`` feature ids, ``(N, 2)`` raw left and right pixels
                (NaN right rows without a stereo match).
            left, right: each camera's namespace and calibration (None: not received yet).

        Raises:
            GeometryError: bad feature arrays, a missing calibration, or the last pair's
                stamp again; the stage is left as it was.
        """
        odometry = self._odometry_for(left, right)
        jumped_back = bool(self._stamps) and stamp_ns < self._stamps[-1]
        if jumped_back:  # a fresh odometry, kept only if it takes the frame
            odometry = StereoOdometry(odometry.calibration, self.config)
        estimate = odometry.process(stamp_ns * 1e-9, ids, left_uv, right_uv)
        if jumped_back:
            self._reset_for_time_jump(odometry, stamp_ns)
        self._count(estimate, stamp_ns)
        self._stamps.append(stamp_ns)
        self._poses.append(estimate.pose)
        self._extend_path(stamp_ns, estimate.pose)
        return StageResult(value=estimate, outputs=self._outputs(stamp_ns, camera_frame, estimate))

    def summary(self) -> dict[str, Any]:
        counts = self.counts
        return {"pairs": counts.pairs, "tracked": counts.tracked, "lost": counts.lost,
                "reinitialised": counts.reinitialised, "degenerate": counts.degenerate,
                "time_jumps": counts.time_jumps,
                "inliers_mean": counts.inliers_sum / counts.tracked if counts.tracked else None,
                "path_length_m": round(counts.path_length_m, 4),
                "last_degenerate_reason": counts.last_degenerate_reason, "last_time_jump": counts.last_time_jump}

    def _reset_for_time_jump(self, odometry: StereoOdometry, stamp_ns: int) -> None:
        """Take ``odometry``, started afresh on the pair at ``stamp_ns``, and start the path again."""
        previous_ns = self._stamps[-1]
        self.counts.time_jumps += 1
        self.counts.last_time_jump = (f"stamp {stamp_ns * 1e-9:.3f} s is {(previous_ns - stamp_ns) * 1e-9:.3f} s "
                                      f"before the previous pair's {previous_ns * 1e-9:.3f} s: odometry and path "
                                      f"reset")
        self._odometry = odometry
        self._stamps.clear()
        self._poses.clear()
        self._path_stamps.clear()
        self._path_poses.clear()
        self._last_path_ns = None

    def _odometry_for(self, left: tuple[str, CameraModel | None], right: tuple[str, CameraModel | None]) -> StereoOdometry:
        missing = " and ".join(f"{camera}/camera_info" for camera, model in (left, right) if model is None)
        if missing:
            msg = f"odometry needs the calibration: no {missing} before this frame"
            raise GeometryError(msg)
        if self._odometry is None:
            assert left[1] is not None and right[1] is not None
            self._odometry = StereoOdometry(StereoCalibration.create(left[1], right[1]), self.config)
        return self._odometry

    def _count(self, estimate: OdometryEstimate, stamp_ns: int) -> None:
        counts = self.counts
        counts.pairs += 1
        counts.last_state = str(estimate.state)
        counts.last_failure = estimate.failure_reason
        if estimate.state == TrackingState.TRACKING:
            counts.tracked += 1
            counts.inliers_sum += estimate.inliers
        elif estimate.state == TrackingState.LOST:
            counts.lost += 1
        counts.reinitialised += int(estimate.reinitialised)
        if estimate.degenerate:
            counts.degenerate += 1
            counts.last_degenerate_reason = estimate.degenerate
            counts.last_degenerate_stamp_ns = stamp_ns
        if self._poses:
            counts.path_length_m += float(np.linalg.norm(estimate.pose[:3, 3] - self._poses[-1][:3, 3]))

    def _outputs(self, stamp_ns: int, camera_frame: str, estimate: OdometryEstimate) -> tuple[Output, ...]:
        dt = (self._stamps[-1] - self._stamps[-2]) * 1e-9 if len(self._stamps) > 1 else 0.0
        # The twist is the pose change over the last interval: its spread is the pose's over dt.
        twist_covariance = estimate.covariance / dt**2 if dt > 0 else np.eye(6) * 1e6
        odometry = OdometryPose(pose=estimate.pose, linear_velocity=estimate.linear_velocity,
                                angular_velocity=estimate.angular_velocity, pose_covariance=estimate.covariance,
                                twist_covariance=twist_covariance, child_frame_id=camera_frame)
        outputs = [Output(self.namespace, "odometry", ODOMETRY, odometry, stamp_ns, self.odom_frame)]
        if self._last_path_ns is None or stamp_ns - self._last_path_ns >= PATH_PERIOD_S * 1e9:
            self._last_path_ns = stamp_ns
            path = PathPoses(stamps_ns=tuple(self._path_stamps), poses=np.stack(self._path_poses))
            outputs.append(Output(self.namespace, "path", PATH, path, stamp_ns, self.odom_frame))
        return tuple(outputs)
