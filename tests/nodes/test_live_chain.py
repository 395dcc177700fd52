"""The live chain answers every pair from the first, goes on when the stamps start over, says
what it drops, and gives a single camera its features.

The test process plays the camera driver (rendered frames with camera_info) and the front end
reading the answers, over DDS; the chain runs in its own process, as an integrator runs it.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_ros import reliable_qos
from test_stereo_nodes import CAUSTIC_ROS, FEATURE_NODE, image_message, info_message, read_like_vins_fusion, start, stop

pytestmark = [pytest.mark.live, pytest.mark.slow]

LEFT, RIGHT = "/stereo/left", "/stereo/right"
#: The first pass's stamps (a bag's clock), the second pass starts them over.
BASE_NS = 1_700_000_000_000_000_000
#: Nothing may be dropped as late on a loaded test machine: what these tests count is
#: pairs, not speed (``caustic-ros bench`` measures that).
PATIENT = ("-p", "max_latency_s:=30.0")


@pytest.fixture(scope="module")
def rendered_dive() -> Any:
    from caustic_ros.evaluation.stereo_sequences import stereo_sequence

    sequence = stereo_sequence("pebbles", seconds=1.0, seed=11, size=(320, 240))
    return sequence, list(sequence)


def stamp(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Camera:
    """One camera's publishers in the test process: image, camera_info and optionally a mask."""

    def __init__(self, peer: Any, namespace: str, model: Any, *, masks: bool = False) -> None:
        from sensor_msgs.msg import CameraInfo, Image

        self.namespace, self.model = namespace, model
        self.frame_id = namespace.strip("/").replace("/", "_") + "_optical"
        self.image = peer.node.create_publisher(Image, f"{namespace}/image_raw", reliable_qos())
        self.info = peer.node.create_publisher(CameraInfo, f"{namespace}/camera_info", reliable_qos())
        self.mask = peer.node.create_publisher(Image, f"{namespace}/caustic_mask", reliable_qos()) if masks else None

    def connected(self) -> bool:
        return all(p.get_subscription_count() >= 1 for p in (self.image, self.info, self.mask) if p is not None)

    def send(self, frame: Any, stamp_ns: int, *, image: bool = True, mask: bool = True) -> None:
        self.info.publish(info_message(self.model, stamp_ns, self.frame_id))
        if image:
            self.image.publish(image_message(frame.image, "bgr8", stamp_ns, self.frame_id))
        if mask and self.mask is not None:
            self.mask.publish(image_message(frame.mask, "mono8", stamp_ns, self.frame_id))


def latest_status(diagnostics: list[Any], prefix: str) -> tuple[int, str, dict[str, str]] | None:
    for array in reversed(diagnostics):
        for status in array.status:
            if status.name.startswith(prefix):
                return status.level[0], status.message, {kv.key: kv.value for kv in status.values}
    return None


def test_run_answers_every_pair_from_the_first_and_goes_on_when_the_stamps_start_over(
        peer: Any, domain_id: int, tmp_path: Path, rendered_dive: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud

    sequence, samples = rendered_dive
    log = tmp_path / "run.log"
    process = start([*CAUSTIC_ROS, "run", "--ros-args", "-p", "segmenter:=threshold", "-p", "threads:=1", *PATIENT],
                    domain_id, log)
    features: list[tuple[int, int]] = []  # (pass, stamp)
    odometry: list[tuple[int, int]] = []
    diagnostics: list[Any] = []
    current = [0]
    peer.node.create_subscription(PointCloud, "/stereo/features", lambda m: features.append((current[0], stamp(m))),
                                  reliable_qos(10))
    peer.node.create_subscription(Odometry, "/stereo/odometry", lambda m: odometry.append((current[0], stamp(m))),
                                  reliable_qos(10))
    peer.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, reliable_qos(10))
    cameras = [Camera(peer, LEFT, sequence.left_camera), Camera(peer, RIGHT, sequence.right_camera)]
    try:
        # The answers are advertised before the first frame: the reader has matched them by
        # the time the first pair is answered, so that it is not sent to nobody.
        assert peer.spin_until(lambda: all(c.connected() for c in cameras)
                               and peer.node.count_publishers("/stereo/odometry") >= 1
                               and peer.node.count_publishers("/stereo/features") >= 1
                               or process.poll() is not None, 40.0), log.read_text()
        peer.spin_for(0.3)
        passes = []
        for pass_index in range(2):  # the second pass: the same stamps again, as a bag played in a loop
            sent = []
            for sample in samples[:6]:
                stamp_ns = BASE_NS + int(round(sample.stamp_s * 1e9))
                for camera, frame in zip(cameras, (sample.left, sample.right)):
                    camera.send(frame, stamp_ns)
                sent.append(stamp_ns)
                peer.spin_for(0.2)  # 5 Hz
            passes.append(sent)

            def answered(kind: list[tuple[int, int]], index: int = pass_index, stamps: list[int] = sent) -> bool:
                return set(stamps) <= {s for p, s in kind if p == index}

            assert peer.spin_until(lambda: answered(features) and answered(odometry), 30.0), \
                (pass_index, features, odometry, log.read_text())
            current[0] += 1
        # The diagnostics say the jump, once, and the odometry's reset with it; every frame was answered.
        def values() -> dict[str, str]:
            found = latest_status(diagnostics, "caustic_feature_node")
            return found[2] if found else {}

        assert peer.spin_until(lambda: values().get("inputs_processed") == str(2 * 12), 10.0), values()
        assert values()["time_jumps"] == values()["odometry.time_jumps"] == "1", values()
        assert values()["inputs_received"] == str(2 * 12) and values()["inputs_dropped"] == "0", values()
    finally:
        returncode = stop(process)
    text = log.read_text()
    assert returncode == 0, text
    assert len(re.findall(r"\[WARN\].*caustic_feature_node.*time jumped back", text)) == 1, text
    assert re.search(r"\[WARN\].*caustic_feature_node.*odometry reset at a jump back in time", text), text
    assert "[ERROR]" not in text


def test_the_feature_node_counts_what_it_drops_by_the_reason_warns_and_goes_on(
        peer: Any, domain_id: int, tmp_path: Path, rendered_dive: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import PointCloud

    sequence, samples = rendered_dive
    log = tmp_path / "feature.log"
    process = start([*FEATURE_NODE, "--ros-args", "-p", "sync_queue_size:=2", *PATIENT], domain_id, log)
    features: list[int] = []
    diagnostics: list[Any] = []
    peer.node.create_subscription(PointCloud, "/stereo/features", lambda m: features.append(stamp(m)),
                                  reliable_qos(10))
    peer.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, reliable_qos(10))
    left = Camera(peer, LEFT, sequence.left_camera, masks=True)
    right = Camera(peer, RIGHT, sequence.right_camera, masks=True)
    try:
        assert peer.spin_until(lambda: left.connected() and right.connected() or process.poll() is not None, 40.0), \
            log.read_text()
        peer.spin_for(1.0)
        # Four left frames whose right frames never come: the partner queue keeps two.
        for sample in samples[:4]:
            left.send(sample.left, BASE_NS + int(round(sample.stamp_s * 1e9)))
            peer.spin_for(0.15)

        def values() -> dict[str, str]:
            found = latest_status(diagnostics, "caustic_feature_node")
            return found[2] if found else {}

        assert peer.spin_until(lambda: values().get("inputs_dropped_unpaired") == "2", 15.0), values()
        level, message, _ = latest_status(diagnostics, "caustic_feature_node")
        assert level == 1 and "dropped" in message  # WARN while it goes on
        # Then whole pairs: answered, while the left frames still waiting are pushed out as the
        # new ones queue behind them (all but the newest of them: the queue keeps two).
        sent = []
        for sample in samples[4:7]:
            stamp_ns = BASE_NS + int(round(sample.stamp_s * 1e9))
            left.send(sample.left, stamp_ns)
            right.send(sample.right, stamp_ns)
            sent.append(stamp_ns)
            peer.spin_for(0.2)
        assert peer.spin_until(lambda: set(sent) <= set(features), 20.0), (features, log.read_text())
        assert peer.spin_until(lambda: values().get("inputs_processed") == "6", 10.0), values()
        final = values()
        # Nothing in silence: every frame received is answered, dropped with its reason, or waiting.
        assert final["inputs_dropped"] == final["inputs_dropped_unpaired"] == "3", final
        assert (final["inputs_received"], final["frames_waiting_for_partner"]) == ("10", "1"), final
    finally:
        stop(process)
    assert re.search(r"\[WARN\].*caustic_feature_node.*dropped inputs \(unpaired \d", log.read_text())


def read_like_a_monocular_front_end(msg: Any) -> dict[int, tuple[float, float, float, float]]:
    """What VINS-Fusion's estimator reads of a single camera (camera 0 only): id -> (u, v, vx, vy),
    the normalised points on z = 1 and no triangulated point."""
    features = read_like_vins_fusion(msg)
    assert all(list(cameras) == [0] for cameras in features.values())
    channels = {channel.name: np.asarray(channel.values) for channel in msg.channels}
    assert not (channels["point_x"].any() or channels["point_y"].any() or channels["point_z"].any())
    return {feature_id: cameras[0][2:6] for feature_id, cameras in features.items()}


@pytest.mark.parametrize("how", ["run", "feature_node"])
def test_a_single_camera_under_a_namespace_gets_its_features(how: str, peer: Any, domain_id: int, tmp_path: Path,
                                                             rendered_dive: Any) -> None:
    from sensor_msgs.msg import PointCloud

    sequence, samples = rendered_dive
    log = tmp_path / f"{how}.log"
    ros_args = ["--ros-args", "-r", "__ns:=/ns", "-p", "cameras:=[front]", *PATIENT]
    if how == "run":
        command = [*CAUSTIC_ROS, "run", *ros_args, "-p", "segmenter:=threshold", "-p", "threads:=1"]
    else:
        command = [*FEATURE_NODE, *ros_args]
    process = start(command, domain_id, log)
    features: list[Any] = []
    peer.node.create_subscription(PointCloud, "/ns/front/features", features.append, reliable_qos(10))
    camera = Camera(peer, "/ns/front", sequence.left_camera, masks=how == "feature_node")
    try:
        assert peer.spin_until(lambda: camera.connected() or process.poll() is not None, 40.0), log.read_text()
        peer.spin_for(0.5)
        sent = []
        for sample in samples[:5]:
            stamp_ns = BASE_NS + int(round(sample.stamp_s * 1e9))
            camera.send(sample.left, stamp_ns)
            sent.append(stamp_ns)
            peer.spin_for(0.2)
        assert peer.spin_until(lambda: set(sent) <= {stamp(m) for m in features}, 30.0), (len(features),
                                                                                           log.read_text())
    finally:
        returncode = stop(process)
    assert returncode == 0, log.read_text()
    read = [read_like_a_monocular_front_end(msg) for msg in features]
    assert all(len(frame) >= 30 for frame in read), [len(frame) for frame in read]
    assert features[-1].header.frame_id == "ns_front_optical"
    # The ids persist from frame to frame, as a front end's tracks need (the moving caustics
    # end most tracks within a frame or two, so this is no share a still scene would give).
    carried = [len(a.keys() & b.keys()) for a, b in zip(read, read[1:])]
    assert min(carried) >= 5, (carried, [len(frame) for frame in read])
    assert "features on /ns/front -> /ns/front/features" in log.read_text()  # and no odometry


def test_the_feature_node_joins_masks_and_pairs_anew_when_the_stamps_start_over(
        peer: Any, domain_id: int, tmp_path: Path, rendered_dive: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import PointCloud

    sequence, samples = rendered_dive
    log = tmp_path / "feature.log"
    process = start([*FEATURE_NODE, "--ros-args", *PATIENT], domain_id, log)
    answers: list[tuple[int, int]] = []  # (pass, stamp)
    diagnostics: list[Any] = []
    current = [0]
    peer.node.create_subscription(PointCloud, "/stereo/features", lambda m: answers.append((current[0], stamp(m))),
                                  reliable_qos(10))
    peer.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, reliable_qos(10))
    left = Camera(peer, LEFT, sequence.left_camera, masks=True)
    right = Camera(peer, RIGHT, sequence.right_camera, masks=True)

    def values() -> dict[str, str]:
        found = latest_status(diagnostics, "caustic_feature_node")
        return found[2] if found else {}

    try:
        assert peer.spin_until(lambda: left.connected() and right.connected() or process.poll() is not None, 40.0), \
            log.read_text()
        peer.spin_for(1.0)
        # A simulator reset: the second pass has other frames under the first pass's stamps.
        for pass_index, chosen in enumerate((samples[:5], samples[5:10])):
            sent = []
            for index, sample in enumerate(chosen):
                stamp_ns = BASE_NS + int(round(samples[index].stamp_s * 1e9))
                # The last left image of the first pass never gets its mask: it waits under a
                # stamp the second pass brings again, and must not join that pass's mask.
                left.send(sample.left, stamp_ns, mask=not (pass_index == 0 and index == len(chosen) - 1))
                right.send(sample.right, stamp_ns)
                sent.append(stamp_ns)
                peer.spin_for(0.2)
            expected = set(sent[:-1]) if pass_index == 0 else set(sent)
            assert peer.spin_until(lambda: expected <= {s for p, s in answers if p == current[0]}, 20.0), \
                (pass_index, answers, log.read_text())
            current[0] += 1
        # The old image and its old right partner were counted when the first pass ended, not joined.
        assert peer.spin_until(lambda: values().get("inputs_processed") == str(2 * 9), 10.0), values()
        final = values()
        assert (final["inputs_dropped_no_mask"], final["inputs_dropped_unpaired"], final["time_jumps"]) == \
            ("1", "1", "1"), final
    finally:
        stop(process)
    assert len({s for p, s in answers if p == 1}) == 5
    text = log.read_text()
    assert len(re.findall(r"\[WARN\].*time jumped back", text)) == 1, text


def test_more_pairs_than_the_queue_holds_wait_for_a_late_first_camera_info_and_are_all_answered(
        peer: Any, domain_id: int, tmp_path: Path, rendered_dive: Any) -> None:
    from sensor_msgs.msg import PointCloud

    sequence, samples = rendered_dive
    log = tmp_path / "feature.log"
    process = start([*FEATURE_NODE, "--ros-args", "-p", "queue_size:=2", *PATIENT], domain_id, log)
    answers: list[int] = []
    peer.node.create_subscription(PointCloud, "/stereo/features", lambda m: answers.append(stamp(m)),
                                  reliable_qos(10))
    left = Camera(peer, LEFT, sequence.left_camera, masks=True)
    right = Camera(peer, RIGHT, sequence.right_camera, masks=True)
    try:
        assert peer.spin_until(lambda: left.connected() and right.connected() or process.poll() is not None, 40.0), \
            log.read_text()
        peer.spin_for(1.0)
        sent = []
        for index, sample in enumerate(samples[:7]):
            stamp_ns = BASE_NS + int(round(sample.stamp_s * 1e9))
            # The first camera_info comes with the sixth pair, as DDS may deliver a driver's
            # first camera_info a second late; three times as many pairs as the queue holds wait.
            for camera, frame in ((left, sample.left), (right, sample.right)):
                if index >= 5:
                    camera.info.publish(info_message(camera.model, stamp_ns, camera.frame_id))
                camera.image.publish(image_message(frame.image, "bgr8", stamp_ns, camera.frame_id))
                camera.mask.publish(image_message(frame.mask, "mono8", stamp_ns, camera.frame_id))
            sent.append(stamp_ns)
            peer.spin_for(0.15)
        assert peer.spin_until(lambda: set(sent) <= set(answers), 20.0), (answers, log.read_text())
        assert answers == sorted(answers)  # in order: the held pairs before the newer ones
    finally:
        stop(process)
    assert "dropped inputs" not in log.read_text()
