"""Natural seabed texture (caustic_ros/synth/seabed.py) and the widening factors (caustic_ros/synth/scene.py)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.synth.scene import WIDENING_FACTORS, parse_widening, sample_scene_config, widened_scene
from caustic_ros.synth.seabed import SCENE_FAMILIES, SeabedSpec, build_seabed


def _luminance(albedo: np.ndarray) -> np.ndarray:
    return albedo @ np.array([0.114, 0.587, 0.299], np.float32)


def _fine_contrast(image: np.ndarray) -> float:
    """Standard deviation of what a 2-cell blur removes: the grain of the texture."""
    return float(np.std(image - cv2.GaussianBlur(image, (0, 0), 2.0)))


@pytest.mark.parametrize("family", SCENE_FAMILIES)
def test_natural_texture_adds_grain_and_keeps_the_family_and_its_bright_objects(family: str) -> None:
    spec = SeabedSpec(family=family, seed=11, texel_m=0.004, texels=256)
    plain = build_seabed(spec)
    natural = build_seabed(dataclasses.replace(spec, natural_texture=True))
    plain_luma, natural_luma = _luminance(plain.albedo), _luminance(natural.albedo)
    assert _fine_contrast(natural_luma) > 1.2 * _fine_contrast(plain_luma)
    # The overlay recolours the seabed but leaves its brightness in the family's range.
    assert 0.5 < natural_luma.mean() / plain_luma.mean() < 2.0
    assert np.all(natural.albedo >= 0) and np.all(natural.albedo <= 0.95)
    # What is labelled bright (fragments and bleached coral added, stones under coral removed)
    # is still what is bright.
    bright = natural.bright_object == 1
    if bright.any():
        assert natural_luma[bright].mean() > 1.5 * natural_luma[~bright].mean()
    assert np.isfinite(natural.normal).all()


def test_natural_texture_stays_seamless_across_the_tile_edge() -> None:
    seabed = build_seabed(SeabedSpec(family="sand_ripples", seed=4, texel_m=0.004, texels=256, natural_texture=True))
    luma = _luminance(seabed.albedo)
    across_edge = np.abs(luma[:, 0] - luma[:, -1]).mean()
    inside = np.abs(luma[:, 1:] - luma[:, :-1]).mean()
    assert across_edge < 1.5 * inside


def test_the_same_spec_gives_the_same_natural_seabed() -> None:
    spec = SeabedSpec(family="boulders", seed=9, texel_m=0.004, texels=128, natural_texture=True)
    a, b = build_seabed(spec), build_seabed(spec)
    assert np.array_equal(a.albedo, b.albedo) and np.array_equal(a.height_m, b.height_m)


def test_leaving_out_a_factor_changes_only_what_it_changes() -> None:
    base = sample_scene_config("pebbles", np.random.default_rng(3))
    changed = {factor: 0 for factor in WIDENING_FACTORS}
    for seed in range(40):
        full, full_shade = widened_scene(base, np.random.default_rng(seed))
        for factor in WIDENING_FACTORS:
            partial, shade = widened_scene(base, np.random.default_rng(seed), set(WIDENING_FACTORS) - {factor})
            differs = {"oblique": full.camera_tilt_deg != partial.camera_tilt_deg,
                       "deep": full.water_depth_m != partial.water_depth_m,
                       "overexposed": full.sensor.exposure_target != partial.sensor.exposure_target,
                       "vignetting": full.sensor.vignetting != partial.sensor.vignetting,
                       "shade": full_shade != shade,
                       "natural_texture": full.seabed.natural_texture != partial.seabed.natural_texture}
            assert not any(value for name, value in differs.items() if name != factor)
            # Deeper water keeps the camera's height above the seabed (the rasters are sized for it).
            assert partial.camera_altitude_m == base.camera_altitude_m < partial.water_depth_m
            changed[factor] += differs[factor]
    assert all(count > 0 for count in changed.values())
    unwidened, shade = widened_scene(base, np.random.default_rng(0), ())
    assert unwidened == base and shade is None


def test_widening_factors_parse_from_the_command_line_form() -> None:
    assert parse_widening("all") == frozenset(WIDENING_FACTORS)
    assert parse_widening("none") == frozenset()
    assert parse_widening("shade, oblique") == {"shade", "oblique"}
    with pytest.raises(ConfigError, match="unknown widening factor sunset"):
        parse_widening("shade,sunset")
    with pytest.raises(ConfigError, match="unknown widening factor"):
        widened_scene(sample_scene_config("pebbles", np.random.default_rng(1)), np.random.default_rng(1), ("fog",))
