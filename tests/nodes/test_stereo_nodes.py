"""Features and odometry live: ``caustic-ros run`` chaining the stages, and the standalone nodes.

The test process plays a stereo camera driver (rendered frames with camera_info) and a SLAM
front end reading ``/stereo/features`` with VINS-Fusion's reading rules.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_ros import REPO_ROOT, reliable_qos, ros_env

from caustic_ros.io.camera_model import camera_info_fields
from caustic_ros.io.image_codec import encode_image

pytestmark = [pytest.mark.live, pytest.mark.slow]

LEFT, RIGHT = "/stereo/left", "/stereo/right"
CAUSTIC_ROS = [sys.executable, "-c", "import sys; from caustic_ros.cli import main; sys.exit(main())"]
FEATURE_NODE = [sys.executable, "-c", "import sys; from caustic_ros.nodes.stereo_node import feature_main; "
                "sys.exit(feature_main())"]
ODOMETRY_NODE = [sys.executable, "-c", "import sys; from caustic_ros.nodes.stereo_node import odometry_main; "
                 "sys.exit(odometry_main())"]


@pytest.fixture(scope="module")
def rendered_dive() -> Any:
    from caustic_ros.evaluation.stereo_sequences import stereo_sequence

    sequence = stereo_sequence("pebbles", seconds=1.4, seed=11, size=(320, 240))
    return sequence, list(sequence)


def image_message(array: np.ndarray, encoding: str, stamp_ns: int, frame_id: str) -> Any:
    from sensor_msgs.msg import Image

    fields = encode_image(array, encoding)
    msg = Image(height=fields.height, width=fields.width, encoding=fields.encoding,
                is_bigendian=fields.is_bigendian, step=fields.step, data=fields.data)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = frame_id
    return msg


def info_message(model: Any, stamp_ns: int, frame_id: str) -> Any:
    from sensor_msgs.msg import CameraInfo

    fields = camera_info_fields(model)
    msg = CameraInfo(height=fields.height, width=fields.width, distortion_model=fields.distortion_model,
                     d=list(fields.d), k=list(fields.k), r=list(fields.r), p=list(fields.p))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = frame_id
    return msg


class Driver:
    """Publishes a rig's images (and optionally masks) with camera_info from the test process."""

    def __init__(self, peer: Any, *, masks: bool = False) -> None:
        from sensor_msgs.msg import CameraInfo, Image

        self.peer = peer
        self.images = {camera: peer.node.create_publisher(Image, f"{camera}/image_raw", reliable_qos())
                       for camera in (LEFT, RIGHT)}
        self.infos = {camera: peer.node.create_publisher(CameraInfo, f"{camera}/camera_info", reliable_qos())
                      for camera in (LEFT, RIGHT)}
        self.masks = {camera: peer.node.create_publisher(Image, f"{camera}/caustic_mask", reliable_qos())
                      for camera in (LEFT, RIGHT)} if masks else {}

    def connected(self) -> bool:
        return all(p.get_subscription_count() >= 1 for p in [*self.images.values(), *self.infos.values(),
                                                             *self.masks.values()])

    def send(self, sequence: Any, sample: Any, *, right_image: np.ndarray | None = None,
             with_info: bool = True) -> int:
        stamp_ns = 1_700_000_000_000_000_000 + int(round(sample.stamp_s * 1e9))
        if with_info:
            self.send_info(sequence, sample)
        for camera, frame in ((LEFT, sample.left), (RIGHT, sample.right)):
            frame_id = camera.strip("/").replace("/", "_") + "_optical"
            image = right_image if camera == RIGHT and right_image is not None else frame.image
            self.images[camera].publish(image_message(image, "bgr8", stamp_ns, frame_id))
            if self.masks:
                self.masks[camera].publish(image_message(frame.mask, "mono8", stamp_ns, frame_id))
        return stamp_ns

    def send_info(self, sequence: Any, sample: Any) -> None:
        stamp_ns = 1_700_000_000_000_000_000 + int(round(sample.stamp_s * 1e9))
        for camera, model in ((LEFT, sequence.left_camera), (RIGHT, sequence.right_camera)):
            frame_id = camera.strip("/").replace("/", "_") + "_optical"
            self.infos[camera].publish(info_message(model, stamp_ns, frame_id))


def start(command: list[str], domain_id: int, log: Path) -> subprocess.Popen:
    env = ros_env(domain_id)
    return subprocess.Popen(command, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT, cwd=REPO_ROOT)


def stop(process: subprocess.Popen) -> int:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5)
    return process.returncode


def read_like_vins_fusion(msg: Any) -> dict[int, dict[int, tuple[float, ...]]]:
    """What VINS-Fusion's estimator reads from a feature message: channels by index, z == 1."""
    features: dict[int, dict[int, tuple[float, ...]]] = {}
    for i, point in enumerate(msg.points):
        feature_id = int(msg.channels[0].values[i])
        camera_id = int(msg.channels[1].values[i])
        assert point.z == 1.0
        values = [msg.channels[c].values[i] for c in range(2, 6)]
        if len(msg.channels) > 5:
            values += [msg.channels[c].values[i] for c in range(6, 9)]
        features.setdefault(feature_id, {})[camera_id] = (point.x, point.y, *values)
    return features


def dropped(diagnostics: list[Any]) -> dict[str, str]:
    """The last drop counters each node reported, for a failure's message."""
    counts: dict[str, str] = {}
    for array in diagnostics:
        for status in array.status:
            for kv in status.values:
                if "dropped" in kv.key or kv.key in ("pairs_failed", "last_error"):
                    counts[f"{status.name}: {kv.key}"] = kv.value
    return counts


def test_run_chains_masks_features_and_odometry_and_a_vins_reader_gets_both_cameras(
        peer: Any, domain_id: int, tmp_path: Path, rendered_dive: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry, Path as PathMsg
    from sensor_msgs.msg import PointCloud

    sequence, samples = rendered_dive
    # What is tested is the chaining; the rate is the bench's. A loaded CI machine must not drop
    # a pair as late, so the latency bound is generous here.
    process = start([*CAUSTIC_ROS, "run", "--ros-args", "-p", "segmenter:=threshold", "-p", "threads:=1",
                     "-p", "max_latency_s:=5.0"], domain_id, tmp_path / "run.log")
    features: list[Any] = []
    odometry: list[Any] = []
    paths: list[Any] = []
    diagnostics: list[Any] = []
    peer.node.create_subscription(PointCloud, "/stereo/features", features.append, reliable_qos(10))
    peer.node.create_subscription(Odometry, "/stereo/odometry", odometry.append, reliable_qos(10))
    peer.node.create_subscription(PathMsg, "/stereo/path", paths.append, reliable_qos(10))
    peer.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, reliable_qos(10))
    try:
        driver = Driver(peer)
        assert peer.spin_until(lambda: driver.connected() or process.poll() is not None, 40.0), \
            (tmp_path / "run.log").read_text()
        peer.spin_for(1.0)
        stamps = []
        for sample in samples:
            stamps.append(driver.send(sequence, sample))
            peer.spin_for(0.15)
        assert peer.spin_until(lambda: len(odometry) >= len(samples) - 2, 30.0), \
            (len(features), len(odometry), dropped(diagnostics), (tmp_path / "run.log").read_text())
    finally:
        returncode = stop(process)
    assert returncode == 0, (tmp_path / "run.log").read_text()
    message = features[-1]
    assert [c.name for c in message.channels] == ["feature_id", "camera_id", "u", "v", "velocity_x", "velocity_y",
                                                  "point_x", "point_y", "point_z"]
    assert message.header.frame_id == "stereo_left_optical"
    seen = read_like_vins_fusion(message)
    assert len(seen) >= 50 and any(1 in cameras for cameras in seen.values())
    stamp = odometry[-1].header.stamp.sec * 1_000_000_000 + odometry[-1].header.stamp.nanosec
    assert stamp in stamps and odometry[-1].header.frame_id == "odom"
    assert odometry[-1].child_frame_id == "stereo_left_optical"
    # the rig glides at 0.2 m/s: about 0.2 m in the 1.4 s, along a smooth path
    travelled = np.linalg.norm([odometry[-1].pose.pose.position.x, odometry[-1].pose.pose.position.y,
                                odometry[-1].pose.pose.position.z])
    assert 0.1 < travelled < 0.4, travelled
    assert paths and len(paths[-1].poses) >= 2
    assert any(s.name.startswith("caustic_feature_node") for a in diagnostics for s in a.status)


def test_the_feature_node_takes_masks_from_topics_and_refuses_a_pair_of_different_sizes(
        peer: Any, domain_id: int, tmp_path: Path, rendered_dive: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import PointCloud

    sequence, samples = rendered_dive
    process = start(FEATURE_NODE, domain_id,
                    tmp_path / "feature.log")
    features: list[Any] = []
    diagnostics: list[Any] = []
    peer.node.create_subscription(PointCloud, "/stereo/features", features.append, reliable_qos(10))
    peer.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, reliable_qos(10))
    try:
        driver = Driver(peer, masks=True)
        assert peer.spin_until(lambda: driver.connected() or process.poll() is not None, 40.0), \
            (tmp_path / "feature.log").read_text()
        peer.spin_for(1.0)
        sent = []
        for sample in samples[:4]:
            sent.append(driver.send(sequence, sample))
            peer.spin_for(0.15)

        def answered() -> set[int]:
            return {m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in features}

        # Every pair sent is answered before the broken one goes out, so a late answer to a good
        # pair cannot be taken for an answer to the broken one.
        assert peer.spin_until(lambda: set(sent) <= answered(), 20.0), \
            (len(features), (tmp_path / "feature.log").read_text())
        count = len(features)
        driver.send(sequence, samples[5], right_image=samples[5].right.image[:200])
        peer.spin_for(1.0)

        def last_error() -> str:
            for array in reversed(diagnostics):
                for status in array.status:
                    values = {kv.key: kv.value for kv in status.values}
                    if "pairs_failed" in values and int(values["pairs_failed"]) >= 1:
                        return values.get("last_error", "")
            return ""

        # By the diagnostics, not the log: the log is rate-limited, and on a loaded machine an
        # image can overtake its camera_info, an earlier failure that would take the log line.
        assert peer.spin_until(lambda: "differ in size" in last_error(), 10.0), last_error()
        assert len(features) == count  # nothing published for the broken pair
        carried_on = driver.send(sequence, samples[6])
        assert peer.spin_until(lambda: carried_on in answered(), 10.0)  # and the node carries on
        assert process.poll() is None
    finally:
        stop(process)
    log = (tmp_path / "feature.log").read_text()
    assert "[ERROR]" in log and "[caustic_feature_node]: features:" in log  # the failure was logged, one line


def test_frames_that_overtake_the_first_camera_info_wait_for_it(peer: Any, domain_id: int, tmp_path: Path,
                                                                rendered_dive: Any) -> None:
    from sensor_msgs.msg import PointCloud

    sequence, samples = rendered_dive
    process = start(FEATURE_NODE, domain_id, tmp_path / "feature.log")
    features: list[Any] = []
    peer.node.create_subscription(PointCloud, "/stereo/features", features.append, reliable_qos(10))
    try:
        driver = Driver(peer, masks=True)
        assert peer.spin_until(lambda: driver.connected() or process.poll() is not None, 40.0), \
            (tmp_path / "feature.log").read_text()
        peer.spin_for(1.0)
        stamp = driver.send(sequence, samples[0], with_info=False)
        peer.spin_for(0.5)
        assert not features  # no calibration yet: the pair waits
        # Then the driver goes on as drivers do, camera_info with every frame.
        driver.send_info(sequence, samples[0])
        for sample in samples[1:4]:
            peer.spin_for(0.2)
            driver.send(sequence, sample)
        assert peer.spin_until(lambda: len(features) >= 2, 15.0), (tmp_path / "feature.log").read_text()
        first = features[0].header.stamp
        assert first.sec * 1_000_000_000 + first.nanosec == stamp  # the waiting pair was not lost
    finally:
        stop(process)
    assert "[ERROR]" not in (tmp_path / "feature.log").read_text()


def test_the_odometry_node_turns_feature_messages_into_odometry(peer: Any, domain_id: int, tmp_path: Path,
                                                                rendered_dive: Any) -> None:
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import CameraInfo, PointCloud

    from caustic_ros.nodes.messages import RCLPY_TYPES
    from caustic_ros.pipeline.feature_stage import FeatureStage
    from caustic_ros.pipeline.output_messages import output_message
    from caustic_ros.pipeline.stage import Frame, StereoFrame

    sequence, samples = rendered_dive
    stage = FeatureStage("/stereo")
    messages = []
    for sample in samples:
        stamp_ns = 1_700_000_000_000_000_000 + int(round(sample.stamp_s * 1e9))
        left = Frame(LEFT, sample.left.image, stamp_ns, "stereo_left_optical", sequence.left_camera)
        right = Frame(RIGHT, sample.right.image, stamp_ns, "stereo_right_optical", sequence.right_camera)
        result = stage.process(StereoFrame(left, right), {})
        messages.append(output_message(result.outputs[0], RCLPY_TYPES))
    process = start(ODOMETRY_NODE, domain_id,
                    tmp_path / "odometry.log")
    odometry: list[Any] = []
    peer.node.create_subscription(Odometry, "/stereo/odometry", odometry.append, reliable_qos(10))
    publisher = peer.node.create_publisher(PointCloud, "/stereo/features", reliable_qos(10))
    infos = {camera: peer.node.create_publisher(CameraInfo, f"{camera}/camera_info", reliable_qos())
             for camera in (LEFT, RIGHT)}
    try:
        assert peer.spin_until(lambda: publisher.get_subscription_count() >= 1
                               and all(p.get_subscription_count() for p in infos.values())
                               or process.poll() is not None, 40.0), (tmp_path / "odometry.log").read_text()
        for camera, model in ((LEFT, sequence.left_camera), (RIGHT, sequence.right_camera)):
            infos[camera].publish(info_message(model, 0, camera.strip("/").replace("/", "_") + "_optical"))
        peer.spin_for(1.0)
        for message in messages:
            publisher.publish(message)
            peer.spin_for(0.1)
        assert peer.spin_until(lambda: len(odometry) == len(messages), 20.0), \
            (len(odometry), (tmp_path / "odometry.log").read_text())
    finally:
        stop(process)
    final = odometry[-1].pose.pose.position
    assert 0.1 < float(np.linalg.norm([final.x, final.y, final.z])) < 0.4
    assert os.path.exists(tmp_path / "odometry.log")


CORRECTOR_NODE = [sys.executable, "-c", "import sys; from caustic_ros.nodes.stereo_node import corrector_main; "
                  "sys.exit(corrector_main())"]


def test_the_corrector_node_publishes_corrected_keyframes_that_differ_only_where_it_says(
        peer: Any, domain_id: int, tmp_path: Path, rendered_dive: Any) -> None:
    from sensor_msgs.msg import Image

    from caustic_ros.io.image_codec import decode_image

    sequence, samples = rendered_dive
    log = tmp_path / "corrector.log"
    process = start([*CORRECTOR_NODE, "--ros-args", "-p", "keyframe_interval_s:=0.4"], domain_id, log)
    corrected: list[Any] = []
    replaced: list[Any] = []
    peer.node.create_subscription(Image, "/stereo/left/image_corrected", corrected.append, reliable_qos(10))
    peer.node.create_subscription(Image, "/stereo/left/correction_mask", replaced.append, reliable_qos(10))
    sent: dict[int, np.ndarray] = {}
    try:
        driver = Driver(peer, masks=True)
        assert peer.spin_until(lambda: driver.connected() or process.poll() is not None, 40.0), log.read_text()
        peer.spin_for(1.0)
        # 1.2 s: keyframes at 0, 0.4, 0.8 and 1.2 s, three with an earlier source; two must come
        # back, so that one keyframe the node is too busy to take does not decide the test.
        for sample in samples[:13]:
            sent[driver.send(sequence, sample)] = sample.left.image
            peer.spin_for(0.2)
        assert peer.spin_until(lambda: len(corrected) >= 2 and len(replaced) >= 2, 30.0), \
            (len(corrected), len(replaced), log.read_text())
        assert process.poll() is None
    finally:
        stop(process)
    for image_msg, mask_msg in zip(corrected, replaced):
        stamp = image_msg.header.stamp.sec * 1_000_000_000 + image_msg.header.stamp.nanosec
        assert mask_msg.header.stamp == image_msg.header.stamp and image_msg.header.frame_id == "stereo_left_optical"
        image, mask = decode_image(image_msg), decode_image(mask_msg)
        kept = mask == 0
        assert np.array_equal(image[kept], sent[stamp][kept]) and not kept.all()
