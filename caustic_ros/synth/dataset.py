"""Image datasets in the R-CAUSTIC layout (paper Sec. 3).

``<root>/<split>/img_<id>.JPG`` the image with caustics (JPEG), ``gts_<id>.jpg`` its
ground-truth mask (white = caustic; JPEG like R-CAUSTIC's, so threshold at 128 when
reading), ``ref_<id>.png`` the caustic-free reference, ``bright_<id>.png`` the bright
non-caustic objects (255), and ``manifest.json`` with one record per id.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from caustic_ros.errors import ConfigError
from caustic_ros.synth.camera import PinholeCamera
from caustic_ros.synth.render import nominal_pose, render_frame
from caustic_ros.synth.scene import SceneConfig, sample_scene_config
from caustic_ros.synth.seabed import SCENE_FAMILIES

MANIFEST_NAME = "manifest.json"


@dataclass(frozen=True)
class DatasetRecord:
    """What the manifest says about one image.

    Attributes:
        id: the id in the file names (``img_<id>.JPG``).
        family: scene family.
        scene_seed: seed of the scene config (reproduces the seabed and waves).
        water_depth_m: mean water depth.
        camera_altitude_m: camera height above the mean seabed at render time.
        sun_elevation_deg: sun elevation.
        sun_azimuth_deg: sun azimuth.
        time_s: wave time of the frame.
        caustic_fraction: share of mask pixels that are caustic.
        bright_fraction: share of pixels on bright non-caustic objects.
    """

    id: str
    family: str
    scene_seed: int
    water_depth_m: float
    camera_altitude_m: float
    sun_elevation_deg: float
    sun_azimuth_deg: float
    time_s: float
    caustic_fraction: float
    bright_fraction: float


def _prepare_directory(directory: Path, *, overwrite: bool) -> None:
    if directory.exists() and any(directory.iterdir()):
        if not overwrite:
            msg = f"{directory} exists and is not empty (pass --overwrite to replace it)"
            raise ConfigError(msg)
        if not (directory / MANIFEST_NAME).is_file():
            msg = f"refusing to replace {directory}: it has no {MANIFEST_NAME}, so it is not a synthetic dataset"
            raise ConfigError(msg)
        shutil.rmtree(directory)
    directory.mkdir(parents=True, exist_ok=True)


def _check_families(families: Sequence[str]) -> tuple[str, ...]:
    unknown = [name for name in families if name not in SCENE_FAMILIES]
    if unknown or not families:
        msg = f"unknown or no scene families {list(unknown)}; known: {', '.join(SCENE_FAMILIES)}"
        raise ConfigError(msg)
    return tuple(families)


def write_image_dataset(root: Path | str, *, families: Sequence[str] = SCENE_FAMILIES, count: int = 70,
                        size: tuple[int, int] = (512, 384), seed: int = 0, split: str = "train",
                        frames_per_scene: int = 4, jpeg_quality: int = 92, overwrite: bool = False) -> Path:
    """Render ``count`` frames, families in turn, and write them in the R-CAUSTIC layout.

    Consecutive frames of a family share a scene ``frames_per_scene`` times (other wave
    time, other camera position and heading), which amortises building the seabed.

    Args:
        root: dataset root; files go to ``root / split``.
        families: scene families to draw from, in turn.
        count: number of frames in total.
        size: ``(width, height)`` of the images.
        seed: master seed; the same arguments give the same files.
        split: sub-directory name (``train``, ``val``, ``test``...).
        frames_per_scene: frames rendered from each sampled scene.
        jpeg_quality: JPEG quality of images and masks; the mask is made after the JPEG
            round trip, as the paper's masks were made from camera JPEGs.
        overwrite: replace an existing dataset directory (only one with a manifest).

    Returns:
        The split directory.

    Raises:
        ConfigError: bad families, count, size or split, or an existing output without ``overwrite``.
    """
    families = _check_families(families)
    width, height = size
    if count < 1 or width < 16 or height < 16 or frames_per_scene < 1:
        msg = f"need count >= 1, size >= 16x16 and frames_per_scene >= 1, got {count}, {size}, {frames_per_scene}"
        raise ConfigError(msg)
    if not split or Path(split).name != split:
        msg = f"split must be a plain directory name, got {split!r}"
        raise ConfigError(msg)
    directory = Path(root) / split
    _prepare_directory(directory, overwrite=overwrite)
    camera = PinholeCamera.from_fov(width, height)
    rng = np.random.default_rng([seed, 0xDA7A])
    scenes: dict[str, tuple[SceneConfig, int]] = {}
    records: list[DatasetRecord] = []
    digits = max(5, len(str(count - 1)))
    for index in range(count):
        family = families[index % len(families)]
        config, used = scenes.get(family, (None, frames_per_scene))
        if config is None or used >= frames_per_scene:
            config, used = sample_scene_config(family, rng), 0
        scenes[family] = (config, used + 1)
        size_m = config.seabed.size_m
        pose = nominal_pose(config, x_m=float(rng.uniform(0, size_m)), y_m=float(rng.uniform(0, size_m)),
                            heading_rad=float(rng.uniform(0, 2 * np.pi)))
        time_s = float(rng.uniform(0.0, 600.0))
        frame = render_frame(config, time_s=time_s, camera=camera, pose=pose, seed=index, jpeg_quality=jpeg_quality)
        frame_id = f"{index:0{digits}d}"
        quality = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]
        cv2.imwrite(str(directory / f"img_{frame_id}.JPG"), frame.image, quality)
        cv2.imwrite(str(directory / f"gts_{frame_id}.jpg"), frame.mask, quality)
        cv2.imwrite(str(directory / f"ref_{frame_id}.png"), frame.reference)
        cv2.imwrite(str(directory / f"bright_{frame_id}.png"), frame.bright_object_mask.astype(np.uint8) * 255)
        records.append(DatasetRecord(
            id=frame_id, family=family, scene_seed=config.seed, water_depth_m=round(config.water_depth_m, 4),
            camera_altitude_m=round(float(pose[2, 3]), 4), sun_elevation_deg=round(config.sun.elevation_deg, 3),
            sun_azimuth_deg=round(config.sun.azimuth_deg, 3), time_s=round(time_s, 6),
            caustic_fraction=round(float(np.mean(frame.mask > 0)), 5),
            bright_fraction=round(float(np.mean(frame.bright_object_mask)), 5)))
    manifest = {"layout": "R-CAUSTIC", "split": split, "seed": seed, "size": [width, height],
                "families": list(families), "mask_encoding": "gts_<id>.jpg, white = caustic, threshold at 128",
                "camera": {"fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy},
                "frames": [asdict(record) for record in records]}
    (directory / MANIFEST_NAME).write_text(json.dumps(manifest, indent=1))
    return directory
