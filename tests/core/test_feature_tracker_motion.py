"""Frame-to-frame tracking under large image motion: the motion prediction and its checks."""

from __future__ import annotations

import cv2
import numpy as np

from caustic_ros.core.feature_tracker import (
    FeatureTracker,
    consistent_with_one_motion,
    frame_homography,
    frame_shift,
    transferred,
)
from caustic_ros.core.features import FeatureConfig, prepare_image

WIDTH, HEIGHT = 320, 240


def _texture(seed: int = 0, size: int = 900) -> np.ndarray:
    """A large non-repeating grey seabed texture with blobs of many sizes."""
    rng = np.random.default_rng(seed)
    base = rng.random((size, size)).astype(np.float32)
    texture = sum(cv2.GaussianBlur(base, (0, 0), s) * w for s, w in ((1.5, 0.6), (4, 1.0), (12, 1.5)))
    texture = (texture - texture.min()) / (texture.max() - texture.min())
    return (30 + 190 * texture).astype(np.uint8)


def _view(texture: np.ndarray, x0: float, y0: float, angle_deg: float = 0.0) -> np.ndarray:
    """The ``WIDTH x HEIGHT`` window of ``texture`` whose origin is at ``(x0, y0)``, turned
    by ``angle_deg`` about the window's centre."""
    centre = (WIDTH / 2.0, HEIGHT / 2.0)
    turn = cv2.getRotationMatrix2D(centre, angle_deg, 1.0)
    to_window = np.vstack([turn, [0, 0, 1]]) @ np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1]], np.float64)
    return cv2.warpAffine(texture, to_window[:2], (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR)


def _carried_and_error(previous, current, shift):
    """Tracks carried from ``previous`` to ``current`` and their largest error from the true ``shift``."""
    before = {int(i): p for i, p in zip(previous.ids, previous.points)}
    carried = [k for k, i in enumerate(current.ids) if int(i) in before]
    moved = np.array([current.points[k] - before[int(current.ids[k])] for k in carried]).reshape(-1, 2)
    error = np.abs(moved - np.asarray(shift, np.float32)).max() if len(moved) else np.inf
    return len(carried), float(error)


def test_a_survey_at_close_range_moving_the_image_30_px_a_frame_keeps_its_tracks() -> None:
    # Locally normalised, Lucas–Kanade converges from a few pixels only: without a
    # prediction a 30 px step loses nearly every track (measured: 0-43 % on rendered dives).
    texture = _texture()
    tracker = FeatureTracker(FeatureConfig(max_features=150))
    frames = [tracker.track(_view(texture, 100, 60 + 30 * k), None, 0.1 * k) for k in range(6)]
    for previous, current in zip(frames, frames[1:]):
        carried, error = _carried_and_error(previous, current, (0.0, -30.0))
        assert carried >= 0.6 * len(previous), (carried, len(previous))
        assert error < 1.0
    assert tracker.restarts == 1


def test_the_first_pair_after_a_restart_is_found_by_the_frames_own_motion() -> None:
    texture = _texture(1)
    tracker = FeatureTracker(FeatureConfig(max_features=150))
    first = tracker.track(_view(texture, 200, 200), None, 0.0)
    second = tracker.track(_view(texture, 228, 189), None, 0.1)  # no earlier motion to predict from
    carried, error = _carried_and_error(first, second, (-28.0, 11.0))
    assert carried >= 0.6 * len(first)
    assert error < 1.0


def test_a_turn_after_a_straight_leg_is_followed() -> None:
    texture = _texture(2)
    tracker = FeatureTracker(FeatureConfig(max_features=150))
    views = [_view(texture, 200, 100 + 20 * k) for k in range(4)] + [_view(texture, 200, 160, 6.0)]
    frames = [tracker.track(view, None, 0.1 * k) for k, view in enumerate(views)]
    before = {int(i): p for i, p in zip(frames[-2].ids, frames[-2].points)}
    carried = [k for k, i in enumerate(frames[-1].ids) if int(i) in before]
    assert len(carried) >= 0.5 * len(frames[-2])
    # The last step turned the view by 6 degrees about its centre and stood still.
    turn = cv2.getRotationMatrix2D((WIDTH / 2.0, HEIGHT / 2.0), 6.0, 1.0)
    origins = np.array([before[int(frames[-1].ids[k])] for k in carried], np.float64)
    truth = origins @ turn[:, :2].T + turn[:, 2]
    assert np.abs(frames[-1].points[carried] - truth).max() < 1.0


def test_the_phase_correlation_of_two_frames_finds_their_shift() -> None:
    texture = _texture(3)
    config = FeatureConfig()
    previous = prepare_image(_view(texture, 300, 300), None, config).grey
    current = prepare_image(_view(texture, 337, 279), None, config).grey
    np.testing.assert_allclose(frame_shift(previous, current), [-37.0, 21.0], atol=1.5)


def test_tracks_off_the_frames_homography_are_not_its_inliers_and_it_predicts_the_next_frame() -> None:
    rng = np.random.default_rng(4)
    before = rng.uniform([10, 10], [310, 230], (40, 2)).astype(np.float32)
    motion = np.array([[1.0, -0.02, 12.0], [0.02, 1.0, -25.0], [0.0, 0.0, 1.0]])
    after = transferred(before, motion)
    after[:5] += np.float32([0.0, 7.0])  # five tracks slid along a caustic edge
    fitted, inliers = frame_homography(before, after)
    assert fitted is not None
    assert not inliers[:5].any() and inliers[5:].all()
    np.testing.assert_allclose(transferred(before[5:], fitted, 0.5), transferred(before[5:], motion, 0.5), atol=0.05)
    few, none = frame_homography(before[:7], after[:7])
    assert few is None and not none.any()


def test_tracks_few_and_wrong_do_not_pass_unchecked() -> None:
    # Twelve tracks, four of them wrong: too few for a fundamental matrix, enough for the
    # frame's homography, which keeps the right ones only.
    texture = _texture(5)
    tracker = FeatureTracker(FeatureConfig(max_features=150))
    first = tracker.track(_view(texture, 100, 100), None, 0.0)
    before = first.points[:12].astype(np.float64)
    after = before + np.array([-4.0, 3.0])
    after[:4] += np.array([[6.0, 0.0], [0.0, -5.0], [4.0, 4.0], [-7.0, 2.0]])
    everything = consistent_with_one_motion(before, after, np.ones(12, bool), 1.0)
    assert everything.all()  # the fundamental matrix check alone lets all twelve through
    motion, inliers = frame_homography(before, after)
    kept = tracker._verified(before, after, np.ones(12, bool), motion, inliers)
    assert not kept[:4].any() and kept[4:].all()
