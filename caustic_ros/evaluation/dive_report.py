"""What a replayed dive shows: masks and features on a few frames, and the odometry against the truth.

Reads a bag written by ``caustic-ros replay`` (the demo's) and gathers, per stereo rig, the
odometry's poses and, where the bag carries one (a synthetic dive's
``/ground_truth/odometry``, or a vehicle's navigation solution), the true poses; the
odometry is scored against them after a rigid alignment without scale
(:mod:`caustic_ros.evaluation.trajectory_metrics`). It also picks frames of the first
camera with their masks and features for a contact sheet.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from caustic_ros.evaluation.trajectory_metrics import (
    AbsoluteTrajectoryError,
    StampedPoses,
    absolute_trajectory_error,
    path_length_m,
)
from caustic_ros.io.bag_reader import open_bag
from caustic_ros.io.image_codec import decode_any

ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
#: Where synthetic dives (``caustic-ros synth --bag``) put the true pose of the left camera.
TRUTH_TOPIC = "/ground_truth/odometry"


@dataclasses.dataclass(frozen=True)
class SampleFrame:
    """One frame of the first camera: image, its caustic mask and its features (camera 0), and
    where the bag has them its caustic gain (``(H, W) float32``) and flattened image."""

    image: np.ndarray
    mask: np.ndarray
    features: np.ndarray  # (N, 2) pixels
    stereo_matched: np.ndarray  # (N,) bool
    gain: np.ndarray | None = None
    flattened: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class OdometryReport:
    """The odometry of one rig against the truth.

    Attributes:
        topic: the odometry topic.
        estimated, truth: the two trajectories (``truth`` None without one).
        ate: absolute trajectory error after rigid alignment (None without truth).
        end_drift_m: distance between the aligned last estimate and the last true pose.
    """

    topic: str
    estimated: StampedPoses
    truth: StampedPoses | None
    ate: AbsoluteTrajectoryError | None
    end_drift_m: float | None

    @property
    def path_length_m(self) -> float:
        return path_length_m(self.estimated.poses)

    @property
    def true_length_m(self) -> float | None:
        return None if self.truth is None else path_length_m(self.truth.poses)

    def aligned_positions(self) -> tuple[np.ndarray, np.ndarray | None]:
        """``(N, 3)`` estimated positions in the truth's frame (after the alignment) and the true ones."""
        if self.truth is None or self.ate is None:
            return self.estimated.positions, None
        positions = self.estimated.positions @ self.ate.alignment[:3, :3].T + self.ate.alignment[:3, 3]
        return positions, self.truth.positions

    def lines(self) -> list[str]:
        line = f"{self.topic}: {len(self.estimated)} poses, path {self.path_length_m:.2f} m"
        if self.ate is None or self.truth is None:
            return [line + " (no ground truth in the bag)"]
        return [line + f" (true {self.true_length_m:.2f} m); ATE {1000 * self.ate.rmse_m:.1f} mm RMSE = "
                f"{self.ate.rmse_percent_of_distance:.2f} % of the distance, drift at the end "
                f"{1000 * (self.end_drift_m or 0.0):.1f} mm (target ATE <= 2 %)"]

    def to_dict(self) -> dict[str, Any]:
        return {"topic": self.topic, "poses": len(self.estimated), "path_length_m": self.path_length_m,
                "true_length_m": self.true_length_m,
                "ate_rmse_m": None if self.ate is None else self.ate.rmse_m,
                "ate_percent_of_distance": None if self.ate is None else self.ate.rmse_percent_of_distance,
                "end_drift_m": self.end_drift_m}


def pose_of(odometry: Any) -> np.ndarray:
    """``(4, 4)`` pose of a ``nav_msgs/Odometry`` (rosbags or rclpy)."""
    p, q = odometry.pose.pose.position, odometry.pose.pose.orientation
    x, y, z, w = q.x, q.y, q.z, q.w
    pose = np.eye(4)
    pose[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    pose[:3, 3] = [p.x, p.y, p.z]
    return pose


def odometry_reports(bag_path: str | Path, *, truth_topic: str = TRUTH_TOPIC) -> list[OdometryReport]:
    """Every ``<rig>/odometry`` of a replayed bag against ``truth_topic`` (matched by stamp)."""
    trajectories: dict[str, list[tuple[float, np.ndarray]]] = {}
    truth: list[tuple[float, np.ndarray]] = []
    with open_bag(Path(bag_path)) as bag:
        for message in bag.messages():
            connection = message.connection
            if connection.msgtype != ODOMETRY_TYPE:
                continue
            odometry = bag.deserialize(message.data, ODOMETRY_TYPE)
            stamp = odometry.header.stamp.sec + 1e-9 * odometry.header.stamp.nanosec
            if connection.topic == truth_topic:
                truth.append((stamp, pose_of(odometry)))
            elif connection.topic.endswith("/odometry"):
                trajectories.setdefault(connection.topic, []).append((stamp, pose_of(odometry)))
    true_poses = _stamped(truth) if len(truth) >= 2 else None
    reports = []
    for topic, samples in sorted(trajectories.items()):
        estimated = _stamped(samples)
        ate = drift = None
        if true_poses is not None and len(estimated) >= 3:
            ate = absolute_trajectory_error(estimated, true_poses)
            aligned = estimated.positions @ ate.alignment[:3, :3].T + ate.alignment[:3, 3]
            last_true = true_poses.positions[int(np.argmin(np.abs(true_poses.stamps_s - estimated.stamps_s[-1])))]
            drift = float(np.linalg.norm(aligned[-1] - last_true))
        reports.append(OdometryReport(topic=topic, estimated=estimated, truth=true_poses, ate=ate, end_drift_m=drift))
    return reports


def sample_frames(bag_path: str | Path, count: int, *, camera: str | None = None) -> list[SampleFrame]:
    """``count`` frames of one camera (default: the first with masks) spread over the bag, with
    their masks and, where the bag has them, the features the rig published for them."""
    images: dict[tuple[str, int], tuple[bytes, str]] = {}
    masks: dict[tuple[str, int], bytes] = {}
    light: dict[str, dict[tuple[str, int], bytes]] = {"/caustic_gain": {}, "/image_flattened": {}}
    clouds: dict[int, bytes] = {}
    with open_bag(Path(bag_path)) as bag:
        for message in bag.messages():
            topic, msgtype = message.connection.topic, message.connection.msgtype
            if topic.endswith("/caustic_mask") and msgtype == "sensor_msgs/msg/Image":
                masks[(topic.removesuffix("/caustic_mask"), _stamp_ns(bag.deserialize(message.data, msgtype)))] = \
                    message.data
            elif topic.endswith(tuple(light)) and msgtype == "sensor_msgs/msg/Image":
                suffix = "/" + topic.rsplit("/", 1)[1]
                light[suffix][(topic.removesuffix(suffix), _stamp_ns(bag.deserialize(message.data, msgtype)))] = \
                    message.data
            elif topic.endswith("/features") and msgtype == "sensor_msgs/msg/PointCloud":
                clouds[_stamp_ns(bag.deserialize(message.data, msgtype))] = message.data
            elif msgtype in IMAGE_TYPES and (topic.endswith("/image_raw") or topic.endswith("/image_raw/compressed")):
                camera_name = topic.removesuffix("/compressed").rsplit("/", 1)[0]
                images[(camera_name, _stamp_ns(bag.deserialize(message.data, msgtype)))] = (message.data, msgtype)
        keys = sorted(key for key in masks if key in images)
        if not keys:
            return []
        chosen = camera or keys[0][0]
        samples = []
        for key in _spread(keys, count, chosen):
            data, msgtype = images[key]
            image = decode_any(bag.deserialize(data, msgtype), msgtype)
            mask = decode_any(bag.deserialize(masks[key], "sensor_msgs/msg/Image"), "sensor_msgs/msg/Image")
            points, matched = np.zeros((0, 2)), np.zeros(0, bool)
            if key[1] in clouds and chosen.endswith("/left"):
                points, matched = _left_features(bag.deserialize(clouds[key[1]], "sensor_msgs/msg/PointCloud"))
            gain, flat = (decode_any(bag.deserialize(light[suffix][key], "sensor_msgs/msg/Image"),
                                     "sensor_msgs/msg/Image") if key in light[suffix] else None
                          for suffix in ("/caustic_gain", "/image_flattened"))
            samples.append(SampleFrame(image=image, mask=mask, features=points, stereo_matched=matched, gain=gain,
                                       flattened=flat))
    return samples


@dataclasses.dataclass(frozen=True)
class CorrectedKeyframe:
    """A keyframe the correct stage wrote: the frame, its mask, the corrected image and disparity.

    Attributes:
        image, mask, corrected: ``(H, W[, 3]) uint8`` as recorded and as published.
        replaced: ``(H, W) uint8``, 255 where a pixel was replaced.
        disparity: ``(Hr, Wr) float32`` rectified disparity, NaN unknown, or None (homography pair).
    """

    image: np.ndarray
    mask: np.ndarray
    corrected: np.ndarray
    replaced: np.ndarray
    disparity: np.ndarray | None


def corrected_keyframes(bag_path: str | Path, count: int, *, camera: str | None = None) -> list[CorrectedKeyframe]:
    """``count`` corrected keyframes of one camera (default: the first with any) spread over a replayed bag."""
    wanted = {"image_corrected": "corrected", "correction_mask": "replaced", "caustic_mask": "mask",
              "keyframe_disparity": "disparity"}
    parts: dict[tuple[str, int], dict[str, tuple[bytes, str]]] = {}
    with open_bag(Path(bag_path)) as bag:
        for message in bag.messages():
            topic, msgtype = message.connection.topic, message.connection.msgtype
            camera_name, _, last = topic.rpartition("/")
            if last in wanted:
                key = (camera_name, _stamp_ns(bag.deserialize(message.data, msgtype)))
                parts.setdefault(key, {})[wanted[last]] = (message.data, msgtype)
            elif msgtype in IMAGE_TYPES and (topic.endswith("/image_raw") or topic.endswith("/image_raw/compressed")):
                key = (topic.removesuffix("/compressed").rsplit("/", 1)[0],
                       _stamp_ns(bag.deserialize(message.data, msgtype)))
                parts.setdefault(key, {})["image"] = (message.data, msgtype)
        keys = sorted(key for key, found in parts.items() if {"image", "mask", "corrected", "replaced"} <= set(found))
        if not keys:
            return []
        keyframes = []
        for key in _spread(keys, count, camera or keys[0][0]):
            found = parts[key]

            def decoded(name: str) -> np.ndarray:
                data, msgtype = found[name]
                return decode_any(bag.deserialize(data, msgtype), msgtype)

            disparity = None
            if "disparity" in found:
                data, msgtype = found["disparity"]
                message = bag.deserialize(data, msgtype)
                values = decode_any(message.image, "sensor_msgs/msg/Image").astype(np.float32)
                disparity = np.where(values < message.min_disparity, np.nan, values).astype(np.float32)
            keyframes.append(CorrectedKeyframe(image=decoded("image"), mask=decoded("mask"),
                                               corrected=decoded("corrected"), replaced=decoded("replaced"),
                                               disparity=disparity))
    return keyframes


def _spread(keys: list[tuple[str, int]], count: int, camera: str) -> list[tuple[str, int]]:
    """``count`` of one camera's ``(camera, stamp)`` keys, evenly spread over the sorted ones."""
    mine = [key for key in keys if key[0] == camera]
    return mine[::max(1, len(mine) // max(1, count))][:count]


def _left_features(cloud: Any) -> tuple[np.ndarray, np.ndarray]:
    channels = {channel.name: np.asarray(channel.values) for channel in cloud.channels}
    left = channels["camera_id"] == 0
    right_ids = set(channels["feature_id"][~left].tolist())
    points = np.column_stack([channels["u"][left], channels["v"][left]])
    matched = np.array([feature_id in right_ids for feature_id in channels["feature_id"][left].tolist()], bool)
    return points, matched


def _stamp_ns(message: Any) -> int:
    return int(message.header.stamp.sec) * 1_000_000_000 + int(message.header.stamp.nanosec)


def _stamped(samples: list[tuple[float, np.ndarray]]) -> StampedPoses:
    samples = sorted(samples, key=lambda item: item[0])
    unique = [samples[0]] + [b for a, b in zip(samples, samples[1:]) if b[0] > a[0]]
    return StampedPoses.create(np.array([s for s, _ in unique]), np.stack([p for _, p in unique]))
