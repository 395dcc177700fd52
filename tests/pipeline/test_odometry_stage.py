"""The odometry stage over time: stamps that go back, repeat or leave a gap, and degenerate frames counted."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.core.rigid_motion import invert_transform, relative_motion
from caustic_ros.errors import GeometryError
from caustic_ros.pipeline.odometry_stage import OdometryStage
from caustic_ros.synth.camera import PinholeCamera, Trajectory

BASELINE_M = 0.12
RATE_HZ = 10.0
LEFT, RIGHT = "/stereo/left", "/stereo/right"


@dataclasses.dataclass(frozen=True)
class Features:
    ids: np.ndarray
    left_uv: np.ndarray
    right_uv: np.ndarray


@dataclasses.dataclass(frozen=True)
class Dive:
    frames: list[Features]
    world_T_camera: list[np.ndarray]  # noqa: N815
    left: CameraModel
    right: CameraModel


def _project(camera: PinholeCamera, points: np.ndarray) -> np.ndarray:
    pixels, _ = cv2.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K,
                                  np.array(camera.distortion))
    return pixels.reshape(-1, 2)


def glide(seconds: float, *, seed: int = 0) -> Dive:
    """A rig gliding at 0.25 m/s 1.4 m over a rough seabed; every landmark keeps its id while in view."""
    rng = np.random.default_rng(seed)
    camera = PinholeCamera.from_fov(640, 480, distortion=(-0.05, 0.01, 0.0, 0.0, 0.0))
    count = 4000
    landmarks = np.stack([rng.uniform(-1.5, 3.5, count), rng.uniform(-1.5, 1.5, count),
                          rng.uniform(-0.2, 0.2, count)], axis=1)
    trajectory = Trajectory(altitude_m=1.4, speed_mps=0.25, wobble_rad=0.03, heave_m=0.02, seed=seed)
    frames, poses = [], []
    for k in range(int(round(seconds * RATE_HZ)) + 1):
        pose = trajectory.pose_at(k / RATE_HZ)
        in_left = (landmarks - pose[:3, 3]) @ pose[:3, :3]
        in_right = in_left - np.array([BASELINE_M, 0.0, 0.0])
        left = _project(camera, in_left) + rng.normal(0.0, 0.3, (count, 2))
        right = _project(camera, in_right) + rng.normal(0.0, 0.3, (count, 2))
        seen = ((in_left[:, 2] > 0.2) & (left[:, 0] > 5) & (left[:, 0] < 635) & (left[:, 1] > 5)
                & (left[:, 1] < 475))
        right[~((right[:, 0] > 5) & (right[:, 0] < 635))] = np.nan
        keep = np.flatnonzero(seen)[:400]
        frames.append(Features(keep.astype(np.int64), left[keep], right[keep]))
        poses.append(pose)
    return Dive(frames, poses, camera.to_camera_model(frame_id="left"),
                camera.to_camera_model(frame_id="right", tx_m=BASELINE_M))


@pytest.fixture(scope="module")
def dive() -> Dive:
    return glide(3.0)


def feed(stage: OdometryStage, dive: Dive, frame: Features, stamp_s: float):
    return stage.update(int(round(stamp_s * 1e9)), "left", frame.ids, frame.left_uv, frame.right_uv,
                        (LEFT, dive.left), (RIGHT, dive.right))


def test_stamps_going_back_reset_the_odometry_and_the_path_and_it_goes_on(dive: Dive) -> None:
    stage = OdometryStage("/stereo")
    first_pass = [feed(stage, dive, frame, 5000.0 + k / RATE_HZ) for k, frame in enumerate(dive.frames)]
    assert stage.counts.tracked == len(dive.frames) - 1 and stage.counts.time_jumps == 0
    travelled = np.linalg.norm(first_pass[-1].value.pose[:3, 3])
    assert travelled > 0.6
    # The bag plays again from its start: the stamps begin anew at 5000 s.
    second_pass = [feed(stage, dive, frame, 5000.0 + k / RATE_HZ) for k, frame in enumerate(dive.frames)]
    counts = stage.counts
    assert counts.time_jumps == 1 and counts.pairs == 2 * len(dive.frames)
    assert counts.last_time_jump.startswith("stamp 5000.000 s is 3.000 s before the previous pair's 5003.000 s")
    restart = second_pass[0]
    assert restart.value.state == "initialising" and not restart.value.reinitialised
    np.testing.assert_array_equal(restart.value.pose, np.eye(4))
    # The path starts again at once, with the new origin only.
    path = [output for output in restart.outputs if output.name == "path"]
    assert len(path) == 1 and len(path[0].payload.stamps_ns) == 1
    assert all(result.value.state == "tracking" for result in second_pass[1:])
    np.testing.assert_allclose(second_pass[-1].value.pose, first_pass[-1].value.pose, atol=1e-9)
    stamps, poses = stage.poses
    assert len(stamps) == len(dive.frames) and list(stamps) == sorted(stamps)
    assert stage.summary()["time_jumps"] == 1 and stage.summary()["last_time_jump"] == counts.last_time_jump


def test_a_repeated_stamp_is_refused_and_leaves_the_stage_as_it_was(dive: Dive) -> None:
    stage = OdometryStage("/stereo")
    for k in range(5):
        feed(stage, dive, dive.frames[k], k / RATE_HZ)
    before = dataclasses.replace(stage.counts)
    with pytest.raises(GeometryError, match="not after the previous") as error:
        feed(stage, dive, dive.frames[5], 4 / RATE_HZ)
    assert "\n" not in str(error.value)
    assert stage.counts == before and len(stage.poses[0]) == 5
    assert feed(stage, dive, dive.frames[5], 5 / RATE_HZ).value.state == "tracking"
    # A bad frame after the stamps went back is refused without resetting anything.
    broken = dive.frames[6]
    with pytest.raises(GeometryError):
        stage.update(0, "left", broken.ids[:-1], broken.left_uv, broken.right_uv, (LEFT, dive.left),
                     (RIGHT, dive.right))
    assert stage.counts.time_jumps == 0 and len(stage.poses[0]) == 6


def test_a_gap_forward_resets_nothing_and_the_path_stays_continuous(dive: Dive) -> None:
    first = invert_transform(dive.world_T_camera[0])
    for new_ids in (False, True):
        stage = OdometryStage("/stereo")
        results = [feed(stage, dive, dive.frames[k], k / RATE_HZ) for k in range(10)]
        # 1.6 s without frames; the rig comes back where frame 25 saw it, its features with
        # their old ids (the tracker kept them) or new ones.
        for k in range(25, 31):
            frame = dive.frames[k]
            if new_ids:
                frame = dataclasses.replace(frame, ids=frame.ids + 100_000)
            results.append(feed(stage, dive, frame, 2.5 + (k - 25) / RATE_HZ))
        assert stage.counts.time_jumps == 0
        for before, after in zip(results[:-1], results[1:]):
            elapsed = after.value.stamp_s - before.value.stamp_s
            assert relative_motion(before.value.pose, after.value.pose)[0] <= stage.config.max_speed_mps * elapsed
        back = results[10].value
        assert all(result.value.state == "tracking" for result in results[11:])
        if new_ids:  # a new map where the pose was held, its uncertainty grown by the speed bounds over the gap
            assert back.state == "initialising" and back.reinitialised
            np.testing.assert_allclose(np.sqrt(np.diag(back.covariance)[:3]), stage.config.max_speed_mps * 1.6,
                                       rtol=0.01)
        else:  # the old landmarks found again: the pose is measured across the gap
            assert back.state == "tracking" and not back.reinitialised
            assert np.linalg.norm(back.pose[:3, 3] - (first @ dive.world_T_camera[25])[:3, 3]) < 0.01


def test_degenerate_frames_are_counted_with_their_reason(dive: Dive) -> None:
    stage = OdometryStage("/stereo")
    for k, frame in enumerate(dive.frames):
        if 10 <= k < 16:  # only one patch of the seabed in view
            offset = np.abs(frame.left_uv - np.array([420.0, 200.0]))
            keep = (offset[:, 0] < 70) & (offset[:, 1] < 60)
            frame = Features(frame.ids[keep], frame.left_uv[keep], frame.right_uv[keep])
        feed(stage, dive, frame, k / RATE_HZ)
    counts = stage.counts
    assert counts.degenerate == 6
    assert counts.last_degenerate_reason.startswith("inliers in ")
    assert counts.last_degenerate_stamp_ns == int(round(1.5e9))
    summary = stage.summary()
    assert summary["degenerate"] == 6 and summary["last_degenerate_reason"] == counts.last_degenerate_reason
    estimated = np.stack(stage.poses[1])[:, :3, 3]
    first = invert_transform(dive.world_T_camera[0])
    truth = np.array([(first @ pose)[:3, 3] for pose in dive.world_T_camera])
    assert np.abs(estimated - truth).max() < 0.02
