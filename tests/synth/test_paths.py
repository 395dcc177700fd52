"""Survey paths: they turn, pitch, roll, climb and change speed, stay clear of rock and over the seabed tile."""

from __future__ import annotations

import numpy as np
import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.synth.camera import PinholeCamera, pixel_rays
from caustic_ros.synth.paths import (
    MAX_ATTITUDE_DEG,
    MAX_YAW_RATE_DEG_S,
    AltitudeSchedule,
    HoverPath,
    LawnmowerPath,
    OrbitPath,
    plan_dive,
)
from caustic_ros.synth.render import cached_seabed

RATE_HZ = 10.0


def _poses(path, seconds: float) -> np.ndarray:
    return np.stack([path.pose_at(t) for t in np.arange(0.0, seconds + 1e-9, 1.0 / RATE_HZ)])


def _headings_deg(poses: np.ndarray) -> np.ndarray:
    """Unwrapped direction of the image's up axis (the vehicle's nose) in the world's xy plane."""
    nose = -poses[:, :3, 1]
    return np.degrees(np.unwrap(np.arctan2(nose[:, 1], nose[:, 0])))


def _roll_pitch_deg(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tilt of the optical axis from nadir across and along the nose, in degrees."""
    axis, nose, right = poses[:, :3, 2], -poses[:, :3, 1], poses[:, :3, 0]
    down = np.array([0.0, 0.0, -1.0])
    across = np.degrees(np.arcsin(np.clip(np.einsum("ij,j->i", right, -down), -1, 1)))
    along = np.degrees(np.arcsin(np.clip(np.einsum("ij,j->i", nose, -down), -1, 1)))
    assert np.all(axis[:, 2] < -0.9)  # the camera keeps looking down
    return across, along


def _horizontal_speeds(poses: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(poses[:, :2, 3], axis=0), axis=1) * RATE_HZ


def test_a_lawnmower_turns_back_rolls_pitches_climbs_and_changes_speed() -> None:
    path = LawnmowerPath(leg_m=1.0, spacing_m=0.4, speed_mps=0.25, speed_variation=0.5,
                         altitude=AltitudeSchedule((0.5, 1.5), hold_s=2.0), attitude_deg=10.0, seed=3)
    poses = _poses(path, 20.0)
    headings = _headings_deg(poses)
    assert headings.max() - headings.min() > 170.0  # a half-circle turn onto the return leg
    assert np.abs(np.diff(headings)).max() * RATE_HZ <= MAX_YAW_RATE_DEG_S + 5.0  # slowed in the turn
    roll, pitch = _roll_pitch_deg(poses)
    assert 5.0 < np.abs(roll).max() <= MAX_ATTITUDE_DEG + 0.5
    assert 5.0 < np.abs(pitch).max() <= MAX_ATTITUDE_DEG + 0.5
    heights = poses[:, 2, 3]
    assert heights.min() == pytest.approx(0.5, abs=0.01) and heights.max() == pytest.approx(1.5, abs=0.01)
    speeds = _horizontal_speeds(poses)
    assert speeds.min() < 0.7 * 0.25 and speeds.max() > 1.3 * 0.25
    # Within 13 s the return leg is flown (the turn slowed): parallel to the first, one spacing to its left.
    lateral = poses[:130, 1, 3]
    assert lateral.max() - lateral.min() == pytest.approx(0.4, abs=1e-6)
    assert np.all(np.diff(lateral) >= -1e-9)  # the legs step one way


def test_an_orbit_circles_its_centre_and_climbs() -> None:
    path = OrbitPath(centre_xy=(2.0, 2.0), radius_m=0.5, speed_mps=0.3, speed_variation=0.3,
                     altitude=AltitudeSchedule((1.5, 3.0), hold_s=1.0), seed=1)
    poses = _poses(path, 12.0)
    radii = np.linalg.norm(poses[:, :2, 3] - [2.0, 2.0], axis=1)
    np.testing.assert_allclose(radii, 0.5, atol=1e-9)
    headings = _headings_deg(poses)
    assert headings[-1] - headings[0] > 300.0
    assert poses[:, 2, 3].max() > 2.9 and poses[0, 2, 3] == pytest.approx(1.5)


def test_a_hover_sways_a_few_centimetres_and_holds_its_heading() -> None:
    path = HoverPath(centre_xy=(1.0, 1.0), heading_rad=0.3, altitude=AltitudeSchedule((0.7,)), sway_m=0.03,
                     heave_m=0.02, attitude_deg=5.0, seed=4)
    poses = _poses(path, 10.0)
    offsets = poses[:, :3, 3] - [1.0, 1.0, 0.7]
    assert np.abs(offsets[:, :2]).max() <= 0.03 + 1e-9 and np.abs(offsets[:, 2]).max() <= 0.02 + 1e-9
    assert np.abs(offsets[:, :2]).max() > 0.01  # it does sway
    headings = _headings_deg(poses)
    assert headings.max() - headings.min() < 5.0
    roll, pitch = _roll_pitch_deg(poses)
    assert np.abs(roll).max() <= 5.5 and np.abs(pitch).max() <= 5.5


def test_the_velocity_is_the_motion_between_poses_in_the_camera_frame() -> None:
    path = LawnmowerPath(leg_m=0.8, altitude=AltitudeSchedule((0.6, 1.0), hold_s=1.0), seed=2)
    for time_s in (0.5, 3.3, 5.1):
        linear, angular = path.velocity_at(time_s)
        before, after = path.pose_at(time_s - 0.01), path.pose_at(time_s + 0.01)
        expected = path.pose_at(time_s)[:3, :3].T @ (after[:3, 3] - before[:3, 3]) / 0.02
        np.testing.assert_allclose(linear, expected, atol=1e-3)
        assert np.abs(angular[2]) <= np.deg2rad(MAX_YAW_RATE_DEG_S) + np.deg2rad(10.0)  # turn + attitude swing


def test_an_altitude_schedule_goes_back_and_forth_smoothly() -> None:
    schedule = AltitudeSchedule((0.5, 1.0, 1.5), hold_s=1.0, vertical_speed_mps=0.25)
    times = np.arange(0.0, 30.0, 0.05)
    heights = np.array([schedule.altitude_at(t) for t in times])
    assert heights.min() == pytest.approx(0.5) and heights.max() == pytest.approx(1.5)
    rates = np.abs(np.diff(heights)) / 0.05
    assert rates.max() <= 0.25 + 1e-3  # never faster than the vertical speed
    # 1.5 m is reached and left again: the schedule returns towards 0.5 m.
    assert heights[-1] < 1.5 and np.argmax(heights) < len(heights) - 1
    with pytest.raises(ConfigError, match="altitudes > 0"):
        AltitudeSchedule(())


@pytest.mark.slow
@pytest.mark.parametrize(("family", "kind", "seconds"), [("boulders", "lawnmower", 12.0), ("seagrass", "orbit", 12.0),
                                                         ("boulders", "hover", 5.0)])
def test_a_planned_dive_clears_every_rock_and_sees_only_one_period_of_the_seabed(family: str, kind: str,
                                                                                 seconds: float) -> None:
    dive = plan_dive(family, kind, seed=7, seconds=seconds, speed_mps=0.25)
    seabed = cached_seabed(dive.scene.seabed)
    poses = _poses(dive.path, seconds)
    assert poses[:, 2, 3].min() >= float(seabed.height_m.max()) + 0.15 - 0.025  # a hover's heave dips 2 cm
    assert poses[:, 2, 3].max() < dive.scene.water_depth_m
    # Where the image corners meet the mean seabed, over the whole dive: within one tile.
    camera = PinholeCamera.from_fov(64, 48, horizontal_fov_deg=70.0)
    corners = pixel_rays(camera)[[0, 0, -1, -1], [0, -1, 0, -1]].astype(np.float64)  # (4, 3)
    ground = []
    for pose in poses:
        rays = corners @ pose[:3, :3].T
        ground.append(pose[:2, 3] + rays[:, :2] * (pose[2, 3] / -rays[:, 2:3]))
    ground_points = np.concatenate(ground)
    extent = ground_points.max(axis=0) - ground_points.min(axis=0)
    assert extent.max() < dive.scene.seabed.size_m
    centre = 0.5 * (ground_points.max(axis=0) + ground_points.min(axis=0))
    np.testing.assert_allclose(centre, 0.5 * dive.scene.seabed.size_m, atol=0.1 * dive.scene.seabed.size_m)


def test_planning_refuses_what_it_cannot_fly() -> None:
    with pytest.raises(ConfigError, match="unknown path 'spiral'"):
        plan_dive("boulders", "spiral", seed=0, seconds=1.0)
    with pytest.raises(ConfigError, match="a lane flies at one altitude"):
        plan_dive("boulders", "lane", seed=0, seconds=1.0, altitudes_m=(1.0, 2.0))
    with pytest.raises(ConfigError, match="within 0.3..10 m"):
        plan_dive("boulders", "orbit", seed=0, seconds=1.0, altitudes_m=(0.1,))
    with pytest.raises(ConfigError, match="0..10 degrees"):
        plan_dive("boulders", "orbit", seed=0, seconds=1.0, attitude_deg=20.0)
