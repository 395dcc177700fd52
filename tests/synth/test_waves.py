"""The water surface: capillary-gravity dispersion, periodic FFT tile, wind-set slopes."""

from __future__ import annotations

import numpy as np
import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.synth.waves import (
    GRAVITY_MPS2,
    WaveConfig,
    angular_frequency,
    cox_munk_mean_square_slope,
    surface_at,
)


def test_dispersion_is_gravity_waves_for_long_and_capillary_waves_for_short_wavelengths() -> None:
    long_k, short_k = 2 * np.pi / 1.0, 2 * np.pi / 0.003
    assert angular_frequency(np.array(long_k), 100.0) == pytest.approx(np.sqrt(GRAVITY_MPS2 * long_k), rel=1e-3)
    assert angular_frequency(np.array(short_k), 100.0) == pytest.approx(np.sqrt(0.074 / 1025 * short_k**3), rel=0.05)


def test_phase_speed_has_the_capillary_gravity_minimum_near_23_cm_per_s() -> None:
    k = np.linspace(50, 1000, 2000)
    speed = angular_frequency(k, 10.0) / k
    assert speed.min() == pytest.approx(0.23, abs=0.01)
    assert 2 * np.pi / k[np.argmin(speed)] == pytest.approx(0.017, abs=0.002)


def test_shallow_water_slows_long_waves() -> None:
    k = np.array(2 * np.pi / 2.0)
    assert angular_frequency(k, 0.3) < 0.9 * angular_frequency(k, 50.0)


def test_surface_slopes_follow_the_wind_through_the_cox_munk_variance() -> None:
    calm = surface_at(WaveConfig(wind_speed_mps=1.0, seed=3), 0.0)
    windy = surface_at(WaveConfig(wind_speed_mps=8.0, seed=3), 0.0)
    calm_mss = float(np.mean(calm.slope_x**2 + calm.slope_y**2))
    windy_mss = float(np.mean(windy.slope_x**2 + windy.slope_y**2))
    assert windy_mss / calm_mss == pytest.approx(cox_munk_mean_square_slope(8.0) / cox_munk_mean_square_slope(1.0),
                                                 rel=1e-6)
    assert calm_mss == pytest.approx(cox_munk_mean_square_slope(1.0), rel=0.15)


def test_slopes_point_along_the_wind_direction() -> None:
    surface = surface_at(WaveConfig(wind_direction_rad=0.0, directional_spread=10.0, seed=1), 0.0)
    assert np.mean(surface.slope_x**2) > 3 * np.mean(surface.slope_y**2)


def test_the_surface_moves_with_time_and_repeats_for_the_same_time() -> None:
    config = WaveConfig(seed=5)
    now, later = surface_at(config, 2.0), surface_at(config, 2.1)
    assert np.array_equal(now.slope_x, surface_at(config, 2.0).slope_x)
    assert not np.allclose(now.slope_x, later.slope_x, atol=1e-3)


def test_invalid_wave_tiles_are_refused() -> None:
    with pytest.raises(ConfigError):
        WaveConfig(capillary_cutoff_m=1.0, peak_wavelength_m=0.5)
    with pytest.raises(ConfigError):
        WaveConfig(grid_samples=4)
