"""Stages: one processing step written once and driven by the live node, ``run`` and the replay.

A stage takes a decoded camera :class:`Frame` (or, for stereo stages, a
:class:`StereoFrame` with the results of the stages before it) and returns a
:class:`StageResult`: the value the next stage reads and the :class:`Output` records it
asks to publish. Outputs are plain data (arrays, records) with the topic they go to and
the source's stamp and frame; the node turns them into rclpy messages, the replay into
bag records (``caustic_ros.io.output_messages``), so a stage knows nothing of ROS.

Frame stages (masks) see each camera frame on its own and may run side by side; stereo
stages (features, odometry) see synchronised pairs of a rig in stamp order, one at a time,
and may keep state between them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar, Protocol

import numpy as np

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.pipeline.mask_processor import MaskProcessor, MaskResult

#: Output kinds and what their payload is.
MONO8_IMAGE = "mono8_image"  # (H, W) uint8, published as sensor_msgs/Image mono8
BGR8_IMAGE = "bgr8_image"  # (H, W, 3) uint8 BGR, published as sensor_msgs/Image bgr8 (debug views)
PNG_IMAGE = "png_image"  # (H, W) uint8, published as sensor_msgs/CompressedImage png
FEATURE_CLOUD = "feature_cloud"  # FeatureCloud, published as sensor_msgs/PointCloud
ODOMETRY = "odometry"  # OdometryPose, published as nav_msgs/Odometry
PATH = "path"  # PathPoses, published as nav_msgs/Path
DISPARITY_IMAGE = "disparity_image"  # DisparityPayload, published as stereo_msgs/DisparityImage
ENCODED_IMAGE = "encoded_image"  # EncodedImage, published as sensor_msgs/Image in its own encoding

#: Channel names of the feature message, in VINS-Fusion's order (its estimator reads them by
#: index: 0..5, and 6..8 whenever there are more than six).
FEATURE_CHANNELS = ("feature_id", "camera_id", "u", "v", "velocity_x", "velocity_y", "point_x", "point_y",
                    "point_z")


@dataclasses.dataclass(frozen=True)
class FeatureCloud:
    """One stereo frame's features in VINS-Fusion's feature-tracker layout.

    Attributes:
        feature_ids: ``(N,) int64`` persistent ids (a feature seen by both cameras has one id).
        camera_ids: ``(N,) int`` 0 = left, 1 = right.
        normalised: ``(N, 2) float64`` undistorted normalised coordinates ``(x, y)``: the
            ray ``(x, y, 1)`` in the camera's optical frame (the message's ``points``).
        pixels: ``(N, 2)`` raw pixel coordinates ``(u, v)``.
        velocities: ``(N, 2)`` velocity of ``normalised`` in 1/s, as VINS-Fusion's tracker
            computes it.
        points: ``(N, 3)`` the stereo-triangulated point in the left camera's optical frame
            in metres, zeros where the feature has no stereo depth.
    """

    feature_ids: np.ndarray
    camera_ids: np.ndarray
    normalised: np.ndarray
    pixels: np.ndarray
    velocities: np.ndarray
    points: np.ndarray

    def __len__(self) -> int:
        return int(self.feature_ids.shape[0])

    def channels(self) -> list[tuple[str, np.ndarray]]:
        """``(name, (N,) float32 values)`` in :data:`FEATURE_CHANNELS` order."""
        columns = [self.feature_ids, self.camera_ids, self.pixels[:, 0], self.pixels[:, 1], self.velocities[:, 0],
                   self.velocities[:, 1], self.points[:, 0], self.points[:, 1], self.points[:, 2]]
        return [(name, np.asarray(values, dtype=np.float32)) for name, values in zip(FEATURE_CHANNELS, columns)]


@dataclasses.dataclass(frozen=True)
class OdometryPose:
    """An odometry estimate as ``nav_msgs/Odometry`` carries it.

    Attributes:
        pose: ``(4, 4) float64`` odom_T_child.
        linear_velocity, angular_velocity: ``(3,)`` in the child frame, m/s and rad/s.
        pose_covariance, twist_covariance: ``(6, 6)`` row-major (x, y, z, rot x, rot y, rot z).
        child_frame_id: the moving frame.
    """

    pose: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray
    pose_covariance: np.ndarray
    twist_covariance: np.ndarray
    child_frame_id: str


@dataclasses.dataclass(frozen=True)
class PathPoses:
    """A path as ``nav_msgs/Path`` carries it: stamps (ns) and ``(N, 4, 4)`` poses."""

    stamps_ns: tuple[int, ...]
    poses: np.ndarray


@dataclasses.dataclass(frozen=True)
class EncodedImage:
    """An image to publish in a given encoding (a camera's own, for outputs that stand in for its frames).

    Attributes:
        image: ``(H, W)`` or ``(H, W, 3)`` BGR, the dtype the encoding's depth needs.
        encoding: a ``sensor_msgs/Image`` encoding the codec writes (``rgb8``, ``bayer_rggb8``, ...).
    """

    image: np.ndarray
    encoding: str


@dataclasses.dataclass(frozen=True)
class DisparityPayload:
    """A rectified disparity map as ``stereo_msgs/DisparityImage`` carries it.

    Attributes:
        disparity: ``(H, W) float32`` in pixels, ``x_left - x_right``; NaN where unknown
            (published as ``min_disparity - 1``, stereo_image_proc's "invalid").
        focal_px: rectified focal length (0 when unknown).
        baseline_m: distance between the two views' centres (0 when not known in metres).
        min_disparity, max_disparity: the searched range.
    """

    disparity: np.ndarray
    focal_px: float
    baseline_m: float
    min_disparity: float
    max_disparity: float


@dataclasses.dataclass(frozen=True)
class Frame:
    """One decoded camera image.

    Attributes:
        camera: the camera's namespace (``/stereo/left``), the stream it belongs to.
        image: ``(H, W)`` or ``(H, W, C)`` decoded image, OpenCV channel order.
        stamp_ns: the header stamp in nanoseconds.
        frame_id: the header's frame id (the camera's optical frame).
        camera_model: its calibration, where a ``camera_info`` was seen.
        encoding: the source message's encoding (``sensor_msgs/Image``), or ``""`` (compressed).
    """

    camera: str
    image: np.ndarray
    stamp_ns: int
    frame_id: str = ""
    camera_model: CameraModel | None = None
    encoding: str = ""

    @classmethod
    def from_header(cls, camera: str, image: np.ndarray, header: Any,
                    camera_model: CameraModel | None = None, *, encoding: str = "") -> Frame:
        """The frame of a decoded image message, from its ``std_msgs/Header`` (rclpy or rosbags)."""
        return cls(camera=camera, image=image, stamp_ns=stamp_to_ns(header.stamp), frame_id=str(header.frame_id),
                   camera_model=camera_model, encoding=str(encoding))

    @property
    def stamp_s(self) -> float:
        return self.stamp_ns * 1e-9


def stamp_to_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` (rclpy or rosbags) in nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclasses.dataclass(frozen=True)
class StereoFrame:
    """A left and a right frame matched by stamp, with what earlier stages made of each.

    A single camera (no rig) goes through the same stages as a frame of its own: ``left`` is
    the camera's frame and ``right`` is None.
    """

    left: Frame
    right: Frame | None
    left_results: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    right_results: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def stamp_ns(self) -> int:
        """The left image's stamp: a stereo output carries the left header."""
        return self.left.stamp_ns

    @property
    def is_mono(self) -> bool:
        """A single camera's frame, no right partner."""
        return self.right is None


@dataclasses.dataclass(frozen=True)
class Output:
    """One message a stage asks to publish.

    Attributes:
        namespace: the camera's (or rig's) namespace the topic lives in.
        name: the topic's last part (``caustic_mask``); the topic is ``namespace/name``.
        kind: what ``payload`` is, e.g. :data:`MONO8_IMAGE`.
        payload: the data.
        stamp_ns, frame_id: the header to give it (the source image's).
    """

    namespace: str
    name: str
    kind: str
    payload: Any
    stamp_ns: int
    frame_id: str

    @property
    def topic(self) -> str:
        return f"{self.namespace}/{self.name}"


@dataclasses.dataclass(frozen=True)
class StageResult:
    """What a stage made of one input: ``value`` for the stages after it, ``outputs`` to publish."""

    value: Any
    outputs: tuple[Output, ...] = ()


class FrameStage(Protocol):
    """A stage that takes each camera frame on its own."""

    name: ClassVar[str]

    def process(self, frame: Frame) -> StageResult: ...

    def outputs(self) -> dict[str, str]:
        """The topics (last parts) it publishes per camera with its current settings, and their kinds."""
        ...


class MaskStage:
    """The caustic mask stage (paper Sec. 3.1) over a :class:`MaskProcessor`.

    Its value is the :class:`MaskResult`; it publishes ``caustic_mask`` (mono8, 255 =
    caustic), and where asked ``caustic_probability``, ``caustic_mask/compressed``, and for a
    light-field model ``caustic_gain`` (32FC1) and ``image_flattened``.
    """

    name: ClassVar[str] = "masks"

    def __init__(self, processor: MaskProcessor, *, compressed_mask: bool = False) -> None:
        self.processor = processor
        self.compressed_mask = compressed_mask

    def outputs(self) -> dict[str, str]:
        names = {"caustic_mask": MONO8_IMAGE}
        if self.compressed_mask:
            names["caustic_mask/compressed"] = PNG_IMAGE
        if self.processor.config.publish_probability:
            names["caustic_probability"] = MONO8_IMAGE
        if self.processor.config.publish_gain:
            names["caustic_gain"] = ENCODED_IMAGE
        if self.processor.config.publish_flattened:
            names["image_flattened"] = ENCODED_IMAGE
        return names

    def process(self, frame: Frame) -> StageResult:
        """Mask one frame.

        Raises:
            ImageEncodingError: an image the mask stage cannot take (too small).
            ModelError: the model failed.
        """
        result: MaskResult = self.processor.process(frame.image, stream=frame.camera, stamp_s=frame.stamp_s)

        def output(name: str, kind: str, payload: np.ndarray) -> Output:
            return Output(frame.camera, name, kind, payload, frame.stamp_ns, frame.frame_id)

        outputs = [output("caustic_mask", MONO8_IMAGE, result.mask)]
        if self.compressed_mask:
            outputs.append(output("caustic_mask/compressed", PNG_IMAGE, result.mask))
        if result.probability is not None:
            outputs.append(output("caustic_probability", MONO8_IMAGE, result.probability))
        if self.processor.config.publish_gain and result.gain is not None:
            outputs.append(output("caustic_gain", ENCODED_IMAGE, EncodedImage(result.gain, "32FC1")))
        if result.flattened is not None:
            outputs.append(output("image_flattened", ENCODED_IMAGE,
                                  EncodedImage(result.flattened, flattened_encoding(frame.encoding, result.flattened))))
        return StageResult(value=result, outputs=tuple(outputs))


#: Encodings whose decoded arrays :func:`~caustic_ros.core.light_field.flattened` returns as
#: they are, so the flattened frame goes out in the camera's own encoding.
_FLATTENED_KEPT = {"mono8": 1, "8UC1": 1, "mono16": 1, "16UC1": 1, "bgr8": 3, "rgb8": 3, "8UC3": 3, "bgr16": 3,
                   "rgb16": 3, "16UC3": 3, "bgra8": 4, "rgba8": 4, "bgra16": 4, "rgba16": 4}


def flattened_encoding(source_encoding: str, image: np.ndarray) -> str:
    """The encoding ``image_flattened`` is published in: the camera's own where the array fits it
    (Bayer mosaics are published debayered, compressed and float frames as mono8/bgr8 or 16)."""
    channels = 1 if image.ndim == 2 else image.shape[2]
    depth16 = image.dtype == np.uint16
    if _FLATTENED_KEPT.get(source_encoding) == channels and (("16" in source_encoding) == depth16):
        return source_encoding
    return {1: "mono", 3: "bgr", 4: "bgra"}[channels] + ("16" if depth16 else "8")
