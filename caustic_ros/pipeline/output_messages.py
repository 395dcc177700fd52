"""Stage outputs -> ROS messages, for rclpy (the nodes) and rosbags (the replay) alike.

Both libraries build a message from keyword arguments with the same field names; they
differ in where the classes come from and in how array fields are given (``bytes`` and
``array.array`` for rclpy, numpy arrays for rosbags). :class:`MessageTypes` holds those
differences, :func:`output_message` does the rest once, so that the live node and the
replay publish the same messages.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from caustic_ros.errors import ConfigError
from caustic_ros.io.image_codec import encode_compressed, encode_image
from caustic_ros.pipeline.stage import (
    BGR8_IMAGE,
    DISPARITY_IMAGE,
    ENCODED_IMAGE,
    FEATURE_CLOUD,
    MONO8_IMAGE,
    ODOMETRY,
    PATH,
    PNG_IMAGE,
    DisparityPayload,
    EncodedImage,
    FeatureCloud,
    OdometryPose,
    Output,
    PathPoses,
)


@dataclasses.dataclass(frozen=True)
class MessageTypes:
    """How one ROS library builds messages.

    Attributes:
        message_class: ``"sensor_msgs/msg/Image"`` -> the class.
        byte_array: bytes -> a ``uint8[]`` field value.
        float32_array: ``(N,)`` float32 array -> a ``float32[]`` field value.
    """

    message_class: Callable[[str], Any]
    byte_array: Callable[[bytes], Any]
    float32_array: Callable[[np.ndarray], Any]

    @classmethod
    def from_typestore(cls, typestore: Any) -> MessageTypes:
        """rosbags' classes (``typestore.types``); arrays as numpy arrays."""
        return cls(message_class=lambda name: typestore.types[name],
                   byte_array=lambda data: np.frombuffer(data, np.uint8),
                   float32_array=lambda values: np.ascontiguousarray(values, dtype=np.float32))

    def make(self, type_name: str, /, **fields: Any) -> Any:
        return self.message_class(type_name)(**fields)

    def header(self, stamp_ns: int, frame_id: str) -> Any:
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return self.make("std_msgs/msg/Header", stamp=self.make("builtin_interfaces/msg/Time", sec=sec,
                                                                 nanosec=nanosec), frame_id=frame_id)


#: The ROS type each output kind is published as.
MESSAGE_TYPE_NAMES = {
    MONO8_IMAGE: "sensor_msgs/msg/Image",
    BGR8_IMAGE: "sensor_msgs/msg/Image",
    PNG_IMAGE: "sensor_msgs/msg/CompressedImage",
    FEATURE_CLOUD: "sensor_msgs/msg/PointCloud",
    ODOMETRY: "nav_msgs/msg/Odometry",
    PATH: "nav_msgs/msg/Path",
    DISPARITY_IMAGE: "stereo_msgs/msg/DisparityImage",
    ENCODED_IMAGE: "sensor_msgs/msg/Image",
}


def output_message(output: Output, types: MessageTypes) -> Any:
    """The message for one stage output, with the source's header.

    Raises:
        ConfigError: an output kind without a message form.
    """
    header = types.header(output.stamp_ns, output.frame_id)
    if output.kind in (MONO8_IMAGE, BGR8_IMAGE, ENCODED_IMAGE):
        if output.kind == ENCODED_IMAGE:
            encoded: EncodedImage = output.payload
            fields = encode_image(encoded.image, encoded.encoding)
        else:
            fields = encode_image(output.payload, "mono8" if output.kind == MONO8_IMAGE else "bgr8")
        return types.make("sensor_msgs/msg/Image", header=header, height=fields.height, width=fields.width,
                          encoding=fields.encoding, is_bigendian=fields.is_bigendian, step=fields.step,
                          data=types.byte_array(fields.data))
    if output.kind == PNG_IMAGE:
        fmt, payload = encode_compressed(output.payload, "png", encoding="mono8")
        return types.make("sensor_msgs/msg/CompressedImage", header=header, format=fmt,
                          data=types.byte_array(payload))
    if output.kind == FEATURE_CLOUD:
        return _feature_cloud(header, output.payload, types)
    if output.kind == ODOMETRY:
        return _odometry(header, output.payload, types)
    if output.kind == PATH:
        return _path(header, output.payload, types)
    if output.kind == DISPARITY_IMAGE:
        return _disparity(header, output.payload, types)
    msg = f"no message form for stage output kind {output.kind!r}"
    raise ConfigError(msg)


def _feature_cloud(header: Any, cloud: FeatureCloud, types: MessageTypes) -> Any:
    """VINS-Fusion's feature-tracker layout: ``points`` (x, y, 1), then the named channels."""
    points = [types.make("geometry_msgs/msg/Point32", x=float(x), y=float(y), z=1.0) for x, y in cloud.normalised]
    channels = [types.make("sensor_msgs/msg/ChannelFloat32", name=name, values=types.float32_array(values))
                for name, values in cloud.channels()]
    return types.make("sensor_msgs/msg/PointCloud", header=header, points=points, channels=channels)


def _pose(types: MessageTypes, pose: np.ndarray) -> Any:
    quaternion = rotation_to_quaternion(pose[:3, :3])
    return types.make(
        "geometry_msgs/msg/Pose",
        position=types.make("geometry_msgs/msg/Point", x=float(pose[0, 3]), y=float(pose[1, 3]), z=float(pose[2, 3])),
        orientation=types.make("geometry_msgs/msg/Quaternion", x=quaternion[0], y=quaternion[1], z=quaternion[2],
                               w=quaternion[3]))


def _odometry(header: Any, odometry: OdometryPose, types: MessageTypes) -> Any:
    vector = "geometry_msgs/msg/Vector3"
    linear, angular = odometry.linear_velocity, odometry.angular_velocity
    twist = types.make("geometry_msgs/msg/Twist",
                       linear=types.make(vector, x=float(linear[0]), y=float(linear[1]), z=float(linear[2])),
                       angular=types.make(vector, x=float(angular[0]), y=float(angular[1]), z=float(angular[2])))
    return types.make(
        "nav_msgs/msg/Odometry", header=header, child_frame_id=odometry.child_frame_id,
        pose=types.make("geometry_msgs/msg/PoseWithCovariance", pose=_pose(types, odometry.pose),
                        covariance=np.asarray(odometry.pose_covariance, np.float64).reshape(36)),
        twist=types.make("geometry_msgs/msg/TwistWithCovariance", twist=twist,
                         covariance=np.asarray(odometry.twist_covariance, np.float64).reshape(36)))


def _path(header: Any, path: PathPoses, types: MessageTypes) -> Any:
    poses = [types.make("geometry_msgs/msg/PoseStamped", header=types.header(stamp_ns, header.frame_id),
                        pose=_pose(types, pose)) for stamp_ns, pose in zip(path.stamps_ns, path.poses)]
    return types.make("nav_msgs/msg/Path", header=header, poses=poses)


def _disparity(header: Any, disparity: DisparityPayload, types: MessageTypes) -> Any:
    """As stereo_image_proc's disparity node fills it: 32FC1 image, invalid = min_disparity - 1."""
    values = np.asarray(disparity.disparity, np.float32)
    invalid = np.float32(disparity.min_disparity - 1.0)
    fields = encode_image(np.where(np.isfinite(values), values, invalid).astype(np.float32), "32FC1")
    image = types.make("sensor_msgs/msg/Image", header=header, height=fields.height, width=fields.width,
                       encoding=fields.encoding, is_bigendian=fields.is_bigendian, step=fields.step,
                       data=types.byte_array(fields.data))
    window = types.make("sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=fields.height,
                        width=fields.width, do_rectify=False)
    return types.make("stereo_msgs/msg/DisparityImage", header=header, image=image, f=float(disparity.focal_px),
                      t=float(disparity.baseline_m), valid_window=window,
                      min_disparity=float(disparity.min_disparity), max_disparity=float(disparity.max_disparity),
                      delta_d=1.0 / 16.0)


def rotation_to_quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """``(3, 3)`` rotation matrix -> unit quaternion ``(x, y, z, w)`` with ``w >= 0`` (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s
    quaternion = np.array(q) / np.linalg.norm(q)
    if quaternion[3] < 0:
        quaternion = -quaternion
    return tuple(float(v) for v in quaternion)  # type: ignore[return-value]
