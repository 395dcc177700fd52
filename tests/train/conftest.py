"""A toy dataset in the R-CAUSTIC layout: bright curved lines are caustics, bright discs are not."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest


def write_toy_rcaustic(root: Path, *, count: int, size: tuple[int, int] = (160, 128), seed: int = 0,
                       split: str = "train") -> Path:
    """Write ``count`` image/mask pairs to ``root/split``; returns the split folder."""
    width, height = size
    rng = np.random.default_rng(seed)
    folder = root / split
    folder.mkdir(parents=True, exist_ok=True)
    for index in range(count):
        base = rng.uniform(40, 110, size=3)
        image = np.clip(base + rng.normal(0, 12, (height, width, 3)), 0, 255).astype(np.uint8)
        mask = np.zeros((height, width), np.uint8)
        for _ in range(6):
            points = np.cumsum(rng.normal(0, 18, (6, 2)), axis=0) + rng.uniform(0, [width, height])
            cv2.polylines(mask, [points.astype(np.int32)], False, 255, int(rng.integers(2, 6)))
        image[mask > 0] = np.clip(image[mask > 0].astype(np.int16) + 110, 0, 255).astype(np.uint8)
        for _ in range(2):
            centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
            cv2.circle(image, centre, int(rng.integers(6, 14)), (235, 235, 235), -1)
            cv2.circle(mask, centre, 14, 0, -1)
        cv2.imwrite(str(folder / f"img_{index:04d}.JPG"), image, [cv2.IMWRITE_JPEG_QUALITY, 95])
        cv2.imwrite(str(folder / f"gts_{index:04d}.jpg"), mask, [cv2.IMWRITE_JPEG_QUALITY, 90])
    return folder


@pytest.fixture
def toy_dataset(tmp_path: Path) -> Path:
    root = tmp_path / "toy"
    write_toy_rcaustic(root, count=6)
    return root
