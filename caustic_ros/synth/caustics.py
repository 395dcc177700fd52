"""Sunlight refracted by the wavy surface and focused on the seabed: the caustic field.

Every surface sample sends one sun ray into the water, bent by Snell's law at the local
surface normal with a per-channel refractive index (dispersion makes the red, green and
blue networks land slightly apart: the coloured fringes at caustic borders). The ray is
followed to a horizontal plane at a given water depth and its power is splatted onto a
periodic grid there (a one-texel box footprint). Every ray carries the same power (the sun's
flux through a horizontal patch of surface; Fresnel transmission varies by ~1 % over the
slopes involved and is left out), so the splatted field has mean exactly 1: it is the
irradiance relative to a calm surface. The field is then blurred by the sun's disc, whose
footprint grows with the path length, so deep caustics are broader and softer.

The field is computed on a few depth levels spanning the seabed relief and stored in
coordinates shifted by the calm-water refraction of the green sun ray, so a seabed point
at depth ``d`` finds its irradiance at ``(X, Y) - d * chief_offset`` of the level tiles.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from caustic_ros.errors import ConfigError
from caustic_ros.synth.waves import SurfaceSlopes

#: Refractive index of sea water per channel in BGR order (blue 1.340, green 1.335, red 1.331).
WATER_INDEX_BGR: tuple[float, float, float] = (1.340, 1.335, 1.331)
#: Angular diameter of the sun's disc.
SUN_ANGULAR_DIAMETER_DEG = 0.53
#: Pixel footprints (in tile cells) above which :meth:`CausticField.sample` mip-maps: at
#: nadir views of 320-1280 px frames a pixel covers 0.5-2 cells, and those stay point-sampled.
MIP_START_TEXELS = 2.0


@dataclass(frozen=True)
class SunDirection:
    """The sun above the water.

    Attributes:
        elevation_deg: angle above the horizon, (0, 90].
        azimuth_deg: direction to the sun in the world frame, from +x towards +y.
    """

    elevation_deg: float = 60.0
    azimuth_deg: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 < self.elevation_deg <= 90.0:
            msg = f"sun elevation must be in (0, 90] degrees, got {self.elevation_deg}"
            raise ConfigError(msg)

    def incident_direction(self) -> np.ndarray:
        """``(3,)`` unit direction of sunlight travelling down, world frame (z up)."""
        el, az = np.deg2rad(self.elevation_deg), np.deg2rad(self.azimuth_deg)
        return -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def refract(incident: np.ndarray, normal: np.ndarray, index_ratio: float) -> np.ndarray:
    """Snell's law in vector form.

    Args:
        incident: ``(..., 3)`` unit directions of the incoming rays.
        normal: ``(..., 3)`` unit normals facing the incoming rays' side.
        index_ratio: ``n_from / n_to`` (1 / n_water for air to water).

    Returns:
        ``(..., 3)`` unit directions of the refracted rays (air to water never reflects totally).
    """
    cos_in = -np.sum(normal * incident, axis=-1, keepdims=True)
    cos_out = np.sqrt(np.maximum(1.0 - index_ratio**2 * (1.0 - cos_in**2), 0.0))
    return index_ratio * incident + (index_ratio * cos_in - cos_out) * normal


def calm_refracted_direction(sun: SunDirection, water_index: float = WATER_INDEX_BGR[1]) -> np.ndarray:
    """``(3,)`` direction of sunlight under a flat surface."""
    return refract(sun.incident_direction(), np.array([0.0, 0.0, 1.0]), 1.0 / water_index)


@dataclass(frozen=True)
class CausticField:
    """Relative seabed irradiance on a few depth levels, periodic in x and y.

    Attributes:
        tiles: ``(K, N, N, 3) float32`` irradiance per level, BGR, mean 1 per level.
        depths_m: ``(K,)`` increasing water depths of the levels.
        texel_m: side of one tile cell; the tile repeats every ``N * texel_m``.
        chief_offset: ``(2,)`` horizontal shift of the calm green sun ray per metre of depth.
        underwater_sun: ``(3,)`` calm refracted sun direction (travelling down), for shading.
    """

    tiles: np.ndarray
    depths_m: np.ndarray
    texel_m: float
    chief_offset: np.ndarray
    underwater_sun: np.ndarray
    #: Halved-resolution copies of ``tiles`` by mip level, made when first sampled.
    _mips: dict[int, np.ndarray] = dataclasses.field(default_factory=dict, compare=False, repr=False)

    def sample(self, x_m: np.ndarray, y_m: np.ndarray, depth_m: np.ndarray,
               footprint_texels: np.ndarray | None = None) -> np.ndarray:
        """Irradiance at seabed points.

        Args:
            x_m: ``(H, W) float32`` world x of the points.
            y_m: ``(H, W) float32`` world y.
            depth_m: ``(H, W) float32`` water depth above each point.
            footprint_texels: ``(H, W)`` the seabed width one pixel sees, in tile cells, or
                None. Where it exceeds :data:`MIP_START_TEXELS` the field is read from
                coarser copies (mip-mapping), as a pixel integrates the light over its
                footprint: a far, oblique view sees faint, blurred caustics, not the
                aliased speckle of point samples.

        Returns:
            ``(H, W, 3) float32`` BGR irradiance relative to a calm surface; depths are
            interpolated linearly between levels and clamped to the outer levels.
        """
        u = ((x_m - depth_m * self.chief_offset[0]) / self.texel_m).astype(np.float32)
        v = ((y_m - depth_m * self.chief_offset[1]) / self.texel_m).astype(np.float32)
        lod = None
        if footprint_texels is not None:
            lod = np.log2(np.maximum(np.asarray(footprint_texels, np.float32) / np.float32(MIP_START_TEXELS), 1.0))
            lod = np.minimum(lod, np.float32(self._max_mip()))
            if not lod.any():
                lod = None
        if lod is None:
            return self._sample_level(self.tiles, u, v, depth_m)
        result = np.zeros((*x_m.shape, 3), np.float32)
        for level in range(int(np.ceil(float(lod.max()))) + 1):
            weight = np.maximum(1.0 - np.abs(lod - np.float32(level)), 0.0)
            if not weight.any():
                continue
            scale = np.float32(0.5**level)
            result += self._sample_level(self._mip(level), u * scale, v * scale, depth_m) * weight[..., None]
        return result

    def _sample_level(self, tiles: np.ndarray, u: np.ndarray, v: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        levels = self.depths_m
        if len(levels) == 1:
            return cv2.remap(tiles[0], u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        position = np.interp(depth_m, levels, np.arange(len(levels))).astype(np.float32)
        result = np.zeros((*u.shape, 3), np.float32)
        for index in range(len(levels)):
            weight = np.maximum(1.0 - np.abs(position - index), 0.0)
            if not weight.any():
                continue
            sampled = cv2.remap(tiles[index], u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            result += sampled * weight[..., None]
        return result

    def _max_mip(self) -> int:
        return max(0, int(np.log2(self.tiles.shape[1])) - 3)

    def _mip(self, level: int) -> np.ndarray:
        """``tiles`` halved ``level`` times, periodic (a wrapped border before each pyrDown)."""
        if level == 0:
            return self.tiles
        if level not in self._mips:
            finer = self._mip(level - 1)
            pad = 4
            coarser = []
            for tile in finer:
                wrapped = np.pad(tile, ((pad, pad), (pad, pad), (0, 0)), mode="wrap")
                coarser.append(cv2.pyrDown(wrapped)[pad // 2:-(pad // 2), pad // 2:-(pad // 2)])
            self._mips[level] = np.stack(coarser).astype(np.float32)
        return self._mips[level]


def _splat_periodic(u: np.ndarray, v: np.ndarray, bins: int) -> np.ndarray:
    """Splat unit-power points at non-negative texel coordinates ``(u, v)`` onto ``bins^2`` periodic cells.

    Each point lands in the cell it falls in (a one-texel box footprint); with about four
    points per cell and the Gaussian smoothing that follows this is as smooth as a
    bilinear splat at a quarter of the work. The total power is preserved exactly.
    """
    iu = u.astype(np.int32)
    iv = v.astype(np.int32)
    if bins & (bins - 1) == 0:
        iu &= bins - 1
        iv &= bins - 1
        iv <<= bins.bit_length() - 1
        iv |= iu
        index = iv
    else:
        index = (iv % bins) * bins + iu % bins
    return np.bincount(index.ravel(), minlength=bins * bins).astype(np.float32).reshape(bins, bins)


def _upsample_periodic(field: np.ndarray, size: int) -> np.ndarray:
    """``(size, size)`` bicubic resampling of an ``(M, M)`` periodic field, sample centres aligned."""
    m = field.shape[0]
    if size == m:
        return field
    pad = 2
    padded = cv2.copyMakeBorder(field, pad, pad, pad, pad, cv2.BORDER_WRAP)
    factor = size / m
    big = cv2.resize(padded, (int(round((m + 2 * pad) * factor)),) * 2, interpolation=cv2.INTER_CUBIC)
    start = int(round(pad * factor))
    return big[start:start + size, start:start + size]


def _blur_periodic(tile: np.ndarray, sigma_texels: float) -> np.ndarray:
    """Gaussian blur of an ``(N, N, C)`` periodic tile (wrapped borders), preserving its mean."""
    pad = int(np.ceil(3.0 * sigma_texels)) + 1
    padded = cv2.copyMakeBorder(tile, pad, pad, pad, pad, cv2.BORDER_WRAP)
    blurred = cv2.GaussianBlur(padded, (2 * pad + 1, 2 * pad + 1), sigma_texels)
    return blurred[pad:-pad, pad:-pad]


def sun_disc_sigma(path_length_m: float, texel_m: float, extra_sigma_texels: float) -> float:
    """Gaussian sigma, in texels, standing in for the sun's disc seen over ``path_length_m``.

    A uniform disc of radius ``r`` has the second moment of a Gaussian with
    ``sigma = r / 2``; that Gaussian matches the disc's transfer function to a few percent
    up to its first zero, without the disc's ringing.
    """
    radius = path_length_m * np.tan(np.deg2rad(SUN_ANGULAR_DIAMETER_DEG / 2.0)) / texel_m
    return float(np.hypot(radius / 2.0, extra_sigma_texels))


def caustic_field(surface: SurfaceSlopes, sun: SunDirection, depths_m: tuple[float, ...], *,
                  bins: int, rays_per_side: int | None = None,
                  indices_bgr: tuple[float, float, float] = WATER_INDEX_BGR,
                  smoothing_texels: float = 0.6) -> CausticField:
    """Focus sunlight through ``surface`` onto horizontal planes at ``depths_m``.

    Args:
        surface: slopes on an ``M x M`` periodic grid. The wave spectrum is band-limited,
            so ``M`` only has to resolve the shortest waves (256 is plenty for the
            sampled sea states); the ray displacements are interpolated bicubically.
        rays_per_side: rays traced per tile side; default ``2 * bins`` (four per cell).
        sun: sun elevation and azimuth.
        depths_m: increasing depths of the planes (metres below the mean surface).
        bins: ``N``, cells per tile side of the output.
        indices_bgr: refractive index of the water for the blue, green, red channels.
        smoothing_texels: Gaussian sigma added to the sun-disc blur; it hides the
            sampling noise of a finite number of rays in the divergent (dark) cells.

    Returns:
        The caustic field; each level has mean 1 per channel.

    Raises:
        ConfigError: no depths, non-increasing or non-positive depths.
    """
    depths = np.asarray(depths_m, dtype=np.float64)
    if depths.size == 0 or np.any(depths <= 0) or np.any(np.diff(depths) <= 0):
        msg = f"caustic depths must be positive and increasing, got {depths_m}"
        raise ConfigError(msg)
    samples = surface.slope_x.shape[0]
    tile = surface.tile_size_m
    texel = tile / bins
    incident = sun.incident_direction().astype(np.float32)
    chief = calm_refracted_direction(sun)
    chief_offset = chief[:2] / -chief[2]
    slope_x = surface.slope_x.astype(np.float32)
    slope_y = surface.slope_y.astype(np.float32)
    normal_z = 1.0 / np.sqrt(1.0 + slope_x**2 + slope_y**2)
    normal_x = -slope_x * normal_z
    normal_y = -slope_y * normal_z
    cos_in = -(normal_x * incident[0] + normal_y * incident[1] + normal_z * incident[2])
    # Four rays per output cell keep the divergent cells, where few rays land, from
    # breaking up into sampling noise.
    rays = 2 * bins if rays_per_side is None else int(rays_per_side)
    if rays < samples:
        msg = f"need at least as many rays per side ({rays}) as surface samples ({samples})"
        raise ConfigError(msg)
    # Truncation towards zero is floor only for positive coordinates: shift by whole tiles.
    max_travel = float(np.max(depths)) * 3.0 / texel
    offset = bins * float(np.ceil(max_travel / bins) + 1)
    grid = (np.arange(rays, dtype=np.float32) + 0.5) * np.float32(bins / rays) + np.float32(offset)
    u_surface, v_surface = np.meshgrid(grid, grid)
    power = np.float32((bins / rays) ** 2)
    tiles = np.empty((len(depths), bins, bins, 3), np.float32)
    for channel, water_index in enumerate(indices_bgr):
        ratio = np.float32(1.0 / water_index)
        cos_out = np.sqrt(np.maximum(1.0 - ratio**2 * (1.0 - cos_in**2), 0.0))
        factor = ratio * cos_in - cos_out
        tx = ratio * incident[0] + factor * normal_x
        ty = ratio * incident[1] + factor * normal_y
        tz = ratio * incident[2] + factor * normal_z
        # Horizontal travel per metre of descent relative to the calm green chief ray, in
        # texels; the surface height (millimetres) is left out of the descent.
        du = _upsample_periodic((tx / -tz - np.float32(chief_offset[0])) * np.float32(1.0 / texel), rays)
        dv = _upsample_periodic((ty / -tz - np.float32(chief_offset[1])) * np.float32(1.0 / texel), rays)
        for level, depth in enumerate(depths):
            u = cv2.scaleAdd(du, float(depth), u_surface)
            v = cv2.scaleAdd(dv, float(depth), v_surface)
            tiles[level, :, :, channel] = _splat_periodic(u, v, bins) * power
    for level, depth in enumerate(depths):
        tiles[level] = _blur_periodic(tiles[level], sun_disc_sigma(depth / -chief[2], texel, smoothing_texels))
    return CausticField(tiles=tiles, depths_m=depths.astype(np.float32), texel_m=texel,
                        chief_offset=chief_offset.astype(np.float32), underwater_sun=chief)
