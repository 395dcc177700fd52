"""The R-CAUSTIC dataset layout (paper Sec. 4.1): images with caustics and their masks.

On disk::

    <root>/<split>/img_<id>.JPG      RGB image with caustics (any case of the extension)
    <root>/<split>/gts_<id>.jpg      ground truth, white = caustic (JPEG: threshold at 127)
    <root>/manifest.json             optional; per-id facts such as the synthetic family
    <root>/<split>/manifest.json     optional, the same per split

``<split>`` is typically ``train``, ``val`` or ``test``; a root that holds ``img_*``
files itself is read as one split named ``""``. The synthetic world writes the same
layout (:mod:`caustic_ros.synth`), so real and synthetic data share one reader.

A manifest is either ``{"frames": [{"id": ..., "family": ...}, ...]}`` (what
:func:`caustic_ros.synth.dataset.write_image_dataset` writes), the same under
``"samples"``, ``{"samples": {id: {...}}}`` or ``{id: {...}}``; ids may carry the
``img_`` prefix.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import cv2
import numpy as np

from caustic_ros.datasets.errors import DatasetError

IMAGE_PREFIX = "img_"
MASK_PREFIX = "gts_"
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
#: JPEG ground truth is not exactly 0/255; R-CAUSTIC masks are white = caustic.
MASK_THRESHOLD = 127
MANIFEST_NAME = "manifest.json"


@dataclasses.dataclass(frozen=True)
class CausticSample:
    """One image/mask pair of a dataset.

    Attributes:
        sample_id: the ``<id>`` of ``img_<id>`` / ``gts_<id>``.
        split: the sub-folder it lives in (``""`` for a flat root).
        image_path: the image file.
        mask_path: the ground-truth file.
        family: scene family from the manifest (synthetic data), ``""`` if unknown.
    """

    sample_id: str
    split: str
    image_path: Path
    mask_path: Path
    family: str = ""


@dataclasses.dataclass(frozen=True)
class LabelledImage:
    """A loaded pair: ``image`` ``(H, W, 3) uint8`` BGR, ``mask`` ``(H, W) bool`` (True = caustic).

    ``bright`` is an optional ``(H, W) bool`` plane of bright non-caustic objects (white
    stones, shells, targets) outside the caustics, which training weighs more; only the
    synthetic world knows it, real datasets leave it ``None``. ``gain`` is the optional
    ``(H, W) float32`` caustic gain of the light (1 = calm), which the light-field networks
    learn; likewise only the synthetic world knows it.
    """

    image: np.ndarray
    mask: np.ndarray
    sample: CausticSample
    bright: np.ndarray | None = None
    gain: np.ndarray | None = None


def dataset_splits(root: str | os.PathLike[str]) -> tuple[str, ...]:
    """The splits of a dataset root, sorted; ``("",)`` for a flat root.

    Raises:
        DatasetError: the root is missing or holds no ``img_*`` files at all.
    """
    root = _existing_dir(root)
    splits = []
    if _has_images(root):
        splits.append("")
    splits.extend(sorted(child.name for child in root.iterdir() if child.is_dir() and _has_images(child)))
    if not splits:
        msg = f"dataset {root} holds no {IMAGE_PREFIX}<id> images, neither itself nor in a split folder"
        raise DatasetError(msg)
    return tuple(splits)


def find_samples(root: str | os.PathLike[str], split: str | None = None) -> list[CausticSample]:
    """Every image/mask pair of one split (or of all splits), sorted by split and id.

    Args:
        root: dataset root.
        split: a split folder name; ``None`` reads all splits.

    Raises:
        DatasetError: missing root or split, an empty split, an image without a mask, a
            mask without an image, or a malformed manifest.
    """
    root = _existing_dir(root)
    if split is None:
        splits = dataset_splits(root)
    else:
        splits = (split,)
    manifest = _read_manifest(root / MANIFEST_NAME)
    samples: list[CausticSample] = []
    for name in splits:
        folder = root / name if name else root
        if not folder.is_dir():
            available = ", ".join(repr(s) for s in dataset_splits(root))
            msg = f"dataset {root} has no split {name!r} (available: {available})"
            raise DatasetError(msg)
        families = dict(manifest)
        families.update(_read_manifest(folder / MANIFEST_NAME))
        samples.extend(_pairs_in(folder, name, families))
    return samples


def read_image(path: str | os.PathLike[str]) -> np.ndarray:
    """Read an image file as ``(H, W, 3) uint8`` BGR (grey files are expanded).

    Raises:
        DatasetError: the file is missing or not a readable image.
    """
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        msg = f"cannot read image {path}"
        raise DatasetError(msg)
    return image


def read_mask(path: str | os.PathLike[str], threshold: int = MASK_THRESHOLD) -> np.ndarray:
    """Read a ground-truth file as ``(H, W) bool``, True where the grey level exceeds ``threshold``.

    Raises:
        DatasetError: the file is missing or not a readable image.
    """
    grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if grey is None:
        msg = f"cannot read mask {path}"
        raise DatasetError(msg)
    return grey > threshold


def load_sample(sample: CausticSample, threshold: int = MASK_THRESHOLD) -> LabelledImage:
    """Read a pair and check that image and mask have the same size.

    Raises:
        DatasetError: unreadable files or different sizes.
    """
    image = read_image(sample.image_path)
    mask = read_mask(sample.mask_path, threshold)
    if image.shape[:2] != mask.shape:
        msg = (f"image {sample.image_path.name} is {image.shape[1]}x{image.shape[0]} but its mask "
               f"{sample.mask_path.name} is {mask.shape[1]}x{mask.shape[0]}")
        raise DatasetError(msg)
    return LabelledImage(image=image, mask=mask, sample=sample)


def _existing_dir(root: str | os.PathLike[str]) -> Path:
    path = Path(root)
    if not path.is_dir():
        msg = f"dataset folder not found: {path}"
        raise DatasetError(msg)
    return path


def _image_files(folder: Path, prefix: str) -> dict[str, Path]:
    files: dict[str, Path] = {}
    for path in folder.iterdir():
        if not path.is_file() or path.suffix.lower() not in IMAGE_EXTENSIONS:
            continue
        if not path.name.lower().startswith(prefix):
            continue
        sample_id = path.stem[len(prefix):]
        if sample_id in files:
            msg = f"{folder} holds two files for {prefix}{sample_id}: {files[sample_id].name} and {path.name}"
            raise DatasetError(msg)
        files[sample_id] = path
    return files


def _has_images(folder: Path) -> bool:
    return any(path.name.lower().startswith(IMAGE_PREFIX) and path.suffix.lower() in IMAGE_EXTENSIONS
               for path in folder.iterdir() if path.is_file())


def _pairs_in(folder: Path, split: str, families: dict[str, str]) -> list[CausticSample]:
    images = _image_files(folder, IMAGE_PREFIX)
    masks = _image_files(folder, MASK_PREFIX)
    if not images:
        msg = f"dataset folder {folder} holds no {IMAGE_PREFIX}<id> images"
        raise DatasetError(msg)
    lonely_images = sorted(set(images) - set(masks))
    if lonely_images:
        shown = ", ".join(images[i].name for i in lonely_images[:5])
        more = f" and {len(lonely_images) - 5} more" if len(lonely_images) > 5 else ""
        msg = f"{len(lonely_images)} image(s) in {folder} have no {MASK_PREFIX}<id> mask: {shown}{more}"
        raise DatasetError(msg)
    lonely_masks = sorted(set(masks) - set(images))
    if lonely_masks:
        shown = ", ".join(masks[i].name for i in lonely_masks[:5])
        more = f" and {len(lonely_masks) - 5} more" if len(lonely_masks) > 5 else ""
        msg = f"{len(lonely_masks)} mask(s) in {folder} have no {IMAGE_PREFIX}<id> image: {shown}{more}"
        raise DatasetError(msg)
    return [CausticSample(sample_id=i, split=split, image_path=images[i], mask_path=masks[i],
                          family=families.get(i, "")) for i in sorted(images)]


def _read_manifest(path: Path) -> dict[str, str]:
    """``{sample_id: family}`` from a manifest; empty when there is none."""
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        msg = f"cannot read dataset manifest {path}: {exc}"
        raise DatasetError(msg) from None
    entries = data
    if isinstance(data, dict):
        # The synthetic writer lists records under "frames"; other tools use "samples".
        entries = data.get("frames", data.get("samples", data))
    records: list[tuple[str, object]] = []
    if isinstance(entries, dict):
        records = [(str(key), value) for key, value in entries.items()]
    elif isinstance(entries, list):
        for entry in entries:
            if isinstance(entry, dict) and "id" in entry:
                records.append((str(entry["id"]), entry))
    else:
        msg = f"dataset manifest {path} must hold a list or mapping of samples"
        raise DatasetError(msg)
    families: dict[str, str] = {}
    for sample_id, record in records:
        if not isinstance(record, dict):
            continue
        if sample_id.lower().startswith(IMAGE_PREFIX):
            sample_id = sample_id[len(IMAGE_PREFIX):]
        family = record.get("family")
        if isinstance(family, str):
            families[sample_id] = family
    return families
