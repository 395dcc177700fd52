"""Caustic pixels of a keyframe replaced by real seabed pixels of other keyframes (paper Sec. 3).

For a target keyframe and one or more source keyframes taken at other moments (when the
caustic network has moved on), every caustic pixel of the target is given the colour of
the same seabed point in a source where that point is clean:

1. the source is recoloured to the target's l-alpha-beta statistics over clean pixels
   (Sec. 3.2.1), so that replaced pixels carry the target's exposure and white balance;
2. masked BRISK features, cross-checked matches and a RANSAC fundamental matrix give the
   pair's geometry (Sec. 3.2.2; :mod:`caustic_ros.core.rectification`), calibrated when
   camera models are known;
3. on the rectified pair, semi-global matching gives a disparity per pixel, its caustic
   gaps filled from 8 directions (Sec. 3.2.3; :mod:`caustic_ros.core.disparity`);
4. Eq. 1 and 2 place every target pixel in the source: ``x_source = x_target - d``
   (this module's disparities are ``x_target - x_source`` on the rectified rows); the
   source is sampled there only where its own mask says clean (Sec. 3.3);
5. back-projection: the source coordinates are composed with the rectifying maps, so
   the source is sampled once, straight into the target's original camera geometry,
   rather than resampled twice through the rectified canvas.

Beyond the paper:

- evidence: after alignment and colour transfer, a caustic pixel of the target is light
  *added* to the seabed, so it is replaced only where it is brighter than its clean
  source by :attr:`CorrectionConfig.min_brightening`. A mask margin then catches the
  halo the mask missed without touching seabed the mask flagged wrongly;
- several sources in turn fill what the first leaves unfilled;
- a seam blend adds to the replaced pixels a smooth offset that makes them meet the
  recorded pixels around them, so no edge shows at the mask border;
- the output differs from the input only at replaced pixels (bit-identical elsewhere).

numpy/cv2 only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.core.color_transfer import transfer_color_lab
from caustic_ros.core.disparity import DisparityConfig, DisparityResult, rectified_disparity
from caustic_ros.core.features import (
    FeatureConfig,
    Features,
    PreparedImage,
    detect_prepared,
    match_descriptors,
    prepare_image,
    track_points_lk,
)
from caustic_ros.core.photometric import grey_image
from caustic_ros.core.rectification import GEOMETRIES, PairGeometry, pair_geometry
from caustic_ros.errors import ConfigError, GeometryError, ImageEncodingError

#: Stop asking further sources once this share of the target's caustic pixels is left.
_DONE_SHARE = 0.002
#: Largest offset, grey levels, the seam blend may add to a replaced pixel.
_MAX_SEAM_OFFSET = 24.0
MATCHING_MODES = ("optical_flow", "descriptor")


@dataclasses.dataclass(frozen=True)
class CorrectionConfig:
    """How keyframes are corrected.

    Attributes:
        matching: how the pair's correspondences are found: ``"optical_flow"`` (corners on
            the clean, locally normalised target followed into the source by
            Lucas–Kanade, forward–backward checked) or ``"descriptor"`` (``detector``
            features on both, cross-checked: the paper's way). Measured on the project's
            world, descriptors of frames 0.5 s apart keep about 10 epipolar inliers of
            hundreds of matches — the light between the caustic lines changes under them
            — while the flow keeps 30-60 (see the evaluation).
        detector: feature detector for descriptor matching (BRISK, the paper's).
        max_features: features per keyframe for matching.
        ratio: Lowe's ratio test on top of the cross-check (1.0 = the paper's cross-check only).
        ransac_px: epipolar distance of a fundamental-matrix inlier.
        geometry: ``"auto"``, ``"rectified"`` (the paper's) or ``"homography"``.
        use_disparity: place pixels by the disparity (Eq. 1, 2); off copies pixels at the
            same rectified coordinates, as the paper's released code does.
        color_transfer: recolour sources to the target's statistics first (Sec. 3.2.1).
        margin_px: the target's mask is widened by this many pixels for correction. 0 by
            default: then only pixels of the caustic mask ever change. Measured on held-out
            rendered seabeds, 2 px lower the residual caustic light from 0.22 to 0.17 but
            change 2-3 % of the pixels the mask calls clean.
        source_margin_px: a source pixel is taken only this far from its own caustics: the
            halo around a caustic line is light the source's mask leaves out.
        min_brightening: a caustic pixel is replaced only where it is at least this share
            brighter than its source (0 = every masked pixel with a source).
        blend_sigma_px: scale of the seam blend (0 = off).
        max_sources: most source keyframes tried for one target.
        disparity: the matcher's settings.
    """

    matching: str = "optical_flow"
    detector: str = "brisk"
    max_features: int = 3000
    ratio: float = 1.0
    ransac_px: float = 1.0
    geometry: str = "auto"
    use_disparity: bool = True
    color_transfer: bool = True
    margin_px: int = 0
    source_margin_px: int = 1
    min_brightening: float = 0.1
    blend_sigma_px: float = 4.0
    max_sources: int = 3
    disparity: DisparityConfig = DisparityConfig()

    def __post_init__(self) -> None:
        checks = (
            (self.matching in MATCHING_MODES,
             f"matching must be one of {', '.join(MATCHING_MODES)}, got {self.matching!r}"),
            (self.geometry in GEOMETRIES, f"geometry must be one of {', '.join(GEOMETRIES)}, got {self.geometry!r}"),
            (self.matching == "optical_flow" or self.detector != "shi_tomasi",
             "descriptor matching needs a detector with descriptors: brisk, orb, sift or akaze"),
            (0 <= self.margin_px <= 32, f"margin must be in [0, 32] px, got {self.margin_px}"),
            (0 <= self.source_margin_px <= 32, f"source margin must be in [0, 32] px, got {self.source_margin_px}"),
            (0.0 <= self.min_brightening <= 5.0, f"min brightening must be in [0, 5], got {self.min_brightening}"),
            (0.0 <= self.blend_sigma_px <= 64.0, f"blend sigma must be in [0, 64] px, got {self.blend_sigma_px}"),
            (1 <= self.max_sources <= 16, f"max sources must be in [1, 16], got {self.max_sources}"),
        )
        for ok, msg in checks:
            if not ok:
                raise ConfigError(msg)
        self.feature_config()  # detector, features and ratio are checked there

    def feature_config(self) -> FeatureConfig:
        """The feature settings the pair's matching uses.

        Only the feature's own pixel must be clean (the paper's rule; margin 0): the pair's
        geometry needs many matches spread wide, and RANSAC rejects the few that a nearby
        caustic moves.
        """
        if self.matching == "optical_flow":
            return FeatureConfig(detector="shi_tomasi", tracking="optical_flow", max_features=self.max_features,
                                 margin_scale=0.0, min_distance_px=5.0, grid_cols=8, grid_rows=6,
                                 ransac_px=self.ransac_px)
        return FeatureConfig(detector=self.detector, max_features=self.max_features, tracking="descriptor",
                             ratio=self.ratio, ransac_px=self.ransac_px, margin_scale=0.0, normalise=False,
                             grid_cols=4, grid_rows=3)


@dataclasses.dataclass(frozen=True, eq=False)
class Keyframe:
    """One image to correct or to correct from.

    Attributes:
        image: ``(H, W, 3) uint8`` BGR or ``(H, W) uint8`` mono.
        mask: ``(H, W) uint8`` caustic mask, 255 = caustic.
        stamp_s: capture time.
        camera: its camera model, or None (uncalibrated).
        pose: ``(4, 4)`` ``world_T_camera`` (optical frame), e.g. from odometry, or None.
        name: what reports call it (topic and stamp, or a file name).
    """

    image: np.ndarray
    mask: np.ndarray
    stamp_s: float = 0.0
    camera: CameraModel | None = None
    pose: np.ndarray | None = None
    name: str = ""

    def __post_init__(self) -> None:
        image = np.asarray(self.image)
        if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
            msg = f"keyframe {self.name or ''} must be (H, W, 3) BGR or (H, W) mono uint8, got {image.shape} {image.dtype}"
            raise ImageEncodingError(" ".join(msg.split()))
        if np.asarray(self.mask).shape != image.shape[:2]:
            msg = f"keyframe {self.name} mask is {np.asarray(self.mask).shape[::-1]}, its image {image.shape[1::-1]} (W, H)"
            raise ImageEncodingError(" ".join(msg.split()))
        if self.camera is not None and (self.camera.width, self.camera.height) != (image.shape[1], image.shape[0]):
            msg = (f"keyframe {self.name} camera model is {self.camera.width}x{self.camera.height}, its image "
                   f"{image.shape[1]}x{image.shape[0]}")
            raise ImageEncodingError(" ".join(msg.split()))

    @property
    def size(self) -> tuple[int, int]:
        """``(W, H)``."""
        return (int(self.image.shape[1]), int(self.image.shape[0]))

    @property
    def caustic(self) -> np.ndarray:
        """``(H, W) bool`` caustic pixels."""
        return np.asarray(self.mask) > 0


@dataclasses.dataclass(frozen=True)
class SourceReport:
    """What one source keyframe gave the target.

    Attributes:
        name: the source's name.
        geometry: ``"rectified"`` / ``"homography"``, or ``""`` when rejected.
        method: ``"uncalibrated"``, ``"calibrated"`` or ``"homography"``.
        inliers: matches supporting the geometry.
        filled: target pixels this source replaced.
        rejected: why the source was not used (one line), or ``""``.
    """

    name: str
    geometry: str = ""
    method: str = ""
    inliers: int = 0
    filled: int = 0
    rejected: str = ""


@dataclasses.dataclass(frozen=True, eq=False)
class CorrectionResult:
    """A corrected keyframe.

    Attributes:
        corrected: the image with caustic pixels replaced, same shape and dtype as the input.
        correction_mask: ``(H, W) uint8``, 255 where a pixel was replaced.
        residual_mask: ``(H, W) uint8``, 255 where a caustic pixel needed replacing and no
            source could fill it.
        sources: one report per source tried, in order.
        geometry: the first usable source's geometry (for rectified outputs), or None.
        disparity: that source's disparities, or None (homography or no source).
        rectified_corrected: the corrected image on that pair's rectified canvas, or None.
    """

    corrected: np.ndarray
    correction_mask: np.ndarray
    residual_mask: np.ndarray
    sources: tuple[SourceReport, ...]
    geometry: PairGeometry | None = None
    disparity: DisparityResult | None = None
    rectified_corrected: np.ndarray | None = None

    @property
    def replaced(self) -> int:
        """Pixels replaced."""
        return int(np.count_nonzero(self.correction_mask))

    @property
    def unfilled(self) -> int:
        """Caustic pixels left unfilled."""
        return int(np.count_nonzero(self.residual_mask))


@dataclasses.dataclass(frozen=True, eq=False)
class _Placement:
    """Where each target pixel lies in one source: ``(H, W, 2) float32`` source pixel coordinates, NaN unknown."""

    coordinates: np.ndarray
    geometry: PairGeometry
    disparity: DisparityResult | None


def _as_bgr(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)


def _matches(target: Keyframe, source: Keyframe, prepared_target: PreparedImage, target_features: Features,
             config: CorrectionConfig) -> tuple[np.ndarray, np.ndarray]:
    features = config.feature_config()
    prepared_source = prepare_image(source.image, source.mask, features)
    if config.matching == "optical_flow":
        # Keyframes lie further apart than consecutive frames: start every track at the
        # pair's overall shift, or Lucas-Kanade settles on a caustic edge near its start.
        # Neither estimate of that shift is reliable alone on a moving caustic network:
        # the one under which most tracks come back is kept.
        shift = _best_shift(prepared_target, prepared_source, target_features.points,
                            shift_candidates(grey_image(target.image), grey_image(source.image), target.caustic,
                                             source.caustic, prepared_target.grey, prepared_source.grey),
                            features)
        points, ok = track_points_lk(prepared_target.grey, prepared_source.grey, target_features.points,
                                     window_px=features.klt_window_px, levels=features.klt_levels,
                                     fb_max_px=features.fb_max_px, initial=target_features.points + shift)
        ok &= prepared_source.support_is_clean(points, 0.0)
        return target_features.points[ok], points[ok]
    source_features = detect_prepared(prepared_source, features)
    if target_features.descriptors is None or source_features.descriptors is None:
        return np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32)
    pairs = match_descriptors(target_features.descriptors, source_features.descriptors, ratio=config.ratio)
    return target_features.points[pairs[:, 0]], source_features.points[pairs[:, 1]]


#: Features tried under each candidate shift before the full set is tracked under the best.
_SHIFT_PROBES = 300
#: Candidate shifts closer than this (pixels) are one.
_SAME_SHIFT_PX = 8.0


def shift_candidates(target_grey: np.ndarray, source_grey: np.ndarray, target_caustic: np.ndarray,
                     source_caustic: np.ndarray, target_normalised: np.ndarray, source_normalised: np.ndarray, *,
                     scale: int = 4) -> list[np.ndarray]:
    """``(2,) float32`` translations that may map the target onto the source, best guesses first.

    On images shrunk ``scale`` times: the template match of the target's central half in the
    source with caustic pixels set to the clean median (the caustics move, the seabed does
    not), phase correlation of the locally normalised images, and no shift.
    """
    height, width = target_grey.shape
    size = (max(16, width // scale), max(16, height // scale))
    factor = np.array([width / size[0], height / size[1]], np.float32)
    candidates = []

    def neutral(grey: np.ndarray, caustic: np.ndarray) -> np.ndarray:
        filled = grey.copy()
        if (~caustic).any():
            filled[caustic] = np.uint8(np.median(grey[~caustic]))
        return cv2.resize(filled, size, interpolation=cv2.INTER_AREA)

    small_target, small_source = neutral(target_grey, target_caustic), neutral(source_grey, source_caustic)
    top, left = size[1] // 4, size[0] // 4
    template = small_target[top:top + size[1] // 2, left:left + size[0] // 2]
    score = cv2.matchTemplate(small_source, template, cv2.TM_CCOEFF_NORMED)
    _, _, _, (x, y) = cv2.minMaxLoc(score)
    candidates.append(np.array([x - left, y - top], np.float32) * factor)
    window = cv2.createHanningWindow(size, cv2.CV_32F)
    (dx, dy), _ = cv2.phaseCorrelate(cv2.resize(target_normalised, size, interpolation=cv2.INTER_AREA).astype(np.float32),
                                     cv2.resize(source_normalised, size, interpolation=cv2.INTER_AREA).astype(np.float32),
                                     window)
    # A flat or periodic correlation surface can put the peak anywhere, even off the image.
    if np.isfinite(dx) and np.isfinite(dy) and abs(dx) < size[0] / 2 and abs(dy) < size[1] / 2:
        candidates.append(np.array([dx, dy], np.float32) * factor)
    candidates.append(np.zeros(2, np.float32))
    distinct: list[np.ndarray] = []
    for candidate in candidates:
        if all(np.linalg.norm(candidate - kept) > _SAME_SHIFT_PX for kept in distinct):
            distinct.append(candidate)
    return distinct


def _best_shift(prepared_target: PreparedImage, prepared_source: PreparedImage, points: np.ndarray,
                candidates: Sequence[np.ndarray], features: FeatureConfig) -> np.ndarray:
    if len(candidates) == 1 or len(points) == 0:
        return candidates[0]
    probes = points[:: max(1, len(points) // _SHIFT_PROBES)]
    returned = []
    for shift in candidates:
        _, ok = track_points_lk(prepared_target.grey, prepared_source.grey, probes, window_px=features.klt_window_px,
                                levels=features.klt_levels, fb_max_px=features.fb_max_px, initial=probes + shift)
        returned.append(int(ok.sum()))
    return candidates[int(np.argmax(returned))]


def _relative_pose(target: Keyframe, source: Keyframe) -> tuple[np.ndarray, np.ndarray] | None:
    if target.pose is None or source.pose is None:
        return None
    source_T_target = np.linalg.inv(np.asarray(source.pose, np.float64)) @ np.asarray(target.pose, np.float64)
    return source_T_target[:3, :3], source_T_target[:3, 3]


def place_pixels(target: Keyframe, source: Keyframe, points_target: np.ndarray, points_source: np.ndarray,
                 config: CorrectionConfig) -> _Placement:
    """The pair's geometry and, for every target pixel, where it lies in the source.

    Raises:
        GeometryError: the pair has no usable geometry (the reason, one line).
    """
    geometry = pair_geometry(points_target, points_source, target.size, source.size, geometry=config.geometry,
                             target_camera=target.camera, source_camera=source.camera,
                             relative_pose=_relative_pose(target, source), ransac_px=config.ransac_px)
    if geometry.kind == "homography":
        return _Placement(geometry.source_coordinates(), geometry, None)
    disparity = _pair_disparity(target, source, geometry, config)
    coordinates = source_pixels(geometry, disparity.left if config.use_disparity else None)
    return _Placement(coordinates, geometry, disparity)


def source_pixels(geometry: PairGeometry, disparity: np.ndarray | None) -> np.ndarray:
    """Where every target pixel lies in the source, by the rectified disparity (Eq. 1 and 2).

    A target pixel goes to its rectified coordinates ``(x, y)``, to the source's rectified
    pixel ``(x - d(x, y), y)`` (``d = x_target - x_source``: Eq. 1 read from the target's
    side, Eq. 2 from the source's) and back to the source's raw pixels, through the
    geometry's tables: the maps are composed, so the source is resampled once.

    Args:
        geometry: a rectified pair.
        disparity: ``(Hr, Wr) float32`` target disparities on the rectified canvas, NaN
            unknown; None places every pixel at the same rectified coordinates (no disparity).

    Returns:
        ``(H, W, 2) float32`` raw source pixel coordinates, NaN where the disparity is unknown
        or the point falls off the source's rectified canvas.
    """
    rect_coordinates = geometry.target_inverse  # (H, W, 2) rectified coordinates of each target pixel
    if rect_coordinates is None or geometry.source_map is None:
        msg = "placement by disparity needs a rectified pair"
        raise GeometryError(msg)
    if disparity is None:
        along_row = np.zeros(rect_coordinates.shape[:2], np.float32)
    else:
        along_row = cv2.remap(np.nan_to_num(disparity, nan=np.inf).astype(np.float32), rect_coordinates[..., 0],
                              rect_coordinates[..., 1], cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=np.inf)
    source_rect_x = (rect_coordinates[..., 0] - along_row).astype(np.float32)
    known = np.isfinite(source_rect_x)
    source_rect_x[~known] = -1e6
    coordinates = cv2.remap(geometry.source_map, source_rect_x, rect_coordinates[..., 1], cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=(-1e6, -1e6))
    coordinates[~known | (coordinates < -1e5).any(axis=-1)] = np.nan
    return coordinates


def _pair_disparity(target: Keyframe, source: Keyframe, geometry: PairGeometry,
                    config: CorrectionConfig) -> DisparityResult:
    ones_target = np.full(target.mask.shape, 255, np.uint8)
    ones_source = np.full(source.mask.shape, 255, np.uint8)
    inside_target = geometry.rectify(ones_target, source=False, nearest=True) > 0
    inside_source = geometry.rectify(ones_source, source=True, nearest=True) > 0
    caustic_target = geometry.rectify(_widened(target.mask, config.margin_px), source=False, nearest=True) > 0
    caustic_source = geometry.rectify(source.mask, source=True, nearest=True) > 0
    return rectified_disparity(geometry.rectify(grey_image(target.image), source=False),
                               geometry.rectify(grey_image(source.image), source=True),
                               disparity_range=geometry.disparity_range,
                               left_invalid=caustic_target | ~inside_target,
                               right_invalid=caustic_source | ~inside_source, config=config.disparity,
                               fill_right=False)


def _widened(mask: np.ndarray, margin_px: int) -> np.ndarray:
    binary = (np.asarray(mask) > 0).astype(np.uint8) * 255
    if margin_px == 0:
        return binary
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin_px + 1, 2 * margin_px + 1))
    return cv2.dilate(binary, kernel)


def _sample(image: np.ndarray, coordinates: np.ndarray, nearest: bool = False) -> np.ndarray:
    table = np.nan_to_num(coordinates, nan=-1e6)
    return cv2.remap(image, table[..., 0], table[..., 1], cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _recoloured(target: Keyframe, source: Keyframe, config: CorrectionConfig) -> np.ndarray:
    source_bgr = _as_bgr(source.image)
    if not config.color_transfer:
        return source_bgr
    clean_target = ~target.caustic
    clean_source = ~source.caustic
    if clean_target.sum() < 2 or clean_source.sum() < 2:
        return source_bgr
    return transfer_color_lab(_as_bgr(target.image), source_bgr, source_mask=clean_target, target_mask=clean_source)


def _seam_offset(target: np.ndarray, ring_fill: np.ndarray, replaced: np.ndarray, ring_known: np.ndarray,
                 sigma_px: float) -> np.ndarray:
    """``(H, W, C) float32`` smooth offset that makes the fill meet the recorded pixels around it.

    The offset is the target minus the source's pixels on a ring of clean pixels around
    the replaced ones, spread into them by normalised convolution.
    """
    size = max(3, 2 * int(np.ceil(sigma_px)) + 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    near = cv2.dilate(replaced.astype(np.uint8), kernel) > 0
    weight = (near & ring_known).astype(np.float32)
    difference = (target - ring_fill) * weight[..., None]
    numerator = cv2.GaussianBlur(difference, (0, 0), 2.0 * sigma_px)
    denominator = cv2.GaussianBlur(weight, (0, 0), 2.0 * sigma_px)
    offset = numerator / np.maximum(denominator, 1e-3)[..., None]
    # Far from any ring pixel the estimate is noise: fade it out with the ring's weight.
    fade = np.clip(denominator / 0.05, 0.0, 1.0)[..., None]
    return np.clip(offset * fade, -_MAX_SEAM_OFFSET, _MAX_SEAM_OFFSET)


def correct_keyframe(target: Keyframe, sources: Sequence[Keyframe],
                     config: CorrectionConfig = CorrectionConfig()) -> CorrectionResult:
    """Replace the caustic pixels of ``target`` with pixels of ``sources``, best first.

    Args:
        target: the keyframe to correct.
        sources: keyframes of the same seabed at other moments, in the order to try them.
        config: the method's settings.

    Returns:
        The corrected keyframe; pixels outside the correction mask are bit-identical to
        ``target.image``.

    Raises:
        ImageEncodingError: a source of another channel count than the target.
    """
    target_bgr = _as_bgr(target.image).astype(np.float32)
    luminance_target = cv2.cvtColor(target_bgr, cv2.COLOR_BGR2GRAY)
    candidates = _widened(target.mask, config.margin_px) > 0
    needed = candidates.copy()
    fill = np.zeros_like(target_bgr)
    ring_fill = np.zeros_like(target_bgr)
    ring_known = np.zeros(target.mask.shape, bool)
    calm = np.zeros(target.mask.shape, bool)  # a source showed these pixels need no replacing
    reports: list[SourceReport] = []
    first: _Placement | None = None
    prepared_target = prepare_image(target.image, target.mask, config.feature_config())
    target_features = detect_prepared(prepared_target, config.feature_config())
    caustic_count = max(1, int(candidates.sum()))
    for source in list(sources)[: config.max_sources]:
        if (np.asarray(source.image).ndim == 3) != (np.asarray(target.image).ndim == 3):
            msg = f"keyframes {target.name} and {source.name} differ in channels"
            raise ImageEncodingError(msg)
        if needed.sum() <= _DONE_SHARE * caustic_count:
            break
        points_target, points_source = _matches(target, source, prepared_target, target_features, config)
        try:
            placement = place_pixels(target, source, points_target, points_source, config)
        except GeometryError as error:
            reports.append(SourceReport(name=source.name, rejected=str(error)))
            continue
        first = first or placement
        recoloured = _recoloured(target, source, config).astype(np.float32)
        sampled = _sample(recoloured, placement.coordinates)
        source_clean = (_widened(source.mask, config.source_margin_px) == 0).astype(np.uint8)
        known = (_sample(source_clean, placement.coordinates, nearest=True) > 0) & np.isfinite(
            placement.coordinates).all(axis=-1)
        # Evidence: caustic light is added light; a pixel no brighter than its clean source is seabed.
        luminance_fill = cv2.cvtColor(sampled, cv2.COLOR_BGR2GRAY)
        brighter = luminance_target > (1.0 + config.min_brightening) * luminance_fill
        take = needed & known & brighter
        calm |= needed & known & ~brighter
        fill[take] = sampled[take]
        # Clean pixels around the mask, as this source sees them: what the seam blend compares.
        ring = known & ~candidates & ~ring_known
        ring_fill[ring] = sampled[ring]
        ring_known |= ring
        needed &= ~take & ~calm
        reports.append(SourceReport(name=source.name, geometry=placement.geometry.kind,
                                    method=placement.geometry.method, inliers=placement.geometry.inliers,
                                    filled=int(take.sum())))
    replaced = candidates & ~needed & ~calm
    output = target.image.copy()
    if replaced.any():
        values = fill
        if config.blend_sigma_px > 0:
            values = fill + _seam_offset(target_bgr, ring_fill, replaced, ring_known, config.blend_sigma_px)
        replacement = np.clip(np.rint(values[replaced]), 0, 255).astype(np.uint8)
        if output.ndim == 2:
            output[replaced] = cv2.cvtColor(replacement.reshape(-1, 1, 3), cv2.COLOR_BGR2GRAY).reshape(-1)
        else:
            output[replaced] = replacement
    residual = target.caustic & needed
    rectified = None
    if first is not None and first.geometry.kind == "rectified":
        rectified = first.geometry.rectify(output, source=False)
    return CorrectionResult(corrected=output, correction_mask=replaced.astype(np.uint8) * 255,
                            residual_mask=residual.astype(np.uint8) * 255, sources=tuple(reports),
                            geometry=None if first is None else first.geometry,
                            disparity=None if first is None else first.disparity, rectified_corrected=rectified)


def correct_pair(first: Keyframe, second: Keyframe,
                 config: CorrectionConfig = CorrectionConfig()) -> tuple[CorrectionResult, CorrectionResult]:
    """Correct two keyframes with each other, both directions (Eq. 1 and Eq. 2)."""
    return correct_keyframe(first, [second], config), correct_keyframe(second, [first], config)
