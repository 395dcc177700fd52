"""Quality of the feature stage's published features on rendered sequences, pooled per family.

The features of every processed pair (the features stage's
:class:`~caustic_ros.pipeline.feature_stage.StereoFeatureSet`) are scored against the
ground truth with :class:`~caustic_ros.evaluation.feature_metrics.FeatureScorer`, one
scorer per family, condition and camera, over all of that family's sequences (and one more
over every family). The figures of a row are the *published* ones: the left camera's
tracked features and their right-image matches, which the message carries as camera 0 and
camera 1. Targets (:mod:`caustic_ros.evaluation.feature_metrics`):

- features on true caustic pixels, both cameras: at most 2 %;
- frame-to-frame tracks (one id in consecutive frames of one camera) whose epipolar error
  under the true pose exceeds 2 px, both cameras: at most 5 %;
- median features per frame of the tracker (the left camera; the right camera's are its
  stereo matches): at least 150 at 640x480, scaled with the pixel count;
- mean track length in frames, left camera: reported.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from caustic_ros.core.camera_model import CameraModel
from caustic_ros.evaluation.feature_metrics import (
    EPIPOLAR_THRESHOLD_PX,
    MAX_CAUSTIC_SHARE,
    MAX_EPIPOLAR_OUTLIER_SHARE,
    FeatureEvaluation,
    FeatureScorer,
    FrameFeatures,
    min_median_features,
)
from caustic_ros.evaluation.report import format_table
from caustic_ros.evaluation.stage_runs import CONDITIONS, DEFAULT
from caustic_ros.evaluation.stereo_sequences import StereoSample
from caustic_ros.pipeline.feature_stage import StereoFeatureSet
from caustic_ros.synth.render import SynthFrame

#: The row that pools every family.
ALL_FAMILIES = "all"
# Each sequence's ids and stamps are moved past every earlier sequence's, so that one
# scorer can take several sequences and no track joins two of them.
_ID_STRIDE = 1 << 40
_STAMP_STRIDE_S = 1e6


class PooledFeatureScorer:
    """One camera's features over several sequences, scored as one stream.

    Args:
        camera: calibration of the camera (the same rig for every sequence).
        name: label of the result.
    """

    def __init__(self, camera: CameraModel, *, name: str) -> None:
        self.scorer = FeatureScorer(camera, name=name)
        self._sequence = -1

    def start_sequence(self) -> None:
        """The features that follow belong to a new sequence."""
        self._sequence += 1

    def add(self, stamp_s: float, points: np.ndarray, ids: np.ndarray, frame: SynthFrame) -> None:
        """Score one frame's features.

        Args:
            stamp_s: the frame's stamp within its sequence.
            points: ``(N, 2) float64`` raw pixels.
            ids: ``(N,) int64`` feature ids within the sequence.
            frame: the frame's ground truth (mask, pose).
        """
        sequence = max(self._sequence, 0)
        shifted = np.asarray(ids, dtype=np.int64) + sequence * _ID_STRIDE
        self.scorer.add(FrameFeatures.create(stamp_s + sequence * _STAMP_STRIDE_S, points, shifted), frame)

    def result(self) -> FeatureEvaluation:
        """The evaluation of everything added so far."""
        return self.scorer.result()


@dataclasses.dataclass(frozen=True)
class FeatureQualityRow:
    """The published features of one family (or all) under one condition.

    Attributes:
        family: the seabed family, or :data:`ALL_FAMILIES`.
        condition: one of :data:`~caustic_ros.evaluation.stage_runs.CONDITIONS`.
        left: the left camera's (the tracker's) features.
        right: the right camera's (the stereo matches').
    """

    family: str
    condition: str
    left: FeatureEvaluation
    right: FeatureEvaluation

    @property
    def caustic_share(self) -> float:
        """Share of published features (both cameras) on true caustic pixels; NaN without features."""
        features = self.left.features + self.right.features
        return (self.left.on_caustic + self.right.on_caustic) / features if features else float("nan")

    @property
    def epipolar_outlier_share(self) -> float:
        """Share of both cameras' frame-to-frame tracks over the epipolar threshold; NaN without tracks."""
        tracks = self.left.tracks + self.right.tracks
        return (self.left.epipolar_outliers + self.right.epipolar_outliers) / tracks if tracks else float("nan")

    @property
    def median_features_per_frame(self) -> float:
        """The tracker's median features per frame (left camera)."""
        return self.left.median_features_per_frame

    @property
    def min_median_features(self) -> float:
        """The features-per-frame target at this image size."""
        return min_median_features(*self.left.image_size)

    def targets_met(self) -> dict[str, bool]:
        """Each target's verdict (NaN shares count as not met)."""
        return {"caustic_share": bool(self.caustic_share <= MAX_CAUSTIC_SHARE),
                "epipolar_outlier_share": bool(self.epipolar_outlier_share <= MAX_EPIPOLAR_OUTLIER_SHARE),
                "median_features_per_frame": bool(self.median_features_per_frame >= self.min_median_features)}

    @property
    def meets_targets(self) -> bool:
        """Every target met."""
        return all(self.targets_met().values())

    def report(self) -> dict[str, Any]:
        """JSON-ready figures, per camera too."""
        def camera(evaluation: FeatureEvaluation) -> dict[str, Any]:
            values = dataclasses.asdict(evaluation)
            values["image_size"] = list(evaluation.image_size)
            values["caustic_share"] = _json_float(evaluation.caustic_share)
            values["epipolar_outlier_share"] = _json_float(evaluation.epipolar_outlier_share)
            return {key: _json_float(value) if isinstance(value, float) else value for key, value in values.items()}

        return {"family": self.family, "condition": self.condition,
                "caustic_share": _json_float(self.caustic_share),
                "epipolar_outlier_share": _json_float(self.epipolar_outlier_share),
                "median_features_per_frame": self.median_features_per_frame,
                "mean_track_length": _json_float(self.left.mean_track_length),
                "targets_met": self.targets_met(), "left": camera(self.left), "right": camera(self.right)}


@dataclasses.dataclass(frozen=True)
class FeatureQualityResult:
    """Feature quality per family and condition.

    Attributes:
        rows: per family (then :data:`ALL_FAMILIES`, then each stress condition) and condition.
        image_size: ``(width, height)`` of the frames.
        sequences: labels of the sequences scored.
        seconds: duration of each family's sequence.
        stress: the stress conditions among the rows' families, kept out of :data:`ALL_FAMILIES`.
    """

    rows: tuple[FeatureQualityRow, ...]
    image_size: tuple[int, int]
    sequences: tuple[str, ...]
    seconds: float
    stress: tuple[str, ...] = ()

    def row(self, family: str, condition: str) -> FeatureQualityRow:
        """The row of one family (or :data:`ALL_FAMILIES`) and condition.

        Raises:
            KeyError: no such row.
        """
        for row in self.rows:
            if row.family == family and row.condition == condition:
                return row
        raise KeyError((family, condition))

    @property
    def meets_targets(self) -> bool | None:
        """The default condition over every family met every target; None when it was not run."""
        try:
            return self.row(ALL_FAMILIES, DEFAULT).meets_targets
        except KeyError:
            return None

    def table(self) -> tuple[tuple[str, ...], ...]:
        """Header (with the targets) and one row per family and condition, as strings."""
        minimum = min_median_features(*self.image_size)
        header = ("family", "condition", "frames", f"on caustic (<= {100 * MAX_CAUSTIC_SHARE:g} %)",
                  f"epipolar > {EPIPOLAR_THRESHOLD_PX:g} px (<= {100 * MAX_EPIPOLAR_OUTLIER_SHARE:g} %)",
                  "median epipolar px", f"features/frame (>= {minimum:.0f})", "mean track frames",
                  "targets met")
        rows: list[tuple[str, ...]] = [header]
        for row in self.rows:
            met = row.targets_met()
            verdict = "yes" if all(met.values()) else "NO: " + ", ".join(
                {"caustic_share": "caustic", "epipolar_outlier_share": "epipolar",
                 "median_features_per_frame": "count"}[name] for name, ok in met.items() if not ok)
            family = f"{row.family} (stress)" if row.family in self.stress else row.family
            rows.append((family, row.condition, str(row.left.frames), _percent(row.caustic_share),
                         _percent(row.epipolar_outlier_share), _number(row.left.epipolar_error_median_px),
                         f"{row.median_features_per_frame:g}", _number(row.left.mean_track_length),
                         verdict if row.condition == DEFAULT else ""))
        return tuple(rows)

    def lines(self) -> tuple[str, ...]:
        """A heading, the table and the verdict."""
        width, height = self.image_size
        verdict = self.meets_targets
        stressed = [row for row in self.rows if row.family in self.stress and row.condition == DEFAULT]
        lines = [f"feature quality: MaskStage -> FeatureStage, {len(self.sequences)} moving sequences of "
                 f"{self.seconds:g} s at 10 Hz" + (" (the stress conditions' of their own lengths)" if stressed else "")
                 + f", {width}x{height}; shares over both cameras' published features, "
                 f"counts and track lengths of the left camera's tracker; the caustic-free row's caustic share "
                 f"is against the caustic frame's true mask, what features placed without regard to caustics hit",
                 *format_table(self.table())]
        if verdict is not None:
            lines.append(f"targets (default, every family): {'met' if verdict else 'NOT met'}")
        if stressed:
            met = sum(row.meets_targets for row in stressed)
            lines.append(f"targets (default, stress conditions): met on {met} of {len(stressed)}")
        return tuple(lines)

    def report(self) -> dict[str, Any]:
        """JSON-ready rows, targets and verdict."""
        return {"image_size": list(self.image_size), "sequences": list(self.sequences), "seconds": self.seconds,
                "stress": list(self.stress),
                "targets": {"max_caustic_share": MAX_CAUSTIC_SHARE,
                            "max_epipolar_outlier_share": MAX_EPIPOLAR_OUTLIER_SHARE,
                            "epipolar_threshold_px": EPIPOLAR_THRESHOLD_PX,
                            "min_median_features_per_frame": min_median_features(*self.image_size)},
                "rows": [row.report() for row in self.rows], "met": self.meets_targets}


class FeatureQualityCollector:
    """Takes each pair's features from :func:`~caustic_ros.evaluation.stage_runs.run_stages_on_sequence`
    (as its ``on_features``) and pools them per family and condition; the families' sequences
    also into :data:`ALL_FAMILIES`, a stress condition's into its own row only."""

    def __init__(self) -> None:
        self._scorers: dict[tuple[str, str, str], PooledFeatureScorer] = {}
        self._sequences: list[str] = []
        self._size: tuple[int, int] | None = None
        self._seconds = 0.0
        self._left: CameraModel | None = None
        self._right: CameraModel | None = None
        self._family = ""
        self._pooled = True
        self._stress: list[str] = []

    def start_sequence(self, label: str, family: str, left: CameraModel, right: CameraModel, seconds: float, *,
                       stress: bool = False) -> None:
        """The pairs that follow are of a new sequence of ``family`` (or of the stress condition
        of that name: ``stress``, kept out of :data:`ALL_FAMILIES`)."""
        self._sequences.append(label)
        self._family, self._left, self._right = family, left, right
        self._size = (left.width, left.height)
        self._pooled = not stress
        if stress:
            self._stress.append(family)
        else:
            self._seconds = seconds
        for (scored_family, _, _), scorer in self._scorers.items():
            if scored_family == family or (scored_family == ALL_FAMILIES and self._pooled):
                scorer.start_sequence()

    def __call__(self, condition: str, sample: StereoSample, features: StereoFeatureSet) -> None:
        """Score one processed pair's features."""
        matched = np.isfinite(features.right_uv[:, 0])
        for family in (self._family, ALL_FAMILIES) if self._pooled else (self._family,):
            left = self._scorer(family, condition, "left")
            left.add(sample.stamp_s, features.left_uv, features.ids, sample.left)
            right = self._scorer(family, condition, "right")
            right.add(sample.stamp_s, features.right_uv[matched], features.ids[matched], sample.right)

    def _scorer(self, family: str, condition: str, camera: str) -> PooledFeatureScorer:
        key = (family, condition, camera)
        if key not in self._scorers:
            model = self._left if camera == "left" else self._right
            assert model is not None
            scorer = PooledFeatureScorer(model, name=f"{family} {condition} {camera}")
            scorer.start_sequence()
            self._scorers[key] = scorer
        return self._scorers[key]

    def result(self) -> FeatureQualityResult:
        """Rows per family in the order first seen, then every family pooled, then each stress
        condition; conditions in table order."""
        stress = list(dict.fromkeys(self._stress))
        families = list(dict.fromkeys(family for family, _, _ in self._scorers
                                      if family != ALL_FAMILIES and family not in stress))
        rows = []
        for family in [*families, ALL_FAMILIES, *stress]:
            for condition in CONDITIONS:
                if (family, condition, "left") in self._scorers:
                    rows.append(FeatureQualityRow(family=family, condition=condition,
                                                  left=self._scorers[(family, condition, "left")].result(),
                                                  right=self._scorers[(family, condition, "right")].result()))
        return FeatureQualityResult(rows=tuple(rows), image_size=self._size or (0, 0),
                                    sequences=tuple(self._sequences), seconds=self._seconds,
                                    stress=tuple(stress))


def _percent(share: float) -> str:
    return "-" if np.isnan(share) else f"{100 * share:.2f} %"


def _number(value: float) -> str:
    return "-" if np.isnan(value) else f"{value:.2f}"


def _json_float(value: float) -> float | None:
    return None if np.isnan(value) else float(value)
