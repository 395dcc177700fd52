"""A single camera (no stereo rig) gets features too: ``<cam>/features`` in VINS-Fusion's layout,
camera 0 only and the point channels zero, from the runner and from the replay of a mono bag."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from caustic_ros.evaluation.stereo_sequences import stereo_sequence
from caustic_ros.pipeline.feature_stage import FeatureStage
from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor
from caustic_ros.pipeline.stage import Frame, MaskStage
from caustic_ros.pipeline.stage_registry import stereo_stage_factory
from caustic_ros.pipeline.stereo_runner import CameraPair, StereoRunner, camera_rigs

FRONT = "/rov/front"
CAUSTIC_ROS = [sys.executable, "-c", "import sys; from caustic_ros.cli import main; sys.exit(main())"]


@pytest.fixture(scope="module")
def mono_dive():
    """A 1 s dive of one camera at 320x240 with the shipped model's masks and the true masks."""
    sequence = stereo_sequence("pebbles", seconds=1.0, seed=7, size=(320, 240))
    masks = MaskStage(MaskProcessor(MaskConfig()))
    frames = []
    for index in range(len(sequence)):
        rendered = sequence.left_frame(index)
        frame = Frame(FRONT, rendered.image, int(round(index / sequence.rate_hz * 1e9)), "front_optical",
                      sequence.left_camera)
        frames.append((frame, masks.process(frame).value, rendered.mask))
    return sequence, frames


def test_cameras_without_a_partner_are_rigs_of_their_own() -> None:
    rigs = camera_rigs(["/rov/stereo/right", "/rov/down", "/rov/stereo/left", "/rov/front"])
    assert rigs == (CameraPair("/rov/stereo/left", "/rov/stereo/right", "/rov/stereo"),
                    CameraPair.mono("/rov/down"), CameraPair.mono("/rov/front"))
    assert [rig.is_mono for rig in rigs] == [False, True, True]
    assert CameraPair.mono("/rov/front").namespace == "/rov/front"  # -> /rov/front/features


def test_a_single_camera_gets_tracked_features_in_vins_layout_with_camera_zero(mono_dive) -> None:
    sequence, frames = mono_dive
    factory = stereo_stage_factory(("masks", "features", "odometry", "correct"))
    assert factory is not None
    runner = StereoRunner(camera_rigs([FRONT]), factory)
    assert [stage.name for stage in runner.stages(CameraPair.mono(FRONT))] == ["features"]
    seen_ids: list[set[int]] = []
    for frame, mask, truth in frames:
        done = runner.offer(frame, {"masks": mask})
        assert done is not None  # processed at once: there is no partner to wait for
        (output,) = done.outputs
        assert (output.namespace, output.name) == (FRONT, "features")
        cloud = output.payload
        assert len(cloud) >= 50
        assert np.all(cloud.camera_ids == 0) and not np.any(cloud.points)
        assert len(set(cloud.feature_ids.tolist())) == len(cloud)
        expected = sequence.left_camera.undistort_points(cloud.pixels)
        assert np.allclose(cloud.normalised, expected)
        pixels = np.rint(cloud.pixels).astype(int)
        assert (truth[pixels[:, 1], pixels[:, 0]] > 0).mean() < 0.1  # kept off the caustics
        seen_ids.append(set(cloud.feature_ids.tolist()))
    # Ids persist: tracked features carry theirs into the next frame (the moving caustics end
    # many tracks, so this is no share a still scene would give).
    carried = [len(a & b) for a, b in zip(seen_ids, seen_ids[1:])]
    assert min(carried) >= 10, carried
    summary = runner.stages(CameraPair.mono(FRONT))[0].summary()
    assert summary["pairs"] == len(frames) and summary["stereo_matched_share"] is None


def test_a_single_camera_without_camera_info_is_refused_with_the_reason(mono_dive) -> None:
    _, frames = mono_dive
    runner = StereoRunner(camera_rigs([FRONT]), lambda rig: [FeatureStage(rig.namespace)])
    frame, mask, _ = frames[0]
    uncalibrated = Frame(frame.camera, frame.image, frame.stamp_ns, frame.frame_id, None)
    assert runner.offer(uncalibrated, {"masks": mask}) is None
    assert runner.counts.failed[FRONT] == 1
    assert "no /rov/front/camera_info" in runner.counts.last_error[FRONT]
    assert runner.offer(frames[1][0], {"masks": frames[1][1]}) is not None  # and it goes on


def test_replay_of_a_mono_bag_writes_features_by_default_and_says_what_it_cannot_make(tmp_path: Path) -> None:
    bag = tmp_path / "mono_dive"
    made = subprocess.run([*CAUSTIC_ROS, "synth", str(bag), "--bag", "--mono", "--frames", "6", "--size", "160x120"],
                          capture_output=True, text=True, check=False)
    assert made.returncode == 0, made.stderr
    out = tmp_path / "mono_dive_masked"
    replayed = subprocess.run([*CAUSTIC_ROS, "replay", str(bag), "--output", str(out)], capture_output=True,
                              text=True, check=False)
    assert replayed.returncode == 0, replayed.stderr
    assert "features only (odometry needs a stereo rig)" in replayed.stderr
    with AnyReader([out]) as reader:
        connections = [c for c in reader.connections if c.topic == "/stereo/left/features"]
        assert connections and connections[0].msgtype == "sensor_msgs/msg/PointCloud"
        messages = [reader.deserialize(d, c.msgtype) for c, _, d in reader.messages(connections=connections)]
    assert len(messages) == 6
    for message in messages:
        channels = {channel.name: np.asarray(channel.values) for channel in message.channels}
        assert list(channels) == ["feature_id", "camera_id", "u", "v", "velocity_x", "velocity_y",
                                  "point_x", "point_y", "point_z"]
        assert len(message.points) > 0 and not channels["camera_id"].any()
        assert not (channels["point_x"].any() or channels["point_y"].any() or channels["point_z"].any())
    summary = json.loads((out / "replay_summary.json").read_text())
    assert summary["stereo"]["/stereo/left"]["features"]["pairs"] == 6
