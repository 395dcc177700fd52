"""Synthetic stereo sequences with full ground truth, for odometry and feature evaluation.

A sequence is a calibrated stereo rig gliding over (or hovering above) a caustic seabed of
one family, sampled at a fixed rate; it flies a straight lane at the scene's altitude, or
one of the survey paths of :mod:`caustic_ros.synth.paths` (lawnmower legs with turns, an
orbit, a hover with sway) at altitudes of its own. Every sample carries both cameras' caustic frames,
their caustic-free references (same pose, calm surface), ground-truth masks, depth and
``world_T_camera`` poses. Wave time advances with the frame stamps, so consecutive frames
see the caustic network move on while the seabed stays (paper Sec. 2, Fig. 2.6).

Rendering costs 0.1-0.3 s per 640x480 frame, so :class:`StereoSequence` renders nothing
until a frame is asked for; poses and stamps are known without rendering.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence

import numpy as np

from caustic_ros.core.camera_model import CameraModel, StereoCalibration
from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.trajectory_metrics import StampedPoses
from caustic_ros.synth.camera import PinholeCamera, StereoRig, Trajectory
from caustic_ros.synth.paths import PATH_KINDS, CameraPath, plan_dive
from caustic_ros.synth.render import SynthFrame, render_frame, safe_altitude
from caustic_ros.synth.scene import SceneConfig, evaluation_scene_config
from caustic_ros.synth.seabed import EVALUATION_FAMILIES, KNOWN_FAMILIES

#: Shortest moving sequence an odometry figure should be computed on: drift needs a few
#: seconds to show, and the relative pose error is taken over 1 s deltas.
ODOMETRY_MIN_SECONDS = 5.0
#: Baseline of the evaluation rig, as the synthetic dive bags use.
DEFAULT_BASELINE_M = 0.12
#: Horizontal field of view and barrel distortion of the evaluation cameras (as the dive bags):
#: the distortion makes evaluation undistort raw pixels as a real pipeline must.
DEFAULT_FOV_DEG = 70.0
DEFAULT_DISTORTION = (-0.05, 0.01, 0.0, 0.0, 0.0)
#: Seabed raster of a sequence: 1024 cells a side give several metres to fly over.
DEFAULT_SEABED_TEXELS = 1024
#: Water depths of evaluation scenes: shallow enough for sharp caustics, deep enough that a
#: rig at its safe altitude clears every family's rocks.
DEPTH_RANGE_M = (1.0, 2.2)
# Salts that separate the random streams drawn from one seed.
_SCENE_SALT = 0xE7A1
_LAYOUT_SALT = 0x5E9


@dataclasses.dataclass(frozen=True)
class StereoSample:
    """One stereo frame of a sequence.

    Attributes:
        index: frame number within the sequence, from 0.
        stamp_s: capture time, seconds from the first frame.
        left: the left camera's frame (image, reference, mask, depth, pose, K).
        right: the right camera's frame at the same instant and wave time.
    """

    index: int
    stamp_s: float
    left: SynthFrame
    right: SynthFrame


@dataclasses.dataclass(frozen=True)
class StereoSequence:
    """A lazily rendered stereo sequence; iterate it for :class:`StereoSample` in time order.

    Build one with :func:`stereo_sequence`. Iterating twice renders twice and gives
    identical arrays: everything is seeded.

    Attributes:
        family: seabed family of the scene.
        seed: the seed the scene, trajectory and sensor noise derive from.
        scene: the rendered scene.
        rig: the two cameras and their baseline.
        trajectory: the left camera's motion (a lane's ``speed_mps`` 0 and no wobble when static).
        rate_hz: frame rate.
        frame_count: number of stereo frames.
        static: every frame has the pose of frame 0; only the waves move.
        wave_start_s: wave time of frame 0 (frame ``k`` is at ``wave_start_s + stamp``).
        jpeg_quality: JPEG quality both images go through before their masks are made,
            as a camera's JPEGs would, or None for lossless frames.
        path: the kind of path flown, one of :data:`~caustic_ros.synth.paths.PATH_KINDS`.
    """

    family: str
    seed: int
    scene: SceneConfig
    rig: StereoRig
    trajectory: CameraPath
    rate_hz: float
    frame_count: int
    static: bool
    wave_start_s: float
    jpeg_quality: int | None
    path: str = "lane"

    def __len__(self) -> int:
        return self.frame_count

    def __iter__(self) -> Iterator[StereoSample]:
        for index in range(self.frame_count):
            yield self.sample(index)

    @property
    def duration_s(self) -> float:
        """Time from the first frame to the last."""
        return (self.frame_count - 1) / self.rate_hz

    @property
    def stamps_s(self) -> np.ndarray:
        """``(N,) float64`` capture times of the frames, seconds from the first."""
        return np.arange(self.frame_count, dtype=np.float64) / self.rate_hz

    @property
    def left_camera(self) -> CameraModel:
        """Calibration of the left camera, as its ``camera_info`` would carry it."""
        return self.rig.left.to_camera_model(frame_id="stereo_left_optical")

    @property
    def right_camera(self) -> CameraModel:
        """Calibration of the right camera (``P[0, 3] = -fx * baseline``)."""
        return self.rig.right.to_camera_model(frame_id="stereo_right_optical", tx_m=self.rig.baseline_m)

    @property
    def calibration(self) -> StereoCalibration:
        """The calibrated pair the odometry receives."""
        return StereoCalibration.create(self.left_camera, self.right_camera)

    def left_pose(self, index: int) -> np.ndarray:
        """``(4, 4) float64`` world_T_left of frame ``index``."""
        self._check_index(index)
        return self.trajectory.pose_at(0.0 if self.static else index / self.rate_hz)

    def right_pose(self, index: int) -> np.ndarray:
        """``(4, 4) float64`` world_T_right of frame ``index``: the baseline along the left camera's x."""
        return self.rig.right_pose(self.left_pose(index))

    def left_poses(self) -> np.ndarray:
        """``(N, 4, 4) float64`` world_T_left of every frame, without rendering."""
        return np.stack([self.left_pose(index) for index in range(self.frame_count)])

    def right_poses(self) -> np.ndarray:
        """``(N, 4, 4) float64`` world_T_right of every frame, without rendering."""
        return np.stack([self.right_pose(index) for index in range(self.frame_count)])

    def left_trajectory(self) -> StampedPoses:
        """The left camera's true trajectory, what an odometry's estimate is compared with."""
        return StampedPoses.create(self.stamps_s, self.left_poses())

    def right_trajectory(self) -> StampedPoses:
        """The right camera's true trajectory."""
        return StampedPoses.create(self.stamps_s, self.right_poses())

    def index_at(self, stamp_s: float) -> int:
        """The frame nearest to ``stamp_s``.

        Raises:
            ConfigError: ``stamp_s`` lies outside the sequence by more than half a frame.
        """
        index = int(round(stamp_s * self.rate_hz))
        if not 0 <= index < self.frame_count:
            msg = f"no frame at {stamp_s:g} s: the sequence spans 0..{self.duration_s:g} s"
            raise ConfigError(msg)
        return index

    def left_frame(self, index: int) -> SynthFrame:
        """Render only the left camera's frame ``index`` (half the cost of :meth:`sample`)."""
        return self._render(index, right=False)

    def right_frame(self, index: int) -> SynthFrame:
        """Render only the right camera's frame ``index``."""
        return self._render(index, right=True)

    def sample(self, index: int) -> StereoSample:
        """Render both cameras' frame ``index``."""
        return StereoSample(index=index, stamp_s=index / self.rate_hz, left=self.left_frame(index),
                            right=self.right_frame(index))

    def _render(self, index: int, *, right: bool) -> SynthFrame:
        self._check_index(index)
        pose = self.right_pose(index) if right else self.left_pose(index)
        camera = self.rig.right if right else self.rig.left
        # Each camera and frame gets its own sensor noise, as two real sensors would.
        noise_seed = (self.seed * 100_003 + 2 * index + int(right)) % (2**31)
        return render_frame(self.scene, time_s=self.wave_start_s + index / self.rate_hz, camera=camera, pose=pose,
                            seed=noise_seed, jpeg_quality=self.jpeg_quality)

    def _check_index(self, index: int) -> None:
        if not 0 <= index < self.frame_count:
            msg = f"frame {index} is outside the sequence of {self.frame_count} frames"
            raise ConfigError(msg)


def _check_arguments(family: str, seconds: float, rate_hz: float, size: tuple[int, int], speed_mps: float,
                     baseline_m: float, jpeg_quality: int | None, path: str) -> None:
    if family not in KNOWN_FAMILIES:
        msg = f"unknown scene family {family!r}; known: {', '.join(KNOWN_FAMILIES)}"
        raise ConfigError(msg)
    if path not in PATH_KINDS:
        msg = f"unknown path {path!r}; known: {', '.join(PATH_KINDS)}"
        raise ConfigError(msg)
    if not (np.isfinite(seconds) and seconds >= 0.0 and np.isfinite(rate_hz) and rate_hz > 0.0):
        msg = f"a sequence needs seconds >= 0 and a rate > 0, got {seconds} s at {rate_hz} Hz"
        raise ConfigError(msg)
    width, height = size
    if width < 16 or height < 16:
        msg = f"frames must be at least 16x16 px, got {width}x{height}"
        raise ConfigError(msg)
    if not (np.isfinite(speed_mps) and 0.0 <= speed_mps <= 2.0):
        msg = f"rig speed must be within 0..2 m/s, got {speed_mps}"
        raise ConfigError(msg)
    if not (np.isfinite(baseline_m) and baseline_m > 0.0):
        msg = f"stereo baseline must be > 0 m, got {baseline_m}"
        raise ConfigError(msg)
    if jpeg_quality is not None and not 1 <= jpeg_quality <= 100:
        msg = f"JPEG quality must be within 1..100, got {jpeg_quality}"
        raise ConfigError(msg)


def stereo_sequence(family: str, *, seconds: float, seed: int, rate_hz: float = 10.0,
                    size: tuple[int, int] = (640, 480), speed_mps: float = 0.2, static: bool = False,
                    baseline_m: float = DEFAULT_BASELINE_M, jpeg_quality: int | None = 90,
                    seabed_texels: int = DEFAULT_SEABED_TEXELS, path: str = "lane",
                    altitudes_m: Sequence[float] | None = None) -> StereoSequence:
    """A stereo sequence of ``family``, rendered lazily.

    By default the rig glides in a straight line (with attitude wobble and heave, as a
    small ROV does) through the centre of the seabed at the scene's safe altitude, so
    neither camera meets a rock; ``static`` holds it at the first pose while the waves
    move, the setting of the paper's Fig. 2.7 experiment (same pose, frames seconds
    apart). Another ``path``, or a lane at given ``altitudes_m``, is planned by
    :func:`~caustic_ros.synth.paths.plan_dive`: a nadir camera, water and seabed sized
    for the path, every altitude clear of rock, the path centred on the seabed tile
    (``seabed_texels`` then does not apply). Over the evaluation-only families
    (:data:`~caustic_ros.synth.seabed.EVALUATION_FAMILIES`, whose one strong object lies
    at the tile's centre) the lane's camera looks straight down too, so the object stays
    in view.

    Args:
        family: one of :data:`~caustic_ros.synth.seabed.KNOWN_FAMILIES`.
        seconds: duration; the sequence has ``floor(seconds * rate_hz) + 1`` frames, so a
            5 s sequence at 10 Hz ends with a frame at 5.0 s. Odometry figures need moving
            sequences of at least :data:`ODOMETRY_MIN_SECONDS`.
        seed: seed of scene, heading, wave phase and sensor noise; same arguments, same arrays.
        rate_hz: frame rate; stamps and wave time advance by ``1 / rate_hz``.
        size: ``(width, height)`` of each image; small sizes (160x120) render fast for tests.
        speed_mps: forward speed of the rig (ignored when ``static``).
        static: keep the pose of frame 0 for every frame.
        baseline_m: distance between the optical centres; the right camera sits this far
            along the left camera's x axis (to its right).
        jpeg_quality: JPEG quality of both images, or None for lossless frames.
        seabed_texels: cells per side of the seabed raster of a lane at the scene's altitude;
            fewer build faster (the seabed is periodic, so a small one repeats within a frame).
        path: one of :data:`~caustic_ros.synth.paths.PATH_KINDS`.
        altitudes_m: the altitudes the path holds in turn (a lane: one); None for the
            scene's own (a lane) or the path's defaults.

    Returns:
        The sequence; nothing is rendered yet.

    Raises:
        ConfigError: unknown family or path, non-positive rate, negative duration, a frame
            under 16x16 px, a speed outside 0..2 m/s, a non-positive baseline, a bad JPEG
            quality or altitudes the path cannot fly.
    """
    _check_arguments(family, seconds, rate_hz, size, speed_mps, baseline_m, jpeg_quality, path)
    family_index = KNOWN_FAMILIES.index(family)
    layout = np.random.default_rng([seed, family_index, _LAYOUT_SALT])
    width, height = size
    camera = PinholeCamera.from_fov(width, height, horizontal_fov_deg=DEFAULT_FOV_DEG, distortion=DEFAULT_DISTORTION)
    rig = StereoRig(left=camera, right=camera, baseline_m=baseline_m)
    frame_count = int(np.floor(seconds * rate_hz + 1e-9)) + 1
    if path != "lane" or altitudes_m is not None:
        dive = plan_dive(family, path, seed=seed, seconds=(frame_count - 1) / rate_hz,
                         speed_mps=0.0 if static else speed_mps, altitudes_m=altitudes_m,
                         horizontal_fov_deg=DEFAULT_FOV_DEG, aspect=height / width)
        return StereoSequence(family=family, seed=seed, scene=dive.scene, rig=rig, trajectory=dive.path,
                              rate_hz=rate_hz, frame_count=frame_count, static=static,
                              wave_start_s=float(layout.uniform(0.0, 600.0)), jpeg_quality=jpeg_quality, path=path)
    scene = evaluation_scene_config(family, np.random.default_rng([seed, family_index, _SCENE_SALT]),
                                    depth_range_m=DEPTH_RANGE_M, seabed_texels=seabed_texels,
                                    camera_tilt_deg=0.0 if family in EVALUATION_FAMILIES else None)
    speed = 0.0 if static else speed_mps
    heading = float(layout.uniform(0.0, 2.0 * np.pi))
    # Centre the path on the seabed so the whole dive stays over the rendered tile's middle.
    travel = speed * (frame_count - 1) / rate_hz
    centre = scene.seabed.size_m / 2.0
    start = (centre - 0.5 * travel * np.cos(heading), centre - 0.5 * travel * np.sin(heading))
    # 3 cm below the safe altitude leaves room for the heave without touching rock tops,
    # as the dive bags do.
    trajectory = Trajectory(start_xy=start, altitude_m=safe_altitude(scene) - 0.03, heading_rad=heading,
                            speed_mps=speed, wobble_rad=0.0 if static else 0.03, heave_m=0.0 if static else 0.02,
                            camera_tilt_rad=float(np.deg2rad(scene.camera_tilt_deg)),
                            seed=int(layout.integers(0, 2**31 - 1)))
    # Wave phases differ between seeds: frame 0 of two sequences never shares a caustic network.
    wave_start = float(layout.uniform(0.0, 600.0))
    return StereoSequence(family=family, seed=seed, scene=scene, rig=rig, trajectory=trajectory, rate_hz=rate_hz,
                          frame_count=frame_count, static=static, wave_start_s=wave_start, jpeg_quality=jpeg_quality)


def render_stereo_sequence(family: str, *, seconds: float, seed: int, rate_hz: float = 10.0,
                           size: tuple[int, int] = (640, 480), speed_mps: float = 0.2, static: bool = False,
                           baseline_m: float = DEFAULT_BASELINE_M, jpeg_quality: int | None = 90,
                           seabed_texels: int = DEFAULT_SEABED_TEXELS, path: str = "lane",
                           altitudes_m: Sequence[float] | None = None) -> Iterator[StereoSample]:
    """Yield the samples of :func:`stereo_sequence` one by one, rendering each when it is asked for.

    Takes the arguments of :func:`stereo_sequence` and raises what it raises, at the call
    (before the first frame is asked for).
    """
    sequence = stereo_sequence(family, seconds=seconds, seed=seed, rate_hz=rate_hz, size=size, speed_mps=speed_mps,
                               static=static, baseline_m=baseline_m, jpeg_quality=jpeg_quality,
                               seabed_texels=seabed_texels, path=path, altitudes_m=altitudes_m)
    return iter(sequence)
