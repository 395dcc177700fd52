"""Two keyframes brought to a common geometry: rectified rows, or one homography.

The corrector takes the seabed colour of a caustic pixel from another keyframe, so it
must know where that seabed point lies in the other image (paper Sec. 3.2.3). Two
geometries serve:

- **rectified** — both images (and both masks, with the same transforms) are re-projected
  so that epipolar lines become the same image rows; a disparity along the row then
  places every pixel. Uncalibrated, from the fundamental matrix, by Hartley's method
  (``cv2.stereoRectifyUncalibrated``; the paper cites Loop–Zhang's decomposition, which
  solves the same problem with a different distortion criterion). Calibrated, from the
  cameras' ``K, D`` and the relative pose (essential matrix or odometry), by rotating
  both cameras about their centres until their x axes run along the baseline
  (Fusiello et al. 2000), undistorting in the same pass.
- **homography** — when one homography explains the matches to within a pixel, the
  views share no parallax that matters (a hovering camera, or a flat seabed) and the
  homography *is* the scene's geometry; the fundamental matrix is then degenerate and
  rectifying it would be guesswork.

Both are held as remap tables, so images, masks and the back-projection of corrected
pixels all go through ``cv2.remap`` the same way. A pair that cannot be rectified well
(the epipole near the image — forward motion —, too few matches, rows that do not line up,
a rectified image stretched out of shape) is refused with a one-line
:class:`~caustic_ros.errors.GeometryError` that says why, so the caller can pick another
keyframe.

numpy/cv2 only.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.errors import GeometryError

GEOMETRIES = ("auto", "rectified", "homography")

#: Fewest RANSAC inliers a pair needs before its geometry is trusted.
MIN_INLIERS = 20
#: Share of the matches that must fit one epipolar geometry: measured on rendered keyframes,
#: pairs whose tracks are right keep 0.9 or more, pairs whose tracks went astray (too little
#: overlap, a wrong initial shift) 0.15-0.25, a share that RANSAC finds in any cloud of matches.
MIN_INLIER_SHARE = 0.5
#: A homography "explains" the pair when this share of the epipolar inliers lie within
#: :data:`HOMOGRAPHY_PX` of it: the residual parallax is then below a pixel.
HOMOGRAPHY_SHARE = 0.9
HOMOGRAPHY_PX = 1.0
#: Rectified inliers must share a row to within this (median, pixels).
MAX_ROW_ERROR_PX = 1.0
#: An epipole closer to the image centre than this many image diagonals makes the
#: rectifying warp blow up near it (forward motion).
MIN_EPIPOLE_DIAGONALS = 1.5
#: Largest ratio between the most and least stretched corner of a rectified image.
MAX_STRETCH = 3.0
#: Widest disparity range the matcher is asked to search (pixels).
MAX_DISPARITY_RANGE = 256


@dataclasses.dataclass(frozen=True, eq=False)
class PairGeometry:
    """Where the pixels of a target keyframe lie in a source keyframe.

    Attributes:
        kind: ``"rectified"`` or ``"homography"``.
        method: how it was found (``"uncalibrated"``, ``"calibrated"``, ``"homography"``).
        target_size, source_size: ``(W, H)`` of the original images.
        rectified_size: ``(W, H)`` of the rectified canvas (rectified only).
        target_map, source_map: ``(Hr, Wr, 2) float32``: for each rectified pixel, its
            coordinates in the original target / source image (rectified only).
        target_inverse, source_inverse: ``(H, W, 2) float32``: for each original pixel, its
            rectified coordinates (rectified only).
        source_to_target: ``(3, 3)`` homography from source to target pixels
            (homography only).
        disparity_range: ``(min, max)`` of ``x_target - x_source`` over the inliers, in
            rectified pixels (rectified only).
        inliers: the number of matches that support the geometry.
        row_error_px: median row difference of the rectified inliers.
        target_camera, source_camera: with both, the homography maps undistorted pixels
            (``K`` times normalised coordinates) rather than raw ones.
        rectified_focal_px: focal length of the rectified canvas (calibrated only, else 0).
        baseline_m: distance between the two views' centres when the relative pose was
            given in metres (odometry), else 0.
    """

    kind: str
    method: str
    target_size: tuple[int, int]
    source_size: tuple[int, int]
    inliers: int
    rectified_size: tuple[int, int] = (0, 0)
    target_map: np.ndarray | None = None
    source_map: np.ndarray | None = None
    target_inverse: np.ndarray | None = None
    source_inverse: np.ndarray | None = None
    source_to_target: np.ndarray | None = None
    disparity_range: tuple[float, float] = (0.0, 0.0)
    row_error_px: float = 0.0
    target_camera: CameraModel | None = None
    source_camera: CameraModel | None = None
    rectified_focal_px: float = 0.0
    baseline_m: float = 0.0

    def swapped(self) -> PairGeometry:
        """The same geometry with source and target exchanged (disparities change sign)."""
        low, high = self.disparity_range
        homography = None if self.source_to_target is None else np.linalg.inv(self.source_to_target)
        return dataclasses.replace(
            self, target_size=self.source_size, source_size=self.target_size,
            target_map=self.source_map, source_map=self.target_map,
            target_inverse=self.source_inverse, source_inverse=self.target_inverse,
            source_to_target=homography, disparity_range=(-high, -low),
            target_camera=self.source_camera, source_camera=self.target_camera)

    def rectify(self, image: np.ndarray, *, source: bool, nearest: bool = False) -> np.ndarray:
        """An original image (or mask: ``nearest=True``) of the target or source on the rectified canvas.

        Pixels that fall outside the original image are 0.
        """
        table = self.source_map if source else self.target_map
        if table is None:
            msg = "a homography pair has no rectified canvas"
            raise GeometryError(msg)
        return _remap(image, table, nearest)

    def back_project(self, rectified: np.ndarray, *, source: bool = False, nearest: bool = False) -> np.ndarray:
        """A rectified image of the target (or source) back in its original camera geometry."""
        table = self.source_inverse if source else self.target_inverse
        if table is None:
            msg = "a homography pair has no rectified canvas"
            raise GeometryError(msg)
        return _remap(rectified, table, nearest)

    def source_coordinates(self) -> np.ndarray:
        """``(H, W, 2) float32``: for every target pixel, its raw source pixel (homography only)."""
        if self.source_to_target is None:
            msg = "a rectified pair places pixels by its disparity, not one homography"
            raise GeometryError(msg)
        width, height = self.target_size
        grid = _grid(width, height).reshape(-1, 2)
        if self.target_camera is not None and self.source_camera is not None:
            grid = undistorted_pixels(self.target_camera, grid)
        source = cv2.perspectiveTransform(grid.reshape(-1, 1, 2).astype(np.float64),
                                          np.linalg.inv(self.source_to_target)).reshape(-1, 2)
        if self.target_camera is not None and self.source_camera is not None:
            source = distorted_pixels(self.source_camera, source)
        return source.reshape(height, width, 2).astype(np.float32)


def undistorted_pixels(camera: CameraModel, points: np.ndarray) -> np.ndarray:
    """``(N, 2) float64``: raw pixels of ``camera`` moved to where a distortion-free camera with its ``K`` sees them."""
    rays = camera.undistort_points(np.asarray(points, np.float64).reshape(-1, 2))
    return rays @ camera.K[:2, :2].T + camera.K[:2, 2]


def distorted_pixels(camera: CameraModel, points: np.ndarray) -> np.ndarray:
    """The inverse of :func:`undistorted_pixels`: ``(N, 2) float64`` raw pixels."""
    points = np.asarray(points, np.float64).reshape(-1, 2)
    rays = np.linalg.solve(camera.K, np.hstack([points, np.ones((len(points), 1))]).T).T
    projected, _ = cv2.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K,
                                     camera.D if camera.D.size else None)
    return projected.reshape(-1, 2)


def _remap(image: np.ndarray, table: np.ndarray, nearest: bool) -> np.ndarray:
    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.remap(image, table[..., 0], table[..., 1], flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _grid(width: int, height: int) -> np.ndarray:
    columns, rows = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    return np.stack([columns, rows], axis=-1)  # (H, W, 2)


def _apply_homography(homography: np.ndarray, points: np.ndarray) -> np.ndarray:
    shape = points.shape
    flat = cv2.perspectiveTransform(points.reshape(-1, 1, 2).astype(np.float64), homography)
    return flat.reshape(shape).astype(np.float32)


def fundamental_inliers(points_target: np.ndarray, points_source: np.ndarray, *,
                        threshold_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The fundamental matrix of a pair by RANSAC on the epipolar distance (Sec. 3.2.2).

    Args:
        points_target, points_source: ``(N, 2)`` matched pixel coordinates.
        threshold_px: largest distance of an inlier from its epipolar line.

    Returns:
        ``F (3, 3)`` with ``x_source^T F x_target = 0`` and the ``(N,) bool`` inlier flags.

    Raises:
        GeometryError: fewer than :data:`MIN_INLIERS` matches or inliers.
    """
    points_target = np.asarray(points_target, np.float64).reshape(-1, 2)
    points_source = np.asarray(points_source, np.float64).reshape(-1, 2)
    if len(points_target) < MIN_INLIERS:
        msg = f"only {len(points_target)} matches between the keyframes (need {MIN_INLIERS})"
        raise GeometryError(msg)
    fundamental, flags = cv2.findFundamentalMat(points_target, points_source, cv2.FM_RANSAC, threshold_px, 0.999,
                                                 5000)
    if fundamental is None or flags is None or fundamental.shape != (3, 3):
        msg = "no fundamental matrix fits the matches"
        raise GeometryError(msg)
    inliers = flags.reshape(-1).astype(bool)
    if int(inliers.sum()) < MIN_INLIERS:
        msg = f"only {int(inliers.sum())} epipolar inliers between the keyframes (need {MIN_INLIERS})"
        raise GeometryError(msg)
    if inliers.mean() < MIN_INLIER_SHARE:
        msg = (f"the keyframes' matches disagree: only {inliers.mean():.0%} of them fit one epipolar geometry "
               f"(need {MIN_INLIER_SHARE:.0%}; too little overlap?)")
        raise GeometryError(msg)
    return fundamental, inliers


def homography_geometry(points_target: np.ndarray, points_source: np.ndarray, target_size: tuple[int, int],
                        source_size: tuple[int, int]) -> PairGeometry | None:
    """The pair as one homography, when one explains :data:`HOMOGRAPHY_SHARE` of the matches; else None."""
    homography, flags = cv2.findHomography(np.asarray(points_source, np.float64), np.asarray(points_target, np.float64),
                                           cv2.RANSAC, HOMOGRAPHY_PX, maxIters=5000, confidence=0.999)
    if homography is None or flags is None:
        return None
    inliers = flags.reshape(-1).astype(bool)
    if inliers.sum() < MIN_INLIERS or inliers.mean() < HOMOGRAPHY_SHARE:
        return None
    return PairGeometry(kind="homography", method="homography", target_size=target_size, source_size=source_size,
                        inliers=int(inliers.sum()), source_to_target=homography)


def _epipole(fundamental: np.ndarray) -> np.ndarray:
    # The target image's epipole is F's right null vector: F e = 0.
    _, _, vt = np.linalg.svd(fundamental)
    return vt[-1]


def _check_epipole(epipole: np.ndarray, size: tuple[int, int]) -> None:
    width, height = size
    diagonal = float(np.hypot(width, height))
    if abs(epipole[2]) < 1e-12:
        return  # at infinity: sideways motion, the best case
    x, y = epipole[0] / epipole[2], epipole[1] / epipole[2]
    distance = float(np.hypot(x - width / 2.0, y - height / 2.0))
    if distance < MIN_EPIPOLE_DIAGONALS * diagonal:
        msg = (f"the pair cannot be rectified well: its epipole lies {distance / diagonal:.2f} image diagonals "
               f"from the image centre (forward motion; need {MIN_EPIPOLE_DIAGONALS})")
        raise GeometryError(msg)


def _stretch(homography: np.ndarray, size: tuple[int, int]) -> float:
    # Area scale of the warp at the four corners and the centre: |det J| of a homography.
    width, height = size
    corners = np.array([[0, 0], [width - 1, 0], [0, height - 1], [width - 1, height - 1],
                        [width / 2, height / 2]], np.float64)
    scales = []
    for x, y in corners:
        w = homography[2, 0] * x + homography[2, 1] * y + homography[2, 2]
        scales.append(abs(np.linalg.det(homography)) / abs(w) ** 3)
    return float(max(scales) / max(min(scales), 1e-12))


def _canvas(warped_corners: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, tuple[int, int]]:
    """A similarity that puts the warped target on a canvas of about its original area."""
    width, height = size
    low = warped_corners.min(axis=0)
    high = warped_corners.max(axis=0)
    span = np.maximum(high - low, 1.0)
    scale = float(np.sqrt(width * height / (span[0] * span[1])))
    canvas = (int(np.ceil(span[0] * scale)), int(np.ceil(span[1] * scale)))
    if max(canvas) > 2 * max(width, height):
        msg = f"the pair cannot be rectified well: the rectified image would be {canvas[0]}x{canvas[1]}"
        raise GeometryError(msg)
    similarity = np.array([[scale, 0, -low[0] * scale], [0, scale, -low[1] * scale], [0, 0, 1]], np.float64)
    return similarity, canvas


def _finish_rectified(method: str, target_map: np.ndarray, source_map: np.ndarray, target_inverse: np.ndarray,
                      source_inverse: np.ndarray, rect_target: np.ndarray, rect_source: np.ndarray,
                      target_size: tuple[int, int], source_size: tuple[int, int],
                      rectified_size: tuple[int, int], rectified_focal_px: float = 0.0,
                      baseline_m: float = 0.0) -> PairGeometry:
    row_error = float(np.median(np.abs(rect_target[:, 1] - rect_source[:, 1])))
    if row_error > MAX_ROW_ERROR_PX:
        msg = (f"the pair cannot be rectified well: its matches are {row_error:.2f} px apart in rows after "
               f"rectification (need <= {MAX_ROW_ERROR_PX})")
        raise GeometryError(msg)
    disparities = rect_target[:, 0] - rect_source[:, 0]
    low, high = np.percentile(disparities, [1.0, 99.0])
    if high - low > MAX_DISPARITY_RANGE:
        msg = (f"the pair cannot be rectified well: its disparities span {high - low:.0f} px "
               f"(at most {MAX_DISPARITY_RANGE} are searched)")
        raise GeometryError(msg)
    return PairGeometry(kind="rectified", method=method, target_size=target_size, source_size=source_size,
                        inliers=len(rect_target), rectified_size=rectified_size, target_map=target_map,
                        source_map=source_map, target_inverse=target_inverse, source_inverse=source_inverse,
                        disparity_range=(float(low), float(high)), row_error_px=row_error,
                        rectified_focal_px=rectified_focal_px, baseline_m=baseline_m)


def rectify_uncalibrated(fundamental: np.ndarray, points_target: np.ndarray, points_source: np.ndarray,
                         target_size: tuple[int, int], source_size: tuple[int, int]) -> PairGeometry:
    """Rectify a pair from its fundamental matrix and inliers (Hartley's method, as OpenCV has it).

    Args:
        fundamental: ``(3, 3)`` with ``x_source^T F x_target = 0``.
        points_target, points_source: ``(N, 2)`` epipolar inliers.
        target_size, source_size: ``(W, H)`` of the images.

    Raises:
        GeometryError: the epipole is near the image, or the warp fails, stretches the
            image out of shape or leaves the rows apart.
    """
    if target_size != source_size:
        msg = f"uncalibrated rectification needs images of one size, got {target_size} and {source_size}"
        raise GeometryError(msg)
    _check_epipole(_epipole(fundamental), target_size)
    _check_epipole(_epipole(fundamental.T), source_size)
    ok, h_target, h_source = cv2.stereoRectifyUncalibrated(np.asarray(points_target, np.float64).reshape(-1, 1, 2),
                                                            np.asarray(points_source, np.float64).reshape(-1, 1, 2),
                                                            fundamental, target_size, threshold=0)
    if not ok:
        msg = "the pair cannot be rectified: OpenCV found no rectifying homographies"
        raise GeometryError(msg)
    for name, homography in (("target", h_target), ("source", h_source)):
        stretch = _stretch(homography, target_size)
        if not stretch <= MAX_STRETCH:
            msg = (f"the pair cannot be rectified well: the {name} image would be stretched {stretch:.1f}x more "
                   f"in one corner than another (at most {MAX_STRETCH})")
            raise GeometryError(msg)
    width, height = target_size
    corners = np.array([[0, 0], [width - 1, 0], [0, height - 1], [width - 1, height - 1]], np.float32)
    similarity, canvas = _canvas(_apply_homography(h_target, corners), target_size)
    h_target = similarity @ h_target
    h_source = similarity @ h_source
    rect_target = _apply_homography(h_target, np.asarray(points_target, np.float32))
    rect_source = _apply_homography(h_source, np.asarray(points_source, np.float32))
    # Shift the source along the rows so that its typical disparity is 0: the matcher then
    # searches a range centred on the scene, whatever offset the warps introduced.
    shift = float(np.median(rect_target[:, 0] - rect_source[:, 0]))
    h_source = np.array([[1, 0, shift], [0, 1, 0], [0, 0, 1]], np.float64) @ h_source
    rect_source[:, 0] += shift
    grid = _grid(*canvas)
    return _finish_rectified(
        "uncalibrated",
        target_map=_apply_homography(np.linalg.inv(h_target), grid),
        source_map=_apply_homography(np.linalg.inv(h_source), grid),
        target_inverse=_apply_homography(h_target, _grid(*target_size)),
        source_inverse=_apply_homography(h_source, _grid(*source_size)),
        rect_target=rect_target, rect_source=rect_source, target_size=target_size, source_size=source_size,
        rectified_size=canvas)


def _skew(vector: np.ndarray) -> np.ndarray:
    x, y, z = vector
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def pose_inliers(points_target: np.ndarray, points_source: np.ndarray, target: CameraModel, source: CameraModel,
                 rotation: np.ndarray, translation: np.ndarray, threshold_px: float) -> np.ndarray:
    """``(N,) bool``: matches within ``threshold_px`` (in the source image) of the epipolar line a relative pose draws.

    Args:
        points_target, points_source: ``(N, 2)`` raw pixel matches.
        target, source: camera models.
        rotation, translation: ``x_source = R x_target + t`` (only ``t``'s direction counts).
        threshold_px: largest distance to the epipolar line, source pixels.
    """
    essential = _skew(np.asarray(translation, np.float64).reshape(3)) @ np.asarray(rotation, np.float64)
    rays_target = np.hstack([target.undistort_points(points_target), np.ones((len(points_target), 1))])
    rays_source = np.hstack([source.undistort_points(points_source), np.ones((len(points_source), 1))])
    lines = rays_target @ essential.T  # (N, 3) epipolar lines in the source's normalised plane
    distance = np.abs(np.sum(lines * rays_source, axis=1)) / np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-12)
    return distance * float(source.K[0, 0]) <= threshold_px


def relative_pose_candidates(points_target: np.ndarray, points_source: np.ndarray, target: CameraModel,
                             source: CameraModel, fundamental: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Relative poses ``(R, t)`` (``x_source = R x_target + t``, unit ``t``) the matches allow.

    A seabed is close to a plane, and for a plane the essential matrix has two
    decompositions that both put the points in front of the cameras: one estimate is not
    enough. The candidates are the five-point RANSAC solution, the one from the
    fundamental matrix (``E = K_s^T F K_t`` on undistorted pixels), and the homography's
    decompositions; the caller keeps the one that rectifies.
    """
    normalised_target = target.undistort_points(points_target).astype(np.float64)
    normalised_source = source.undistort_points(points_source).astype(np.float64)
    candidates: list[tuple[np.ndarray, np.ndarray]] = []
    threshold = 1.0 / float(target.K[0, 0])  # about one pixel, in normalised units
    essentials = []
    found, _ = cv2.findEssentialMat(normalised_target, normalised_source, np.eye(3), cv2.RANSAC, 0.999, threshold)
    if found is not None:
        essentials.extend(found[i:i + 3] for i in range(0, found.shape[0] - found.shape[0] % 3, 3))
    essentials.append(target.K.T @ fundamental @ target.K if target is source else source.K.T @ fundamental @ target.K)
    for essential in essentials:
        if essential.shape != (3, 3) or not np.all(np.isfinite(essential)):
            continue
        _, rotation, translation, _ = cv2.recoverPose(essential, normalised_target, normalised_source, np.eye(3))
        candidates.append((rotation, translation.reshape(3)))
    homography, _ = cv2.findHomography(normalised_target, normalised_source, cv2.RANSAC, threshold)
    if homography is not None:
        count, rotations, translations, _ = cv2.decomposeHomographyMat(homography, np.eye(3))
        for index in range(count):
            translation = translations[index].reshape(3)
            if np.linalg.norm(translation) > 1e-9:
                candidates.append((rotations[index], translation / np.linalg.norm(translation)))
    return candidates


def rectify_calibrated(target: CameraModel, source: CameraModel, rotation: np.ndarray, translation: np.ndarray,
                       points_target: np.ndarray, points_source: np.ndarray, *, metric: bool = False) -> PairGeometry:
    """Rectify a calibrated pair by rotating both cameras to face along a common plane (Fusiello).

    Args:
        target, source: the keyframes' camera models (``K``, ``D``, size).
        rotation, translation: ``x_source = R x_target + t``; only ``t``'s direction counts.
        points_target, points_source: ``(N, 2)`` raw pixel inliers, to check the rows and
            find the disparity range.
        metric: ``t`` is in metres (odometry), so the baseline is known.

    Raises:
        GeometryError: no baseline, a baseline along the optical axis (forward motion),
            or rows that do not line up.
    """
    if len(points_target) < MIN_INLIERS:
        msg = f"only {len(points_target)} inliers to rectify the pair with (need {MIN_INLIERS})"
        raise GeometryError(msg)
    rotation = np.asarray(rotation, np.float64).reshape(3, 3)
    translation = np.asarray(translation, np.float64).reshape(3)
    centre = -rotation.T @ translation  # source centre in the target frame
    length = float(np.linalg.norm(centre))
    if not length > 0:
        msg = "the pair cannot be rectified: the keyframes were taken from one place (no baseline)"
        raise GeometryError(msg)
    axis_x = centre / length
    # Forward motion: a baseline close to the optical axis puts the epipole in the image.
    if abs(axis_x[2]) > np.cos(np.radians(45.0)):
        angle = float(np.degrees(np.arccos(min(1.0, abs(axis_x[2])))))
        msg = (f"the pair cannot be rectified well: the baseline is {angle:.0f} deg from the optical axis "
               f"(forward motion; need > 45)")
        raise GeometryError(msg)
    # Fusiello: x along the baseline, y perpendicular to it and to the old optical axis, so
    # the rectified cameras look as nearly as possible where the target looked.
    axis_y = np.cross(np.array([0.0, 0.0, 1.0]), axis_x)
    axis_y /= np.linalg.norm(axis_y)
    axis_z = np.cross(axis_x, axis_y)
    rect_from_target = np.stack([axis_x, axis_y, axis_z])  # rows: rectified axes in target coordinates
    rect_from_source = rect_from_target @ rotation.T
    width, height = target.width, target.height
    focal = float(target.K[0, 0])
    provisional = np.array([[focal, 0, width / 2.0], [0, focal, height / 2.0], [0, 0, 1]], np.float64)
    corners = np.array([[0, 0], [width - 1, 0], [0, height - 1], [width - 1, height - 1]], np.float64)
    rect_corners = cv2.undistortPoints(corners.reshape(-1, 1, 2), target.K, target.D, R=rect_from_target,
                                       P=provisional).reshape(-1, 2)
    similarity, canvas = _canvas(rect_corners.astype(np.float32), (width, height))
    intrinsics = similarity @ provisional
    source_intrinsics = intrinsics.copy()
    rect_target = cv2.undistortPoints(np.asarray(points_target, np.float64).reshape(-1, 1, 2), target.K, target.D,
                                      R=rect_from_target, P=intrinsics).reshape(-1, 2)
    rect_source = cv2.undistortPoints(np.asarray(points_source, np.float64).reshape(-1, 1, 2), source.K, source.D,
                                      R=rect_from_source, P=source_intrinsics).reshape(-1, 2)
    shift = float(np.median(rect_target[:, 0] - rect_source[:, 0]))
    source_intrinsics[0, 2] += shift
    rect_source[:, 0] += shift

    def forward(camera: CameraModel, rect_from_camera: np.ndarray, k_rect: np.ndarray) -> np.ndarray:
        map_x, map_y = cv2.initUndistortRectifyMap(camera.K, camera.D, rect_from_camera, k_rect, canvas, cv2.CV_32FC1)
        return np.stack([map_x, map_y], axis=-1)

    def inverse(camera: CameraModel, rect_from_camera: np.ndarray, k_rect: np.ndarray) -> np.ndarray:
        grid = _grid(camera.width, camera.height).reshape(-1, 1, 2).astype(np.float64)
        rect = cv2.undistortPointsIter(grid, camera.K, camera.D, rect_from_camera, k_rect,
                                       (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-3))
        return rect.reshape(camera.height, camera.width, 2).astype(np.float32)

    return _finish_rectified(
        "calibrated",
        target_map=forward(target, rect_from_target, intrinsics),
        source_map=forward(source, rect_from_source, source_intrinsics),
        target_inverse=inverse(target, rect_from_target, intrinsics),
        source_inverse=inverse(source, rect_from_source, source_intrinsics),
        rect_target=rect_target.astype(np.float32), rect_source=rect_source.astype(np.float32),
        target_size=(width, height), source_size=(source.width, source.height), rectified_size=canvas,
        rectified_focal_px=float(intrinsics[0, 0]), baseline_m=length if metric else 0.0)


def pair_geometry(points_target: np.ndarray, points_source: np.ndarray, target_size: tuple[int, int],
                  source_size: tuple[int, int], *, geometry: str = "auto",
                  target_camera: CameraModel | None = None, source_camera: CameraModel | None = None,
                  relative_pose: tuple[np.ndarray, np.ndarray] | None = None,
                  ransac_px: float = 1.0) -> PairGeometry:
    """The geometry of a keyframe pair from its matches (and calibration, where known).

    Args:
        points_target, points_source: ``(N, 2)`` matched raw pixel coordinates.
        target_size, source_size: ``(W, H)``.
        geometry: ``"auto"`` (a homography when it explains the pair, else rectified),
            ``"rectified"`` or ``"homography"``.
        target_camera, source_camera: camera models; with both, the calibrated path.
        relative_pose: ``(R, t)``, ``x_source = R x_target + t``, e.g. from odometry;
            without it the essential matrix gives it.
        ransac_px: epipolar distance of an inlier.

    Raises:
        GeometryError: why the pair cannot be brought to a common geometry.
    """
    if geometry not in GEOMETRIES:
        msg = f"geometry must be one of {', '.join(GEOMETRIES)}, got {geometry!r}"
        raise GeometryError(msg)
    calibrated = target_camera is not None and source_camera is not None
    raw_target = np.asarray(points_target, np.float32).reshape(-1, 2)
    raw_source = np.asarray(points_source, np.float32).reshape(-1, 2)
    # Epipolar lines and homographies are straight only without lens distortion.
    fit_target, fit_source = raw_target, raw_source
    if calibrated:
        fit_target = undistorted_pixels(target_camera, raw_target).astype(np.float32)
        fit_source = undistorted_pixels(source_camera, raw_source).astype(np.float32)
    fundamental, inliers = fundamental_inliers(fit_target, fit_source, threshold_px=ransac_px)
    if geometry in ("auto", "homography"):
        found = homography_geometry(fit_target[inliers], fit_source[inliers], target_size, source_size)
        if found is not None:
            return dataclasses.replace(found, target_camera=target_camera if calibrated else None,
                                       source_camera=source_camera if calibrated else None)
        if geometry == "homography":
            msg = f"no homography explains {HOMOGRAPHY_SHARE:.0%} of the pair's matches to {HOMOGRAPHY_PX:g} px"
            raise GeometryError(msg)
    if calibrated:
        return _calibrated_geometry(raw_target, raw_source, inliers, fundamental, target_camera, source_camera,
                                    relative_pose, ransac_px)
    return rectify_uncalibrated(fundamental, fit_target[inliers], fit_source[inliers], target_size, source_size)


def _calibrated_geometry(raw_target: np.ndarray, raw_source: np.ndarray, inliers: np.ndarray, fundamental: np.ndarray,
                         target_camera: CameraModel, source_camera: CameraModel,
                         relative_pose: tuple[np.ndarray, np.ndarray] | None, ransac_px: float) -> PairGeometry:
    """Calibrated rectification from a given relative pose, or the first pose candidate that rectifies."""
    if relative_pose is not None:
        poses = [relative_pose]
    else:
        poses = relative_pose_candidates(raw_target[inliers], raw_source[inliers], target_camera, source_camera,
                                         fundamental)
    # Matches are judged by the pose itself: with a known pose, a match off its epipolar
    # line is wrong however many wrong matches agree with each other.
    attempts = []
    for rotation, translation in poses:
        agree = pose_inliers(raw_target, raw_source, target_camera, source_camera, rotation, translation, ransac_px)
        attempts.append((int(agree.sum()), rotation, translation, agree))
    attempts.sort(key=lambda attempt: -attempt[0])
    reason = "no relative pose fits the matches"
    for count, rotation, translation, agree in attempts:
        if count < MIN_INLIERS:
            source = "the given relative pose" if relative_pose is not None else "one relative pose"
            reason = f"only {count} matches agree with {source} (need {MIN_INLIERS})"
            break
        try:
            return rectify_calibrated(target_camera, source_camera, rotation, translation, raw_target[agree],
                                      raw_source[agree], metric=relative_pose is not None)
        except GeometryError as error:
            reason = str(error)
    raise GeometryError(reason)
