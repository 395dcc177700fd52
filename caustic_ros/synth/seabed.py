"""Procedural seabeds: a periodic height map with albedo and a bright-object label.

Seven scene families stand in for the paper's seven R-CAUSTIC subsets (Sec. 3): flat and
3D seabeds, fine and coarse texture, dull and bright material. Every map is periodic
(noise from filtered white noise in the Fourier domain, objects stamped with wrapped
indices), so a camera can fly over the tile forever without a seam.

Bright things that are *not* caustics (white stones, shells, ground-control targets) are
labelled in ``Seabed.bright_object``, so an evaluation can count false positives on them
(the paper's classifier must leave marbles and GCP markers alone, Sec. 3.1).

:data:`EVALUATION_FAMILIES` are stress conditions that only evaluation renders: the
training world (:data:`SCENE_FAMILIES`, what ``sample_scene_config`` draws from) never
contains them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from caustic_ros.errors import ConfigError

#: The scene families, one per kind of seabed; stable names used by datasets and trainers.
SCENE_FAMILIES: tuple[str, ...] = ("sand_ripples", "pebbles", "cobbles", "flat_rock", "seagrass", "boulders",
                                   "mixed_bright")
#: Seabeds only evaluation renders, never training: ``weak_seabed`` is fine sand, silt or
#: smooth rock of low contrast with one strong object (a survey target, a checkerboard, a
#: white stone) where a lane over the tile's centre sees it.
EVALUATION_FAMILIES: tuple[str, ...] = ("weak_seabed",)
#: Every family a seabed can be painted of.
KNOWN_FAMILIES: tuple[str, ...] = SCENE_FAMILIES + EVALUATION_FAMILIES

# Linear BGR reflectances.
_SAND = np.array([0.34, 0.46, 0.52], np.float32)
_DARK_SAND = np.array([0.17, 0.22, 0.24], np.float32)
_ROCK = np.array([0.17, 0.20, 0.23], np.float32)
_SILT = np.array([0.15, 0.20, 0.21], np.float32)
_ALGAE = np.array([0.05, 0.16, 0.10], np.float32)
_WHITE_STONE = np.array([0.80, 0.83, 0.85], np.float32)
_SHELL = np.array([0.74, 0.82, 0.88], np.float32)
_PEBBLE_COLOURS = np.array([[0.30, 0.32, 0.33], [0.12, 0.13, 0.14], [0.14, 0.20, 0.27], [0.22, 0.28, 0.33],
                            [0.10, 0.14, 0.22], [0.25, 0.26, 0.24], [0.18, 0.22, 0.20]], np.float32)


@dataclass(frozen=True)
class SeabedSpec:
    """What the seabed generator needs: family, seed and raster geometry.

    Attributes:
        family: one of :data:`SCENE_FAMILIES` or :data:`EVALUATION_FAMILIES`.
        seed: seed of every random choice of the generator.
        texel_m: side of one raster cell.
        texels: ``N``, cells per side; the seabed repeats every ``N * texel_m``.
        natural_texture: overlay the texture of real seabeds on the family's procedural one
            (:func:`add_natural_texture`); the family's layout stays the same.
    """

    family: str
    seed: int
    texel_m: float = 0.004
    texels: int = 512
    natural_texture: bool = False

    def __post_init__(self) -> None:
        if self.family not in KNOWN_FAMILIES:
            msg = f"unknown scene family {self.family!r}; known: {', '.join(KNOWN_FAMILIES)}"
            raise ConfigError(msg)
        if not (self.texel_m > 0 and self.texels >= 32):
            msg = f"invalid seabed raster: {self.texels} cells of {self.texel_m} m"
            raise ConfigError(msg)

    @property
    def size_m(self) -> float:
        return self.texel_m * self.texels


@dataclass(frozen=True)
class Seabed:
    """A periodic seabed raster; cell ``[i, j]`` covers world ``(x, y) = (j, i) * texel_m``.

    Attributes:
        height_m: ``(N, N) float32`` height above the mean seabed plane ``z = 0``.
        albedo: ``(N, N, 3) float32`` linear BGR reflectance.
        normal: ``(N, N, 3) float32`` unit surface normal (x, y, z), z up.
        bright_object: ``(N, N) uint8``, 1 on white stones, shells and targets.
        detail: ``(D, D) float32`` fine multiplicative texture, mean 1, periodic.
        texel_m: side of one cell of the main raster.
        detail_texel_m: side of one cell of ``detail``.
        family: the scene family.
    """

    height_m: np.ndarray
    albedo: np.ndarray
    normal: np.ndarray
    bright_object: np.ndarray
    detail: np.ndarray
    texel_m: float
    detail_texel_m: float
    family: str


def periodic_noise(size: int, rng: np.random.Generator, *, wavelength_px: float, exponent: float = 3.0,
                   smallest_px: float = 2.0, anisotropy: float = 1.0, angle_rad: float = 0.0) -> np.ndarray:
    """``(size, size) float32`` periodic fractal noise, mean 0, standard deviation 1.

    Args:
        size: cells per side.
        rng: random source.
        wavelength_px: longest feature size; the spectrum rolls off below this frequency.
        exponent: power-law slope of the amplitude spectrum (larger = smoother).
        smallest_px: features smaller than this are rolled off (Gaussian), so that height
            maps made of this noise have bounded slopes.
        anisotropy: stretch along ``angle_rad`` (> 1 elongates features).
        angle_rad: direction of elongation.
    """
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.rfftfreq(size)[None, :]
    cos_a, sin_a = np.cos(angle_rad), np.sin(angle_rad)
    along = fx * cos_a + fy * sin_a
    across = -fx * sin_a + fy * cos_a
    frequency = np.hypot(along * anisotropy, across)
    f0 = 1.0 / wavelength_px
    amplitude = (frequency + f0) ** (-exponent / 2.0) * (1.0 - np.exp(-((frequency / f0) ** 2) * 4.0))
    amplitude *= np.exp(-((frequency * smallest_px) ** 2))
    amplitude[0, 0] = 0.0
    white = rng.standard_normal((size, size // 2 + 1)) + 1j * rng.standard_normal((size, size // 2 + 1))
    field = np.fft.irfft2(white * amplitude, s=(size, size))
    field -= field.mean()
    return (field / max(float(field.std()), 1e-12)).astype(np.float32)


class _Canvas:
    """The rasters being painted, with wrapped-window stamping of objects."""

    def __init__(self, spec: SeabedSpec) -> None:
        n = spec.texels
        self.n = n
        self.texel = spec.texel_m
        self.height = np.zeros((n, n), np.float32)
        self.albedo = np.zeros((n, n, 3), np.float32)
        self.bright = np.zeros((n, n), np.uint8)
        # Smooth small-scale fields for stone surfaces: white noise per texel would make
        # their normals (and so their shading) crinkle at the pixel scale.
        rng = np.random.default_rng([spec.seed, 0x570E])
        self.roughness = periodic_noise(n, rng, wavelength_px=0.03 / self.texel, exponent=5.0)
        self.mottle = periodic_noise(n, rng, wavelength_px=0.02 / self.texel, exponent=3.0)

    def window(self, x_m: float, y_m: float, radius_m: float) -> tuple[Any, np.ndarray, np.ndarray]:
        """Index of the cells around a point (wrapped at the tile edges) and their metric offsets.

        The index is a pair of slices (a view) where the window lies inside the tile, and
        an ``np.ix_`` pair where it wraps.
        """
        cx, cy = x_m / self.texel, y_m / self.texel
        r = int(np.ceil(radius_m / self.texel)) + 1
        c0, r0 = int(cx) - r, int(cy) - r
        cols = np.arange(c0, c0 + 2 * r + 1)
        rows = np.arange(r0, r0 + 2 * r + 1)
        dx = ((cols + 0.5) - cx) * self.texel
        dy = ((rows + 0.5) - cy) * self.texel
        if 0 <= c0 and c0 + 2 * r + 1 <= self.n and 0 <= r0 and r0 + 2 * r + 1 <= self.n:
            index: Any = (slice(r0, r0 + 2 * r + 1), slice(c0, c0 + 2 * r + 1))
        else:
            index = np.ix_(rows % self.n, cols % self.n)
        return index, dx[None, :].astype(np.float32), dy[:, None].astype(np.float32)

    def stamp_stone(self, rng: np.random.Generator, *, x_m: float, y_m: float, radius_m: float, elongation: float,
                    height_ratio: float, colour: np.ndarray, bright: bool = False, roughness: float = 0.05) -> None:
        """Add an ellipsoidal stone resting on (partly buried in) the current surface."""
        index, dx, dy = self.window(x_m, y_m, radius_m * max(elongation, 1.0))
        angle = rng.uniform(0, np.pi)
        u = dx * np.cos(angle) + dy * np.sin(angle)
        v = -dx * np.sin(angle) + dy * np.cos(angle)
        a, b = radius_m * elongation, radius_m / elongation
        r2 = (u / a) ** 2 + (v / b) ** 2
        inside = r2 < 1.0
        if not inside.any():
            return
        ground = self.height[index]
        base = float(ground[inside].mean())
        bump = 1.0 + roughness * self.roughness[index]
        cap = height_ratio * radius_m * np.sqrt(np.clip(1.0 - r2, 0.0, 1.0)) * bump
        top = base + cap - 0.15 * height_ratio * radius_m
        visible = inside & (top > ground)
        self.height[index] = np.where(visible, top, ground)
        shade = 1.0 + 0.15 * self.mottle[index] * (1 - r2)
        tint = colour * rng.uniform(0.85, 1.15, 3).astype(np.float32)
        patch = self.albedo[index]
        patch[visible] = np.clip(tint[None, :] * shade[visible][:, None], 0.0, 0.95)
        self.albedo[index] = patch
        if bright:
            labels = self.bright[index]
            labels[visible] = 1
            self.bright[index] = labels

    def stamp_shell(self, rng: np.random.Generator, *, x_m: float, y_m: float, radius_m: float) -> None:
        """Add a bivalve shell: a ribbed fan, slightly domed, bright."""
        index, dx, dy = self.window(x_m, y_m, radius_m)
        heading = rng.uniform(-np.pi, np.pi)
        # The fan's hinge sits at the window centre; ribs radiate within +-70 degrees.
        distance = np.hypot(dx, dy)
        bearing = np.angle(np.exp(1j * (np.arctan2(dy, dx) - heading)))
        outline = radius_m * (0.75 + 0.25 * np.cos(bearing * 1.3))
        inside = (np.abs(bearing) < np.deg2rad(70)) & (distance < outline)
        if not inside.any():
            return
        ribs = 0.88 + 0.12 * np.cos(bearing * 16.0)
        ground = self.height[index]
        top = ground + 0.25 * radius_m * np.sqrt(np.clip(1 - (distance / np.maximum(outline, 1e-6)) ** 2, 0, 1))
        self.height[index] = np.where(inside, top, ground)
        patch = self.albedo[index]
        colour = _SHELL * rng.uniform(0.9, 1.05, 3).astype(np.float32)
        patch[inside] = np.clip(colour[None, :] * ribs[inside][:, None], 0.0, 0.95)
        self.albedo[index] = patch
        labels = self.bright[index]
        labels[inside] = 1
        self.bright[index] = labels

    def stamp_target(self, rng: np.random.Generator, *, x_m: float, y_m: float, side_m: float) -> None:
        """Add a ground-control target: a flat square plate, 2 x 2 checker with a central disc."""
        index, dx, dy = self.window(x_m, y_m, side_m * 0.75)
        angle = rng.uniform(0, np.pi / 2)
        u = dx * np.cos(angle) + dy * np.sin(angle)
        v = -dx * np.sin(angle) + dy * np.cos(angle)
        half = side_m / 2
        inside = (np.abs(u) < half) & (np.abs(v) < half)
        white = (u * v > 0) ^ (np.hypot(u, v) < side_m * 0.12)
        ground = self.height[index]
        self.height[index] = np.where(inside, float(np.median(ground[inside])) + 0.006, ground)
        patch = self.albedo[index]
        plate = np.where(white[..., None], np.float32(0.86), np.float32(0.035)) * np.ones(3, np.float32)
        patch[inside] = plate[inside]
        self.albedo[index] = patch
        labels = self.bright[index]
        labels[inside] = 1
        self.bright[index] = labels

    def stamp_board(self, rng: np.random.Generator, *, x_m: float, y_m: float, width_m: float, height_m: float,
                    square_m: float) -> None:
        """Add a checkerboard: a flat rectangular board of black and white squares."""
        index, dx, dy = self.window(x_m, y_m, 0.5 * float(np.hypot(width_m, height_m)))
        angle = rng.uniform(0, np.pi)
        u = dx * np.cos(angle) + dy * np.sin(angle)
        v = -dx * np.sin(angle) + dy * np.cos(angle)
        inside = (np.abs(u) < width_m / 2) & (np.abs(v) < height_m / 2)
        white = (np.floor(u / square_m) + np.floor(v / square_m)) % 2 == 0
        ground = self.height[index]
        self.height[index] = np.where(inside, float(np.median(ground[inside])) + 0.012, ground)
        patch = self.albedo[index]
        plate = np.where(white[..., None], np.float32(0.85), np.float32(0.03)) * np.ones(3, np.float32)
        patch[inside] = plate[inside]
        self.albedo[index] = patch
        labels = self.bright[index]
        labels[inside] = 1
        self.bright[index] = labels

    def random_point(self, rng: np.random.Generator) -> tuple[float, float]:
        size = self.n * self.texel
        return float(rng.uniform(0, size)), float(rng.uniform(0, size))

    def count_for(self, per_square_metre: float) -> int:
        return int(round(per_square_metre * (self.n * self.texel) ** 2))


def _sand_base(canvas: _Canvas, rng: np.random.Generator, colour: np.ndarray = _SAND,
               variation: float = 0.12) -> None:
    n = canvas.n
    low = periodic_noise(n, rng, wavelength_px=0.6 / canvas.texel, exponent=3.5)
    mid = periodic_noise(n, rng, wavelength_px=0.08 / canvas.texel, exponent=2.5)
    tint = colour * rng.uniform(0.8, 1.15, 3).astype(np.float32)
    brightness = 1.0 + variation * low + 0.5 * variation * mid
    canvas.albedo[:] = np.clip(tint[None, None, :] * brightness[..., None], 0.02, 0.95)
    # Height spectra fall faster than f^-4 (power), or the slopes would be dominated by
    # the finest scales and the shading would crinkle.
    relief = periodic_noise(n, rng, wavelength_px=0.6 / canvas.texel, exponent=5.0)
    bumps = periodic_noise(n, rng, wavelength_px=0.08 / canvas.texel, exponent=5.0)
    canvas.height[:] = 0.012 * relief + 0.0015 * bumps


def _add_ripples(canvas: _Canvas, rng: np.random.Generator) -> None:
    n = canvas.n
    size = n * canvas.texel
    wavelength = rng.uniform(0.06, 0.16)
    # Ripple index (wavelength / crest-to-trough height) of wave ripples is about 6 to 10.
    amplitude = wavelength * rng.uniform(0.05, 0.08)
    # Crests are periodic on the tile: whole numbers of ripples along an integer direction.
    periods = max(1, int(round(size / wavelength)))
    direction = rng.uniform(0, 2 * np.pi)
    kx = int(round(periods * np.cos(direction)))
    ky = int(round(periods * np.sin(direction)))
    if kx == 0 and ky == 0:
        kx = periods
    grid = np.arange(n, dtype=np.float32) / n
    phase = 2 * np.pi * (kx * grid[None, :] + ky * grid[:, None])
    phase = phase + 1.2 * periodic_noise(n, rng, wavelength_px=4 * wavelength / canvas.texel, exponent=5.0)
    # Asymmetric profile: gentle stoss side, steep lee side, sharp crests.
    profile = np.sin(phase) + 0.3 * np.sin(2 * phase - 0.6)
    profile /= 1.3
    canvas.height += (amplitude * profile).astype(np.float32)
    # Heavy minerals and detritus collect in the troughs.
    trough = np.clip(-profile, 0, 1) ** 1.5
    canvas.albedo *= (1.0 - 0.25 * trough)[..., None]


def _add_pebbles(canvas: _Canvas, rng: np.random.Generator, *, density: float, radius_range: tuple[float, float],
                 height_ratio: float = 0.7) -> None:
    for _ in range(canvas.count_for(density)):
        x, y = canvas.random_point(rng)
        colour = _PEBBLE_COLOURS[rng.integers(len(_PEBBLE_COLOURS))]
        canvas.stamp_stone(rng, x_m=x, y_m=y, radius_m=float(rng.uniform(*radius_range)),
                           elongation=float(rng.uniform(1.0, 1.5)), height_ratio=height_ratio, colour=colour)


def _add_bright_things(canvas: _Canvas, rng: np.random.Generator, *, stones: int, shells: int, targets: int) -> None:
    for _ in range(stones):
        x, y = canvas.random_point(rng)
        canvas.stamp_stone(rng, x_m=x, y_m=y, radius_m=float(rng.uniform(0.015, 0.05)),
                           elongation=float(rng.uniform(1.0, 1.4)), height_ratio=0.6, colour=_WHITE_STONE,
                           bright=True, roughness=0.02)
    for _ in range(shells):
        x, y = canvas.random_point(rng)
        canvas.stamp_shell(rng, x_m=x, y_m=y, radius_m=float(rng.uniform(0.02, 0.05)))
    for _ in range(targets):
        x, y = canvas.random_point(rng)
        canvas.stamp_target(rng, x_m=x, y_m=y, side_m=float(rng.uniform(0.12, 0.25)))


def _add_scattered_bright_things(canvas: _Canvas, rng: np.random.Generator, *, targets: bool) -> None:
    """A few white stones and shells (and maybe a survey target), as on most real seabeds:
    every family then shows bright non-caustic objects, not just ``mixed_bright``."""
    area = max((canvas.n * canvas.texel) ** 2, 0.5)
    _add_bright_things(canvas, rng, stones=int(rng.integers(0, 4) * area), shells=int(rng.integers(1, 4) * area),
                       targets=int(targets and rng.random() < 0.5))


def _family_sand_ripples(canvas: _Canvas, rng: np.random.Generator) -> None:
    _sand_base(canvas, rng, variation=0.1)
    _add_ripples(canvas, rng)
    _add_bright_things(canvas, rng, stones=0, shells=int(rng.integers(0, 3)), targets=0)


def _family_pebbles(canvas: _Canvas, rng: np.random.Generator) -> None:
    _sand_base(canvas, rng, colour=_SAND * 0.9)
    _add_pebbles(canvas, rng, density=rng.uniform(250, 700), radius_range=(0.008, 0.03))


def _family_cobbles(canvas: _Canvas, rng: np.random.Generator) -> None:
    _sand_base(canvas, rng, colour=_DARK_SAND)
    _add_pebbles(canvas, rng, density=rng.uniform(70, 140), radius_range=(0.04, 0.09), height_ratio=0.6)
    _add_pebbles(canvas, rng, density=rng.uniform(100, 250), radius_range=(0.01, 0.03))
    _add_algae_film(canvas, rng, amount=rng.uniform(0.1, 0.4))


def _add_algae_film(canvas: _Canvas, rng: np.random.Generator, *, amount: float) -> None:
    film = periodic_noise(canvas.n, rng, wavelength_px=0.2 / canvas.texel, exponent=3.0)
    weight = np.clip((film - 0.3) * amount * 1.5, 0.0, amount)[..., None]
    canvas.albedo[:] = canvas.albedo * (1 - weight) + _ALGAE[None, None, :] * weight


def _family_flat_rock(canvas: _Canvas, rng: np.random.Generator) -> None:
    n = canvas.n
    low = periodic_noise(n, rng, wavelength_px=0.8 / canvas.texel, exponent=5.0)
    mid = periodic_noise(n, rng, wavelength_px=0.1 / canvas.texel, exponent=4.5)
    fine = periodic_noise(n, rng, wavelength_px=0.02 / canvas.texel, exponent=3.0)
    canvas.height[:] = 0.04 * low + 0.005 * mid + 0.0003 * fine
    tint = _ROCK * rng.uniform(0.8, 1.3, 3).astype(np.float32)
    canvas.albedo[:] = np.clip(tint * (1 + 0.25 * mid + 0.1 * fine)[..., None], 0.02, 0.9)
    # Cracks: thin dark lines along zero crossings of a band-limited field.
    crack_field = periodic_noise(n, rng, wavelength_px=0.3 / canvas.texel, exponent=3.5)
    crack = np.exp(-((crack_field / 0.06) ** 2))
    canvas.albedo *= (1 - 0.7 * crack)[..., None]
    canvas.height -= (0.003 * cv2.GaussianBlur(crack, (0, 0), 1.5)).astype(np.float32)
    # Encrusting coralline and sponge patches.
    patches = periodic_noise(n, rng, wavelength_px=0.15 / canvas.texel, exponent=3.0)
    encrust = np.clip((patches - 1.2) * 2, 0, 1)[..., None]
    colour = np.array([0.30, 0.28, 0.45], np.float32) * rng.uniform(0.7, 1.1)
    canvas.albedo[:] = canvas.albedo * (1 - encrust) + colour * encrust
    _add_algae_film(canvas, rng, amount=rng.uniform(0.0, 0.3))


def _family_seagrass(canvas: _Canvas, rng: np.random.Generator) -> None:
    _sand_base(canvas, rng, colour=_SAND * rng.uniform(0.6, 0.9), variation=0.1)
    n = canvas.n
    meadow = periodic_noise(n, rng, wavelength_px=0.5 / canvas.texel, exponent=3.5)
    cover = rng.uniform(-0.6, 0.4)
    flow = rng.uniform(0, np.pi)
    pad = int(0.25 / canvas.texel)
    size = n + 2 * pad
    blades = np.zeros((size, size), np.float32)
    shade = np.zeros((size, size), np.float32)
    count = canvas.count_for(rng.uniform(1500, 3000))
    xs = rng.uniform(0, n, count)
    ys = rng.uniform(0, n, count)
    keep = meadow[ys.astype(int) % n, xs.astype(int) % n] > cover
    for x, y in zip(xs[keep], ys[keep], strict=True):
        # A blade is a gently curving ribbon of a few segments, bent along the current.
        length = rng.uniform(0.08, 0.25) / canvas.texel
        angle = flow + rng.normal(0, 0.35)
        bend = rng.normal(0, 0.25)
        points = [(x + pad, y + pad)]
        for _ in range(4):
            angle += bend
            px, py = points[-1]
            points.append((px + 0.25 * length * np.cos(angle), py + 0.25 * length * np.sin(angle)))
        polyline = np.round(np.array(points)).astype(np.int32).reshape(-1, 1, 2)
        width = max(1, int(round(rng.uniform(0.004, 0.009) / canvas.texel)))
        tone = float(rng.uniform(0.5, 1.0))
        cv2.polylines(blades, [polyline], False, 1.0, width, cv2.LINE_AA)
        cv2.polylines(shade, [polyline], False, tone, width, cv2.LINE_AA)
    # Fold the padding back so blades that cross the tile edge continue on the other side.
    for image in (blades, shade):
        image[pad:2 * pad, :] = np.maximum(image[pad:2 * pad, :], image[-pad:, :])
        image[-2 * pad:-pad, :] = np.maximum(image[-2 * pad:-pad, :], image[:pad, :])
        image[:, pad:2 * pad] = np.maximum(image[:, pad:2 * pad], image[:, -pad:])
        image[:, -2 * pad:-pad] = np.maximum(image[:, -2 * pad:-pad], image[:, :pad])
    coverage = np.clip(blades[pad:-pad, pad:-pad], 0, 1)[..., None]
    tone = shade[pad:-pad, pad:-pad][..., None]
    green = np.array([0.04, 0.15, 0.10], np.float32) * rng.uniform(0.8, 1.3, 3).astype(np.float32)
    leaf = green * (0.6 + 0.6 * tone)
    # Under a dense canopy the sand is shaded and covered in detritus.
    undercoat = np.clip((meadow - cover) * 1.5, 0.0, 0.6)[..., None]
    canvas.albedo[:] = canvas.albedo * (1 - undercoat) + np.float32(0.4) * green * undercoat
    canvas.albedo[:] = canvas.albedo * (1 - coverage) + leaf * coverage
    # Blades lie flat-ish and sway: a low, smooth mound rather than a cliff per blade.
    canvas.height += (0.01 * cv2.GaussianBlur(coverage[..., 0], (0, 0), 3.0)).astype(np.float32)
    _add_scattered_bright_things(canvas, rng, targets=False)


def _family_boulders(canvas: _Canvas, rng: np.random.Generator) -> None:
    _sand_base(canvas, rng, colour=_SAND * rng.uniform(0.6, 1.0))
    _add_pebbles(canvas, rng, density=rng.uniform(40, 150), radius_range=(0.01, 0.03))
    size = canvas.n * canvas.texel
    for _ in range(max(2, int(rng.uniform(1.0, 2.5) * size * size))):
        x, y = canvas.random_point(rng)
        colour = _ROCK * rng.uniform(0.8, 1.4, 3).astype(np.float32)
        canvas.stamp_stone(rng, x_m=x, y_m=y, radius_m=float(rng.uniform(0.12, 0.35)),
                           elongation=float(rng.uniform(1.0, 1.4)), height_ratio=float(rng.uniform(0.5, 0.8)),
                           colour=colour, roughness=0.03)
    rough = periodic_noise(canvas.n, rng, wavelength_px=0.05 / canvas.texel, exponent=4.5)
    canvas.height += (0.004 * rough).astype(np.float32)
    _add_algae_film(canvas, rng, amount=rng.uniform(0.2, 0.5))
    _add_scattered_bright_things(canvas, rng, targets=True)


def _family_mixed_bright(canvas: _Canvas, rng: np.random.Generator) -> None:
    _sand_base(canvas, rng, colour=_SAND * rng.uniform(0.6, 0.95))
    _add_pebbles(canvas, rng, density=rng.uniform(50, 250), radius_range=(0.01, 0.04))
    area = (canvas.n * canvas.texel) ** 2
    _add_bright_things(canvas, rng, stones=int(rng.integers(6, 14) * max(area, 0.5)),
                       shells=int(rng.integers(3, 8) * max(area, 0.5)), targets=int(rng.integers(1, 3)))


def _family_weak_seabed(canvas: _Canvas, rng: np.random.Generator) -> None:
    """Fine sand, silt or smooth rock whose texture is a few per cent of contrast, with one
    strong object near the tile's centre: the seabed where a detector's threshold relative
    to the strongest corner of the image gives the whole budget to that object."""
    n = canvas.n
    base = int(rng.integers(3))
    broad = periodic_noise(n, rng, wavelength_px=0.5 / canvas.texel, exponent=3.5)
    grain = periodic_noise(n, rng, wavelength_px=float(rng.uniform(0.01, 0.03)) / canvas.texel, exponent=2.0,
                           smallest_px=1.5)
    relief = periodic_noise(n, rng, wavelength_px=0.4 / canvas.texel, exponent=5.0)
    if base == 0:  # fine sand, faint ripples of a few millimetres
        colour, variation, height = _SAND * rng.uniform(0.8, 1.05), float(rng.uniform(0.02, 0.03)), 0.003
    elif base == 1:  # silt: darker, smoother, gentle mounds of burrowing animals
        colour, variation, height = _SILT * rng.uniform(0.8, 1.2), float(rng.uniform(0.012, 0.025)), 0.006
    else:  # smooth rock, a broad mottle and no cracks
        colour, variation, height = _ROCK * rng.uniform(1.0, 1.4), float(rng.uniform(0.02, 0.035)), 0.01
    tint = np.asarray(colour, np.float32) * rng.uniform(0.95, 1.05, 3).astype(np.float32)
    brightness = 1.0 + variation * (0.8 * broad + 0.6 * grain)
    canvas.albedo[:] = np.clip(tint[None, None, :] * brightness[..., None], 0.02, 0.95)
    canvas.height[:] = height * relief
    size = n * canvas.texel
    x, y = (0.5 * size + float(rng.uniform(-0.05, 0.05)) for _ in range(2))
    # A round stone has edges but few corners: the target and the board, which take a
    # detector's budget, come more often.
    strong = int(rng.choice(3, p=[0.4, 0.4, 0.2]))
    if strong == 0:
        canvas.stamp_target(rng, x_m=x, y_m=y, side_m=float(rng.uniform(0.15, 0.3)))
    elif strong == 1:
        width = float(rng.uniform(0.3, 0.45))
        canvas.stamp_board(rng, x_m=x, y_m=y, width_m=width, height_m=width * float(rng.uniform(0.6, 0.8)),
                           square_m=width / float(rng.integers(5, 9)))
    else:
        canvas.stamp_stone(rng, x_m=x, y_m=y, radius_m=float(rng.uniform(0.05, 0.1)),
                           elongation=float(rng.uniform(1.0, 1.3)), height_ratio=0.5, colour=_WHITE_STONE,
                           bright=True, roughness=0.02)


# Encrusting life on hard ground, linear BGR: coralline red algae, sponges, diatom film, turf.
_ENCRUSTER_COLOURS = np.array([[0.38, 0.30, 0.55], [0.10, 0.33, 0.62], [0.12, 0.24, 0.32], [0.05, 0.13, 0.10],
                               [0.30, 0.18, 0.40]], np.float32)
# Coral heads: brown, olive, purple, and bleached white (a bright non-caustic object).
_CORAL_COLOURS = np.array([[0.10, 0.20, 0.30], [0.12, 0.28, 0.26], [0.34, 0.20, 0.36], [0.20, 0.36, 0.45]], np.float32)
_BLEACHED = np.array([0.70, 0.76, 0.80], np.float32)
_HARD_GROUND = ("cobbles", "flat_rock", "boulders")


def _add_natural_texture(canvas: _Canvas, rng: np.random.Generator, family: str) -> None:
    """What smooth procedural noise lacks and photographs of real seabeds show.

    Sediment is made of grains: a heavy-tailed per-grain brightness with sparse bright
    (quartz, shell) and dark (mineral, detritus) grains. Shell hash: angular bright
    fragments of a few millimetres. Hard ground is crusted with sharp-edged patches of
    coralline algae, sponge and turf. Reef patches: coral heads whose meandering ridges
    and polyp dots are bright networks in the albedo itself, the hardest look-alike of a
    caustic network. Bright fragments and bleached coral are labelled bright objects.
    """
    n = canvas.n
    sigma = float(rng.uniform(0.08, 0.25))
    grains = np.exp(sigma * rng.standard_normal((n, n))).astype(np.float32)
    draw = rng.random((n, n))
    grains[draw < rng.uniform(0.003, 0.015)] *= np.float32(rng.uniform(1.6, 2.4))
    grains[draw > 1.0 - rng.uniform(0.01, 0.03)] *= np.float32(rng.uniform(0.3, 0.6))
    # A grain spans about a cell; the wrapped neighbour average keeps the tile seamless.
    grains = 0.5 * grains + 0.125 * sum(np.roll(grains, step, axis) for step in (-1, 1) for axis in (0, 1))
    canvas.albedo[:] = np.clip(canvas.albedo * grains[..., None], 0.01, 0.95)
    hard = family in _HARD_GROUND
    if rng.random() < 0.8:
        _add_encrusters(canvas, rng, cover=float(rng.uniform(0.1, 0.4) if hard else rng.uniform(0.02, 0.12)))
    if rng.random() < (0.3 if hard else 0.7):
        for _ in range(canvas.count_for(rng.uniform(50, 400))):
            x, y = canvas.random_point(rng)
            _stamp_fragment(canvas, rng, x_m=x, y_m=y, radius_m=float(rng.uniform(0.002, 0.008)))
    if rng.random() < (0.5 if hard else 0.3):
        for _ in range(max(1, canvas.count_for(rng.uniform(1.0, 5.0)))):
            x, y = canvas.random_point(rng)
            _stamp_coral(canvas, rng, x_m=x, y_m=y, radius_m=float(rng.uniform(0.06, 0.3)))


def _add_encrusters(canvas: _Canvas, rng: np.random.Generator, *, cover: float) -> None:
    """Sharp-edged patches of encrusting life, each patch one colour with its own mottle."""
    field = periodic_noise(canvas.n, rng, wavelength_px=float(rng.uniform(0.04, 0.15)) / canvas.texel, exponent=3.0)
    level = float(np.quantile(field, 1.0 - cover))
    edge = 1.0 / (1.0 + np.exp(np.clip((level - field) / 0.05, -30.0, 30.0)))
    kind = periodic_noise(canvas.n, rng, wavelength_px=0.3 / canvas.texel, exponent=4.0)
    colours = _ENCRUSTER_COLOURS[rng.choice(len(_ENCRUSTER_COLOURS), 2, replace=False)]
    colour = np.where((kind > 0)[..., None], colours[0], colours[1]) * (1.0 + 0.2 * canvas.mottle)[..., None]
    # White stones, shells and targets stay clean (and so stay what their label says).
    weight = (edge * (1 - canvas.bright))[..., None].astype(np.float32)
    canvas.albedo[:] = np.clip(canvas.albedo * (1 - weight) + colour * weight, 0.01, 0.95)


def _stamp_fragment(canvas: _Canvas, rng: np.random.Generator, *, x_m: float, y_m: float, radius_m: float) -> None:
    """An angular shell or stone fragment: a star-shaped polygon of 3-6 corners, bright."""
    index, dx, dy = canvas.window(x_m, y_m, radius_m)
    corners = int(rng.integers(3, 7))
    angles = np.sort(rng.uniform(0, 2 * np.pi, corners))
    radii = radius_m * rng.uniform(0.5, 1.0, corners)
    bearing = np.arctan2(dy, dx) % (2 * np.pi)
    outline = np.interp(bearing, np.concatenate([angles - 2 * np.pi, angles, angles + 2 * np.pi]),
                        np.tile(radii, 3))
    inside = np.hypot(dx, dy) < outline
    if not inside.any():
        inside = np.zeros_like(inside)
        inside[inside.shape[0] // 2, inside.shape[1] // 2] = True
    patch = canvas.albedo[index]
    patch[inside] = np.clip(_SHELL * np.float32(rng.uniform(0.75, 1.05)), 0.0, 0.95)
    canvas.albedo[index] = patch
    labels = canvas.bright[index]
    labels[inside] = 1
    canvas.bright[index] = labels


def _stamp_coral(canvas: _Canvas, rng: np.random.Generator, *, x_m: float, y_m: float, radius_m: float) -> None:
    """A massive coral head: a lumpy dome covered in meandering ridges or polyp dots."""
    index, dx, dy = canvas.window(x_m, y_m, radius_m * 1.3)
    r = np.hypot(dx, dy) / radius_m
    lumps = 1.0 + 0.2 * canvas.roughness[index]
    inside = r < lumps
    if not inside.any():
        return
    ground = canvas.height[index]
    dome = float(rng.uniform(0.15, 0.4)) * radius_m * np.clip(1.0 - (r / lumps) ** 2, 0.0, 1.0) ** 1.5
    # Flat at the rim (a vertical rim smears its texture along the rays); the coral overgrows whatever it sits on: its whole outline is coral, its surface never
    # below the ground (a head half-buried in pebbles would fray into single cells).
    top = np.maximum(ground, float(np.median(ground[inside])) + dome)
    visible = inside
    # At least four cells per period, or the pattern aliases into streaks.
    period_m = max(float(rng.uniform(0.006, 0.02)), 4.0 * canvas.texel)
    if rng.random() < 0.5:
        # Brain coral: ridges along the zero crossings of band-limited noise.
        size = dx.shape[1]
        meander = periodic_noise(max(32, 1 << int(np.ceil(np.log2(size)))), rng,
                                 wavelength_px=2.5 * period_m / canvas.texel, exponent=2.5)[:dy.shape[0], :size]
        pattern = np.exp(-((meander / 0.35) ** 2))
    else:
        # Polyps: a lattice of dark cups in a lighter skeleton.
        k = 2 * np.pi / period_m
        warp = 0.25 * period_m * canvas.mottle[index]
        cups = np.cos(k * (dx + warp)) * np.cos(k * (dy - warp) + 0.5 * np.cos(k * dx))
        pattern = 1.0 - np.clip((cups - 0.3) * 2.5, 0.0, 1.0)
    bleached = rng.random() < 0.15
    colour = _BLEACHED if bleached else _CORAL_COLOURS[rng.integers(len(_CORAL_COLOURS))]
    contrast = float(rng.uniform(0.3, 0.6))
    tone = (1.0 - contrast) + contrast * 1.6 * pattern
    canvas.height[index] = np.where(visible, top, ground).astype(np.float32)
    patch = canvas.albedo[index]
    patch[visible] = np.clip(colour[None, :] * tone[visible][:, None], 0.0, 0.95)
    canvas.albedo[index] = patch
    # A head that overgrows a white stone hides it: the label follows the coral.
    labels = canvas.bright[index]
    labels[visible] = 1 if bleached else 0
    canvas.bright[index] = labels


_FAMILY_PAINTERS: dict[str, Callable[[_Canvas, np.random.Generator], None]] = {
    "sand_ripples": _family_sand_ripples,
    "pebbles": _family_pebbles,
    "cobbles": _family_cobbles,
    "flat_rock": _family_flat_rock,
    "seagrass": _family_seagrass,
    "boulders": _family_boulders,
    "mixed_bright": _family_mixed_bright,
    "weak_seabed": _family_weak_seabed,
}


def _normals_from_height(height: np.ndarray, texel_m: float) -> np.ndarray:
    gx = (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1)) / (2 * texel_m)
    gy = (np.roll(height, -1, axis=0) - np.roll(height, 1, axis=0)) / (2 * texel_m)
    norm = np.sqrt(1 + gx**2 + gy**2)
    return np.stack([-gx / norm, -gy / norm, 1 / norm], axis=-1).astype(np.float32)


# Contrast of the fine multiplicative grain per family (0.15 where not named).
_GRAIN_STRENGTH = {"sand_ripples": 0.10, "pebbles": 0.12, "seagrass": 0.10, "weak_seabed": 0.03}


def build_seabed(spec: SeabedSpec) -> Seabed:
    """Paint the seabed of ``spec.family`` from ``spec.seed``; the same spec gives the same arrays."""
    rng = np.random.default_rng([spec.seed, KNOWN_FAMILIES.index(spec.family), 0x5EABED])
    canvas = _Canvas(spec)
    _FAMILY_PAINTERS[spec.family](canvas, rng)
    if spec.natural_texture:
        # A stream of its own: the family's layout (and every draw after it) is the same with
        # and without the overlay, so the two can be compared frame for frame.
        _add_natural_texture(canvas, np.random.default_rng([spec.seed, KNOWN_FAMILIES.index(spec.family), 0x7E27]),
                             spec.family)
    detail_size = 256
    grain = periodic_noise(detail_size, rng, wavelength_px=6.0, exponent=1.5)
    grain_strength = _GRAIN_STRENGTH.get(spec.family, 0.15)
    detail = np.clip(1.0 + grain_strength * grain, 0.5, 1.5).astype(np.float32)
    normal = _normals_from_height(canvas.height, spec.texel_m)
    return Seabed(height_m=canvas.height, albedo=canvas.albedo, normal=normal, bright_object=canvas.bright,
                  detail=detail, texel_m=spec.texel_m, detail_texel_m=spec.texel_m / 3.0, family=spec.family)
