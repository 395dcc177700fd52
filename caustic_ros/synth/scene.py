"""Scene configurations: one frozen record holds everything a render needs but the camera.

:func:`sample_scene_config` draws a plausible shallow-water scene of a family: depth
0.5-3 m, sun, sea state, water optics and a camera altitude; it draws from the training
world's families only. :func:`evaluation_scene_config` draws the same way from those and
the evaluation-only stress families too, and can size the seabed for a given flight. Caustics in nature are
strongest where the depth is near the focal distance of the dominant surface waves, so
the sampler ties the wave band to the depth: shallow scenes get short, focused waves
(fine, sharp networks), deep ones long waves (broad cells, blurred by the sun's disc).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection
from dataclasses import dataclass, field

import numpy as np

from caustic_ros.errors import ConfigError
from caustic_ros.synth.caustics import SunDirection
from caustic_ros.synth.seabed import KNOWN_FAMILIES, SCENE_FAMILIES, SeabedSpec
from caustic_ros.synth.waves import WaveConfig, cox_munk_mean_square_slope


@dataclass(frozen=True)
class WaterOptics:
    """Per-channel optics of the water column, BGR order.

    Attributes:
        attenuation_bgr: beam attenuation coefficients in 1/m (light lost per metre of path).
        veiling_light_bgr: radiance of an infinitely long water path (backscatter), relative
            to the calm-surface sun irradiance on a white seabed.
        ambient_fraction: diffuse skylight relative to direct sunlight at the seabed.
    """

    attenuation_bgr: tuple[float, float, float] = (0.12, 0.08, 0.45)
    veiling_light_bgr: tuple[float, float, float] = (0.30, 0.26, 0.06)
    ambient_fraction: float = 0.35


@dataclass(frozen=True)
class SensorModel:
    """Camera response and noise.

    Attributes:
        exposure_target: mean display value (0..1) the calm scene is exposed to.
        read_noise: standard deviation of additive noise, in display units (0..1).
        shot_noise: signal-dependent noise: sigma^2 = read^2 + shot^2 * value.
        vignetting: relative fall-off at the image corners.
    """

    exposure_target: float = 0.42
    read_noise: float = 0.006
    shot_noise: float = 0.012
    vignetting: float = 0.2


@dataclass(frozen=True)
class SceneConfig:
    """A complete scene: seabed, sun, waves, water and sensor (the camera is separate).

    Attributes:
        family: one of :data:`~caustic_ros.synth.seabed.SCENE_FAMILIES`.
        seed: seed the scene was drawn from (also seeds seabed and waves).
        water_depth_m: depth of the mean seabed plane below the mean surface.
        sun: sun elevation and azimuth.
        waves: sea state and surface tile.
        seabed: seabed family, seed and raster.
        water: water optics.
        sensor: camera response and noise.
        caustic_bins: cells per side of the caustic tile.
        camera_altitude_m: nominal camera height above the mean seabed.
        camera_tilt_deg: nominal forward tilt of the camera from nadir.
    """

    family: str
    seed: int
    water_depth_m: float
    sun: SunDirection
    waves: WaveConfig
    seabed: SeabedSpec
    water: WaterOptics = field(default_factory=WaterOptics)
    sensor: SensorModel = field(default_factory=SensorModel)
    caustic_bins: int = 512
    camera_altitude_m: float = 1.0
    camera_tilt_deg: float = 0.0

    def __post_init__(self) -> None:
        if not 0.2 <= self.water_depth_m <= 30.0:
            msg = f"water depth {self.water_depth_m} m is outside 0.2..30 m"
            raise ConfigError(msg)
        if not 0.1 <= self.camera_altitude_m < self.water_depth_m:
            msg = (f"camera altitude {self.camera_altitude_m} m must be at least 0.1 m and below the "
                   f"surface at {self.water_depth_m} m")
            raise ConfigError(msg)


def _check_family(family: str, known: tuple[str, ...] = SCENE_FAMILIES) -> None:
    if family not in known:
        msg = f"unknown scene family {family!r}; known: {', '.join(known)}"
        raise ConfigError(msg)


def sample_scene_config(family: str, rng: np.random.Generator, *, depth_range_m: tuple[float, float] = (0.5, 3.0),
                        seabed_texels: int = 512) -> SceneConfig:
    """Draw a random shallow-water scene of ``family``.

    Args:
        family: one of :data:`~caustic_ros.synth.seabed.SCENE_FAMILIES`.
        rng: random source; the same generator state gives the same config.
        depth_range_m: range of the water depth over the mean seabed.
        seabed_texels: cells per side of the seabed raster; its texel size follows the
            camera altitude so the seabed is as sharp as the image.

    Returns:
        The scene config.

    Raises:
        ConfigError: unknown family (the evaluation-only ones included) or a depth range
            outside 0.3..30 m.
    """
    _check_family(family)
    return _draw_scene(family, rng, depth_range_m, seabed_texels)


def evaluation_scene_config(family: str, rng: np.random.Generator, *,
                            depth_range_m: tuple[float, float] = (0.5, 3.0), seabed_texels: int = 512,
                            seabed_texel_m: float | None = None, camera_tilt_deg: float | None = None) -> SceneConfig:
    """Draw a scene as :func:`sample_scene_config` does, from any family evaluation renders.

    The same generator state gives the same scene as :func:`sample_scene_config` for a
    training family; the stress families of
    :data:`~caustic_ros.synth.seabed.EVALUATION_FAMILIES` are drawn only here.

    Args:
        family: one of :data:`~caustic_ros.synth.seabed.KNOWN_FAMILIES`.
        rng: random source.
        depth_range_m: range of the water depth over the mean seabed.
        seabed_texels: cells per side of the seabed raster.
        seabed_texel_m: side of a seabed cell; None to follow the drawn camera altitude.
            A flight over a range of altitudes needs cells as fine as its lowest one.
        camera_tilt_deg: forward tilt of the camera from nadir; None to draw it (0-20 degrees).

    Raises:
        ConfigError: unknown family, a depth range outside 0.3..30 m or a non-positive cell.
    """
    _check_family(family, KNOWN_FAMILIES)
    config = _draw_scene(family, rng, depth_range_m, seabed_texels)
    replace: dict[str, object] = {}
    if seabed_texel_m is not None:
        if not seabed_texel_m > 0.0:
            msg = f"seabed cells must be > 0 m, got {seabed_texel_m}"
            raise ConfigError(msg)
        replace["seabed"] = dataclasses.replace(config.seabed, texel_m=float(seabed_texel_m))
    if camera_tilt_deg is not None:
        replace["camera_tilt_deg"] = float(camera_tilt_deg)
    return dataclasses.replace(config, **replace) if replace else config


def _draw_scene(family: str, rng: np.random.Generator, depth_range_m: tuple[float, float],
                seabed_texels: int) -> SceneConfig:
    low, high = depth_range_m
    if not 0.3 <= low <= high <= 30.0:
        msg = f"depth range {depth_range_m} must lie within 0.3..30 m and be increasing"
        raise ConfigError(msg)
    seed = int(rng.integers(0, 2**31 - 1))
    depth = float(np.exp(rng.uniform(np.log(low), np.log(high))))
    # The camera hangs 0.15-0.6 m below the surface (snorkeller, tripod, small ROV).
    altitude = float(np.clip(depth - rng.uniform(0.15, min(0.6, 0.5 * depth)), 0.25, depth - 0.1))
    sun = SunDirection(elevation_deg=float(rng.uniform(35.0, 85.0)), azimuth_deg=float(rng.uniform(0, 360)))
    wind_speed = float(rng.uniform(1.0, 6.0))
    peak_wavelength = depth * float(rng.uniform(0.25, 0.5))
    # The tile's share of the Cox-Munk slope variance, chosen so that at a moderate breeze
    # (3.5 m/s) the band focuses near the seabed (RMS slope ~ 0.23 wavelength / depth);
    # the wind then scales the amplitude: calmer = softer, windier = busier networks.
    band_slope = 0.23 * peak_wavelength / depth * float(np.exp(rng.uniform(np.log(0.8), np.log(1.25))))
    slope_scale = band_slope**2 / cox_munk_mean_square_slope(3.5)
    waves = WaveConfig(wind_speed_mps=wind_speed, wind_direction_rad=float(rng.uniform(0, 2 * np.pi)),
                       directional_spread=float(rng.uniform(1.0, 8.0)), peak_wavelength_m=peak_wavelength,
                       capillary_cutoff_m=peak_wavelength / float(rng.uniform(2.5, 4.0)),
                       slope_scale=slope_scale,
                       water_depth_m=depth, tile_size_m=4.0 * peak_wavelength, grid_samples=256, seed=seed)
    pixel_footprint = altitude * 0.0028  # a 512-pixel-wide, 70-degree camera at nadir
    texel = float(np.clip(1.3 * pixel_footprint, 0.0015, 0.008))
    turbidity = float(rng.uniform(0.7, 1.8))
    water = WaterOptics(
        attenuation_bgr=(0.10 * turbidity * rng.uniform(0.8, 1.3), 0.07 * turbidity * rng.uniform(0.8, 1.3),
                         0.42 * rng.uniform(0.85, 1.25)),
        veiling_light_bgr=(0.28 * rng.uniform(0.8, 1.2), 0.26 * rng.uniform(0.8, 1.2), 0.05 * rng.uniform(0.6, 1.4)),
        ambient_fraction=float(rng.uniform(0.2, 0.5)))
    sensor = SensorModel(exposure_target=float(rng.uniform(0.33, 0.5)), read_noise=float(rng.uniform(0.003, 0.01)),
                         shot_noise=float(rng.uniform(0.005, 0.02)), vignetting=float(rng.uniform(0.05, 0.3)))
    return SceneConfig(family=family, seed=seed, water_depth_m=depth, sun=sun, waves=waves,
                       seabed=SeabedSpec(family=family, seed=seed, texel_m=texel, texels=seabed_texels),
                       water=water, sensor=sensor, caustic_bins=512, camera_altitude_m=altitude,
                       camera_tilt_deg=float(rng.uniform(0.0, 20.0)))


#: What :func:`widened_scene` can change, each towards what real dive footage shows.
WIDENING_FACTORS: tuple[str, ...] = ("oblique", "deep", "overexposed", "vignetting", "shade", "natural_texture")
#: The factors light-field training widens by unless told otherwise. Only shade: without it
#: the network takes sunlit patches for caustic light; the others lowered the held-out
#: scores or did not move them (the shipped model's card has the figures). Evaluation's
#: widened world keeps them all, as the broadest test.
TRAINING_WIDENING: tuple[str, ...] = ("shade",)


def parse_widening(text: str) -> frozenset[str]:
    """Widening factors from a comma-separated list, ``all`` or ``none``.

    Raises:
        ConfigError: an unknown factor.
    """
    text = text.strip()
    if text == "all":
        return frozenset(WIDENING_FACTORS)
    if text in ("none", ""):
        return frozenset()
    factors = frozenset(part.strip() for part in text.split(",") if part.strip())
    unknown = sorted(factors - set(WIDENING_FACTORS))
    if unknown:
        msg = f"unknown widening factor {', '.join(unknown)}; known: {', '.join(WIDENING_FACTORS)}, all, none"
        raise ConfigError(msg)
    return factors


def widened_scene(config: SceneConfig, rng: np.random.Generator,
                  factors: Collection[str] = WIDENING_FACTORS) -> tuple[SceneConfig, int | None]:
    """``config`` moved towards what real dive footage shows, and a shade seed (or None).

    One draw each, per scene: a third of the scenes are seen obliquely (30-65 degrees from
    nadir, the water column and its veiling light in the upper frame); a quarter lie in
    deeper water (3-6 m, the camera as high above the seabed as before: the same waves give
    softer, fainter caustics); a quarter are over-exposed (caustic cores clip); vignetting
    spans 0.05-0.6; half have patches of shade on the seabed (no direct sun there, so no
    caustics, next to sunlit sand); and half wear the texture of real seabeds over their
    procedural one (:attr:`SeabedSpec.natural_texture`).

    Every draw is made whichever ``factors`` are on, so leaving one out changes only what
    it changes: the same scenes, frame for frame, otherwise.
    """
    unknown = set(factors) - set(WIDENING_FACTORS)
    if unknown:
        msg = f"unknown widening factor {', '.join(sorted(unknown))}"
        raise ConfigError(msg)
    replace: dict[str, object] = {}
    oblique, tilt = rng.random() < 1.0 / 3.0, float(rng.uniform(30.0, 65.0))
    if oblique and "oblique" in factors:
        replace["camera_tilt_deg"] = tilt
    deep, deeper = rng.random() < 0.25, float(rng.uniform(3.0, 6.0))
    if deep and "deep" in factors:
        # The camera keeps its height above the seabed: the seabed raster and the caustic tile
        # were sized for it, and a camera raised with the surface would see them repeat.
        replace["water_depth_m"] = max(deeper, config.camera_altitude_m + 0.3)
    sensor = config.sensor
    vignetting = float(rng.uniform(0.05, 0.6))
    if "vignetting" in factors:
        sensor = dataclasses.replace(sensor, vignetting=vignetting)
    overexposed, exposure = rng.random() < 0.25, float(rng.uniform(0.55, 0.75))
    if overexposed and "overexposed" in factors:
        sensor = dataclasses.replace(sensor, exposure_target=exposure)
    replace["sensor"] = sensor
    shaded, shade_seed = rng.random() < 0.5, int(rng.integers(2**31))
    natural = rng.random() < 0.5
    if natural and "natural_texture" in factors:
        replace["seabed"] = dataclasses.replace(config.seabed, natural_texture=True)
    return dataclasses.replace(config, **replace), (shade_seed if shaded and "shade" in factors else None)
