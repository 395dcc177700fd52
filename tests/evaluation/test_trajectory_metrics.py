"""ATE and RPE: alignment without scale, drift, constant-velocity errors, stamp association."""

from __future__ import annotations

import numpy as np
import pytest

from caustic_ros.errors import ConfigError, GeometryError
from caustic_ros.evaluation.trajectory_metrics import (
    StampedPoses,
    absolute_trajectory_error,
    associate,
    distance_relative_pose_error,
    evaluate_trajectory,
    path_length_m,
    relative_pose_error,
    rigid_alignment,
)
from caustic_ros.synth.camera import Trajectory


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * skew + (1 - np.cos(angle)) * skew @ skew


def _transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = translation
    return transform


def _glide(seconds: float = 10.0, rate_hz: float = 10.0, speed_mps: float = 0.2) -> StampedPoses:
    """A true trajectory with wobble and heave, as the evaluation sequences fly."""
    trajectory = Trajectory(start_xy=(1.0, 2.0), altitude_m=1.2, heading_rad=0.4, speed_mps=speed_mps,
                            wobble_rad=0.03, heave_m=0.02, seed=3)
    stamps = np.arange(int(seconds * rate_hz) + 1) / rate_hz
    return StampedPoses.create(stamps, np.stack([trajectory.pose_at(t) for t in stamps]))


def test_rigid_alignment_recovers_a_known_rotation_and_translation() -> None:
    rng = np.random.default_rng(0)
    source = rng.normal(size=(20, 3))
    rotation = _rotation(np.array([0.3, -1.0, 0.5]), 1.1)
    translation = np.array([2.0, -1.0, 0.5])
    target = source @ rotation.T + translation
    alignment = rigid_alignment(source, target)
    np.testing.assert_allclose(alignment[:3, :3], rotation, atol=1e-10)
    np.testing.assert_allclose(alignment[:3, 3], translation, atol=1e-10)


def test_rigid_alignment_returns_a_rotation_for_mirrored_points_and_needs_three() -> None:
    rng = np.random.default_rng(1)
    source = rng.normal(size=(10, 3))
    mirrored = source * np.array([1.0, 1.0, -1.0])
    assert np.linalg.det(rigid_alignment(source, mirrored)[:3, :3]) == pytest.approx(1.0)
    with pytest.raises(GeometryError, match="at least 3"):
        rigid_alignment(source[:2], mirrored[:2])


def test_ate_is_zero_for_a_rigidly_moved_copy_of_the_truth() -> None:
    truth = _glide()
    world_change = _transform(_rotation(np.array([0.0, 0.2, 1.0]), 0.8), np.array([5.0, -3.0, 1.0]))
    estimated = StampedPoses.create(truth.stamps_s, world_change @ truth.poses)
    ate = absolute_trajectory_error(estimated, truth)
    assert ate.rmse_m < 1e-9 and ate.paired_poses == len(truth)
    np.testing.assert_allclose(ate.alignment, np.linalg.inv(world_change), atol=1e-9)
    assert ate.path_length_m == pytest.approx(path_length_m(truth.poses))
    assert ate.path_length_m == pytest.approx(2.0, rel=0.05)  # 10 s at 0.2 m/s, plus a little heave


def test_ate_grows_with_a_scale_drift_that_a_rigid_alignment_cannot_absorb() -> None:
    stamps = np.arange(101) / 10.0
    truth_poses = np.stack([_transform(np.eye(3), np.array([0.2 * t, 0.0, 1.0])) for t in stamps])
    truth = StampedPoses.create(stamps, truth_poses)
    x = truth_poses[:, 0, 3]
    for scale_error in (0.01, 0.05):
        drifted = truth_poses.copy()
        drifted[:, 0, 3] = (1.0 + scale_error) * x
        ate = absolute_trajectory_error(StampedPoses.create(stamps, drifted), truth)
        # Centred on the middle of the path, what is left is the scale error times the spread.
        assert ate.rmse_m == pytest.approx(scale_error * np.std(x), rel=1e-6)
        assert ate.rmse_percent_of_distance == pytest.approx(100 * ate.rmse_m / 2.0, rel=1e-6)


def test_rpe_of_a_constant_velocity_error_is_that_error_per_second() -> None:
    truth = _glide(seconds=6.0)
    velocity_error = np.array([0.01, -0.02, 0.0])  # m/s, in the world frame
    yaw_rate_error = np.deg2rad(0.5)  # rad/s about the world z axis
    estimated_poses = []
    for stamp, pose in zip(truth.stamps_s, truth.poses):
        # Turn about the start and slide: a constant-rate error of the whole motion.
        drift = _transform(_rotation(np.array([0.0, 0.0, 1.0]), yaw_rate_error * stamp), velocity_error * stamp)
        estimated_poses.append(drift @ pose)
    estimated = StampedPoses.create(truth.stamps_s, np.stack(estimated_poses))
    rpe = relative_pose_error(estimated, truth, delta_s=1.0)
    assert rpe.pairs == 51  # every pose with one 1 s later
    assert rpe.rotation_rmse_deg == pytest.approx(0.5, rel=1e-6)
    assert rpe.rotation_mean_deg == pytest.approx(0.5, rel=1e-6)
    without_rotation = [
        _transform(np.eye(3), velocity_error * stamp) @ pose for stamp, pose in zip(truth.stamps_s, truth.poses)]
    translation_only = relative_pose_error(StampedPoses.create(truth.stamps_s, np.stack(without_rotation)), truth)
    assert translation_only.translation_rmse_m == pytest.approx(np.linalg.norm(velocity_error), rel=1e-9)
    assert translation_only.rotation_rmse_deg < 1e-5
    assert translation_only.true_motion_mean_m == pytest.approx(0.2, rel=0.1)
    assert translation_only.translation_percent == pytest.approx(
        100 * np.linalg.norm(velocity_error) / translation_only.true_motion_mean_m)


def test_rpe_over_two_seconds_doubles_a_constant_velocity_error() -> None:
    truth = _glide(seconds=6.0)
    error = np.array([0.0, 0.0, 0.01])
    estimated = StampedPoses.create(truth.stamps_s, np.stack([
        _transform(np.eye(3), error * t) @ pose for t, pose in zip(truth.stamps_s, truth.poses)]))
    assert relative_pose_error(estimated, truth, delta_s=2.0).translation_rmse_m == pytest.approx(0.02, rel=1e-9)
    with pytest.raises(ConfigError):
        relative_pose_error(estimated, truth, delta_s=0.0)
    with pytest.raises(GeometryError, match="apart"):
        relative_pose_error(estimated, truth, delta_s=60.0)


def test_rpe_per_metre_of_a_scale_error_is_that_error_per_metre_whatever_the_speed() -> None:
    for speed in (0.2, 0.5):
        truth = _glide(seconds=12.0, speed_mps=speed)
        start = truth.positions[0]
        # A 3 % scale error: every metre of travel comes out 1.03 m long.
        scaled = truth.poses.copy()
        scaled[:, :3, 3] = start + 1.03 * (truth.positions - start)
        rpe = distance_relative_pose_error(StampedPoses.create(truth.stamps_s, scaled), truth)
        assert rpe.delta_m == 1.0 and rpe.pairs > 10
        assert rpe.translation_percent == pytest.approx(3.0, rel=0.12)
        assert rpe.rotation_rmse_deg < 1e-6
    with pytest.raises(GeometryError, match="1 m of travel apart"):
        distance_relative_pose_error(truth, _glide(seconds=2.0, speed_mps=0.2))
    with pytest.raises(ConfigError):
        distance_relative_pose_error(truth, truth, delta_m=0.0)


def test_poses_are_paired_by_nearest_stamp_within_the_tolerance() -> None:
    truth = _glide(seconds=2.0)
    # The odometry stamps trail by 5 ms, skips a frame and adds one far from any true stamp.
    keep = [i for i in range(len(truth)) if i != 7]
    stamps = np.append(truth.stamps_s[keep] + 0.005, 5.0)
    poses = np.concatenate([truth.poses[keep], truth.poses[-1:]])
    estimated = StampedPoses.create(stamps, poses)
    estimated_index, true_index = associate(estimated, truth)
    assert estimated_index.tolist() == list(range(len(keep)))
    assert true_index.tolist() == keep
    ate = absolute_trajectory_error(estimated, truth)
    assert ate.paired_poses == len(keep) and ate.rmse_m < 1e-9


def test_trajectories_are_checked_once_at_the_boundary() -> None:
    poses = np.stack([np.eye(4)] * 3)
    with pytest.raises(GeometryError, match="increasing"):
        StampedPoses.create([0.0, 0.2, 0.1], poses)
    skewed = poses.copy()
    skewed[1, 0, 1] = 0.5
    with pytest.raises(GeometryError, match="rigid"):
        StampedPoses.create([0.0, 0.1, 0.2], skewed)
    with pytest.raises(GeometryError, match=r"\(N, 4, 4\)"):
        StampedPoses.create([0.0, 0.1], poses)
    with pytest.raises(GeometryError, match="only 0"):
        absolute_trajectory_error(StampedPoses.create([10.0, 11.0, 12.0], poses),
                                  StampedPoses.create([0.0, 0.1, 0.2], poses))


def test_an_evaluation_prints_a_header_and_a_row() -> None:
    truth = _glide(seconds=3.0)
    evaluation = evaluate_trajectory(truth, truth, name="left camera")
    header, rule, row = evaluation.lines()
    assert "ATE RMSE m" in header and "RPE 1s m" in header
    assert set(rule) == {"-"}
    assert row.startswith("left camera") and "31/31" in row
