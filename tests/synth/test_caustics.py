"""The caustic field: energy conservation, focusing, dispersion, sun-disc blur."""

from __future__ import annotations

import numpy as np
import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.synth.caustics import (
    CausticField,
    SunDirection,
    calm_refracted_direction,
    caustic_field,
    refract,
    sun_disc_sigma,
)
from caustic_ros.synth.waves import WaveConfig, surface_at

WAVES = WaveConfig(peak_wavelength_m=0.3, capillary_cutoff_m=0.1, slope_scale=0.2, tile_size_m=1.2,
                   grid_samples=128, water_depth_m=1.0, seed=2)


@pytest.fixture(scope="module")
def field() -> CausticField:
    return caustic_field(surface_at(WAVES, 1.0), SunDirection(50.0, 30.0), (0.5, 1.0, 3.0), bins=256)


def test_irradiance_has_mean_one_over_the_periodic_tile_in_every_channel_and_depth(field: CausticField) -> None:
    means = field.tiles.mean(axis=(1, 2), dtype=np.float64)
    np.testing.assert_allclose(means, 1.0, atol=1e-4)
    assert field.tiles.min() >= -1e-4


def test_waves_focus_sunlight_into_bright_lines_and_dark_cells(field: CausticField) -> None:
    green = field.tiles[1, :, :, 1]
    assert green.max() > 3.0
    assert np.mean(green < 0.7) > 0.2
    assert np.mean(green > 1.5) < 0.3


def test_deep_caustics_are_softer_than_shallow_ones(field: CausticField) -> None:
    shallow, deep = field.tiles[0, :, :, 1], field.tiles[2, :, :, 1]
    assert np.abs(np.diff(deep, axis=1)).mean() < np.abs(np.diff(shallow, axis=1)).mean()
    assert sun_disc_sigma(3.0, 0.002, 0.0) == pytest.approx(6 * sun_disc_sigma(0.5, 0.002, 0.0))


def test_dispersion_separates_the_red_and_blue_networks_along_the_sun_azimuth(field: CausticField) -> None:
    blue, red = field.tiles[2, :, :, 0], field.tiles[2, :, :, 2]
    assert not np.allclose(blue, red, atol=0.05)
    # Blue bends more, so it lands closer under the sun than red: find the shift by FFT cross-correlation.
    correlation = np.fft.ifft2(np.fft.fft2(blue - 1) * np.conj(np.fft.fft2(red - 1))).real
    dy, dx = np.unravel_index(np.argmax(correlation), correlation.shape)
    dx = (dx + 128) % 256 - 128
    dy = (dy + 128) % 256 - 128
    assert (dx, dy) != (0, 0)
    azimuth = np.deg2rad(30.0)
    assert dx * np.cos(azimuth) + dy * np.sin(azimuth) > 0


def test_snell_refraction_bends_rays_towards_the_normal() -> None:
    incident = SunDirection(30.0, 0.0).incident_direction()
    refracted = refract(incident, np.array([0.0, 0.0, 1.0]), 1 / 1.335)
    sin_in = np.hypot(incident[0], incident[1])
    assert np.hypot(refracted[0], refracted[1]) == pytest.approx(sin_in / 1.335)
    assert np.linalg.norm(refracted) == pytest.approx(1.0)
    assert calm_refracted_direction(SunDirection(90.0, 0.0)) == pytest.approx([0, 0, -1])


def test_bad_depths_and_sun_are_refused() -> None:
    with pytest.raises(ConfigError):
        caustic_field(surface_at(WAVES, 0.0), SunDirection(), (1.0, 0.5), bins=64)
    with pytest.raises(ConfigError):
        SunDirection(elevation_deg=-5.0)
