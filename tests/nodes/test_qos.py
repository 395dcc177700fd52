"""Camera-rate image streams lose nothing with the node's default QoS and Fast DDS profile."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from live_ros import ros_env

from caustic_ros.nodes.dds_profile import apply_fastdds_profile

pytestmark = [pytest.mark.live, pytest.mark.slow]

STREAM_TOOL = Path(__file__).with_name("image_stream.py")


def stream_env(domain_id: int) -> dict[str, str]:
    env = ros_env(domain_id)
    apply_fastdds_profile(env)
    return env


def run_stream(domain_id: int, *, count: int, rate: float, width: int, height: int) -> tuple[dict[str, Any], dict[str, Any]]:
    env = stream_env(domain_id)
    receiver = subprocess.Popen([sys.executable, str(STREAM_TOOL), "receive", "--count", str(count),
                                 "--timeout", "60", "--idle-timeout", "5"],
                                env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert json.loads(receiver.stdout.readline())["ready"]
        sender = subprocess.run([sys.executable, str(STREAM_TOOL), "send", "--count", str(count), "--rate", str(rate),
                                 "--width", str(width), "--height", str(height), "--linger", "2"],
                                env=env, capture_output=True, text=True, timeout=120)
        received = json.loads(receiver.communicate(timeout=90)[0].strip().splitlines()[-1])
    finally:
        if receiver.poll() is None:
            receiver.kill()
            receiver.wait(5)
    sent = json.loads(sender.stdout.strip().splitlines()[-1])
    return sent, received


@pytest.mark.parametrize(("width", "height", "rate"), [(640, 480, 30.0), (1280, 960, 30.0)])
def test_a_reliable_stream_at_camera_rate_loses_no_frame(domain_id: int, width: int, height: int, rate: float) -> None:
    sent, received = run_stream(domain_id, count=60, rate=rate, width=width, height=height)
    assert sent["matched"] == 1
    # The sender is Python on a shared 2-core machine: on a loaded one it falls short of the
    # nominal rate, which makes the check weaker but not wrong; losing frames is what fails it.
    assert sent["achieved_hz"] > 0.6 * rate
    assert received["missing"] == [] and received["received"] == 60, received
    assert received["sizes_ok"]


def test_the_node_receives_every_frame_sent_at_camera_rate(peer: Any, start_node: Any, domain_id: int) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from live_ros import reliable_qos
    from sensor_msgs.msg import Image

    node = start_node(segmenter="threshold", cameras="['/stream']", inference_scale="0.5")
    diagnostics: list[Any] = []
    masks: list[Any] = []
    peer.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, reliable_qos())
    peer.node.create_subscription(Image, "/stream/caustic_mask", masks.append, reliable_qos())
    assert peer.spin_until(lambda: bool(diagnostics) or not node.alive(), 30.0), node.log()
    count = 45
    sender = subprocess.Popen([sys.executable, str(STREAM_TOOL), "send", "--count", str(count), "--rate", "15",
                               "--width", "640", "--height", "480", "--linger", "2"],
                              env=stream_env(domain_id), stdout=subprocess.PIPE, text=True)
    try:
        peer.spin_until(lambda: sender.poll() is not None, 60.0)
    finally:
        if sender.poll() is None:
            sender.kill()
    sent = json.loads(sender.stdout.read().strip().splitlines()[-1])
    assert sent["matched"] >= 1

    def counters() -> dict[str, int]:
        status = next(s for s in diagnostics[-1].status if s.hardware_id == "/stream")
        return {kv.key: int(kv.value) for kv in status.values if kv.key.startswith("frames_")}

    # Every frame reached the node; each was either segmented or replaced by a newer one.
    assert peer.spin_until(lambda: counters()["frames_received"] == count
                           and counters()["frames_processed"] + counters()["frames_dropped"] == count, 10.0), \
        counters()
    assert len(masks) == counters()["frames_processed"]
    assert counters()["frames_rejected"] == 0
    assert node.alive()
