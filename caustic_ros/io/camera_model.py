"""Pinhole camera models from ``sensor_msgs/CameraInfo`` and camera_calibration YAML files.

The model carries what the calibrated parts of the pipeline need: the intrinsic matrix
``K`` and distortion ``D`` to undistort feature points (odometry, Sec. 3 of the paper for
the keyframe geometry), and the rectification ``R`` and projection ``P`` a stereo
calibration provides. Fields follow REP-104 / ``sensor_msgs/CameraInfo``.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from caustic_ros.errors import GeometryError

#: Distortion models and how many coefficients each takes (``D`` may be empty: no distortion).
DISTORTION_LENGTHS: dict[str, tuple[int, ...]] = {
    "plumb_bob": (4, 5, 8, 12, 14),  # OpenCV k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]]
    "rational_polynomial": (8, 12, 14),
    "equidistant": (4,),  # OpenCV fisheye k1..k4
}


def _matrix(values: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    array = np.array(values, dtype=np.float64).reshape(-1)  # a copy: the model must not alias caller data
    if array.size != shape[0] * shape[1]:
        msg = f"{name} needs {shape[0] * shape[1]} values, got {array.size}"
        raise GeometryError(msg)
    if not np.all(np.isfinite(array)):
        msg = f"{name} holds non-finite values"
        raise GeometryError(msg)
    matrix = array.reshape(shape)
    matrix.setflags(write=False)
    return matrix


@dataclasses.dataclass(frozen=True)
class CameraInfoFields:
    """The fields of a ``sensor_msgs/CameraInfo`` (binning 0 and a full-image ROI implied)."""

    frame_id: str
    height: int
    width: int
    distortion_model: str
    d: tuple[float, ...]
    k: tuple[float, ...]
    r: tuple[float, ...]
    p: tuple[float, ...]


@dataclasses.dataclass(frozen=True, eq=False)
class CameraModel:
    """A calibrated camera: image size, ``K`` (3, 3), ``D`` (n,), ``R`` (3, 3), ``P`` (3, 4).

    Arrays are float64 and read-only. Build one with :meth:`create` (validates and
    fills defaults), :meth:`from_camera_info` or :func:`load_camera_yaml`.
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    R: np.ndarray
    P: np.ndarray
    distortion_model: str = "plumb_bob"
    frame_id: str = ""

    @classmethod
    def create(
        cls,
        width: int,
        height: int,
        K: Any,
        D: Any = (),
        R: Any = None,
        P: Any = None,
        *,
        distortion_model: str = "plumb_bob",
        frame_id: str = "",
    ) -> CameraModel:
        """Validate and build a model.

        Args:
            width, height: image size in pixels, > 0.
            K: 9 values (row-major 3x3), fx and fy > 0.
            D: distortion coefficients, a length ``distortion_model`` allows, or empty.
            R: 9 values; ``None`` or all zeros (what uncalibrated drivers publish) means
                identity.
            P: 12 values; ``None`` or all zeros means ``[K | 0]``.
            distortion_model: ``plumb_bob``, ``rational_polynomial`` or ``equidistant``.
            frame_id: the optical frame of the camera.

        Raises:
            GeometryError: non-positive size or focal length, wrong array lengths,
                non-finite values, unknown distortion model.
        """
        if int(width) <= 0 or int(height) <= 0:
            msg = f"camera image size must be positive, got {width}x{height}"
            raise GeometryError(msg)
        k = _matrix(K, (3, 3), "K")
        if k[0, 0] <= 0 or k[1, 1] <= 0:
            msg = f"camera focal lengths must be > 0, got fx={k[0, 0]:g} fy={k[1, 1]:g} (an uncalibrated camera?)"
            raise GeometryError(msg)
        if k[2, 2] != 1.0 or k[1, 0] != 0.0 or k[2, 0] != 0.0 or k[2, 1] != 0.0:
            msg = f"K must be upper triangular with K[2, 2] = 1, got {k.tolist()}"
            raise GeometryError(msg)
        model = distortion_model or "plumb_bob"
        if model not in DISTORTION_LENGTHS:
            msg = f"unknown distortion model {model!r}; supported: {', '.join(DISTORTION_LENGTHS)}"
            raise GeometryError(msg)
        d = np.array(D, dtype=np.float64).reshape(-1)
        if d.size and d.size not in DISTORTION_LENGTHS[model]:
            msg = f"{model} takes {' or '.join(map(str, DISTORTION_LENGTHS[model]))} coefficients, got {d.size}"
            raise GeometryError(msg)
        if not np.all(np.isfinite(d)):
            msg = "D holds non-finite values"
            raise GeometryError(msg)
        d.setflags(write=False)
        r = _matrix(np.eye(3) if R is None else R, (3, 3), "R")
        if not r.any():
            r = _matrix(np.eye(3), (3, 3), "R")
        elif not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            msg = "R must be a rotation matrix"
            raise GeometryError(msg)
        p = _matrix(np.zeros(12) if P is None else P, (3, 4), "P")
        if not p.any():
            p = _matrix(np.hstack([k, np.zeros((3, 1))]), (3, 4), "P")
        elif p[0, 0] <= 0 or p[1, 1] <= 0:
            msg = f"P focal lengths must be > 0, got {p[0, 0]:g} and {p[1, 1]:g}"
            raise GeometryError(msg)
        return cls(int(width), int(height), k, d, r, p, model, str(frame_id))

    @classmethod
    def from_camera_info(cls, msg: Any) -> CameraModel:
        """Read a ``sensor_msgs/CameraInfo`` (rclpy message, rosbags ROS 2 or ROS 1 dataclass).

        Raises:
            GeometryError: see :meth:`create`.
        """

        def field(name: str) -> Any:
            # ROS 2 spells the arrays in lower case, ROS 1 (and rosbags' ROS 1 types) in upper.
            return getattr(msg, name) if hasattr(msg, name) else getattr(msg, name.upper())

        header = getattr(msg, "header", None)
        return cls.create(
            int(msg.width), int(msg.height), field("k"), field("d"), field("r"), field("p"),
            distortion_model=str(msg.distortion_model), frame_id=str(header.frame_id) if header else "",
        )

    def to_camera_info_fields(self) -> CameraInfoFields:
        """The values to put into a ``sensor_msgs/CameraInfo``."""
        return CameraInfoFields(
            frame_id=self.frame_id,
            height=self.height,
            width=self.width,
            distortion_model=self.distortion_model,
            d=tuple(float(v) for v in self.D),
            k=tuple(float(v) for v in self.K.reshape(-1)),
            r=tuple(float(v) for v in self.R.reshape(-1)),
            p=tuple(float(v) for v in self.P.reshape(-1)),
        )

    def undistort_points(self, uv: np.ndarray) -> np.ndarray:
        """Pixel coordinates to undistorted normalised image coordinates.

        Args:
            uv: ``(N, 2)`` pixel coordinates (u right, v down).

        Returns:
            ``(N, 2)`` float64 ``(x, y)`` with ``(x, y, 1)`` the ray in the camera frame
            (before rectification, i.e. ``R`` not applied), as VINS-Fusion's feature
            layout expects.

        Raises:
            GeometryError: ``uv`` is not ``(N, 2)``.
        """
        points = np.asarray(uv, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2:
            msg = f"expected (N, 2) pixel coordinates, got shape {points.shape}"
            raise GeometryError(msg)
        if points.shape[0] == 0:
            return np.zeros((0, 2), np.float64)
        pts = points.reshape(-1, 1, 2)  # (N, 1, 2) as OpenCV wants
        if not self.D.size or not self.D.any():
            ones = np.ones((points.shape[0], 1))
            rays = np.linalg.solve(self.K, np.hstack([points, ones]).T).T  # (N, 3)
            return rays[:, :2] / rays[:, 2:3]
        if self.distortion_model == "equidistant":
            out = cv2.fisheye.undistortPoints(pts, self.K, self.D.reshape(4, 1))
        else:
            # OpenCV's default 5 iterations leave ~1e-3 error at strong barrel distortion.
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
            out = cv2.undistortPointsIter(pts, self.K, self.D, None, None, criteria)
        return out.reshape(-1, 2).astype(np.float64)

    def to_yaml_dict(self, camera_name: str = "camera") -> dict[str, Any]:
        """The camera_calibration YAML layout (``camera_matrix``, ``distortion_coefficients`` ...)."""

        def block(matrix: np.ndarray, rows: int) -> dict[str, Any]:
            flat = [float(v) for v in matrix.reshape(-1)]
            return {"rows": rows, "cols": len(flat) // rows if rows else 0, "data": flat}

        return {
            "image_width": self.width,
            "image_height": self.height,
            "camera_name": camera_name,
            "camera_matrix": block(self.K, 3),
            "distortion_model": self.distortion_model,
            "distortion_coefficients": block(self.D, 1),
            "rectification_matrix": block(self.R, 3),
            "projection_matrix": block(self.P, 3),
        }


def _yaml_block(document: dict[str, Any], key: str, path: Path, *, required: bool) -> list[float] | None:
    block = document.get(key)
    if block is None:
        if required:
            msg = f"{path}: camera calibration has no {key!r}"
            raise GeometryError(msg)
        return None
    if isinstance(block, list):
        return [float(v) for v in block]
    try:
        data = [float(v) for v in block["data"]]
        rows, cols = int(block.get("rows", 0)), int(block.get("cols", 0))
    except (KeyError, TypeError, ValueError):
        msg = f"{path}: {key!r} must be a mapping with rows, cols and a list of numbers in data"
        raise GeometryError(msg) from None
    if rows and cols and rows * cols != len(data):
        msg = f"{path}: {key!r} declares {rows}x{cols} but holds {len(data)} values"
        raise GeometryError(msg)
    return data


def load_camera_yaml(path: str | os.PathLike[str], *, frame_id: str = "") -> CameraModel:
    """Load a ROS camera_calibration / camera_info_manager YAML file.

    Args:
        path: file with ``image_width``, ``image_height``, ``camera_matrix``, and
            optionally ``distortion_model``, ``distortion_coefficients``,
            ``rectification_matrix``, ``projection_matrix`` (each ``{rows, cols, data}``).
        frame_id: optical frame to attach (the YAML does not carry one).

    Raises:
        GeometryError: unreadable file, missing keys, inconsistent or nonsensical values.
    """
    import yaml

    file_path = Path(path)
    try:
        document = yaml.safe_load(file_path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        msg = f"cannot read camera calibration {file_path}: {str(exc).splitlines()[0]}"
        raise GeometryError(msg) from None
    if not isinstance(document, dict):
        msg = f"{file_path}: camera calibration must be a YAML mapping"
        raise GeometryError(msg)
    try:
        width, height = int(document["image_width"]), int(document["image_height"])
    except (KeyError, TypeError, ValueError):
        msg = f"{file_path}: camera calibration needs integer image_width and image_height"
        raise GeometryError(msg) from None
    k = _yaml_block(document, "camera_matrix", file_path, required=True)
    d = _yaml_block(document, "distortion_coefficients", file_path, required=False) or []
    r = _yaml_block(document, "rectification_matrix", file_path, required=False)
    p = _yaml_block(document, "projection_matrix", file_path, required=False)
    try:
        return CameraModel.create(width, height, k, d, r, p,
                                  distortion_model=str(document.get("distortion_model") or "plumb_bob"),
                                  frame_id=frame_id)
    except GeometryError as exc:
        msg = f"{file_path}: {exc}"
        raise GeometryError(msg) from None


def save_camera_yaml(model: CameraModel, path: str | os.PathLike[str], *, camera_name: str = "camera") -> Path:
    """Write ``model`` as camera_calibration YAML to a new file (never overwrites).

    Raises:
        GeometryError: ``path`` already exists.
    """
    import yaml

    file_path = Path(path)
    if file_path.exists():
        msg = f"refusing to overwrite {file_path}"
        raise GeometryError(msg)
    file_path.write_text(yaml.safe_dump(model.to_yaml_dict(camera_name), sort_keys=False))
    return file_path
