"""A folder of image files becomes a one-camera bag that reads back as the frames it was made of."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.errors import ConfigError, GeometryError, ImageEncodingError
from caustic_ros.io.bag_reader import open_bag
from caustic_ros.io.camera_model import camera_model_from_camera_info
from caustic_ros.io.image_codec import decode_compressed
from caustic_ros.io.image_folder_bag import FIRST_STAMP_NS, image_files, write_image_folder_bag

WIDTH, HEIGHT = 64, 48


def _camera(width: int = WIDTH, height: int = HEIGHT) -> CameraModel:
    return CameraModel.create(width, height, [50.0, 0, width / 2, 0, 50.0, height / 2, 0, 0, 1], [0.1, -0.02, 0, 0, 0])


def _frame(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)


def _read_back(bag: Path) -> tuple[list[tuple[int, str, bytes]], list[tuple[int, object]]]:
    images, infos = [], []
    with open_bag(bag) as opened:
        for message in opened.messages():
            decoded = opened.deserialize(message.data, message.connection.msgtype)
            stamp = decoded.header.stamp.sec * 1_000_000_000 + decoded.header.stamp.nanosec
            assert stamp == message.log_time_ns
            if message.connection.topic == "/rov/front/image_raw/compressed":
                images.append((stamp, decoded.format, bytes(decoded.data)))
            elif message.connection.topic == "/rov/front/camera_info":
                infos.append((stamp, decoded))
    return images, infos


def test_frames_are_stored_in_natural_order_byte_for_byte_each_with_its_camera_info(tmp_path: Path) -> None:
    folder = tmp_path / "frames"
    folder.mkdir()
    names = ["frame_10.jpg", "frame_2.jpg", "frame_1.png"]
    for seed, name in enumerate(names):
        cv2.imwrite(str(folder / name), _frame(seed))
    (folder / "notes.txt").write_text("not a frame")
    files = image_files(folder)
    assert [path.name for path in files] == ["frame_1.png", "frame_2.jpg", "frame_10.jpg"]

    written = write_image_folder_bag(files, tmp_path / "bag", _camera(), camera_namespace="rov/front", rate_hz=20.0)

    assert (written.frames, written.width, written.height) == (3, WIDTH, HEIGHT)
    images, infos = _read_back(tmp_path / "bag")
    assert [stamp for stamp, _, _ in images] == [FIRST_STAMP_NS + i * 50_000_000 for i in range(3)]
    assert [stamp for stamp, _ in infos] == [stamp for stamp, _, _ in images]
    assert [payload for _, _, payload in images] == [path.read_bytes() for path in files]
    assert [fmt for _, fmt, _ in images] == ["bgr8; png compressed bgr8", "bgr8; jpeg compressed bgr8",
                                             "bgr8; jpeg compressed bgr8"]
    model = camera_model_from_camera_info(infos[0][1])
    assert np.allclose(model.K, _camera().K) and np.allclose(model.D, _camera().D)
    assert model.frame_id == "rov_front_optical_frame"


def test_a_sixteen_bit_frame_keeps_its_depth_and_a_bitmap_is_stored_as_png(tmp_path: Path) -> None:
    deep = (np.arange(WIDTH * HEIGHT, dtype=np.uint16).reshape(HEIGHT, WIDTH) * 13)
    cv2.imwrite(str(tmp_path / "a.tiff"), deep)
    cv2.imwrite(str(tmp_path / "b.bmp"), _frame(1))
    write_image_folder_bag(image_files(tmp_path), tmp_path / "bag", _camera(), camera_namespace="/rov/front")

    images, _ = _read_back(tmp_path / "bag")
    first = decode_compressed(type("Message", (), {"format": images[0][1], "data": images[0][2]})())
    second = decode_compressed(type("Message", (), {"format": images[1][1], "data": images[1][2]})())
    assert images[0][1].startswith("mono16; png") and first.dtype == np.uint16
    assert np.array_equal(first, deep)
    assert np.array_equal(second, _frame(1))


def test_bad_folders_frames_and_calibrations_are_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no image files"):
        image_files(tmp_path)
    with pytest.raises(ConfigError, match="not a folder"):
        image_files(tmp_path / "missing")
    cv2.imwrite(str(tmp_path / "a.png"), _frame(0))
    (tmp_path / "b.jpg").write_bytes(b"no jpeg")
    with pytest.raises(ImageEncodingError, match="b.jpg"):
        write_image_folder_bag(image_files(tmp_path), tmp_path / "bag1", _camera())
    whole = cv2.imencode(".jpg", _frame(1))[1].tobytes()
    (tmp_path / "b.jpg").write_bytes(whole[: len(whole) - 100])  # a copy cut short
    with pytest.raises(ImageEncodingError, match="cannot read image .*b.jpg"):
        write_image_folder_bag(image_files(tmp_path), tmp_path / "bag1", _camera())
    (tmp_path / "b.jpg").unlink()
    cv2.imwrite(str(tmp_path / "c.png"), np.zeros((HEIGHT // 2, WIDTH, 3), np.uint8))
    with pytest.raises(ImageEncodingError, match="c.png is 64x24, the frames before it 64x48"):
        write_image_folder_bag(image_files(tmp_path), tmp_path / "bag2", _camera())
    with pytest.raises(GeometryError, match="calibration is for 128x96"):
        write_image_folder_bag(image_files(tmp_path), tmp_path / "bag3", _camera(128, 96))
    with pytest.raises(ConfigError, match="frame rate"):
        write_image_folder_bag(image_files(tmp_path), tmp_path / "bag4", _camera(), rate_hz=0.0)
    assert not any(path.name.startswith("bag") for path in tmp_path.iterdir())
