"""Stereo matching over the working range: a rendered sweep of altitude through the real stages.

A close survey (ROV photogrammetry flies at 0.5-1.5 m) sees the seabed at disparities of
100 px and more with a 12 cm baseline at 640x480; a matcher that searches a fixed range of
disparities loses its landmarks there. At each altitude of :data:`SWEEP_ALTITUDES_M`, for
each family, a short lane (:data:`DEFAULT_FRAMES` frames at 10 Hz) is rendered over a seabed
of the family as sharp as the image at that altitude (the dive planned by
:func:`~caustic_ros.synth.paths.plan_dive`: water 0.3-0.9 m deeper, every rock cleared by
0.15 m), and goes through the shipped stages as the replay runs them: the mask stage, then
:class:`~caustic_ros.pipeline.feature_stage.FeatureStage` (whatever stereo matching it holds).

Per altitude, pooled over the families and frames:

- the true median disparity of the left features: ``fx * baseline / depth`` with the
  rendered depth (the rectified disparity of a parallel rig with identical cameras);
- the share of left features matched in the right image (target: at least
  :data:`MIN_MATCHED_SHARE` at every altitude), and its lowest frame;
- the share of matches more than :data:`MATCH_ERROR_PX` off the true correspondence (the
  left pixel carried into the right image by the rendered depth and the true poses).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import cv2
import numpy as np

from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.feature_metrics import transfer_points
from caustic_ros.evaluation.report import format_table
from caustic_ros.evaluation.stage_runs import DEFAULT, run_stages_on_sequence
from caustic_ros.evaluation.stereo_sequences import DEFAULT_BASELINE_M, StereoSample, stereo_sequence
from caustic_ros.pipeline.feature_stage import StereoFeatureSet
from caustic_ros.pipeline.stage import MaskStage

#: Camera heights of the sweep, metres above the mean seabed.
SWEEP_ALTITUDES_M: tuple[float, ...] = (0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
#: Stereo pairs per altitude and family.
DEFAULT_FRAMES = 5
#: Least share of left features matched in the right image, at every altitude.
MIN_MATCHED_SHARE = 0.70
#: A match further than this from the true correspondence is wrong.
MATCH_ERROR_PX = 1.0
# A slow glide: the tracker sees frames a few pixels apart, as at any survey speed at 10 Hz.
_SWEEP_SPEED_MPS = 0.1


@dataclasses.dataclass
class _Tally:
    features: int = 0
    matched: int = 0
    wrong: int = 0
    frames: int = 0
    disparities: list[np.ndarray] = dataclasses.field(default_factory=list)
    heights: list[float] = dataclasses.field(default_factory=list)
    frame_shares: list[float] = dataclasses.field(default_factory=list)

    def add(self, sample: StereoSample, features: StereoFeatureSet, baseline_m: float, camera: Any) -> None:
        left_uv, right_uv = features.left_uv, features.right_uv
        matched = np.isfinite(right_uv[:, 0])
        self.frames += 1
        self.heights.append(float(sample.left.pose[2, 3]))
        if not left_uv.shape[0]:
            return
        self.frame_shares.append(float(matched.mean()))
        depth = cv2.remap(sample.left.depth, left_uv[:, 0].astype(np.float32).reshape(-1, 1),
                          left_uv[:, 1].astype(np.float32).reshape(-1, 1), cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan).reshape(-1)
        self.disparities.append(camera.K[0, 0] * baseline_m / depth[np.isfinite(depth) & (depth > 0)])
        if matched.any():
            truth = transfer_points(left_uv[matched], sample.left.depth, sample.left.pose, sample.right.pose, camera)
            errors = np.linalg.norm(right_uv[matched] - truth, axis=1)
            self.wrong += int(np.count_nonzero(~(errors <= MATCH_ERROR_PX)))
        self.features += int(left_uv.shape[0])
        self.matched += int(matched.sum())


@dataclasses.dataclass(frozen=True)
class SweepRow:
    """Stereo matching at one altitude (one family, or every family pooled).

    Attributes:
        altitude_m: the altitude asked for.
        family: the family, or ``all``.
        flown_altitude_m: the camera's mean height above the mean seabed (raised over rock).
        frames: stereo pairs scored.
        features: left features over those pairs.
        matched: of those, matched in the right image.
        wrong: of the matches, those more than :data:`MATCH_ERROR_PX` off the truth.
        median_disparity_px: the true median disparity of the left features.
        max_disparity_px: the 99th percentile of it.
        lowest_frame_share: the lowest share of matched left features in a frame with features.
    """

    altitude_m: float
    family: str
    flown_altitude_m: float
    frames: int
    features: int
    matched: int
    wrong: int
    median_disparity_px: float
    max_disparity_px: float
    lowest_frame_share: float

    @property
    def matched_share(self) -> float:
        """Share of left features matched in the right image; NaN without features."""
        return self.matched / self.features if self.features else float("nan")

    @property
    def wrong_share(self) -> float:
        """Share of matches off the truth by more than :data:`MATCH_ERROR_PX`; NaN without matches."""
        return self.wrong / self.matched if self.matched else float("nan")

    @property
    def meets_target(self) -> bool:
        return bool(self.matched_share >= MIN_MATCHED_SHARE)

    def report(self) -> dict[str, Any]:
        values = dataclasses.asdict(self)
        values.update(matched_share=_json_float(self.matched_share), wrong_share=_json_float(self.wrong_share),
                      meets_target=self.meets_target)
        return {key: _json_float(value) if isinstance(value, float) else value for key, value in values.items()}


def _row(altitude_m: float, family: str, tallies: Sequence[_Tally]) -> SweepRow:
    disparities = np.concatenate([d for tally in tallies for d in tally.disparities] or [np.zeros(0)])
    heights = [h for tally in tallies for h in tally.heights]
    shares = [s for tally in tallies for s in tally.frame_shares]
    return SweepRow(altitude_m=altitude_m, family=family,
                    flown_altitude_m=float(np.mean(heights)) if heights else float("nan"),
                    frames=sum(t.frames for t in tallies), features=sum(t.features for t in tallies),
                    matched=sum(t.matched for t in tallies), wrong=sum(t.wrong for t in tallies),
                    median_disparity_px=float(np.median(disparities)) if disparities.size else float("nan"),
                    max_disparity_px=float(np.percentile(disparities, 99)) if disparities.size else float("nan"),
                    lowest_frame_share=min(shares) if shares else float("nan"))


@dataclasses.dataclass(frozen=True)
class StereoSweepResult:
    """The sweep: per altitude pooled over the families, and per family.

    Attributes:
        rows: per altitude, every family pooled (``all``).
        family_rows: per altitude and family.
        families: the families swept.
        image_size: ``(width, height)`` of the frames.
        baseline_m: the rig's baseline.
        frames: pairs per altitude and family.
    """

    rows: tuple[SweepRow, ...]
    family_rows: tuple[SweepRow, ...]
    families: tuple[str, ...]
    image_size: tuple[int, int]
    baseline_m: float
    frames: int

    @property
    def meets_target(self) -> bool:
        """At least :data:`MIN_MATCHED_SHARE` matched at every altitude."""
        return all(row.meets_target for row in self.rows)

    def table(self) -> tuple[tuple[str, ...], ...]:
        header = ("altitude m", "flown m", "true median disparity px", "99th pct px", "left features",
                  f"matched in right (>= {100 * MIN_MATCHED_SHARE:g} %)", "lowest frame",
                  f"matches > {MATCH_ERROR_PX:g} px off", "per family matched", "met")
        rows: list[tuple[str, ...]] = [header]
        for row in self.rows:
            per_family = ", ".join(f"{r.family} {_percent(r.matched_share)}" for r in self.family_rows
                                   if r.altitude_m == row.altitude_m)
            rows.append((f"{row.altitude_m:g}", f"{row.flown_altitude_m:.2f}", f"{row.median_disparity_px:.1f}",
                         f"{row.max_disparity_px:.1f}", str(row.features), _percent(row.matched_share),
                         _percent(row.lowest_frame_share), _percent(row.wrong_share), per_family,
                         "yes" if row.meets_target else "NO"))
        return tuple(rows)

    def lines(self) -> tuple[str, ...]:
        width, height = self.image_size
        return (f"stereo altitude sweep: MaskStage -> FeatureStage on {', '.join(self.families)}, {self.frames} "
                f"pairs per altitude and family at 10 Hz, {width}x{height}, baseline {100 * self.baseline_m:g} cm; "
                f"true disparity from the rendered depth, a match is off when it lies more than "
                f"{MATCH_ERROR_PX:g} px from the true correspondence",
                *format_table(self.table()),
                f"target (>= {100 * MIN_MATCHED_SHARE:g} % matched at every altitude): "
                f"{'met' if self.meets_target else 'NOT met'}")

    def report(self) -> dict[str, Any]:
        return {"families": list(self.families), "image_size": list(self.image_size), "baseline_m": self.baseline_m,
                "frames": self.frames, "targets": {"min_matched_share": MIN_MATCHED_SHARE,
                                                   "match_error_px": MATCH_ERROR_PX},
                "rows": [row.report() for row in self.rows], "family_rows": [row.report() for row in self.family_rows],
                "met": self.meets_target}


def run_stereo_sweep(families: Sequence[str], mask_stage: MaskStage, *,
                     altitudes_m: Sequence[float] = SWEEP_ALTITUDES_M, frames: int = DEFAULT_FRAMES, seed: int = 0,
                     size: tuple[int, int] = (640, 480), baseline_m: float = DEFAULT_BASELINE_M,
                     stage_factory: Any = None,
                     announce: Callable[[str], None] | None = None) -> StereoSweepResult:
    """Render the sweep and measure the stereo matching of the feature stage at every altitude.

    Args:
        families: seabed families swept.
        mask_stage: the mask stage whose masks the features avoid (the shipped model's).
        altitudes_m: the altitudes.
        frames: stereo pairs per altitude and family (at least 1).
        seed: seed of each family's scenes (the same at every altitude).
        size: ``(width, height)`` of the frames.
        baseline_m: the rig's baseline.
        stage_factory: the stereo stages; default the replay's masks and features with their
            default parameters.
        announce: called with a line after each altitude (progress), or None.

    Raises:
        ConfigError: no family or altitude, or fewer than 1 frame.
    """
    from caustic_ros.pipeline.stage_registry import stereo_stage_factory

    if not families or not altitudes_m or frames < 1:
        msg = f"a sweep needs families, altitudes and >= 1 frame, got {list(families)}, {list(altitudes_m)}, {frames}"
        raise ConfigError(msg)
    factory = stage_factory or stereo_stage_factory(("masks", "features"))
    rows, family_rows = [], []
    for altitude in altitudes_m:
        tallies = []
        for family in families:
            sequence = stereo_sequence(family, seconds=(frames - 1) / 10.0, seed=seed, size=size,
                                       speed_mps=_SWEEP_SPEED_MPS, baseline_m=baseline_m, path="lane",
                                       altitudes_m=(altitude,))
            tally = _Tally()
            camera = sequence.left_camera

            def score(condition: str, sample: StereoSample, features: StereoFeatureSet, *, into: _Tally = tally,
                      model: Any = camera) -> None:
                into.add(sample, features, baseline_m, model)

            run_stages_on_sequence(sequence, mask_stage=mask_stage, conditions=(DEFAULT,), stage_factory=factory,
                                   on_features=score)
            tallies.append(tally)
            family_rows.append(_row(altitude, family, [tally]))
        rows.append(_row(altitude, "all", tallies))
        if announce is not None:
            announce(f"stereo sweep at {altitude:g} m: {_percent(rows[-1].matched_share)} matched")
    return StereoSweepResult(rows=tuple(rows), family_rows=tuple(family_rows), families=tuple(families),
                             image_size=size, baseline_m=baseline_m, frames=frames)


def _percent(share: float) -> str:
    return "-" if np.isnan(share) else f"{100 * share:.1f} %"


def _json_float(value: float) -> float | None:
    return None if np.isnan(value) else float(value)
