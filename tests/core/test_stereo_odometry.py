"""Stereo visual odometry: synthetic seabed sequences with known trajectories."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from caustic_ros.core.camera_model import StereoCalibration
from caustic_ros.core.rigid_motion import invert_transform, relative_motion
from caustic_ros.core.stereo_odometry import (
    OdometryEstimate,
    StereoOdometry,
    StereoOdometryConfig,
    TrackingState,
)
from caustic_ros.errors import ConfigError, GeometryError
from caustic_ros.synth.camera import PinholeCamera, StereoRig, Trajectory
from caustic_ros.synth.render import render_frame, safe_altitude
from caustic_ros.synth.scene import sample_scene_config

DISTORTION = (-0.05, 0.01, 0.0, 0.0, 0.0)
BASELINE_M = 0.12
RATE_HZ = 10.0


@dataclasses.dataclass(frozen=True)
class StereoFrame:
    stamp_s: float
    ids: np.ndarray
    left_uv: np.ndarray
    right_uv: np.ndarray


@dataclasses.dataclass(frozen=True)
class Sequence:
    frames: list[StereoFrame]
    world_T_camera: list[np.ndarray]  # noqa: N815
    calibration: StereoCalibration
    world_point_of_id: dict[int, np.ndarray]


def _rig(width: int = 640, height: int = 480) -> tuple[StereoRig, StereoCalibration]:
    camera = PinholeCamera.from_fov(width, height, distortion=DISTORTION)
    rig = StereoRig(camera, camera, BASELINE_M)
    calibration = StereoCalibration.create(camera.to_camera_model(), camera.to_camera_model(tx_m=BASELINE_M))
    return rig, calibration


def _project(camera: PinholeCamera, points_camera: np.ndarray) -> np.ndarray:
    """Raw (distorted) pixels of camera-frame points ``(N, 3)``."""
    if points_camera.shape[0] == 0:
        return np.zeros((0, 2))
    pixels, _ = cv2.projectPoints(points_camera.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K,
                                  np.array(camera.distortion))
    return pixels.reshape(-1, 2)


def _in_image(camera: PinholeCamera, uv: np.ndarray, points_camera: np.ndarray, margin: float = 5.0) -> np.ndarray:
    return ((points_camera[:, 2] > 0.2) & (uv[:, 0] >= margin) & (uv[:, 0] < camera.width - margin)
            & (uv[:, 1] >= margin) & (uv[:, 1] < camera.height - margin))


def seabed_sequence(*, seconds: float = 6.0, seed: int = 0, pixel_noise: float = 0.3, outlier_fraction: float = 0.15,
                    missing_stereo_fraction: float = 0.1, density_per_m2: float = 130.0,
                    trajectory: Trajectory | None = None,
                    seen_from: dict[int, np.ndarray] | None = None, walking_fraction: float = 0.0,
                    walk_px_per_frame: tuple[float, float] = (0.0, 0.0)) -> Sequence:
    """A rig gliding 1.6 m over a seabed with 0.9 m of relief (depths about 1.1-2 m).

    Landmarks are random points of a rough surface; each visible landmark is picked up
    by the 'tracker' at random, keeps its id for a while and is dropped at random (a new
    id when it comes back). Every frame a share of the features are wrong: half a wrong
    stereo match on the epipolar line (wrong depth), half a wrong track (the id now
    points at another seabed point). ``seen_from`` maps frame numbers to a camera motion
    ``(4, 4)`` the features of that frame are seen through (a glitch) while the ground
    truth stays on the trajectory. ``walking_fraction`` of the landmarks are caustic
    corners: seen in both images where the light pattern is, which slides over the seabed
    by ``walk_px_per_frame`` every frame while the tracker keeps their ids.
    """
    rng = np.random.default_rng(seed)
    rig, calibration = _rig()
    camera = rig.left
    trajectory = trajectory or Trajectory(altitude_m=1.6, speed_mps=0.3, wobble_rad=0.03, heave_m=0.03, seed=seed)
    count = int(density_per_m2 * 6.0 * 3.4)
    x = rng.uniform(-1.6, 4.4, count)
    y = rng.uniform(-1.7, 1.7, count)
    z = 0.25 * np.sin(1.3 * x + 0.4) * np.cos(1.1 * y) + rng.uniform(-0.2, 0.2, count) + 0.1 * np.sin(3.0 * y)
    landmarks = np.stack([x, y, z], axis=1)
    walking = rng.random(count) < walking_fraction
    track_id = np.full(count, -1, np.int64)
    next_id = 0
    frames: list[StereoFrame] = []
    poses: list[np.ndarray] = []
    world_point_of_id: dict[int, np.ndarray] = {}
    for k in range(int(round(seconds * RATE_HZ)) + 1):
        stamp = k / RATE_HZ
        pose = trajectory.pose_at(stamp)
        seen = pose @ (seen_from or {}).get(k, np.eye(4))
        in_left = landmarks @ seen[:3, :3] - seen[:3, 3] @ seen[:3, :3]  # (L, 3) world -> camera
        uv_left = _project(camera, in_left)
        visible = _in_image(camera, uv_left, in_left)
        track_id[~visible] = -1
        dropped = visible & (track_id >= 0) & (rng.random(count) < 0.03)
        track_id[dropped] = -1
        spawn = visible & (track_id < 0) & ~dropped & (rng.random(count) < 0.5)
        track_id[spawn] = np.arange(next_id, next_id + np.count_nonzero(spawn))
        next_id += int(np.count_nonzero(spawn))
        world_point_of_id.update(zip(track_id[spawn].tolist(), landmarks[spawn]))
        observed = np.flatnonzero(track_id >= 0)
        points = in_left[observed].copy()
        kind = rng.random(observed.size)
        wrong_track = kind < outlier_fraction / 2
        wrong_stereo = (kind >= outlier_fraction / 2) & (kind < outlier_fraction)
        # A wrong track: the id now sits on another visible seabed point.
        points[wrong_track] = in_left[rng.choice(np.flatnonzero(visible), np.count_nonzero(wrong_track))]
        left = _project(camera, points) + rng.normal(0.0, pixel_noise, (observed.size, 2))
        # A caustic corner moves with the light: the same slide in both images (it lies on the seabed).
        slide = np.where(walking[observed, None], k * np.asarray(walk_px_per_frame), 0.0)
        left += slide
        # A wrong stereo match lies on the epipolar line but at the wrong depth.
        right_points = points.copy()
        right_points[wrong_stereo] *= rng.uniform(0.6, 1.6, (np.count_nonzero(wrong_stereo), 1))
        right_points[:, 0] -= BASELINE_M
        right = _project(camera, right_points) + rng.normal(0.0, pixel_noise, (observed.size, 2)) + slide
        missing = (rng.random(observed.size) < missing_stereo_fraction) | ~_in_image(camera, right, right_points)
        right[missing] = np.nan
        frames.append(StereoFrame(stamp, track_id[observed].copy(), left, right))
        poses.append(pose)
    return Sequence(frames, poses, calibration, world_point_of_id)


def run_odometry(odometry: StereoOdometry, frames: list[StereoFrame]) -> list[OdometryEstimate]:
    return [odometry.process(f.stamp_s, f.ids, f.left_uv, f.right_uv) for f in frames]


def aligned_position_error(estimated: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-frame position errors ``(N,)`` after the best rigid alignment (Kabsch, no scale)."""
    estimated_centre, truth_centre = estimated.mean(axis=0), truth.mean(axis=0)
    u, _, vt = np.linalg.svd((truth - truth_centre).T @ (estimated - estimated_centre))
    rotation = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    aligned = (estimated - estimated_centre) @ rotation.T + truth_centre
    return np.linalg.norm(aligned - truth, axis=1)


def trajectory_error_percent(estimates: list[OdometryEstimate],
                             world_T_camera: list[np.ndarray]) -> float:  # noqa: N803
    """RMS position error after rigid alignment, in % of the distance travelled."""
    estimated = np.array([e.pose[:3, 3] for e in estimates])
    first = invert_transform(world_T_camera[0])
    truth = np.array([(first @ pose)[:3, 3] for pose in world_T_camera])
    travelled = float(np.linalg.norm(np.diff(truth, axis=0), axis=1).sum())
    return 100.0 * float(np.sqrt(np.mean(aligned_position_error(estimated, truth) ** 2))) / travelled


@pytest.fixture(scope="module")
def seabed() -> Sequence:
    return seabed_sequence()


def test_windowed_odometry_follows_a_seabed_glide_within_one_percent(seabed: Sequence) -> None:
    estimates = run_odometry(StereoOdometry(seabed.calibration), seabed.frames)
    states = [e.state for e in estimates]
    assert states[0] == "initialising" and not estimates[0].reinitialised
    np.testing.assert_allclose(estimates[0].pose, np.eye(4))
    assert all(s == TrackingState.TRACKING for s in states[1:])
    assert trajectory_error_percent(estimates, seabed.world_T_camera) < 1.0
    # Fewer keyframes than frames: the window, not every frame, carries the map.
    assert 3 <= sum(e.keyframe for e in estimates) < len(estimates) // 2


def test_frame_to_frame_odometry_also_tracks_but_windowed_drifts_less(seabed: Sequence) -> None:
    windowed = trajectory_error_percent(run_odometry(StereoOdometry(seabed.calibration), seabed.frames),
                                        seabed.world_T_camera)
    frame_to_frame_estimates = run_odometry(StereoOdometry(seabed.calibration, StereoOdometryConfig.frame_to_frame()),
                                            seabed.frames)
    assert all(e.keyframe for e in frame_to_frame_estimates)
    frame_to_frame = trajectory_error_percent(frame_to_frame_estimates, seabed.world_T_camera)
    assert frame_to_frame < 3.0
    assert windowed < frame_to_frame


def test_velocity_is_given_in_the_camera_frame(seabed: Sequence) -> None:
    estimates = run_odometry(StereoOdometry(seabed.calibration), seabed.frames)
    trajectory = Trajectory(altitude_m=1.6, speed_mps=0.3, wobble_rad=0.03, heave_m=0.03, seed=0)
    # Finite differences over 0.1 s of a wobbling glide: compare averages over the run.
    linear = np.array([e.linear_velocity for e in estimates[5:]])
    truth = np.array([trajectory.velocity_at(e.stamp_s - 0.05)[0] for e in estimates[5:]])
    assert np.linalg.norm(linear.mean(axis=0) - truth.mean(axis=0)) < 0.02
    assert np.abs(linear - truth).mean() < 0.03


def test_gross_wrong_matches_are_rejected(seabed: Sequence) -> None:
    estimates = run_odometry(StereoOdometry(seabed.calibration), seabed.frames)
    tracked = estimates[10:]
    inlier_share = np.array([e.inliers / e.tracked for e in tracked])
    # About 15 % of the features are wrong every frame, and more of the map's landmarks
    # were triangulated from wrong matches: never all of them agree with the pose.
    assert np.all(inlier_share < 0.95)
    assert np.median(inlier_share) > 0.6


def test_wrong_matches_stay_out_of_the_fused_map() -> None:
    sequence = seabed_sequence(seconds=4.0, seed=4, outlier_fraction=0.4)  # 20 % wrong stereo, 20 % wrong tracks
    odometry = StereoOdometry(sequence.calibration)
    estimates = run_odometry(odometry, sequence.frames)
    assert all(e.state == "tracking" for e in estimates[1:])
    assert trajectory_error_percent(estimates, sequence.world_T_camera) < 1.0
    # Landmarks against the truth, in the odom frame (the first camera's). A wrong stereo
    # match puts a landmark 0.3-0.8 m off, a wrong track anywhere; the newest keyframe's
    # own landmarks have not been checked from another keyframe yet, those fused from
    # two or more have.
    local_map = odometry.local_map
    first = invert_transform(sequence.world_T_camera[0])
    truth = np.array([first[:3, :3] @ sequence.world_point_of_id[int(i)] + first[:3, 3] for i in local_map.ids])
    error = np.linalg.norm(local_map.points_odom - truth, axis=1)
    keyframes_seeing = sum(np.isin(local_map.ids, keyframe.ids).astype(int) for keyframe in local_map.keyframes)
    fused = keyframes_seeing >= 2
    assert fused.sum() > 100
    assert np.median(error[fused]) < 0.01
    assert np.mean(error[fused] > 0.05) < 0.05


def test_a_stretch_without_features_is_lost_without_a_jump_then_tracking_resumes() -> None:
    sequence = seabed_sequence(seconds=6.0, seed=1)
    frames = list(sequence.frames)
    gap = range(20, 28)  # 0.8 s
    rng = np.random.default_rng(5)
    for k in gap:  # the water clouds over: a handful of features at most
        keep = rng.choice(frames[k].ids.size, size=int(rng.integers(0, 6)), replace=False)
        frames[k] = StereoFrame(frames[k].stamp_s, frames[k].ids[keep], frames[k].left_uv[keep],
                                frames[k].right_uv[keep])
    for k in range(gap.stop, len(frames)):  # the tracker starts afresh: new ids
        frames[k] = dataclasses.replace(frames[k], ids=frames[k].ids + 1_000_000)
    config = StereoOdometryConfig()
    estimates = run_odometry(StereoOdometry(sequence.calibration, config), frames)
    states = [e.state for e in estimates]
    assert all(states[k] == "lost" and estimates[k].failure_reason == "too few map matches" for k in gap)
    assert states[gap.stop] == "initialising" and estimates[gap.stop].reinitialised
    assert all(s == "tracking" for s in states[gap.stop + 1:])
    for before, after in zip(estimates[:-1], estimates[1:]):
        translation, rotation = relative_motion(before.pose, after.pose)
        elapsed = after.stamp_s - before.stamp_s
        assert translation <= config.max_speed_mps * elapsed + config.motion_tolerance_m
        assert rotation <= config.max_angular_speed_rad_s * elapsed + config.motion_tolerance_rad
    # Constant velocity carries the pose for max_prediction_s (0.5 s after the last good
    # frame, 19), then it holds; the new map starts where the pose was held, so every
    # step of the path is a true step, a predicted one or none.
    truth = [invert_transform(sequence.world_T_camera[0]) @ pose for pose in sequence.world_T_camera]
    steps = np.array([relative_motion(a.pose, b.pose)[0] for a, b in zip(estimates[:-1], estimates[1:])])
    true_steps = np.array([relative_motion(a, b)[0] for a, b in zip(truth[:-1], truth[1:])])
    held = np.arange(24, gap.stop)  # steps into frames 25..28
    moving = np.setdiff1d(np.arange(steps.size), held)
    assert np.all(steps[held] < 1e-12)
    assert np.abs(steps[moving] - true_steps[moving]).max() < 0.01
    covariance_trace = [np.trace(e.covariance[:3, :3]) for e in estimates]
    assert covariance_trace[gap.stop - 1] > 10 * covariance_trace[gap.start - 1]
    assert trajectory_error_percent(estimates, sequence.world_T_camera) < 5.0


def test_features_that_come_back_with_their_ids_are_tracked_against_the_old_map() -> None:
    sequence = seabed_sequence(seconds=3.0, seed=6)
    frames = list(sequence.frames)
    for k in (12, 13, 14):  # three frames without features; the tracker keeps its ids
        frames[k] = StereoFrame(frames[k].stamp_s, np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)))
    estimates = run_odometry(StereoOdometry(sequence.calibration), frames)
    assert [e.state.value for e in estimates[12:15]] == ["lost"] * 3
    assert estimates[15].state == "tracking" and not any(e.reinitialised for e in estimates)
    assert trajectory_error_percent(estimates, sequence.world_T_camera) < 1.0


def test_an_implausible_jump_is_reported_lost_and_the_pose_holds() -> None:
    # One frame's features all look as if the rig had jumped 0.25 m sideways in 0.1 s.
    jump = np.eye(4)
    jump[0, 3] = 0.25
    sequence = seabed_sequence(seconds=3.0, seed=2, outlier_fraction=0.0, seen_from={15: jump})
    config = StereoOdometryConfig(max_speed_mps=1.0)
    odometry = StereoOdometry(sequence.calibration, config)
    estimates = run_odometry(odometry, sequence.frames)
    assert estimates[15].state == "lost" and estimates[15].inliers == 0
    assert estimates[15].failure_reason == "implausible motion" and estimates[15].tracked > 100
    assert relative_motion(estimates[14].pose, estimates[15].pose)[0] < 0.05
    assert estimates[16].state == "tracking" and not estimates[16].reinitialised
    assert trajectory_error_percent(estimates, sequence.world_T_camera) < 2.0


def test_covariance_grows_as_inliers_fall() -> None:
    sequence = seabed_sequence(seconds=1.5, seed=3, outlier_fraction=0.0)
    traces = []
    inliers = []
    for kept_in_twenty in (20, 6, 2):  # the same share of the ids in every frame
        frames = []
        for frame in sequence.frames:
            keep = frame.ids % 20 < kept_in_twenty
            frames.append(StereoFrame(frame.stamp_s, frame.ids[keep], frame.left_uv[keep], frame.right_uv[keep]))
        estimates = run_odometry(StereoOdometry(sequence.calibration), frames)[1:]
        assert all(e.state == "tracking" for e in estimates)
        inliers.append(np.mean([e.inliers for e in estimates]))
        traces.append(np.mean([np.trace(e.covariance) for e in estimates]))
    assert inliers[0] > inliers[1] > inliers[2]
    assert traces[0] < traces[1] < traces[2]
    assert traces[2] > 4 * traces[0]
    covariance = estimates[-1].covariance
    np.testing.assert_allclose(covariance, covariance.T)
    assert np.all(np.linalg.eigvalsh(covariance) > 0)


def test_config_rejects_bad_values_with_one_line() -> None:
    for values in ({"min_inliers": 2}, {"ransac_reprojection_px": 0.0}, {"max_depth_m": float("nan")},
                   {"min_depth_m": 3.0, "max_depth_m": 2.0}, {"keyframe_min_tracked_ratio": 1.5},
                   {"window_keyframes": 0}, {"hypothesis_method": "magic"}, {"max_prediction_s": -1.0},
                   {"min_inliers": 30, "min_landmarks": 20}, {"ransac_iterations": 2.5},
                   {"motion_tolerance_m": -0.1}, {"max_speed_mps": True}):
        with pytest.raises(ConfigError) as error:
            StereoOdometryConfig(**values)  # type: ignore[arg-type]
        assert "\n" not in str(error.value)
    assert StereoOdometryConfig(hypothesis_method="opencv_pnp").hypothesis_method == "opencv_pnp"
    assert f"{TrackingState.LOST}" == "lost"


def test_bad_frames_raise_geometry_errors_and_leave_the_state_alone(seabed: Sequence) -> None:
    odometry = StereoOdometry(seabed.calibration)
    first, second = seabed.frames[0], seabed.frames[1]
    odometry.process(first.stamp_s, first.ids, first.left_uv, first.right_uv)
    bad_inputs = [
        (second.stamp_s, second.ids[:-1], second.left_uv, second.right_uv),
        (second.stamp_s, second.ids, second.left_uv[:, :1], second.right_uv),
        (second.stamp_s, second.ids.astype(float), second.left_uv, second.right_uv),
        (second.stamp_s, np.zeros_like(second.ids), second.left_uv, second.right_uv),
        (second.stamp_s, second.ids, np.where(np.arange(second.ids.size)[:, None] == 3, np.nan, second.left_uv),
         second.right_uv),
        (second.stamp_s, second.ids, second.left_uv, np.full_like(second.right_uv, np.inf)),
        (first.stamp_s, second.ids, second.left_uv, second.right_uv),
        (float("nan"), second.ids, second.left_uv, second.right_uv),
        ("soon", second.ids, second.left_uv, second.right_uv),
    ]
    for stamp, ids, left, right in bad_inputs:
        with pytest.raises(GeometryError) as error:
            odometry.process(stamp, ids, left, right)
        assert "\n" not in str(error.value)
    estimate = odometry.process(second.stamp_s, second.ids, second.left_uv, second.right_uv)
    assert estimate.state == "tracking"
    # The caller's arrays stay writable and unchanged.
    assert second.left_uv.flags.writeable and second.right_uv.flags.writeable


def test_frames_before_any_map_are_initialising_at_the_origin(seabed: Sequence) -> None:
    odometry = StereoOdometry(seabed.calibration)
    empty = odometry.process(0.0, np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)))
    assert empty.state == "initialising" and not empty.reinitialised and not empty.keyframe
    np.testing.assert_array_equal(empty.pose, np.eye(4))
    frame = seabed.frames[1]
    started = odometry.process(frame.stamp_s, frame.ids, frame.left_uv, frame.right_uv)
    assert started.state == "initialising" and started.keyframe and not started.reinitialised
    np.testing.assert_array_equal(started.pose, np.eye(4))


def test_opencv_pnp_hypotheses_track_too(seabed: Sequence) -> None:
    config = StereoOdometryConfig(hypothesis_method="opencv_pnp")
    estimates = run_odometry(StereoOdometry(seabed.calibration, config), seabed.frames[:30])
    assert all(e.state == "tracking" for e in estimates[1:])
    assert trajectory_error_percent(estimates, seabed.world_T_camera[:30]) < 1.5


def _track_rendered_features(left_images: list[np.ndarray], right_images: list[np.ndarray],
                             stamps: list[float]) -> list[StereoFrame]:
    """A small KLT stereo tracker: corners on the left, pyramidal Lucas-Kanade over time and
    across to the right, each flow checked forward and backward."""
    lk = {"winSize": (21, 21), "maxLevel": 3,
          "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}

    def flow(first: np.ndarray, second: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if points.shape[0] == 0:
            return points, np.zeros(0, bool)
        forward, status, _ = cv2.calcOpticalFlowPyrLK(first, second, points.reshape(-1, 1, 2), None, **lk)
        backward, status_back, _ = cv2.calcOpticalFlowPyrLK(second, first, forward, None, **lk)
        good = (status.ravel() == 1) & (status_back.ravel() == 1)
        good &= np.linalg.norm(backward.reshape(-1, 2) - points, axis=1) < 0.5
        return forward.reshape(-1, 2).astype(np.float64), good

    frames = []
    ids = np.zeros(0, np.int64)
    points = np.zeros((0, 2), np.float32)
    next_id = 0
    previous = None
    for left, right, stamp in zip(left_images, right_images, stamps):
        if previous is not None:
            moved, good = flow(previous, left, points)
            ids, points = ids[good], moved[good].astype(np.float32)
        if ids.size < 250:
            mask = np.full(left.shape, 255, np.uint8)
            for u, v in points:
                cv2.circle(mask, (int(u), int(v)), 7, 0, -1)
            corners = cv2.goodFeaturesToTrack(left, maxCorners=300 - ids.size, qualityLevel=0.005, minDistance=7,
                                              mask=mask)
            if corners is not None:
                corners = corners.reshape(-1, 2)
                ids = np.concatenate([ids, np.arange(next_id, next_id + corners.shape[0])])
                points = np.concatenate([points, corners]).astype(np.float32)
                next_id += corners.shape[0]
        right_points, matched = flow(left, right, points)
        right_points[~matched] = np.nan
        frames.append(StereoFrame(stamp, ids.copy(), points.astype(np.float64), right_points))
        previous = left
    return frames


RenderedSequence = tuple[list[StereoFrame], list[np.ndarray], StereoCalibration]


@pytest.fixture(scope="module")
def rendered() -> RenderedSequence:
    config = sample_scene_config("pebbles", np.random.default_rng(3), depth_range_m=(1.5, 2.5))
    rig, calibration = _rig(320, 240)
    centre = config.seabed.size_m / 2.0
    trajectory = Trajectory(start_xy=(centre - 0.2, centre - 0.1), altitude_m=safe_altitude(config) - 0.03,
                            heading_rad=0.4, speed_mps=0.3, wobble_rad=0.02, heave_m=0.01, seed=4)
    lefts, rights, poses, stamps = [], [], [], []
    for k in range(15):
        stamp = k / RATE_HZ
        pose = trajectory.pose_at(stamp)
        # A calm surface, so the wave time is irrelevant: one time lets the renderer reuse its field.
        left = render_frame(config, time_s=0.0, camera=rig.left, pose=pose, calm_surface=True, seed=2 * k)
        right = render_frame(config, time_s=0.0, camera=rig.right, pose=rig.right_pose(pose), calm_surface=True,
                             seed=2 * k + 1)
        lefts.append(cv2.cvtColor(left.image, cv2.COLOR_BGR2GRAY))
        rights.append(cv2.cvtColor(right.image, cv2.COLOR_BGR2GRAY))
        poses.append(left.pose)
        stamps.append(stamp)
    return _track_rendered_features(lefts, rights, stamps), poses, calibration


def test_rendered_seabed_sequence_is_tracked_within_a_few_percent(rendered: RenderedSequence) -> None:
    frames, world_T_camera, calibration = rendered  # noqa: N806
    estimates = run_odometry(StereoOdometry(calibration), frames)
    assert all(e.state == "tracking" for e in estimates[1:])
    assert min(e.inliers for e in estimates[1:]) > 100
    assert trajectory_error_percent(estimates, world_T_camera) < 2.0


def _only_within(frame: StereoFrame, centre: tuple[float, float], half_size: tuple[float, float]) -> StereoFrame:
    """The frame's features whose left pixel lies in a box: everything else went out of sight."""
    offset = np.abs(frame.left_uv - np.asarray(centre))
    keep = (offset[:, 0] < half_size[0]) & (offset[:, 1] < half_size[1])
    return StereoFrame(frame.stamp_s, frame.ids[keep], frame.left_uv[keep], frame.right_uv[keep])


def test_a_spread_frame_is_not_degenerate_and_a_bunched_one_says_why() -> None:
    sequence = seabed_sequence(seconds=2.0, seed=7, outlier_fraction=0.0, density_per_m2=600.0)
    frames = list(sequence.frames)
    spread = run_odometry(StereoOdometry(sequence.calibration), frames)
    assert all(e.state == "tracking" and e.degenerate == "" for e in spread[1:])
    assert min(e.constraint_share for e in spread[1:]) > 0.3
    for k in range(10, 21):  # a stretch where only a patch of the seabed is seen
        frames[k] = _only_within(frames[k], (420.0, 200.0), (70.0, 60.0))
    bunched = run_odometry(StereoOdometry(sequence.calibration), frames)
    for k in range(10, 21):
        estimate = bunched[k]
        assert estimate.state == "tracking", estimate.failure_reason
        assert estimate.degenerate.startswith("inliers in ") and "of 48 image cells" in estimate.degenerate
        assert estimate.constraint_share < 0.05
        # The covariance grows by more than the inlier count explains: the patch leaves a
        # sideways shift and a turn nearly alike.
        ratio = np.trace(estimate.covariance[:3, :3]) / np.trace(spread[k].covariance[:3, :3])
        assert ratio > 2 * spread[k].inliers / estimate.inliers
    assert all(e.degenerate == "" for e in bunched[22:])
    assert trajectory_error_percent(bunched, sequence.world_T_camera) < 1.0


def test_a_degenerate_fit_off_the_motion_model_does_not_pull_the_path() -> None:
    # One frame's features look as if the rig had slid 4 cm sideways in 0.1 s: within the
    # speed bounds, so a well-spread frame showing it is believed (it may be true), but a
    # frame seeing only one patch could as well have turned, and is not.
    slide = np.eye(4)
    slide[0, 3] = 0.04
    sequence = seabed_sequence(seconds=3.0, seed=2, outlier_fraction=0.0, density_per_m2=600.0,
                               seen_from={15: slide})
    truth = invert_transform(sequence.world_T_camera[0]) @ sequence.world_T_camera[15]
    spread = run_odometry(StereoOdometry(sequence.calibration), sequence.frames)
    assert spread[15].state == "tracking" and spread[15].degenerate == ""
    assert np.linalg.norm(spread[15].pose[:3, 3] - truth[:3, 3]) > 0.03
    frames = list(sequence.frames)
    frames[15] = _only_within(frames[15], (420.0, 200.0), (70.0, 60.0))
    estimates = run_odometry(StereoOdometry(sequence.calibration), frames)
    glitch = estimates[15]
    assert glitch.state == "lost" and glitch.failure_reason == "degenerate fit off the motion model"
    assert "image cells" in glitch.degenerate and glitch.tracked > 50
    assert np.linalg.norm(glitch.pose[:3, 3] - truth[:3, 3]) < 0.005
    assert estimates[16].state == "tracking" and not estimates[16].reinitialised
    assert trajectory_error_percent(estimates, sequence.world_T_camera) < 1.0


def test_degenerate_settings_are_checked() -> None:
    for values in ({"degenerate_min_cells": 0}, {"degenerate_min_cells": 49}, {"degenerate_min_information": 0.0},
                   {"degenerate_min_hull_share": 1.5}, {"motion_noise_frames": 0}, {"motion_gate_chi2": -1.0}):
        with pytest.raises(ConfigError) as error:
            StereoOdometryConfig(**values)  # type: ignore[arg-type]
        assert "\n" not in str(error.value)


def test_a_hover_over_sliding_caustics_is_reported_as_a_hover() -> None:
    # 0.7 m over the seabed, holding station with a 2 cm sway, a quarter of the features
    # on caustic corners that slide 1.5 px a frame (the light pattern's drift).
    hover = Trajectory(altitude_m=0.7, speed_mps=0.0, wobble_rad=0.03, heave_m=0.02, seed=8)
    sequence = seabed_sequence(seconds=8.0, seed=8, trajectory=hover, density_per_m2=900.0,
                               walking_fraction=0.25, walk_px_per_frame=(1.5, 0.5))
    estimates = run_odometry(StereoOdometry(sequence.calibration), sequence.frames)
    tracked = sum(e.state == "tracking" for e in estimates[1:])
    assert tracked >= 0.95 * (len(estimates) - 1)
    first = invert_transform(sequence.world_T_camera[0])
    truth = np.array([(first @ pose)[:3, 3] for pose in sequence.world_T_camera])
    estimated = np.array([e.pose[:3, 3] for e in estimates])
    # Within millimetres of the swaying truth all along: no walk with the light.
    assert np.linalg.norm(estimated - truth, axis=1).max() < 0.005
    assert np.linalg.norm(estimated[-1] - estimated[0]) < 0.01 + np.linalg.norm(truth[-1] - truth[0])
