"""The features stage: caustic-free features of a stereo pair (or a single camera), in VINS-Fusion's layout.

Per pair the left camera's :class:`~caustic_ros.core.feature_tracker.FeatureTracker`
follows its features off the caustic mask the mask stage made (paper Sec. 3.2.2: detection
only where the mask says clean), and
:func:`~caustic_ros.core.stereo_features.stereo_correspondences` finds each one in the right
image. It publishes ``<rig>/features`` (``sensor_msgs/PointCloud``): the left features as
camera 0 and their right-image matches as camera 1 under the same id, each with its
undistorted normalised point, raw pixel, the normalised-plane velocity VINS-Fusion's
tracker computes, and the stereo-triangulated point in the left optical frame. A single
camera publishes ``<cam>/features`` in the same layout, every feature camera 0 with its point
channels zero, as VINS-Mono's, OpenVINS's and ORB-SLAM3's monocular front ends read it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from caustic_ros.core.camera_model import CameraModel, StereoCalibration
from caustic_ros.core.feature_tracker import FeatureTracker
from caustic_ros.core.features import FeatureConfig, Features
from caustic_ros.core.photometric import grey_image
from caustic_ros.core.stereo_features import StereoFeatures, stereo_correspondences
from caustic_ros.errors import GeometryError
from caustic_ros.pipeline.stage import FEATURE_CLOUD, FeatureCloud, Output, StageResult, StereoFrame


@dataclasses.dataclass(frozen=True, eq=False)
class StereoFeatureSet:
    """The features stage's value for one pair.

    Attributes:
        left: the left camera's tracked features.
        ids: ``(N,) int64`` their ids.
        left_uv: ``(N, 2) float64`` raw left pixels.
        right_uv: ``(N, 2) float64`` raw right pixels, NaN where no stereo match.
        cloud: the published message's content.
    """

    left: Features
    ids: np.ndarray
    left_uv: np.ndarray
    right_uv: np.ndarray
    cloud: FeatureCloud


@dataclasses.dataclass
class FeatureCounts:
    pairs: int = 0
    features_sum: int = 0
    stereo_sum: int = 0
    #: Features of single-camera frames, which have no right image to be matched in.
    mono_features_sum: int = 0
    counts: list[int] = dataclasses.field(default_factory=list)


class FeatureStage:
    """Caustic-free features of each stereo pair (the mask stage must run before it).

    Args:
        namespace: the rig's namespace its topic goes under (``/stereo``).
        config: the detector, tracker and stereo parameters.
        masks_stage: the frame stage whose value carries each camera's ``mask``.
    """

    name: ClassVar[str] = "features"

    def __init__(self, namespace: str, config: FeatureConfig | None = None, *, masks_stage: str = "masks") -> None:
        self.namespace = namespace
        self.config = config or FeatureConfig()
        self.masks_stage = masks_stage
        self.tracker = FeatureTracker(self.config)
        self.counts = FeatureCounts()
        self._calibration: StereoCalibration | None = None
        self._previous: tuple[float, np.ndarray, np.ndarray] | None = None  # stamp, ids, normalised

    def outputs(self) -> dict[str, str]:
        return {"features": FEATURE_CLOUD}

    def process(self, pair: StereoFrame, upstream: Mapping[str, StageResult]) -> StageResult:
        """Track, match and package the features of one pair.

        Raises:
            GeometryError: a pair without camera_info, left and right of different sizes, a
                calibration that is not a rectified pair.
            ConfigError: a mask of another size than its image.
        """
        if pair.right is None:
            return self._process_mono(pair)
        calibration = self._calibration_for(pair)
        left_mask = _mask_of(pair.left_results.get(self.masks_stage))
        right_mask = _mask_of(pair.right_results.get(self.masks_stage))
        if pair.left.image.shape[:2] != pair.right.image.shape[:2]:
            msg = (f"left and right images differ in size: {pair.left.image.shape[1]}x{pair.left.image.shape[0]} "
                   f"and {pair.right.image.shape[1]}x{pair.right.image.shape[0]}")
            raise GeometryError(msg)
        # The left luminance once, for the tracker and the stereo matching both.
        left_grey = grey_image(pair.left.image)
        left = self._track_left(pair, left_grey, left_mask)
        stereo = stereo_correspondences(left_grey, pair.right.image, left, calibration, left_mask=left_mask,
                                        right_mask=right_mask, config=self.config)
        left_uv = left.points.astype(np.float64)
        right_uv = stereo.right_points.astype(np.float64)
        cloud = self._cloud(pair.left.stamp_s, left, left_uv, right_uv, calibration, stereo)
        self._count(left, stereo.matched)
        value = StereoFeatureSet(left=left, ids=left.ids, left_uv=left_uv, right_uv=right_uv, cloud=cloud)
        output = Output(self.namespace, "features", FEATURE_CLOUD, cloud, pair.stamp_ns, pair.left.frame_id)
        return StageResult(value=value, outputs=(output,))

    def _process_mono(self, pair: StereoFrame) -> StageResult:
        """A single camera's frame: its tracked features as camera 0, the point channels zero
        (nothing to triangulate from one view), under the camera's own namespace."""
        model = pair.left.camera_model
        if model is None:
            msg = f"features need the calibration: no {pair.left.camera}/camera_info before this frame"
            raise GeometryError(msg)
        left_grey = grey_image(pair.left.image)
        left = self._track_left(pair, left_grey, _mask_of(pair.left_results.get(self.masks_stage)))
        left_uv = left.points.astype(np.float64)
        left_norm = model.undistort_points(left_uv)
        cloud = FeatureCloud(feature_ids=left.ids.copy(), camera_ids=np.zeros(len(left), np.int64),
                             normalised=left_norm, pixels=left_uv,
                             velocities=self._normalised_velocities(pair.left.stamp_s, left.ids, left_norm),
                             points=np.zeros((len(left), 3)))
        self._count(left, None)
        value = StereoFeatureSet(left=left, ids=left.ids, left_uv=left_uv,
                                 right_uv=np.full_like(left_uv, np.nan), cloud=cloud)
        output = Output(self.namespace, "features", FEATURE_CLOUD, cloud, pair.stamp_ns, pair.left.frame_id)
        return StageResult(value=value, outputs=(output,))

    def _track_left(self, pair: StereoFrame, grey: np.ndarray, mask: np.ndarray | None) -> Features:
        masks = pair.left_results.get(self.masks_stage)
        return self.tracker.track(grey, mask, pair.left.stamp_s, None if masks is None else getattr(masks, "gain", None))

    def summary(self) -> dict[str, Any]:
        counts = self.counts
        stereo_features = counts.features_sum - counts.mono_features_sum
        return {"pairs": counts.pairs,
                "features_per_frame_mean": counts.features_sum / counts.pairs if counts.pairs else None,
                "features_per_frame_median": float(np.median(counts.counts)) if counts.counts else None,
                # None for a single camera: there is no right image to match in.
                "stereo_matched_share": counts.stereo_sum / stereo_features if stereo_features else None,
                "tracker_restarts": self.tracker.restarts}

    def _calibration_for(self, pair: StereoFrame) -> StereoCalibration:
        left, right = pair.left.camera_model, pair.right.camera_model
        if left is None or right is None:
            missing = " and ".join(f.camera + "/camera_info" for f in (pair.left, pair.right) if f.camera_model is None)
            msg = f"features need the calibration: no {missing} before this frame"
            raise GeometryError(msg)
        if self._calibration is None or not (_same(self._calibration.left, left)
                                             and _same(self._calibration.right, right)):
            self._calibration = StereoCalibration.create(left, right)
        return self._calibration

    def _cloud(self, stamp_s: float, left: Features, left_uv: np.ndarray, right_uv: np.ndarray,
               calibration: StereoCalibration, stereo: StereoFeatures | None = None) -> FeatureCloud:
        matched = np.isfinite(right_uv[:, 0])
        left_norm = calibration.left.undistort_points(left_uv)
        right_norm = calibration.right.undistort_points(right_uv[matched])
        points = np.zeros((len(left), 3))
        if matched.any():
            if stereo is not None and stereo.left_rectified is not None and stereo.right_rectified is not None:
                # The matching rectified these points already to measure their disparities.
                left_rect, right_rect = stereo.left_rectified[matched], stereo.right_rectified[matched]
            else:
                left_rect = calibration.left.rectify_points(left_uv[matched])
                right_rect = calibration.right.rectify_points(right_uv[matched])
            triangulated = calibration.triangulate(left_rect, right_rect)
            points[matched] = np.nan_to_num(triangulated, nan=0.0)
        velocities = self._normalised_velocities(stamp_s, left.ids, left_norm)
        ids = np.concatenate([left.ids, left.ids[matched]])
        return FeatureCloud(
            feature_ids=ids, camera_ids=np.concatenate([np.zeros(len(left), np.int64),
                                                        np.ones(int(matched.sum()), np.int64)]),
            normalised=np.vstack([left_norm, right_norm]), pixels=np.vstack([left_uv, right_uv[matched]]),
            velocities=np.vstack([velocities, velocities[matched]]), points=np.vstack([points, points[matched]]))

    def _normalised_velocities(self, stamp_s: float, ids: np.ndarray, normalised: np.ndarray) -> np.ndarray:
        """Velocity of each feature's normalised point since the previous pair (VINS-Fusion's
        ``pts_velocity``), zero for new features."""
        velocities = np.zeros_like(normalised)
        previous = self._previous
        if previous is not None and stamp_s > previous[0] and len(ids) and len(previous[1]):
            order = np.argsort(previous[1], kind="stable")
            known = previous[1][order]
            slot = np.minimum(np.searchsorted(known, ids), len(known) - 1)
            seen = known[slot] == ids
            dt = stamp_s - previous[0]
            velocities[seen] = (normalised[seen] - previous[2][order[slot[seen]]]) / dt
        self._previous = (stamp_s, ids.copy(), normalised.copy())
        return velocities

    def _count(self, left: Features, matched: np.ndarray | None) -> None:
        self.counts.pairs += 1
        self.counts.features_sum += len(left)
        if matched is None:
            self.counts.mono_features_sum += len(left)
        else:
            self.counts.stereo_sum += int(matched.sum())
        self.counts.counts.append(len(left))


def _mask_of(result: Any) -> np.ndarray | None:
    """The caustic mask (255 = caustic) of a mask stage value, or None without one."""
    return None if result is None else result.caustic_mask


def _same(a: CameraModel, b: CameraModel) -> bool:
    return (a.width, a.height) == (b.width, b.height) and np.array_equal(a.K, b.K) and np.array_equal(a.D, b.D) \
        and np.array_equal(a.R, b.R) and np.array_equal(a.P, b.P)


def stereo_points_from_cloud(cloud: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A feature message (``sensor_msgs/PointCloud`` in this layout, rclpy or rosbags) back into
    ``ids (N,) int64``, ``left_uv (N, 2)`` and ``right_uv (N, 2)`` (NaN without a match).

    Raises:
        GeometryError: a message without the ``feature_id``, ``camera_id``, ``u``, ``v``
            channels, or channels of different lengths.
    """
    channels = {channel.name: np.asarray(channel.values, dtype=np.float64) for channel in cloud.channels}
    missing = [name for name in ("feature_id", "camera_id", "u", "v") if name not in channels]
    if missing:
        msg = f"feature message lacks the channels {', '.join(missing)} (VINS-Fusion's layout)"
        raise GeometryError(msg)
    lengths = {name: len(values) for name, values in channels.items()}
    if len(set(lengths.values())) > 1:
        msg = f"feature message channels differ in length: {lengths}"
        raise GeometryError(msg)
    ids, cameras = channels["feature_id"].astype(np.int64), channels["camera_id"]
    uv = np.column_stack([channels["u"], channels["v"]])
    left = cameras == 0
    right_of = {int(feature_id): row for feature_id, row in zip(ids[cameras == 1], uv[cameras == 1])}
    right_uv = np.array([right_of.get(int(feature_id), (np.nan, np.nan)) for feature_id in ids[left]],
                        dtype=np.float64).reshape(-1, 2)
    return ids[left], uv[left], right_uv
