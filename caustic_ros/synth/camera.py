"""Cameras of the synthetic world: pinhole + OpenCV distortion, a stereo rig, a trajectory.

The straight lane is :class:`Trajectory`; lawnmower legs, orbits and hovers with the same
``pose_at`` / ``velocity_at`` interface are in :mod:`caustic_ros.synth.paths`.

World frame: x, y horizontal, z up, mean seabed at ``z = 0``, mean water surface at
``z = water depth``. Camera frame: the optical frame of ROS (x right, y down, z forward).
A pose is ``world_T_camera``, a ``(4, 4) float64`` rigid transform taking camera
coordinates to world coordinates.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from caustic_ros.errors import GeometryError
from caustic_ros.core.camera_model import CameraModel


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera with the OpenCV radial-tangential distortion model.

    Attributes:
        width: image width in pixels.
        height: image height in pixels.
        fx: focal length in pixels along x.
        fy: focal length in pixels along y.
        cx: principal point x.
        cy: principal point y.
        distortion: ``(k1, k2, p1, p2, k3)``, OpenCV's ``plumb_bob``; zeros = none.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8 or self.fx <= 0 or self.fy <= 0:
            msg = f"invalid camera: {self.width}x{self.height}, fx {self.fx}, fy {self.fy}"
            raise GeometryError(msg)

    @classmethod
    def from_fov(cls, width: int, height: int, *, horizontal_fov_deg: float = 70.0,
                 distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)) -> PinholeCamera:
        """Square pixels, centred principal point, focal length from the horizontal field of view."""
        focal = (width / 2.0) / np.tan(np.deg2rad(horizontal_fov_deg) / 2.0)
        return cls(width=width, height=height, fx=float(focal), fy=float(focal), cx=(width - 1) / 2.0,
                   cy=(height - 1) / 2.0, distortion=distortion)

    def to_camera_model(self, *, frame_id: str = "", tx_m: float = 0.0) -> CameraModel:
        """The calibration a driver would publish for this camera (``sensor_msgs/CameraInfo``).

        Args:
            frame_id: the optical frame.
            tx_m: the camera's offset along the rig's x axis (the right camera of a
                stereo pair: the baseline); goes into ``P[0, 3] = -fx * tx_m`` as ROS does.
        """
        projection = np.zeros((3, 4))
        projection[:, :3] = self.K
        projection[0, 3] = -self.fx * tx_m
        return CameraModel.create(self.width, self.height, self.K, self.distortion, np.eye(3), projection,
                                  distortion_model="plumb_bob", frame_id=frame_id)

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the conventional name of the intrinsic matrix
        """``(3, 3) float64`` intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@lru_cache(maxsize=8)
def pixel_rays(camera: PinholeCamera) -> np.ndarray:
    """``(H, W, 3) float32`` camera-frame rays ``(x, y, 1)`` through every pixel centre.

    The rays are undistorted (OpenCV's iterative inverse of the distortion model), so
    the rendered image shows the distortion the model describes; ``z = 1`` makes a ray
    parameter equal to depth along the optical axis.
    """
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float32), np.arange(camera.height, dtype=np.float32))
    pixels = np.stack([u.ravel(), v.ravel()], axis=-1)[:, None, :]
    if any(camera.distortion):
        normalised = cv2.undistortPoints(pixels, camera.K, np.array(camera.distortion)).reshape(-1, 2)
    else:
        normalised = (pixels.reshape(-1, 2) - [camera.cx, camera.cy]) / [camera.fx, camera.fy]
    rays = np.concatenate([normalised, np.ones((normalised.shape[0], 1))], axis=1).astype(np.float32)
    return rays.reshape(camera.height, camera.width, 3)


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``(3, 3)`` rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return (np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
            @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]]))


# Body frame (x forward, y left, z up) -> downward-looking camera optical frame: the camera
# z axis points down, the image top edge looks forward, x to the vehicle's right.
_BODY_R_CAMERA = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def camera_pose(position: np.ndarray, *, heading_rad: float, roll_rad: float = 0.0, pitch_rad: float = 0.0,
                camera_tilt_rad: float = 0.0) -> np.ndarray:
    """``(4, 4)`` world_T_camera of a down-looking camera on a vehicle.

    Args:
        position: ``(3,)`` camera centre in the world.
        heading_rad: vehicle heading, from +x towards +y.
        roll_rad: vehicle roll (right side down positive).
        pitch_rad: vehicle pitch (nose down positive).
        camera_tilt_rad: fixed forward tilt of the camera from nadir.
    """
    world_r_body = rotation_from_rpy(roll_rad, pitch_rad, heading_rad)
    # A forward tilt turns the optical axis towards the nose: rotate about the body y axis.
    tilt = rotation_from_rpy(0.0, -camera_tilt_rad, 0.0)
    pose = np.eye(4)
    pose[:3, :3] = world_r_body @ tilt @ _BODY_R_CAMERA
    pose[:3, 3] = position
    return pose


@dataclass(frozen=True)
class StereoRig:
    """Two identical cameras side by side; the right one sits ``baseline_m`` along the left's x.

    Attributes:
        left: the left camera model.
        right: the right camera model.
        baseline_m: distance between the optical centres.
    """

    left: PinholeCamera
    right: PinholeCamera
    baseline_m: float = 0.12

    def right_pose(self, left_pose: np.ndarray) -> np.ndarray:
        """``(4, 4)`` world_T_right from world_T_left (parallel axes, as after factory rectification)."""
        left_t_right = np.eye(4)
        left_t_right[0, 3] = self.baseline_m
        return left_pose @ left_t_right


@dataclass(frozen=True)
class Trajectory:
    """A vehicle gliding over the seabed: straight line, constant altitude, attitude wobble.

    Attributes:
        start_xy: ``(x, y)`` of the camera at time 0.
        altitude_m: camera height above the mean seabed plane.
        heading_rad: direction of travel.
        speed_mps: forward speed.
        wobble_rad: amplitude of roll and pitch oscillations.
        heave_m: amplitude of the vertical oscillation.
        camera_tilt_rad: fixed forward tilt of the camera.
        seed: seed of the oscillation phases and frequencies.
    """

    start_xy: tuple[float, float] = (0.0, 0.0)
    altitude_m: float = 1.0
    heading_rad: float = 0.0
    speed_mps: float = 0.25
    wobble_rad: float = 0.03
    heave_m: float = 0.02
    camera_tilt_rad: float = 0.0
    seed: int = 0

    def pose_at(self, time_s: float) -> np.ndarray:
        """``(4, 4)`` world_T_camera (of the left camera of a rig) at ``time_s``."""
        rng = np.random.default_rng(self.seed)
        frequencies = rng.uniform(0.2, 0.7, 4) * 2 * np.pi
        phases = rng.uniform(0, 2 * np.pi, 4)
        wave = np.sin(frequencies * time_s + phases)
        forward = np.array([np.cos(self.heading_rad), np.sin(self.heading_rad)])
        xy = np.asarray(self.start_xy) + forward * self.speed_mps * time_s
        position = np.array([xy[0], xy[1], self.altitude_m + self.heave_m * wave[3]])
        return camera_pose(position, heading_rad=self.heading_rad + 0.5 * self.wobble_rad * wave[2],
                           roll_rad=self.wobble_rad * wave[0], pitch_rad=self.wobble_rad * wave[1],
                           camera_tilt_rad=self.camera_tilt_rad)

    def velocity_at(self, time_s: float, *, step_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
        """Linear ``(3,)`` and angular ``(3,)`` velocity in the camera frame (central differences)."""
        return camera_velocity(self.pose_at, time_s, step_s=step_s)


def camera_velocity(pose_at: Callable[[float], np.ndarray], time_s: float, *,
                    step_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Linear ``(3,)`` and angular ``(3,)`` velocity in the camera frame of a path's ``pose_at``,
    by central differences over ``step_s``."""
    before, after = pose_at(time_s - step_s), pose_at(time_s + step_s)
    linear_world = (after[:3, 3] - before[:3, 3]) / (2 * step_s)
    rotation = before[:3, :3].T @ after[:3, :3]
    angle_axis, _ = cv2.Rodrigues(rotation)
    current = pose_at(time_s)
    return current[:3, :3].T @ linear_world, angle_axis.ravel() / (2 * step_s)
