"""Features with persistent ids over a camera stream, kept off caustics (VINS-style front end).

Each frame, the previous frame's features are followed into the new one (pyramidal
Lucas–Kanade with a forward–backward check, started where the last frame pair's motion
predicts each feature, or cross-checked descriptor matching), checked against one
homography and one fundamental matrix of the pair,
tracks whose descriptor support now touches a caustic are dropped — caustics move with
the waves and sweep over tracked features — and the cells left emptiest get new
features. ``max_features`` caps tracked and new together: where the tracks alone exceed
it, the longest-lived are kept, shared out over the grid cells (VINS-Fusion keeps the
longest-tracked too), and new features take only what the tracks leave. Every feature
carries its pixel velocity (px/s between the two stamps) and its age, which VINS-Fusion's
estimator reads from the feature message.

numpy/cv2 only; one tracker per camera, one caller at a time.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from caustic_ros.core.features import (
    FeatureConfig,
    Features,
    PreparedImage,
    cell_of,
    detect_prepared,
    fill_cells_evenly,
    match_descriptors,
    prepare_image,
    support_radii,
    track_points_lk,
    tracks_return,
)
from caustic_ros.errors import ConfigError

#: A longer gap between two frames (or a jump back in time) starts the tracks over: the
#: image motion since is unbounded.
MAX_GAP_S = 1.0
#: Fewest tracks a fundamental matrix is fitted to (the 8-point algorithm inside RANSAC).
MIN_TRACKS_FOR_EPIPOLAR_CHECK = 16
#: Fewest tracks a frame's homography is fitted to (RANSAC over 4-point samples; a few more
#: than four so that one wrong track cannot make the model).
MIN_TRACKS_FOR_HOMOGRAPHY = 8
#: Distance from the frame's homography (px) within which a track counts as following the
#: frame's motion. Loose: a seabed with relief departs from one plane by its parallax; what
#: it catches are the tracks that slid along a caustic edge or jumped to a repeated texture.
HOMOGRAPHY_PX = 3.0
#: The phase correlation of a frame pair runs at this fraction of the image size: the
#: shift of a whole frame needs no fine detail, and the FFT costs a quarter.
SHIFT_SCALE = 0.5


def frame_shift(previous: np.ndarray, current: np.ndarray) -> np.ndarray:
    """``(2,) float32`` the image motion ``(du, dv)`` of a whole frame pair, by phase correlation.

    The first guess of the tracks where no earlier motion predicts them (the first pair
    after a restart, a sudden change of motion). Lucas–Kanade on the locally normalised
    image converges only from within a few pixels, and its coarse pyramid levels hold no
    texture, while the phase correlation of the whole frame finds shifts up to half the
    image: caustic light covers a share of the frame, the seabed the rest.
    """
    small_previous = cv2.resize(previous, None, fx=SHIFT_SCALE, fy=SHIFT_SCALE, interpolation=cv2.INTER_AREA)
    small_current = cv2.resize(current, None, fx=SHIFT_SCALE, fy=SHIFT_SCALE, interpolation=cv2.INTER_AREA)
    window = _hanning(small_previous.shape)
    (du, dv), _ = cv2.phaseCorrelate(small_previous.astype(np.float32), small_current.astype(np.float32), window)
    return np.array([du, dv], np.float32) / np.float32(SHIFT_SCALE)


@functools.lru_cache(maxsize=4)
def _hanning(shape: tuple[int, int]) -> np.ndarray:
    return cv2.createHanningWindow((shape[1], shape[0]), cv2.CV_32F)


def frame_homography(before: np.ndarray, after: np.ndarray, threshold_px: float = HOMOGRAPHY_PX
                     ) -> tuple[np.ndarray | None, np.ndarray]:
    """The frame pair's image motion as one robust homography, and the tracks it explains.

    A seabed seen from a metre is close to a plane, so one homography carries nearly every
    true track of a frame pair from one frame to the next (and predicts the next pair's).

    Args:
        before, after: ``(N, 2)`` positions of the tracks in the two frames.
        threshold_px: RANSAC's inlier distance.

    Returns:
        ``(3, 3) float64`` homography (None with fewer than :data:`MIN_TRACKS_FOR_HOMOGRAPHY`
        tracks or no fit) and ``(N,) bool`` its inliers (all False without one).
    """
    count = len(before)
    inliers = np.zeros(count, bool)
    if count < MIN_TRACKS_FOR_HOMOGRAPHY:
        return None, inliers
    a = np.ascontiguousarray(before, np.float64).reshape(-1, 2)
    b = np.ascontiguousarray(after, np.float64).reshape(-1, 2)
    homography, flags = cv2.findHomography(a, b, cv2.RANSAC, threshold_px, maxIters=500, confidence=0.99)
    if homography is None or flags is None or not np.isfinite(homography).all():
        return None, inliers
    inliers = flags.ravel() == 1
    if inliers.sum() < MIN_TRACKS_FOR_HOMOGRAPHY:
        return None, np.zeros(count, bool)
    return homography, inliers


def transferred(points: np.ndarray, homography: np.ndarray, share: float = 1.0) -> np.ndarray:
    """``(N, 2) float32``: ``points`` moved by ``share`` of the motion ``homography`` gives them."""
    points = np.asarray(points, np.float64).reshape(-1, 2)
    moved = cv2.perspectiveTransform(points.reshape(-1, 1, 2), homography).reshape(-1, 2)
    return (points + share * (moved - points)).astype(np.float32)


def consistent_with_one_motion(before: np.ndarray, after: np.ndarray, candidates: np.ndarray,
                               threshold_px: float) -> np.ndarray:
    """``(N,) bool``: the candidate tracks that one rigid camera motion explains.

    Lucas–Kanade can lock onto a caustic edge sliding across the seabed, or onto the wrong
    copy of a repeated texture, and still pass its forward–backward check. The seabed is
    still, so every true track of a frame pair obeys one epipolar geometry: tracks further
    than ``threshold_px`` from their epipolar line under a RANSAC fundamental matrix are
    dropped (VINS-Fusion's feature tracker does the same, ``rejectWithF``). With too few
    candidates to fit one, all candidates stay.

    Args:
        before, after: ``(N, 2)`` pixel positions in the previous and the current frame.
        candidates: ``(N,) bool`` tracks to check.
        threshold_px: largest distance to the epipolar line, in pixels.
    """
    keep = np.asarray(candidates, bool).copy()
    index = np.flatnonzero(keep)
    if index.size < MIN_TRACKS_FOR_EPIPOLAR_CHECK:
        return keep
    a = np.ascontiguousarray(before[index], np.float64)
    b = np.ascontiguousarray(after[index], np.float64)
    if np.abs(a - b).max() < 0.5:  # no motion to speak of: every track is consistent
        return keep
    _, inliers = cv2.findFundamentalMat(a, b, cv2.FM_RANSAC, threshold_px, 0.99)
    if inliers is None:
        return keep
    keep[index[inliers.ravel() == 0]] = False
    return keep


class FeatureTracker:
    """Tracks features of one camera stream with ids that persist across frames.

    Args:
        config: detector, bucketing, margins and tracking mode.
    """

    def __init__(self, config: FeatureConfig = FeatureConfig()) -> None:
        config.validate()
        self.config = config
        self._previous: PreparedImage | None = None
        self._features: Features | None = None
        self._stamp_s: float | None = None
        self._next_id = 0
        #: The last frame pair's image motion (a homography) and its time span, which
        #: predict where the next frame's tracks start.
        self._motion: np.ndarray | None = None
        self._motion_gap_s: float | None = None
        #: Times the tracks were started over (first frame, size change, time gap).
        self.restarts = 0

    def reset(self) -> None:
        """Forget the previous frame; the next one starts new tracks (ids keep counting up)."""
        self._previous = None
        self._features = None
        self._stamp_s = None
        self._motion = None
        self._motion_gap_s = None

    def track(self, image: np.ndarray, mask: np.ndarray | None, stamp_s: float,
              gain: np.ndarray | None = None) -> Features:
        """Features of the next frame of the stream.

        Args:
            image: ``(H, W)`` mono or ``(H, W, 3)`` BGR uint8 frame.
            mask: ``(H, W)`` uint8 caustic mask of the frame, 255 = caustic, or None.
            stamp_s: the frame's time in seconds, increasing.
            gain: ``(H, W)`` its caustic gain, divided out where the config's ``flatten`` says.

        Returns:
            Tracked features first (ids as before, ``ages`` >= 1, ``velocities`` in px/s),
            then new ones (fresh ids, age 0, zero velocity). ``points`` ``(N, 2) float32``
            raw pixels; none has a caustic within its margin.

        Raises:
            ImageEncodingError: empty image or unsupported dtype / channels.
            ConfigError: a mask that does not fit the image, or a non-finite stamp.
        """
        if not np.isfinite(stamp_s):
            msg = f"frame stamp must be finite, got {stamp_s}"
            raise ConfigError(msg)
        prepared = prepare_image(image, mask, self.config, gain=gain)
        previous, features = self._previous, self._features
        gap = None if self._stamp_s is None else float(stamp_s) - self._stamp_s
        continuing = (previous is not None and features is not None and gap is not None
                      and previous.shape == prepared.shape and 0.0 < gap <= MAX_GAP_S)
        if not continuing:
            self.restarts += 1
            self._motion = None
            self._motion_gap_s = None
        if self.config.tracking == "descriptor":
            result = self._detect_and_match(prepared, features if continuing else None, gap)
        else:
            tracked = None
            if continuing:
                assert previous is not None and features is not None and gap is not None
                tracked = self._follow_by_flow(previous, prepared, features, gap)
            result = self._replenish(prepared, tracked)
        self._previous, self._features, self._stamp_s = prepared, result, float(stamp_s)
        return result

    def _follow_by_flow(self, previous: PreparedImage, current: PreparedImage, features: Features,
                        gap_s: float) -> Features:
        # Lucas–Kanade on the locally normalised image converges only from within a few
        # pixels of the truth (its coarse levels hold no texture), while a survey at close
        # range moves the image by tens of pixels a frame. Every track therefore starts
        # from a prediction, as VINS's (IMU) and ORB-SLAM's (motion model) do: the last
        # pair's homography where there is one, the phase correlation of the frames where
        # not or where that prediction fails; then the tracks the first pass lost start
        # again from this pair's own homography.
        count = len(features)
        predicted = self._motion is not None and self._motion_gap_s
        if predicted:
            assert self._motion is not None and self._motion_gap_s is not None
            guesses = transferred(features.points, self._motion, gap_s / self._motion_gap_s)
        else:
            guesses = features.points + frame_shift(previous.grey, current.grey)
        points, ok, explained = self._pass_from(previous, current, features, guesses)
        # A first guess that is wrong by more than Lucas–Kanade's reach leaves tracks where
        # they started, and a forward-backward check cannot tell those from true ones (the
        # backward track starts where the forward one ended up). What gives them away is
        # that they disagree on the frame's motion: where few tracks agree on one
        # homography, the frames' own shift is tried as well and the pass that more tracks
        # agree on is kept.
        enough = max(MIN_TRACKS_FOR_EPIPOLAR_CHECK, count // 4, int(0.5 * ok.sum()))
        if predicted and explained.sum() < enough:
            shifted = self._pass_from(previous, current, features, features.points + frame_shift(previous.grey,
                                                                                                   current.grey))
            if shifted[2].sum() > explained.sum():
                points, ok, explained = shifted
        ok = explained
        motion, inliers = frame_homography(features.points[ok], points[ok])
        if motion is not None and not ok.all():
            self._follow_from(previous, current, features, transferred(features.points, motion), points, ok)
            motion, inliers = frame_homography(features.points[ok], points[ok])
        ok = self._verified(features.points, points, ok, motion, inliers)
        self._motion = motion
        self._motion_gap_s = gap_s if motion is not None else None
        velocities = (points - features.points) / np.float32(gap_s)
        return Features(points=points[ok], ids=features.ids[ok],
                        descriptors=None if features.descriptors is None else features.descriptors[ok],
                        sizes=features.sizes[ok], responses=features.responses[ok],
                        velocities=velocities[ok].astype(np.float32), ages=(features.ages[ok] + 1).astype(np.int32))

    def _pass_from(self, previous: PreparedImage, current: PreparedImage, features: Features,
                   guesses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every feature tracked from ``guesses``: positions ``(N, 2)``, the tracks that
        passed ``(N,) bool``, and those of them one homography explains ``(N,) bool``."""
        points = features.points.copy()
        ok = np.zeros(len(features), bool)
        self._follow_from(previous, current, features, guesses, points, ok)
        explained = np.zeros_like(ok)
        _, inliers = frame_homography(features.points[ok], points[ok])
        explained[np.flatnonzero(ok)[inliers]] = True
        return points, ok, explained

    def _follow_from(self, previous: PreparedImage, current: PreparedImage, features: Features,
                     guesses: np.ndarray, points: np.ndarray, ok: np.ndarray) -> None:
        """Track the features not yet in ``ok`` from ``guesses`` ``(N, 2)``; write those that
        pass into ``points`` and ``ok`` (in place)."""
        config = self.config
        todo = np.flatnonzero(~ok)
        if todo.size == 0:
            return
        origin = features.points[todo]
        found, passed = track_points_lk(previous.grey, current.grey, origin, window_px=config.klt_window_px,
                                        levels=config.klt_levels, initial=guesses[todo])
        # About half the tracks land on a caustic that moved in: they are dropped before the
        # (as costly) backward tracks of the forward-backward check, which then run on the rest.
        passed &= current.support_is_clean(found, support_radii(features.sizes[todo], config))
        passed = tracks_return(previous.grey, current.grey, origin, found, passed, window_px=config.klt_window_px,
                               levels=config.klt_levels, fb_max_px=config.fb_max_px, initial=guesses[todo])
        points[todo[passed]] = found[passed]
        ok[todo[passed]] = True

    def _verified(self, before: np.ndarray, after: np.ndarray, ok: np.ndarray, motion: np.ndarray | None,
                  inliers: np.ndarray) -> np.ndarray:
        """The tracks of ``ok`` that one rigid motion of the camera explains."""
        config = self.config
        # The homography's inliers are checked always, the fundamental matrix's where there
        # are tracks enough to fit one. A seabed is close to a plane, and for a plane a
        # fundamental matrix is degenerate: RANSAC then finds one of a family of matrices
        # that all explain the plane, and tracks that slid along a caustic edge pass it
        # (10 % of the tracks of a flat weak seabed, 0.2 % under both checks). Too few
        # tracks for a homography cannot be told from noise: none passes unchecked.
        explained = np.zeros_like(ok)
        if motion is not None:
            explained[np.flatnonzero(ok)[inliers]] = True
        if explained.sum() >= MIN_TRACKS_FOR_EPIPOLAR_CHECK:
            explained = consistent_with_one_motion(before, after, explained, config.track_ransac_px)
        return explained

    def _replenish(self, prepared: PreparedImage, tracked: Features | None) -> Features:
        if tracked is not None and len(tracked) > self.config.max_features:
            tracked = self._longest_lived(tracked, prepared.shape)
        occupied = None if tracked is None else tracked.points
        new = detect_prepared(prepared, self.config, occupied=occupied)
        new = self._with_new_ids(new)
        if tracked is None:
            return new
        return _concatenate(tracked, new)

    def _longest_lived(self, tracked: Features, shape: tuple[int, int]) -> Features:
        """The ``max_features`` tracks to keep: the oldest of each cell first, every cell in turn."""
        config = self.config
        cells = cell_of(tracked.points, shape, config)
        # Older tracks first; among equals the earlier id, which was detected first.
        priority = tracked.ages.astype(np.float64) - tracked.ids.astype(np.float64) / (float(tracked.ids.max()) + 1.0)
        keep = fill_cells_evenly(cells, priority, np.zeros(config.grid_cols * config.grid_rows, np.int64),
                                 config.max_features)
        return tracked.subset(np.sort(keep))

    def _detect_and_match(self, prepared: PreparedImage, previous: Features | None, gap_s: float | None) -> Features:
        current = detect_prepared(prepared, self.config)
        count = len(current)
        ids = np.full(count, -1, np.int64)
        ages = np.zeros(count, np.int32)
        velocities = np.zeros((count, 2), np.float32)
        if previous is not None and gap_s is not None and previous.descriptors is not None \
                and current.descriptors is not None and len(previous) and count:
            pairs = match_descriptors(previous.descriptors, current.descriptors, ratio=self.config.ratio)
            before, now = pairs[:, 0], pairs[:, 1]
            ids[now] = previous.ids[before]
            ages[now] = previous.ages[before] + 1
            velocities[now] = (current.points[now] - previous.points[before]) / np.float32(gap_s)
        fresh = ids < 0
        ids[fresh] = np.arange(self._next_id, self._next_id + int(fresh.sum()), dtype=np.int64)
        self._next_id += int(fresh.sum())
        order = np.argsort(fresh, kind="stable")  # tracked first, as with optical flow
        result = Features(points=current.points, ids=ids, descriptors=current.descriptors, sizes=current.sizes,
                          responses=current.responses, velocities=velocities, ages=ages)
        return result.subset(order)

    def _with_new_ids(self, features: Features) -> Features:
        count = len(features)
        ids = np.arange(self._next_id, self._next_id + count, dtype=np.int64)
        self._next_id += count
        return Features(points=features.points, ids=ids, descriptors=features.descriptors, sizes=features.sizes,
                        responses=features.responses, velocities=features.velocities, ages=features.ages)


def _concatenate(first: Features, second: Features) -> Features:
    if first.descriptors is None or second.descriptors is None:
        descriptors = None
    else:
        descriptors = np.concatenate([first.descriptors, second.descriptors])
    return Features(points=np.concatenate([first.points, second.points]),
                    ids=np.concatenate([first.ids, second.ids]), descriptors=descriptors,
                    sizes=np.concatenate([first.sizes, second.sizes]),
                    responses=np.concatenate([first.responses, second.responses]),
                    velocities=np.concatenate([first.velocities, second.velocities]),
                    ages=np.concatenate([first.ages, second.ages]))
