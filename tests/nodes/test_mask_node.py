"""caustic_mask_node live over real DDS: the node in its own process, this test as the peer."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from caustic_ros.io.image_codec import encode_compressed, encode_image
from live_ros import reliable_qos, ros_env

pytestmark = [pytest.mark.live, pytest.mark.slow]

NODE_START_TIMEOUT = 30.0


def image_msg(array: np.ndarray, encoding: str, index: int, frame_id: str = "cam_optical") -> Any:
    from sensor_msgs.msg import Image

    fields = encode_image(array, encoding)
    msg = Image(height=fields.height, width=fields.width, encoding=fields.encoding,
                is_bigendian=fields.is_bigendian, step=fields.step)
    msg.header.stamp.sec = 1000 + index
    msg.header.stamp.nanosec = 17 * index
    msg.header.frame_id = frame_id
    msg.data = fields.data
    return msg


def bright_left_half(height: int = 48, width: int = 64) -> np.ndarray:
    image = np.full((height, width, 3), 20, np.uint8)
    image[:, : width // 2] = 250
    return image


class Streams:
    """Publishers and subscriptions of one camera namespace, from the test's side."""

    def __init__(self, peer: Any, camera: str = "/cam", *, compressed: bool = False) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import CompressedImage, Image

        self.peer = peer
        self.masks: list[Any] = []
        self.probabilities: list[Any] = []
        self.diagnostics: list[Any] = []
        topic = f"{camera}/image_raw/compressed" if compressed else f"{camera}/image_raw"
        self.publisher = peer.node.create_publisher(CompressedImage if compressed else Image, topic, reliable_qos())
        peer.node.create_subscription(Image, f"{camera}/caustic_mask", self.masks.append, reliable_qos())
        peer.node.create_subscription(Image, f"{camera}/caustic_probability", self.probabilities.append,
                                      reliable_qos())
        peer.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, reliable_qos())
        self.camera = camera

    def wait_connected(self, node: Any) -> None:
        connected = self.peer.spin_until(
            lambda: self.publisher.get_subscription_count() >= 1 and len(self.diagnostics) >= 1 or not node.alive(),
            NODE_START_TIMEOUT)
        assert node.alive(), f"node exited:\n{node.log()}"
        assert connected, f"node never subscribed to {self.publisher.topic_name}:\n{node.log()}"

    def send_and_wait_for_mask(self, msg: Any, timeout: float = 15.0) -> Any:
        before = len(self.masks)
        self.publisher.publish(msg)
        assert self.peer.spin_until(lambda: len(self.masks) > before, timeout), "no mask came back"
        return self.masks[-1]

    def latest_values(self, timeout: float = 5.0) -> dict[str, str]:
        """Key/values of this camera's newest diagnostic status (after a fresh message)."""
        before = len(self.diagnostics)
        assert self.peer.spin_until(lambda: len(self.diagnostics) > before + 1, timeout), "no /diagnostics"
        for array in reversed(self.diagnostics):
            for status in array.status:
                if status.hardware_id == self.camera:
                    return {kv.key: kv.value for kv in status.values} | {
                        "_level": str(status.level[0]), "_message": status.message}
        raise AssertionError(f"no diagnostic status for {self.camera}")


def mask_array(msg: Any) -> np.ndarray:
    return np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)[:, : msg.width]


def test_every_image_gets_one_mask_with_its_header_and_size(peer: Any, start_node: Any) -> None:
    node = start_node(segmenter="threshold", cameras="['/cam']")
    streams = Streams(peer)
    streams.wait_connected(node)
    rng = np.random.default_rng(0)
    frames = [
        (bright_left_half(48, 64), "bgr8"),
        (bright_left_half(30, 40)[..., ::-1].copy(), "rgb8"),
        (rng.integers(0, 255, (25, 33), dtype=np.uint8), "mono8"),
        ((rng.integers(0, 65535, (20, 24), dtype=np.uint16)), "mono16"),
        (bright_left_half(32, 48), "bayer_rggb8"),
        (np.dstack([bright_left_half(16, 16), np.full((16, 16), 255, np.uint8)]), "bgra8"),
    ]
    for index, (array, encoding) in enumerate(frames):
        msg = image_msg(array, encoding, index)
        mask = streams.send_and_wait_for_mask(msg)
        assert (mask.header.stamp.sec, mask.header.stamp.nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
        assert mask.header.frame_id == "cam_optical"
        assert (mask.height, mask.width, mask.encoding) == (msg.height, msg.width, "mono8")
        assert set(np.unique(mask_array(mask))) <= {0, 255}
    streams.peer.spin_for(0.5)
    assert len(streams.masks) == len(frames)
    values = streams.latest_values()
    assert values["frames_received"] == str(len(frames))
    assert values["frames_processed"] == str(len(frames))
    assert values["frames_rejected"] == "0"


def test_malformed_images_are_rejected_and_the_node_keeps_answering(peer: Any, start_node: Any) -> None:
    node = start_node(segmenter="threshold", cameras="['/cam']")
    streams = Streams(peer)
    streams.wait_connected(node)
    good = image_msg(bright_left_half(), "bgr8", 0)
    bad_encoding = image_msg(bright_left_half(), "bgr8", 1)
    bad_encoding.encoding = "yuv422_yuy2"
    short_data = image_msg(bright_left_half(), "bgr8", 2)
    short_data.data = bytes(short_data.data)[:-100]
    step_too_small = image_msg(bright_left_half(), "bgr8", 3)
    step_too_small.step = 10
    zero_size = image_msg(bright_left_half(), "bgr8", 4)
    zero_size.width = 0
    for msg in (bad_encoding, short_data, step_too_small, zero_size):
        streams.publisher.publish(msg)
        streams.peer.spin_for(0.1)
    mask = streams.send_and_wait_for_mask(good)
    assert mask.header.stamp.sec == good.header.stamp.sec
    assert mask_array(mask)[:, :10].min() == 255 and mask_array(mask)[:, -10:].max() == 0
    values = streams.latest_values()
    assert values["frames_rejected"] == "4", values
    assert values["frames_processed"] == "1"
    assert values["_level"] == "1"  # WARN
    assert values["last_error"] == "image has zero size (0x48)"  # the newest rejection
    assert node.alive()
    assert "rejected frame" in node.log()


def test_garbage_and_truncated_jpegs_are_rejected_on_compressed_input(peer: Any, start_node: Any) -> None:
    from sensor_msgs.msg import CompressedImage

    node = start_node(segmenter="threshold", cameras="['/cam']", input_transport="compressed")
    streams = Streams(peer, compressed=True)
    streams.wait_connected(node)
    fmt, payload = encode_compressed(bright_left_half(), "jpeg", encoding="bgr8")

    def compressed(data: bytes, index: int) -> CompressedImage:
        msg = CompressedImage(format=fmt)
        msg.header.stamp.sec = 2000 + index
        msg.header.frame_id = "cam_optical"
        msg.data = data
        return msg

    streams.publisher.publish(compressed(b"\xff\xd8\xff\xe0 definitely not a jpeg", 0))
    streams.peer.spin_for(0.1)
    streams.publisher.publish(compressed(payload[: len(payload) // 2], 1))
    streams.peer.spin_for(0.1)
    mask = streams.send_and_wait_for_mask(compressed(payload, 2))
    assert (mask.header.stamp.sec, mask.height, mask.width) == (2002, 48, 64)
    values = streams.latest_values()
    assert values["frames_rejected"] == "2", values
    assert node.alive()


def test_an_onnx_model_drives_mask_probability_and_polarity(peer: Any, start_node: Any, brightness_model: Any) -> None:
    model = brightness_model()
    node = start_node(segmenter="onnx", model_path=str(model), cameras="['/cam']", publish_probability="true",
                      mask_polarity="clean_white")
    streams = Streams(peer)
    streams.wait_connected(node)
    msg = image_msg(bright_left_half(), "bgr8", 0)
    mask = mask_array(streams.send_and_wait_for_mask(msg))
    assert streams.peer.spin_until(lambda: len(streams.probabilities) == 1, 5.0)
    probability = mask_array(streams.probabilities[0])
    # Bright left half is caustic: clean_white polarity makes it 0 in the mask.
    assert mask[:, :30].max() == 0 and mask[:, 34:].min() == 255
    assert probability[:, :30].min() > 240 and probability[:, 34:].max() < 15
    assert streams.probabilities[0].header.stamp.sec == msg.header.stamp.sec
    assert streams.latest_values()["segmenter"] == "onnx:tiny.onnx"


def test_a_light_field_model_publishes_the_gain_and_the_flattened_frame(peer: Any, start_node: Any,
                                                                         brightness_model: Any) -> None:
    from sensor_msgs.msg import Image

    from caustic_ros.io.image_codec import decode_image

    model = brightness_model("gain.onnx", output="log_gain", gain=2.0)
    node = start_node(model_path=str(model), cameras="['/cam']", publish_gain="true", publish_flattened="true",
                      inference_long_side="0")
    gains: list[Any] = []
    flats: list[Any] = []
    peer.node.create_subscription(Image, "/cam/caustic_gain", gains.append, reliable_qos())
    peer.node.create_subscription(Image, "/cam/image_flattened", flats.append, reliable_qos())
    streams = Streams(peer)
    streams.wait_connected(node)
    msg = image_msg(bright_left_half(), "rgb8", 3)
    mask = mask_array(streams.send_and_wait_for_mask(msg))
    assert peer.spin_until(lambda: gains and flats, 10.0), node.log()
    gain = decode_image(gains[0])
    assert gains[0].encoding == "32FC1" and gain.shape == (48, 64)
    assert gains[0].header.stamp == msg.header.stamp and flats[0].header.frame_id == msg.header.frame_id
    # log G = 2 (mean - 0.5): 250 grey -> G = 2.6 (caustic), 20 grey -> 0.42 (a dark cell)
    assert np.allclose(gain[:, :30], np.exp(2.0 * (250 / 255 - 0.5)), rtol=0.01)
    assert np.allclose(gain[:, 34:], np.exp(2.0 * (20 / 255 - 0.5)), rtol=0.01)
    assert mask[:, :30].min() == 255 and mask[:, 34:].max() == 0
    assert flats[0].encoding == "rgb8"
    flat = decode_image(flats[0])
    assert flat[:, :30].max() < 250 and flat[:, 34:].min() > 20  # the lit half darker, the dark half lighter


def test_runtime_parameter_changes_are_validated(peer: Any, start_node: Any) -> None:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    node = start_node(segmenter="threshold", cameras="['/cam']")
    streams = Streams(peer)
    streams.wait_connected(node)
    client = peer.node.create_client(SetParameters, "/caustic_mask_node/set_parameters")
    assert client.wait_for_service(timeout_sec=10.0)

    def set_parameter(name: str, value: ParameterValue) -> Any:
        future = client.call_async(SetParameters.Request(parameters=[Parameter(name=name, value=value)]))
        assert peer.spin_until(future.done, 10.0)
        return future.result().results[0]

    refused = set_parameter("segmenter", ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="magic"))
    assert not refused.successful and "segmenter" in refused.reason
    out_of_range = set_parameter("margin_px", ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=99))
    assert not out_of_range.successful
    read_only = set_parameter("qos_depth", ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=3))
    assert not read_only.successful
    accepted = set_parameter("margin_px", ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=4))
    assert accepted.successful
    # The dilated mask reaches 4 px further into the dark half than the undilated one would.
    mask = mask_array(streams.send_and_wait_for_mask(image_msg(bright_left_half(), "bgr8", 0)))
    assert mask[24, 33] == 255 and mask[24, 40] == 0


def test_a_missing_model_stops_the_node_with_one_clear_error(domain_id: int, tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "caustic_ros.nodes.mask_node", "--ros-args", "-p",
         f"model_path:={tmp_path / 'absent.onnx'}"],
        env=ros_env(domain_id), capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert "segmentation model not found" in result.stdout + result.stderr


def test_the_shipped_model_masks_a_rendered_caustic_frame_with_default_parameters(peer: Any, start_node: Any) -> None:
    from caustic_ros.synth.camera import PinholeCamera
    from caustic_ros.synth.render import render_frame
    from caustic_ros.synth.scene import sample_scene_config

    config = sample_scene_config("boulders", np.random.default_rng(7))
    frame = render_frame(config, time_s=2.0, camera=PinholeCamera.from_fov(320, 240), seed=7)
    node = start_node(cameras="['/cam']")  # segmenter onnx, the model inside the package
    streams = Streams(peer)
    streams.wait_connected(node)
    mask = mask_array(streams.send_and_wait_for_mask(image_msg(frame.image, "bgr8", 0)))
    truth = frame.mask > 0
    predicted = mask > 0
    overlap = np.count_nonzero(predicted & truth)
    f1 = 2 * overlap / (np.count_nonzero(predicted) + np.count_nonzero(truth))
    assert f1 > 0.6, f1
    values = streams.latest_values()
    assert values["segmenter"] == "onnx:caustic_seg.onnx"
    assert values["temporal_reference_frames"] == "0"


def test_a_video_model_builds_each_cameras_history_from_the_header_stamps(peer: Any, start_node: Any,
                                                                          video_model: Any) -> None:
    from caustic_ros.evaluation.mask_evaluation import render_eval_sequence

    node = start_node(cameras="['/cam']", model_path=str(video_model))
    streams = Streams(peer)
    streams.wait_connected(node)
    recalls = []
    for time_s, frame in render_eval_sequence("boulders", 1, 14, 320, 240, seed=7):
        msg = image_msg(frame.image, "bgr8", 0)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + int(time_s), int(round(time_s % 1 * 1e9))
        predicted = mask_array(streams.send_and_wait_for_mask(msg)) > 0
        truth = frame.mask > 0
        recalls.append(np.count_nonzero(predicted & truth) / np.count_nonzero(truth))
    values = streams.latest_values()
    assert values["segmenter"] == "onnx:excess_light.onnx"
    assert values["temporal_reference_frames"] == "4", values
    assert values["temporal_resets"] == "0", values
    assert np.mean(recalls[-4:]) > 0.8, recalls  # the excess-light model needs the history to see caustics
