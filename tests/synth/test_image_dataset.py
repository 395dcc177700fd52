"""Image datasets in the R-CAUSTIC layout."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.synth.dataset import write_image_dataset


def test_the_dataset_has_images_masks_references_bright_labels_and_a_manifest(tmp_path: Path) -> None:
    split = write_image_dataset(tmp_path / "synth", families=("sand_ripples", "mixed_bright"), count=3,
                                size=(96, 64), seed=1, split="val")
    assert split == tmp_path / "synth" / "val"
    names = sorted(path.name for path in split.iterdir())
    for frame_id in ("00000", "00001", "00002"):
        for pattern in ("img_{}.JPG", "gts_{}.jpg", "ref_{}.png", "bright_{}.png"):
            assert pattern.format(frame_id) in names
    image = cv2.imread(str(split / "img_00001.JPG"))
    mask = cv2.imread(str(split / "gts_00001.jpg"), cv2.IMREAD_GRAYSCALE)
    assert image.shape == (64, 96, 3) and mask.shape == (64, 96)
    manifest = json.loads((split / "manifest.json").read_text())
    records = {record["id"]: record for record in manifest["frames"]}
    assert [records[i]["family"] for i in ("00000", "00001", "00002")] == ["sand_ripples", "mixed_bright",
                                                                            "sand_ripples"]
    assert 0.5 <= records["00001"]["water_depth_m"] <= 3.0
    assert {"scene_seed", "sun_elevation_deg", "sun_azimuth_deg", "time_s"} <= set(records["00000"])
    written = np.mean(mask > 127)
    assert written == pytest.approx(records["00001"]["caustic_fraction"], abs=0.03)


def test_the_same_arguments_write_the_same_images(tmp_path: Path) -> None:
    first = write_image_dataset(tmp_path / "a", families=("pebbles",), count=1, size=(64, 48), seed=4)
    second = write_image_dataset(tmp_path / "b", families=("pebbles",), count=1, size=(64, 48), seed=4)
    assert (first / "img_00000.JPG").read_bytes() == (second / "img_00000.JPG").read_bytes()


def test_an_existing_dataset_is_kept_unless_overwrite_is_asked(tmp_path: Path) -> None:
    split = write_image_dataset(tmp_path, families=("flat_rock",), count=1, size=(64, 48))
    before = (split / "img_00000.JPG").read_bytes()
    with pytest.raises(ConfigError, match="overwrite"):
        write_image_dataset(tmp_path, families=("flat_rock",), count=1, size=(64, 48), seed=9)
    assert (split / "img_00000.JPG").read_bytes() == before
    write_image_dataset(tmp_path, families=("flat_rock",), count=1, size=(64, 48), seed=9, overwrite=True)
    assert (split / "img_00000.JPG").read_bytes() != before


def test_a_foreign_directory_is_never_replaced(tmp_path: Path) -> None:
    (tmp_path / "train").mkdir()
    (tmp_path / "train" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not a synthetic dataset"):
        write_image_dataset(tmp_path, families=("flat_rock",), count=1, size=(64, 48), overwrite=True)
    assert (tmp_path / "train" / "notes.txt").read_text() == "mine"


def test_unknown_families_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="known"):
        write_image_dataset(tmp_path, families=("coral_reef",), count=1)
