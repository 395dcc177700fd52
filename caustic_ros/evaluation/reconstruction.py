"""Structure-from-Motion on a set of frames: how much of a dive a mapper can reconstruct.

Table 3 of the paper measures what caustics do to offline 3-D reconstruction: the same
image sets (caustic-free references, uncorrected caustic imagery and corrected imagery) go
through COLMAP's incremental mapper, and three figures are compared:

- registered images: how many frames the mapper could place (a frame whose features lie
  on moving caustics finds no consistent geometry and stays out);
- sparse points: triangulated seabed points of the largest model;
- mean reprojection error, in pixels: how well those points and poses explain the
  observations (caustic edges that drift between frames triangulate badly).

:func:`reconstruct` runs that measurement with pycolmap (COLMAP's Python bindings, the
``eval`` extra): SIFT features on the CPU, exhaustive matching with geometric verification,
incremental mapping, and the figures of the largest model. Given the calibration, the
frames share one fixed camera, so the figures measure the imagery, not a self-calibration.
Feature count, thread count and seeds are fixed so that reruns give the same figures.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.report import format_table

#: SIFT features per image (COLMAP's default is 8192; 4000 keep 640x480 frames fast).
MAX_FEATURES = 4000
#: Threads of extraction, matching and mapping: one keeps the result independent of scheduling.
NUM_THREADS = 1
#: Smallest model the mapper keeps (COLMAP's default of 10 would drop every short set).
MIN_MODEL_IMAGES = 3


@dataclasses.dataclass(frozen=True)
class ReconstructionSummary:
    """Figures of one reconstruction (paper Table 3).

    Attributes:
        images: frames given to the mapper.
        registered: frames the largest model placed (0 when nothing was reconstructed).
        sparse_points: 3-D points of the largest model.
        mean_reprojection_px: mean reprojection error of those points, pixels; NaN when
            nothing was reconstructed.
        mean_track_length: mean number of images that observe a point; NaN when nothing
            was reconstructed.
    """

    images: int
    registered: int
    sparse_points: int
    mean_reprojection_px: float
    mean_track_length: float

    @classmethod
    def empty(cls, images: int) -> ReconstructionSummary:
        """The figures of a set the mapper could not reconstruct."""
        return cls(images=images, registered=0, sparse_points=0, mean_reprojection_px=math.nan,
                   mean_track_length=math.nan)

    @property
    def registered_share(self) -> float:
        """Share of the frames that were registered, 0..1."""
        return self.registered / self.images if self.images else 0.0

    def row(self) -> dict[str, int | float]:
        """The figures by name, for printing or a JSON report."""
        return dataclasses.asdict(self)

    def lines(self, label: str = "") -> tuple[str, ...]:
        """A small printable table of the figures, ``label`` in the first column."""
        header = ("set", "images", "registered", "sparse points", "reprojection px", "track length")
        cells = (label or "-", str(self.images), str(self.registered), str(self.sparse_points),
                 _number(self.mean_reprojection_px, 3), _number(self.mean_track_length, 2))
        return format_table([header, cells])


def reconstruct(images: Sequence[np.ndarray], *, camera: CameraModel | None = None, workdir: Path | None = None,
                seed: int = 0) -> ReconstructionSummary:
    """Run pycolmap's incremental Structure-from-Motion on ``images`` and summarise the largest model.

    Args:
        images: two or more ``(H, W, 3)`` BGR (or ``(H, W)`` grey) uint8 frames of one size,
            in capture order.
        camera: calibration of the camera that took them; the frames then share one
            COLMAP camera with these intrinsics, held fixed (OPENCV for plumb_bob with
            ``k3 = 0``, FULL_OPENCV for more radial terms, OPENCV_FISHEYE for equidistant).
            Without one they share a SIMPLE_RADIAL camera the mapper calibrates.
        workdir: where the PNG frames (``images/``), the feature database
            (``database.db``) and the models (``sparse/``) go, kept for inspection; it must
            be empty or not exist. Without one a temporary directory is used and removed.
        seed: seed of COLMAP's random sampling (RANSAC, initial pair).

    Returns:
        The figures; a set the mapper cannot reconstruct gives 0 registered images and
        0 points (NaN errors) rather than an error.

    Raises:
        ConfigError: fewer than 2 images, an image that is not uint8 ``(H, W)`` or ``(H, W, 3)``,
            images of different sizes, a camera of another size or with a model COLMAP
            has no equivalent for, a non-empty ``workdir``, or pycolmap not installed.
    """
    frames = _check_images(images)
    height, width = frames[0].shape[:2]
    camera_model, camera_params = ("SIMPLE_RADIAL", "") if camera is None else _colmap_camera(camera, width, height)
    root = None if workdir is None else Path(workdir)
    if root is not None and root.exists() and (not root.is_dir() or any(root.iterdir())):
        msg = f"reconstruction workdir {root} is not an empty directory"
        raise ConfigError(msg)
    pycolmap = _import_pycolmap()
    if root is not None:
        root.mkdir(parents=True, exist_ok=True)
        return _run(pycolmap, frames, root, camera_model, camera_params, seed)
    with tempfile.TemporaryDirectory(prefix="caustic-sfm-") as temporary:
        return _run(pycolmap, frames, Path(temporary), camera_model, camera_params, seed)


def _run(pycolmap: Any, frames: list[np.ndarray], root: Path, camera_model: str, camera_params: str,
         seed: int) -> ReconstructionSummary:
    image_dir, database, sparse = root / "images", root / "database.db", root / "sparse"
    image_dir.mkdir()
    sparse.mkdir()
    for index, frame in enumerate(frames):
        path = image_dir / f"{index:05d}.png"
        if not cv2.imwrite(str(path), frame):
            msg = f"could not write {path}"
            raise ConfigError(msg)

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    reader.camera_params = camera_params
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.use_gpu = False
    extraction.num_threads = NUM_THREADS
    extraction.sift.max_num_features = MAX_FEATURES
    matching = pycolmap.FeatureMatchingOptions()
    matching.use_gpu = False
    matching.num_threads = NUM_THREADS
    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.num_threads = NUM_THREADS
    mapping.random_seed = seed
    mapping.min_model_size = min(MIN_MODEL_IMAGES, len(frames))
    fixed = bool(camera_params)
    mapping.ba_refine_focal_length = not fixed
    mapping.ba_refine_principal_point = False
    mapping.ba_refine_extra_params = not fixed
    mapping.mapper.abs_pose_refine_focal_length = not fixed
    mapping.mapper.abs_pose_refine_extra_params = not fixed

    level = pycolmap.logging.minloglevel
    # COLMAP logs every step, and a set it cannot map as an error; the figures say as much.
    pycolmap.logging.minloglevel = 3  # fatal only
    try:
        pycolmap.set_random_seed(seed)
        pycolmap.extract_features(database, image_dir, camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                                  extraction_options=extraction, device=pycolmap.Device.cpu)
        pycolmap.match_exhaustive(database, matching_options=matching, device=pycolmap.Device.cpu)
        try:
            models = pycolmap.incremental_mapping(database, image_dir, sparse, options=mapping)
        except (RuntimeError, ValueError):  # the mapper gave up on the set
            models = {}
    finally:
        pycolmap.logging.minloglevel = level

    if not models:
        return ReconstructionSummary.empty(len(frames))
    best = max(models.values(), key=lambda model: (model.num_reg_images(), model.num_points3D()))
    if best.num_reg_images() == 0 or best.num_points3D() == 0:
        return ReconstructionSummary.empty(len(frames))
    return ReconstructionSummary(images=len(frames), registered=int(best.num_reg_images()),
                                 sparse_points=int(best.num_points3D()),
                                 mean_reprojection_px=float(best.compute_mean_reprojection_error()),
                                 mean_track_length=float(best.compute_mean_track_length()))


def _check_images(images: Sequence[np.ndarray]) -> list[np.ndarray]:
    frames = list(images)
    if len(frames) < 2:
        msg = f"a reconstruction needs at least 2 images, got {len(frames)}"
        raise ConfigError(msg)
    for index, frame in enumerate(frames):
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
            kind = frame.dtype if isinstance(frame, np.ndarray) else type(frame).__name__
            msg = f"image {index} must be a uint8 array, got {kind}"
            raise ConfigError(msg)
        if not (frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] == 3)) or min(frame.shape[:2]) < 16:
            msg = f"image {index} must be (H, W, 3) BGR or (H, W) grey, at least 16x16, got shape {frame.shape}"
            raise ConfigError(msg)
        if frame.shape[:2] != frames[0].shape[:2]:
            msg = (f"images must share one size: image 0 is {frames[0].shape[1]}x{frames[0].shape[0]}, "
                   f"image {index} is {frame.shape[1]}x{frame.shape[0]}")
            raise ConfigError(msg)
    return [np.ascontiguousarray(frame) for frame in frames]


def _colmap_camera(camera: CameraModel, width: int, height: int) -> tuple[str, str]:
    """COLMAP's model name and parameter string for ``camera``.

    COLMAP puts the centre of the top-left pixel at (0.5, 0.5), OpenCV (and ``K``) at
    (0, 0): the principal point moves by half a pixel.
    """
    if (camera.width, camera.height) != (width, height):
        msg = f"camera model is {camera.width}x{camera.height} but the images are {width}x{height}"
        raise ConfigError(msg)
    K = camera.K  # noqa: N806 - the conventional name of the intrinsic matrix
    if K[0, 1] != 0.0:
        msg = f"COLMAP cameras have no skew, but K[0, 1] = {K[0, 1]:g}"
        raise ConfigError(msg)
    pinhole = [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5]
    d = np.zeros(14)
    d[:camera.D.size] = camera.D
    if camera.distortion_model == "equidistant":
        model, extra = "OPENCV_FISHEYE", d[:4]
    elif d[8:].any():
        msg = (f"COLMAP has no thin-prism or tilted-sensor distortion "
               f"({camera.distortion_model} D = {camera.D.tolist()})")
        raise ConfigError(msg)
    elif d[4:8].any():
        model, extra = "FULL_OPENCV", d[:8]  # k1 k2 p1 p2 k3 k4 k5 k6
    else:
        model, extra = "OPENCV", d[:4]  # k1 k2 p1 p2
    return model, ",".join(repr(float(value)) for value in (*pinhole, *extra))


def _import_pycolmap() -> Any:
    try:
        import pycolmap  # noqa: PLC0415 - optional dependency of the eval extra
    except ImportError as error:
        msg = f"Structure-from-Motion needs pycolmap (pip install 'caustic_ros[eval]'): {error}"
        raise ConfigError(msg) from error
    return pycolmap


def _number(value: float, digits: int) -> str:
    return "-" if not math.isfinite(value) else f"{value:.{digits}f}"
