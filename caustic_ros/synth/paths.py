"""Survey paths with rotation and range: lawnmower legs, an orbit, a hover, and the lane.

A lane (:class:`~caustic_ros.synth.camera.Trajectory`) is one straight line at one
altitude with a few degrees of wobble. Real surveys turn, climb and hold station: a
photogrammetry ROV flies lawnmower legs 0.5-1.5 m over the seabed, circles an object,
hovers while the current sways it. Each path here gives the left camera's
``world_T_camera`` at a time (``pose_at``) and its velocity in the camera frame
(``velocity_at``), like the lane, with:

- an :class:`AltitudeSchedule`: the altitudes the vehicle holds in turn, with smooth climbs
  and descents between them;
- a speed that changes (``speed_variation``: the speed swings between ``1 -/+`` that share
  of the mean over an 8 s period), slowed in turns so the heading never turns faster than
  :data:`MAX_YAW_RATE_DEG_S`, as a vehicle's yaw controller limits it;
- roll and pitch of up to ``attitude_deg`` (at most :data:`MAX_ATTITUDE_DEG`), two
  sinusoids of 0.08-0.25 Hz each, and a third of it in yaw about the path's heading.

:func:`plan_dive` builds a scene and a path together: the seabed tile is sized so that
the whole footprint of the camera at the path's highest altitude stays on one period of
the tile (nothing seen twice), its cells as fine as the lowest altitude needs, every
altitude is raised to clear the highest rock as :func:`~caustic_ros.synth.render.safe_altitude`
does, and the path is centred on the tile.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from caustic_ros.errors import ConfigError
from caustic_ros.synth.camera import Trajectory, camera_pose, camera_velocity
from caustic_ros.synth.render import safe_altitude
from caustic_ros.synth.scene import SceneConfig, evaluation_scene_config
from caustic_ros.synth.seabed import KNOWN_FAMILIES

#: The paths a dive can fly.
PATH_KINDS: tuple[str, ...] = ("lane", "lawnmower", "orbit", "hover")
#: Largest roll and pitch a path swings through.
MAX_ATTITUDE_DEG = 10.0
#: Fastest turn of a path's heading; the vehicle slows in turns to keep to it.
MAX_YAW_RATE_DEG_S = 40.0
#: Altitudes a path visits when none are given (the lane: the scene's own altitude).
DEFAULT_ALTITUDES_M: dict[str, tuple[float, ...]] = {"lawnmower": (0.5, 1.0, 1.5), "orbit": (1.5, 3.0),
                                                     "hover": (0.7,)}
#: Roll and pitch amplitude of each path when none is given.
DEFAULT_ATTITUDE_DEG: dict[str, float] = {"lane": 1.7, "lawnmower": 10.0, "orbit": 10.0, "hover": 5.0}
#: Lowest and highest altitude a planned dive flies at.
ALTITUDE_LIMITS_M = (0.3, 10.0)
#: Most cells per side of a planned dive's seabed (memory and build time grow with the square).
MAX_SEABED_TEXELS = 2048
_SPEED_PERIOD_S = 8.0
# Salts of the random streams of one seed.
_SCENE_SALT = 0xD1A5
_LAYOUT_SALT = 0x9A7


class CameraPath(Protocol):
    """What a dive's renderer needs of a path: the left camera's pose and velocity at a time."""

    def pose_at(self, time_s: float) -> np.ndarray:
        """``(4, 4)`` world_T_camera at ``time_s``."""
        ...

    def velocity_at(self, time_s: float, *, step_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
        """Linear ``(3,)`` and angular ``(3,)`` velocity in the camera frame at ``time_s``."""
        ...


@dataclasses.dataclass(frozen=True)
class AltitudeSchedule:
    """Altitudes held in turn, back and forth (``a, b, c, b, a, b, ...``), with smooth changes.

    Attributes:
        altitudes_m: camera heights above the mean seabed plane, in the order visited.
        hold_s: time spent at each altitude before moving on.
        vertical_speed_mps: peak climb or descent rate; a change follows a raised cosine.
    """

    altitudes_m: tuple[float, ...]
    hold_s: float = 3.0
    vertical_speed_mps: float = 0.25

    def __post_init__(self) -> None:
        if not self.altitudes_m or not all(np.isfinite(a) and a > 0.0 for a in self.altitudes_m):
            msg = f"an altitude schedule needs altitudes > 0 m, got {self.altitudes_m}"
            raise ConfigError(msg)
        if not (self.hold_s > 0.0 and self.vertical_speed_mps > 0.0):
            msg = f"altitude hold and vertical speed must be > 0, got {self.hold_s} s, {self.vertical_speed_mps} m/s"
            raise ConfigError(msg)

    def altitude_at(self, time_s: float) -> float:
        """The camera height at ``time_s`` (times before 0 hold the first altitude)."""
        levels = self.altitudes_m
        order = list(range(len(levels))) + list(range(len(levels) - 2, 0, -1))
        elapsed, step, current = 0.0, 0, levels[0]
        while True:
            if len(levels) == 1 or time_s < elapsed + self.hold_s:
                return float(current)
            elapsed += self.hold_s
            step += 1
            target = levels[order[step % len(order)]]
            # A raised cosine over pi/2 * change / v peaks at the vertical speed v.
            ramp_s = 0.5 * np.pi * abs(target - current) / self.vertical_speed_mps
            if time_s < elapsed + ramp_s:
                fraction = (time_s - elapsed) / ramp_s
                return float(current + (target - current) * 0.5 * (1.0 - np.cos(np.pi * fraction)))
            elapsed += ramp_s
            current = target

    @property
    def lowest_m(self) -> float:
        return float(min(self.altitudes_m))

    @property
    def highest_m(self) -> float:
        return float(max(self.altitudes_m))


def _oscillation(seed: int, salt: int, time_s: float, *, band_hz: tuple[float, float]) -> float:
    """A sum of two sinusoids of random frequency in ``band_hz`` and phase, within -1..1."""
    rng = np.random.default_rng([seed, salt])
    frequencies = rng.uniform(*band_hz, 2)
    phases = rng.uniform(0.0, 2.0 * np.pi, 2)
    return float(0.65 * np.sin(2 * np.pi * frequencies[0] * time_s + phases[0])
                 + 0.35 * np.sin(2 * np.pi * frequencies[1] * time_s + phases[1]))


def _distance_at(time_s: float, speed_mps: float, variation: float) -> float:
    """Progress along the path at ``time_s`` for a speed ``v (1 + variation sin(w t))``."""
    omega = 2.0 * np.pi / _SPEED_PERIOD_S
    return float(speed_mps * (time_s + variation * (1.0 - np.cos(omega * time_s)) / omega))


def _turn_pace(radius_m: float, speed_mps: float, variation: float) -> float:
    """The share of the progress speed a turn of ``radius_m`` is flown at, so that even the
    fastest speed turns the heading no faster than :data:`MAX_YAW_RATE_DEG_S`."""
    fastest = speed_mps * (1.0 + variation)
    return float(min(1.0, np.deg2rad(MAX_YAW_RATE_DEG_S) * radius_m / fastest)) if fastest > 0.0 else 1.0


@dataclasses.dataclass(frozen=True)
class _Attitude:
    """Roll, pitch and yaw swing of a vehicle, and its fixed camera tilt."""

    attitude_deg: float
    camera_tilt_rad: float
    seed: int

    def pose(self, position: np.ndarray, heading_rad: float, time_s: float) -> np.ndarray:
        amplitude = np.deg2rad(self.attitude_deg)
        band = (0.08, 0.25)
        roll = amplitude * _oscillation(self.seed, 1, time_s, band_hz=band)
        pitch = amplitude * _oscillation(self.seed, 2, time_s, band_hz=band)
        yaw = amplitude / 3.0 * _oscillation(self.seed, 3, time_s, band_hz=band)
        return camera_pose(position, heading_rad=heading_rad + yaw, roll_rad=roll, pitch_rad=pitch,
                           camera_tilt_rad=self.camera_tilt_rad)


def _check_motion(speed_mps: float, speed_variation: float, attitude_deg: float) -> None:
    if not (np.isfinite(speed_mps) and 0.0 <= speed_mps <= 2.0):
        msg = f"path speed must be within 0..2 m/s, got {speed_mps}"
        raise ConfigError(msg)
    if not 0.0 <= speed_variation < 1.0:
        msg = f"speed variation must be within 0..1 (a share of the mean speed), got {speed_variation}"
        raise ConfigError(msg)
    if not 0.0 <= attitude_deg <= MAX_ATTITUDE_DEG:
        msg = f"roll and pitch amplitude must be within 0..{MAX_ATTITUDE_DEG:g} degrees, got {attitude_deg}"
        raise ConfigError(msg)


@dataclasses.dataclass(frozen=True)
class LawnmowerPath:
    """Parallel legs joined by half-circle turns, alternately to the left and to the right.

    Attributes:
        start_xy: where the first leg starts.
        heading_rad: direction of the first leg; the legs step to its left.
        leg_m: length of a leg.
        spacing_m: distance between neighbouring legs (the turns' diameter).
        speed_mps: mean speed along the legs (turns are flown slower).
        speed_variation: share of the mean speed the speed swings by.
        altitude: the altitudes held in turn.
        attitude_deg: roll and pitch amplitude.
        camera_tilt_rad: fixed forward tilt of the camera.
        seed: seed of the attitude swing.
    """

    start_xy: tuple[float, float] = (0.0, 0.0)
    heading_rad: float = 0.0
    leg_m: float = 1.2
    spacing_m: float = 0.5
    speed_mps: float = 0.25
    speed_variation: float = 0.5
    altitude: AltitudeSchedule = AltitudeSchedule((1.0,))
    attitude_deg: float = 10.0
    camera_tilt_rad: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        _check_motion(self.speed_mps, self.speed_variation, self.attitude_deg)
        if not (self.leg_m > 0.0 and self.spacing_m > 0.0):
            msg = f"lawnmower legs and spacing must be > 0 m, got {self.leg_m} and {self.spacing_m}"
            raise ConfigError(msg)

    def _local(self, progress_m: float) -> tuple[float, float, float]:
        """``(x, y, heading)`` at ``progress_m`` in the pattern's frame (first leg along +x)."""
        radius, leg = 0.5 * self.spacing_m, self.leg_m
        # A turn takes more progress than its arc: it is flown slower.
        pace = _turn_pace(radius, self.speed_mps, self.speed_variation)
        turn = np.pi * radius / pace
        laps, rest = divmod(progress_m, 2.0 * leg + 2.0 * turn)
        y0 = laps * 2.0 * self.spacing_m
        if rest < leg:
            return rest, y0, 0.0
        rest -= leg
        if rest < turn:  # a left turn onto the return leg
            angle = rest * pace / radius
            return leg + radius * np.sin(angle), y0 + radius * (1.0 - np.cos(angle)), angle
        rest -= turn
        if rest < leg:
            return leg - rest, y0 + self.spacing_m, np.pi
        angle = (rest - leg) * pace / radius  # a right turn onto the next outbound leg
        return -radius * np.sin(angle), y0 + 1.5 * self.spacing_m - radius * np.cos(angle), np.pi - angle

    def pose_at(self, time_s: float) -> np.ndarray:
        """``(4, 4)`` world_T_camera of the left camera at ``time_s``."""
        x, y, local_heading = self._local(_distance_at(max(time_s, 0.0), self.speed_mps, self.speed_variation))
        cos_h, sin_h = np.cos(self.heading_rad), np.sin(self.heading_rad)
        position = np.array([self.start_xy[0] + cos_h * x - sin_h * y, self.start_xy[1] + sin_h * x + cos_h * y,
                             self.altitude.altitude_at(time_s)])
        return _Attitude(self.attitude_deg, self.camera_tilt_rad, self.seed).pose(
            position, self.heading_rad + local_heading, time_s)

    def velocity_at(self, time_s: float, *, step_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
        """Linear and angular velocity in the camera frame (central differences)."""
        return camera_velocity(self.pose_at, time_s, step_s=step_s)


@dataclasses.dataclass(frozen=True)
class OrbitPath:
    """A circle around a point, counter-clockwise, heading along the circle (slower than
    ``speed_mps`` where the circle is too tight to fly at it).

    Attributes:
        centre_xy: the circle's centre.
        radius_m: its radius.
        start_angle_rad: where on the circle the path starts (from +x).
        speed_mps: mean speed along the circle.
        speed_variation: share of the mean speed the speed swings by.
        altitude: the altitudes held in turn (a climbing or descending orbit).
        attitude_deg: roll and pitch amplitude.
        camera_tilt_rad: fixed forward tilt of the camera.
        seed: seed of the attitude swing.
    """

    centre_xy: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.5
    start_angle_rad: float = 0.0
    speed_mps: float = 0.2
    speed_variation: float = 0.4
    altitude: AltitudeSchedule = AltitudeSchedule((1.5,))
    attitude_deg: float = 10.0
    camera_tilt_rad: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        _check_motion(self.speed_mps, self.speed_variation, self.attitude_deg)
        if not self.radius_m > 0.0:
            msg = f"orbit radius must be > 0 m, got {self.radius_m}"
            raise ConfigError(msg)

    def pose_at(self, time_s: float) -> np.ndarray:
        """``(4, 4)`` world_T_camera of the left camera at ``time_s``."""
        pace = _turn_pace(self.radius_m, self.speed_mps, self.speed_variation)
        angle = self.start_angle_rad + pace * _distance_at(max(time_s, 0.0), self.speed_mps,
                                                           self.speed_variation) / self.radius_m
        position = np.array([self.centre_xy[0] + self.radius_m * np.cos(angle),
                             self.centre_xy[1] + self.radius_m * np.sin(angle), self.altitude.altitude_at(time_s)])
        return _Attitude(self.attitude_deg, self.camera_tilt_rad, self.seed).pose(position, angle + 0.5 * np.pi,
                                                                                  time_s)

    def velocity_at(self, time_s: float, *, step_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
        """Linear and angular velocity in the camera frame (central differences)."""
        return camera_velocity(self.pose_at, time_s, step_s=step_s)


@dataclasses.dataclass(frozen=True)
class HoverPath:
    """Station keeping over a point while the current sways the vehicle.

    Attributes:
        centre_xy: the point held.
        heading_rad: the heading held.
        altitude: the altitudes held in turn (usually one).
        sway_m: amplitude of the horizontal sway (0.1-0.4 Hz).
        heave_m: amplitude of the vertical sway.
        attitude_deg: roll and pitch amplitude.
        camera_tilt_rad: fixed forward tilt of the camera.
        seed: seed of the sway and attitude swing.
    """

    centre_xy: tuple[float, float] = (0.0, 0.0)
    heading_rad: float = 0.0
    altitude: AltitudeSchedule = AltitudeSchedule((0.7,))
    sway_m: float = 0.03
    heave_m: float = 0.02
    attitude_deg: float = 5.0
    camera_tilt_rad: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        _check_motion(0.0, 0.0, self.attitude_deg)
        if not (0.0 <= self.sway_m <= 0.5 and 0.0 <= self.heave_m <= 0.5):
            msg = f"hover sway and heave must be within 0..0.5 m, got {self.sway_m} and {self.heave_m}"
            raise ConfigError(msg)

    def pose_at(self, time_s: float) -> np.ndarray:
        """``(4, 4)`` world_T_camera of the left camera at ``time_s``."""
        band = (0.1, 0.4)
        position = np.array([
            self.centre_xy[0] + self.sway_m * _oscillation(self.seed, 4, time_s, band_hz=band),
            self.centre_xy[1] + self.sway_m * _oscillation(self.seed, 5, time_s, band_hz=band),
            self.altitude.altitude_at(time_s) + self.heave_m * _oscillation(self.seed, 6, time_s, band_hz=band)])
        return _Attitude(self.attitude_deg, self.camera_tilt_rad, self.seed).pose(position, self.heading_rad, time_s)

    def velocity_at(self, time_s: float, *, step_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
        """Linear and angular velocity in the camera frame (central differences)."""
        return camera_velocity(self.pose_at, time_s, step_s=step_s)


@dataclasses.dataclass(frozen=True)
class PlannedDive:
    """A scene and a path over it that stays clear of rock and over one period of the seabed.

    Attributes:
        scene: the scene, its seabed sized for the path.
        path: the left camera's path.
        kind: one of :data:`PATH_KINDS`.
        altitudes_m: the altitudes the path holds, after raising them clear of rock.
    """

    scene: SceneConfig
    path: CameraPath
    kind: str
    altitudes_m: tuple[float, ...]


def footprint_reach_m(altitude_m: float, *, horizontal_fov_deg: float, aspect: float = 0.75,
                      attitude_deg: float = 0.0) -> float:
    """How far from the point below it a camera at ``altitude_m`` sees the flat seabed, at most:
    along its image diagonal, tilted by ``attitude_deg``."""
    half_diagonal = np.arctan(np.tan(np.deg2rad(horizontal_fov_deg) / 2.0) * np.hypot(1.0, aspect))
    return float(altitude_m * np.tan(min(half_diagonal + np.deg2rad(attitude_deg), np.deg2rad(80.0))))


def plan_dive(family: str, kind: str, *, seed: int, seconds: float, speed_mps: float = 0.2,
              altitudes_m: Sequence[float] | None = None, attitude_deg: float | None = None,
              horizontal_fov_deg: float = 70.0, aspect: float = 0.75) -> PlannedDive:
    """A scene of ``family`` and a ``kind`` path over it for ``seconds`` of flight.

    The water is 0.3-0.9 m deeper than the highest altitude; the seabed's cells follow the
    lowest altitude (as :func:`~caustic_ros.synth.scene.sample_scene_config` sizes them for
    its camera) and its tile is wide enough that everything the camera sees over the whole
    path lies on one period, with at most :data:`MAX_SEABED_TEXELS` cells a side (coarser
    cells where more would be needed). The camera looks straight down; roll and pitch
    tilt it.

    Args:
        family: one of :data:`~caustic_ros.synth.seabed.KNOWN_FAMILIES`.
        kind: one of :data:`PATH_KINDS`.
        seed: seed of scene, layout and attitude swing.
        seconds: how long the path is flown (to size and centre it).
        speed_mps: mean speed (a hover holds station whatever it is).
        altitudes_m: the altitudes held in turn (a lane takes one); default
            :data:`DEFAULT_ALTITUDES_M` (a lane: 1 m).
        attitude_deg: roll and pitch amplitude; default :data:`DEFAULT_ATTITUDE_DEG`.
        horizontal_fov_deg: the camera's horizontal field of view.
        aspect: the image's height over its width.

    Raises:
        ConfigError: unknown family or kind, a lane with several altitudes, altitudes
            outside :data:`ALTITUDE_LIMITS_M`, a bad speed, duration or attitude.
    """
    if kind not in PATH_KINDS:
        msg = f"unknown path {kind!r}; known: {', '.join(PATH_KINDS)}"
        raise ConfigError(msg)
    if family not in KNOWN_FAMILIES:
        msg = f"unknown scene family {family!r}; known: {', '.join(KNOWN_FAMILIES)}"
        raise ConfigError(msg)
    requested = tuple(float(a) for a in (altitudes_m or DEFAULT_ALTITUDES_M.get(kind, (1.0,))))
    if kind == "lane" and len(requested) != 1:
        msg = f"a lane flies at one altitude, got {len(requested)}"
        raise ConfigError(msg)
    low, high = ALTITUDE_LIMITS_M
    if not all(low <= a <= high for a in requested):
        msg = f"altitudes must lie within {low:g}..{high:g} m, got {', '.join(f'{a:g}' for a in requested)}"
        raise ConfigError(msg)
    if not (np.isfinite(seconds) and seconds >= 0.0):
        msg = f"a dive needs a duration >= 0 s, got {seconds}"
        raise ConfigError(msg)
    attitude = DEFAULT_ATTITUDE_DEG[kind] if attitude_deg is None else float(attitude_deg)
    _check_motion(speed_mps, 0.0, attitude)
    family_index = KNOWN_FAMILIES.index(family)
    layout = np.random.default_rng([seed, family_index, _LAYOUT_SALT])
    heading = float(layout.uniform(0.0, 2.0 * np.pi))
    path_seed = int(layout.integers(0, 2**31 - 1))
    schedule = AltitudeSchedule(requested)
    # The path at the origin first: its extent sizes the seabed, then it is moved to the centre.
    path = _path(kind, schedule, heading=heading, speed_mps=speed_mps, attitude_deg=attitude, seed=path_seed)
    samples = np.array([path.pose_at(t)[:2, 3] for t in np.linspace(0.0, seconds, max(2, int(seconds * 10) + 1))])
    extent = float((samples.max(axis=0) - samples.min(axis=0)).max())
    reach = footprint_reach_m(schedule.highest_m + 0.3, horizontal_fov_deg=horizontal_fov_deg, aspect=aspect,
                              attitude_deg=attitude)
    needed_m = 1.1 * (extent + 2.0 * reach)
    texel = float(np.clip(1.3 * 0.0028 * schedule.lowest_m, 0.0015, 0.008))
    texels = int(np.ceil(needed_m / texel / 64.0)) * 64
    if texels > MAX_SEABED_TEXELS:
        texels, texel = MAX_SEABED_TEXELS, needed_m / MAX_SEABED_TEXELS
    scene = evaluation_scene_config(family, np.random.default_rng([seed, family_index, _SCENE_SALT]),
                                    depth_range_m=(schedule.highest_m + 0.3, schedule.highest_m + 0.9),
                                    seabed_texels=texels, seabed_texel_m=texel, camera_tilt_deg=0.0)
    # Every altitude clears the highest rock as the scene's safe altitude does.
    cleared = tuple(safe_altitude(dataclasses.replace(scene, camera_altitude_m=min(a, scene.water_depth_m - 0.1)))
                    for a in requested)
    schedule = dataclasses.replace(schedule, altitudes_m=cleared)
    centre = 0.5 * scene.seabed.size_m
    offset = centre - 0.5 * (samples.max(axis=0) + samples.min(axis=0))
    path = _path(kind, schedule, heading=heading, speed_mps=speed_mps, attitude_deg=attitude, seed=path_seed,
                 offset_xy=(float(offset[0]), float(offset[1])))
    return PlannedDive(scene=scene, path=path, kind=kind, altitudes_m=cleared)


def _path(kind: str, schedule: AltitudeSchedule, *, heading: float, speed_mps: float, attitude_deg: float,
          seed: int, offset_xy: tuple[float, float] = (0.0, 0.0)) -> CameraPath:
    """The ``kind`` path whose pattern starts (or is centred) at ``offset_xy``."""
    if kind == "lane":
        return Trajectory(start_xy=offset_xy, altitude_m=schedule.altitudes_m[0], heading_rad=heading,
                          speed_mps=speed_mps, wobble_rad=float(np.deg2rad(attitude_deg)), heave_m=0.02, seed=seed)
    if kind == "lawnmower":
        return LawnmowerPath(start_xy=offset_xy, heading_rad=heading, speed_mps=speed_mps, altitude=schedule,
                             attitude_deg=attitude_deg, seed=seed)
    if kind == "orbit":
        return OrbitPath(centre_xy=offset_xy, start_angle_rad=heading, speed_mps=speed_mps, altitude=schedule,
                         attitude_deg=attitude_deg, seed=seed)
    return HoverPath(centre_xy=offset_xy, heading_rad=heading, altitude=schedule, attitude_deg=attitude_deg,
                     seed=seed)
