"""Synthetic dive bags: a stereo rig gliding over a caustic seabed, recorded as rosbag2/MCAP.

The rig flies a straight lane at the scene's altitude by default, or one of the survey
paths of :mod:`caustic_ros.synth.paths` (lawnmower legs with turns, an orbit, a hover
with sway) at altitudes of its own; ``/ground_truth/odometry`` follows it either way.

Topics (Jazzy types, headers stamped with the frame time, as a camera driver would):

- ``/stereo/left/image_raw``, ``/stereo/right/image_raw``: ``sensor_msgs/Image`` bgr8, or
  ``.../image_raw/compressed``: ``sensor_msgs/CompressedImage`` jpeg with ``compressed``;
- ``/stereo/left/camera_info``, ``/stereo/right/camera_info``: ``sensor_msgs/CameraInfo``
  (plumb_bob, the right ``P`` carries ``Tx = -fx * baseline``);
- ``/ground_truth/odometry``: ``nav_msgs/Odometry`` of the left optical frame in ``world``;
- with ``ground_truth_masks``: ``/ground_truth/stereo/left/caustic_mask`` (and right),
  ``sensor_msgs/Image`` mono8, 255 = caustic, the paper's Sec. 3 masks of each frame.

The caustics move with wave time = frame time, so consecutive frames see the network
move on while the seabed stays, which is what the keyframe correction relies on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from caustic_ros.errors import ConfigError, ImageEncodingError
from caustic_ros.io.bag_writer import BagWriter, check_output_path
from caustic_ros.io.camera_model import camera_info_fields
from caustic_ros.synth.camera import PinholeCamera, StereoRig, Trajectory
from caustic_ros.synth.paths import PATH_KINDS, CameraPath, plan_dive
from caustic_ros.synth.render import render_frame, safe_altitude
from caustic_ros.synth.scene import SceneConfig, evaluation_scene_config
from caustic_ros.synth.seabed import EVALUATION_FAMILIES, KNOWN_FAMILIES

#: Header stamp of the first frame: a fixed epoch keeps bags byte-reproducible.
FIRST_STAMP_NS = 1_700_000_000_000_000_000
CAMERA_FRAMES = {"left": "stereo_left_optical", "right": "stereo_right_optical"}
WORLD_FRAME = "world"


@dataclass(frozen=True)
class DiveBagSummary:
    """What :func:`write_dive_bag` wrote.

    Attributes:
        path: the bag directory.
        frames: stereo (or mono) frames written.
        topics: topic names with their message counts.
        bytes_on_disk: total size of the bag directory.
        scene: the scene config the dive was rendered from.
        flight: the kind of path flown, one of :data:`~caustic_ros.synth.paths.PATH_KINDS`.
        altitudes_m: the altitudes it held (after clearing rock).
    """

    path: Path
    frames: int
    topics: dict[str, int]
    bytes_on_disk: int
    scene: SceneConfig
    flight: str = "lane"
    altitudes_m: tuple[float, ...] = ()


def _stamp(typestore: Any, stamp_ns: int) -> Any:
    return typestore.types["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000,
                                                          nanosec=stamp_ns % 1_000_000_000)


def _header(typestore: Any, stamp_ns: int, frame_id: str) -> Any:
    return typestore.types["std_msgs/msg/Header"](stamp=_stamp(typestore, stamp_ns), frame_id=frame_id)


def camera_info_message(typestore: Any, camera: PinholeCamera, header: Any, *, tx_m: float = 0.0) -> Any:
    """A ``sensor_msgs/CameraInfo`` of ``camera``; ``tx_m`` is the rig offset along x (right camera: baseline)."""
    fields = camera_info_fields(camera.to_camera_model(frame_id=header.frame_id, tx_m=tx_m))
    roi = typestore.types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                              do_rectify=False)
    return typestore.types["sensor_msgs/msg/CameraInfo"](
        header=header, height=fields.height, width=fields.width, distortion_model=fields.distortion_model,
        d=np.array(fields.d, np.float64), k=np.array(fields.k, np.float64), r=np.array(fields.r, np.float64),
        p=np.array(fields.p, np.float64), binning_x=0, binning_y=0, roi=roi)


def _image_message(typestore: Any, header: Any, image: np.ndarray, encoding: str) -> Any:
    channels = 1 if image.ndim == 2 else image.shape[2]
    return typestore.types["sensor_msgs/msg/Image"](
        header=header, height=image.shape[0], width=image.shape[1], encoding=encoding, is_bigendian=0,
        step=image.shape[1] * channels, data=np.ascontiguousarray(image).reshape(-1))


def _compressed_message(typestore: Any, header: Any, image: np.ndarray, quality: int) -> Any:
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 BGR image
        msg = "JPEG encoding failed"
        raise ImageEncodingError(msg)
    return typestore.types["sensor_msgs/msg/CompressedImage"](header=header, format="jpeg",
                                                              data=encoded.reshape(-1))


def _odometry_message(typestore: Any, header: Any, pose: np.ndarray, linear: np.ndarray,
                      angular: np.ndarray) -> Any:
    types = typestore.types
    rotation_vector, _ = cv2.Rodrigues(pose[:3, :3])
    angle = float(np.linalg.norm(rotation_vector))
    axis = rotation_vector.ravel() / angle if angle > 1e-12 else np.array([1.0, 0.0, 0.0])
    xyz = axis * np.sin(angle / 2)
    orientation = types["geometry_msgs/msg/Quaternion"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]),
                                                        w=float(np.cos(angle / 2)))
    position = types["geometry_msgs/msg/Point"](x=float(pose[0, 3]), y=float(pose[1, 3]), z=float(pose[2, 3]))
    vector3 = types["geometry_msgs/msg/Vector3"]
    twist = types["geometry_msgs/msg/Twist"](linear=vector3(x=float(linear[0]), y=float(linear[1]), z=float(linear[2])),
                                             angular=vector3(x=float(angular[0]), y=float(angular[1]),
                                                             z=float(angular[2])))
    return types["nav_msgs/msg/Odometry"](
        header=header, child_frame_id=CAMERA_FRAMES["left"],
        pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=types["geometry_msgs/msg/Pose"](position=position, orientation=orientation),
            covariance=np.zeros(36, np.float64)),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36, np.float64)))


def dive_scene(family: str, seed: int, *, depth_range_m: tuple[float, float] = (1.0, 2.2)) -> SceneConfig:
    """The scene of a lane dive: a family's random scene with a seabed big enough (1024 cells a
    side) to fly over; over an evaluation-only family the camera looks straight down, so the
    one strong object at the tile's centre stays in view."""
    return evaluation_scene_config(family, np.random.default_rng([seed, 0xD17E]), depth_range_m=depth_range_m,
                                   seabed_texels=1024,
                                   camera_tilt_deg=0.0 if family in EVALUATION_FAMILIES else None)


def write_dive_bag(path: Path | str, *, seed: int = 0, frames: int = 60, rate_hz: float = 10.0,
                   size: tuple[int, int] = (640, 480), compressed: bool = True, stereo: bool = True,
                   family: str = "mixed_bright", speed_mps: float = 0.2, jpeg_quality: int = 90,
                   ground_truth_masks: bool = False, overwrite: bool = False, flight: str = "lane",
                   altitudes_m: Sequence[float] | None = None) -> DiveBagSummary:
    """Render a dive and write it as a rosbag2 directory with MCAP storage (zstd chunks).

    Args:
        path: output bag directory (must not exist unless ``overwrite``).
        seed: seed of scene, trajectory and noise; the same arguments give the same messages.
        frames: number of frames per camera.
        rate_hz: frame rate; header stamps and wave time advance by ``1 / rate_hz``.
        size: ``(width, height)`` of each image.
        compressed: write ``image_raw/compressed`` JPEGs instead of raw bgr8 images.
        stereo: add the right camera (baseline 0.12 m); otherwise only ``/stereo/left``.
        family: scene family, one of :data:`~caustic_ros.synth.seabed.KNOWN_FAMILIES`.
        speed_mps: forward (mean) speed of the rig.
        jpeg_quality: JPEG quality of compressed images.
        ground_truth_masks: also write the ground-truth caustic masks (mono8).
        overwrite: replace an existing bag at ``path`` (only a rosbag2 directory).
        flight: the path flown, one of :data:`~caustic_ros.synth.paths.PATH_KINDS`; a path
            other than the lane, or a lane at given altitudes, is planned by
            :func:`~caustic_ros.synth.paths.plan_dive` (its own scene, seabed sized for it).
        altitudes_m: the altitudes held in turn (a lane: one); None for the scene's own
            altitude (a lane) or the path's defaults.

    Returns:
        A summary with topics, counts and size.

    Raises:
        ConfigError: bad frame count, rate, size, family, path or altitudes.
        BagError: the output exists (without ``overwrite``) or cannot be written.
    """
    if family not in KNOWN_FAMILIES:
        msg = f"unknown scene family {family!r}; known: {', '.join(KNOWN_FAMILIES)}"
        raise ConfigError(msg)
    if flight not in PATH_KINDS:
        msg = f"unknown path {flight!r}; known: {', '.join(PATH_KINDS)}"
        raise ConfigError(msg)
    width, height = size
    if frames < 1 or not rate_hz > 0 or width < 16 or height < 16:
        msg = f"need frames >= 1, rate > 0 and size >= 16x16, got {frames}, {rate_hz}, {size}"
        raise ConfigError(msg)
    # Fail before the seconds of seabed building, not after.
    check_output_path(Path(path), overwrite=overwrite)
    camera = PinholeCamera.from_fov(width, height, horizontal_fov_deg=70.0,
                                  distortion=(-0.05, 0.01, 0.0, 0.0, 0.0))
    rig = StereoRig(left=camera, right=camera, baseline_m=0.12)
    trajectory: CameraPath
    if flight != "lane" or altitudes_m is not None:
        dive = plan_dive(family, flight, seed=seed, seconds=(frames - 1) / rate_hz, speed_mps=speed_mps,
                         altitudes_m=altitudes_m, horizontal_fov_deg=70.0, aspect=height / width)
        config, trajectory, altitudes = dive.scene, dive.path, dive.altitudes_m
    else:
        config = dive_scene(family, seed)
        rng = np.random.default_rng([seed, 0x7A1])
        travel = speed_mps * frames / rate_hz
        heading = float(rng.uniform(0, 2 * np.pi))
        centre = config.seabed.size_m / 2.0
        start = (centre - 0.5 * travel * np.cos(heading), centre - 0.5 * travel * np.sin(heading))
        altitudes = (safe_altitude(config) - 0.03,)
        trajectory = Trajectory(start_xy=start, altitude_m=altitudes[0], heading_rad=heading,
                                speed_mps=speed_mps, wobble_rad=0.03, heave_m=0.02,
                                camera_tilt_rad=float(np.deg2rad(config.camera_tilt_deg)), seed=seed)
    sides = ("left", "right") if stereo else ("left",)
    counts: dict[str, int] = {}
    with BagWriter(path, overwrite=overwrite) as writer:
        typestore = writer.typestore
        image_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        image_suffix = "image_raw/compressed" if compressed else "image_raw"
        connections = {}
        for side in sides:
            connections[f"{side}/image"] = writer.add_connection(f"/stereo/{side}/{image_suffix}", image_type)
            connections[f"{side}/info"] = writer.add_connection(f"/stereo/{side}/camera_info",
                                                                "sensor_msgs/msg/CameraInfo")
            if ground_truth_masks:
                connections[f"{side}/mask"] = writer.add_connection(f"/ground_truth/stereo/{side}/caustic_mask",
                                                                    "sensor_msgs/msg/Image")
        connections["odometry"] = writer.add_connection("/ground_truth/odometry", "nav_msgs/msg/Odometry")

        def write(key: str, stamp_ns: int, message: Any) -> None:
            connection = connections[key]
            writer.write_message(connection, stamp_ns, message)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1

        for index in range(frames):
            time_s = index / rate_hz
            stamp_ns = FIRST_STAMP_NS + int(round(index * 1e9 / rate_hz))
            left_pose = trajectory.pose_at(time_s)
            poses = {"left": left_pose, "right": rig.right_pose(left_pose)}
            for side in sides:
                frame = render_frame(config, time_s=time_s, camera=camera, pose=poses[side],
                                     seed=seed * 100_003 + 2 * index + (side == "right"),
                                     jpeg_quality=jpeg_quality if compressed else None)
                header = _header(typestore, stamp_ns, CAMERA_FRAMES[side])
                if compressed:
                    write(f"{side}/image", stamp_ns, _compressed_message(typestore, header, frame.image, jpeg_quality))
                else:
                    write(f"{side}/image", stamp_ns, _image_message(typestore, header, frame.image, "bgr8"))
                write(f"{side}/info", stamp_ns, camera_info_message(typestore, camera, header,
                                                                    tx_m=rig.baseline_m if side == "right" else 0.0))
                if ground_truth_masks:
                    write(f"{side}/mask", stamp_ns, _image_message(typestore, header, frame.mask, "mono8"))
            linear, angular = trajectory.velocity_at(time_s)
            write("odometry", stamp_ns, _odometry_message(typestore, _header(typestore, stamp_ns, WORLD_FRAME),
                                                          left_pose, linear, angular))
    bag = Path(path)
    size_on_disk = sum(item.stat().st_size for item in bag.rglob("*") if item.is_file())
    return DiveBagSummary(path=bag, frames=frames, topics=counts, bytes_on_disk=size_on_disk, scene=config,
                          flight=flight, altitudes_m=tuple(float(a) for a in altitudes))
