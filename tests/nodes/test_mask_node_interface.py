"""caustic_mask_node as a vehicle stack meets it: driver QoS, namespaces, params files, start-up errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from live_ros import reliable_qos, ros_env
from test_mask_node import Streams, bright_left_half, image_msg, mask_array

pytestmark = [pytest.mark.live, pytest.mark.slow]


def best_effort_qos(depth: int = 10) -> Any:
    from rclpy.qos import qos_profile_sensor_data

    return qos_profile_sensor_data


def camera_status(diagnostics: list[Any], camera: str) -> dict[str, str] | None:
    for array in reversed(diagnostics):
        for status in array.status:
            if status.hardware_id == camera:
                return {kv.key: kv.value for kv in status.values} | {"_level": str(status.level[0])}
    return None


def publish_until_masked(peer: Any, publisher: Any, masks: list[Any], msg: Any, timeout: float = 20.0) -> Any:
    """Best-effort samples sent before the match are lost by design: send again until one comes back."""
    before = len(masks)
    deadline_rounds = int(timeout / 0.5)
    for _ in range(deadline_rounds):
        publisher.publish(msg)
        if peer.spin_until(lambda: len(masks) > before, 0.5):
            return masks[-1]
    raise AssertionError("no mask came back")


def test_best_effort_and_reliable_publishers_both_get_masks(peer: Any, start_node: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Image

    node = start_node(segmenter="threshold", cameras="['/driver_be', '/driver_rel']")
    diagnostics: list[Any] = []
    peer.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, reliable_qos())
    publishers = {"/driver_be": peer.node.create_publisher(Image, "/driver_be/image_raw", best_effort_qos()),
                  "/driver_rel": peer.node.create_publisher(Image, "/driver_rel/image_raw", reliable_qos())}
    masks: dict[str, list[Any]] = {camera: [] for camera in publishers}
    for camera in publishers:
        peer.node.create_subscription(Image, f"{camera}/caustic_mask", masks[camera].append, reliable_qos())

    def qos_of(camera: str) -> str:
        status = camera_status(diagnostics, camera)
        return status["qos"] if status else ""

    assert peer.spin_until(lambda: qos_of("/driver_be").startswith("best_effort")
                           and qos_of("/driver_rel").startswith("reliable") or not node.alive(), 30.0), \
        (qos_of("/driver_be"), qos_of("/driver_rel"), node.log())
    for index, (camera, publisher) in enumerate(publishers.items()):
        msg = image_msg(bright_left_half(), "bgr8", index)
        mask = publish_until_masked(peer, publisher, masks[camera], msg)
        assert (mask.header.stamp.sec, mask.width) == (msg.header.stamp.sec, 64)
        assert mask_array(mask)[:, :10].min() == 255
    status = camera_status(diagnostics, "/driver_be")
    assert status is not None and status["qos"] == "best_effort depth 10 (auto: 1 publisher, best_effort)"
    assert status["incompatible_publishers"] == "0"
    assert "/driver_be/image_raw subscribed best_effort" in node.log()


def test_a_forced_reliable_subscription_reports_the_best_effort_publisher_it_cannot_hear(
        peer: Any, start_node: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Image

    node = start_node(segmenter="threshold", cameras="['/driver']", qos_reliability="reliable")
    diagnostics: list[Any] = []
    peer.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, reliable_qos())
    peer.node.create_publisher(Image, "/driver/image_raw", best_effort_qos())

    def incompatible() -> str:
        status = camera_status(diagnostics, "/driver")
        return status["incompatible_publishers"] if status else ""

    assert peer.spin_until(lambda: incompatible() == "1" or not node.alive(), 30.0), node.log()
    status = camera_status(diagnostics, "/driver")
    assert status["_level"] == "1" and status["qos"].startswith("reliable")
    assert "offer best_effort, which the reliable subscription set by qos_reliability cannot receive" in node.log()


def test_under_a_namespace_a_relative_camera_resolves_and_a_wildcard_params_file_applies(
        peer: Any, start_node: Any, tmp_path: Path) -> None:
    from sensor_msgs.msg import CompressedImage

    params = tmp_path / "params.yaml"
    params.write_text("/**:\n  ros__parameters:\n    cameras: [front]\n    segmenter: threshold\n"
                      "    publish_compressed_mask: true\n    margin_px: 1\n")
    node = start_node(ros_args=("-r", "__ns:=/rov", "--params-file", str(params)))
    streams = Streams(peer, "/rov/front")
    compressed: list[Any] = []
    peer.node.create_subscription(CompressedImage, "/rov/front/caustic_mask/compressed", compressed.append,
                                  reliable_qos())
    streams.wait_connected(node)
    mask = streams.send_and_wait_for_mask(image_msg(bright_left_half(), "bgr8", 3))
    assert peer.spin_until(lambda: bool(compressed), 5.0)
    png = compressed[0]
    assert png.format == "mono8; png compressed " and png.header.stamp.sec == mask.header.stamp.sec
    decoded = cv2.imdecode(np.frombuffer(bytes(png.data), np.uint8), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(decoded, mask_array(mask))
    assert mask_array(mask)[24, 32] == 255 and mask_array(mask)[24, 34] == 0  # margin_px 1 from the file
    values = streams.latest_values()
    assert values["image_topic"] == "/rov/front/image_raw" and values["segmenter"] == "threshold"
    # Optional outputs that are off are not advertised at all.
    assert peer.node.get_publishers_info_by_topic("/rov/front/caustic_probability") == []
    assert len(peer.node.get_publishers_info_by_topic("/rov/front/caustic_mask")) == 1


def test_a_burst_of_frames_is_masked_whole(peer: Any, start_node: Any) -> None:
    node = start_node(segmenter="threshold", cameras="['/cam']")
    streams = Streams(peer)
    streams.wait_connected(node)
    for index in range(5):  # back to back, as repairs of a reliable stream arrive
        streams.publisher.publish(image_msg(bright_left_half(), "bgr8", index))
    assert peer.spin_until(lambda: len(streams.masks) == 5, 15.0), len(streams.masks)
    assert [m.header.stamp.sec for m in streams.masks] == [1000 + index for index in range(5)]
    values = streams.latest_values()
    assert (values["frames_dropped"], values["frames_processed"]) == ("0", "5")


def test_frames_waiting_past_the_latency_bound_are_dropped_and_counted(peer: Any, start_node: Any) -> None:
    # The network on 128 px sliding windows of a full 640x480 frame: each mask takes far
    # longer than the bound, so frames queued behind the first one expire.
    node = start_node(cameras="['/cam']", max_latency_s="0.05", sliding_window="true", inference_long_side="0")
    streams = Streams(peer)
    streams.wait_connected(node)
    frame = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    for index in range(6):
        streams.publisher.publish(image_msg(frame, "bgr8", index))
    assert peer.spin_until(lambda: bool(streams.masks), 20.0)
    peer.spin_for(3.0)
    values = streams.latest_values(timeout=10.0)
    received, processed = int(values["frames_received"]), int(values["frames_processed"])
    assert received >= 5 and processed + int(values["frames_dropped"]) == received, values
    assert int(values["frames_dropped_late"]) >= 1 and values["frames_dropped"] == values["frames_dropped_late"]
    assert len(streams.masks) == processed
    assert node.alive()


def run_node(domain_id: int, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "caustic_ros.nodes.mask_node", *args], env=ros_env(domain_id),
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(
    ("ros_args", "expected"),
    [
        (["-p", "threshold:=banana"], "threshold must be a number in [0.01, 0.99], got 'banana'"),
        (["-p", "margin_px:=2.5"], "margin_px must be an integer in [0, 64], got 2.5"),
        (["-p", "cameras:=[a//b]"], "cameras must be camera namespaces"),
        (["-p", "qos_reliability:=sometimes"], "qos_reliability must be one of auto, reliable, best_effort"),
    ],
)
def test_a_bad_start_up_parameter_is_one_line_and_exit_status_1(domain_id: int, ros_args: list[str],
                                                                 expected: str) -> None:
    result = run_node(domain_id, "--ros-args", *ros_args)
    assert result.returncode == 1, result.stderr
    lines = [line for line in (result.stdout + result.stderr).splitlines() if line.strip()]
    assert len(lines) == 1 and expected in lines[0], lines
    assert lines[0].startswith("caustic_mask_node: error: ")


def test_a_wrong_type_in_a_params_file_is_one_line_and_exit_status_1(domain_id: int, tmp_path: Path) -> None:
    params = tmp_path / "params.yaml"
    params.write_text("/**:\n  ros__parameters:\n    threshold: high\n")
    result = run_node(domain_id, "--ros-args", "--params-file", str(params))
    assert result.returncode == 1
    lines = [line for line in (result.stdout + result.stderr).splitlines() if line.strip()]
    assert lines == ["caustic_mask_node: error: parameter threshold must be a number in [0.01, 0.99], got 'high'"]


def test_an_integer_for_a_floating_point_parameter_is_taken_as_that_number(peer: Any, start_node: Any) -> None:
    node = start_node(segmenter="threshold", cameras="['/cam']", inference_scale="1", treshold="0.3")
    streams = Streams(peer)
    streams.wait_connected(node)
    assert streams.send_and_wait_for_mask(image_msg(bright_left_half(), "bgr8", 0)).width == 64
    # An unknown name is ignored, as ROS does, but not silently.
    assert "unknown parameter treshold (did you mean threshold?): ignored" in node.log()


def test_help_prints_usage_and_the_parameters_without_starting_the_node(domain_id: int) -> None:
    result = run_node(domain_id, "--help")
    assert result.returncode == 0
    assert result.stdout.startswith("usage: caustic_mask_node")
    assert "threshold = 0.5" in result.stdout and "qos_reliability = 'auto'" in result.stdout


def test_the_subscription_follows_publishers_as_they_come_and_go(peer: Any, start_node: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Image

    node = start_node(segmenter="threshold", cameras="['/cam']")
    diagnostics: list[Any] = []
    masks: list[Any] = []
    peer.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, reliable_qos())
    peer.node.create_subscription(Image, "/cam/caustic_mask", masks.append, reliable_qos())

    def qos() -> str:
        status = camera_status(diagnostics, "/cam")
        return status["qos"] if status else ""

    reliable = peer.node.create_publisher(Image, "/cam/image_raw", reliable_qos())
    assert peer.spin_until(lambda: qos() == "reliable depth 10 (auto: 1 publisher, reliable)", 30.0), (qos(), node.log())
    sensor = peer.node.create_publisher(Image, "/cam/image_raw", best_effort_qos())
    assert peer.spin_until(lambda: qos().startswith("best_effort depth 10 (auto: 2 publishers"), 15.0), qos()
    publish_until_masked(peer, sensor, masks, image_msg(bright_left_half(), "bgr8", 1))
    publish_until_masked(peer, reliable, masks, image_msg(bright_left_half(), "bgr8", 2))
    peer.node.destroy_publisher(sensor)
    assert peer.spin_until(lambda: qos() == "reliable depth 10 (auto: 1 publisher, reliable)", 15.0), qos()
    assert "offer both reliable and best_effort; subscribed best effort" in node.log()


def test_a_remapped_image_topic_is_subscribed_and_its_qos_followed(peer: Any, start_node: Any) -> None:
    from sensor_msgs.msg import Image

    node = start_node(ros_args=("-r", "/stereo/left/image_raw:=/cam/image_rect"), segmenter="threshold",
                      cameras="['/stereo/left']")
    masks: list[Any] = []
    peer.node.create_subscription(Image, "/stereo/left/caustic_mask", masks.append, reliable_qos())
    publisher = peer.node.create_publisher(Image, "/cam/image_rect", best_effort_qos())
    mask = publish_until_masked(peer, publisher, masks, image_msg(bright_left_half(), "bgr8", 0))
    assert mask.header.stamp.sec == 1000
    assert "/cam/image_rect subscribed best_effort" in node.log()


def test_the_standard_qos_overrides_parameter_forces_one_topics_reliability(peer: Any, start_node: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    node = start_node(segmenter="threshold", cameras="['/cam', '/other']",
                      **{"qos_overrides./cam/image_raw.subscription.reliability": "best_effort",
                         "qos_overrides./cam/image_raw.subscription.depth": "3"})
    diagnostics: list[Any] = []
    peer.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, reliable_qos())
    assert peer.spin_until(lambda: camera_status(diagnostics, "/cam") is not None or not node.alive(), 30.0), \
        node.log()
    assert camera_status(diagnostics, "/cam")["qos"] == "best_effort depth 3 (best_effort: no publisher yet)"
    assert camera_status(diagnostics, "/other")["qos"] == "not subscribed yet (auto: no publisher yet)"
