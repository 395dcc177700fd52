"""Rendered frames: determinism, ground truth, geometry and labels."""

from __future__ import annotations

import numpy as np
import pytest

from caustic_ros.errors import GeometryError
from caustic_ros.synth.camera import PinholeCamera
from caustic_ros.synth.render import nominal_pose, render_frame
from caustic_ros.synth.scene import SceneConfig, sample_scene_config
from caustic_ros.synth.seabed import SCENE_FAMILIES

CAMERA = PinholeCamera.from_fov(160, 120)


def _config(family: str, seed: int = 0) -> SceneConfig:
    return sample_scene_config(family, np.random.default_rng(seed), seabed_texels=256)


def test_the_same_scene_time_pose_and_seed_give_byte_identical_arrays() -> None:
    config = _config("pebbles")
    first = render_frame(config, time_s=1.5, camera=CAMERA, seed=7)
    second = render_frame(_config("pebbles"), time_s=1.5, camera=CAMERA, seed=7)
    for name in ("image", "reference", "mask", "depth", "bright_object_mask", "irradiance"):
        assert np.array_equal(getattr(first, name), getattr(second, name)), name
    other_seed = render_frame(config, time_s=1.5, camera=CAMERA, seed=8)
    assert not np.array_equal(first.image, other_seed.image)


def test_frames_have_the_documented_layout() -> None:
    frame = render_frame(_config("cobbles"), time_s=0.0, camera=CAMERA)
    assert frame.image.shape == frame.reference.shape == (120, 160, 3)
    assert frame.image.dtype == frame.reference.dtype == frame.mask.dtype == np.uint8
    assert frame.mask.shape == frame.depth.shape == frame.bright_object_mask.shape == (120, 160)
    assert frame.depth.dtype == np.float32 and frame.bright_object_mask.dtype == bool
    assert set(np.unique(frame.mask)) <= {0, 255}
    assert frame.pose.shape == (4, 4) and frame.K.shape == (3, 3)
    assert frame.family == "cobbles"


def test_caustic_frames_have_a_realistic_mask_coverage_on_brightened_pixels() -> None:
    for family in ("sand_ripples", "flat_rock", "seagrass"):
        frame = render_frame(_config(family, 3), time_s=2.0, camera=CAMERA)
        coverage = np.mean(frame.mask > 0)
        assert 0.05 < coverage < 0.5, family
        caustic = frame.mask > 0
        assert frame.irradiance[caustic].mean() > 1.3 > frame.irradiance[~caustic].mean()


def test_a_calm_surface_gives_an_empty_mask() -> None:
    frame = render_frame(_config("sand_ripples"), time_s=0.0, camera=CAMERA, calm_surface=True)
    assert not frame.mask.any()
    assert np.abs(frame.image.astype(int) - frame.reference.astype(int)).mean() < 4


def test_caustics_move_with_wave_time() -> None:
    config = _config("flat_rock")
    now = render_frame(config, time_s=1.0, camera=CAMERA)
    later = render_frame(config, time_s=1.5, camera=CAMERA)
    assert np.mean((now.mask > 0) != (later.mask > 0)) > 0.05
    assert np.array_equal(now.depth, later.depth)


def test_depth_is_the_camera_height_at_the_image_centre_for_a_nadir_camera() -> None:
    config = _config("sand_ripples", 4)
    pose = nominal_pose(config)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
    frame = render_frame(config, time_s=0.0, camera=CAMERA, pose=pose)
    assert frame.depth[60, 80] == pytest.approx(pose[2, 3], abs=0.06)
    assert frame.depth.min() > 0


def test_the_blue_green_cast_grows_with_range() -> None:
    shallow = render_frame(sample_scene_config("sand_ripples", np.random.default_rng(1), depth_range_m=(0.6, 0.6),
                                               seabed_texels=256), time_s=0.0, camera=CAMERA)
    deep = render_frame(sample_scene_config("sand_ripples", np.random.default_rng(1), depth_range_m=(3.0, 3.0),
                                            seabed_texels=256), time_s=0.0, camera=CAMERA)

    def red_share(image: np.ndarray) -> float:
        return float(image[..., 2].mean() / image.mean())

    assert red_share(deep.reference) < red_share(shallow.reference)


@pytest.mark.parametrize("family", SCENE_FAMILIES)
def test_every_family_renders_with_caustics(family: str) -> None:
    frame = render_frame(_config(family, 2), time_s=0.5, camera=CAMERA)
    assert 0.02 < np.mean(frame.mask > 0) < 0.6
    assert 30 < frame.reference.mean() < 200


def test_mixed_bright_scenes_label_their_bright_objects() -> None:
    fractions = []
    for seed in range(3):
        config = _config("mixed_bright", seed)
        frame = render_frame(config, time_s=0.0, camera=CAMERA)
        fractions.append(frame.bright_object_mask.mean())
    assert max(fractions) > 0.005


def test_a_camera_outside_the_water_is_refused() -> None:
    config = _config("pebbles")
    pose = nominal_pose(config)
    pose[2, 3] = config.water_depth_m + 0.5
    with pytest.raises(GeometryError):
        render_frame(config, time_s=0.0, camera=CAMERA, pose=pose)


def test_unlit_bright_objects_leave_out_object_pixels_that_caustic_light_reaches() -> None:
    # On white objects a caustic often saturates the image: the mask misses it, the light does not.
    unlit_total = missed_light = 0
    for seed in range(3):
        frame = render_frame(_config("mixed_bright", seed), time_s=0.0, camera=CAMERA)
        unlit = frame.unlit_bright_objects
        assert not np.any(unlit & ~frame.bright_object_mask)
        assert not np.any(unlit & (frame.mask > 0))
        assert np.all(frame.irradiance[unlit] <= 1.0)
        unlit_total += int(unlit.sum())
        missed_light += int(np.count_nonzero(frame.bright_object_mask & (frame.mask == 0) & ~unlit))
    assert unlit_total > 0
    assert missed_light > 0


def test_the_gain_is_the_seen_light_over_the_calm_light() -> None:
    config = _config("sand_ripples")
    frame = render_frame(config, time_s=2.0, camera=CAMERA, seed=1)
    calm = render_frame(config, time_s=2.0, camera=CAMERA, seed=1, calm_surface=True)
    assert np.allclose(calm.gain, 1.0, atol=1e-5)
    assert frame.gain.dtype == np.float32 and frame.gain.shape == (120, 160)
    # Sky light and the water column dilute the sun's own (green) gain.
    lit = frame.irradiance > 1.0
    assert frame.gain[lit].mean() < frame.irradiance[lit].mean()
    assert (frame.gain >= 1.3).mean() > 0.05 and (frame.gain < 1.0).mean() > 0.3


def test_shade_keeps_the_caustics_off_and_the_horizon_is_open_water() -> None:
    import dataclasses

    config = _config("sand_ripples")
    sunny = render_frame(config, time_s=2.0, camera=CAMERA, seed=1)
    shaded = render_frame(config, time_s=2.0, camera=CAMERA, seed=1, shade_seed=3)
    assert (shaded.gain >= 1.3).mean() < (sunny.gain >= 1.3).mean()
    level = render_frame(dataclasses.replace(config, camera_tilt_deg=90.0), time_s=2.0, camera=CAMERA, seed=1)
    upper = level.gain[:50]
    assert np.allclose(upper, 1.0, atol=1e-3)  # above the horizon: no seabed, no caustics
    assert level.image[:50].std() < level.image[70:].std()


def test_far_oblique_seabed_shows_blurred_caustics_of_the_same_mean_light() -> None:
    from caustic_ros.synth.render import cached_caustic_field

    config = _config("sand_ripples")
    field = cached_caustic_field(config, 2.0)
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 5, (60, 60)).astype(np.float32)
    y = rng.uniform(0, 5, (60, 60)).astype(np.float32)
    depth = np.full((60, 60), config.water_depth_m, np.float32)
    point = field.sample(x, y, depth)[..., 1]
    near = field.sample(x, y, depth, footprint_texels=np.ones_like(x))[..., 1]
    far = field.sample(x, y, depth, footprint_texels=np.full_like(x, 40.0))[..., 1]
    assert np.array_equal(point, near)  # small footprints are point-sampled as before
    assert far.std() < 0.5 * point.std()
    assert abs(far.mean() - 1.0) < 0.1 and abs(point.mean() - 1.0) < 0.2
