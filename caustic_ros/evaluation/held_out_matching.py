"""The Fig. 2.7 experiment on held-out seabeds, for the paper's baseline and for the default features.

Two runs of :func:`~caustic_ros.evaluation.matching_experiment.run_matching_experiment`
on the same static sequences (one pose, frames 0.5-5 s apart, left camera):

- the paper's baseline (:class:`~caustic_ros.evaluation.matching_experiment.OpenCvMatcher`,
  SIFT, cross-checked, RANSAC F 1 px): caustic-free references, caustic frames unmasked,
  masked with the segmentation model's masks, masked with the true masks;
- the project's default features (:func:`caustic_ros.core.features.match_inliers` with the
  default :class:`~caustic_ros.core.features.FeatureConfig`) under the same conditions,
  where ``default pipeline`` is the caustic frames with the model's masks: what the
  feature stage does with the mask stage before it.

The target (the default pipeline keeps at least half the caustic-free inliers) is judged
against the same features on the references, on *correct* inliers, those the true
geometry confirms within 2 px: RANSAC on a fundamental matrix keeps 10-15 "inliers" of
any set of random matches, and with one pose twice the fundamental matrix is degenerate.
The plain inlier ratio and the ratio against the baseline's caustic-free pairs are
reported next to it.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from caustic_ros.core.features import FeatureConfig, match_inliers
from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.matching_experiment import (
    CAUSTIC,
    CAUSTIC_FREE,
    DEFAULT_PIPELINE,
    ConditionSummary,
    MIN_INLIER_RATIO,
    MODEL_MASK,
    TRUE_MASK,
    MaskPredictor,
    MatchingExperimentResult,
    OpenCvMatcher,
    PairMatcher,
    PairMatches,
    run_matching_experiment,
)
from caustic_ros.evaluation.report import format_table
from caustic_ros.evaluation.stereo_sequences import StereoSequence


@dataclasses.dataclass(frozen=True)
class FeaturePipelineMatcher:
    """:func:`~caustic_ros.core.features.match_inliers` as a :data:`PairMatcher` of the experiment.

    Attributes:
        config: the features under test (the default :class:`FeatureConfig` unless given).
    """

    config: FeatureConfig = dataclasses.field(default_factory=FeatureConfig)
    #: ``image -> (H, W) float32`` caustic gain (a light-field model's), divided out where
    #: ``config.flatten``; None leaves the images to the local normalisation.
    gain: Callable[[np.ndarray], np.ndarray] | None = None

    @property
    def name(self) -> str:
        """A label for tables, e.g. ``default features: shi_tomasi + optical_flow, RANSAC F 1 px``."""
        config = self.config
        default = "default " if config == FeatureConfig() else ""
        light = ", flattened" if config.flatten and self.gain is not None else ""
        return f"{default}features: {config.detector} + {config.tracking}{light}, RANSAC F {config.ransac_px:g} px"

    def __call__(self, image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray | None = None,
                 mask_b: np.ndarray | None = None) -> PairMatches:
        """Match ``image_a`` with ``image_b`` (``(H, W, 3) uint8`` BGR; masks ``(H, W) uint8``, 255 = caustic)."""
        gains = ((self.gain(image_a), self.gain(image_b)) if self.config.flatten and self.gain is not None
                 else (None, None))
        counted = match_inliers(image_a, image_b, mask_a, mask_b, self.config, gain_a=gains[0], gain_b=gains[1])
        # match_inliers hands back the inliers' positions only; the other matches are
        # counted, at NaN, which nothing downstream reads (only inliers are checked).
        outliers = counted.matches - counted.inliers
        missing = np.full((outliers, 2), np.nan)
        points_a = np.vstack([np.asarray(counted.points_a, np.float64).reshape(-1, 2), missing])  # (M, 2)
        points_b = np.vstack([np.asarray(counted.points_b, np.float64).reshape(-1, 2), missing])  # (M, 2)
        inliers = np.arange(counted.matches) < counted.inliers  # (M,)
        return PairMatches.create(points_a, points_b, inliers)


def cached_masks(predict: MaskPredictor, *, capacity: int = 8) -> MaskPredictor:
    """``predict`` remembering its last ``capacity`` answers by the image's bytes.

    The experiment asks for the same frame's mask once per condition that uses it; the
    segmentation is the costly part of a pair.
    """
    answers: OrderedDict[bytes, np.ndarray] = OrderedDict()

    def predict_once(image: np.ndarray) -> np.ndarray:
        key = hashlib.blake2b(np.ascontiguousarray(image).tobytes(), digest_size=16).digest() + repr(
            image.shape).encode()
        if key in answers:
            answers.move_to_end(key)
            return answers[key]
        mask = predict(image)
        answers[key] = mask
        while len(answers) > capacity:
            answers.popitem(last=False)
        return mask

    return predict_once


@dataclasses.dataclass(frozen=True)
class HeldOutMatching:
    """Both runs of the experiment on the same pairs.

    Attributes:
        baseline: the paper's SIFT matcher under the fixed conditions.
        default: the default features under the fixed conditions and the default pipeline.
        sequences: labels of the static sequences.
        separations_s: the frame separations.
    """

    baseline: MatchingExperimentResult
    default: MatchingExperimentResult
    sequences: tuple[str, ...]
    separations_s: tuple[float, ...]

    @property
    def default_pipeline(self) -> ConditionSummary:
        """Totals of the default pipeline over every pair."""
        return self.default.summary_of(DEFAULT_PIPELINE)

    @property
    def against_baseline(self) -> tuple[float, float]:
        """The default pipeline's inliers and correct inliers relative to the SIFT baseline's
        caustic-free totals (NaN when those are 0)."""
        free = self.baseline.summary_of(CAUSTIC_FREE)
        pipeline = self.default_pipeline
        return _ratio(pipeline.inliers, free.inliers), _ratio(pipeline.correct_inliers, free.correct_inliers)

    @property
    def meets_target(self) -> bool:
        """The default pipeline kept at least :data:`MIN_INLIER_RATIO` of the default features'
        caustic-free correct inliers."""
        return bool(self.default.meets_target)

    def lines(self) -> tuple[str, ...]:
        """Both tables (totals per condition and separation over the sequences), then the verdict."""
        separations = ", ".join(f"{s:g}" for s in self.separations_s)
        pipeline = self.default_pipeline
        plain, correct = self.against_baseline
        verdict = "met" if self.meets_target else "NOT met"
        return (
            f"Fig. 2.7 experiment: static rig, left camera, frame 0 against frames {separations} s later; "
            f"{len(self.sequences)} held-out sequences ({', '.join(self.sequences)}); 'correct' = within 2 px of "
            f"where the true geometry puts the point",
            f"the paper's baseline, {self.baseline.matcher}:",
            *format_table(separation_table(self.baseline)),
            f"the {self.default.matcher} ('{DEFAULT_PIPELINE}' = caustic frames with the segmentation model's masks):",
            *format_table(separation_table(self.default, target_condition=DEFAULT_PIPELINE)),
            f"target: {DEFAULT_PIPELINE} keeps >= {100 * MIN_INLIER_RATIO:g} % of the same features' caustic-free "
            f"inliers, judged on correct inliers: {_percent(pipeline.correct_inlier_ratio)} correct "
            f"({_percent(pipeline.inlier_ratio)} of plain inliers): {verdict}",
            f"against the baseline's caustic-free pairs: {DEFAULT_PIPELINE} has {_percent(plain)} of its inliers, "
            f"{_percent(correct)} of its correct inliers",
        )

    def report(self) -> dict[str, Any]:
        """Everything as JSON-ready values."""
        plain, correct = self.against_baseline
        return {"sequences": list(self.sequences), "separations_s": list(self.separations_s),
                "baseline": matching_report(self.baseline), "default": matching_report(self.default),
                "target": {"condition": DEFAULT_PIPELINE, "min_correct_inlier_ratio": MIN_INLIER_RATIO,
                           "correct_inlier_ratio": _json_float(self.default_pipeline.correct_inlier_ratio),
                           "inlier_ratio": _json_float(self.default_pipeline.inlier_ratio),
                           "judged_on": "correct inliers", "met": self.meets_target},
                "default_pipeline_vs_baseline_caustic_free": {"inlier_ratio": _json_float(plain),
                                                             "correct_inlier_ratio": _json_float(correct)}}


def separation_table(result: MatchingExperimentResult, *,
                     target_condition: str | None = None) -> tuple[tuple[str, ...], ...]:
    """Header and rows: per condition and separation the totals over the sequences, then the
    total over every pair; the target condition's rows carry the target next to the ratio."""
    header = ("condition", "apart s", "pairs", "matches", "inliers", "correct", "inliers vs free",
              "correct vs free", "target")
    rows: list[tuple[str, ...]] = [header]
    separations = sorted({row.separation_s for row in result.rows})
    for condition in result.conditions:
        for separation in [*separations, None]:
            chosen = [row for row in result.rows if row.condition == condition
                      and (separation is None or row.separation_s == separation)]
            inliers, correct = sum(r.inliers for r in chosen), sum(r.correct_inliers for r in chosen)
            free_inliers = sum(r.caustic_free_inliers for r in chosen)
            free_correct = sum(r.caustic_free_correct_inliers for r in chosen)
            target = (f">= {100 * MIN_INLIER_RATIO:g} % correct" if condition == target_condition
                      and separation is None else "")
            rows.append((condition, "all" if separation is None else f"{separation:g}", str(len(chosen)),
                         str(sum(r.matches for r in chosen)), str(inliers), str(correct),
                         _percent(_ratio(inliers, free_inliers)), _percent(_ratio(correct, free_correct)), target))
    return tuple(rows)


def matching_report(result: MatchingExperimentResult) -> dict[str, Any]:
    """One run as JSON-ready values: every pair's row and the totals per condition."""
    return {"matcher": result.matcher,
            "rows": [dataclasses.asdict(row) for row in result.rows],
            "summary": [dataclasses.asdict(summary) | {"inlier_ratio": _json_float(summary.inlier_ratio),
                                                       "correct_inlier_ratio": _json_float(
                                                           summary.correct_inlier_ratio)}
                        for summary in result.summary()]}


def run_held_out_matching(sequences: Sequence[StereoSequence], predict: MaskPredictor, *,
                          separations_s: Sequence[float],
                          features: FeatureConfig | None = None,
                          gain: Callable[[np.ndarray], np.ndarray] | None = None) -> HeldOutMatching:
    """Match every static sequence's pairs with the baseline and with the default features.

    Args:
        sequences: static sequences at least ``max(separations_s)`` long.
        predict: the segmentation model's masks (``(H, W, 3) uint8`` -> ``(H, W) uint8``, 255 = caustic);
            each frame is segmented once for both runs.
        separations_s: frame separations of the pairs.
        features: the features under test; default :class:`FeatureConfig`.
        gain: the model's caustic gain of an image, for features that divide it out.

    Raises:
        ConfigError: no sequence, a moving sequence or a separation the sequences do not reach.
    """
    if not sequences:
        msg = "the matching experiment needs at least one static sequence"
        raise ConfigError(msg)
    predict_once = cached_masks(predict)
    matcher: PairMatcher = FeaturePipelineMatcher(features or FeatureConfig(),
                                                  None if gain is None else cached_masks(gain))

    def default_pipeline(image_a: np.ndarray, image_b: np.ndarray) -> PairMatches:
        return matcher(image_a, image_b, predict_once(image_a), predict_once(image_b))

    baseline = run_matching_experiment(sequences, OpenCvMatcher(), separations_s=separations_s,
                                       mask_predictor=predict_once)
    default = run_matching_experiment(sequences, matcher, separations_s=separations_s, model_masks=False,
                                      pipelines={DEFAULT_PIPELINE: default_pipeline})
    labels = tuple(f"{sequence.family}/{sequence.seed}" for sequence in sequences)
    assert set(baseline.conditions) == {CAUSTIC_FREE, CAUSTIC, MODEL_MASK, TRUE_MASK}
    return HeldOutMatching(baseline=baseline, default=default, sequences=labels,
                           separations_s=tuple(float(s) for s in separations_s))


def _ratio(count: int, reference: int) -> float:
    return count / reference if reference else float("nan")


def _percent(share: float) -> str:
    return "-" if np.isnan(share) else f"{100 * share:.1f} %"


def _json_float(value: float) -> float | None:
    return None if np.isnan(value) else float(value)
