"""Image message <-> numpy conversion on rclpy messages and on rosbags dataclasses."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from caustic_ros.errors import ImageEncodingError
from caustic_ros.io.image_codec import (
    SUPPORTED_ENCODINGS,
    ImageFields,
    decode_any,
    decode_compressed,
    decode_image,
    encode_compressed,
    encode_image,
)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
BAYER_PATTERNS = ("rggb", "bggr", "gbrg", "grbg")


def rosbags_image(fields: ImageFields, **overrides: object) -> object:
    """A rosbags ``sensor_msgs/msg/Image`` dataclass holding ``fields``."""
    image_type = TYPESTORE.types["sensor_msgs/msg/Image"]
    header_type = TYPESTORE.types["std_msgs/msg/Header"]
    time_type = TYPESTORE.types["builtin_interfaces/msg/Time"]
    values = dataclass_values(fields) | overrides
    values["data"] = np.frombuffer(bytes(values["data"]), np.uint8)
    return image_type(header=header_type(stamp=time_type(sec=1, nanosec=2), frame_id="cam"), **values)


def rclpy_image(fields: ImageFields, **overrides: object) -> object:
    """An rclpy ``sensor_msgs.msg.Image`` holding ``fields``."""
    from sensor_msgs.msg import Image

    values = dataclass_values(fields) | overrides
    msg = Image(height=values["height"], width=values["width"], encoding=values["encoding"],
                is_bigendian=values["is_bigendian"], step=values["step"])
    msg.data = bytes(values["data"])
    return msg


def dataclass_values(fields: ImageFields) -> dict[str, object]:
    return {"height": fields.height, "width": fields.width, "encoding": fields.encoding,
            "is_bigendian": fields.is_bigendian, "step": fields.step, "data": fields.data}


MESSAGE_FACTORIES = {"rclpy": rclpy_image, "rosbags": rosbags_image}


def random_array_for(encoding: str, height: int = 6, width: int = 10) -> np.ndarray:
    """A random array in the OpenCV convention that ``encoding`` stores losslessly."""
    rng = np.random.default_rng(abs(hash(encoding)) % 2**32)
    if encoding == "32FC1":
        return rng.random((height, width), dtype=np.float32)
    dtype = np.uint16 if "16" in encoding else np.uint8
    high = np.iinfo(dtype).max
    if encoding.startswith("bayer_"):
        return rng.integers(0, high, (height, width), dtype=dtype, endpoint=True)  # the raw mosaic
    channels = {"rgb8": 3, "bgr8": 3, "8UC3": 3, "rgb16": 3, "bgr16": 3, "rgba8": 4, "bgra8": 4}.get(encoding, 1)
    shape = (height, width) if channels == 1 else (height, width, channels)
    return rng.integers(0, high, shape, dtype=dtype, endpoint=True)


def test_the_contracted_encodings_are_all_supported() -> None:
    contracted = {"mono8", "mono16", "rgb8", "bgr8", "rgba8", "bgra8", "16UC1", "32FC1", "8UC1", "8UC3",
                  *(f"bayer_{p}8" for p in BAYER_PATTERNS), *(f"bayer_{p}16" for p in BAYER_PATTERNS)}
    assert contracted <= set(SUPPORTED_ENCODINGS)


@pytest.mark.parametrize("factory", MESSAGE_FACTORIES)
@pytest.mark.parametrize("encoding", [e for e in SUPPORTED_ENCODINGS if not e.startswith("bayer_")])
def test_every_encoding_round_trips_through_a_message(encoding: str, factory: str) -> None:
    array = random_array_for(encoding)
    fields = encode_image(array, encoding)
    assert fields.step * fields.height == len(fields.data)
    decoded = decode_image(MESSAGE_FACTORIES[factory](fields))
    assert decoded.dtype == array.dtype
    np.testing.assert_array_equal(decoded, array)


@pytest.mark.parametrize("encoding", ["rgb8", "rgba8", "rgb16"])
def test_rgb_encodings_store_red_first_and_decode_to_bgr(encoding: str) -> None:
    array = random_array_for(encoding)
    fields = encode_image(array, encoding)
    stored = np.frombuffer(fields.data, array.dtype.newbyteorder("<")).reshape(array.shape)
    np.testing.assert_array_equal(stored[..., 0], array[..., 2])
    np.testing.assert_array_equal(stored[..., 2], array[..., 0])


@pytest.mark.parametrize("factory", MESSAGE_FACTORIES)
@pytest.mark.parametrize("encoding", ["mono8", "bgr8", "rgba8", "mono16", "32FC1", "bayer_rggb8"])
def test_padded_rows_are_skipped_using_step(encoding: str, factory: str) -> None:
    array = random_array_for(encoding, 5, 7)
    fields = encode_image(array, encoding)
    padding = 5  # odd on purpose: the next row starts unaligned to the element size
    rows = [fields.data[r * fields.step:(r + 1) * fields.step] + b"\xab" * padding for r in range(fields.height)]
    padded = ImageFields(fields.height, fields.width, encoding, 0, fields.step + padding, b"".join(rows))
    expected = decode_image(MESSAGE_FACTORIES[factory](fields))
    np.testing.assert_array_equal(decode_image(MESSAGE_FACTORIES[factory](padded)), expected)


@pytest.mark.parametrize("factory", MESSAGE_FACTORIES)
@pytest.mark.parametrize("encoding", ["mono16", "16UC1", "32FC1", "bgr16"])
def test_big_endian_images_decode_to_native_byte_order(encoding: str, factory: str) -> None:
    array = random_array_for(encoding)
    big = np.ascontiguousarray(array, dtype=array.dtype.newbyteorder(">"))
    fields = ImageFields(array.shape[0], array.shape[1], encoding, 1, big.strides[0], big.tobytes())
    decoded = decode_image(MESSAGE_FACTORIES[factory](fields))
    assert decoded.dtype.isnative
    np.testing.assert_array_equal(decoded, array)


@pytest.mark.parametrize("depth", [8, 16])
@pytest.mark.parametrize("pattern", BAYER_PATTERNS)
def test_a_uniform_colour_survives_mosaic_and_debayer(pattern: str, depth: int) -> None:
    dtype = np.uint8 if depth == 8 else np.uint16
    colour = np.array((10, 100, 200), dtype) * (1 if depth == 8 else 300)  # B, G, R
    bgr = np.broadcast_to(colour, (8, 12, 3)).copy()
    fields = encode_image(bgr, f"bayer_{pattern}{depth}")
    assert fields.step == 12 * (depth // 8)
    decoded = decode_image(rosbags_image(fields))
    assert decoded.shape == (8, 12, 3) and decoded.dtype == dtype
    # Every pixel, borders included: a wrong pattern would swap red and blue.
    np.testing.assert_array_equal(decoded, bgr)


def test_a_bayer_mosaic_keeps_each_sites_own_channel() -> None:
    bgr = random_array_for("bgr8", 4, 4)
    fields = encode_image(bgr, "bayer_rggb8")
    mosaic = np.frombuffer(fields.data, np.uint8).reshape(4, 4)
    assert mosaic[0, 0] == bgr[0, 0, 2]  # R
    assert mosaic[0, 1] == bgr[0, 1, 1]  # G
    assert mosaic[1, 1] == bgr[1, 1, 0]  # B


def test_encoding_converts_channel_counts_but_not_depth() -> None:
    bgr = random_array_for("bgr8")
    mono = decode_image(rosbags_image(encode_image(bgr, "mono8")))
    assert mono.shape == bgr.shape[:2]
    assert decode_image(rosbags_image(encode_image(mono, "bgr8"))).shape == bgr.shape
    with pytest.raises(ImageEncodingError, match="uint16"):
        encode_image(bgr, "mono16")


@pytest.mark.parametrize("fmt", ["jpeg", "png"])
@pytest.mark.parametrize("encoding", ["bgr8", "rgb8", "mono8"])
def test_compressed_images_round_trip(fmt: str, encoding: str) -> None:
    yy, xx = np.mgrid[0:48, 0:64]
    bgr = np.stack([xx * 4, yy * 5, (xx + yy) * 2], axis=-1).astype(np.uint8)  # smooth, JPEG-friendly
    expected = bgr if encoding != "mono8" else encode_gray(bgr)
    format_string, payload = encode_compressed(bgr, fmt, quality=95, encoding=encoding)
    assert format_string.startswith(f"{encoding}; {fmt} compressed")
    compressed_type = TYPESTORE.types["sensor_msgs/msg/CompressedImage"]
    header = TYPESTORE.types["std_msgs/msg/Header"](
        stamp=TYPESTORE.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    msg = compressed_type(header=header, format=format_string, data=np.frombuffer(payload, np.uint8))
    decoded = decode_compressed(msg)
    assert decoded.shape == expected.shape
    if fmt == "png":
        np.testing.assert_array_equal(decoded, expected)
    else:
        assert np.abs(decoded.astype(int) - expected.astype(int)).mean() < 3.0


def encode_gray(bgr: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


def test_image_transport_format_strings_name_the_target_format() -> None:
    bgr = random_array_for("bgr8")
    assert encode_compressed(bgr, "jpeg", encoding="rgb8")[0] == "rgb8; jpeg compressed bgr8"
    assert encode_compressed(bgr, "png", encoding="mono8")[0] == "mono8; png compressed "
    assert encode_compressed(bgr.astype(np.uint16) * 256, "png", encoding="bgr16")[0] == "bgr16; png compressed bgr16"


def test_sixteen_bit_png_keeps_its_depth() -> None:
    mono = random_array_for("mono16")
    format_string, payload = encode_compressed(mono, "png", encoding="mono16")
    from sensor_msgs.msg import CompressedImage

    msg = CompressedImage(format=format_string)
    msg.data = payload
    np.testing.assert_array_equal(decode_compressed(msg), mono)


def test_compressed_decoding_works_on_rclpy_messages_and_plain_format_strings() -> None:
    from sensor_msgs.msg import CompressedImage

    bgr = random_array_for("bgr8")
    _, payload = encode_compressed(bgr, "png")
    msg = CompressedImage(format="png")
    msg.data = payload
    np.testing.assert_array_equal(decode_any(msg, "sensor_msgs/msg/CompressedImage"), bgr)


def test_decode_any_dispatches_on_the_message_type() -> None:
    array = random_array_for("mono8")
    msg = rosbags_image(encode_image(array, "mono8"))
    np.testing.assert_array_equal(decode_any(msg, "sensor_msgs/msg/Image"), array)
    with pytest.raises(ImageEncodingError, match="not an image message type"):
        decode_any(msg, "sensor_msgs/msg/CameraInfo")


# --- every error case --------------------------------------------------------------------

GOOD = encode_image(np.zeros((4, 6, 3), np.uint8), "bgr8")


@pytest.mark.parametrize("factory", MESSAGE_FACTORIES)
@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"encoding": "yuv422_yuy2"}, "unsupported image encoding"),
        ({"encoding": ""}, "unsupported image encoding"),
        ({"step": 17}, "smaller than one row"),
        ({"data": GOOD.data[:-1]}, "expected height \\* step"),
        ({"data": GOOD.data + b"\0"}, "expected height \\* step"),
        ({"data": b""}, "expected height \\* step"),
        ({"height": 0, "data": b""}, "zero size"),
        ({"width": 0}, "zero size"),
        ({"width": 20000, "step": 60000}, "exceeds"),
        ({"height": 16385}, "exceeds"),
    ],
)
def test_malformed_images_raise_image_encoding_error(overrides: dict[str, object], message: str, factory: str) -> None:
    msg = MESSAGE_FACTORIES[factory](GOOD, **overrides)
    with pytest.raises(ImageEncodingError, match=message):
        decode_image(msg)


def test_a_one_pixel_bayer_image_is_rejected() -> None:
    with pytest.raises(ImageEncodingError, match="Bayer"):
        decode_image(rosbags_image(ImageFields(1, 1, "bayer_rggb8", 0, 1, b"\0")))


@pytest.mark.parametrize(
    ("fmt", "payload", "message"),
    [
        ("jpeg", b"", "no data"),
        ("jpeg", b"this is not an image at all", "neither JPEG nor PNG"),
        ("jpeg", b"\xff\xd8\xff\xe0" + bytes(200) + b"\xff\xd9", "cannot decode JPEG"),
        ("png", b"\x89PNG\r\n\x1a\n" + bytes(100), "cannot decode PNG"),
        ("16UC1; compressedDepth png", b"\x89PNG\r\n\x1a\n", "compressedDepth"),
    ],
)
def test_undecodable_compressed_payloads_raise(fmt: str, payload: bytes, message: str) -> None:
    from sensor_msgs.msg import CompressedImage

    msg = CompressedImage(format=fmt)
    msg.data = payload
    with pytest.raises(ImageEncodingError, match=message):
        decode_compressed(msg)


def test_a_truncated_jpeg_is_rejected_rather_than_half_decoded() -> None:
    from sensor_msgs.msg import CompressedImage

    _, payload = encode_compressed(random_array_for("bgr8", 64, 64), "jpeg")
    msg = CompressedImage(format="jpeg")
    msg.data = payload[: len(payload) // 2]
    with pytest.raises(ImageEncodingError, match="truncated"):
        decode_compressed(msg)


def test_encoding_rejects_what_it_cannot_store() -> None:
    with pytest.raises(ImageEncodingError, match="unsupported image encoding"):
        encode_image(np.zeros((2, 2), np.uint8), "yuv422")
    with pytest.raises(ImageEncodingError, match="shape"):
        encode_image(np.zeros(4, np.uint8), "mono8")
    with pytest.raises(ImageEncodingError, match="zero size"):
        encode_image(np.zeros((0, 4), np.uint8), "mono8")
    with pytest.raises(ImageEncodingError, match="2-channel"):
        encode_image(np.zeros((2, 2, 2), np.uint8), "bgr8")
    with pytest.raises(ImageEncodingError, match="jpeg cannot store uint16"):
        encode_compressed(np.zeros((2, 2), np.uint16), "jpeg")
    with pytest.raises(ImageEncodingError, match="jpeg or png"):
        encode_compressed(np.zeros((2, 2), np.uint8), "webp")
    with pytest.raises(ImageEncodingError, match="quality"):
        encode_compressed(np.zeros((2, 2), np.uint8), "jpeg", quality=0)


def test_decoded_arrays_are_writable_copies_that_never_alias_the_message() -> None:
    array = random_array_for("mono8")
    fields = encode_image(array, "mono8")
    msg = rosbags_image(fields)
    decoded = decode_image(msg)
    decoded[:] = 0
    np.testing.assert_array_equal(decode_image(msg), array)
