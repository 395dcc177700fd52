"""The R-CAUSTIC reader on layouts written in tmp_path."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from caustic_ros.datasets.errors import DatasetError
from caustic_ros.datasets.patches import random_crop_corner, sliding_window_corners
from caustic_ros.datasets.rcaustic import dataset_splits, find_samples, load_sample, read_mask
from caustic_ros.errors import CausticError


def _write_pair(folder: Path, sample_id: str, *, image_ext: str = ".JPG", mask_ext: str = ".jpg",
                size: tuple[int, int] = (40, 30), mask_size: tuple[int, int] | None = None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    width, height = size
    cv2.imwrite(str(folder / f"img_{sample_id}{image_ext}"), np.full((height, width, 3), 90, np.uint8))
    mask_w, mask_h = mask_size or size
    mask = np.zeros((mask_h, mask_w), np.uint8)
    mask[:, : mask_w // 2] = 255
    cv2.imwrite(str(folder / f"gts_{sample_id}{mask_ext}"), mask)


def test_finds_pairs_in_every_split_with_case_insensitive_extensions(tmp_path: Path) -> None:
    _write_pair(tmp_path / "train", "0001")
    _write_pair(tmp_path / "train", "0002", image_ext=".jpeg", mask_ext=".PNG")
    _write_pair(tmp_path / "val", "0003", image_ext=".png", mask_ext=".png")
    assert dataset_splits(tmp_path) == ("train", "val")
    samples = find_samples(tmp_path)
    assert [(s.split, s.sample_id) for s in samples] == [("train", "0001"), ("train", "0002"), ("val", "0003")]
    assert samples[1].image_path.name == "img_0002.jpeg"
    assert samples[1].mask_path.name == "gts_0002.PNG"
    assert [s.sample_id for s in find_samples(tmp_path, "val")] == ["0003"]


def test_a_flat_root_is_one_unnamed_split(tmp_path: Path) -> None:
    _write_pair(tmp_path, "a")
    assert dataset_splits(tmp_path) == ("",)
    assert [s.sample_id for s in find_samples(tmp_path)] == ["a"]


def test_jpeg_masks_are_thresholded_at_127(tmp_path: Path) -> None:
    grey = np.array([[0, 100, 127, 128, 200, 255]], np.uint8)
    path = tmp_path / "gts_x.png"
    cv2.imwrite(str(path), grey)
    assert read_mask(path).tolist() == [[False, False, False, True, True, True]]


def test_a_jpeg_mask_loads_as_its_white_half(tmp_path: Path) -> None:
    _write_pair(tmp_path / "train", "0001")
    labelled = load_sample(find_samples(tmp_path)[0])
    assert labelled.image.shape == (30, 40, 3) and labelled.image.dtype == np.uint8
    assert labelled.mask.dtype == bool
    # JPEG ringing blurs only the few columns at the edge between white and black.
    assert labelled.mask[:, :18].all() and not labelled.mask[:, 22:].any()


def test_manifest_families_are_attached_to_their_samples(tmp_path: Path) -> None:
    _write_pair(tmp_path / "train", "00000")
    _write_pair(tmp_path / "train", "00001")
    manifest = {"layout": "R-CAUSTIC", "frames": [{"id": "00000", "family": "pebbles"},
                                                  {"id": "00001", "family": "seagrass"}]}
    (tmp_path / "train" / "manifest.json").write_text(json.dumps(manifest))
    assert [s.family for s in find_samples(tmp_path)] == ["pebbles", "seagrass"]


def test_an_image_without_a_mask_is_named_in_the_error(tmp_path: Path) -> None:
    _write_pair(tmp_path / "train", "0001")
    cv2.imwrite(str(tmp_path / "train" / "img_0002.JPG"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(DatasetError, match="img_0002.JPG"):
        find_samples(tmp_path)


def test_a_mask_without_an_image_is_named_in_the_error(tmp_path: Path) -> None:
    _write_pair(tmp_path / "train", "0001")
    cv2.imwrite(str(tmp_path / "train" / "gts_0009.jpg"), np.zeros((8, 8), np.uint8))
    with pytest.raises(DatasetError, match="gts_0009.jpg"):
        find_samples(tmp_path)


def test_missing_empty_and_unknown_folders_raise_caustic_errors(tmp_path: Path) -> None:
    with pytest.raises(CausticError, match="not found"):
        find_samples(tmp_path / "nowhere")
    (tmp_path / "empty" / "train").mkdir(parents=True)
    with pytest.raises(DatasetError, match="no img_<id> images"):
        find_samples(tmp_path / "empty")
    _write_pair(tmp_path / "data" / "train", "1")
    with pytest.raises(DatasetError, match="no split 'test'"):
        find_samples(tmp_path / "data", "test")


def test_a_mask_of_another_size_is_rejected_on_load(tmp_path: Path) -> None:
    _write_pair(tmp_path / "train", "1", size=(40, 30), mask_size=(20, 15))
    with pytest.raises(DatasetError, match="40x30 but its mask"):
        load_sample(find_samples(tmp_path)[0])


def test_a_malformed_manifest_is_a_dataset_error(tmp_path: Path) -> None:
    _write_pair(tmp_path / "train", "1")
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(DatasetError, match="manifest"):
        find_samples(tmp_path)


def test_the_papers_sliding_window_covers_the_image_flush_to_its_edges() -> None:
    corners = sliding_window_corners(3, 200, 300, size=128, stride=32)
    ys = sorted({c.y for c in corners})
    xs = sorted({c.x for c in corners})
    assert ys == [0, 32, 64, 72] and xs == [0, 32, 64, 96, 128, 160, 172]
    assert all(c.index == 3 and c.size == 128 for c in corners)
    with pytest.raises(DatasetError):
        sliding_window_corners(0, 100, 300)


def test_random_crops_stay_inside_the_image() -> None:
    rng = np.random.default_rng(1)
    corners = [random_crop_corner(0, 130, 140, 128, rng) for _ in range(50)]
    assert all(0 <= c.y <= 2 and 0 <= c.x <= 12 for c in corners)
    assert len({(c.y, c.x) for c in corners}) > 5
