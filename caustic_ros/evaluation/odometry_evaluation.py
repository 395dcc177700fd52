"""The stereo odometry on rendered moving sequences: ATE and RPE per condition, with targets.

Every sequence runs through the real stages under three conditions
(:mod:`caustic_ros.evaluation.stage_runs`): the caustic-free references, the caustic frames
unmasked, and the default (the caustic frames with the mask stage's masks). The odometry's
estimates of the left camera are compared with the true trajectory: the ATE after a rigid
alignment without scale (stereo sees metric scale), the RPE over 1 s (Sturm et al. 2012,
:mod:`caustic_ros.evaluation.trajectory_metrics`) and the RPE over 1 m of travel (evo's
``--delta 1 --delta_unit m --all_pairs``), a drift per metre; a path shorter than 1 m (a
hover) has none.

Targets of the default condition, per sequence: an ATE RMSE of at most 2 % of the distance
travelled, and where the unmasked condition fails that target, an ATE at least 2x smaller
than the unmasked one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from caustic_ros.errors import GeometryError
from caustic_ros.evaluation.report import format_table
from caustic_ros.evaluation.stage_runs import CONDITIONS, DEFAULT, UNMASKED, ConditionRun
from caustic_ros.evaluation.stereo_sequences import ODOMETRY_MIN_SECONDS, StereoSequence
from caustic_ros.evaluation.trajectory_metrics import (
    DistanceRelativePoseError,
    TrajectoryEvaluation,
    distance_relative_pose_error,
    evaluate_trajectory,
)

#: The default condition's largest ATE RMSE, in % of the distance travelled.
MAX_ATE_PERCENT = 2.0
#: Where the unmasked odometry misses that, the default's ATE must be this many times smaller.
MIN_GAIN_OVER_UNMASKED = 2.0
#: Time step of the relative pose error.
RPE_DELTA_S = 1.0


@dataclasses.dataclass(frozen=True)
class OdometryRow:
    """One sequence under one condition.

    Attributes:
        sequence: the sequence's label (family and seed).
        condition: one of :data:`~caustic_ros.evaluation.stage_runs.CONDITIONS`.
        pairs: stereo pairs the stages processed.
        tracked: pairs the odometry tracked against its map.
        lost: pairs it lost (held or predicted pose).
        reinitialised: maps restarted after a loss.
        evaluation: ATE and RPE, or None when they could not be computed.
        error: why not, else empty.
        rpe_distance: the RPE over 1 m of travel, None without an evaluation or on a
            path shorter than that.
        group: the family or stress condition the sequence belongs to; empty for a family
            of the default run.
    """

    sequence: str
    condition: str
    pairs: int
    tracked: int
    lost: int
    reinitialised: int
    evaluation: TrajectoryEvaluation | None
    error: str = ""
    rpe_distance: DistanceRelativePoseError | None = None
    group: str = ""

    @property
    def tracked_share(self) -> float:
        """Share of the processed pairs the odometry tracked against its map; NaN without pairs."""
        return self.tracked / self.pairs if self.pairs else float("nan")

    @property
    def rpe_per_metre_percent(self) -> float:
        """Translation RPE over 1 m of travel, in % of it; NaN where there is none."""
        return self.rpe_distance.translation_percent if self.rpe_distance else float("nan")

    @property
    def ate_percent(self) -> float:
        """ATE RMSE in % of the distance travelled; NaN without an evaluation."""
        return self.evaluation.ate.rmse_percent_of_distance if self.evaluation else float("nan")

    @property
    def ate_m(self) -> float:
        """ATE RMSE in metres; NaN without an evaluation."""
        return self.evaluation.ate.rmse_m if self.evaluation else float("nan")

    @property
    def fails_ate_target(self) -> bool:
        """The ATE is over :data:`MAX_ATE_PERCENT` or could not be computed."""
        return not self.ate_percent <= MAX_ATE_PERCENT

    def report(self) -> dict[str, Any]:
        """JSON-ready figures."""
        values: dict[str, Any] = {"sequence": self.sequence, "group": self.group, "condition": self.condition,
                                  "pairs": self.pairs, "tracked": self.tracked, "lost": self.lost,
                                  "reinitialised": self.reinitialised,
                                  "tracked_share": _json_float(self.tracked_share)}
        if self.evaluation is None:
            return values | {"error": self.error}
        ate, rpe, per_metre = self.evaluation.ate, self.evaluation.rpe, self.rpe_distance
        return values | {"paired_poses": ate.paired_poses, "path_length_m": ate.path_length_m,
                         "ate_rmse_m": ate.rmse_m, "ate_percent_of_distance": _json_float(ate.rmse_percent_of_distance),
                         "ate_max_m": ate.max_m, "rpe_delta_s": rpe.delta_s, "rpe_pairs": rpe.pairs,
                         "rpe_translation_rmse_m": rpe.translation_rmse_m,
                         "rpe_translation_percent": _json_float(rpe.translation_percent),
                         "rpe_rotation_rmse_deg": rpe.rotation_rmse_deg,
                         "rpe_per_metre": None if per_metre is None else {
                             "delta_m": per_metre.delta_m, "pairs": per_metre.pairs,
                             "translation_rmse_m": per_metre.translation_rmse_m,
                             "translation_percent": per_metre.translation_percent,
                             "rotation_rmse_deg": per_metre.rotation_rmse_deg}}


def odometry_row(sequence: StereoSequence, run: ConditionRun, *, label: str, group: str = "") -> OdometryRow:
    """ATE and RPE of one condition's run against the sequence's true left trajectory."""
    summary: Mapping[str, Any] = run.summaries.get("odometry", {})
    counts = {"pairs": run.pairs, "tracked": int(summary.get("tracked", 0)), "lost": int(summary.get("lost", 0)),
              "reinitialised": int(summary.get("reinitialised", 0))}
    try:
        estimated, truth = run.trajectory(), sequence.left_trajectory()
        evaluation = evaluate_trajectory(estimated, truth, name=run.condition, delta_s=RPE_DELTA_S)
    except GeometryError as exc:
        return OdometryRow(sequence=label, condition=run.condition, evaluation=None, error=str(exc), group=group,
                           **counts)
    try:
        per_metre: DistanceRelativePoseError | None = distance_relative_pose_error(estimated, truth)
    except GeometryError:
        per_metre = None
    return OdometryRow(sequence=label, condition=run.condition, evaluation=evaluation, rpe_distance=per_metre,
                       group=group, **counts)


@dataclasses.dataclass(frozen=True)
class OdometryVerdict:
    """The default condition's targets on one sequence.

    Attributes:
        sequence: the sequence's label.
        ate_percent: the default's ATE in % of the distance.
        unmasked_fails: the unmasked odometry missed the ATE target (so the gain applies).
        gain_over_unmasked: unmasked ATE / default ATE (NaN where either is missing).
    """

    sequence: str
    ate_percent: float
    unmasked_fails: bool
    gain_over_unmasked: float

    @property
    def ate_met(self) -> bool:
        return bool(self.ate_percent <= MAX_ATE_PERCENT)

    @property
    def gain_met(self) -> bool | None:
        """At least :data:`MIN_GAIN_OVER_UNMASKED` where the unmasked odometry failed; None where it did not."""
        if not self.unmasked_fails:
            return None
        return bool(self.gain_over_unmasked >= MIN_GAIN_OVER_UNMASKED)

    @property
    def met(self) -> bool:
        return self.ate_met and self.gain_met is not False


@dataclasses.dataclass(frozen=True)
class OdometryEvaluationResult:
    """ATE and RPE of every sequence and condition.

    Attributes:
        rows: per sequence, the conditions in table order.
        seconds: duration of each sequence.
        image_size: ``(width, height)`` of the frames.
    """

    rows: tuple[OdometryRow, ...]
    seconds: float
    image_size: tuple[int, int]

    @property
    def sequences(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(row.sequence for row in self.rows))

    @property
    def conditions(self) -> tuple[str, ...]:
        return tuple(condition for condition in CONDITIONS if any(row.condition == condition for row in self.rows))

    def row(self, sequence: str, condition: str) -> OdometryRow:
        """One sequence's row under one condition.

        Raises:
            KeyError: no such row.
        """
        for row in self.rows:
            if row.sequence == sequence and row.condition == condition:
                return row
        raise KeyError((sequence, condition))

    def verdicts(self) -> tuple[OdometryVerdict, ...]:
        """The default condition's targets per sequence (empty when default or unmasked did not run)."""
        if not {DEFAULT, UNMASKED} <= set(self.conditions):
            return ()
        verdicts = []
        for sequence in self.sequences:
            default, unmasked = self.row(sequence, DEFAULT), self.row(sequence, UNMASKED)
            gain = unmasked.ate_m / default.ate_m if default.ate_m > 0 else float("nan")
            verdicts.append(OdometryVerdict(sequence=sequence, ate_percent=default.ate_percent,
                                            unmasked_fails=unmasked.fails_ate_target, gain_over_unmasked=gain))
        return tuple(verdicts)

    @property
    def meets_targets(self) -> bool | None:
        """Every sequence met the default's targets; None when they could not be judged."""
        verdicts = self.verdicts()
        return all(verdict.met for verdict in verdicts) if verdicts else None

    def mean_ate_percent(self, condition: str, group: str = "") -> float:
        """Mean ATE in % of the distance over one group's sequences (the families by default) of
        one condition (NaN if any is missing)."""
        values = [row.ate_percent for row in self.rows if row.condition == condition and row.group == group]
        return float(np.mean(values)) if values else float("nan")

    def worst_ate(self, condition: str, group: str = "") -> tuple[str, float]:
        """The sequence of one group (the families by default) and condition with the largest ATE
        in % of the distance, and that ATE (inf where it could not be computed)."""
        rows = [row for row in self.rows if row.condition == condition and row.group == group]
        if not rows:
            return "", float("nan")
        worst = max(rows, key=lambda row: np.inf if row.evaluation is None else np.nan_to_num(row.ate_percent))
        return worst.sequence, float(np.inf) if worst.evaluation is None else worst.ate_percent

    def table(self) -> tuple[tuple[str, ...], ...]:
        """Header (with the targets) and one row per sequence and condition, as strings."""
        verdicts = {verdict.sequence: verdict for verdict in self.verdicts()}
        header = ("sequence", "condition", "tracked/lost", "tracked %", "poses", "path m", "ATE RMSE m",
                  f"ATE % dist (<= {MAX_ATE_PERCENT:g})", f"RPE {RPE_DELTA_S:g}s m", "RPE %", "RPE deg", "RPE/m %",
                  f"unmasked/default ATE (>= {MIN_GAIN_OVER_UNMASKED:g} where unmasked fails)", "targets met")
        rows: list[tuple[str, ...]] = [header]
        for row in self.rows:
            evaluation = row.evaluation
            gain = met = ""
            if row.condition == DEFAULT and row.sequence in verdicts:
                verdict = verdicts[row.sequence]
                gain = f"{_number(verdict.gain_over_unmasked, 1)}x" + ("" if verdict.unmasked_fails else
                                                                       " (unmasked ok)")
                met = "yes" if verdict.met else "NO"
            counts = f"{row.tracked}/{row.lost}"
            tracked = _number(100 * row.tracked_share, 1)
            if evaluation is None:
                rows.append((row.sequence, row.condition, counts, tracked, "-", "-", "-", "-", "-", "-", "-", "-",
                             gain, met or f"({row.error})"))
                continue
            ate, rpe = evaluation.ate, evaluation.rpe
            rows.append((row.sequence, row.condition, counts, tracked, f"{ate.paired_poses}/{evaluation.true_poses}",
                         f"{ate.path_length_m:.3f}", f"{ate.rmse_m:.4f}", _number(ate.rmse_percent_of_distance, 2),
                         f"{rpe.translation_rmse_m:.4f}", _number(rpe.translation_percent, 2),
                         f"{rpe.rotation_rmse_deg:.3f}", _number(row.rpe_per_metre_percent, 2), gain, met))
        families = any(row.group == "" for row in self.rows)
        for condition in self.conditions if families else ():
            rows.append(("mean (families)", condition, "", "", "", "", "", _number(self.mean_ate_percent(condition), 2),
                         "", "", "", "", "", ""))
        for condition in self.conditions if families else ():
            sequence, ate_percent = self.worst_ate(condition)
            worst = "failed" if np.isinf(ate_percent) else _number(ate_percent, 2)
            rows.append((f"worst (families): {sequence}", condition, "", "", "", "", "", worst, "", "", "", "", "",
                         ""))
        return tuple(rows)

    def lines(self) -> tuple[str, ...]:
        """A heading, the table and the verdict."""
        width, height = self.image_size
        stress = len({row.sequence for row in self.rows if row.group})
        lines = [f"odometry: MaskStage -> FeatureStage -> OdometryStage (default parameters), "
                 f"{len(self.sequences) - stress} moving sequences of {self.seconds:g} s at 10 Hz"
                 + (f" and {stress} of the stress conditions" if stress else "") + f", {width}x{height}; "
                 f"ATE after rigid alignment without scale; RPE over {RPE_DELTA_S:g} s and over 1 m of travel "
                 f"(RPE/m, evo's --delta 1 --delta_unit m --all_pairs; none on a path under 1.1 m)",
                 *format_table(self.table())]
        if self.seconds < ODOMETRY_MIN_SECONDS:
            lines.append(f"note: sequences under {ODOMETRY_MIN_SECONDS:g} s: drift has little time to show; the "
                         f"targets are set for >= {ODOMETRY_MIN_SECONDS:g} s")
        verdict = self.meets_targets
        if verdict is not None:
            lines.append(f"targets (default, every sequence): ATE <= {MAX_ATE_PERCENT:g} % of the distance, and "
                         f">= {MIN_GAIN_OVER_UNMASKED:g}x better than unmasked where unmasked misses that: "
                         f"{'met' if verdict else 'NOT met'}")
        return tuple(lines)

    def report(self) -> dict[str, Any]:
        """JSON-ready rows, verdicts and targets."""
        return {"seconds": self.seconds, "image_size": list(self.image_size),
                "targets": {"max_ate_percent_of_distance": MAX_ATE_PERCENT,
                            "min_gain_over_unmasked_where_it_fails": MIN_GAIN_OVER_UNMASKED},
                "rows": [row.report() for row in self.rows],
                "mean_ate_percent": {condition: _json_float(self.mean_ate_percent(condition))
                                     for condition in self.conditions},
                "worst_ate_percent": {condition: _worst_report(*self.worst_ate(condition))
                                      for condition in self.conditions},
                "verdicts": [{"sequence": v.sequence, "ate_percent": _json_float(v.ate_percent),
                              "unmasked_fails": v.unmasked_fails,
                              "gain_over_unmasked": _json_float(v.gain_over_unmasked), "ate_met": v.ate_met,
                              "gain_met": v.gain_met, "met": v.met} for v in self.verdicts()],
                "met": self.meets_targets}


def _worst_report(sequence: str, ate_percent: float) -> dict[str, Any]:
    return {"sequence": sequence, "ate_percent": _json_float(ate_percent), "failed": bool(np.isinf(ate_percent))}


def _number(value: float, decimals: int) -> str:
    return "-" if np.isnan(value) else f"{value:.{decimals}f}"


def _json_float(value: float) -> float | None:
    return None if not np.isfinite(value) else float(value)
