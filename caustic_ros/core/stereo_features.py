"""Right-image points for left features of a calibrated stereo rig.

A synchronised rig sees the same caustics in both cameras at the same instant, so the
right image of a seabed point is found by searching for the left feature along its
rectified row, as ORB-SLAM's stereo matching does (``Frame::ComputeStereoMatches``), and
refining the position found by pyramidal Lucas–Kanade started there
(``OPTFLOW_USE_INITIAL_FLOW``). Both images are rectified first (``cv2.remap`` with the
calibration's ``R`` and ``P``), so a seabed point lies on the same row in both and only
the disparity is sought:

1. OpenCV's block matcher (``cv2.StereoBM``: windows compared along the rows, with its
   own texture and uniqueness checks) gives a disparity at half resolution for every
   pixel at once; a feature where it has one starts its refinement there.
2. Features it leaves out (or where the refinement ends more than
   :data:`BLOCK_MATCH_SHIFT_PX` away) are searched one by one over the whole disparity
   range: the patch around the left point is compared by normalised cross-correlation
   (``cv2.matchTemplate``) with every position of its row and the next ones, and the best
   is kept where it scores at least ``stereo_min_score`` and is distinctive (its
   dissimilarity below ``stereo_uniqueness`` times that of the best position elsewhere on
   the row); a parabola through the scores gives its sub-pixel column.
3. What the refinement finds must lie on the same rectified row within
   ``max_row_error_px`` at a positive disparity up to the largest searched, have a right
   support clear of the right mask's caustics, and come back to the left point when
   tracked backward (forward–backward check).

Why a search and not Lucas–Kanade alone: KLT converges only within about a window of its
start on its coarsest pyramid level, and the coarse levels of a fine seabed texture hold
little to converge on. Measured on rendered flat seabeds (sand ripples and flat rock, two
sequences each, 1 s at 10 Hz, 12 cm baseline, 640x480, 70 degree lens, true masks), share
of the left features matched in the right image:

==============  ==================  ==============  =========================
altitude        largest disparity   KLT alone       row search (this module)
==============  ==================  ==============  =========================
0.5 m           125-160 px          8 %             76 % (worst sequence 74)
0.75 m          83-96 px            20 %            84 % (82)
1 m             62-68 px            35 %            86 % (84)
1.5 / 2 / 3 m   44 / 32 / 21 px     77 / 81 / 80 %  87 / 87 / 86 % (83)
==============  ==================  ==============  =========================

Matches more than 1 px off the disparity the rendered depth gives: 4 % at 0.5 m (mostly
1-2 px on the relief of a window: 0.2 % more than 3 px off), under 1 % from 0.75 m up. At
0.5 m about a fifth of the left features see seabed the right camera does not.

A disparity known beforehand (the odometry's prediction, a previous frame's depth) can be
given per feature: the refinement starts there instead of at the block matcher's.

numpy/cv2 only.
"""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np

from caustic_ros.core.camera_model import CameraModel, StereoCalibration
from caustic_ros.core.features import (
    FeatureConfig,
    Features,
    prepare_image,
    support_radii,
    track_points_lk,
    tracks_return,
)
from caustic_ros.core.photometric import check_mask
from caustic_ros.errors import GeometryError

#: A match started from a disparity known beforehand may end this far from it, plus
#: PRIOR_SHARE of it: at 10 Hz a rig's heave and pitch change a seabed point's depth by a
#: few per cent.
PRIOR_WINDOW_PX = 4.0
PRIOR_SHARE = 0.15
#: A match started from the block matcher's disparity may end this far from it: the block
#: matcher works at half resolution, where a pixel is two.
BLOCK_MATCH_SHIFT_PX = 3.0
#: The block matcher's window at half resolution (9 half pixels: the KLT window's reach).
_BLOCK_SIZE = 9
#: Narrowest strip the row search hands to ``cv2.matchTemplate`` (measured with OpenCV
#: 4.12: 17x52 px took 0.7 ms, 17x58 px 0.04 ms).
_MIN_STRIP_COLUMNS = 64
#: A match searched back along the left row must land this close to its left point (the
#: search is to the pixel, with a parabola between).
_RETURN_PX = 1.5
#: Pyramid levels of the Lucas–Kanade refinement: it starts within a pixel of the match.
_REFINE_LEVELS = 1
#: Largest distance the refinement may move a match from where the row search put it.
_REFINE_MAX_SHIFT_PX = 2.0
#: The right point's support may come this much closer to a caustic of the right mask than
#: the left feature's margin allows. The two masks of one instant draw the same caustics on
#: the same seabed, but their boundaries differ by a pixel or so each (rasterised from two
#: viewpoints, or segmented from two images): measured with the true masks of rendered flat
#: seabeds at 3 m altitude, a quarter of the features clear of the left mask by their full
#: margin fell short of it in the right mask, nearly all by less than a pixel.
RIGHT_MASK_TOLERANCE_PX = 2.0


@dataclasses.dataclass(frozen=True, eq=False)
class StereoFeatures:
    """Left features and where each one lies in the right image.

    Attributes:
        left: the left camera's features, ``N`` of them.
        right_points: ``(N, 2) float32`` raw right pixel coordinates, NaN where unmatched.
        disparities: ``(N,) float32`` rectified disparity ``u_left - u_right`` in pixels,
            NaN where unmatched; depth is ``fx' * baseline / disparity``.
        left_rectified, right_rectified: ``(N, 2) float64`` the matched points in the
            rectified pair's pixels (what the disparity was measured on), NaN where
            unmatched; None where not kept.
    """

    left: Features
    right_points: np.ndarray
    disparities: np.ndarray
    left_rectified: np.ndarray | None = None
    right_rectified: np.ndarray | None = None

    @property
    def matched(self) -> np.ndarray:
        """``(N,) bool``: True where a right point was found."""
        return np.isfinite(self.disparities)


def stereo_correspondences(left_image: np.ndarray, right_image: np.ndarray, left_features: Features,
                           calibration: StereoCalibration, *, left_mask: np.ndarray | None = None,
                           right_mask: np.ndarray | None = None, config: FeatureConfig = FeatureConfig(),
                           prior_disparities: np.ndarray | None = None) -> StereoFeatures:
    """Find each left feature in the right image of a calibrated pair.

    Args:
        left_image, right_image: ``(H, W)`` mono or ``(H, W, 3)`` BGR uint8, one instant.
        left_features: features of ``left_image`` (e.g. from a tracker).
        calibration: the rig (sizes must equal the images').
        left_mask, right_mask: ``(H, W) uint8`` caustic masks, 255 = caustic, or None.
        config: KLT window (also the compared patch), forward–backward limit, margins,
            stereo limits and the row search's score and uniqueness.
        prior_disparities: ``(N,)`` an expected disparity per feature (rectified pixels,
            NaN where none), or None: the row is searched around it first.

    Returns:
        Right points and disparities, NaN where no consistent correspondence exists.

    Raises:
        GeometryError: images of different sizes, not the calibration's size, or priors
            of another length than the features.
        ImageEncodingError, ConfigError: as :func:`~caustic_ros.core.features.prepare_image`.
    """
    # Both cameras see the same caustic light at the same instant, so nothing needs dividing
    # out; the correlation is normalised anyway, and the refinement compares plain grey.
    plain = dataclasses.replace(config, normalise=False, flatten=False)
    # Only the right image's caustics matter here (the left features are off the left
    # ones already): the left mask is checked for its size, not turned into distances.
    # The right one is only asked about the supports of the matches: no distance map either.
    left = prepare_image(left_image, None, plain)
    check_mask(left_mask, left.shape)
    right = prepare_image(right_image, right_mask, plain, distances=False)
    size = (calibration.left.height, calibration.left.width)
    if left.shape != right.shape or left.shape != size:
        msg = (f"stereo images {left.shape[1]}x{left.shape[0]} and {right.shape[1]}x{right.shape[0]} do not fit "
               f"the calibration's {size[1]}x{size[0]}")
        raise GeometryError(msg)
    count = len(left_features)
    if prior_disparities is not None and np.shape(prior_disparities) != (count,):
        msg = f"{np.shape(prior_disparities)} prior disparities for {count} features"
        raise GeometryError(msg)
    right_points = np.full((count, 2), np.nan, np.float32)
    disparities = np.full(count, np.nan, np.float32)
    left_rectified = np.full((count, 2), np.nan)
    right_rectified = np.full((count, 2), np.nan)
    result = StereoFeatures(left=left_features, right_points=right_points, disparities=disparities,
                            left_rectified=left_rectified, right_rectified=right_rectified)
    if count == 0:
        return result
    max_disparity = config.max_disparity_for(size[1])
    half = config.klt_window_px // 2
    # The rectified images get a border of a patch's half-width (the rectification carried
    # on outside the frame, edge pixels repeated) so that features near the edge have patches.
    pad = half + 1
    left_rect_image = _rectified(left.grey, calibration.left, pad)
    right_rect_image = _rectified(right.grey, calibration.right, pad)
    left_rect = calibration.left.rectify_points(left_features.points.astype(np.float64))  # (N, 2)
    start = (left_rect + pad).astype(np.float32)  # (N, 2) in the padded rectified images
    refine = functools.partial(_refine, left_rect_image, right_rect_image, start, window_px=config.klt_window_px)
    refined = np.full((count, 2), np.nan, np.float32)
    ok = np.zeros(count, bool)
    # Where a disparity is expected, Lucas–Kanade starts there: a prior given, else the block
    # matcher's at half resolution.
    expected = np.full(count, np.nan)
    limits = np.full(count, BLOCK_MATCH_SHIFT_PX)
    if prior_disparities is not None:
        priors = np.asarray(prior_disparities, np.float64)
        given = np.isfinite(priors) & (priors > 0) & (priors <= max_disparity)
        expected[given] = priors[given]
        limits[given] = PRIOR_WINDOW_PX + PRIOR_SHARE * priors[given]
    unknown = np.flatnonzero(~np.isfinite(expected))
    expected[unknown] = _block_matched(left_rect_image, right_rect_image, start[unknown], max_disparity)
    predicted = np.flatnonzero(np.isfinite(expected))
    guess = start[predicted] - np.column_stack([expected[predicted], np.zeros(len(predicted))]).astype(np.float32)
    refined[predicted], ok[predicted] = refine(predicted, guess, limits[predicted])
    searched = np.flatnonzero(~ok)
    found, guess = _row_search(left_rect_image, right_rect_image, start[searched], half=half,
                               max_row_offset=max(1, int(config.max_row_error_px)), max_disparity=max_disparity,
                               min_score=config.stereo_min_score, uniqueness=config.stereo_uniqueness)
    searched, guess = searched[found], guess[found]
    refined[searched], ok[searched] = refine(searched, guess, _REFINE_MAX_SHIFT_PX)
    index = np.flatnonzero(ok)
    if index.size == 0:
        return result
    right_rect = refined[index].astype(np.float64) - pad
    disparity = left_rect[index, 0] - right_rect[:, 0]
    row_error = np.abs(left_rect[index, 1] - right_rect[:, 1])
    good = (row_error <= config.max_row_error_px) & (disparity > 0) & (disparity <= max_disparity)
    raw_right = np.full((len(index), 2), np.nan, np.float32)
    raw_right[good] = _raw_from_rectified(calibration.right, right_rect[good])
    radii = np.maximum(support_radii(left_features.sizes[index], config) - np.float32(RIGHT_MASK_TOLERANCE_PX), 0.0)
    good &= right.support_is_clean(raw_right, radii)
    # The forward-backward check last (its tracks cost as much as the refinement's), on the
    # rectified pair the refinement ran on.
    good = tracks_return(left_rect_image, right_rect_image, start[index], refined[index], good,
                         window_px=config.klt_window_px, levels=_REFINE_LEVELS, fb_max_px=config.fb_max_px)
    # Where the right image's edge cut the search short, the true match may lie beyond it and
    # the best one inside is then wrong, however distinctive among the few left: such matches
    # are searched back along the left row and kept where they find their left point again.
    cut_short = np.flatnonzero(good & (left_rect[index, 0] < max_disparity))
    good[cut_short] = _found_back(left_rect_image, right_rect_image, start[index[cut_short]], refined[index[cut_short]],
                                  half=half, max_row_offset=max(1, int(config.max_row_error_px)),
                                  max_disparity=max_disparity, min_score=config.stereo_min_score)
    kept = index[good]
    right_points[kept] = raw_right[good]
    disparities[kept] = disparity[good].astype(np.float32)
    left_rectified[kept] = left_rect[kept]
    right_rectified[kept] = right_rect[good]
    return result


def _refine(left: np.ndarray, right: np.ndarray, start: np.ndarray, index: np.ndarray, guess: np.ndarray,
            max_shift_px: np.ndarray | float, *, window_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Lucas–Kanade from ``start[index]`` (left) into ``right`` begun at ``guess`` ``(M, 2)``;
    a track that converged further than ``max_shift_px`` from its guess failed."""
    if len(index) == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    refined, ok = track_points_lk(left, right, start[index], window_px=window_px, levels=_REFINE_LEVELS,
                                  initial=guess)
    ok &= np.linalg.norm(refined - guess, axis=1) <= max_shift_px
    return refined, ok


def _block_matched(left: np.ndarray, right: np.ndarray, points: np.ndarray, max_disparity: float) -> np.ndarray:
    """``(N,) float64`` the disparity (full-resolution pixels) OpenCV's block matcher finds at
    each point ``(N, 2)`` of the padded rectified pair at half resolution, NaN where it finds none.

    The block matcher compares windows along the rows for every pixel at once (SIMD, with
    its own texture and uniqueness checks): at half resolution that costs less than a few
    dozen single searches. The left image gets a border as wide as the disparity range so
    that points near its left edge are matched too (the matcher leaves those columns out).
    """
    if len(points) == 0:
        return np.zeros(0)
    levels = max(16, 16 * int(np.ceil((max_disparity / 2.0 + 1.0) / 16.0)))
    small_left = cv2.copyMakeBorder(cv2.pyrDown(left), 0, 0, levels, 0, cv2.BORDER_REPLICATE)
    small_right = cv2.copyMakeBorder(cv2.pyrDown(right), 0, 0, levels, 0, cv2.BORDER_REPLICATE)
    matcher = cv2.StereoBM_create(numDisparities=levels, blockSize=_BLOCK_SIZE)
    disparity = matcher.compute(small_left, small_right)  # (h, w + levels) int16, 16ths of a pixel
    height, width = disparity.shape
    columns = np.clip(np.rint(points[:, 0] / 2.0).astype(np.intp) + levels, 0, width - 1)
    rows = np.clip(np.rint(points[:, 1] / 2.0).astype(np.intp), 0, height - 1)
    found = disparity[rows, columns].astype(np.float64) * (2.0 / 16.0)
    found[~((found > 0.0) & (found <= max_disparity))] = np.nan
    return found


def _row_search(left: np.ndarray, right: np.ndarray, points: np.ndarray, *, half: int, max_row_offset: int,
                max_disparity: float, min_score: float, uniqueness: float) -> tuple[np.ndarray, np.ndarray]:
    """Where each left patch best matches along its rectified row in the right image.

    Args:
        left, right: ``(H, W) uint8`` padded rectified images.
        points: ``(N, 2)`` left points in ``left``'s pixels.
        half: the patch's half-width; max_row_offset: rows searched either side.
        max_disparity: largest disparity searched; min_score, uniqueness: as the config's.

    Returns:
        ``(N,) bool`` found and ``(N, 2) float32`` the match in ``right``'s pixels (row
        and sub-pixel column of the best correlation), NaN where not found.
    """
    height, width = left.shape
    count = len(points)
    found = np.zeros(count, bool)
    guess = np.full((count, 2), np.nan, np.float32)
    centres = np.rint(points).astype(np.int64)
    reach = int(np.ceil(max_disparity))
    for i in range(count):
        cu, cv = int(centres[i, 0]), int(centres[i, 1])
        if cu - half < 0 or cv - half < 0 or cu + half >= width or cv + half >= height:
            continue
        patch = left[cv - half:cv + half + 1, cu - half:cu + half + 1]
        match = _best_on_row(right, patch, cu, cv, reach, half, max_row_offset, min_score, uniqueness)
        if match is not None:
            found[i] = True
            guess[i] = match
    # The patch was cut at the rounded point: the match is of that pixel, the refinement
    # starts from the true point shifted by the same disparity.
    guess += points - centres
    return found, guess


def _found_back(left: np.ndarray, right: np.ndarray, left_points: np.ndarray, right_points: np.ndarray, *, half: int,
                max_row_offset: int, max_disparity: float, min_score: float) -> np.ndarray:
    """``(M,) bool``: the right patch at each of ``right_points`` matches best, along its row
    of ``left`` over the disparity range, within :data:`_RETURN_PX` of its left point
    (left-right consistency). Points as in the padded rectified images."""
    height, width = right.shape
    back = np.zeros(len(left_points), bool)
    reach = int(np.ceil(max_disparity))
    # Mirrored, the left image's row to the right of a right point is a row to its left.
    mirrored_left = cv2.flip(left, 1)
    for i, ((lu, _), (ru, rv)) in enumerate(zip(left_points, right_points)):
        cu, cv = int(round(float(ru))), int(round(float(rv)))
        if cu - half < 0 or cv - half < 0 or cu + half >= width or cv + half >= height:
            continue
        patch = cv2.flip(right[cv - half:cv + half + 1, cu - half:cu + half + 1], 1)
        match = _best_on_row(mirrored_left, patch, width - 1 - cu, cv, reach, half, max_row_offset, min_score, 1.0)
        if match is not None:
            back[i] = abs((width - 1 - match[0]) + (float(ru) - cu) - float(lu)) <= _RETURN_PX
    return back


def _best_on_row(right: np.ndarray, patch: np.ndarray, cu: int, cv: int, reach: int, half: int,
                 max_row_offset: int, min_score: float, uniqueness: float) -> tuple[float, float] | None:
    """The distinctive best match of ``patch`` (centred at ``(cu, cv)`` on the left) at
    disparities ``0..reach``, as ``(u, v)`` in ``right``, or None."""
    height, width = right.shape
    first = max(half, cu - reach)  # leftmost right centre
    last = min(width - 1 - half, cu)
    top = max(half, cv - max_row_offset)
    bottom = min(height - 1 - half, cv + max_row_offset)
    if first > last or top > bottom:
        return None
    # Near the left edge few disparities remain; the strip takes in negative ones (scored
    # out below) up to _MIN_STRIP_COLUMNS: matchTemplate is many times slower on narrower ones.
    searched = last - first + 1
    last = min(width - 1 - half, max(last, first + _MIN_STRIP_COLUMNS - 1))
    strip = right[top - half:bottom + half + 1, first - half:last + half + 1]
    scores = cv2.matchTemplate(strip, patch, cv2.TM_CCOEFF_NORMED)  # (rows, columns)
    scores[:, searched:] = -1.0
    _, best, _, (column, row) = cv2.minMaxLoc(scores)
    if not best >= min_score:
        return None
    columns = searched
    peak = float(scores[row, column])
    before = float(scores[row, column - 1]) if column > 0 else None
    after = float(scores[row, column + 1]) if column + 1 < columns else None
    if uniqueness < 1.0:
        # The next best match a patch's half-width away: nearer shifts overlap the best
        # one's patch and score high on any texture.
        scores[:, max(0, column - half):column + half + 1] = -1.0
        second = cv2.minMaxLoc(scores)[1]
        if not (1.0 - best) < uniqueness * (1.0 - second):
            return None
    offset = 0.0
    if before is not None and after is not None:
        # A parabola through the row's scores either side of the best: the sub-pixel peak.
        curvature = before - 2.0 * peak + after
        if curvature < 0.0:
            offset = min(0.5, max(-0.5, 0.5 * (before - after) / curvature))
    return float(first + column) + offset, float(top + row)


def _rectified(grey: np.ndarray, camera: CameraModel, pad: int) -> np.ndarray:
    """``(H + 2 pad, W + 2 pad) uint8`` the camera's rectified image, ``pad`` pixels of
    border around the rectified frame (``P``'s principal point moves by ``pad``)."""
    map_x, map_y = _rectification_maps(camera.width, camera.height, camera.K.tobytes(), camera.D.tobytes(),
                                       camera.R.tobytes(), camera.P.tobytes(), camera.distortion_model, pad)
    return cv2.remap(grey, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


@functools.lru_cache(maxsize=8)
def _rectification_maps(width: int, height: int, k: bytes, d: bytes, r: bytes, p: bytes, model: str,
                        pad: int) -> tuple[np.ndarray, np.ndarray]:
    """The remap tables of one camera's padded rectification, made once per calibration."""
    intrinsics = np.frombuffer(k, np.float64).reshape(3, 3)
    distortion = np.frombuffer(d, np.float64)
    rotation = np.frombuffer(r, np.float64).reshape(3, 3)
    projection = np.frombuffer(p, np.float64).reshape(3, 4)[:, :3].copy()
    projection[0, 2] += pad
    projection[1, 2] += pad
    size = (width + 2 * pad, height + 2 * pad)
    if model == "equidistant":
        return cv2.fisheye.initUndistortRectifyMap(intrinsics, distortion[:4], rotation, projection, size,
                                                   cv2.CV_16SC2)
    coefficients = distortion if distortion.size else np.zeros(5)
    return cv2.initUndistortRectifyMap(intrinsics, coefficients, rotation, projection, size, cv2.CV_16SC2)


def _raw_from_rectified(camera: CameraModel, rectified: np.ndarray) -> np.ndarray:
    """``(N, 2) float32`` raw (distorted) pixels of rectified pixels ``(N, 2)``: the inverse
    of :meth:`~caustic_ros.core.camera_model.CameraModel.rectify_points`."""
    if len(rectified) == 0:
        return np.zeros((0, 2), np.float32)
    homogeneous = np.hstack([rectified, np.ones((len(rectified), 1))])  # (N, 3)
    rays = homogeneous @ np.linalg.inv(camera.P[:, :3]).T @ camera.R  # (N, 3) in the camera's raw frame
    rays = rays.reshape(-1, 1, 3)
    zero = np.zeros(3)
    if camera.distortion_model == "equidistant":
        pixels, _ = cv2.fisheye.projectPoints(rays, zero, zero, camera.K, camera.D[:4])
    else:
        coefficients = camera.D if camera.D.size else np.zeros(5)
        pixels, _ = cv2.projectPoints(rays, zero, zero, camera.K, coefficients)
    return pixels.reshape(-1, 2).astype(np.float32)
