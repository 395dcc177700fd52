"""A periodic, time-evolving water surface of capillary-gravity waves.

The surface is a sum of Fourier modes on an ``M x M`` grid over a square tile of side
``L`` (Tessendorf's FFT ocean), so it is periodic and one inverse FFT per component
gives heights or slopes at every grid point. Each mode moves with the finite-depth
capillary-gravity dispersion relation ``omega^2 = (g k + sigma/rho k^3) tanh(k h)``.

The directional spectrum is a saturation-range (Phillips) spectrum ``k^-4`` with a
low-wavenumber roll-off at the peak wavelength, a capillary/viscous cut-off and a
``cos^(2s)`` half-angle spreading about the wind direction. Its level is set from the
wind speed through the Cox-Munk clean-surface mean-square slope
``0.003 + 5.12e-3 U``, times a scale factor: the tile only holds waves shorter than
itself, and those are the ones that focus sunlight within a few metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from caustic_ros.errors import ConfigError

GRAVITY_MPS2 = 9.81
#: Surface tension over density of sea water, m^3/s^2 (0.074 N/m / 1025 kg/m^3).
SURFACE_TENSION_OVER_DENSITY = 0.074 / 1025.0


@dataclass(frozen=True)
class WaveConfig:
    """Sea state and the periodic tile the surface is computed on.

    Attributes:
        wind_speed_mps: wind speed 10 m above the water; sets the slope variance.
        wind_direction_rad: direction the waves travel to, world frame, from +x to +y.
        directional_spread: exponent ``s`` of ``cos^(2s)(delta/2)``; larger = narrower.
        peak_wavelength_m: longest waves carrying energy (below the tile size).
        capillary_cutoff_m: wavelength below which viscosity kills the ripples.
        slope_scale: multiplies the Cox-Munk mean-square slope (calmer < 1 < choppier).
        water_depth_m: depth for the ``tanh(k h)`` term of the dispersion relation.
        tile_size_m: side ``L`` of the periodic tile.
        grid_samples: ``M``, surface samples per tile side (a power of two is fastest).
        seed: seed of the random mode amplitudes and phases.
    """

    wind_speed_mps: float = 3.0
    wind_direction_rad: float = 0.0
    directional_spread: float = 4.0
    peak_wavelength_m: float = 0.6
    capillary_cutoff_m: float = 0.015
    slope_scale: float = 1.0
    water_depth_m: float = 1.5
    tile_size_m: float = 1.2
    grid_samples: int = 256
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.tile_size_m > 0 and self.grid_samples >= 16 and self.water_depth_m > 0):
            msg = f"invalid wave tile: {self.tile_size_m} m, {self.grid_samples} samples, depth {self.water_depth_m} m"
            raise ConfigError(msg)
        if not (0 < self.capillary_cutoff_m < self.peak_wavelength_m):
            msg = f"need 0 < capillary cutoff {self.capillary_cutoff_m} < peak wavelength {self.peak_wavelength_m}"
            raise ConfigError(msg)


@dataclass(frozen=True)
class SurfaceSlopes:
    """Surface slopes at one instant on the periodic tile.

    The heights themselves (millimetres) are not needed to refract sunlight onto a seabed
    metres below, so only the slopes are computed (one complex FFT for both).

    Attributes:
        slope_x: ``(M, M) float32`` d(height)/dx.
        slope_y: ``(M, M) float32`` d(height)/dy.
        tile_size_m: side of the tile; sample ``[i, j]`` lies at ``(j + 0.5, i + 0.5) * L / M``.
    """

    slope_x: np.ndarray
    slope_y: np.ndarray
    tile_size_m: float


def angular_frequency(k: np.ndarray, water_depth_m: float) -> np.ndarray:
    """Capillary-gravity dispersion ``omega(k)`` in rad/s for wavenumbers ``k`` in rad/m."""
    return np.sqrt((GRAVITY_MPS2 * k + SURFACE_TENSION_OVER_DENSITY * k**3) * np.tanh(k * water_depth_m))


def cox_munk_mean_square_slope(wind_speed_mps: float) -> float:
    """Total mean-square slope of a clean sea surface (Cox and Munk 1954)."""
    return 0.003 + 5.12e-3 * max(wind_speed_mps, 0.0)


@dataclass(frozen=True)
class _Modes:
    kx: np.ndarray
    ky: np.ndarray
    omega: np.ndarray
    h0: np.ndarray
    h0_minus_conj: np.ndarray


@lru_cache(maxsize=8)
def _modes(config: WaveConfig) -> _Modes:
    m = config.grid_samples
    frequencies = np.fft.fftfreq(m, d=config.tile_size_m / m) * 2.0 * np.pi
    kx, ky = np.meshgrid(frequencies, frequencies)
    k = np.hypot(kx, ky)
    k_safe = np.where(k > 0, k, 1.0)
    k_peak = 2.0 * np.pi / config.peak_wavelength_m
    k_cut = 2.0 * np.pi / config.capillary_cutoff_m
    theta = np.arctan2(ky, kx) - config.wind_direction_rad
    spreading = np.abs(np.cos(theta / 2.0)) ** (2.0 * config.directional_spread)
    spectrum = k_safe**-4 * np.exp(-1.25 * (k_peak / k_safe) ** 2) * np.exp(-((k_safe / k_cut) ** 2)) * spreading
    spectrum[k == 0] = 0.0
    dk = 2.0 * np.pi / config.tile_size_m
    variance = spectrum * dk * dk
    # Slope variance of the expected field, sum |k|^2 E|h|^2, normalised to the target.
    target = config.slope_scale * cox_munk_mean_square_slope(config.wind_speed_mps)
    variance *= target / max(float(np.sum(k**2 * variance)), 1e-30)
    rng = np.random.default_rng(config.seed)
    gaussian = rng.standard_normal((2, m, m))
    # E|h0|^2 = variance / 2: h(k, t) adds h0(k) and conj(h0(-k)), two independent draws.
    h0 = np.sqrt(variance / 4.0) * (gaussian[0] + 1j * gaussian[1])
    # Index of -k for every k on the FFT grid.
    h0_minus = np.roll(np.flip(h0, axis=(0, 1)), 1, axis=(0, 1))
    return _Modes(kx=kx, ky=ky, omega=angular_frequency(k, config.water_depth_m),
                  h0=h0, h0_minus_conj=np.conj(h0_minus))


def _spectrum_at(config: WaveConfig, time_s: float) -> tuple[_Modes, np.ndarray]:
    modes = _modes(config)
    phase = np.exp(1j * modes.omega * time_s)
    # h(k, t) = h0(k) e^{i w t} + conj(h0(-k)) e^{-i w t} is Hermitian, so fields are real.
    return modes, modes.h0 * phase + modes.h0_minus_conj * np.conj(phase)


def surface_at(config: WaveConfig, time_s: float) -> SurfaceSlopes:
    """Slopes of the surface at ``time_s`` (any real time; periodic in space).

    Args:
        config: sea state and tile.
        time_s: time in seconds; the same config and time give the same surface.

    Returns:
        The slopes on the ``M x M`` grid.
    """
    modes, spectrum = _spectrum_at(config, time_s)
    # Both slope spectra are Hermitian, so one complex transform carries the two real
    # fields: x-slope in the real part, y-slope in the imaginary part.
    slopes = np.fft.ifft2(1j * modes.kx * spectrum - modes.ky * spectrum) * config.grid_samples**2
    return SurfaceSlopes(slope_x=slopes.real.astype(np.float32), slope_y=slopes.imag.astype(np.float32),
                         tile_size_m=config.tile_size_m)


def surface_height_at(config: WaveConfig, time_s: float) -> np.ndarray:
    """``(M, M) float32`` surface elevation above the mean level at ``time_s``."""
    _, spectrum = _spectrum_at(config, time_s)
    return (np.fft.ifft2(spectrum).real * config.grid_samples**2).astype(np.float32)
