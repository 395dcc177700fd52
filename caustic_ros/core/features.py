"""Features on caustic-free seabed: detection, bucketing, cross-checked matching (Sec. 3.2.2).

The paper detects BRISK key points "only in areas that are classified as non-caustics"
and matches them "both from left-to-right and right-to-left", then keeps RANSAC inliers
of a fundamental matrix. This module does that for any of BRISK, ORB, SIFT, AKAZE and
Shi–Tomasi corners, with two additions that the synthetic world showed to matter:

* **A margin from the descriptor's support.** A key point on clean pixels whose
  descriptor samples a caustic line a few pixels away changes with the waves as much as
  one on the line. Each detector's support radius was measured (the smallest disk
  outside which replacing every pixel by noise leaves the descriptor bit-identical, on
  25 key points each, OpenCV 4.12): BRISK 1.66 x the key point size, ORB 0.71 x, SIFT
  6.5 x, AKAZE 8.8 x; a KLT window reaches its half-diagonal. A feature is kept only
  where ``margin_scale`` times that radius is caustic-free (a distance transform of the
  clean pixels, checked per key point, so SIFT's and BRISK's large scales get their
  large margins).
* **Local normalisation** (:mod:`caustic_ros.core.photometric`): the light between the
  lines changes too, and masking alone does not bring matches back.
* **Detection per grid cell.** ``cv2.goodFeaturesToTrack`` measures every corner against
  the strongest of the whole image, so one high-contrast object on a weak seabed (a survey
  board on fine sand) takes the whole budget. Shi–Tomasi corners are measured against the
  strongest of their own cell instead (as ORB-SLAM's FAST thresholds are per cell), where
  their tracking window's response stands above what the camera's noise alone reaches,
  and the budget (``max_features``, tracked and new together) is shared out emptiest cell
  first. Measured on a rendered sand seabed at a fifth of its contrast with one
  checkerboard in view (640x480, noise 2 grey levels, JPEG 90): 24 features in 4 of 48
  cells before, 250 in 47 of the 47 textured cells after, the cell of flat silt empty.

Measured on the synthetic world (training families only: sand_ripples, pebbles, cobbles,
flat_rock, mixed_bright, two scenes each; seagrass and boulders are held out), 640x480, a
camera gliding at 5 cm/s, frames 0.5 s apart in wave time; :func:`match_inliers`, mean per
pair of cross-checked matches (or forward–backward tracks) / fundamental-matrix RANSAC
inliers at 1 px, up to 1000 features:

=====================================  ==========  =========  =======  =========
pipeline                               calm (ref)  unmasked   GT mask  predicted
=====================================  ==========  =========  =======  =========
BRISK, cross-check (the paper)         183/131     154/10     89/10    98/10
SIFT, cross-check                      350/307     263/12     177/11   -
Shi–Tomasi + KLT, no normalisation     871/866     53/20      31/17    -
Shi–Tomasi + KLT, normalised 0.004     -           368/284    24/15    29/16
Shi–Tomasi + KLT, normalised 0.01      -           226/152    28/13    42/26
BRISK + KLT, normalised 0.007          -           190/137    13/9     22/15
=====================================  ==========  =========  =======  =========

Normalisation scale: 0.004 of the longer side beat 0.007, 0.01,
0.02 and 0.04 for corners tracked by KLT; descriptor matching gained little from it at
any scale (BRISK 10 -> 10, SIFT 12 -> 18 inliers) because its detectors want coarser
texture than such a fine division leaves. Margin: 0, 0.25, 0.5 and 1 x the support gave
Shi–Tomasi 19, 19, 17 and 11 inliers (GT masks, normalised 0.02) and BRISK 23, 10, 3, 0:
the full support leaves almost no seabed between caustic lines 0.5 s apart, so the
default keeps a quarter of it.

That test compares two frames. A stream is tracked frame by frame, and there the
measurement turns (10 Hz stereo sequences, 640x480, rig at 0.2 m/s, the shipped model's
masks; training families pebbles and cobbles, 3 s each; tracks surviving per frame of
about 290, share of published features on true caustic pixels, odometry on them):

======================================================  =========  ===========  ===========
tracker                                                 survive    on caustic   odometry
======================================================  =========  ===========  ===========
mean over clean pixels only, margin 0.25                13         13 %         lost
mean over all pixels, margin 0.25                       124 / 116  10 / 3 %     0.2 % ATE
mean over all pixels, margin 0.5                        124 / 116  7.3 / 2.9 %  0.2 / 0.3 %
mean over all pixels, margin 1 (the full support)       82 / 80    3.3 / 1.3 %  1.7 / 0.6 %
mean over all pixels, margin 1.5                        52 / 56    1.4 / 0.6 %  re-inits
no mask                                                 246        30 %         0.3 %
======================================================  =========  ===========  ===========

A local mean over clean pixels only changes with the mask from frame to frame, and so
does the normalised image under every track: nearly all tracks fail their
forward-backward check. Over all pixels the division still flattens the caustic light and
the image under a track stays put. The default margin is the full support (margin 1),
the issue's rule that no descriptor's support overlaps a caustic; what still lands on
caustics there are the caustic pixels the mask missed.

numpy/cv2 only. Library code never changes OpenCV's global thread count.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
from collections.abc import Callable

import cv2
import numpy as np

from caustic_ros.core.light_field import flattened
from caustic_ros.core.photometric import (
    NORMALISED_MEAN_LEVEL,
    clean_pixels,
    grey_image,
    local_normalisation,
    sensor_noise_std,
)
from caustic_ros.errors import ConfigError, GeometryError

#: Detectors by name; "shi_tomasi" gives corners without descriptors (tracked by KLT).
DETECTORS: tuple[str, ...] = ("brisk", "orb", "sift", "akaze", "shi_tomasi")
#: How a tracker follows features: pyramidal Lucas–Kanade or descriptor matching.
TRACKING_MODES: tuple[str, ...] = ("optical_flow", "descriptor")
#: Descriptor support radius per unit of ``cv2.KeyPoint.size``, measured as the module
#: docstring says (largest ratio over the key points measured).
SUPPORT_PER_SIZE: dict[str, float] = {"brisk": 1.66, "orb": 0.71, "sift": 6.5, "akaze": 8.8}
#: A key point's coordinates are sub-pixel while the distance map is per pixel centre:
#: the nearest centre lies within half a diagonal, so that much is added to every margin.
_PIXEL_SLACK = 0.75
#: Lucas–Kanade stops after this many iterations or a step below this many pixels: tracks
#: that have not converged by then are rarely right, and OpenCV's 30 cost twice as much.
LK_ITERATIONS = 10
LK_EPSILON_PX = 0.03
#: Supports up to this radius (pixels, slack included) are checked pixel by pixel around
#: each point where no distance map was made; wider ones (SIFT's, AKAZE's) make the map.
_MAX_DISC_CHECK_PX = 16.0
#: Matches used by the RANSAC fit of :func:`match_inliers`; below this the count is 0.
_MIN_FUNDAMENTAL_MATCHES = 8
#: Share of pixels at which the sensor noise alone reaches the corner floor of the
#: Shi–Tomasi detection: about three pixels in a 640x480 frame of pure noise, so that a
#: cell without texture stays empty.
NOISE_CORNER_RATE = 1e-5
#: Largest disparity searched by default, as a share of the image width: 160 px at 640,
#: above the ~130 px of a 12 cm baseline at 0.5 m with a 70 degree lens.
DEFAULT_MAX_DISPARITY_SHARE = 0.25

@dataclasses.dataclass(frozen=True)
class FeatureConfig:
    """How features are detected, kept, matched and tracked.

    Attributes:
        detector: one of :data:`DETECTORS`.
        max_features: most features per image, over all grid cells, tracked and new
            together (a true cap).
        grid_cols, grid_rows: bucketing grid. Shi–Tomasi corners are detected per cell,
            each cell with its own threshold; the budget is shared out by filling the
            emptiest cells first (a cell takes one more only once every cell with
            candidates left holds as many), strongest first within a cell.
        margin_scale: share of the detector's descriptor support radius
            (:data:`SUPPORT_PER_SIZE`, or the KLT window's half-diagonal) that must be free
            of caustic pixels around a feature; 0 = only the feature's own pixel.
        normalise: divide the grey image by its local mean first.
        normalise_clean_only: take that local mean over clean pixels only. Off by default:
            the clean pixels change with the mask from frame to frame, and so would the
            normalised image under a tracked feature (see the module's tracking table).
        normalise_sigma: scale of that local mean, as a share of the image's longer side
            (caustic cells span a share of the frame, not a number of pixels).
        flatten: where the frame comes with a light-field model's caustic gain, divide the
            gain out (:func:`~caustic_ros.core.light_field.flattened`) before the local
            normalisation (on by default). The gain takes the broad caustic light out, which
            a local mean of a few pixels cannot, and the normalisation the part the model
            misses: on the stress paths, where caustics are the strongest texture of the
            seabed, tracks then follow the seabed instead of the light (an orbit climbing to
            3 m over seagrass: 120 of 121 pairs tracked, ATE 0.05 % of the path, against 83
            and 7.1 % on the normalised image alone). Frames without a gain are normalised
            as ``normalise`` says.
        ratio: Lowe's ratio test on top of the cross-check; 1.0 switches it off.
        tracking: one of :data:`TRACKING_MODES`, for :class:`FeatureTracker` and
            :func:`match_inliers`.
        klt_window_px: Lucas–Kanade window side (odd), also Shi–Tomasi's block scale.
        klt_levels: pyramid levels above the full image for temporal tracking.
        fb_max_px: forward–backward error above which a track is dropped.
        track_ransac_px: a track further than this from its epipolar line under the frame
            pair's RANSAC fundamental matrix is dropped (see
            :func:`~caustic_ros.core.feature_tracker.consistent_with_one_motion`).
        min_distance_px: least distance between two features (Shi–Tomasi spacing, and
            new features kept this far from tracked ones).
        quality_level: Shi–Tomasi's share of the strongest corner of its grid cell a
            corner must reach.
        noise_std_grey: temporal noise of the camera at mid-grey, in 8-bit grey levels:
            sets the absolute floor under which a corner response is taken for noise
            (see :func:`shi_tomasi_cell_corners`); 0 = no floor.
        max_disparity_px: stereo: largest disparity searched (rectified pixels); None =
            :data:`DEFAULT_MAX_DISPARITY_SHARE` of the image width.
        stereo_min_score: stereo: least normalised cross-correlation of a left patch
            and its right match along the rectified row.
        stereo_uniqueness: stereo: the best match's dissimilarity (1 - correlation) must
            be below this share of the next best match's, a window's half-width away
            (1 = no check).
        max_row_error_px: stereo: largest row difference of a rectified correspondence.
        ransac_px: :func:`match_inliers`: distance to the epipolar line of an inlier.
    """

    detector: str = "shi_tomasi"
    max_features: int = 250
    grid_cols: int = 8
    grid_rows: int = 6
    margin_scale: float = 1.0
    normalise: bool = True
    normalise_clean_only: bool = False
    normalise_sigma: float = 0.004
    flatten: bool = True
    ratio: float = 1.0
    tracking: str = "optical_flow"
    klt_window_px: int = 15
    klt_levels: int = 3
    fb_max_px: float = 1.0
    track_ransac_px: float = 1.0
    min_distance_px: float = 8.0
    quality_level: float = 0.01
    noise_std_grey: float = 2.0
    max_disparity_px: float | None = None
    stereo_min_score: float = 0.5
    stereo_uniqueness: float = 0.9
    max_row_error_px: float = 1.5
    ransac_px: float = 1.0

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ConfigError` (one line) on the first invalid value."""
        checks: tuple[tuple[bool, str], ...] = (
            (self.detector in DETECTORS, f"feature detector must be one of {', '.join(DETECTORS)}, got {self.detector!r}"),
            (self.tracking in TRACKING_MODES,
             f"feature tracking must be one of {', '.join(TRACKING_MODES)}, got {self.tracking!r}"),
            (not (self.tracking == "descriptor" and self.detector == "shi_tomasi"),
             "descriptor tracking needs a detector with descriptors, not shi_tomasi"),
            (isinstance(self.max_features, int) and 1 <= self.max_features <= 100_000,
             f"max features must be an integer in [1, 100000], got {self.max_features}"),
            (isinstance(self.grid_cols, int) and isinstance(self.grid_rows, int)
             and 1 <= self.grid_cols <= 64 and 1 <= self.grid_rows <= 64,
             f"feature grid must be 1..64 cells per side, got {self.grid_cols}x{self.grid_rows}"),
            (0.0 <= self.margin_scale <= 4.0, f"margin scale must be in [0, 4], got {self.margin_scale}"),
            (0.0 < self.normalise_sigma <= 0.5, f"normalise sigma must be in (0, 0.5] of the image side, got "
                                                f"{self.normalise_sigma}"),
            (0.0 < self.ratio <= 1.0, f"ratio test must be in (0, 1] (1 = off), got {self.ratio}"),
            (isinstance(self.klt_window_px, int) and self.klt_window_px % 2 == 1 and 5 <= self.klt_window_px <= 61,
             f"KLT window must be an odd integer in [5, 61] px, got {self.klt_window_px}"),
            (isinstance(self.klt_levels, int) and 0 <= self.klt_levels <= 6,
             f"KLT levels must be an integer in [0, 6], got {self.klt_levels}"),
            (self.fb_max_px > 0.0, f"forward-backward limit must be > 0 px, got {self.fb_max_px}"),
            (self.track_ransac_px > 0.0, f"track RANSAC threshold must be > 0 px, got {self.track_ransac_px}"),
            (self.min_distance_px >= 0.0, f"min feature distance must be >= 0 px, got {self.min_distance_px}"),
            (0.0 < self.quality_level < 1.0, f"quality level must be in (0, 1), got {self.quality_level}"),
            (0.0 <= self.noise_std_grey <= 64.0,
             f"noise std must be in [0, 64] grey levels, got {self.noise_std_grey}"),
            (self.max_disparity_px is None or self.max_disparity_px > 0.0,
             f"max disparity must be > 0 px or None, got {self.max_disparity_px}"),
            (-1.0 <= self.stereo_min_score < 1.0, f"stereo min score must be in [-1, 1), got {self.stereo_min_score}"),
            (0.0 < self.stereo_uniqueness <= 1.0,
             f"stereo uniqueness must be in (0, 1] (1 = off), got {self.stereo_uniqueness}"),
            (self.max_row_error_px > 0.0, f"max row error must be > 0 px, got {self.max_row_error_px}"),
            (self.ransac_px > 0.0, f"RANSAC threshold must be > 0 px, got {self.ransac_px}"),
        )
        for ok, msg in checks:
            if not ok:
                raise ConfigError(msg)

    def max_disparity_for(self, width: int) -> float:
        """Largest disparity searched in images ``width`` pixels wide."""
        if self.max_disparity_px is not None:
            return float(self.max_disparity_px)
        return DEFAULT_MAX_DISPARITY_SHARE * width


@dataclasses.dataclass(frozen=True, eq=False)
class Features:
    """Features of one image.

    Attributes:
        points: ``(N, 2) float32`` raw (distorted) pixel coordinates ``(u, v)``.
        ids: ``(N,) int64``; persistent across frames when made by a
            :class:`~caustic_ros.core.feature_tracker.FeatureTracker`, 0..N-1 otherwise.
        descriptors: ``(N, D)`` uint8 (binary: BRISK, ORB, AKAZE) or float32 (SIFT), or
            None (Shi–Tomasi). A tracked feature keeps the descriptor of its detection.
        sizes: ``(N,) float32`` key point diameter in pixels (the KLT window for corners).
        responses: ``(N,) float32`` detector response (bucketing keeps the strongest).
        velocities: ``(N, 2) float32`` pixel velocity in px/s since the previous frame
            (zeros for new features).
        ages: ``(N,) int32`` frames the feature has been tracked; 0 = new in this frame.
    """

    points: np.ndarray
    ids: np.ndarray
    descriptors: np.ndarray | None
    sizes: np.ndarray
    responses: np.ndarray
    velocities: np.ndarray
    ages: np.ndarray

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @classmethod
    def empty(cls, descriptor_width: int = 0, descriptor_dtype: type = np.uint8) -> Features:
        """No features (descriptors ``(0, descriptor_width)`` when a width is given, else None)."""
        descriptors = np.zeros((0, descriptor_width), descriptor_dtype) if descriptor_width else None
        return cls(points=np.zeros((0, 2), np.float32), ids=np.zeros(0, np.int64), descriptors=descriptors,
                   sizes=np.zeros(0, np.float32), responses=np.zeros(0, np.float32),
                   velocities=np.zeros((0, 2), np.float32), ages=np.zeros(0, np.int32))

    def subset(self, keep: np.ndarray) -> Features:
        """The features selected by ``keep`` (a bool mask or index array)."""
        return Features(points=self.points[keep], ids=self.ids[keep],
                        descriptors=None if self.descriptors is None else self.descriptors[keep],
                        sizes=self.sizes[keep], responses=self.responses[keep],
                        velocities=self.velocities[keep], ages=self.ages[keep])


@dataclasses.dataclass(frozen=True)
class MatchCount:
    """What :func:`match_inliers` found between two images.

    Attributes:
        matches: cross-checked matches (or forward–backward-checked tracks).
        inliers: of those, RANSAC inliers of a fundamental matrix.
        points_a, points_b: ``(M, 2) float32`` the inlier correspondences.
    """

    matches: int
    inliers: int
    points_a: np.ndarray
    points_b: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class PreparedImage:
    """An image as the feature code works on it (build with :func:`prepare_image`).

    Attributes:
        grey: ``(H, W) uint8`` luminance, locally normalised when the config says so.
        clean_distance: ``(H, W) float32`` distance in pixels from each pixel centre to
            the nearest caustic pixel centre (0 on caustics), or None without a mask (or
            where it was not computed: see ``clean``).
        clean: ``(H, W) uint8`` 255 = caustic-free, or None without a mask. An image
            prepared without distances checks supports on these pixels directly.
        local_mean: ``(H, W) float32`` the camera's grey levels ``grey`` was divided by
            (locally normalised images), or None where ``grey`` is the camera's own scale.
    """

    grey: np.ndarray
    clean_distance: np.ndarray | None
    clean: np.ndarray | None = None
    local_mean: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return (int(self.grey.shape[0]), int(self.grey.shape[1]))

    def distances(self) -> np.ndarray | None:
        """``clean_distance``, computed now from ``clean`` where it was left out; None without a mask."""
        if self.clean_distance is None and self.clean is not None:
            object.__setattr__(self, "clean_distance", cv2.distanceTransform(self.clean, cv2.DIST_L2, 5))
        return self.clean_distance

    def noise_std(self, rows: np.ndarray, columns: np.ndarray, mid_grey_std: float) -> np.ndarray:
        """``(N,) float32`` sensor noise of ``grey`` at pixels ``(rows, columns)``, in its grey levels.

        The camera's noise (:func:`~caustic_ros.core.photometric.sensor_noise_std`) at the
        pixel's brightness, scaled as the normalisation scaled that pixel: dividing by a dark
        local mean amplifies its noise as much as its texture.
        """
        if self.local_mean is None:
            return sensor_noise_std(self.grey[rows, columns], mid_grey_std)
        mean = self.local_mean[rows, columns]
        return sensor_noise_std(mean, mid_grey_std) * (np.float32(NORMALISED_MEAN_LEVEL) / mean)

    def support_is_clean(self, points: np.ndarray, radii: np.ndarray | float) -> np.ndarray:
        """``(N,) bool``: True where no caustic pixel lies within ``radii`` of ``points`` ``(N, 2)``
        and the point is inside the image."""
        height, width = self.shape
        points = np.asarray(points, np.float32).reshape(-1, 2)
        inside = np.isfinite(points).all(axis=1)
        inside &= (points[:, 0] >= 0) & (points[:, 0] <= width - 1) & (points[:, 1] >= 0) & (points[:, 1] <= height - 1)
        if self.clean_distance is None and self.clean is None:
            return inside
        columns = np.clip(np.rint(np.nan_to_num(points[:, 0])), 0, width - 1).astype(np.intp)
        rows = np.clip(np.rint(np.nan_to_num(points[:, 1])), 0, height - 1).astype(np.intp)
        limits = np.broadcast_to(np.asarray(radii, np.float32) + np.float32(_PIXEL_SLACK), (len(points),))
        if self.clean_distance is None and self.clean is not None \
                and (len(points) == 0 or float(limits.max()) <= _MAX_DISC_CHECK_PX):
            return inside & _no_caustic_within(self.clean, rows, columns, limits)
        distance = self.distances()
        assert distance is not None
        return inside & (distance[rows, columns] > limits)


def prepare_image(image: np.ndarray, mask: np.ndarray | None, config: FeatureConfig, *,
                  distances: bool = True, gain: np.ndarray | None = None) -> PreparedImage:
    """Check an image and its caustic mask once and turn them into what detection needs.

    Args:
        image: ``(H, W)`` mono or ``(H, W, 3)`` BGR, uint8 (uint16 is scaled).
        mask: ``(H, W)`` uint8 caustic mask, 255 = caustic (bool also accepted), or None.
        config: normalisation settings.
        distances: compute the distance map now. An image that only checks the supports
            of a few hundred points (a stereo pair's right image) does without: its
            :meth:`PreparedImage.support_is_clean` looks at the pixels around each point
            instead (a distance transform of 640x480 costs more than that).
        gain: ``(H, W)`` the frame's caustic gain (a light-field model's), divided out where
            ``config.flatten``.

    Raises:
        ImageEncodingError: empty image or unsupported dtype / channels.
        ConfigError: a mask that does not fit the image.
    """
    grey = grey_image(image)
    clean = clean_pixels(mask, grey.shape)
    mean = None
    if config.flatten and gain is not None:
        grey = flattened(grey, gain)
    if config.normalise:
        grey, mean = local_normalisation(grey, clean if config.normalise_clean_only else None,
                                         config.normalise_sigma * max(grey.shape))
    distance = None
    if clean is not None and distances:
        distance = cv2.distanceTransform(clean, cv2.DIST_L2, 5)
    return PreparedImage(grey=grey, clean_distance=distance, clean=clean, local_mean=mean)


def support_radii(sizes: np.ndarray, config: FeatureConfig) -> np.ndarray:
    """``(N,) float32`` caustic-free radius each feature needs (``margin_scale`` x support).

    Args:
        sizes: ``(N,)`` key point sizes (``cv2.KeyPoint.size``).
        config: detector and margin scale.
    """
    sizes = np.asarray(sizes, np.float32)
    if config.detector == "shi_tomasi":
        return np.full(sizes.shape, config.margin_scale * klt_support_px(config), np.float32)
    return (config.margin_scale * SUPPORT_PER_SIZE[config.detector] * sizes).astype(np.float32)


def klt_support_px(config: FeatureConfig) -> float:
    """Half-diagonal of the Lucas–Kanade window: the farthest pixel a track compares."""
    return (config.klt_window_px // 2) * math.sqrt(2.0)


def detect_features(image: np.ndarray, mask: np.ndarray | None = None,
                    config: FeatureConfig = FeatureConfig()) -> Features:
    """Features on the caustic-free part of one image (Sec. 3.2.2: detection on "non-caustics").

    Args:
        image: ``(H, W)`` mono or ``(H, W, 3)`` BGR, uint8.
        mask: ``(H, W)`` uint8 caustic mask, 255 = caustic, or None (no masking).
        config: detector, bucketing, margin and normalisation.

    Returns:
        At most ``config.max_features`` features spread over the grid (the emptiest cells
        filled first), none whose descriptor support (times ``margin_scale``) touches a
        caustic pixel; ids 0..N-1, velocities zero, ages zero.

    Raises:
        ImageEncodingError: empty image or unsupported dtype / channels.
        ConfigError: a mask that does not fit the image.
    """
    return detect_prepared(prepare_image(image, mask, config), config)


def detect_prepared(prepared: PreparedImage, config: FeatureConfig, *,
                    occupied: np.ndarray | None = None) -> Features:
    """:func:`detect_features` on an image already prepared, optionally around features kept.

    Args:
        prepared: from :func:`prepare_image` with the same ``config``.
        config: detector and bucketing.
        occupied: ``(K, 2)`` points of features already kept (a tracker's tracks): they
            count against the budget (``max_features - K`` new ones at most) and their
            cells' fill, and new features keep ``config.min_distance_px`` away from them.

    Returns:
        The new features only, ids 0..N-1.
    """
    occupied = np.zeros((0, 2), np.float32) if occupied is None else np.asarray(occupied, np.float32).reshape(-1, 2)
    budget = config.max_features - len(occupied)
    if budget <= 0:
        return _empty_for(config)
    filled = np.bincount(cell_of(occupied, prepared.shape, config), minlength=config.grid_cols * config.grid_rows)
    if config.detector == "shi_tomasi":
        points, responses = _shi_tomasi(prepared, config, occupied)
        sizes = np.full(len(points), config.klt_window_px, np.float32)
        keep = _bucket(points, responses, prepared.shape, config, filled, budget)
        return _features(points[keep], None, sizes[keep], responses[keep])
    detector = _detector(config)
    allowed = _farther_than(prepared.distances(), _PIXEL_SLACK)
    keypoints = detector.detect(prepared.grey, allowed)
    if not keypoints:
        return _empty_for(config)
    points = np.array([k.pt for k in keypoints], np.float32).reshape(-1, 2)
    sizes = np.array([k.size for k in keypoints], np.float32)
    responses = np.array([k.response for k in keypoints], np.float32)
    good = prepared.support_is_clean(points, support_radii(sizes, config))
    if len(occupied) and config.min_distance_px > 0:
        good &= _far_from(points, occupied, config.min_distance_px)
    candidates = np.flatnonzero(good)
    keep = candidates[_bucket(points[candidates], responses[candidates], prepared.shape, config, filled, budget)]
    # Descriptors only for the survivors: computing them is most of the cost.
    kept_keypoints = [keypoints[i] for i in keep]
    kept_keypoints, descriptors = detector.compute(prepared.grey, kept_keypoints)
    if descriptors is None or not kept_keypoints:
        return _empty_for(config)
    points = np.array([k.pt for k in kept_keypoints], np.float32).reshape(-1, 2)
    sizes = np.array([k.size for k in kept_keypoints], np.float32)
    responses = np.array([k.response for k in kept_keypoints], np.float32)
    return _features(points, descriptors, sizes, responses)


def shi_tomasi_corners(grey: np.ndarray, allowed: np.ndarray | None, *, max_corners: int, quality_level: float,
                       min_distance_px: float, block_size: int) -> np.ndarray:
    """Shi–Tomasi corners (``cv2.goodFeaturesToTrack``) where ``allowed`` is non-zero.

    Args:
        grey: ``(H, W) uint8``.
        allowed: ``(H, W) uint8``, non-zero where a corner may lie, or None.
        max_corners, quality_level, min_distance_px, block_size: as OpenCV's.

    Returns:
        ``(N, 2) float32`` corner positions, strongest first.
    """
    corners = cv2.goodFeaturesToTrack(grey, max_corners, quality_level, min_distance_px, mask=allowed,
                                      blockSize=block_size)
    if corners is None:
        return np.zeros((0, 2), np.float32)
    return corners.reshape(-1, 2).astype(np.float32)


def shi_tomasi_cell_corners(grey: np.ndarray, allowed: np.ndarray | None, *, grid: tuple[int, int],
                            quality_level: float, min_distance_px: float, block_size: int, window_px: int,
                            floor: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Shi–Tomasi corners with a threshold per grid cell and an absolute floor.

    ``cv2.goodFeaturesToTrack`` keeps corners above ``quality_level`` times the strongest
    corner of the whole image, so one high-contrast object (a survey target on fine sand)
    raises the bar above every corner of the seabed around it. Here each cell's corners
    are measured against that cell's own strongest, as ORB-SLAM detects FAST corners per
    cell with a threshold of their own, and kept ``min_distance_px`` apart strongest first
    as goodFeaturesToTrack keeps them (across cell borders too). The floor keeps a cell
    without usable texture empty instead of filling it with the strongest of its noise: it
    judges the tracking window (``window_px``), Shi and Tomasi's own criterion of a good
    feature, not the small block that places the corner.

    Args:
        grey: ``(H, W) uint8``.
        allowed: ``(H, W) uint8``, non-zero where a corner may lie, or None.
        grid: ``(columns, rows)`` of the cells.
        quality_level: share of its cell's strongest corner a corner must reach.
        min_distance_px: least distance between two corners.
        block_size: the structure tensor's window of the corner response, as OpenCV's.
        window_px: the tracking window the floor judges.
        floor: ``floor(rows, columns)`` gives the least response ``(N,)`` of the tracking
            window a corner at those pixels must have, or None for no floor.

    Returns:
        ``(N, 2) float32`` corner positions and ``(N,) float32`` their responses (the
        smaller structure-tensor eigenvalue over ``block_size``, ``cv2.cornerMinEigenVal``
        in its units for uint8 images), strongest first.
    """
    placing = cv2.cornerMinEigenVal(grey, block_size, ksize=3)
    height, width = grey.shape
    grid_cols, grid_rows = grid
    # goodFeaturesToTrack keeps the corners apart (strongest first, across cell borders
    # too); its own threshold is set at the lowest of the cells' thresholds, which are
    # applied after it.
    lowest, strongest = np.inf, 0.0
    for row in range(grid_rows):
        for column in range(grid_cols):
            top, bottom = row * height // grid_rows, (row + 1) * height // grid_rows
            left, right = column * width // grid_cols, (column + 1) * width // grid_cols
            cell_allowed = None if allowed is None else allowed[top:bottom, left:right]
            best = cv2.minMaxLoc(placing[top:bottom, left:right], cell_allowed)[1]
            if best > 0.0:
                lowest, strongest = min(lowest, best), max(strongest, best)
    if not strongest > 0.0:
        return np.zeros((0, 2), np.float32), np.zeros(0, np.float32)
    level = max(quality_level * lowest / strongest, 1e-6)
    corners = cv2.goodFeaturesToTrack(grey, 0, level, min_distance_px, mask=allowed, blockSize=block_size)
    if corners is None:
        return np.zeros((0, 2), np.float32), np.zeros(0, np.float32)
    points = corners.reshape(-1, 2).astype(np.float32)
    columns = np.clip(np.rint(points[:, 0]).astype(np.intp), 0, width - 1)
    rows = np.clip(np.rint(points[:, 1]).astype(np.intp), 0, height - 1)
    values = placing[rows, columns]
    keep = np.ones(len(points), bool)
    if floor is not None:
        keep = cv2.cornerMinEigenVal(grey, window_px, ksize=3)[rows, columns] >= floor(rows, columns)
    cells = (rows * grid_rows // height) * grid_cols + columns * grid_cols // width
    cell_strongest = np.zeros(grid_cols * grid_rows, np.float32)
    np.maximum.at(cell_strongest, cells[keep], values[keep])
    keep &= values >= np.float32(quality_level) * cell_strongest[cells]
    order = np.flatnonzero(keep)[np.argsort(-values[keep], kind="stable")]
    return points[order], values[order].astype(np.float32)


@functools.lru_cache(maxsize=8)
def noise_response_quantile(block_size: int, rate: float = NOISE_CORNER_RATE) -> float:
    """The corner response over ``block_size`` that white noise of unit standard deviation
    exceeds at a share ``rate`` of its pixels (``cv2.cornerMinEigenVal``, 3x3 Sobel, in the
    units of a float image: multiply by the noise variance and divide by 255^2 for a uint8
    image).

    Measured once on a seeded noise image: the distribution has no closed form
    (the smaller eigenvalue of a correlated 2x2 scatter matrix), but it is the noise's,
    not a scene's.
    """
    # A million pixels: the quantile at the default rate moves by a few per cent between seeds.
    noise = np.random.default_rng(0).standard_normal((1024, 1024)).astype(np.float32)
    margin = block_size + 2
    response = cv2.cornerMinEigenVal(noise, block_size, ksize=3)[margin:-margin, margin:-margin].ravel()
    rank = min(response.size - 1, int(round((1.0 - rate) * (response.size - 1))))
    return float(np.partition(response, rank)[rank])


def track_points_lk(previous: np.ndarray, current: np.ndarray, points: np.ndarray, *, window_px: int, levels: int,
                    fb_max_px: float | None = None, initial: np.ndarray | None = None,
                    iterations: int = LK_ITERATIONS,
                    epsilon_px: float = LK_EPSILON_PX) -> tuple[np.ndarray, np.ndarray]:
    """Pyramidal Lucas–Kanade tracks of ``points`` from ``previous`` to ``current``.

    Args:
        previous, current: ``(H, W) uint8`` images.
        points: ``(N, 2) float32`` positions in ``previous``.
        window_px: window side; levels: pyramid levels above the full image.
        fb_max_px: if given, each track is also run back from ``current`` and dropped when
            it does not return within this many pixels (forward–backward check; see
            :func:`tracks_return` to run it on fewer tracks).
        initial: ``(N, 2)`` first guesses in ``current`` (default: the same positions).
        iterations, epsilon_px: stopping rule of each level's iterations.

    Returns:
        ``(N, 2) float32`` positions in ``current`` and ``(N,) bool`` tracked flags.
    """
    points = np.ascontiguousarray(points, np.float32).reshape(-1, 1, 2)
    count = points.shape[0]
    if count == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    window = (window_px, window_px)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, iterations, epsilon_px)
    flags = 0
    guess = None
    if initial is not None:
        guess = np.ascontiguousarray(initial, np.float32).reshape(-1, 1, 2).copy()
        flags = cv2.OPTFLOW_USE_INITIAL_FLOW
    tracked, status, _ = cv2.calcOpticalFlowPyrLK(previous, current, points, guess, winSize=window,
                                                  maxLevel=levels, flags=flags, criteria=criteria)
    tracked = tracked.reshape(count, 2).astype(np.float32, copy=False)
    ok = status.reshape(-1) == 1
    if fb_max_px is not None:
        ok = tracks_return(previous, current, points.reshape(count, 2), tracked, ok, window_px=window_px,
                           levels=levels, fb_max_px=fb_max_px, iterations=iterations, epsilon_px=epsilon_px)
    return tracked, ok


def tracks_return(previous: np.ndarray, current: np.ndarray, points: np.ndarray, tracked: np.ndarray,
                  candidates: np.ndarray, *, window_px: int, levels: int, fb_max_px: float,
                  iterations: int = LK_ITERATIONS, epsilon_px: float = LK_EPSILON_PX,
                  initial: np.ndarray | None = None) -> np.ndarray:
    """The forward–backward check of :func:`track_points_lk`, run on the candidate tracks only.

    Each candidate is tracked back from ``tracked`` in ``current`` to ``previous`` (starting
    at its origin) and kept when it returns within ``fb_max_px`` of ``points``. A caller
    that drops tracks for cheaper reasons first (a caustic under the new position, a wrong
    stereo row) checks only what is left: the result is the same, at a fraction of the cost.

    Args:
        previous, current: the images of the forward tracks.
        points: ``(N, 2)`` positions in ``previous``; tracked: ``(N, 2)`` in ``current``.
        candidates: ``(N,) bool`` tracks to check; the others come back False.
        window_px, levels, iterations, epsilon_px: as the forward tracks.
        fb_max_px: largest distance of a returning track from its origin.
        initial: ``(N, 2)`` where each forward track started in ``current`` (its first
            guess), or None where it started at its origin. The backward track starts as
            far from the origin as the forward track ended from its first guess: from the
            origin itself, a track that a wrong first guess left on the wrong texture would
            fall back into the origin's own minimum and pass for a true one.

    Returns:
        ``(N,) bool``: candidates that came back.
    """
    ok = np.asarray(candidates, bool).copy()
    index = np.flatnonzero(ok)
    if index.size == 0:
        return ok
    origin = np.ascontiguousarray(np.asarray(points, np.float32).reshape(-1, 2)[index]).reshape(-1, 1, 2)
    start = np.ascontiguousarray(np.asarray(tracked, np.float32).reshape(-1, 2)[index]).reshape(-1, 1, 2)
    back_guess = origin.copy()
    if initial is not None:
        guess = np.asarray(initial, np.float32).reshape(-1, 2)[index].reshape(-1, 1, 2)
        back_guess = np.ascontiguousarray(origin + (start - guess), np.float32)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, iterations, epsilon_px)
    back, back_status, _ = cv2.calcOpticalFlowPyrLK(current, previous, start, back_guess,
                                                    winSize=(window_px, window_px), maxLevel=levels,
                                                    flags=cv2.OPTFLOW_USE_INITIAL_FLOW, criteria=criteria)
    error = np.linalg.norm((back - origin).reshape(-1, 2), axis=1)
    ok[index] = (back_status.reshape(-1) == 1) & (error <= fb_max_px)
    return ok


def match_descriptors(descriptors_a: np.ndarray, descriptors_b: np.ndarray, *, ratio: float = 1.0) -> np.ndarray:
    """Cross-checked nearest-neighbour matches (Sec. 3.2.2: "left-to-right and right-to-left").

    A pair is kept only when each descriptor is the other's nearest neighbour; with
    ``ratio < 1`` the nearest must also be closer than ``ratio`` times the second nearest
    in the other image (Lowe's test). Binary descriptors (uint8) are compared by Hamming
    distance, float ones (SIFT) by L2.

    Args:
        descriptors_a: ``(Na, D)`` uint8 or float32.
        descriptors_b: ``(Nb, D)`` of the same dtype and width.
        ratio: ratio-test limit, 1.0 = off.

    Returns:
        ``(M, 2) int64`` index pairs ``(i in a, j in b)``, ordered by ``i``.

    Raises:
        GeometryError: descriptors of different widths or dtypes, or not 2-D.
    """
    a = np.asarray(descriptors_a)
    b = np.asarray(descriptors_b)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or a.dtype != b.dtype:
        msg = f"descriptors do not match each other: {a.shape} {a.dtype} and {b.shape} {b.dtype}"
        raise GeometryError(msg)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((0, 2), np.int64)
    norm = cv2.NORM_HAMMING if a.dtype == np.uint8 else cv2.NORM_L2
    if a.dtype not in (np.uint8, np.float32):
        a, b = a.astype(np.float32), b.astype(np.float32)
    matcher = cv2.BFMatcher(norm, crossCheck=False)
    backward = np.full(len(b), -1, np.int64)
    for match in matcher.match(b, a):
        backward[match.queryIdx] = match.trainIdx
    pairs = []
    use_ratio = ratio < 1.0 and len(b) >= 2
    forward = matcher.knnMatch(a, b, k=2) if use_ratio else [[m] for m in matcher.match(a, b)]
    for candidates in forward:
        if not candidates:
            continue
        best = candidates[0]
        if backward[best.trainIdx] != best.queryIdx:
            continue
        if use_ratio and len(candidates) > 1 and not best.distance < ratio * candidates[1].distance:
            continue
        pairs.append((best.queryIdx, best.trainIdx))
    return np.array(pairs, np.int64).reshape(-1, 2)


def match_inliers(image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray | None = None,
                  mask_b: np.ndarray | None = None, config: FeatureConfig = FeatureConfig(), *,
                  gain_a: np.ndarray | None = None, gain_b: np.ndarray | None = None) -> MatchCount:
    """How many correspondences survive between two views: the paper's matching test (Sec. 2.3.2, 3.2.2).

    Features are detected on both images (``config.tracking == "descriptor"``) and
    matched with the cross-check, or detected on ``image_a`` and followed into ``image_b``
    by Lucas–Kanade with the forward–backward check (``"optical_flow"``; tracks landing
    within their margin of a caustic of ``mask_b`` are dropped). The correspondences go to
    ``cv2.findFundamentalMat`` (RANSAC, ``config.ransac_px``).

    Args:
        image_a, image_b: ``(H, W)`` mono or ``(H, W, 3)`` BGR uint8 views of one scene.
        mask_a, mask_b: their caustic masks (``(H, W) uint8``, 255 = caustic) or None.
        gain_a, gain_b: their caustic gains, divided out where ``config.flatten``, or None.
        config: the pipeline under test.

    Returns:
        The match and inlier counts and the inlier points.

    Raises:
        ImageEncodingError, ConfigError: as :func:`prepare_image`.
    """
    prepared_a = prepare_image(image_a, mask_a, config, gain=gain_a)
    prepared_b = prepare_image(image_b, mask_b, config, gain=gain_b)
    features_a = detect_prepared(prepared_a, config)
    if config.tracking == "optical_flow":
        points_b, ok = track_points_lk(prepared_a.grey, prepared_b.grey, features_a.points,
                                       window_px=config.klt_window_px, levels=config.klt_levels,
                                       fb_max_px=config.fb_max_px)
        ok &= prepared_b.support_is_clean(points_b, support_radii(features_a.sizes, config))
        points_a, points_b = features_a.points[ok], points_b[ok]
    else:
        features_b = detect_prepared(prepared_b, config)
        if features_a.descriptors is None or features_b.descriptors is None:
            pairs = np.zeros((0, 2), np.int64)
        else:
            pairs = match_descriptors(features_a.descriptors, features_b.descriptors, ratio=config.ratio)
        points_a, points_b = features_a.points[pairs[:, 0]], features_b.points[pairs[:, 1]]
    matches = len(points_a)
    empty = np.zeros((0, 2), np.float32)
    if matches < _MIN_FUNDAMENTAL_MATCHES:
        return MatchCount(matches=matches, inliers=0, points_a=empty, points_b=empty)
    _, inlier_flags = cv2.findFundamentalMat(points_a, points_b, cv2.FM_RANSAC, config.ransac_px, 0.999)
    if inlier_flags is None:
        return MatchCount(matches=matches, inliers=0, points_a=empty, points_b=empty)
    inlier = inlier_flags.reshape(-1).astype(bool)
    return MatchCount(matches=matches, inliers=int(inlier.sum()), points_a=points_a[inlier], points_b=points_b[inlier])


# -- helpers: inputs are checked above ------------------------------------------------------

_DETECTOR_CACHE = threading.local()


def _detector(config: FeatureConfig) -> cv2.Feature2D:
    """One OpenCV detector per thread and setting: BRISK takes ~30 ms to build its pattern."""
    cache: dict[tuple[str, int], cv2.Feature2D] = getattr(_DETECTOR_CACHE, "detectors", None) or {}
    _DETECTOR_CACHE.detectors = cache
    # Bucketing picks from the candidates: give it several per slot.
    candidates = 4 * config.max_features
    key = (config.detector, candidates)
    if key not in cache:
        if config.detector == "brisk":
            cache[key] = cv2.BRISK_create()
        elif config.detector == "orb":
            cache[key] = cv2.ORB_create(nfeatures=candidates)
        elif config.detector == "sift":
            cache[key] = cv2.SIFT_create(nfeatures=candidates)
        else:
            cache[key] = cv2.AKAZE_create()
    return cache[key]


def _shi_tomasi(prepared: PreparedImage, config: FeatureConfig,
                occupied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    radius = config.margin_scale * klt_support_px(config)
    allowed = _farther_than(prepared.distances(), radius + _PIXEL_SLACK)
    if len(occupied) and config.min_distance_px > 0:
        allowed = np.ones(prepared.shape, np.uint8) if allowed is None else allowed.copy()
        for u, v in np.rint(occupied).astype(int):
            cv2.circle(allowed, (int(u), int(v)), int(math.ceil(config.min_distance_px)), 0, -1)
    block = max(3, config.klt_window_px // 4 | 1)
    floor = None
    if config.noise_std_grey > 0:
        # The floor is what the camera's noise alone reaches (at a share NOISE_CORNER_RATE
        # of its pixels), not a share of any scene's corners. It is put on the tracking
        # window's response (the smaller eigenvalue of its gradients' scatter), which for
        # noise of standard deviation s is s^2 times that of unit noise: a window below it
        # holds no texture that Lucas–Kanade could tell from noise, and a cell without such
        # windows stays empty however weak its neighbours are. (The corner's own 3x3
        # response would be a poor judge: over 9 pixels noise reaches 8 times its mean,
        # and a floor there empties cells of weak seabed whose windows stand clear of the
        # noise.) The noise is the pixel's, after the normalisation scaled it (a dark local
        # mean amplifies noise and texture alike).
        unit = noise_response_quantile(config.klt_window_px) / 255.0**2

        def floor(rows: np.ndarray, columns: np.ndarray) -> np.ndarray:
            noise = prepared.noise_std(rows, columns, config.noise_std_grey)
            return np.float32(unit) * noise * noise

    return shi_tomasi_cell_corners(prepared.grey, allowed, grid=(config.grid_cols, config.grid_rows),
                                   quality_level=config.quality_level, min_distance_px=config.min_distance_px,
                                   block_size=block, window_px=config.klt_window_px, floor=floor)


def _farther_than(distance: np.ndarray | None, limit: float) -> np.ndarray | None:
    """``(H, W) uint8``, 1 where ``distance`` exceeds ``limit`` (detection masks only ask for
    non-zero), or None without a distance map."""
    if distance is None:
        return None
    return (distance > np.float32(limit)).view(np.uint8)


@functools.lru_cache(maxsize=16)
def _disc_offsets(limit: float, stride: int) -> tuple[int, np.ndarray, np.ndarray]:
    """The pixel centres within ``limit`` of a centre: their reach in pixels, their offsets
    in a raster of row length ``stride``, and their squared distances."""
    reach = int(math.floor(limit))
    dy, dx = np.mgrid[-reach:reach + 1, -reach:reach + 1]
    squared = (dy * dy + dx * dx).astype(np.float32).ravel()
    inside = squared <= np.float32(limit) ** 2
    return reach, (dy * stride + dx).ravel()[inside].astype(np.intp), squared[inside]


def _no_caustic_within(clean: np.ndarray, rows: np.ndarray, columns: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """``(N,) bool``: no caustic pixel centre (``clean == 0``) within ``limits`` of each pixel
    ``(rows, columns)``, as ``distanceTransform(clean) > limits`` says (outside the image is clean)."""
    if len(rows) == 0:
        return np.zeros(0, bool)
    height, width = clean.shape
    widest = float(limits.max())
    reach = int(math.floor(widest))
    # A clean border as wide as the reach, so that every disc lies inside the raster.
    padded = cv2.copyMakeBorder(clean, reach, reach, reach, reach, cv2.BORDER_CONSTANT, value=255)
    _, offsets, squared = _disc_offsets(widest, width + 2 * reach)
    centres = (rows + reach) * (width + 2 * reach) + (columns + reach)
    caustic = padded.ravel()[centres[:, None] + offsets[None, :]] == 0
    if float(limits.min()) < widest:
        caustic &= squared[None, :] <= (limits * limits)[:, None]
    return ~caustic.any(axis=1)


def cell_of(points: np.ndarray, shape: tuple[int, int], config: FeatureConfig) -> np.ndarray:
    """``(N,) intp`` the bucketing cell (row-major) of each point ``(N, 2)`` of an image of ``shape`` ``(H, W)``."""
    height, width = shape
    columns = np.clip((points[:, 0] * config.grid_cols / width).astype(np.intp), 0, config.grid_cols - 1)
    rows = np.clip((points[:, 1] * config.grid_rows / height).astype(np.intp), 0, config.grid_rows - 1)
    return rows * config.grid_cols + columns


def fill_cells_evenly(cells: np.ndarray, priority: np.ndarray, filled: np.ndarray, budget: int) -> np.ndarray:
    """Indices of at most ``budget`` items shared out over grid cells, emptiest cells first.

    Each cell's items are ranked by ``priority`` (highest first); an item's level is its
    cell's ``filled`` count plus its rank. Items are taken by level, then priority: every
    cell reaches one more item before any cell gets two more, so one busy cell cannot
    take the budget while others have items left (water-filling, a max-min fair share).

    Args:
        cells: ``(N,) int`` the cell of each item.
        priority: ``(N,)`` higher = taken first within a level.
        filled: ``(cells,) int`` items each cell holds already.
        budget: most items taken.

    Returns:
        ``(M,) intp`` indices into the items, in the order taken.
    """
    if len(cells) == 0 or budget <= 0:
        return np.zeros(0, np.intp)
    order = np.lexsort((-priority, cells))  # by cell, highest priority first within a cell
    sorted_cells = cells[order]
    starts = np.searchsorted(sorted_cells, sorted_cells, side="left")
    level = filled[sorted_cells] + (np.arange(len(order)) - starts)
    return order[np.lexsort((-priority[order], level))][:budget]


def _bucket(points: np.ndarray, responses: np.ndarray, shape: tuple[int, int], config: FeatureConfig,
            filled: np.ndarray, budget: int) -> np.ndarray:
    """Indices of at most ``budget`` points, the emptiest cells filled first, strongest first overall."""
    kept = fill_cells_evenly(cell_of(points, shape, config), responses, filled, min(budget, config.max_features))
    return kept[np.argsort(-responses[kept], kind="stable")]


def _far_from(points: np.ndarray, occupied: np.ndarray, distance: float) -> np.ndarray:
    # (N, K) distances are fine at a few hundred features each side.
    gaps = np.linalg.norm(points[:, None, :] - occupied[None, :, :], axis=2)
    return gaps.min(axis=1) >= distance


def _features(points: np.ndarray, descriptors: np.ndarray | None, sizes: np.ndarray,
              responses: np.ndarray) -> Features:
    count = len(points)
    return Features(points=np.ascontiguousarray(points, np.float32).reshape(-1, 2), ids=np.arange(count, dtype=np.int64),
                    descriptors=descriptors, sizes=sizes.astype(np.float32), responses=responses.astype(np.float32),
                    velocities=np.zeros((count, 2), np.float32), ages=np.zeros(count, np.int32))


def _empty_for(config: FeatureConfig) -> Features:
    widths = {"brisk": (64, np.uint8), "orb": (32, np.uint8), "sift": (128, np.float32), "akaze": (61, np.uint8)}
    if config.detector == "shi_tomasi":
        return Features.empty()
    width, dtype = widths[config.detector]
    return Features.empty(width, dtype)
