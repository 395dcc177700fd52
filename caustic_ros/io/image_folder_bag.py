"""A folder of image files as a one-camera dive bag, the way a camera driver would have recorded it.

Footage often arrives as frames extracted from a video (``ffmpeg -i dive.mp4 frame_%04d.jpg``)
rather than as a bag. :func:`write_image_folder_bag` turns such a folder into a rosbag2
(MCAP) directory that ``caustic-ros replay`` reads like any recording: per frame a
``sensor_msgs/CompressedImage`` on ``<cam>/image_raw/compressed`` and a
``sensor_msgs/CameraInfo`` on ``<cam>/camera_info`` with the same header, stamped at the
given frame rate. JPEG and 8-bit PNG files are stored byte for byte (no second lossy
encoding); other formats are stored as PNG.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.errors import ConfigError, GeometryError, ImageEncodingError
from caustic_ros.io.bag_writer import BagWriter
from caustic_ros.io.camera_model import camera_info_fields
from caustic_ros.io.image_codec import encode_compressed
from caustic_ros.io.image_files import read_image

#: File name endings read as frames (case-insensitive); anything else in the folder is ignored.
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
#: Header stamp of the first frame: a fixed epoch keeps bags byte-reproducible.
FIRST_STAMP_NS = 1_700_000_000_000_000_000
COMPRESSED_TOPIC_SUFFIX = "/image_raw/compressed"
CAMERA_INFO_TOPIC_SUFFIX = "/camera_info"
_JPEG_MAGIC = b"\xff\xd8\xff"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@dataclasses.dataclass(frozen=True)
class ImageFolderBag:
    """What :func:`write_image_folder_bag` wrote.

    Attributes:
        path: the bag directory.
        frames: frames written, one image and one camera_info each.
        width, height: the frames' size in pixels.
        rate_hz: the frame rate of the header stamps.
        image_topic, camera_info_topic: where the frames and their calibration are.
    """

    path: Path
    frames: int
    width: int
    height: int
    rate_hz: float
    image_topic: str
    camera_info_topic: str


def _natural_key(path: Path) -> tuple[Any, ...]:
    """``frame_2`` before ``frame_10``: digit runs compare as numbers."""
    return tuple(int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name))


def image_files(folder: str | Path) -> tuple[Path, ...]:
    """The image files of ``folder`` (not its sub-folders), in natural name order.

    Raises:
        ConfigError: ``folder`` is not a directory, or holds no file ending in one of
            :data:`IMAGE_SUFFIXES`.
    """
    directory = Path(folder)
    if not directory.is_dir():
        msg = f"{directory} is not a folder of frames"
        raise ConfigError(msg)
    files = sorted((path for path in directory.iterdir()
                    if path.suffix.lower() in IMAGE_SUFFIXES and not path.is_dir()), key=_natural_key)
    if not files:
        msg = f"no image files ({', '.join(IMAGE_SUFFIXES)}) in {directory}"
        raise ConfigError(msg)
    return tuple(files)


def frame_size(path: Path) -> tuple[int, int]:
    """``(width, height)`` of an image file.

    Raises:
        ImageEncodingError: the file cannot be read or decoded.
    """
    image = read_image(path)
    return int(image.shape[1]), int(image.shape[0])


def _complete_bytes(path: Path) -> bytes:
    """The file's bytes, refused where a JPEG lacks its end: some libjpeg builds decode a cut-off
    file into a partly grey frame with no more than a warning.

    Raises:
        ImageEncodingError: a JPEG without its end-of-image marker, or a file that cannot be read.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        msg = f"cannot read image {path}: {exc.strerror or exc}"
        raise ImageEncodingError(msg) from None
    if data.startswith(_JPEG_MAGIC) and not data[-64:].rstrip(b"\0").endswith(b"\xff\xd9"):
        msg = f"cannot read image {path}: the JPEG is cut short (no end-of-image marker)"
        raise ImageEncodingError(msg)
    return data


def _compressed_payload(path: Path, data: bytes, image: np.ndarray) -> tuple[str, bytes]:
    """``(format, payload)`` of one frame as image_transport's ``compressed`` plugin names it: the
    file's own bytes where they are a JPEG or a PNG of 8-bit grey or BGR pixels, else the decoded
    pixels as PNG (alpha dropped, 16 bits kept).

    Raises:
        ImageEncodingError: pixels a PNG cannot store (floating point).
    """
    mono = image.ndim == 2 or image.shape[2] == 1
    depth = 16 if image.dtype == np.uint16 else 8
    encoding = f"mono{depth}" if mono else f"bgr{depth}"
    if image.dtype == np.uint8 and (mono or image.shape[2] == 3):
        target = "" if mono else "bgr8"
        if data.startswith(_JPEG_MAGIC):
            return f"{encoding}; jpeg compressed {target}", data
        if data.startswith(_PNG_MAGIC):
            return f"{encoding}; png compressed {target}", data
    try:
        return encode_compressed(image, "png", encoding=encoding)
    except ImageEncodingError as exc:
        msg = f"cannot store frame {path}: {exc}"
        raise ImageEncodingError(msg) from None


def write_image_folder_bag(files: Sequence[Path], output: str | Path, camera: CameraModel, *,
                           camera_namespace: str = "/camera", rate_hz: float = 30.0,
                           first_stamp_ns: int = FIRST_STAMP_NS, overwrite: bool = False) -> ImageFolderBag:
    """Write the frames ``files`` with ``camera``'s calibration as a new rosbag2 MCAP bag.

    Args:
        files: image files, in the order they were taken (see :func:`image_files`).
        output: the new bag directory.
        camera: the calibration of every frame; its size must be the frames' size.
        camera_namespace: the camera's namespace (``/camera``: ``/camera/image_raw/compressed``).
        rate_hz: frames per second; frame ``i`` is stamped ``first_stamp_ns + i / rate_hz``.
        first_stamp_ns: header stamp (and log time) of the first frame.
        overwrite: replace an existing bag at ``output``.

    Returns:
        What was written.

    Raises:
        ConfigError: no files, a rate that is not positive, a namespace that is no topic name.
        ImageEncodingError: a file that cannot be read or decoded, or frames of different sizes.
        GeometryError: a calibration for another image size than the frames'.
        BagError: the bag cannot be written (see :class:`~caustic_ros.io.bag_writer.BagWriter`).
    """
    if not files:
        msg = "no frames to write"
        raise ConfigError(msg)
    if not rate_hz > 0.0:
        msg = f"the frame rate must be > 0 Hz, got {rate_hz:g}"
        raise ConfigError(msg)
    namespace = "/" + camera_namespace.strip("/")
    if namespace == "/" or not re.fullmatch(r"(/[A-Za-z_][A-Za-z0-9_]*)+", namespace):
        msg = f"camera namespace must be a ROS name such as /camera, got {camera_namespace!r}"
        raise ConfigError(msg)
    frame_id = namespace.strip("/").replace("/", "_") + "_optical_frame"
    fields = camera_info_fields(dataclasses.replace(camera, frame_id=frame_id))
    image_topic, info_topic = namespace + COMPRESSED_TOPIC_SUFFIX, namespace + CAMERA_INFO_TOPIC_SUFFIX
    with BagWriter(output, overwrite=overwrite) as writer:
        types = writer.typestore.types
        image_conn = writer.add_connection(image_topic, "sensor_msgs/msg/CompressedImage")
        info_conn = writer.add_connection(info_topic, "sensor_msgs/msg/CameraInfo")
        roi = types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        for index, path in enumerate(files):
            image = read_image(path)
            height, width = image.shape[:2]
            if (width, height) != (camera.width, camera.height) and index == 0:
                msg = f"frame {path} is {width}x{height}, the calibration is for {camera.width}x{camera.height} images"
                raise GeometryError(msg)
            if (width, height) != (camera.width, camera.height):
                msg = f"frame {path} is {width}x{height}, the frames before it {camera.width}x{camera.height}"
                raise ImageEncodingError(msg)
            stamp_ns = first_stamp_ns + round(index * 1e9 / rate_hz)
            header = types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000,
                                                           nanosec=stamp_ns % 1_000_000_000),
                frame_id=frame_id)
            fmt, payload = _compressed_payload(path, _complete_bytes(path), image)
            writer.write_message(image_conn, stamp_ns, types["sensor_msgs/msg/CompressedImage"](
                header=header, format=fmt, data=np.frombuffer(payload, np.uint8)))
            writer.write_message(info_conn, stamp_ns, types["sensor_msgs/msg/CameraInfo"](
                header=header, height=fields.height, width=fields.width, distortion_model=fields.distortion_model,
                d=np.array(fields.d, np.float64), k=np.array(fields.k, np.float64),
                r=np.array(fields.r, np.float64), p=np.array(fields.p, np.float64), binning_x=0, binning_y=0,
                roi=roi))
    return ImageFolderBag(path=Path(output), frames=len(files), width=camera.width, height=camera.height,
                          rate_hz=rate_hz, image_topic=image_topic, camera_info_topic=info_topic)


__all__ = ["IMAGE_SUFFIXES", "ImageFolderBag", "frame_size", "image_files", "write_image_folder_bag"]
