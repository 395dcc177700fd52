"""Synthetic dive bags: rosbag2/MCAP that rosbags reads back."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from caustic_ros.errors import BagError
from caustic_ros.synth.dive_bag import FIRST_STAMP_NS, write_dive_bag


def _messages(path: Path) -> list[tuple[str, int, object]]:
    with AnyReader([path]) as reader:
        return [(connection.topic, timestamp, reader.deserialize(raw, connection.msgtype))
                for connection, timestamp, raw in reader.messages()]


@pytest.mark.slow
def test_a_compressed_stereo_dive_has_every_topic_stamped_at_the_frame_rate(tmp_path: Path) -> None:
    summary = write_dive_bag(tmp_path / "dive", seed=2, frames=3, rate_hz=5.0, size=(96, 72), compressed=True,
                             family="sand_ripples")
    messages = _messages(tmp_path / "dive")
    topics = {topic for topic, _, _ in messages}
    assert topics == {"/stereo/left/image_raw/compressed", "/stereo/right/image_raw/compressed",
                      "/stereo/left/camera_info", "/stereo/right/camera_info", "/ground_truth/odometry"}
    assert all(count == 3 for count in summary.topics.values())
    for topic, timestamp, message in messages:
        stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
        assert stamp == timestamp, topic
        assert (stamp - FIRST_STAMP_NS) % 200_000_000 == 0
    left = [m for t, _, m in messages if t == "/stereo/left/image_raw/compressed"]
    assert left[0].format == "jpeg" and left[0].header.frame_id == "stereo_left_optical"
    assert cv2.imdecode(left[0].data, cv2.IMREAD_COLOR).shape == (72, 96, 3)
    right_info = next(m for t, _, m in messages if t == "/stereo/right/camera_info")
    assert right_info.p[3] == pytest.approx(-right_info.k[0] * 0.12)
    odometry = [m for t, _, m in messages if t == "/ground_truth/odometry"]
    travelled = np.hypot(odometry[-1].pose.pose.position.x - odometry[0].pose.pose.position.x,
                         odometry[-1].pose.pose.position.y - odometry[0].pose.pose.position.y)
    assert travelled == pytest.approx(0.2 * 2 / 5.0, rel=0.2)
    assert summary.bytes_on_disk > 0


@pytest.mark.slow
def test_a_raw_mono_dive_has_bgr8_images_and_ground_truth_masks(tmp_path: Path) -> None:
    write_dive_bag(tmp_path / "raw", frames=2, size=(64, 48), compressed=False, stereo=False, family="pebbles",
                   ground_truth_masks=True)
    messages = _messages(tmp_path / "raw")
    images = [m for t, _, m in messages if t == "/stereo/left/image_raw"]
    masks = [m for t, _, m in messages if t == "/ground_truth/stereo/left/caustic_mask"]
    assert len(images) == len(masks) == 2
    assert images[0].encoding == "bgr8" and images[0].step == 64 * 3 and len(images[0].data) == 64 * 48 * 3
    assert masks[0].encoding == "mono8" and set(np.unique(masks[0].data)) <= {0, 255}
    assert not any(t.startswith("/stereo/right") for t, _, _ in messages)


def test_an_existing_bag_is_not_overwritten(tmp_path: Path) -> None:
    target = tmp_path / "dive"
    target.mkdir()
    (target / "keep.txt").write_text("x")
    with pytest.raises(BagError, match="exists"):
        write_dive_bag(target, frames=1, size=(32, 24))
    assert (target / "keep.txt").read_text() == "x"


def _odometry_track(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stamps (s from the first), positions (N, 3) and optical axes (N, 3) of the ground-truth odometry."""
    odometry = [(stamp, m) for t, stamp, m in _messages(path) if t == "/ground_truth/odometry"]
    stamps = np.array([(stamp - FIRST_STAMP_NS) * 1e-9 for stamp, _ in odometry])
    positions = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z]
                          for _, m in odometry])
    axes = []
    for _, m in odometry:
        q = m.pose.pose.orientation
        # Third column of the rotation of (x, y, z, w): the optical axis in the world.
        axes.append([2 * (q.x * q.z + q.w * q.y), 2 * (q.y * q.z - q.w * q.x), 1 - 2 * (q.x**2 + q.y**2)])
    return stamps, positions, np.array(axes)


@pytest.mark.slow
def test_a_lawnmower_dive_records_ground_truth_that_follows_the_path(tmp_path: Path) -> None:
    from caustic_ros.synth.paths import plan_dive

    summary = write_dive_bag(tmp_path / "survey", seed=4, frames=41, rate_hz=10.0, size=(64, 48),
                             family="seagrass", flight="lawnmower", altitudes_m=(0.6, 1.2), speed_mps=0.3)
    assert summary.flight == "lawnmower" and summary.altitudes_m == pytest.approx((0.6, 1.2))
    stamps, positions, axes = _odometry_track(tmp_path / "survey")
    np.testing.assert_allclose(stamps, np.arange(41) / 10.0, atol=1e-9)
    dive = plan_dive("seagrass", "lawnmower", seed=4, seconds=4.0, speed_mps=0.3, altitudes_m=(0.6, 1.2),
                     aspect=48 / 64)
    expected = np.array([dive.path.pose_at(t)[:3, 3] for t in stamps])
    np.testing.assert_allclose(positions, expected, atol=1e-9)
    assert positions[:, 2].min() == pytest.approx(0.6, abs=0.01) and positions[:, 2].max() > 0.65  # climbing after 3 s
    tilt_deg = np.degrees(np.arccos(np.clip(-axes[:, 2], -1.0, 1.0)))
    assert tilt_deg.max() > 4.0  # roll and pitch, not a level glide
    assert np.all(positions[:, :2] > 0) and np.all(positions[:, :2] < summary.scene.seabed.size_m)
