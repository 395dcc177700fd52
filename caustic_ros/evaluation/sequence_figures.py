"""Every figure of the stereo front end per sequence, and per family or stress condition the
mean next to the worst sequence.

Pooled figures (:mod:`caustic_ros.evaluation.feature_quality`) hide the one sequence on which
the front end fails; an integrator needs to know the worst case. Per sequence and condition:

- features per frame of the left camera's tracker: the median and the fewest;
- grid cells occupied: the share of the 8x6 cells of the image holding at least one left
  feature, the lowest over the frames (a cluster on one object leaves most cells empty);
- features on true caustic pixels, both cameras' published features;
- frame-to-frame tracks more than 2 px off the true epipolar geometry, both cameras;
- left features matched in the right image;
- pairs the odometry tracked against its map;
- ATE RMSE in % of the true path, after rigid alignment without scale;
- RPE per metre: the translation error over 1 m of true travel in % of it (evo's
  ``--delta 1 --delta_unit m --all_pairs``); none on a path shorter than 1.1 m.

A group's summary gives each figure's mean over its sequences and its worst value with the
sequence it came from (the fewest features, cells, matches and tracked pairs; the most
caustic features, epipolar outliers, ATE and RPE). An odometry that could not be evaluated
(fewer than three poses) is the worst ATE of its group, written ``failed``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.evaluation.feature_metrics import EPIPOLAR_THRESHOLD_PX, FeatureScorer, FrameFeatures
from caustic_ros.evaluation.odometry_evaluation import OdometryRow
from caustic_ros.evaluation.report import format_table
from caustic_ros.evaluation.stage_runs import CONDITIONS, DEFAULT
from caustic_ros.evaluation.stereo_sequences import StereoSample
from caustic_ros.pipeline.feature_stage import StereoFeatureSet

#: The grid whose occupied cells are counted (the feature stage's default bucketing).
GRID_COLUMNS, GRID_ROWS = 8, 6


@dataclasses.dataclass(frozen=True)
class Figure:
    """One figure of the table.

    Attributes:
        key: attribute of :class:`SequenceFigures`.
        heading: column heading.
        worst_is_high: the worst sequence is the one with the largest value (else the smallest).
        percent: a share, printed in %.
    """

    key: str
    heading: str
    worst_is_high: bool
    percent: bool


#: The figures of a sequence, in table order.
FIGURES: tuple[Figure, ...] = (
    Figure("median_features", "features/frame median", False, False),
    Figure("min_features", "features/frame min", False, False),
    Figure("min_cell_share", f"{GRID_COLUMNS}x{GRID_ROWS} cells occupied min", False, True),
    Figure("caustic_share", "on caustic", True, True),
    Figure("epipolar_outlier_share", f"tracks > {EPIPOLAR_THRESHOLD_PX:g} px epipolar", True, True),
    Figure("stereo_matched_share", "left matched in right", False, True),
    Figure("tracked_share", "pose tracked", False, True),
    Figure("ate_percent", "ATE % path", True, False),
    Figure("rpe_per_metre_percent", "RPE/m %", True, False),
)


@dataclasses.dataclass(frozen=True)
class SequenceFigures:
    """The front end's figures on one sequence under one condition (NaN where not measured).

    Attributes:
        sequence: the sequence's label.
        group: its family or stress condition.
        condition: one of :data:`~caustic_ros.evaluation.stage_runs.CONDITIONS`.
        frames: stereo pairs whose features were scored.
        median_features: median left features per frame.
        min_features: fewest left features in a frame.
        min_cell_share: lowest share over the frames of grid cells holding a left feature.
        caustic_share: share of both cameras' features on true caustic pixels.
        epipolar_outlier_share: share of both cameras' tracks over the epipolar threshold.
        stereo_matched_share: share of left features matched in the right image.
        tracked_share: share of pairs the odometry tracked.
        ate_percent: ATE RMSE in % of the path; inf where the odometry could not be evaluated.
        ate_m: ATE RMSE in metres; inf likewise.
        rpe_per_metre_percent: translation RPE over 1 m of travel, in %.
    """

    sequence: str
    group: str
    condition: str
    frames: int = 0
    median_features: float = float("nan")
    min_features: float = float("nan")
    min_cell_share: float = float("nan")
    caustic_share: float = float("nan")
    epipolar_outlier_share: float = float("nan")
    stereo_matched_share: float = float("nan")
    tracked_share: float = float("nan")
    ate_percent: float = float("nan")
    ate_m: float = float("nan")
    rpe_per_metre_percent: float = float("nan")

    def report(self) -> dict[str, Any]:
        """JSON-ready figures (null where not measured, ``"failed"`` where the odometry failed)."""
        return {key: _json_value(value) for key, value in dataclasses.asdict(self).items()}


def occupied_cell_share(points: np.ndarray, width: int, height: int) -> float:
    """Share of the :data:`GRID_COLUMNS` x :data:`GRID_ROWS` cells of a ``width`` x ``height``
    image that hold at least one of ``points`` (``(N, 2)`` pixels ``u, v``)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    inside = (points[:, 0] >= 0) & (points[:, 0] < width) & (points[:, 1] >= 0) & (points[:, 1] < height)
    columns = (points[inside, 0] * GRID_COLUMNS / width).astype(np.intp)
    rows = (points[inside, 1] * GRID_ROWS / height).astype(np.intp)
    return float(np.unique(rows * GRID_COLUMNS + columns).size / (GRID_COLUMNS * GRID_ROWS))


class _SequenceTally:
    """One sequence's features under one condition, frame by frame."""

    def __init__(self, left: CameraModel, right: CameraModel) -> None:
        self.left = FeatureScorer(left, name="left")
        self.right = FeatureScorer(right, name="right")
        self.counts: list[int] = []
        self.cell_shares: list[float] = []
        self.matched = 0

    def add(self, sample: StereoSample, features: StereoFeatureSet) -> None:
        matched = np.isfinite(features.right_uv[:, 0])
        self.left.add(FrameFeatures.create(sample.stamp_s, features.left_uv, features.ids), sample.left)
        self.right.add(FrameFeatures.create(sample.stamp_s, features.right_uv[matched], features.ids[matched]),
                       sample.right)
        height, width = sample.left.mask.shape
        self.counts.append(int(features.ids.shape[0]))
        self.cell_shares.append(occupied_cell_share(features.left_uv, width, height))
        self.matched += int(matched.sum())

    def figures(self, sequence: str, group: str, condition: str) -> SequenceFigures:
        left, right = self.left.result(), self.right.result()
        features, tracks = left.features + right.features, left.tracks + right.tracks
        return SequenceFigures(
            sequence=sequence, group=group, condition=condition, frames=len(self.counts),
            median_features=float(np.median(self.counts)) if self.counts else float("nan"),
            min_features=float(min(self.counts)) if self.counts else float("nan"),
            min_cell_share=min(self.cell_shares) if self.cell_shares else float("nan"),
            caustic_share=(left.on_caustic + right.on_caustic) / features if features else float("nan"),
            epipolar_outlier_share=(left.epipolar_outliers + right.epipolar_outliers) / tracks if tracks
            else float("nan"),
            stereo_matched_share=self.matched / left.features if left.features else float("nan"))


class SequenceFigureCollector:
    """Takes each pair's features from :func:`~caustic_ros.evaluation.stage_runs.run_stages_on_sequence`
    (as its ``on_features``) and keeps the figures of every sequence and condition apart."""

    def __init__(self) -> None:
        self._tallies: dict[tuple[str, str], _SequenceTally] = {}
        self._groups: dict[str, str] = {}
        self._sequence = ""
        self._cameras: tuple[CameraModel, CameraModel] | None = None

    def start_sequence(self, label: str, group: str, left: CameraModel, right: CameraModel) -> None:
        """The pairs that follow are of the sequence ``label`` of ``group``."""
        self._sequence, self._cameras = label, (left, right)
        self._groups[label] = group

    def __call__(self, condition: str, sample: StereoSample, features: StereoFeatureSet) -> None:
        """Score one processed pair's features."""
        key = (self._sequence, condition)
        if key not in self._tallies:
            assert self._cameras is not None
            self._tallies[key] = _SequenceTally(*self._cameras)
        self._tallies[key].add(sample, features)

    def figures(self, odometry: Iterable[OdometryRow] = ()) -> tuple[SequenceFigures, ...]:
        """Every sequence's figures per condition, with the odometry's where it ran."""
        by_key: dict[tuple[str, str], SequenceFigures] = {
            key: tally.figures(key[0], self._groups[key[0]], key[1]) for key, tally in self._tallies.items()}
        for row in odometry:
            key = (row.sequence, row.condition)
            base = by_key.get(key, SequenceFigures(sequence=row.sequence, group=self._groups.get(row.sequence, ""),
                                                   condition=row.condition))
            failed = row.evaluation is None
            by_key[key] = dataclasses.replace(
                base, tracked_share=row.tracked_share, ate_percent=math.inf if failed else row.ate_percent,
                ate_m=math.inf if failed else row.ate_m, rpe_per_metre_percent=row.rpe_per_metre_percent)
        return tuple(by_key.values())


@dataclasses.dataclass(frozen=True)
class FigureSummary:
    """One figure over a group's sequences.

    Attributes:
        mean: the mean over the sequences where it was measured (inf if the worst failed).
        worst: the worst value.
        worst_sequence: the sequence it came from; empty where no sequence measured it.
        measured: how many sequences measured it.
    """

    mean: float
    worst: float
    worst_sequence: str
    measured: int


def summarise(figures: Sequence[SequenceFigures], figure: Figure) -> FigureSummary:
    """The mean and the worst of ``figure`` over ``figures`` (NaN values left out)."""
    values = [(getattr(f, figure.key), f.sequence) for f in figures if not math.isnan(getattr(f, figure.key))]
    if not values:
        return FigureSummary(mean=float("nan"), worst=float("nan"), worst_sequence="", measured=0)
    worst = (max if figure.worst_is_high else min)(values, key=lambda item: item[0])
    numbers = np.array([value for value, _ in values], dtype=np.float64)
    mean = float(np.inf) if np.isinf(numbers).any() else float(numbers.mean())
    return FigureSummary(mean=mean, worst=float(worst[0]), worst_sequence=worst[1], measured=len(values))


@dataclasses.dataclass(frozen=True)
class SequenceFiguresResult:
    """Every sequence's figures and their summaries per group.

    Attributes:
        figures: per sequence and condition.
        groups: the families, then the stress conditions, in the order run.
        stress_groups: which of ``groups`` are stress conditions.
    """

    figures: tuple[SequenceFigures, ...]
    groups: tuple[str, ...]
    stress_groups: frozenset[str] = frozenset()

    def of(self, group: str, condition: str) -> tuple[SequenceFigures, ...]:
        """The figures of one group's sequences under one condition."""
        return tuple(f for f in self.figures if f.group == group and f.condition == condition)

    def summary(self, group: str, condition: str) -> dict[str, FigureSummary]:
        """Each figure's mean and worst over one group's sequences under one condition."""
        figures = self.of(group, condition)
        return {figure.key: summarise(figures, figure) for figure in FIGURES}

    def table(self, condition: str = DEFAULT) -> tuple[tuple[str, ...], ...]:
        """Header and one row per group: each figure as ``mean / worst``."""
        header = ("group", "sequences", *(figure.heading for figure in FIGURES), "worst sequence (ATE)")
        rows: list[tuple[str, ...]] = [header]
        for group in self.groups:
            figures = self.of(group, condition)
            if not figures:
                continue
            summary = self.summary(group, condition)
            cells = tuple(f"{_cell(summary[f.key].mean, f)} / {_cell(summary[f.key].worst, f)}" for f in FIGURES)
            label = f"{group} (stress)" if group in self.stress_groups else group
            rows.append((label, str(len(figures)), *cells, summary["ate_percent"].worst_sequence or "-"))
        return tuple(rows)

    def lines(self, condition: str = DEFAULT) -> tuple[str, ...]:
        """A heading and the table of one condition."""
        return (f"front end per sequence ({condition}): mean / worst sequence of each figure; features and cells "
                f"of the left camera, shares of both cameras' published features, RPE over 1 m of travel "
                f"('-': not measured, 'failed': no trajectory to evaluate)",
                *format_table(self.table(condition)))

    def report(self) -> dict[str, Any]:
        """JSON-ready: every sequence's figures, and per group and condition each figure's mean and worst."""
        summaries = []
        for group in self.groups:
            for condition in CONDITIONS:
                if not self.of(group, condition):
                    continue
                summaries.append({"group": group, "stress": group in self.stress_groups, "condition": condition,
                                  "sequences": [f.sequence for f in self.of(group, condition)],
                                  "figures": {key: {"mean": _json_value(s.mean), "worst": _json_value(s.worst),
                                                    "worst_sequence": s.worst_sequence, "measured": s.measured}
                                              for key, s in self.summary(group, condition).items()}})
        return {"figures": [figure.key for figure in FIGURES], "sequences": [f.report() for f in self.figures],
                "summaries": summaries}


def sequence_figures_result(figures: Iterable[SequenceFigures], *, stress_groups: Iterable[str] = ()
                            ) -> SequenceFiguresResult:
    """The figures with their groups in the order first seen, families before stress conditions."""
    figures = tuple(figures)
    stress = frozenset(stress_groups)
    seen = list(dict.fromkeys(f.group for f in figures))
    groups = tuple([g for g in seen if g not in stress] + [g for g in seen if g in stress])
    return SequenceFiguresResult(figures=figures, groups=groups, stress_groups=stress)


def _cell(value: float, figure: Figure) -> str:
    if math.isnan(value):
        return "-"
    if math.isinf(value):
        return "failed"
    if figure.percent:
        return f"{100 * value:.1f} %"
    return f"{value:.0f}" if figure.key.endswith("features") else f"{value:.2f}"


def _json_value(value: Any) -> Any:
    if isinstance(value, float):
        if math.isnan(value):
            return None
        if math.isinf(value):
            return "failed"
    return value

