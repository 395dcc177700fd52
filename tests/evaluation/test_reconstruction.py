"""Structure-from-Motion figures (paper Table 3) on a short rendered dive."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.reconstruction import ReconstructionSummary, reconstruct
from caustic_ros.evaluation.stereo_sequences import stereo_sequence

#: The mapper runs only where the eval extra is installed; input checks run everywhere.
needs_pycolmap = pytest.mark.skipif(importlib.util.find_spec("pycolmap") is None, reason="pycolmap not installed")


@pytest.fixture(scope="module")
def dive():
    """Five left frames 0.5 s apart over sand ripples, 640x480, and the left calibration."""
    sequence = stereo_sequence("sand_ripples", seconds=2.0, rate_hz=2.0, size=(640, 480), seed=1)
    return [sequence.left_frame(index) for index in range(len(sequence))], sequence.left_camera


@needs_pycolmap
def test_caustic_free_references_reconstruct(dive, tmp_path):
    frames, camera = dive
    summary = reconstruct([frame.reference for frame in frames], camera=camera, workdir=tmp_path / "sfm")
    assert summary.images == 5
    assert summary.registered >= 4
    assert summary.sparse_points > 100
    assert 0.0 < summary.mean_reprojection_px < 2.0
    assert summary.mean_track_length >= 2.0
    assert (tmp_path / "sfm" / "database.db").is_file()
    assert len(list((tmp_path / "sfm" / "images").glob("*.png"))) == 5
    assert summary.row()["sparse_points"] == summary.sparse_points
    assert summary.lines("reference")[2].startswith("reference")


@needs_pycolmap
def test_uniform_images_reconstruct_nothing():
    summary = reconstruct([np.full((120, 160, 3), 128, np.uint8)] * 4)
    assert (summary.images, summary.registered, summary.sparse_points) == (4, 0, 0)
    assert math.isnan(summary.mean_reprojection_px)
    assert summary == ReconstructionSummary.empty(4)


@pytest.mark.parametrize("images", [
    [],
    [np.zeros((120, 160, 3), np.uint8)],
    [np.zeros((120, 160, 3), np.float32)] * 2,
    [np.zeros((120, 160, 3), np.uint8), np.zeros((120, 161, 3), np.uint8)],
    [np.zeros((120, 160, 4), np.uint8)] * 2,
], ids=["empty", "single", "float", "sizes", "channels"])
def test_bad_images_raise(images):
    with pytest.raises(ConfigError):
        reconstruct(images)


def test_camera_of_another_size_raises(dive):
    _, camera = dive
    with pytest.raises(ConfigError, match="640x480"):
        reconstruct([np.zeros((240, 320, 3), np.uint8)] * 2, camera=camera)


def test_non_empty_workdir_raises(tmp_path):
    (tmp_path / "old.txt").write_text("x")
    with pytest.raises(ConfigError, match="empty"):
        reconstruct([np.zeros((120, 160, 3), np.uint8)] * 2, workdir=tmp_path)


def test_calibration_becomes_a_colmap_camera(dive):
    from caustic_ros.core.camera_model import CameraModel
    from caustic_ros.evaluation.reconstruction import _colmap_camera

    _, camera = dive
    model, params = _colmap_camera(camera, 640, 480)
    values = [float(value) for value in params.split(",")]
    assert model == "OPENCV"
    # COLMAP's pixel centres sit at +0.5: the principal point moves by half a pixel.
    assert values[:4] == pytest.approx([camera.K[0, 0], camera.K[1, 1], camera.K[0, 2] + 0.5, camera.K[1, 2] + 0.5])
    assert values[4:] == pytest.approx(camera.D[:4].tolist())
    with_k3 = CameraModel.create(640, 480, camera.K, [*camera.D[:4], 0.001])
    assert _colmap_camera(with_k3, 640, 480)[0] == "FULL_OPENCV"
    fisheye = CameraModel.create(640, 480, camera.K, [0.1, 0.0, 0.0, 0.0], distortion_model="equidistant")
    assert _colmap_camera(fisheye, 640, 480)[0] == "OPENCV_FISHEYE"
