"""Disparity of a rectified keyframe pair, with the caustic gaps filled (paper Sec. 3.2.3).

The two keyframes are lit differently — that is why one can fill the other — so the
matching cost must not care about light that multiplies the seabed's colour. OpenCV's
semi-global matcher over all 8 paths (``MODE_HH``, the paper's 8 directions) compares
x-derivatives of the images, which scale with the light. OpenCV has no census cost, so
the images it matches are first rank-transformed (each pixel: how many of its 7x7
neighbours are darker; Zabih and Woodfill's scalar sibling of census), which no
monotonic change of light alters. Measured on rendered keyframes 0.5 s apart of the
tuning families (share of caustic pixels placed within 1 px of their true source pixel,
8 pairs): rank 0.875, the images divided by their local mean 0.860, raw 0.714.

Caustic pixels are matched anyway by the matcher but cannot be trusted (a bright line
in one image, seabed in the other), and occlusions fail the left/right consistency
check; both leave gaps. The paper fills them as Hirschmüller's SGM post-processing does:
from every gap pixel, the nearest valid disparity along each of 8 directions, and their
median (the median keeps disparity steps at object borders, a mean would smear them).
OpenCV has no such fill, so it is written here, vectorised by scanlines; a median filter
smooths what remains.

numpy/cv2 only.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from caustic_ros.core.photometric import locally_normalised
from caustic_ros.errors import ConfigError, ImageEncodingError

#: OpenCV's matcher reports disparities in 1/16 pixel.
_SGBM_SCALE = 16.0
MATCHING_COSTS = ("normalised", "rank", "raw")
#: Half side of the rank transform's window.
_RANK_RADIUS = 3


@dataclasses.dataclass(frozen=True)
class DisparityConfig:
    """Semi-global matching and its post-processing; names follow image_pipeline's disparity node.

    Attributes:
        correlation_window_size: matched block side (odd; ``blockSize``).
        uniqueness_ratio: per cent by which the best cost must beat the second.
        speckle_size: largest blob of disparities, in pixels, removed as a speckle.
        speckle_range: disparity step within which a blob counts as one speckle.
        disp12_max_diff: largest left/right disagreement, pixels, before a disparity is invalid.
        p1, p2: OpenCV's smoothness penalties for a disparity change of 1 and of more
            (image_pipeline's ``P1``, ``P2``).
        disparity_margin: pixels searched beyond the range the inlier matches span.
        cost: what the matcher compares: ``"normalised"`` (both images divided by their
            local mean, then OpenCV's Birchfield–Tomasi cost on x-derivatives), ``"rank"``
            (the rank transform of Zabih and Woodfill, census's scalar sibling: each pixel
            replaced by how many of its 7x7 neighbours are darker, which no monotonic change
            of light alters) or ``"raw"`` (the images as they are).
        normalise_sigma_px: scale of the local mean of ``"normalised"``.
        median_size: median filter after the fill (3 or 5; 0 = off).
    """

    correlation_window_size: int = 5
    uniqueness_ratio: int = 5
    speckle_size: int = 100
    speckle_range: int = 2
    disp12_max_diff: int = 1
    p1: int = 200
    p2: int = 800
    disparity_margin: int = 8
    cost: str = "rank"
    normalise_sigma_px: float = 3.0
    median_size: int = 5

    def __post_init__(self) -> None:
        checks = (
            (self.correlation_window_size % 2 == 1 and 1 <= self.correlation_window_size <= 21,
             f"correlation window size must be odd in [1, 21], got {self.correlation_window_size}"),
            (0 <= self.uniqueness_ratio <= 100, f"uniqueness ratio must be in [0, 100], got {self.uniqueness_ratio}"),
            (self.speckle_size >= 0 and self.speckle_range >= 0, "speckle size and range must be >= 0"),
            (0 < self.p1 < self.p2, f"P1 must be > 0 and below P2, got {self.p1} and {self.p2}"),
            (self.disparity_margin >= 0, f"disparity margin must be >= 0, got {self.disparity_margin}"),
            (self.cost in MATCHING_COSTS, f"matching cost must be one of {', '.join(MATCHING_COSTS)}, got {self.cost!r}"),
            (self.normalise_sigma_px > 0, f"normalise sigma must be > 0 px, got {self.normalise_sigma_px}"),
            (self.median_size in (0, 3, 5), f"median size must be 0, 3 or 5, got {self.median_size}"),
        )
        for ok, msg in checks:
            if not ok:
                raise ConfigError(msg)


@dataclasses.dataclass(frozen=True, eq=False)
class DisparityResult:
    """Disparities of a rectified pair, ``x_left - x_right``, NaN where unknown.

    Attributes:
        left: ``(H, W) float32`` for the left (target) image, gaps filled.
        right: ``(H, W) float32`` for the right (source) image, gaps filled.
        left_matched: ``(H, W) bool``, where the left disparity came from matching (not the fill).
        min_disparity, num_disparities: the searched range.
    """

    left: np.ndarray
    right: np.ndarray
    left_matched: np.ndarray
    min_disparity: int
    num_disparities: int


def _matcher(config: DisparityConfig, min_disparity: int, num_disparities: int) -> cv2.StereoSGBM:
    return cv2.StereoSGBM_create(
        minDisparity=min_disparity, numDisparities=num_disparities, blockSize=config.correlation_window_size,
        P1=config.p1, P2=config.p2, disp12MaxDiff=-1, uniquenessRatio=config.uniqueness_ratio,
        speckleWindowSize=config.speckle_size, speckleRange=config.speckle_range, mode=cv2.StereoSGBM_MODE_HH)


def _search_range(disparity_range: tuple[float, float], margin: int) -> tuple[int, int]:
    low = int(np.floor(disparity_range[0])) - margin
    high = int(np.ceil(disparity_range[1])) + margin
    count = max(16, int(np.ceil((high - low + 1) / 16.0)) * 16)
    return low, count


def _raw(matcher: cv2.StereoSGBM, left: np.ndarray, right: np.ndarray, min_disparity: int) -> np.ndarray:
    fixed = matcher.compute(left, right).astype(np.float32) / _SGBM_SCALE
    fixed[fixed < min_disparity] = np.nan  # the matcher's "invalid" is min_disparity - 1
    return fixed


def _consistent(left: np.ndarray, right: np.ndarray, max_diff: float) -> np.ndarray:
    """``(H, W) bool``: left disparities whose right partner points back to within ``max_diff``."""
    height, width = left.shape
    columns = np.arange(width, dtype=np.float32)[None, :] - np.nan_to_num(left, nan=1e9)
    partner = np.rint(columns).astype(np.int64)
    inside = (partner >= 0) & (partner < width) & np.isfinite(left)
    rows = np.repeat(np.arange(height)[:, None], width, axis=1)
    back = np.full(left.shape, np.nan, np.float32)
    back[inside] = right[rows[inside], partner[inside]]
    with np.errstate(invalid="ignore"):
        return inside & (np.abs(back - left) <= max_diff)


def _propagate_down(values: np.ndarray) -> np.ndarray:
    """Each NaN replaced by the last finite value above it in its column (NaN if none)."""
    height = values.shape[0]
    valid = np.isfinite(values)
    index = np.where(valid, np.arange(height)[:, None], -1)
    np.maximum.accumulate(index, axis=0, out=index)
    filled = np.take_along_axis(values, np.maximum(index, 0), axis=0)
    filled[index < 0] = np.nan
    return filled


def _skew(values: np.ndarray, anti: bool) -> np.ndarray:
    # Shift row r by r (or -r) columns so that a diagonal becomes a column.
    height, width = values.shape
    skewed = np.full((height, width + height - 1), np.nan, np.float32)
    rows = np.arange(height)[:, None]
    columns = np.arange(width)[None, :] + (rows if anti else (height - 1 - rows))
    skewed[np.broadcast_to(rows, values.shape), columns] = values
    return skewed


def _unskew(skewed: np.ndarray, shape: tuple[int, int], anti: bool) -> np.ndarray:
    height, width = shape
    rows = np.arange(height)[:, None]
    columns = np.arange(width)[None, :] + (rows if anti else (height - 1 - rows))
    return skewed[np.broadcast_to(rows, shape), columns]


def fill_gaps_8_directions(disparity: np.ndarray) -> np.ndarray:
    """Fill NaN disparities with the median of the nearest valid one along 8 directions.

    Args:
        disparity: ``(H, W) float32``, NaN where invalid.

    Returns:
        ``(H, W) float32``: valid pixels unchanged; a gap pixel gets the median of the
        valid disparities first met walking from it left, right, up, down and along both
        diagonals both ways; NaN only where no direction meets one.
    """
    values = np.asarray(disparity, np.float32)
    if values.ndim != 2:
        msg = f"a disparity map must be (H, W), got {values.shape}"
        raise ImageEncodingError(msg)
    gaps = ~np.isfinite(values)
    if not gaps.any():
        return values.copy()
    candidates = []
    for plane in (values, values.T):  # columns, then rows
        candidates.append(_propagate_down(plane))
        candidates.append(_propagate_down(plane[::-1])[::-1])
    candidates = [candidates[0], candidates[1], candidates[2].T, candidates[3].T]
    for anti in (False, True):
        skewed = _skew(values, anti)
        candidates.append(_unskew(_propagate_down(skewed), values.shape, anti))
        candidates.append(_unskew(_propagate_down(skewed[::-1])[::-1], values.shape, anti))
    stack = np.sort(np.stack([candidate[gaps] for candidate in candidates]), axis=0)  # (8, G), NaNs last
    count = np.isfinite(stack).sum(axis=0)
    columns = np.arange(stack.shape[1])
    low = stack[np.maximum(count - 1, 0) // 2, columns]  # the middle value, or the lower of two
    high = stack[np.minimum(count // 2, len(stack) - 1), columns]
    median = np.where(count % 2 == 1, low, 0.5 * (low + high))
    filled = values.copy()
    filled[gaps] = np.where(count > 0, median, np.nan)
    return filled


def rank_transform(grey: np.ndarray, radius: int = _RANK_RADIUS) -> np.ndarray:
    """``(H, W) uint8``: how many pixels of the ``(2r+1)^2`` window are darker than its centre, scaled to 0..255."""
    padded = cv2.copyMakeBorder(grey, radius, radius, radius, radius, cv2.BORDER_REFLECT)
    height, width = grey.shape
    count = np.zeros(grey.shape, np.uint8)
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            if dy == radius and dx == radius:
                continue
            count += padded[dy:dy + height, dx:dx + width] < grey
    neighbours = (2 * radius + 1) ** 2 - 1
    return cv2.convertScaleAbs(count, alpha=255.0 / neighbours)


def _matching_image(grey: np.ndarray, config: DisparityConfig) -> np.ndarray:
    if config.cost == "raw":
        return grey
    if config.cost == "rank":
        return rank_transform(grey)
    return locally_normalised(grey, None, config.normalise_sigma_px)


def rectified_disparity(left: np.ndarray, right: np.ndarray, *, disparity_range: tuple[float, float],
                        left_invalid: np.ndarray | None = None, right_invalid: np.ndarray | None = None,
                        config: DisparityConfig = DisparityConfig(), fill_right: bool = True) -> DisparityResult:
    """Both disparity maps of a rectified pair, checked left/right and filled.

    Args:
        left, right: ``(H, W) uint8`` rectified grey images of one size.
        disparity_range: ``(min, max)`` of ``x_left - x_right`` the scene spans (from the
            inlier matches); :attr:`DisparityConfig.disparity_margin` is added around it.
        left_invalid, right_invalid: ``(H, W) bool`` pixels whose match is not to be
            trusted (caustics, outside the original image); their disparities are filled.
        config: matcher and post-processing.
        fill_right: fill and smooth the right map too (off when only the left is used:
            the right then only serves the consistency check and is returned checked).

    Returns:
        Filled disparities for both images; NaN where nothing could be filled.

    Raises:
        ImageEncodingError: images of different sizes, not 2-D uint8, or masks that do not fit.
    """
    for name, image in (("left", left), ("right", right)):
        if image.ndim != 2 or image.dtype != np.uint8:
            msg = f"the rectified {name} image must be (H, W) uint8, got {image.shape} {image.dtype}"
            raise ImageEncodingError(msg)
    if left.shape != right.shape:
        msg = f"rectified images differ in size: {left.shape} and {right.shape}"
        raise ImageEncodingError(msg)
    for name, mask in (("left", left_invalid), ("right", right_invalid)):
        if mask is not None and mask.shape != left.shape:
            msg = f"the {name} invalid mask is {mask.shape}, its image {left.shape}"
            raise ImageEncodingError(msg)
    min_disparity, num_disparities = _search_range(disparity_range, config.disparity_margin)
    matcher = _matcher(config, min_disparity, num_disparities)
    left_matching = _matching_image(left, config)
    right_matching = _matching_image(right, config)
    left_raw = _raw(matcher, left_matching, right_matching, min_disparity)
    # The right image's disparities: the same matcher on the mirrored pair, mirrored back.
    right_raw = _raw(matcher, right_matching[:, ::-1].copy(), left_matching[:, ::-1].copy(), min_disparity)[:, ::-1]
    left_ok = _consistent(left_raw, right_raw, config.disp12_max_diff)
    right_ok = _consistent(right_raw[:, ::-1], left_raw[:, ::-1], config.disp12_max_diff)[:, ::-1]
    if left_invalid is not None:
        left_ok &= ~left_invalid
    if right_invalid is not None:
        right_ok &= ~right_invalid
    left_checked = np.where(left_ok, left_raw, np.nan).astype(np.float32)
    right_checked = np.where(right_ok, right_raw, np.nan).astype(np.float32)
    left_filled = _median(fill_gaps_8_directions(left_checked), config.median_size)
    right_filled = _median(fill_gaps_8_directions(right_checked), config.median_size) if fill_right else right_checked
    return DisparityResult(left=left_filled, right=right_filled, left_matched=left_ok, min_disparity=min_disparity,
                           num_disparities=num_disparities)


def _median(disparity: np.ndarray, size: int) -> np.ndarray:
    if size == 0:
        return disparity
    unknown = ~np.isfinite(disparity)
    smoothed = cv2.medianBlur(np.nan_to_num(disparity, nan=0.0).astype(np.float32), size)
    smoothed[unknown] = np.nan
    return smoothed
