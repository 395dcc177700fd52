"""The paper's matching experiment (Sec. 2, Fig. 2.6-2.7): one pose, caustics seconds apart.

A camera that does not move sees the same seabed in every frame; only the caustic
network changes. Matching a frame with one taken ``0.5, 1, 2, 5`` s later therefore
measures how much the caustics alone break feature matching: the paper found 47 and 43
SIFT matches between caustic frames 5 s apart against 1044 on the caustic-free image.

Each pair of a static :class:`~caustic_ros.evaluation.stereo_sequences.StereoSequence` is
matched under several conditions:

- ``caustic-free``: the two calm-surface references (the upper bound);
- ``caustic``: the caustic frames, every pixel usable;
- ``caustic, model mask``: the caustic frames with detection kept off the pixels the
  shipped segmentation model flags (the paper's Sec. 3.2 masked matching);
- ``caustic, true mask``: the same with the ground-truth masks (what a perfect
  segmenter would allow);
- any named pipeline the caller supplies (e.g. ``default pipeline``: the project's own
  feature stage on the caustic frames).

Counts per pair: matches, RANSAC inliers and *correct* inliers, those that the true
geometry confirms (within 2 px of where the true poses put them): as the paper notes
(Sec. 2), RANSAC keeps some matches that join wrong points, and with a static camera the
fundamental matrix is degenerate, so RANSAC alone says little.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping, Sequence

import cv2
import numpy as np

from caustic_ros.errors import ConfigError, GeometryError
from caustic_ros.evaluation.feature_metrics import EPIPOLAR_THRESHOLD_PX, epipolar_errors_px
from caustic_ros.evaluation.report import format_table
from caustic_ros.evaluation.stereo_sequences import StereoSequence
from caustic_ros.synth.render import SynthFrame

#: Frame separations of the experiment, in seconds.
DEFAULT_SEPARATIONS_S = (0.5, 1.0, 2.0, 5.0)
#: The project's target: its default pipeline keeps at least half the caustic-free inliers.
#: It is judged on correct inliers: RANSAC on a fundamental matrix keeps 10-15 "inliers"
#: of any set of random matches (8 define the model, a few more fall near its lines), which
#: on a weakly textured seabed is as many as the caustic-free pair has.
MIN_INLIER_RATIO = 0.5
#: Name of the condition the target applies to.
DEFAULT_PIPELINE = "default pipeline"
CAUSTIC_FREE = "caustic-free"
CAUSTIC = "caustic"
MODEL_MASK = "caustic, model mask"
TRUE_MASK = "caustic, true mask"
#: Fewest correspondences the eight-point RANSAC needs.
_MIN_FUNDAMENTAL_MATCHES = 8


@dataclasses.dataclass(frozen=True, eq=False)
class PairMatches:
    """Matches between two images and which of them a RANSAC fundamental matrix kept.

    Attributes:
        points_a: ``(M, 2) float64`` raw pixels in the first image.
        points_b: ``(M, 2) float64`` raw pixels of the matched features in the second image.
        inliers: ``(M,) bool`` the matches consistent with the estimated geometry.
    """

    points_a: np.ndarray
    points_b: np.ndarray
    inliers: np.ndarray

    @classmethod
    def create(cls, points_a: np.ndarray, points_b: np.ndarray, inliers: np.ndarray) -> PairMatches:
        """Check shapes and copy.

        Raises:
            GeometryError: ``(M, 2)``, ``(M, 2)`` and ``(M,)`` do not agree.
        """
        a = np.array(points_a, dtype=np.float64).reshape(-1, 2)
        b = np.array(points_b, dtype=np.float64).reshape(-1, 2)
        kept = np.array(inliers, dtype=bool).reshape(-1)
        if a.shape != b.shape or kept.shape[0] != a.shape[0]:
            msg = f"matches need (M, 2), (M, 2) and (M,) arrays, got {a.shape}, {b.shape} and {kept.shape}"
            raise GeometryError(msg)
        return cls(a, b, kept)

    @classmethod
    def empty(cls) -> PairMatches:
        """No matches at all."""
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=bool))

    @property
    def matches(self) -> int:
        """Number of matches."""
        return int(self.inliers.shape[0])

    @property
    def inlier_count(self) -> int:
        """Number of RANSAC inliers."""
        return int(np.count_nonzero(self.inliers))


#: A feature function under test: ``(image_a, image_b, mask_a, mask_b) -> PairMatches``.
#: Images are ``(H, W, 3) uint8`` BGR; masks ``(H, W) uint8`` with 255 = caustic, where no
#: feature may be detected, or None to use every pixel.
PairMatcher = Callable[[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None], PairMatches]
#: A whole pipeline under test, given only the two caustic images: ``(image_a, image_b) -> PairMatches``.
PipelineMatcher = Callable[[np.ndarray, np.ndarray], PairMatches]
#: A caustic segmenter: ``(H, W, 3) uint8`` BGR -> ``(H, W) uint8`` mask, 255 = caustic.
MaskPredictor = Callable[[np.ndarray], np.ndarray]


@dataclasses.dataclass(frozen=True)
class OpenCvMatcher:
    """The paper's matching baseline: detect, match both ways, RANSAC on the fundamental matrix.

    Sec. 2 and 3.2 of the paper: SIFT (Fig. 2.7) or BRISK (Sec. 3.2) features detected only
    off the caustic mask; brute-force matching on descriptor distance kept where the
    match is mutual ("left-to-right and right-to-left"); RANSAC on the fundamental matrix
    with the distance to the epipolar line as the inlier measure.

    Attributes:
        detector: ``sift`` or ``brisk``.
        ransac_threshold_px: largest distance to the epipolar line of an inlier.
        ransac_confidence: RANSAC's confidence level.
        max_features: strongest features kept per image, 0 = all.
    """

    detector: str = "sift"
    ransac_threshold_px: float = 1.0
    ransac_confidence: float = 0.999
    max_features: int = 0

    def __post_init__(self) -> None:
        if self.detector not in ("sift", "brisk"):
            msg = f"unknown detector {self.detector!r}; choose sift or brisk"
            raise ConfigError(msg)
        if not self.ransac_threshold_px > 0.0 or not 0.0 < self.ransac_confidence < 1.0 or self.max_features < 0:
            msg = (f"need a RANSAC threshold > 0 px, a confidence in (0, 1) and max_features >= 0, got "
                   f"{self.ransac_threshold_px}, {self.ransac_confidence}, {self.max_features}")
            raise ConfigError(msg)

    @property
    def name(self) -> str:
        """A label for tables, e.g. ``SIFT, cross-checked BF, RANSAC F 1 px``."""
        return f"{self.detector.upper()}, cross-checked BF, RANSAC F {self.ransac_threshold_px:g} px"

    def _features(self, image: np.ndarray, mask: np.ndarray | None) -> tuple[list[cv2.KeyPoint], np.ndarray | None]:
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        # OpenCV detects where its mask is non-zero: the clean pixels.
        allowed = None if mask is None else np.where(mask > 0, 0, 255).astype(np.uint8)
        if self.detector == "sift":
            detector = cv2.SIFT_create(nfeatures=self.max_features)
        else:
            detector = cv2.BRISK_create()
        keypoints, descriptors = detector.detectAndCompute(gray, allowed)
        if self.detector == "brisk" and self.max_features and len(keypoints) > self.max_features:
            strongest = np.argsort([-k.response for k in keypoints])[: self.max_features]
            keypoints = [keypoints[i] for i in strongest]
            descriptors = descriptors[strongest]
        return list(keypoints), descriptors

    def __call__(self, image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray | None = None,
                 mask_b: np.ndarray | None = None) -> PairMatches:
        """Match ``image_a`` with ``image_b`` (see :data:`PairMatcher`)."""
        keypoints_a, descriptors_a = self._features(image_a, mask_a)
        keypoints_b, descriptors_b = self._features(image_b, mask_b)
        if descriptors_a is None or descriptors_b is None or not len(keypoints_a) or not len(keypoints_b):
            return PairMatches.empty()
        norm = cv2.NORM_L2 if self.detector == "sift" else cv2.NORM_HAMMING
        matches = cv2.BFMatcher(norm, crossCheck=True).match(descriptors_a, descriptors_b)
        if not matches:
            return PairMatches.empty()
        points_a = np.array([keypoints_a[m.queryIdx].pt for m in matches], dtype=np.float64)  # (M, 2)
        points_b = np.array([keypoints_b[m.trainIdx].pt for m in matches], dtype=np.float64)  # (M, 2)
        inliers = np.zeros(len(matches), dtype=bool)
        if len(matches) >= _MIN_FUNDAMENTAL_MATCHES:
            _, kept = cv2.findFundamentalMat(points_a, points_b, cv2.FM_RANSAC, self.ransac_threshold_px,
                                             self.ransac_confidence)
            if kept is not None:
                inliers = kept.reshape(-1).astype(bool)
        return PairMatches.create(points_a, points_b, inliers)


def shipped_model_masks(**mask_config: object) -> MaskPredictor:
    """A mask predictor running the mask stage as the node does, by default with the shipped model.

    The ONNX session is created on the first call, not here.

    Args:
        mask_config: fields of :class:`caustic_ros.pipeline.mask_processor.MaskConfig` to
            change from their defaults.
    """
    from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor

    processors: list[MaskProcessor] = []

    def predict(image: np.ndarray) -> np.ndarray:
        if not processors:
            processors.append(MaskProcessor(MaskConfig(**mask_config)))  # type: ignore[arg-type]
        # Frames of the experiment are photographs to the mask stage: no stream history.
        return processors[0].process(image).mask

    return predict


class _InlierRatios:
    """Inlier counts relative to the caustic-free ones, for a pair or a total (NaN when those are 0)."""

    inliers: int
    correct_inliers: int
    caustic_free_inliers: int
    caustic_free_correct_inliers: int

    @property
    def inlier_ratio(self) -> float:
        """Inliers relative to the caustic-free inliers."""
        return _ratio(self.inliers, self.caustic_free_inliers)

    @property
    def correct_inlier_ratio(self) -> float:
        """Correct inliers relative to the caustic-free correct inliers."""
        return _ratio(self.correct_inliers, self.caustic_free_correct_inliers)


@dataclasses.dataclass(frozen=True)
class MatchingRow(_InlierRatios):
    """One matched pair under one condition.

    Attributes:
        sequence: which sequence (family and seed).
        separation_s: time between the two frames.
        condition: how the pair was matched (:data:`CAUSTIC_FREE`, :data:`CAUSTIC`, ...).
        matches: mutual descriptor matches.
        inliers: of those, RANSAC inliers.
        correct_inliers: of those, within 2 px of where the true geometry puts them.
        caustic_free_inliers: inliers of the same pair's caustic-free references.
        caustic_free_correct_inliers: correct inliers of the caustic-free references.
    """

    sequence: str
    separation_s: float
    condition: str
    matches: int
    inliers: int
    correct_inliers: int
    caustic_free_inliers: int
    caustic_free_correct_inliers: int



@dataclasses.dataclass(frozen=True)
class ConditionSummary(_InlierRatios):
    """One condition over every pair of the experiment.

    Attributes:
        condition: the condition.
        pairs: pairs matched.
        matches: total matches.
        inliers: total RANSAC inliers.
        correct_inliers: total inliers confirmed by the true geometry.
        caustic_free_inliers: total inliers of the same pairs' references.
        caustic_free_correct_inliers: total correct inliers of the same pairs' references.
    """

    condition: str
    pairs: int
    matches: int
    inliers: int
    correct_inliers: int
    caustic_free_inliers: int
    caustic_free_correct_inliers: int



@dataclasses.dataclass(frozen=True)
class MatchingExperimentResult:
    """Every pair and condition of one run of :func:`run_matching_experiment`.

    Attributes:
        matcher: label of the feature function used for the fixed conditions.
        rows: one row per sequence, separation and condition.
        target_condition: the condition the :data:`MIN_INLIER_RATIO` target applies to.
    """

    matcher: str
    rows: tuple[MatchingRow, ...]
    target_condition: str = DEFAULT_PIPELINE

    @property
    def conditions(self) -> tuple[str, ...]:
        """The conditions in the order they were run."""
        return tuple(dict.fromkeys(row.condition for row in self.rows))

    def summary(self) -> tuple[ConditionSummary, ...]:
        """Totals per condition over all pairs."""
        summaries = []
        for condition in self.conditions:
            rows = [row for row in self.rows if row.condition == condition]
            summaries.append(ConditionSummary(
                condition=condition, pairs=len(rows), matches=sum(r.matches for r in rows),
                inliers=sum(r.inliers for r in rows), correct_inliers=sum(r.correct_inliers for r in rows),
                caustic_free_inliers=sum(r.caustic_free_inliers for r in rows),
                caustic_free_correct_inliers=sum(r.caustic_free_correct_inliers for r in rows)))
        return tuple(summaries)

    def summary_of(self, condition: str) -> ConditionSummary:
        """The totals of one condition.

        Raises:
            ConfigError: the condition was not run.
        """
        for summary in self.summary():
            if summary.condition == condition:
                return summary
        msg = f"condition {condition!r} was not run; run were: {', '.join(self.conditions)}"
        raise ConfigError(msg)

    @property
    def meets_target(self) -> bool | None:
        """The target condition kept at least :data:`MIN_INLIER_RATIO` of the caustic-free
        correct inliers; None when it was not run."""
        if self.target_condition not in self.conditions:
            return None
        return bool(self.summary_of(self.target_condition).correct_inlier_ratio >= MIN_INLIER_RATIO)

    def table(self) -> tuple[tuple[str, ...], ...]:
        """Header and rows per pair and condition, then one total row per condition, as strings."""
        header = ("sequence", "apart s", "condition", "matches", "inliers", "correct", "inliers vs free",
                  "correct vs free")
        rows = [(row.sequence, f"{row.separation_s:g}", row.condition, str(row.matches), str(row.inliers),
                 str(row.correct_inliers), _percent(row.inlier_ratio), _percent(row.correct_inlier_ratio))
                for row in self.rows]
        totals = [("all", "", summary.condition, str(summary.matches), str(summary.inliers),
                   str(summary.correct_inliers), _percent(summary.inlier_ratio),
                   _percent(summary.correct_inlier_ratio)) for summary in self.summary()]
        return (header, *rows, *totals)

    def lines(self) -> tuple[str, ...]:
        """The table as aligned text, with the matcher first and the target verdict last."""
        lines = [f"matcher: {self.matcher}", *format_table(self.table())]
        verdict = self.meets_target
        if verdict is not None:
            ratio = self.summary_of(self.target_condition).correct_inlier_ratio
            lines.append(f"target: {self.target_condition} keeps >= {100 * MIN_INLIER_RATIO:g} % of the caustic-free "
                         f"correct inliers (got {_percent(ratio)}): {'met' if verdict else 'NOT met'}")
        return tuple(lines)


def _correct(matches: PairMatches, frame_a: SynthFrame, frame_b: SynthFrame, sequence: StereoSequence) -> int:
    if not matches.inlier_count:
        return 0
    errors = epipolar_errors_px(matches.points_a[matches.inliers], matches.points_b[matches.inliers], frame_a.pose,
                                frame_b.pose, sequence.left_camera)
    return int(np.count_nonzero(errors <= EPIPOLAR_THRESHOLD_PX))


def _sequence_label(sequence: StereoSequence) -> str:
    width, height = sequence.rig.left.width, sequence.rig.left.height
    return f"{sequence.family}/{sequence.seed} {width}x{height}"


def run_matching_experiment(sequences: Iterable[StereoSequence], matcher: PairMatcher, *,
                            separations_s: Sequence[float] = DEFAULT_SEPARATIONS_S,
                            pipelines: Mapping[str, PipelineMatcher] | None = None,
                            mask_predictor: MaskPredictor | None = None, model_masks: bool = True,
                            true_masks: bool = True, matcher_name: str | None = None) -> MatchingExperimentResult:
    """Match frame 0 of each static sequence with the frames ``separations_s`` later (left camera).

    Args:
        sequences: static sequences (``static=True``) at least ``max(separations_s)`` long.
        matcher: the feature function of the fixed conditions, e.g. :class:`OpenCvMatcher`.
        separations_s: time between the two frames of a pair.
        pipelines: extra conditions by name, each given only the caustic images; name one
            :data:`DEFAULT_PIPELINE` for the target verdict.
        mask_predictor: the segmenter of the ``caustic, model mask`` condition; default
            :func:`shipped_model_masks`.
        model_masks: run the ``caustic, model mask`` condition.
        true_masks: run the ``caustic, true mask`` condition.
        matcher_name: label of ``matcher`` in the result (default: its ``name`` attribute
            or its repr).

    Returns:
        Rows per sequence, separation and condition.

    Raises:
        ConfigError: a moving sequence, a separation that is not positive or that the
            sequence does not reach, or a pipeline named like a fixed condition.
    """
    pipelines = dict(pipelines or {})
    clashes = set(pipelines) & {CAUSTIC_FREE, CAUSTIC, MODEL_MASK, TRUE_MASK}
    if clashes:
        msg = f"pipeline names {sorted(clashes)} clash with the fixed conditions"
        raise ConfigError(msg)
    if not separations_s or any(not separation > 0.0 for separation in separations_s):
        msg = f"frame separations must be > 0 s, got {list(separations_s)}"
        raise ConfigError(msg)
    predict = (mask_predictor or shipped_model_masks()) if model_masks else None
    rows: list[MatchingRow] = []
    for sequence in sequences:
        if not sequence.static:
            msg = f"the matching experiment needs a static sequence; {_sequence_label(sequence)} moves"
            raise ConfigError(msg)
        indices = [sequence.index_at(separation) for separation in separations_s]
        label = _sequence_label(sequence)
        first = sequence.left_frame(0)
        first_mask = predict(first.image) if predict else None
        for separation, index in zip(separations_s, indices):
            later = sequence.left_frame(index)
            outcomes: dict[str, PairMatches] = {
                CAUSTIC_FREE: matcher(first.reference, later.reference, None, None),
                CAUSTIC: matcher(first.image, later.image, None, None),
            }
            if predict is not None:
                outcomes[MODEL_MASK] = matcher(first.image, later.image, first_mask, predict(later.image))
            if true_masks:
                outcomes[TRUE_MASK] = matcher(first.image, later.image, first.mask, later.mask)
            for name, pipeline in pipelines.items():
                outcomes[name] = pipeline(first.image, later.image)
            correct = {condition: _correct(matches, first, later, sequence) for condition, matches in outcomes.items()}
            for condition, matches in outcomes.items():
                rows.append(MatchingRow(sequence=label, separation_s=float(separation), condition=condition,
                                        matches=matches.matches, inliers=matches.inlier_count,
                                        correct_inliers=correct[condition],
                                        caustic_free_inliers=outcomes[CAUSTIC_FREE].inlier_count,
                                        caustic_free_correct_inliers=correct[CAUSTIC_FREE]))
    name = matcher_name or str(getattr(matcher, "name", repr(matcher)))
    return MatchingExperimentResult(matcher=name, rows=tuple(rows))


def _ratio(count: int, reference: int) -> float:
    return count / reference if reference else float("nan")


def _percent(share: float) -> str:
    return "-" if np.isnan(share) else f"{100 * share:.1f} %"
