"""Real footage without ground truth: ``caustic-ros eval --footage DIR``.

A folder of frames from one camera and its calibration become a mono dive bag
(:mod:`caustic_ros.io.image_folder_bag`), the bag goes through the replay that
``caustic-ros replay`` runs (masks, then the features stage, which gives a single camera
``<cam>/features`` in VINS-Fusion's layout), and what needs no truth is read back from
the replayed bag's messages:

- mask coverage, the share of caustic pixels per frame, and where it falls (per ninth of
  the frame, mean and most over the frames), so that a flagged survey tape, fish or
  patch of open water shows;
- features per frame and their spread over the feature grid (share of cells holding one);
- track life: frames a feature id lives, mean over ids (the project's mean track length)
  and over the features of each frame (the life of the track a feature belongs to);
- the share of frame-to-frame tracks that fit one fundamental matrix (RANSAC, 1 px, on
  undistorted pixels, since the epipolar geometry holds for pinhole rays: Hartley and
  Zisserman, *Multiple View Geometry*, 2nd ed., Sec. 11.6), per frame pair.

The same figures are given for an anchor without masks, plain Shi–Tomasi corners
(``cv2.goodFeaturesToTrack``) tracked by pyramidal Lucas–Kanade on the raw frames with
the feature stage's budget, the front end of VINS-Mono without its outlier rejection:
where the light is calm, masks should cost little against it.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.core.features import FeatureConfig
from caustic_ros.core.image_format import to_bgr8
from caustic_ros.core.visualize import contact_sheet, draw_features, overlay_mask
from caustic_ros.errors import ConfigError, GeometryError
from caustic_ros.evaluation.feature_metrics import FrameFeatures
from caustic_ros.evaluation.report import format_table
from caustic_ros.io.bag_reader import open_bag
from caustic_ros.io.camera_model import load_camera_yaml
from caustic_ros.io.image_codec import decode_any
from caustic_ros.io.image_files import write_png
from caustic_ros.io.image_folder_bag import frame_size, image_files, write_image_folder_bag
from caustic_ros.pipeline.mask_processor import MaskConfig
from caustic_ros.pipeline.params import MaskParams
from caustic_ros.pipeline.replay import ReplayConfig, ReplaySummary, replay_bag
from caustic_ros.pipeline.stage_registry import stereo_stage_factory

#: Targets on real footage: frame-to-frame tracks fitting one fundamental matrix, and track life.
MIN_EPIPOLAR_INLIER_SHARE = 0.98
MIN_MEAN_TRACK_LIFE_FRAMES = 30.0
#: Distance to its epipolar line within which a track fits a frame pair's fundamental matrix.
EPIPOLAR_RANSAC_PX = 1.0
#: Fewer tracks than this between two frames do not determine a fundamental matrix (8-point).
MIN_TRACKS_FOR_FUNDAMENTAL = 8
#: Where coverage is reported: rows x columns of the frame.
COVERAGE_ROWS, COVERAGE_COLUMNS = 3, 3
ROW_NAMES = ("top", "middle", "bottom")
COLUMN_NAMES = ("left", "centre", "right")
ANCHOR_NAME = "GFTT + LK, no mask"
OURS_NAME = "masks + features"
DEFAULT_CAMERA_NAMESPACE = "/camera"
#: Widest tile of the contact sheet, in pixels.
SHEET_TILE_WIDTH = 640
#: ``fx, fy, cx, cy`` and then at most the 8 coefficients of a rational polynomial model;
#: fewer than 5 are padded to plumb_bob's 5, more to rational_polynomial's 8.
_MAX_INTRINSICS = 12
_DISTORTION_LENGTHS = (5, 8)
_RANSAC_CONFIDENCE = 0.999


def parse_intrinsics(text: str) -> tuple[float, ...]:
    """``"829.09,829.09,640,360,0.3622,0.2477"`` -> the numbers, checked.

    The first four are ``fx, fy, cx, cy`` in pixels; the rest are OpenCV's distortion
    coefficients in their order (``k1, k2, p1, p2, k3, k4, k5, k6``), those left out zero.

    Raises:
        GeometryError: not 4 to 12 comma-separated finite numbers, or a focal length <= 0.
    """
    try:
        values = tuple(float(item) for item in text.split(","))
    except ValueError:
        values = ()
    if not 4 <= len(values) <= _MAX_INTRINSICS or not all(np.isfinite(values)):
        msg = f"intrinsics must be fx,fy,cx,cy[,k1,k2,p1,p2,k3,...]: 4 to {_MAX_INTRINSICS} numbers, got {text!r}"
        raise GeometryError(msg)
    if values[0] <= 0.0 or values[1] <= 0.0:
        msg = f"intrinsics: the focal lengths must be > 0, got fx={values[0]:g} fy={values[1]:g}"
        raise GeometryError(msg)
    return values


def footage_camera(width: int, height: int, *, camera_info: Path | None = None,
                   intrinsics: str | None = None) -> CameraModel:
    """The calibration of footage of ``width`` x ``height`` frames.

    Args:
        width, height: the frames' size.
        camera_info: a camera_calibration YAML file (``camera_matrix``,
            ``distortion_coefficients`` ...), for this image size.
        intrinsics: ``fx,fy,cx,cy[,k1,k2,...]`` (see :func:`parse_intrinsics`) instead of a file.

    Raises:
        GeometryError: neither or both given, an unreadable or nonsensical calibration,
            or one for another image size.
    """
    if (camera_info is None) == (intrinsics is None):
        msg = ("footage needs one calibration: --camera-info FILE (camera_calibration YAML) or --intrinsics "
               f"fx,fy,cx,cy[,k1,k2,...], {'not both' if camera_info is not None else 'got neither'}")
        raise GeometryError(msg)
    if camera_info is not None:
        camera = load_camera_yaml(camera_info)
        if (camera.width, camera.height) != (width, height):
            scale = width / camera.width
            hint = (f" (scale fx, fy, cx, cy by {scale:.4g} for the frames' size)"
                    if abs(height / camera.height - scale) < 1e-3 else "")
            msg = (f"{camera_info}: calibration is for {camera.width}x{camera.height} images, the frames are "
                   f"{width}x{height}{hint}")
            raise GeometryError(msg)
        return camera
    assert intrinsics is not None
    values = parse_intrinsics(intrinsics)
    fx, fy, cx, cy = values[:4]
    coefficients = list(values[4:])
    length = next(n for n in _DISTORTION_LENGTHS if n >= len(coefficients))
    model = "plumb_bob" if length == 5 else "rational_polynomial"
    return CameraModel.create(width, height, [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
                              coefficients + [0.0] * (length - len(coefficients)), distortion_model=model)


def undistorted_pixels(camera: CameraModel, points: np.ndarray) -> np.ndarray:
    """``(N, 2)`` raw pixels -> ``(N, 2)`` pixels of the undistorted pinhole image (the same ``K``)."""
    rays = camera.undistort_points(points)  # (N, 2) normalised
    return rays @ camera.K[:2, :2].T + camera.K[:2, 2]


def fundamental_inlier_share(points_a: np.ndarray, points_b: np.ndarray, *,
                             threshold_px: float = EPIPOLAR_RANSAC_PX) -> float | None:
    """Share of correspondences that fit one fundamental matrix found by RANSAC.

    Args:
        points_a, points_b: ``(N, 2)`` undistorted pixels of the same features in two frames.
        threshold_px: distance to the epipolar line of an inlier.

    Returns:
        The inlier share, or None with fewer than :data:`MIN_TRACKS_FOR_FUNDAMENTAL`
        correspondences (or points in a configuration no matrix is found for).
    """
    if points_a.shape[0] < MIN_TRACKS_FOR_FUNDAMENTAL:
        return None
    cv2.setRNGSeed(0)  # the same pair scores the same in every run
    _, inliers = cv2.findFundamentalMat(points_a.astype(np.float64), points_b.astype(np.float64), cv2.FM_RANSAC,
                                        threshold_px, _RANSAC_CONFIDENCE)
    if inliers is None:
        return None
    return float(np.count_nonzero(inliers)) / points_a.shape[0]


def grid_share(points: np.ndarray, width: int, height: int, columns: int, rows: int) -> float:
    """Share of the ``columns`` x ``rows`` cells of a ``width`` x ``height`` frame that hold a point of ``(N, 2)``."""
    if points.shape[0] == 0:
        return 0.0
    cells_x = np.clip((points[:, 0] * columns / width).astype(np.int64), 0, columns - 1)
    cells_y = np.clip((points[:, 1] * rows / height).astype(np.int64), 0, rows - 1)
    return float(np.unique(cells_y * columns + cells_x).size) / (columns * rows)


@dataclasses.dataclass(frozen=True)
class TrackFigures:
    """What one front end's features did on the footage.

    Attributes:
        name: the front end.
        features_per_frame: ``(F,) int`` features of each frame.
        grid_shares: ``(F,)`` share of the grid's cells holding a feature, per frame.
        grid: ``(columns, rows)`` of that grid.
        track_lives: ``(T,) int`` frames each feature id was seen in.
        inlier_shares: ``(F - 1,)`` share of the tracks from frame ``k`` to ``k + 1`` that fit
            one fundamental matrix, NaN where too few tracks did not determine one.
        tracks_per_pair: ``(F - 1,) int`` those tracks.
        rate_hz: the footage's frame rate.
    """

    name: str
    features_per_frame: np.ndarray
    grid_shares: np.ndarray
    grid: tuple[int, int]
    track_lives: np.ndarray
    inlier_shares: np.ndarray
    tracks_per_pair: np.ndarray
    rate_hz: float

    @property
    def median_features(self) -> float:
        return float(np.median(self.features_per_frame)) if self.features_per_frame.size else 0.0

    @property
    def min_features(self) -> int:
        return int(self.features_per_frame.min()) if self.features_per_frame.size else 0

    @property
    def mean_grid_share(self) -> float:
        return float(self.grid_shares.mean()) if self.grid_shares.size else 0.0

    @property
    def min_grid_share(self) -> float:
        return float(self.grid_shares.min()) if self.grid_shares.size else 0.0

    @property
    def mean_track_life(self) -> float:
        """Frames a feature id lives, mean over ids (NaN without features)."""
        return float(self.track_lives.mean()) if self.track_lives.size else float("nan")

    @property
    def feature_track_life(self) -> float:
        """The life of the track a feature of a frame belongs to, mean over every feature of every frame."""
        lives = self.track_lives.astype(np.float64)
        return float((lives**2).sum() / lives.sum()) if lives.size else float("nan")

    @property
    def pairs_scored(self) -> int:
        return int(np.count_nonzero(np.isfinite(self.inlier_shares)))

    @property
    def mean_inlier_share(self) -> float:
        """Mean over the scored frame pairs (NaN without one)."""
        scored = self.inlier_shares[np.isfinite(self.inlier_shares)]
        return float(scored.mean()) if scored.size else float("nan")

    @property
    def worst_inlier_share(self) -> float:
        scored = self.inlier_shares[np.isfinite(self.inlier_shares)]
        return float(scored.min()) if scored.size else float("nan")

    @property
    def meets_targets(self) -> bool:
        return (self.mean_inlier_share >= MIN_EPIPOLAR_INLIER_SHARE
                and self.mean_track_life >= MIN_MEAN_TRACK_LIFE_FRAMES)

    def report(self) -> dict[str, Any]:
        """The figures, and per frame the counts, as JSON-ready values."""
        return {
            "name": self.name, "features_per_frame_median": self.median_features,
            "features_per_frame_min": self.min_features,
            "grid": list(self.grid), "grid_cells_occupied_mean": self.mean_grid_share,
            "grid_cells_occupied_min": self.min_grid_share,
            "track_life_frames_mean_over_ids": _json_float(self.mean_track_life),
            "track_life_frames_mean_over_features": _json_float(self.feature_track_life),
            "track_life_seconds_mean_over_ids": _json_float(self.mean_track_life / self.rate_hz),
            "track_ids": int(self.track_lives.size),
            "epipolar_inlier_share_mean": _json_float(self.mean_inlier_share),
            "epipolar_inlier_share_worst": _json_float(self.worst_inlier_share),
            "frame_pairs_scored": self.pairs_scored, "frame_pairs": int(self.inlier_shares.size),
            "meets_targets": self.meets_targets,
            "per_frame": {"features": self.features_per_frame.tolist(),
                          "grid_cells_occupied": [round(float(v), 4) for v in self.grid_shares]},
            "per_pair": {"tracks": self.tracks_per_pair.tolist(),
                         "epipolar_inlier_share": [_json_float(v) for v in self.inlier_shares]},
        }


def track_figures(frames: Sequence[FrameFeatures], camera: CameraModel, *, name: str, rate_hz: float,
                  grid: tuple[int, int] = (8, 6), threshold_px: float = EPIPOLAR_RANSAC_PX) -> TrackFigures:
    """Score one front end's features of consecutive frames of one camera.

    Args:
        frames: each frame's features (raw pixels, ids), in time order, one per frame.
        camera: the calibration the tracks are undistorted with.
        name: the front end.
        rate_hz: the footage's frame rate (track life in seconds).
        grid: ``(columns, rows)`` of the spread measure.
        threshold_px: the fundamental matrix's RANSAC threshold.
    """
    columns, rows = grid
    lives: dict[int, int] = {}
    shares, tracks = [], []
    for index, frame in enumerate(frames):
        for feature_id in frame.ids.tolist():
            lives[feature_id] = lives.get(feature_id, 0) + 1
        if index == 0:
            continue
        previous = frames[index - 1]
        _, in_previous, in_current = np.intersect1d(previous.ids, frame.ids, assume_unique=True, return_indices=True)
        tracks.append(in_previous.size)
        share = None
        if in_previous.size >= MIN_TRACKS_FOR_FUNDAMENTAL:
            share = fundamental_inlier_share(undistorted_pixels(camera, previous.points[in_previous]),
                                             undistorted_pixels(camera, frame.points[in_current]),
                                             threshold_px=threshold_px)
        shares.append(float("nan") if share is None else share)
    return TrackFigures(
        name=name, features_per_frame=np.array([len(frame) for frame in frames], np.int64),
        grid_shares=np.array([grid_share(frame.points, camera.width, camera.height, columns, rows)
                              for frame in frames], np.float64),
        grid=(columns, rows), track_lives=np.array(list(lives.values()), np.int64),
        inlier_shares=np.array(shares, np.float64), tracks_per_pair=np.array(tracks, np.int64), rate_hz=rate_hz)


class PlainKltTracker:
    """The anchor: Shi–Tomasi corners tracked by pyramidal Lucas–Kanade, no mask, no outlier rejection.

    Each frame the tracked corners are followed by ``cv2.calcOpticalFlowPyrLK`` (kept where its
    status says found and inside the image), then new corners from ``cv2.goodFeaturesToTrack``
    over the whole image, at least ``min_distance_px`` from the tracked ones, fill the budget
    back to ``max_features``: VINS-Mono's tracker without its fundamental-matrix rejection.
    """

    def __init__(self, config: FeatureConfig) -> None:
        self.config = config
        self._grey: np.ndarray | None = None
        self._points = np.zeros((0, 2), np.float32)
        self._ids = np.zeros(0, np.int64)
        self._next_id = 0

    def track(self, grey: np.ndarray, stamp_s: float) -> FrameFeatures:
        """The features of the next frame, ``(H, W) uint8``."""
        config = self.config
        height, width = grey.shape
        if self._grey is not None and self._points.shape[0]:
            window = (config.klt_window_px, config.klt_window_px)
            moved, status, _ = cv2.calcOpticalFlowPyrLK(self._grey, grey, self._points.reshape(-1, 1, 2), None,
                                                        winSize=window, maxLevel=config.klt_levels)
            moved = moved.reshape(-1, 2)
            inside = ((moved[:, 0] >= 0) & (moved[:, 0] <= width - 1) & (moved[:, 1] >= 0)
                      & (moved[:, 1] <= height - 1))
            keep = status.reshape(-1).astype(bool) & inside
            self._points, self._ids = moved[keep], self._ids[keep]
        else:
            self._points, self._ids = np.zeros((0, 2), np.float32), np.zeros(0, np.int64)
        wanted = config.max_features - self._points.shape[0]
        if wanted > 0:
            free = np.full(grey.shape, 255, np.uint8)
            for u, v in self._points:
                cv2.circle(free, (int(round(u)), int(round(v))), int(round(config.min_distance_px)), 0, -1)
            corners = cv2.goodFeaturesToTrack(grey, wanted, config.quality_level, config.min_distance_px, mask=free)
            if corners is not None:
                corners = corners.reshape(-1, 2).astype(np.float32)
                self._points = np.vstack([self._points, corners])
                self._ids = np.concatenate([self._ids, np.arange(self._next_id, self._next_id + corners.shape[0])])
                self._next_id += corners.shape[0]
        self._grey = grey
        return FrameFeatures.create(stamp_s, self._points, self._ids)


def coverage_cells(caustic: np.ndarray, rows: int = COVERAGE_ROWS, columns: int = COVERAGE_COLUMNS) -> np.ndarray:
    """``(rows, columns)`` share of caustic pixels in each cell of a ``(H, W) bool`` mask."""
    height, width = caustic.shape
    y_edges = np.linspace(0, height, rows + 1).round().astype(int)
    x_edges = np.linspace(0, width, columns + 1).round().astype(int)
    return np.array([[caustic[y_edges[r]:y_edges[r + 1], x_edges[c]:x_edges[c + 1]].mean()
                      for c in range(columns)] for r in range(rows)], np.float64)


@dataclasses.dataclass(frozen=True)
class MaskCoverage:
    """Where the masks fall.

    Attributes:
        per_frame: ``(F,)`` share of caustic pixels of each frame.
        per_cell: ``(F, rows, columns)`` the same per cell of the frame.
    """

    per_frame: np.ndarray
    per_cell: np.ndarray

    @property
    def mean(self) -> float:
        return float(self.per_frame.mean()) if self.per_frame.size else float("nan")

    @property
    def max(self) -> float:
        return float(self.per_frame.max()) if self.per_frame.size else float("nan")

    @property
    def max_frame(self) -> int:
        return int(np.argmax(self.per_frame)) if self.per_frame.size else -1

    def report(self) -> dict[str, Any]:
        return {"mean": _json_float(self.mean), "max": _json_float(self.max), "max_frame": self.max_frame,
                "cells": {"rows": list(ROW_NAMES), "columns": list(COLUMN_NAMES),
                          "mean": np.round(self.per_cell.mean(axis=0), 5).tolist() if self.per_frame.size else [],
                          "max": np.round(self.per_cell.max(axis=0), 5).tolist() if self.per_frame.size else []},
                "per_frame": [round(float(v), 5) for v in self.per_frame],
                "per_frame_cells": np.round(self.per_cell, 5).tolist()}


@dataclasses.dataclass(frozen=True)
class FootageEvaluationConfig:
    """What ``caustic-ros eval --footage`` does.

    Attributes:
        folder: the frames, one image file each, in name order (see
            :func:`~caustic_ros.io.image_folder_bag.image_files`).
        camera_info: a camera_calibration YAML of the frames' size, or
        intrinsics: ``fx,fy,cx,cy[,k1,k2,...]`` (exactly one of the two).
        rate_hz: the footage's frame rate.
        frames: only the first this many frames; None = all.
        mask: the mask stage's parameters (the replay's defaults), under
        model_path, long_side: the ONNX model and the longer image side it runs at, where given;
        threads: onnxruntime threads in all, shared by the replay's workers (0: the replay's choice).
        features: the features stage's (the replay's defaults); the anchor has the same
            budget, spacing, quality level and Lucas–Kanade window.
        workers: frames masked side by side in the replay.
        examples: frames drawn on the contact sheet (0: none).
        work_dir: keep the footage bag and the replayed bag there (``footage_bag``,
            ``footage_replayed``); None writes them to a temporary folder that is removed.
        camera_namespace: the camera's namespace in the bag.
    """

    folder: Path
    camera_info: Path | None = None
    intrinsics: str | None = None
    rate_hz: float = 30.0
    frames: int | None = None
    mask: MaskConfig = dataclasses.field(default_factory=MaskConfig)
    model_path: str = ""
    long_side: int | None = None
    threads: int = 0
    features: FeatureConfig = dataclasses.field(default_factory=lambda: MaskParams(mask=MaskConfig()).stereo.features)
    workers: int = 2
    examples: int = 0
    work_dir: Path | None = None
    camera_namespace: str = DEFAULT_CAMERA_NAMESPACE


@dataclasses.dataclass(frozen=True)
class FootageResult:
    """What :func:`evaluate_footage` measured.

    Attributes:
        folder: the frames' folder.
        frames: frames evaluated.
        camera: their calibration.
        rate_hz: their frame rate.
        coverage: where the masks fall.
        ours: the replay's features (masks + features stage).
        anchor: plain GFTT + LK on the raw frames.
        anchor_on_mask: share of the anchor's features on flagged pixels.
        replay: the replay's summary.
        feature_messages: ``<cam>/features`` messages in the replayed bag.
        examples: ``(H, W, 3) uint8`` contact sheet (frame | mask | our features | the
            anchor's), or None.
    """

    folder: Path
    frames: int
    camera: CameraModel
    rate_hz: float
    coverage: MaskCoverage
    ours: TrackFigures
    anchor: TrackFigures
    anchor_on_mask: float
    replay: ReplaySummary
    feature_messages: int
    examples: np.ndarray | None = None

    def lines(self) -> tuple[str, ...]:
        """A printable report: the footage, where the masks fall, the features against the anchor and the targets."""
        camera = self.camera
        coefficients = ", ".join(f"{v:g}" for v in camera.D) or "none"
        head = (f"footage {self.folder}: {self.frames} frames {camera.width}x{camera.height} at {self.rate_hz:g} Hz; "
                f"fx {camera.K[0, 0]:g} fy {camera.K[1, 1]:g} cx {camera.K[0, 2]:g} cy {camera.K[1, 2]:g}, "
                f"{camera.distortion_model} ({coefficients})")
        replay = (f"replay: {self.replay.frames} masks, {self.feature_messages} feature messages, "
                  f"{self.replay.rejected} frames rejected, {self.replay.frames_per_second:.1f} frames/s, "
                  f"model {self.replay.model_name}")
        coverage = self.coverage
        cover_line = (f"mask coverage (caustic pixels per frame): mean {_percent(coverage.mean)}, "
                      f"most {_percent(coverage.max)} (frame {coverage.max_frame})")
        cells = [("ninth of the frame, mean / most", *COLUMN_NAMES, "band")]
        if coverage.per_frame.size:
            means, maxima = coverage.per_cell.mean(axis=0), coverage.per_cell.max(axis=0)
            for r, row_name in enumerate(ROW_NAMES):
                cells.append((row_name, *(f"{_percent(means[r, c])} / {_percent(maxima[r, c])}"
                                          for c in range(COVERAGE_COLUMNS)), _percent(float(means[r].mean()))))
        order = np.argsort(-coverage.per_frame)[:5]
        most = "frames with most coverage: " + ", ".join(f"{int(i)} {_percent(float(coverage.per_frame[i]))}"
                                                          for i in order)
        ours, anchor = self.ours, self.anchor
        columns, rows = ours.grid
        table = [
            ("features", f"ours ({OURS_NAME})", f"anchor ({ANCHOR_NAME})", "target", "met"),
            ("features per frame, median", f"{ours.median_features:g}", f"{anchor.median_features:g}", "", ""),
            ("features per frame, fewest", str(ours.min_features), str(anchor.min_features), "", ""),
            (f"grid cells occupied ({columns}x{rows}), mean", _percent(ours.mean_grid_share),
             _percent(anchor.mean_grid_share), "", ""),
            ("grid cells occupied, fewest over frames", _percent(ours.min_grid_share),
             _percent(anchor.min_grid_share), "", ""),
            ("mean track life over ids", _life(ours.mean_track_life, self.rate_hz),
             _life(anchor.mean_track_life, self.rate_hz), f">= {MIN_MEAN_TRACK_LIFE_FRAMES:g} frames",
             _verdict(ours.mean_track_life >= MIN_MEAN_TRACK_LIFE_FRAMES)),
            ("mean track life over features", _life(ours.feature_track_life, self.rate_hz),
             _life(anchor.feature_track_life, self.rate_hz), "", ""),
            (f"tracks fitting one F ({EPIPOLAR_RANSAC_PX:g} px), mean", _share(ours.mean_inlier_share),
             _share(anchor.mean_inlier_share), f">= {MIN_EPIPOLAR_INLIER_SHARE:g}",
             _verdict(ours.mean_inlier_share >= MIN_EPIPOLAR_INLIER_SHARE)),
            ("tracks fitting one F, worst pair", _share(ours.worst_inlier_share), _share(anchor.worst_inlier_share),
             "", ""),
            ("frame pairs scored", f"{ours.pairs_scored} / {ours.inlier_shares.size}",
             f"{anchor.pairs_scored} / {anchor.inlier_shares.size}", "", ""),
            ("features on flagged pixels", "0 (by design)", _percent(self.anchor_on_mask), "", ""),
        ]
        return (head, replay, cover_line, *format_table(cells), most, "", *format_table(table))

    def report(self) -> dict[str, Any]:
        """The figures as JSON-ready values (per frame and per frame pair too)."""
        camera = self.camera
        return {"folder": str(self.folder), "frames": self.frames, "size": [camera.width, camera.height],
                "rate_hz": self.rate_hz,
                "camera": {"K": camera.K.reshape(-1).tolist(), "D": camera.D.tolist(),
                           "distortion_model": camera.distortion_model},
                "targets": {"epipolar_inlier_share_min": MIN_EPIPOLAR_INLIER_SHARE,
                            "mean_track_life_frames_min": MIN_MEAN_TRACK_LIFE_FRAMES},
                "replay": {"frames": self.replay.frames, "rejected": self.replay.rejected,
                           "feature_messages": self.feature_messages,
                           "frames_per_second": self.replay.frames_per_second, "model": self.replay.model_name,
                           "warnings": list(self.replay.warnings)},
                "mask_coverage": self.coverage.report(), "ours": self.ours.report(), "anchor": self.anchor.report(),
                "anchor_features_on_flagged_pixels": _json_float(self.anchor_on_mask)}

    def write_json(self, path: Path) -> None:
        path.write_text(json.dumps(self.report(), indent=2) + "\n")


def evaluate_footage(config: FootageEvaluationConfig, *,
                     announce: Callable[[str], None] | None = None) -> FootageResult:
    """Make a mono bag of the footage, replay it, and measure masks and features against the anchor.

    Raises:
        ConfigError: a folder without image files, a rate or frame limit out of range.
        ImageEncodingError: a frame that cannot be read, or frames of different sizes.
        GeometryError: no calibration, a bad one, or one for another image size.
        BagError, ModelError: as the replay raises them.
    """
    say = announce or (lambda _line: None)
    if not config.rate_hz > 0.0:
        msg = f"the frame rate must be > 0 Hz, got {config.rate_hz:g}"
        raise ConfigError(msg)
    if config.frames is not None and config.frames < 2:
        msg = f"footage needs at least 2 frames to track, got a limit of {config.frames}"
        raise ConfigError(msg)
    files = image_files(config.folder)[:config.frames]
    if len(files) < 2:
        msg = f"footage needs at least 2 frames to track, {config.folder} holds {len(files)}"
        raise ConfigError(msg)
    width, height = frame_size(files[0])
    camera = footage_camera(width, height, camera_info=config.camera_info, intrinsics=config.intrinsics)
    with tempfile.TemporaryDirectory(prefix="caustic_footage_") as scratch:
        work = config.work_dir or Path(scratch)
        bag_path, replayed_path = work / "footage_bag", work / "footage_replayed"
        overwrite = config.work_dir is not None
        say(f"footage: writing {len(files)} frames of {config.folder} ({width}x{height}) as a mono bag")
        bag = write_image_folder_bag(files, bag_path, camera, camera_namespace=config.camera_namespace,
                                     rate_hz=config.rate_hz, overwrite=overwrite)
        say("footage: replaying it with masks and features")
        replay = replay_bag(bag_path, replayed_path, config=_replay_config(config, overwrite))
        say(f"footage: {ANCHOR_NAME} on the raw frames")
        namespace = "/" + config.camera_namespace.strip("/")
        measured = _read_replayed(replayed_path, namespace, bag.frames, config, camera)
    return FootageResult(folder=Path(config.folder), frames=bag.frames, camera=camera, rate_hz=config.rate_hz,
                         coverage=measured.coverage, ours=measured.ours, anchor=measured.anchor,
                         anchor_on_mask=measured.anchor_on_mask, replay=replay,
                         feature_messages=measured.feature_messages, examples=measured.examples)


def write_examples(result: FootageResult, directory: Path) -> list[Path]:
    """Write the result's contact sheet as ``directory/footage_examples.png``; the paths written."""
    if result.examples is None:
        return []
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "footage_examples.png"
    write_png(path, result.examples)
    return [path]


def _replay_config(config: FootageEvaluationConfig, overwrite: bool) -> ReplayConfig:
    """The replay ``caustic-ros replay --stages masks,features`` runs, with ``config``'s stage parameters."""
    overrides: dict[str, Any] = {"model_path": config.model_path or None, "inference_long_side": config.long_side,
                                 "threads": max(1, config.threads // max(1, config.workers)) if config.threads else None}
    mask = dataclasses.replace(config.mask, **{key: value for key, value in overrides.items() if value is not None})
    return ReplayConfig(mask=mask, workers=config.workers, overwrite=overwrite,
                        stereo_stages=stereo_stage_factory(("masks", "features"), features=config.features))


@dataclasses.dataclass(frozen=True)
class _Measured:
    coverage: MaskCoverage
    ours: TrackFigures
    anchor: TrackFigures
    anchor_on_mask: float
    feature_messages: int
    examples: np.ndarray | None


def _read_replayed(path: Path, namespace: str, frames: int, config: FootageEvaluationConfig,
                   camera: CameraModel) -> _Measured:
    """Masks and features from the replayed bag's messages, and the anchor on its images, in stamp order."""
    image_topic, mask_topic, features_topic = (f"{namespace}/image_raw/compressed", f"{namespace}/caustic_mask",
                                               f"{namespace}/features")
    images: dict[int, tuple[bytes, str]] = {}
    masks: dict[int, bytes] = {}
    clouds: dict[int, FrameFeatures] = {}
    with open_bag(path) as bag:
        for message in bag.messages():
            topic, msgtype = message.connection.topic, message.connection.msgtype
            if topic not in (image_topic, mask_topic, features_topic):
                continue
            decoded: Any = bag.deserialize(message.data, msgtype)
            stamp_ns = int(decoded.header.stamp.sec) * 1_000_000_000 + int(decoded.header.stamp.nanosec)
            if topic == image_topic:
                images[stamp_ns] = (bytes(message.data), msgtype)
            elif topic == mask_topic:
                masks[stamp_ns] = bytes(message.data)
            else:
                clouds[stamp_ns] = _camera_features(decoded, stamp_ns)
        stamps = sorted(images)[:frames]
        shown = set(_spread(len(stamps), config.examples))
        tracker = PlainKltTracker(config.features)
        per_frame, per_cell, ours, anchor, sheet_rows = [], [], [], [], []
        on_mask = anchor_total = 0
        for index, stamp_ns in enumerate(stamps):
            data, msgtype = images[stamp_ns]
            image = decode_any(bag.deserialize(data, msgtype), msgtype)
            grey = cv2.cvtColor(to_bgr8(image), cv2.COLOR_BGR2GRAY)
            anchored = tracker.track(grey, stamp_ns * 1e-9)
            anchor.append(anchored)
            mine = clouds.get(stamp_ns)
            if mine is None:  # a frame the features stage refused: none published
                mine = FrameFeatures.create(stamp_ns * 1e-9, np.zeros((0, 2)), np.zeros(0))
            ours.append(mine)
            caustic = np.zeros(grey.shape, bool)
            if stamp_ns in masks:
                mask = decode_any(bag.deserialize(masks[stamp_ns], "sensor_msgs/msg/Image"), "sensor_msgs/msg/Image")
                caustic = (mask > 0) != config.mask.invert_mask
                per_frame.append(float(caustic.mean()))
                per_cell.append(coverage_cells(caustic))
            on_mask += int(_on_pixels(anchored.points, caustic).sum())
            anchor_total += len(anchored)
            if index in shown:
                sheet_rows.append(_sheet_row(image, caustic, mine.points, anchored.points))
    grid = (config.features.grid_cols, config.features.grid_rows)
    coverage = MaskCoverage(per_frame=np.array(per_frame, np.float64),
                            per_cell=np.array(per_cell, np.float64).reshape(-1, COVERAGE_ROWS, COVERAGE_COLUMNS))
    examples = None
    if sheet_rows:
        examples = contact_sheet(sheet_rows, titles=["frame", "mask", OURS_NAME, ANCHOR_NAME],
                                 tile_width=sheet_rows[0][0].shape[1])
    return _Measured(
        coverage=coverage,
        ours=track_figures(ours, camera, name=OURS_NAME, rate_hz=config.rate_hz, grid=grid),
        anchor=track_figures(anchor, camera, name=ANCHOR_NAME, rate_hz=config.rate_hz, grid=grid),
        anchor_on_mask=on_mask / anchor_total if anchor_total else float("nan"),
        feature_messages=sum(1 for stamp_ns in stamps if stamp_ns in clouds), examples=examples)


def _sheet_row(image: np.ndarray, caustic: np.ndarray, ours: np.ndarray, anchor: np.ndarray) -> list[np.ndarray]:
    """Frame | mask overlay | our features | the anchor's, at most :data:`SHEET_TILE_WIDTH` wide; the points
    are drawn after scaling, so that they stay visible on a large frame."""
    scale = min(1.0, SHEET_TILE_WIDTH / image.shape[1])
    size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
    frame = cv2.resize(to_bgr8(image), size, interpolation=cv2.INTER_AREA)
    flagged = cv2.resize(caustic.astype(np.uint8) * 255, size, interpolation=cv2.INTER_NEAREST)
    return [frame, overlay_mask(frame, flagged), draw_features(frame, ours * scale, radius=2),
            draw_features(frame, anchor * scale, radius=2)]


def _camera_features(cloud: Any, stamp_ns: int) -> FrameFeatures:
    """Camera 0's features of a ``sensor_msgs/PointCloud`` in VINS-Fusion's layout."""
    channels = {channel.name: np.asarray(channel.values, np.float64) for channel in cloud.channels}
    missing = [name for name in ("feature_id", "camera_id", "u", "v") if name not in channels]
    if missing:
        msg = f"features at {stamp_ns * 1e-9:.3f} s lack the channels {', '.join(missing)}"
        raise GeometryError(msg)
    left = channels["camera_id"] == 0
    return FrameFeatures.create(stamp_ns * 1e-9, np.column_stack([channels["u"][left], channels["v"][left]]),
                                np.round(channels["feature_id"][left]).astype(np.int64))


def _on_pixels(points: np.ndarray, flagged: np.ndarray) -> np.ndarray:
    """``(N,) bool``: which ``(N, 2)`` pixels fall on a True pixel of ``flagged``."""
    if points.shape[0] == 0:
        return np.zeros(0, bool)
    columns = np.clip(np.round(points[:, 0]).astype(np.int64), 0, flagged.shape[1] - 1)
    rows = np.clip(np.round(points[:, 1]).astype(np.int64), 0, flagged.shape[0] - 1)
    return flagged[rows, columns]


def _spread(count: int, wanted: int) -> Iterator[int]:
    """``wanted`` indices of ``range(count)`` spread evenly, first and last included."""
    if wanted <= 0 or count == 0:
        return iter(())
    if wanted == 1:
        return iter((0,))
    return iter(sorted({round(i * (count - 1) / (wanted - 1)) for i in range(wanted)}))


def _json_float(value: float) -> float | None:
    return None if not np.isfinite(value) else float(value)


def _percent(share: float) -> str:
    return "-" if not np.isfinite(share) else f"{100.0 * share:.1f} %"


def _share(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.3f}"


def _life(frames: float, rate_hz: float) -> str:
    return "-" if not np.isfinite(frames) else f"{frames:.1f} frames ({frames / rate_hz:.2f} s)"


def _verdict(ok: bool) -> str:
    return "yes" if ok else "NO"


__all__ = ["ANCHOR_NAME", "EPIPOLAR_RANSAC_PX", "MIN_EPIPOLAR_INLIER_SHARE", "MIN_MEAN_TRACK_LIFE_FRAMES",
           "FootageEvaluationConfig", "FootageResult", "MaskCoverage", "PlainKltTracker", "TrackFigures",
           "coverage_cells", "evaluate_footage", "footage_camera", "fundamental_inlier_share", "grid_share",
           "parse_intrinsics", "track_figures", "undistorted_pixels", "write_examples"]
