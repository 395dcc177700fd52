"""``sensor_msgs/Image`` and ``sensor_msgs/CompressedImage`` <-> numpy, without cv_bridge.

The functions read message *fields* (``height``, ``width``, ``encoding``, ``step``,
``is_bigendian``, ``data``; ``format`` and ``data`` for compressed images) and never
import rclpy, so the same code decodes rclpy message objects on a live node and rosbags
message dataclasses in the offline replay.

Arrays follow the OpenCV convention, as cv_bridge returns them: colour is BGR
``(H, W, 3)`` or BGRA ``(H, W, 4)``; mono, ``16UC1`` and ``32FC1`` are ``(H, W)``;
dtypes are uint8, uint16 or float32 in native byte order; Bayer mosaics are debayered
to BGR of the mosaic's depth.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import cv2
import numpy as np

from caustic_ros.errors import ImageEncodingError

#: Largest accepted side and pixel count; anything bigger is a corrupt header, not a camera.
MAX_SIDE = 16384
MAX_PIXELS = 2**28

IMAGE_MSGTYPES = ("sensor_msgs/msg/Image", "sensor_msgs/Image")
COMPRESSED_MSGTYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/CompressedImage")


@dataclasses.dataclass(frozen=True)
class _Layout:
    """How an encoding lays out one pixel: channels, element dtype, colour meaning."""

    channels: int
    dtype: np.dtype
    kind: str  # "mono", "bgr", "rgb", "bgra", "rgba", "bayer"
    bayer_pattern: str = ""  # e.g. "rggb": top-left 2x2 block row by row


def _bayer_layouts() -> dict[str, _Layout]:
    layouts = {}
    for pattern in ("rggb", "bggr", "gbrg", "grbg"):
        layouts[f"bayer_{pattern}8"] = _Layout(1, np.dtype(np.uint8), "bayer", pattern)
        layouts[f"bayer_{pattern}16"] = _Layout(1, np.dtype(np.uint16), "bayer", pattern)
    return layouts


_LAYOUTS: dict[str, _Layout] = {
    "mono8": _Layout(1, np.dtype(np.uint8), "mono"),
    "8UC1": _Layout(1, np.dtype(np.uint8), "mono"),
    "mono16": _Layout(1, np.dtype(np.uint16), "mono"),
    "16UC1": _Layout(1, np.dtype(np.uint16), "mono"),
    "32FC1": _Layout(1, np.dtype(np.float32), "mono"),
    "bgr8": _Layout(3, np.dtype(np.uint8), "bgr"),
    "8UC3": _Layout(3, np.dtype(np.uint8), "bgr"),
    "rgb8": _Layout(3, np.dtype(np.uint8), "rgb"),
    "bgra8": _Layout(4, np.dtype(np.uint8), "bgra"),
    "rgba8": _Layout(4, np.dtype(np.uint8), "rgba"),
    "bgr16": _Layout(3, np.dtype(np.uint16), "bgr"),
    "rgb16": _Layout(3, np.dtype(np.uint16), "rgb"),
    **_bayer_layouts(),
}

SUPPORTED_ENCODINGS: tuple[str, ...] = tuple(_LAYOUTS)

# cv_bridge's mapping: OpenCV names a Bayer pattern after the second row's middle pair,
# so ROS "rggb" is OpenCV "BG".
_DEBAYER_CODES = {
    "rggb": cv2.COLOR_BayerBG2BGR,
    "bggr": cv2.COLOR_BayerRG2BGR,
    "gbrg": cv2.COLOR_BayerGR2BGR,
    "grbg": cv2.COLOR_BayerGB2BGR,
}
_BGR_INDEX = {"b": 0, "g": 1, "r": 2}


@dataclasses.dataclass(frozen=True)
class ImageFields:
    """The fields of a ``sensor_msgs/Image`` except the header.

    ``data`` holds ``height * step`` bytes; :func:`encode_image` writes rows without
    padding (``step = width * channels * element size``) in little-endian order.
    """

    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: bytes


def _layout(encoding: str) -> _Layout:
    try:
        return _LAYOUTS[encoding]
    except KeyError:
        msg = f"unsupported image encoding {encoding!r}; supported: {', '.join(SUPPORTED_ENCODINGS)}"
        raise ImageEncodingError(msg) from None


def _check_size(height: int, width: int) -> None:
    if height <= 0 or width <= 0:
        msg = f"image has zero size ({width}x{height})"
        raise ImageEncodingError(msg)
    if height > MAX_SIDE or width > MAX_SIDE or height * width > MAX_PIXELS:
        msg = f"image size {width}x{height} exceeds the {MAX_SIDE} px per side / {MAX_PIXELS} px limit"
        raise ImageEncodingError(msg)


def _byte_view(data: Any) -> np.ndarray:
    """A flat uint8 view of a message's ``data`` (bytes, array.array, numpy or list)."""
    if isinstance(data, np.ndarray):
        return np.ascontiguousarray(data).reshape(-1).view(np.uint8)
    try:
        return np.frombuffer(memoryview(data), dtype=np.uint8)
    except TypeError:
        # A plain list of ints, as a hand-built message may carry.
        return np.asarray(data, dtype=np.uint8)


def decode_image(msg: Any) -> np.ndarray:
    """Decode a ``sensor_msgs/Image`` into an OpenCV-convention array.

    Args:
        msg: anything with ``height``, ``width``, ``encoding``, ``is_bigendian``,
            ``step`` and ``data`` fields (rclpy message, rosbags dataclass).

    Returns:
        ``(H, W)`` uint8/uint16/float32 for mono, ``16UC1`` and ``32FC1``;
        ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA for colour (rgb/rgba are reordered);
        ``(H, W, 3)`` BGR of the mosaic's depth for ``bayer_*``. Always a fresh,
        writable, C-contiguous array in native byte order.

    Raises:
        ImageEncodingError: unknown encoding, zero or absurd size, ``step`` shorter
            than a row, or ``data`` length other than ``height * step``.
    """
    encoding = str(msg.encoding)
    layout = _layout(encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    _check_size(height, width)
    row_bytes = width * layout.channels * layout.dtype.itemsize
    if step < row_bytes:
        msg_text = f"{encoding} image step {step} is smaller than one row ({width} px * " \
                   f"{layout.channels * layout.dtype.itemsize} B = {row_bytes} B)"
        raise ImageEncodingError(msg_text)
    raw = _byte_view(msg.data)
    if raw.size != height * step:
        msg_text = f"{encoding} image data has {raw.size} bytes, expected height * step = {height} * {step} " \
                   f"= {height * step}"
        raise ImageEncodingError(msg_text)
    # Rows may be padded (step > row_bytes) and need not be aligned to the element size.
    rows = raw.reshape(height, step)[:, :row_bytes]
    dtype = layout.dtype.newbyteorder(">" if msg.is_bigendian else "<") if layout.dtype.itemsize > 1 \
        else layout.dtype
    pixels = rows.view(dtype)
    shape = (height, width) if layout.channels == 1 else (height, width, layout.channels)
    image = pixels.reshape(shape).astype(layout.dtype.newbyteorder("="), copy=True)
    if layout.kind == "rgb":
        return cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    if layout.kind == "rgba":
        return cv2.cvtColor(image, cv2.COLOR_RGBA2BGRA)
    if layout.kind == "bayer":
        if height < 2 or width < 2:
            msg_text = f"{encoding} image {width}x{height} is smaller than one 2x2 Bayer cell"
            raise ImageEncodingError(msg_text)
        return cv2.cvtColor(image, _DEBAYER_CODES[layout.bayer_pattern])
    return image


def _to_channels(array: np.ndarray, channels: int, encoding: str) -> np.ndarray:
    """Bring an OpenCV-convention array to 1, 3 (BGR) or 4 (BGRA) channels."""
    have = 1 if array.ndim == 2 else array.shape[2]
    if array.ndim == 3 and have == 1:
        array, have = array[:, :, 0], 1
    if have == channels:
        return array
    codes = {
        (1, 3): cv2.COLOR_GRAY2BGR, (1, 4): cv2.COLOR_GRAY2BGRA,
        (3, 1): cv2.COLOR_BGR2GRAY, (3, 4): cv2.COLOR_BGR2BGRA,
        (4, 1): cv2.COLOR_BGRA2GRAY, (4, 3): cv2.COLOR_BGRA2BGR,
    }
    code = codes.get((have, channels))
    if code is None:
        msg = f"cannot encode a {have}-channel array as {encoding}"
        raise ImageEncodingError(msg)
    return cv2.cvtColor(np.ascontiguousarray(array), code)


def _mosaic(bgr: np.ndarray, pattern: str) -> np.ndarray:
    """Sample a ``(H, W, 3)`` BGR image into a ``(H, W)`` Bayer mosaic of ``pattern``."""
    mosaic = np.empty(bgr.shape[:2], dtype=bgr.dtype)
    for index, letter in enumerate(pattern):
        dy, dx = divmod(index, 2)
        mosaic[dy::2, dx::2] = bgr[dy::2, dx::2, _BGR_INDEX[letter]]
    return mosaic


def encode_image(array: np.ndarray, encoding: str) -> ImageFields:
    """Encode an OpenCV-convention array as the fields of a ``sensor_msgs/Image``.

    Args:
        array: ``(H, W)``, ``(H, W, 1)``, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA whose
            dtype matches the encoding's depth (uint8, uint16 or float32). Channel counts
            are converted (BGR to mono, mono to BGR, alpha added or dropped); for
            ``bayer_*`` a BGR array is sampled into the mosaic and an ``(H, W)`` array is
            taken as the mosaic itself.
        encoding: one of :data:`SUPPORTED_ENCODINGS`.

    Returns:
        Unpadded, little-endian fields.

    Raises:
        ImageEncodingError: unknown encoding, wrong dtype, unusable shape or size.
    """
    layout = _layout(encoding)
    array = np.asarray(array)
    if array.ndim not in (2, 3):
        msg = f"expected an (H, W) or (H, W, C) array to encode as {encoding}, got shape {array.shape}"
        raise ImageEncodingError(msg)
    height, width = int(array.shape[0]), int(array.shape[1])
    _check_size(height, width)
    if array.dtype != layout.dtype:
        msg = f"{encoding} needs a {layout.dtype} array, got {array.dtype}"
        raise ImageEncodingError(msg)
    if layout.kind == "bayer":
        pixels = array if array.ndim == 2 else _mosaic(_to_channels(array, 3, encoding), layout.bayer_pattern)
    else:
        pixels = _to_channels(array, layout.channels, encoding)
        if layout.kind == "rgb":
            pixels = cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB)
        elif layout.kind == "rgba":
            pixels = cv2.cvtColor(pixels, cv2.COLOR_BGRA2RGBA)
    little = np.ascontiguousarray(pixels, dtype=layout.dtype.newbyteorder("<"))
    return ImageFields(
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=width * layout.channels * layout.dtype.itemsize,
        data=little.tobytes(),
    )


# --- CompressedImage ---------------------------------------------------------------------

_JPEG_MAGIC = b"\xff\xd8\xff"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _compressed_kind(fmt: str, payload: np.ndarray) -> str:
    """``jpeg`` or ``png``, from the payload's magic bytes (the format string may lie)."""
    if "compresseddepth" in fmt.lower():
        msg = f"compressedDepth images are not supported (format {fmt!r})"
        raise ImageEncodingError(msg)
    head = payload[:8].tobytes()
    if head.startswith(_JPEG_MAGIC):
        return "jpeg"
    if head.startswith(_PNG_MAGIC):
        return "png"
    msg = f"compressed image payload ({payload.size} B, format {fmt!r}) is neither JPEG nor PNG"
    raise ImageEncodingError(msg)


def decode_compressed(msg: Any) -> np.ndarray:
    """Decode a ``sensor_msgs/CompressedImage`` (JPEG or PNG) into an OpenCV-convention array.

    Args:
        msg: anything with ``format`` and ``data`` fields. ``format`` may be plain
            (``"jpeg"``, ``"png"``) or as image_transport writes it
            (``"rgb8; jpeg compressed bgr8"``, ``"mono8; png compressed "``).

    Returns:
        ``(H, W)`` mono, ``(H, W, 3)`` BGR, or ``(H, W, 4)`` BGRA for PNGs with alpha;
        uint8, or uint16 for 16-bit PNGs. The source encoding named before ``;`` is not
        re-applied: colour always comes back BGR, as the OpenCV convention says.

    Raises:
        ImageEncodingError: empty, truncated or undecodable payload, or a size beyond
            the limits :func:`decode_image` applies.
    """
    fmt = str(msg.format)
    payload = _byte_view(msg.data)
    if payload.size == 0:
        msg_text = f"compressed image (format {fmt!r}) has no data"
        raise ImageEncodingError(msg_text)
    kind = _compressed_kind(fmt, payload)
    # libjpeg decodes a cut-off file into a partly grey image with only a warning; a
    # complete JPEG ends with the EOI marker (possibly followed by padding zeros).
    if kind == "jpeg" and not np.trim_zeros(payload[-64:], "b").tobytes().endswith(b"\xff\xd9"):
        msg_text = f"JPEG payload ({payload.size} B) is truncated: no end-of-image marker"
        raise ImageEncodingError(msg_text)
    image = cv2.imdecode(payload, cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        msg_text = f"cannot decode {kind.upper()} payload ({payload.size} B, format {fmt!r})"
        raise ImageEncodingError(msg_text)
    _check_size(image.shape[0], image.shape[1])
    return image


def encode_compressed(
    array: np.ndarray,
    fmt: str = "jpeg",
    *,
    quality: int = 90,
    encoding: str = "bgr8",
    png_level: int = 3,
) -> tuple[str, bytes]:
    """Compress an OpenCV-convention array the way image_transport's ``compressed`` plugin does.

    Args:
        array: ``(H, W)`` mono or ``(H, W, 3|4)`` BGR/BGRA, uint8 (JPEG, PNG) or uint16 (PNG).
        fmt: ``jpeg`` (or ``jpg``) or ``png``.
        quality: JPEG quality 1..100.
        encoding: the source image's ROS encoding, written before ``;`` in the format
            string; mono encodings (``mono8``, ``mono16``, ``8UC1``, ``16UC1``) store a
            single-channel file, anything else a BGR file (alpha is dropped, as
            image_transport does).
        png_level: PNG compression level 0..9 (image_transport's default is 3).

    Returns:
        ``(format, payload)``, e.g. ``("bgr8; jpeg compressed bgr8", b"\\xff\\xd8...")``.

    Raises:
        ImageEncodingError: unknown format, out-of-range quality, or a dtype the format
            cannot store.
    """
    kind = {"jpeg": "jpeg", "jpg": "jpeg", "png": "png"}.get(fmt.lower())
    if kind is None:
        msg = f"compressed format must be jpeg or png, got {fmt!r}"
        raise ImageEncodingError(msg)
    if not 1 <= quality <= 100 or not 0 <= png_level <= 9:
        msg = f"quality must be in 1..100 and png_level in 0..9, got {quality} and {png_level}"
        raise ImageEncodingError(msg)
    array = np.asarray(array)
    if array.ndim not in (2, 3):
        msg = f"expected an (H, W) or (H, W, C) array to compress, got shape {array.shape}"
        raise ImageEncodingError(msg)
    _check_size(array.shape[0], array.shape[1])
    allowed = (np.uint8,) if kind == "jpeg" else (np.uint8, np.uint16)
    if array.dtype not in allowed:
        msg = f"{kind} cannot store {array.dtype} pixels"
        raise ImageEncodingError(msg)
    is_mono = encoding in ("mono8", "mono16", "8UC1", "16UC1")
    pixels = _to_channels(array, 1 if is_mono else 3, encoding)
    target = "" if is_mono else f"bgr{8 * pixels.dtype.itemsize}"
    if kind == "jpeg":
        ok, buffer = cv2.imencode(".jpg", pixels, [cv2.IMWRITE_JPEG_QUALITY, quality])
    else:
        ok, buffer = cv2.imencode(".png", pixels, [cv2.IMWRITE_PNG_COMPRESSION, png_level])
    if not ok:
        msg = f"OpenCV could not encode a {pixels.shape} {pixels.dtype} array as {kind}"
        raise ImageEncodingError(msg)
    return f"{encoding}; {kind} compressed {target}", buffer.tobytes()


def decode_any(msg: Any, msgtype: str) -> np.ndarray:
    """Decode an ``Image`` or a ``CompressedImage`` by its type name.

    Args:
        msg: the message object.
        msgtype: ``sensor_msgs/msg/Image`` or ``sensor_msgs/msg/CompressedImage``
            (the ROS 1 spellings without ``/msg/`` are accepted too).

    Raises:
        ImageEncodingError: another message type, or what the decoder raises.
    """
    if msgtype in IMAGE_MSGTYPES:
        return decode_image(msg)
    if msgtype in COMPRESSED_MSGTYPES:
        return decode_compressed(msg)
    msg_text = f"{msgtype} is not an image message type"
    raise ImageEncodingError(msg_text)
