"""Render a camera frame of the synthetic caustic world, with its caustic-free reference,
ground-truth mask, depth and bright-object label.

Per pixel: cast the camera ray to the seabed height map (fixed-point iterations), look
up albedo, normal and the caustic irradiance at the seabed point (the field lives on the
seabed, offset along the refracted sun direction), shade (Lambertian sun + diffuse sky,
both attenuated on the way down), then apply the water between seabed and camera
(per-channel attenuation and veiling light, which give the blue-green cast that grows
with range), expose, add vignetting and sensor noise, quantise, optionally JPEG.

The reference is the same frame under a calm surface (relative irradiance 1 everywhere),
with its own sensor noise, like the paper's shaded reference captures (Sec. 3).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from caustic_ros.errors import GeometryError, ImageEncodingError
from caustic_ros.synth.camera import PinholeCamera, Trajectory, camera_pose, pixel_rays
from caustic_ros.synth.caustics import CausticField, caustic_field
from caustic_ros.synth.ground_truth import caustic_ground_truth
from caustic_ros.synth.scene import SceneConfig
from caustic_ros.synth.seabed import Seabed, SeabedSpec, build_seabed
from caustic_ros.synth.waves import surface_at

_GAMMA = 1.0 / 2.2
#: Water path of a ray that meets no seabed (above the horizon): long enough to leave only veiling light.
_OPEN_WATER_PATH_M = 1000.0
_RAYCAST_ITERATIONS = 6


@dataclass(frozen=True)
class SynthFrame:
    """One rendered frame and its ground truth.

    Attributes:
        image: ``(H, W, 3) uint8`` BGR frame with caustics.
        reference: ``(H, W, 3) uint8`` BGR frame of the same pose under a calm surface.
        mask: ``(H, W) uint8`` ground truth, 255 = caustic (paper Sec. 3 procedure).
        depth: ``(H, W) float32`` metres along the optical axis to the seabed.
        pose: ``(4, 4) float64`` world_T_camera.
        K: ``(3, 3) float64`` intrinsic matrix.
        camera: the camera model (intrinsics and distortion).
        bright_object_mask: ``(H, W) bool``, True on white stones, shells and targets.
        irradiance: ``(H, W) float32`` green-channel seabed irradiance relative to a calm
            surface (1 = no caustic effect), the physical quantity behind the mask.
        gain: ``(H, W) float32`` the caustic gain of the light the camera sees: linear
            luminance of the frame over that of the calm frame, before noise (1 = calm; sky
            light, shade and the water column between seabed and camera dilute the sun's
            ``irradiance``), the field :mod:`caustic_ros.core.light_field` divides out.
        family: scene family.
        time_s: wave time of the frame.
    """

    image: np.ndarray
    reference: np.ndarray
    mask: np.ndarray
    depth: np.ndarray
    pose: np.ndarray
    K: np.ndarray  # noqa: N815 - the conventional name of the intrinsic matrix
    camera: PinholeCamera
    bright_object_mask: np.ndarray
    irradiance: np.ndarray
    gain: np.ndarray
    family: str
    time_s: float

    @property
    def unlit_bright_objects(self) -> np.ndarray:
        """``(H, W) bool``: bright-object pixels on which no caustic falls, the pixels that a
        caustic segmenter must leave unflagged.

        Both the mask and the light decide: a caustic line across a white stone often
        saturates the image, so the difference to the reference, and with it the mask,
        misses light that does fall there. Only pixels that receive no more sunlight than
        under a calm surface count.
        """
        return self.bright_object_mask & (self.mask == 0) & (self.irradiance <= 1.0)


@lru_cache(maxsize=4)
def cached_seabed(spec: SeabedSpec) -> Seabed:
    """The seabed of ``spec``, built once per spec (building takes 0.1-0.5 s)."""
    return build_seabed(spec)


@lru_cache(maxsize=8)
def _relief_range(spec: SeabedSpec) -> tuple[float, float]:
    low, high = np.percentile(cached_seabed(spec).height_m, [0.5, 99.5])
    return float(low), float(high)


def caustic_depth_levels(config: SceneConfig) -> tuple[float, ...]:
    """Depths at which the caustic field is computed: the seabed's relief, sampled finely enough
    that blending neighbouring levels stays sharp (about 8 % of the depth apart)."""
    low, high = _relief_range(config.seabed)
    shallowest = max(config.water_depth_m - float(high), 0.05)
    deepest = max(config.water_depth_m - float(low), shallowest + 1e-3)
    spacing = max(0.08 * config.water_depth_m, 0.03)
    count = int(np.clip(np.ceil((deepest - shallowest) / spacing) + 1, 2, 5))
    return tuple(float(d) for d in np.linspace(shallowest, deepest, count))


@lru_cache(maxsize=2)
def cached_caustic_field(config: SceneConfig, time_s: float) -> CausticField:
    """The caustic field of ``config`` at ``time_s``; a stereo pair shares it."""
    surface = surface_at(config.waves, time_s)
    return caustic_field(surface, config.sun, caustic_depth_levels(config), bins=config.caustic_bins)


def safe_altitude(config: SceneConfig) -> float:
    """The scene's nominal camera altitude, raised to clear the highest rock by 0.15 m
    where the water allows (never closer than 5 cm to the surface)."""
    highest = float(cached_seabed(config.seabed).height_m.max())
    return float(min(max(config.camera_altitude_m, highest + 0.15), config.water_depth_m - 0.05))


def nominal_pose(config: SceneConfig, *, x_m: float | None = None, y_m: float | None = None,
                 heading_rad: float = 0.0) -> np.ndarray:
    """``(4, 4)`` world_T_camera at the scene's (safe) altitude and tilt, over the seabed centre by default."""
    centre = config.seabed.size_m / 2.0
    position = np.array([centre if x_m is None else x_m, centre if y_m is None else y_m, safe_altitude(config)])
    return camera_pose(position, heading_rad=heading_rad, camera_tilt_rad=np.deg2rad(config.camera_tilt_deg))


def sample_trajectory(config: SceneConfig, rng: np.random.Generator, *, hovering_probability: float = 1.0 / 6.0,
                      speed_range_mps: tuple[float, float] = (0.05, 0.5)) -> Trajectory:
    """A random glide over ``config``'s seabed (or, now and then, a hover): start, heading,
    speed, attitude wobble and heave drawn from ``rng``, at the scene's safe altitude."""
    hovering = rng.random() < hovering_probability
    return Trajectory(
        start_xy=(float(rng.uniform(0, config.seabed.size_m)), float(rng.uniform(0, config.seabed.size_m))),
        altitude_m=safe_altitude(config) - 0.03, heading_rad=float(rng.uniform(0, 2 * np.pi)),
        speed_mps=0.0 if hovering else float(rng.uniform(*speed_range_mps)),
        wobble_rad=float(rng.uniform(0.002, 0.05)), heave_m=float(rng.uniform(0.0, 0.03)),
        camera_tilt_rad=float(np.deg2rad(config.camera_tilt_deg)), seed=int(rng.integers(2**31)))


@dataclass(frozen=True)
class _SeabedHits:
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    depth_along_axis: np.ndarray
    path_length: np.ndarray


def _texel_maps(x: np.ndarray, y: np.ndarray, texel_m: float) -> tuple[np.ndarray, np.ndarray]:
    # Cell [i, j] is centred on ((j + 0.5), (i + 0.5)) * texel; remap samples on cell centres.
    return (x / texel_m - 0.5).astype(np.float32), (y / texel_m - 0.5).astype(np.float32)


def _sample(texture: np.ndarray, u: np.ndarray, v: np.ndarray, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    return cv2.remap(texture, u, v, interpolation, borderMode=cv2.BORDER_WRAP)


def _cast_rays(seabed: Seabed, rays_world: np.ndarray, centre: np.ndarray) -> _SeabedHits:
    """Intersect rays ``centre + t * ray`` with ``z = height(x, y)`` by damped fixed-point iteration."""
    down = np.minimum(rays_world[..., 2], -0.05)
    ray_x, ray_y = rays_world[..., 0], rays_world[..., 1]
    t = (centre[2] / -down).astype(np.float32)
    for iteration in range(_RAYCAST_ITERATIONS):
        x = centre[0] + t * ray_x
        y = centre[1] + t * ray_y
        u, v = _texel_maps(x, y, seabed.texel_m)
        height = _sample(seabed.height_m, u, v)
        target = (centre[2] - height) / -down
        # Undamped steps converge fast on gentle relief; damping the later ones keeps
        # grazing rays on steep boulder flanks from oscillating.
        t = target if iteration < 2 else (0.5 * t + 0.5 * target)
    x = centre[0] + t * ray_x
    y = centre[1] + t * ray_y
    z = centre[2] + t * rays_world[..., 2]
    # Rays at or above the horizon meet no seabed: an endless water path, all veiling light.
    path_length = np.where(rays_world[..., 2] > -0.05, np.float32(_OPEN_WATER_PATH_M),
                           t * np.linalg.norm(rays_world, axis=-1)).astype(np.float32)
    return _SeabedHits(x=x, y=y, z=z, depth_along_axis=t, path_length=path_length)


@lru_cache(maxsize=8)
def _shade_texture(seed: int, size_m: float, texel_m: float) -> np.ndarray:
    """Sun and shade patches on the seabed, 0 (full shade) .. 1 (full sun), tiling ``size_m``.

    Smooth blobs a few decimetres to metres wide with soft edges: the shadows of a hull,
    kelp, a pier or a ledge that the caustic light cannot reach, and the sunlit sand between.
    """
    rng = np.random.default_rng([seed, 0x5ADE])
    texels = max(16, int(round(size_m / texel_m)))
    cells = int(rng.integers(3, 9))
    noise = rng.standard_normal((cells, cells)).astype(np.float32)
    tiled = np.tile(noise, (3, 3))
    big = cv2.resize(tiled, (3 * texels, 3 * texels), interpolation=cv2.INTER_CUBIC)[texels:2 * texels, texels:2 * texels]
    level = float(rng.uniform(-0.6, 0.6))
    softness = float(rng.uniform(0.08, 0.4))
    return (1.0 / (1.0 + np.exp(-(big - level) / softness))).astype(np.float32)


def _vignette(camera: PinholeCamera, strength: float) -> np.ndarray:
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float32), np.arange(camera.height, dtype=np.float32))
    r2 = ((u - camera.cx) / (camera.width / 2)) ** 2 + ((v - camera.cy) / (camera.height / 2)) ** 2
    return (1.0 - strength * r2 / 2.0).astype(np.float32)[..., None]


_TONE_LEVELS = 4096
# Display value (gamma-encoded) of each of _TONE_LEVELS linear intensities in 0..1.
_DISPLAY_LUT = (np.linspace(0.0, 1.0, _TONE_LEVELS, dtype=np.float64) ** _GAMMA).astype(np.float32)


def _to_uint8(linear: np.ndarray, rng: np.random.Generator, read_noise: float, shot_noise: float) -> np.ndarray:
    """Gamma-encode, add Poisson-Gaussian sensor noise (in display units) and quantise."""
    # A look-up table on 12-bit linear values does the gamma and the noise level at once;
    # 12 bits is finer than any 8-bit output step.
    index = (np.clip(linear, 0.0, 1.0) * np.float32(_TONE_LEVELS - 1) + np.float32(0.5)).astype(np.int16)
    display = _DISPLAY_LUT[index]
    sigma_lut = np.sqrt(np.float32(read_noise**2) + np.float32(shot_noise**2) * _DISPLAY_LUT)
    noisy = display + sigma_lut[index] * rng.standard_normal(display.shape, dtype=np.float32)
    return (np.clip(noisy, 0.0, 1.0) * np.float32(255.0) + np.float32(0.5)).astype(np.uint8)


def _jpeg_round_trip(image: np.ndarray, quality: int) -> np.ndarray:
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 BGR image
        msg = "JPEG encoding failed"
        raise ImageEncodingError(msg)
    return cv2.imdecode(encoded, cv2.IMREAD_COLOR)


def render_frame(config: SceneConfig, *, time_s: float, camera: PinholeCamera, pose: np.ndarray | None = None,
                 seed: int = 0, calm_surface: bool = False, jpeg_quality: int | None = None,
                 shade_seed: int | None = None) -> SynthFrame:
    """Render one frame of ``config`` seen by ``camera`` at ``pose`` and wave time ``time_s``.

    Args:
        config: the scene.
        time_s: wave time; caustics move with it.
        camera: intrinsics, distortion and image size.
        pose: ``(4, 4)`` world_T_camera; default :func:`nominal_pose` of the scene.
        seed: seed of the sensor noise; same inputs and seed give identical arrays.
        calm_surface: render the image under a calm surface too (no caustics at all).
        jpeg_quality: if given, both image and reference go through JPEG at this quality
            before the mask is made (as camera JPEGs would).
        shade_seed: if given, patches of shade (no direct sun, so no caustics either) lie on
            the seabed, the same for every frame of the scene with this seed.

    Returns:
        The frame with image, reference, mask, depth, pose, intrinsics and labels.

    Raises:
        GeometryError: the pose is not a 4x4 rigid transform or the camera is out of the water.
    """
    pose = nominal_pose(config) if pose is None else np.asarray(pose, dtype=np.float64)
    if pose.shape != (4, 4) or not np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-6):
        msg = f"pose must be a 4x4 rigid world_T_camera transform, got shape {pose.shape}"
        raise GeometryError(msg)
    if not 0.05 <= pose[2, 3] < config.water_depth_m:
        msg = f"camera height {pose[2, 3]:.2f} m must be between the seabed and the surface ({config.water_depth_m} m)"
        raise GeometryError(msg)
    seabed = cached_seabed(config.seabed)
    rays_world = pixel_rays(camera) @ pose[:3, :3].T.astype(np.float32)
    hits = _cast_rays(seabed, rays_world, pose[:3, 3])
    u, v = _texel_maps(hits.x, hits.y, seabed.texel_m)
    albedo = _sample(seabed.albedo, u, v)
    detail_u, detail_v = _texel_maps(hits.x, hits.y, seabed.detail_texel_m)
    albedo *= _sample(seabed.detail, detail_u, detail_v)[..., None]
    normal = _sample(seabed.normal, u, v)
    bright = _sample(seabed.bright_object, u, v, cv2.INTER_NEAREST).astype(bool)
    local_depth = np.maximum(config.water_depth_m - hits.z, 0.0).astype(np.float32)

    field = cached_caustic_field(config, float(time_s))
    to_sun = -field.underwater_sun.astype(np.float32)
    cos_sun = np.maximum(normal @ to_sun, 0.0) / to_sun[2]
    if shade_seed is not None:
        shade = _shade_texture(int(shade_seed), float(config.seabed.size_m), float(seabed.texel_m))
        cos_sun = cos_sun * _sample(shade, u, v)
    sky = config.water.ambient_fraction * (0.5 + 0.5 * normal[..., 2])
    attenuation = np.asarray(config.water.attenuation_bgr, np.float32)
    depth_3 = local_depth[..., None]
    sun_down = np.exp(-attenuation * depth_3 / to_sun[2])
    sky_down = np.exp(-attenuation * depth_3 * 1.2)
    transmission = np.exp(-attenuation * hits.path_length[..., None])
    camera_depth = config.water_depth_m - pose[2, 3]
    veiling = (np.asarray(config.water.veiling_light_bgr, np.float32)
               * np.exp(-attenuation * np.float32(camera_depth)))
    vignette = _vignette(camera, config.sensor.vignetting)

    def radiance(irradiance: np.ndarray | float) -> np.ndarray:
        seabed_light = albedo * (sun_down * (cos_sun[..., None] * irradiance) + sky_down * sky[..., None])
        return (seabed_light * transmission + veiling * (1.0 - transmission)) * vignette

    reference_linear = radiance(1.0)
    # One exposure for both images, from the calm one: caustics then brighten and darken
    # the frame the way they would with a camera on fixed exposure.
    exposure = config.sensor.exposure_target ** (1.0 / _GAMMA) / max(float(reference_linear.mean()), 1e-6)
    if calm_surface:
        irradiance = np.ones(local_depth.shape + (3,), np.float32)
    else:
        # A pixel sees a seabed patch of about its range / fx, stretched by the grazing angle.
        grazing = np.maximum(-rays_world[..., 2] / np.linalg.norm(rays_world, axis=-1), np.float32(0.1))
        footprint = hits.path_length / np.float32(camera.fx) / grazing / np.float32(field.texel_m)
        irradiance = field.sample(hits.x, hits.y, local_depth, footprint_texels=footprint)
    image_linear = radiance(irradiance)
    luma = np.asarray([0.114, 0.587, 0.299], np.float32)
    gain = (image_linear @ luma) / np.maximum(reference_linear @ luma, np.float32(1e-9))
    rng = np.random.default_rng([seed, config.seed, int(round(time_s * 1e6)) % (2**32)])
    image = _to_uint8(image_linear * exposure, rng, config.sensor.read_noise, config.sensor.shot_noise)
    reference = _to_uint8(reference_linear * exposure, rng, config.sensor.read_noise, config.sensor.shot_noise)
    if jpeg_quality is not None:
        image = _jpeg_round_trip(image, jpeg_quality)
        reference = _jpeg_round_trip(reference, jpeg_quality)
    truth = caustic_ground_truth(image, reference)
    return SynthFrame(image=image, reference=reference, mask=truth.mask, depth=hits.depth_along_axis.astype(np.float32),
                      pose=pose, K=camera.K, camera=camera, bright_object_mask=bright,
                      irradiance=irradiance[..., 1].astype(np.float32), gain=gain.astype(np.float32),
                      family=config.family, time_s=float(time_s))
