"""Masked features: margins, bucketing, cross-checked matching, tracking, stereo, normalisation."""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import cv2
import numpy as np
import pytest

from caustic_ros.core.feature_tracker import FeatureTracker
from caustic_ros.core.features import (
    FeatureConfig,
    detect_features,
    detect_prepared,
    fill_cells_evenly,
    match_descriptors,
    match_inliers,
    prepare_image,
    shi_tomasi_corners,
    support_radii,
    track_points_lk,
    tracks_return,
)
from caustic_ros.core.stereo_features import stereo_correspondences
from caustic_ros.errors import ConfigError, GeometryError, ImageEncodingError

WIDTH, HEIGHT = 320, 240


def _texture(seed: int = 0, size: int = 700) -> np.ndarray:
    """A large non-repeating grey seabed texture with blobs of many sizes."""
    rng = np.random.default_rng(seed)
    base = rng.random((size, size)).astype(np.float32)
    texture = sum(cv2.GaussianBlur(base, (0, 0), s) * w for s, w in ((1.5, 0.6), (4, 1.0), (12, 1.5)))
    texture = (texture - texture.min()) / (texture.max() - texture.min())
    return (30 + 190 * texture).astype(np.uint8)


def _view(texture: np.ndarray, x0: float, y0: float) -> np.ndarray:
    shift = np.float32([[1, 0, -x0], [0, 1, -y0]])
    return cv2.warpAffine(texture, shift, (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR)


def _lines_mask(phase: float = 0.0) -> np.ndarray:
    """``(H, W) uint8`` caustic-like network of thin lines, 255 = caustic."""
    y, x = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    field = np.sin(x / 30.0 + phase) + np.sin(y / 34.0 - phase) + np.sin((x + y) / 45.0)
    return np.where(np.abs(field - 1.0) < 0.1, np.uint8(255), np.uint8(0))


@pytest.mark.parametrize("detector", ["brisk", "orb", "sift", "akaze", "shi_tomasi"])
def test_no_feature_has_a_caustic_within_its_margin(detector: str) -> None:
    image = _view(_texture(), 50, 50)
    mask = _lines_mask()
    # The default normalisation scale suits corners; blob detectors want the plain image here.
    config = FeatureConfig(detector=detector, margin_scale=0.5 if detector in ("sift", "akaze") else 0.25,
                           max_features=2000, normalise=detector == "shi_tomasi")
    features = detect_features(image, mask, config)
    assert len(features) >= 5
    caustic = np.argwhere(mask > 0)[:, ::-1].astype(np.float32)  # (K, 2) u, v
    radii = support_radii(features.sizes, config)
    gaps = np.linalg.norm(features.points[:, None, :] - caustic[None, :, :], axis=2).min(axis=1)
    assert np.all(gaps > radii), (gaps - radii).min()
    # Without the mask, features do lie there: the check above is not vacuous.
    unmasked = detect_features(image, None, config)
    unmasked_gaps = np.linalg.norm(unmasked.points[:, None, :] - caustic[None, :, :], axis=2).min(axis=1)
    assert np.any(unmasked_gaps <= support_radii(unmasked.sizes, config))


def _cell_counts(points: np.ndarray, columns: int = 8, rows: int = 6) -> np.ndarray:
    column = np.clip((points[:, 0] * columns / WIDTH).astype(int), 0, columns - 1)
    row = np.clip((points[:, 1] * rows / HEIGHT).astype(int), 0, rows - 1)
    return np.bincount(row * columns + column, minlength=columns * rows)


def _weak_seabed_with_a_board(seed: int = 0) -> np.ndarray:
    """Fine low-contrast texture (about 4 grey levels) with one black-and-white checkerboard,
    a flat patch of silt in the top right cell, sensor noise and JPEG, as a camera gives it."""
    texture = _view(_texture(), 40, 40).astype(np.float32)
    image = 100.0 + 0.5 * (texture - cv2.GaussianBlur(texture, (0, 0), 6))
    y, x = np.mgrid[0:HEIGHT, 0:WIDTH]
    board = (x >= 130) & (x < 190) & (y >= 90) & (y < 138)
    image[board] = np.where(((x[board] - 130) // 6 + (y[board] - 90) // 6) % 2 == 0, 235.0, 20.0)
    image[:40, 280:] = 100.0
    image += 2.0 * np.random.default_rng(seed).standard_normal(image.shape)
    grey = np.clip(image, 0, 255).astype(np.uint8)
    return cv2.imdecode(cv2.imencode(".jpg", grey, [cv2.IMWRITE_JPEG_QUALITY, 90])[1], cv2.IMREAD_GRAYSCALE)


def test_one_strong_object_does_not_take_the_budget_and_a_flat_cell_stays_empty() -> None:
    config = FeatureConfig()
    for seed in range(3):
        image = _weak_seabed_with_a_board(seed)
        features = detect_features(image, None, config)
        counts = _cell_counts(features.points)
        assert 200 <= len(features) <= config.max_features
        # Every cell of texture gets its share before the board's cells take more.
        assert np.count_nonzero(counts) >= 46, counts.reshape(6, 8)
        assert counts[7] <= 1  # the flat silt: noise only
        # A threshold relative to the whole image's strongest corner leaves the sand empty.
        whole_image = shi_tomasi_corners(prepare_image(image, None, config).grey, None, max_corners=1000,
                                         quality_level=config.quality_level, min_distance_px=config.min_distance_px,
                                         block_size=3)
        assert np.count_nonzero(_cell_counts(whole_image)) <= 12


def test_the_noise_floor_keeps_a_frame_of_noise_nearly_empty() -> None:
    noise = np.random.default_rng(7).standard_normal((HEIGHT, WIDTH))
    grey = np.clip(128.0 + 2.0 * noise, 0, 255).astype(np.uint8)  # the default model's noise at mid-grey
    assert len(detect_features(grey)) <= 3
    # Without the floor every cell fills with noise corners.
    assert len(detect_features(grey, None, FeatureConfig(noise_std_grey=0.0))) == FeatureConfig().max_features
    # The floor follows the camera: a noisier one is declared, texture of that level is noise.
    texture = _view(_texture(), 0, 0)
    assert len(detect_features(texture)) >= 200
    assert len(detect_features(texture, None, FeatureConfig(noise_std_grey=40.0))) < 50


def test_bucketing_fills_the_emptiest_cells_first() -> None:
    cells = np.array([0, 0, 0, 0, 1, 2, 2])
    priority = np.array([4.0, 3.0, 2.0, 1.0, 9.0, 5.0, 6.0])
    taken = fill_cells_evenly(cells, priority, np.zeros(3, np.int64), 5)
    # One per cell (strongest first within a level), then the second of each cell.
    assert taken.tolist() == [4, 6, 0, 5, 1]
    # A cell holding two already waits until the others have as many.
    assert fill_cells_evenly(cells, priority, np.array([2, 0, 0]), 3).tolist() == [4, 6, 5]
    assert len(fill_cells_evenly(cells, priority, np.zeros(3, np.int64), 0)) == 0


@pytest.mark.parametrize("detector", ["brisk", "orb", "sift", "akaze", "shi_tomasi"])
def test_max_features_caps_every_detector(detector: str) -> None:
    image = _view(_texture(), 10, 10)
    config = FeatureConfig(detector=detector, max_features=100, normalise=detector == "shi_tomasi")
    features = detect_features(image, None, config)
    assert 50 <= len(features) <= 100
    kept = np.zeros((60, 2), np.float32) + np.linspace(20, 300, 60)[:, None]
    new = detect_prepared(prepare_image(image, None, config), config, occupied=kept)
    assert len(new) <= 40


def test_cross_check_drops_asymmetric_matches() -> None:
    rng = np.random.default_rng(1)
    b = rng.integers(0, 256, (3, 32), dtype=np.uint8)
    a = b.copy()
    a[1] = b[0]
    a[1, :2] ^= 0xFF  # a[1] is near b[0] but a[0] is nearer: b[0] -> a[0] only
    a[2, :8] ^= 0xFF
    pairs = match_descriptors(a, b)
    assert pairs.tolist() == [[0, 0], [2, 2]]
    float_pairs = match_descriptors(a.astype(np.float32), b.astype(np.float32))
    assert [0, 0] in float_pairs.tolist() and [1, 0] not in float_pairs.tolist()


def test_ratio_test_drops_ambiguous_matches() -> None:
    rng = np.random.default_rng(2)
    b = rng.integers(0, 256, (2, 32), dtype=np.uint8)
    b[1] = b[0]
    b[1, 0] ^= 0x01  # two near-identical candidates, 1 bit apart
    a = b[:1].copy()
    a[0, 5] ^= 0xFF  # 8 bits from b[0], 9 from b[1]: mutual nearest, but ambiguous
    assert len(match_descriptors(a, b)) == 1
    assert len(match_descriptors(a, b, ratio=0.8)) == 0


def test_tracker_keeps_ids_on_a_translated_image_and_measures_velocity() -> None:
    texture = _texture()
    tracker = FeatureTracker(FeatureConfig())
    first = tracker.track(_view(texture, 100, 100), None, 10.0)
    second = tracker.track(_view(texture, 103, 101), None, 10.1)  # image content moves by (-3, -1) px
    assert len(first) > 50
    old = second.ages > 0
    assert old.sum() > 0.8 * len(first)
    assert set(second.ids[old]) <= set(first.ids)
    before = {int(i): p for i, p in zip(first.ids, first.points)}
    moved = np.array([second.points[k] - before[int(i)] for k, i in enumerate(second.ids) if old[k]])
    np.testing.assert_allclose(np.median(moved, axis=0), [-3.0, -1.0], atol=0.05)
    np.testing.assert_allclose(np.median(second.velocities[old], axis=0), [-30.0, -10.0], atol=0.5)
    assert np.all(second.ages[old] == 1) and np.all(second.ages[~old] == 0)
    assert not set(second.ids[~old]) & set(first.ids)
    assert second.points.dtype == np.float32 and second.ids.dtype == np.int64 and second.ages.dtype == np.int32


def test_descriptor_tracking_keeps_ids_too() -> None:
    texture = _texture()
    tracker = FeatureTracker(FeatureConfig(detector="brisk", tracking="descriptor", normalise=False))
    first = tracker.track(_view(texture, 100, 100), None, 0.0)
    second = tracker.track(_view(texture, 102, 100), None, 0.05)
    old = second.ages > 0
    assert old.sum() > 0.5 * len(first)
    np.testing.assert_allclose(np.median(second.velocities[old], axis=0), [-40.0, 0.0], atol=1.0)


def test_tracked_and_new_features_never_exceed_max_features() -> None:
    texture = _texture()
    tracker = FeatureTracker(FeatureConfig(max_features=100))
    for frame in range(6):
        features = tracker.track(_view(texture, 100 + 2 * frame, 100 + frame), None, 0.1 * frame)
        assert len(features) <= 100
        assert len(np.unique(features.ids)) == len(features)
    assert (features.ages > 0).sum() > 60


def test_a_tracker_over_its_cap_keeps_the_longest_lived_tracks_of_every_cell() -> None:
    texture = _texture()
    tracker = FeatureTracker(FeatureConfig(max_features=200))
    tracker.track(_view(texture, 100, 100), None, 0.0)
    second = tracker.track(_view(texture, 101, 100), None, 0.1)
    oldest = set(second.ids[second.ages == 1].tolist())
    # A smaller cap from here on: the tracks alone exceed it.
    tracker.config = dataclasses.replace(tracker.config, max_features=48)
    third = tracker.track(_view(texture, 102, 100), None, 0.2)
    assert len(third) == 48
    assert np.all(third.ages == 2) and set(third.ids.tolist()) <= oldest
    assert np.count_nonzero(_cell_counts(third.points)) >= 40  # one per cell, not the strongest cell's


def test_tracker_drops_features_a_caustic_sweeps_over() -> None:
    texture = _texture()
    tracker = FeatureTracker(FeatureConfig())
    first = tracker.track(_view(texture, 100, 100), None, 0.0)
    mask = np.zeros((HEIGHT, WIDTH), np.uint8)
    mask[:, : WIDTH // 2] = 255
    second = tracker.track(_view(texture, 100, 100), mask, 0.05)
    assert np.all(second.points[:, 0] > WIDTH // 2)
    survivors = second.ages > 0
    assert 0 < survivors.sum() < len(first)


def test_forward_backward_check_rejects_a_bad_track() -> None:
    texture = _texture()
    previous = _view(texture, 100, 100)
    current = _view(texture, 102, 100)
    # A patch that changes completely between the frames: KLT lands somewhere, but not back.
    current[100:140, 140:180] = _view(_texture(seed=9), 0, 0)[100:140, 140:180]
    points = np.float32([[60, 60], [160, 120], [250, 180]])
    _, kept_plain = track_points_lk(previous, current, points, window_px=15, levels=2)
    tracked, kept = track_points_lk(previous, current, points, window_px=15, levels=2, fb_max_px=0.5)
    assert kept.tolist() == [True, False, True]
    assert kept_plain[1]  # the forward pass alone accepts it
    np.testing.assert_allclose(tracked[kept], points[kept] - [2, 0], atol=0.1)


def test_the_backward_check_on_candidates_only_agrees_with_the_full_one() -> None:
    texture = _texture()
    previous = _view(texture, 100, 100)
    current = _view(texture, 102, 100)
    current[100:140, 140:180] = _view(_texture(seed=9), 0, 0)[100:140, 140:180]
    points = np.float32([[60, 60], [160, 120], [250, 180], [30, 200], [200, 40]])
    tracked, forward = track_points_lk(previous, current, points, window_px=15, levels=2)
    _, full = track_points_lk(previous, current, points, window_px=15, levels=2, fb_max_px=0.5)
    candidates = forward.copy()
    candidates[3] = False  # dropped for another reason before the check
    kept = tracks_return(previous, current, points, tracked, candidates, window_px=15, levels=2, fb_max_px=0.5)
    assert kept.tolist() == (full & candidates).tolist()
    assert not tracks_return(previous, current, points, tracked, np.zeros(5, bool), window_px=15, levels=2,
                             fb_max_px=0.5).any()


def test_supports_checked_without_a_distance_map_agree_with_the_exact_distance() -> None:
    rng = np.random.default_rng(5)
    blobs = cv2.GaussianBlur(rng.random((HEIGHT, WIDTH)).astype(np.float32), (0, 0), 4)
    mask = np.where(blobs > np.quantile(blobs, 0.85), np.uint8(255), np.uint8(0))
    image = _view(_texture(), 0, 0)
    config = FeatureConfig()
    with_map = prepare_image(image, mask, config)
    without = prepare_image(image, mask, config, distances=False)
    assert without.clean_distance is None and without.clean is not None
    points = rng.uniform([-5, -5], [WIDTH + 5, HEIGHT + 5], (2000, 2)).astype(np.float32)
    points[:4] = [[0, 0], [WIDTH - 1, HEIGHT - 1], [np.nan, 3], [2.5, 7.5]]
    radii = rng.uniform(0.0, 14.0, len(points)).astype(np.float32)
    # The map is the 5x5 mask's approximation of the Euclidean distance the pixels give exactly.
    exact = cv2.distanceTransform(with_map.clean, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    inside = np.isfinite(points).all(axis=1) & (points[:, 0] >= 0) & (points[:, 0] <= WIDTH - 1) \
        & (points[:, 1] >= 0) & (points[:, 1] <= HEIGHT - 1)
    rows = np.clip(np.rint(np.nan_to_num(points[:, 1])), 0, HEIGHT - 1).astype(int)
    columns = np.clip(np.rint(np.nan_to_num(points[:, 0])), 0, WIDTH - 1).astype(int)
    expected = inside & (exact[rows, columns] > radii + 0.75)
    np.testing.assert_array_equal(without.support_is_clean(points, radii), expected)
    assert (with_map.support_is_clean(points, radii) != expected).mean() < 0.01
    # One radius for all (corners), and wider supports than the pixel check takes.
    np.testing.assert_array_equal(without.support_is_clean(points, 9.9),
                                  inside & (exact[rows, columns] > 9.9 + 0.75))
    wide = prepare_image(image, mask, config, distances=False)
    np.testing.assert_array_equal(wide.support_is_clean(points, 30.0), with_map.support_is_clean(points, 30.0))
    # Detection on an image prepared without the map makes it.
    np.testing.assert_array_equal(detect_features(image, mask, config).points,
                                  detect_prepared(without, config).points)


@lru_cache(maxsize=1)
def _stereo_pair():
    from caustic_ros.synth.camera import PinholeCamera, StereoRig
    from caustic_ros.synth.render import nominal_pose, render_frame
    from caustic_ros.synth.scene import sample_scene_config

    camera = PinholeCamera.from_fov(WIDTH, HEIGHT)
    rig = StereoRig(camera, camera, baseline_m=0.1)
    config = sample_scene_config("pebbles", np.random.default_rng(4))
    pose = nominal_pose(config)
    left = render_frame(config, time_s=0.0, camera=camera, pose=pose, calm_surface=True)
    right = render_frame(config, time_s=0.0, camera=camera, pose=rig.right_pose(pose), seed=1, calm_surface=True)
    return camera, rig, left, right


def test_stereo_disparities_agree_with_rendered_depth() -> None:
    from caustic_ros.core.camera_model import StereoCalibration

    camera, rig, left, right = _stereo_pair()
    calibration = StereoCalibration.create(camera.to_camera_model(frame_id="left"),
                                           camera.to_camera_model(frame_id="right", tx_m=rig.baseline_m))
    config = FeatureConfig(max_disparity_px=100.0)
    features = detect_features(left.image, None, config)
    stereo = stereo_correspondences(left.image, right.image, features, calibration, config=config)
    matched = stereo.matched
    assert matched.sum() > 0.8 * len(features)
    u, v = np.rint(features.points[matched]).astype(int).T
    expected = camera.fx * rig.baseline_m / left.depth[v, u]
    error = np.abs(stereo.disparities[matched] - expected)
    assert np.median(error) < 0.3 and np.percentile(error, 90) < 1.0, (np.median(error), np.percentile(error, 90))
    np.testing.assert_allclose(stereo.right_points[matched, 1], features.points[matched, 1], atol=1.5)
    assert np.isnan(stereo.right_points[~matched]).all()
    with pytest.raises(GeometryError, match="do not fit"):
        stereo_correspondences(left.image, right.image[:-2], features, calibration)


@lru_cache(maxsize=1)
def _close_stereo_pair():
    """A distorted rig with a long baseline: disparities of about 70 px at 320x240, what a
    12 cm rig sees at 0.5 m altitude at 640x480."""
    from caustic_ros.core.camera_model import StereoCalibration
    from caustic_ros.synth.camera import PinholeCamera, StereoRig
    from caustic_ros.synth.render import nominal_pose, render_frame
    from caustic_ros.synth.scene import sample_scene_config

    camera = PinholeCamera.from_fov(WIDTH, HEIGHT, distortion=(-0.05, 0.01, 0.0, 0.0, 0.0))
    rig = StereoRig(camera, camera, baseline_m=0.2)
    config = sample_scene_config("pebbles", np.random.default_rng(4))
    pose = nominal_pose(config)
    left = render_frame(config, time_s=0.0, camera=camera, pose=pose, calm_surface=True, jpeg_quality=90)
    right = render_frame(config, time_s=0.0, camera=camera, pose=rig.right_pose(pose), seed=1, calm_surface=True,
                         jpeg_quality=90)
    calibration = StereoCalibration.create(camera.to_camera_model(frame_id="left"),
                                           camera.to_camera_model(frame_id="right", tx_m=rig.baseline_m))
    return calibration, rig, left, right


def _true_disparities(calibration, baseline_m: float, depth: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The rectified disparity of each left pixel from the rendered depth (an unrotated rig)."""
    z = cv2.remap(depth, points[:, 0].reshape(-1, 1), points[:, 1].reshape(-1, 1), cv2.INTER_LINEAR).ravel()
    return calibration.rectified_K[0, 0] * baseline_m / z


def test_stereo_matches_reach_the_disparities_of_a_close_survey() -> None:
    calibration, rig, left, right = _close_stereo_pair()
    config = FeatureConfig()
    assert config.max_disparity_for(WIDTH) == 80.0
    features = detect_features(left.image, None, config)
    true = _true_disparities(calibration, rig.baseline_m, left.depth, features.points)
    assert np.median(true) > 60
    stereo = stereo_correspondences(left.image, right.image, features, calibration, config=config)
    matched = stereo.matched
    # Features whose seabed point the right camera sees at all (not beyond its left edge).
    visible = calibration.left.rectify_points(features.points.astype(np.float64))[:, 0] - true > 2
    assert matched[visible].mean() > 0.8, matched[visible].mean()
    error = np.abs(stereo.disparities[matched] - true[matched])
    # Pebbles at this range change their disparity by ~1.5 px across a window: the truth at
    # the feature's pixel is itself that uncertain. Gross errors (the wrong stone) are none.
    assert np.median(error) < 0.3 and (error > 1.0).mean() < 0.1, (np.median(error), (error > 1.0).mean())
    assert (error > 3.0).sum() == 0, np.sort(error)[-5:]
    # Right points are raw (distorted) pixels: rectified again they give the disparity.
    again = calibration.right.rectify_points(stereo.right_points[matched].astype(np.float64))
    np.testing.assert_allclose(again, stereo.right_rectified[matched], atol=0.01)
    # Lucas–Kanade from the left point alone does not get there.
    from caustic_ros.core.features import track_points_lk

    _, tracked = track_points_lk(cv2.cvtColor(left.image, cv2.COLOR_BGR2GRAY),
                                 cv2.cvtColor(right.image, cv2.COLOR_BGR2GRAY), features.points, window_px=15,
                                 levels=3, fb_max_px=1.0)
    assert tracked[visible].mean() < matched[visible].mean() - 0.2


def test_stereo_matches_start_from_given_disparities_and_keep_clear_of_right_caustics() -> None:
    calibration, rig, left, right = _close_stereo_pair()
    config = FeatureConfig()
    features = detect_features(left.image, None, config)
    plain = stereo_correspondences(left.image, right.image, features, calibration, config=config)
    priors = np.where(plain.matched, plain.disparities + 1.5, np.nan)
    seeded = stereo_correspondences(left.image, right.image, features, calibration, config=config,
                                    prior_disparities=priors)
    both = plain.matched & seeded.matched
    assert both.sum() > 0.95 * plain.matched.sum()
    change = np.abs(seeded.disparities[both] - plain.disparities[both])
    assert np.percentile(change, 95) < 0.05 and change.max() < 0.5, np.sort(change)[-5:]
    with pytest.raises(GeometryError, match="prior disparities"):
        stereo_correspondences(left.image, right.image, features, calibration, prior_disparities=priors[:-1])
    # A caustic over the right image's left half: no right point keeps its support there.
    right_mask = np.zeros((HEIGHT, WIDTH), np.uint8)
    right_mask[:, : WIDTH // 2] = 255
    masked = stereo_correspondences(left.image, right.image, features, calibration, right_mask=right_mask,
                                    config=config)
    clearance = support_radii(features.sizes, config)[0] - 2.0  # the masks' tolerance
    assert masked.matched.sum() > 20
    assert np.all(masked.right_points[masked.matched, 0] > WIDTH // 2 - 1 + clearance)  # last caustic column


@lru_cache(maxsize=1)
def _caustic_frames():
    from caustic_ros.synth.camera import PinholeCamera
    from caustic_ros.synth.render import render_frame
    from caustic_ros.synth.scene import sample_scene_config

    camera = PinholeCamera.from_fov(WIDTH, HEIGHT)
    config = sample_scene_config("cobbles", np.random.default_rng(0))
    return (render_frame(config, time_s=1.0, camera=camera, seed=1),
            render_frame(config, time_s=1.5, camera=camera, seed=2))


def test_local_normalisation_keeps_more_inliers_half_a_second_later() -> None:
    first, second = _caustic_frames()
    config = FeatureConfig()
    plain = match_inliers(first.image, second.image, None, None, dataclasses.replace(config, normalise=False))
    normalised = match_inliers(first.image, second.image, None, None, config)
    assert normalised.inliers > 1.5 * plain.inliers + 5, (plain, normalised)
    assert normalised.points_a.shape == (normalised.inliers, 2)


def test_bad_inputs_raise_one_line_errors() -> None:
    image = _view(_texture(), 0, 0)
    cases = [
        (lambda: detect_features(image, np.zeros((HEIGHT, WIDTH + 1), np.uint8)), ConfigError),
        (lambda: detect_features(image, np.zeros((HEIGHT, WIDTH), np.float32)), ConfigError),
        (lambda: detect_features(np.zeros((0, 0), np.uint8)), ImageEncodingError),
        (lambda: detect_features(image.astype(np.float32)), ImageEncodingError),
        (lambda: detect_features(np.zeros((HEIGHT, WIDTH, 2), np.uint8)), ImageEncodingError),
        (lambda: FeatureConfig(detector="surf"), ConfigError),
        (lambda: FeatureConfig(klt_window_px=14), ConfigError),
        (lambda: FeatureConfig(detector="shi_tomasi", tracking="descriptor"), ConfigError),
        (lambda: match_descriptors(np.zeros((2, 32), np.uint8), np.zeros((2, 16), np.uint8)), GeometryError),
        (lambda: FeatureTracker().track(image, None, float("nan")), ConfigError),
    ]
    for call, error in cases:
        with pytest.raises(error) as raised:
            call()
        assert "\n" not in str(raised.value) and str(raised.value)


def test_colour_and_mono_inputs_give_the_same_features() -> None:
    grey = _view(_texture(), 20, 20)
    colour = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    np.testing.assert_array_equal(detect_features(grey).points, detect_features(colour).points)


def test_a_track_that_leaves_the_frame_pairs_epipolar_geometry_is_dropped() -> None:
    from caustic_ros.core.feature_tracker import consistent_with_one_motion

    rng = np.random.default_rng(3)
    before = rng.uniform([20, 20], [620, 460], (60, 2))
    after = before + np.array([6.0, 1.5])  # a camera gliding sideways over a flat seabed
    after[7] += np.array([0.0, 9.0])  # one track slid along a caustic edge
    keep = consistent_with_one_motion(before, after, np.ones(60, bool), 1.0)
    assert not keep[7] and keep.sum() >= 57
    few = consistent_with_one_motion(before[:8], after[:8], np.ones(8, bool), 1.0)
    assert few.all()  # too few tracks to fit a fundamental matrix: nothing is judged


@pytest.mark.parametrize("model", ["plumb_bob", "equidistant"])
def test_rectified_pixels_map_back_to_the_raw_pixels_they_came_from(model: str) -> None:
    from caustic_ros.core.camera_model import CameraModel
    from caustic_ros.core.stereo_features import _raw_from_rectified, _rectified

    angle = np.deg2rad(4.0)  # a rig's rectification turns each camera a little
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(angle), -np.sin(angle)], [0.0, np.sin(angle), np.cos(angle)]])
    k = np.array([[230.0, 0.0, 161.0], [0.0, 231.0, 118.0], [0.0, 0.0, 1.0]])
    distortion = (-0.05, 0.01, 0.001, -0.002, 0.0) if model == "plumb_bob" else (0.02, -0.01, 0.003, 0.0)
    projection = np.hstack([np.array([[220.0, 0.0, 158.0], [0.0, 220.0, 122.0], [0.0, 0.0, 1.0]]), np.zeros((3, 1))])
    camera = CameraModel.create(WIDTH, HEIGHT, k, distortion, rotation, projection, distortion_model=model)
    raw = np.random.default_rng(8).uniform([20, 20], [WIDTH - 20, HEIGHT - 20], (200, 2))
    rectified = camera.rectify_points(raw)
    np.testing.assert_allclose(_raw_from_rectified(camera, rectified), raw, atol=1e-3)
    # The rectified image shows at a rectified pixel what the raw image shows at its raw pixel.
    image = _view(_texture(), 0, 0)
    rectified_image = _rectified(image, camera, 8)
    inside = (rectified[:, 0] > 2) & (rectified[:, 0] < WIDTH - 3) & (rectified[:, 1] > 2) & (rectified[:, 1] < HEIGHT - 3)
    sampled = cv2.remap(rectified_image, (rectified[inside, 0] + 8).astype(np.float32).reshape(-1, 1),
                        (rectified[inside, 1] + 8).astype(np.float32).reshape(-1, 1), cv2.INTER_LINEAR).ravel()
    truth = cv2.remap(image, raw[inside, 0].astype(np.float32).reshape(-1, 1),
                      raw[inside, 1].astype(np.float32).reshape(-1, 1), cv2.INTER_LINEAR).ravel()
    assert np.median(np.abs(sampled.astype(float) - truth)) < 2.0
