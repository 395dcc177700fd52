"""What ``caustic-ros eval --correction`` measures: the keyframe corrector on held-out seabeds.

Sequences are rendered at 10 Hz from the seabed families the segmentation model's metadata
says it never saw (seagrass and boulders for the shipped model,
:func:`~caustic_ros.evaluation.families.shipped_model_held_out_families`); no setting of
:mod:`caustic_ros.core.correction` was tuned on them. In every sequence the target is the
left frame at ``target_index`` (2.0 s) and its sources are earlier keyframes of the rig,
in the order they are tried: the left and right frames 0.5 s before, then the left and
right frames 1.0 s before (the other camera at another moment counts as a keyframe), each
with its camera model and true pose, as the odometry would give them.

Figures per keyframe, against the caustic-free reference of the same pose:

- residual: share of true caustic pixels (ground-truth mask) whose luminance is still over
  :data:`RESIDUAL_RATIO` times the reference's (target at most :data:`MAX_RESIDUAL`);
- fidelity: Pearson correlation of band-passed luminance (Gaussian sigma 1 minus sigma 4)
  between the output and the reference inside the true caustic area: whether replaced
  pixels carry the seabed's texture (target at least :data:`MIN_FIDELITY` and above the
  uncorrected frame's);
- untouched: share of true non-caustic pixels bit-identical to the input (target at least
  :data:`MIN_UNTOUCHED`).

Conditions (:data:`DEFAULT_CONDITIONS`): uncorrected; the model's masks (the mask stage's
defaults) and the true masks, each with the corrector's defaults, with the mask widened by
:data:`MARGIN_TRIED_PX`, and with neither margin nor evidence test (``min_brightening`` 0:
the paper's method);
and, with the model's masks, the ablations of the paper's Fig. 7.9: uncalibrated (no
cameras, no poses), no colour transfer, no disparity, a single source.

Beyond the table: a Table-3-style Structure-from-Motion row (left keyframes 0.5 s apart as
references, uncorrected, and corrected each from its neighbours in the set with the model's
masks; :mod:`caustic_ros.evaluation.reconstruction`), the time of one corrected keyframe
with one source per image size (:func:`time_correction`, also ``caustic-ros bench``), and
contact sheets input | mask | corrected | reference (:func:`write_sheets`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from caustic_ros.core.correction import CorrectionConfig, CorrectionResult, Keyframe, correct_keyframe
from caustic_ros.core.metrics import BAND_SIGMAS_PX, band_pass_correlation
from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.mask_evaluation import EVAL_SEED_BASE
from caustic_ros.evaluation.report import format_table
from caustic_ros.evaluation.stereo_sequences import DEFAULT_SEABED_TEXELS, stereo_sequence

if TYPE_CHECKING:
    from caustic_ros.core.camera_model import CameraModel
    from caustic_ros.evaluation.reconstruction import ReconstructionSummary
    from caustic_ros.evaluation.stereo_sequences import StereoSequence
    from caustic_ros.synth.render import SynthFrame

#: A true caustic pixel is still lit when its luminance exceeds this times the reference's.
RESIDUAL_RATIO = 1.25
#: Targets of the default condition (the model's masks, the corrector's defaults).
MAX_RESIDUAL = 0.05
MIN_FIDELITY = 0.8
MIN_UNTOUCHED = 0.995
#: Seconds per corrected keyframe with one source at 640x480; other sizes scale with the pixels.
MAX_SECONDS_640X480 = 0.5
#: Scales of the band pass of the fidelity, pixels.
#: The row that pools every family.
ALL_FAMILIES = "all"
#: Default setting: the target 2 s into the sequence, sources 0.5 s and 1 s before it.
DEFAULT_TARGET_INDEX = 20
DEFAULT_SOURCE_OFFSETS = (5, 10)
DEFAULT_SIZE = (640, 480)
DEFAULT_TIMING_SIZES = ((640, 480), (1280, 960))
#: Keyframes of the Structure-from-Motion set, spaced by the first source offset.
DEFAULT_SFM_KEYFRAMES = 5
PREDICTED = "predicted"
TRUTH = "truth"


# ---------------------------------------------------------------- metrics


def luminance(image: np.ndarray) -> np.ndarray:
    """``(H, W) float32`` luminance of a BGR or grey uint8 image."""
    values = np.asarray(image).astype(np.float32)
    return values if values.ndim == 2 else cv2.cvtColor(values, cv2.COLOR_BGR2GRAY)


def residual_share(output: np.ndarray, reference: np.ndarray, truth: np.ndarray) -> float:
    """Share of true caustic pixels (``truth > 0``) whose luminance is over :data:`RESIDUAL_RATIO`
    times the reference's; NaN without caustic pixels."""
    caustic = np.asarray(truth) > 0
    if not caustic.any():
        return math.nan
    return float(np.mean(luminance(output)[caustic] > RESIDUAL_RATIO * luminance(reference)[caustic]))


def fidelity(output: np.ndarray, reference: np.ndarray, truth: np.ndarray) -> float:
    """Pearson correlation of band-passed luminance of ``output`` and ``reference`` over the true
    caustic pixels (:func:`~caustic_ros.core.metrics.band_pass_correlation`)."""
    return band_pass_correlation(luminance(output), luminance(reference), np.asarray(truth) > 0)


def untouched_share(output: np.ndarray, image: np.ndarray, truth: np.ndarray) -> float:
    """Share of true non-caustic pixels (``truth == 0``) bit-identical to the input; NaN without any."""
    clean = np.asarray(truth) == 0
    if not clean.any():
        return math.nan
    same = np.asarray(output) == np.asarray(image)
    if same.ndim == 3:
        same = same.all(axis=-1)
    return float(np.mean(same[clean]))


@dataclasses.dataclass(frozen=True)
class KeyframeScore:
    """One corrected (or uncorrected) keyframe against its reference.

    Attributes:
        caustic_pixels: true caustic pixels.
        residual_pixels: of those, still over :data:`RESIDUAL_RATIO` times the reference.
        clean_pixels: true non-caustic pixels.
        untouched_pixels: of those, bit-identical to the input.
        fidelity: see :func:`fidelity`.
        replaced: pixels the corrector replaced.
        unfilled: masked pixels the corrector found no source for.
        sources_used: sources that gave the target a geometry.
        sources_tried: sources the corrector tried.
        seconds: time of the correction.
        rejections: why sources were refused, one line each.
    """

    caustic_pixels: int
    residual_pixels: int
    clean_pixels: int
    untouched_pixels: int
    fidelity: float
    replaced: int = 0
    unfilled: int = 0
    sources_used: int = 0
    sources_tried: int = 0
    seconds: float = 0.0
    rejections: tuple[str, ...] = ()

    @property
    def residual(self) -> float:
        """Share of true caustic pixels still lit."""
        return self.residual_pixels / self.caustic_pixels if self.caustic_pixels else math.nan

    @property
    def untouched(self) -> float:
        """Share of true non-caustic pixels left bit-identical."""
        return self.untouched_pixels / self.clean_pixels if self.clean_pixels else math.nan


def score_keyframe(output: np.ndarray, image: np.ndarray, reference: np.ndarray, truth: np.ndarray,
                   result: CorrectionResult | None = None, seconds: float = 0.0) -> KeyframeScore:
    """The figures of ``output`` (the corrected ``image``, or ``image`` itself) against ``reference``.

    Args:
        output: the corrected image, ``(H, W, 3)`` or ``(H, W)`` uint8.
        image: the input it was corrected from.
        reference: the caustic-free image of the same pose.
        truth: ``(H, W)`` ground-truth caustic mask, 255 = caustic.
        result: the corrector's result, for its own counts; None when uncorrected.
        seconds: time the correction took.
    """
    caustic = np.asarray(truth) > 0
    clean = ~caustic
    lit = luminance(output) > RESIDUAL_RATIO * luminance(reference)
    same = np.asarray(output) == np.asarray(image)
    if same.ndim == 3:
        same = same.all(axis=-1)
    counts: dict[str, Any] = {}
    if result is not None:
        counts = {"replaced": result.replaced, "unfilled": result.unfilled,
                  "sources_used": sum(1 for source in result.sources if not source.rejected),
                  "sources_tried": len(result.sources),
                  "rejections": tuple(f"{source.name}: {source.rejected}" for source in result.sources
                                      if source.rejected)}
    return KeyframeScore(caustic_pixels=int(caustic.sum()), residual_pixels=int((lit & caustic).sum()),
                         clean_pixels=int(clean.sum()), untouched_pixels=int((same & clean).sum()),
                         fidelity=fidelity(output, reference, truth), seconds=seconds, **counts)


# ---------------------------------------------------------------- conditions


@dataclasses.dataclass(frozen=True)
class CorrectionCondition:
    """One way of correcting the targets.

    Attributes:
        name: what the table calls it.
        masks: :data:`PREDICTED` (the model's), :data:`TRUTH` (ground truth), or ``""`` for
            the uncorrected frame.
        config: the corrector's settings (None: uncorrected).
        calibrated: keyframes carry camera models and poses.
    """

    name: str
    masks: str = PREDICTED
    config: CorrectionConfig | None = CorrectionConfig()
    calibrated: bool = True

    @property
    def corrects(self) -> bool:
        """The condition runs the corrector."""
        return self.config is not None


#: The widened mask the evaluation measures beside the default: it catches more of the halo
#: the mask misses, and touches pixels the mask calls clean.
MARGIN_TRIED_PX = 2


def _conditions() -> tuple[CorrectionCondition, ...]:
    default = CorrectionConfig()
    widened = dataclasses.replace(default, margin_px=MARGIN_TRIED_PX)
    paper = dataclasses.replace(default, margin_px=0, min_brightening=0.0)
    rows = [CorrectionCondition("uncorrected", masks="", config=None)]
    for masks in (PREDICTED, TRUTH):
        rows += [CorrectionCondition(f"{masks} masks, default (margin {default.margin_px}, brightening "
                                     f"{default.min_brightening:g})", masks, default),
                 CorrectionCondition(f"{masks} masks, margin {MARGIN_TRIED_PX}", masks, widened),
                 CorrectionCondition(f"{masks} masks, margin 0 + brightening 0 (the paper's: every masked "
                                     f"pixel with a clean source)", masks, paper)]
    rows += [CorrectionCondition(f"{PREDICTED} masks, uncalibrated", PREDICTED, default, calibrated=False),
             CorrectionCondition(f"{PREDICTED} masks, no colour transfer", PREDICTED,
                                 dataclasses.replace(default, color_transfer=False)),
             CorrectionCondition(f"{PREDICTED} masks, no disparity", PREDICTED,
                                 dataclasses.replace(default, use_disparity=False)),
             CorrectionCondition(f"{PREDICTED} masks, single source", PREDICTED,
                                 dataclasses.replace(default, max_sources=1))]
    return tuple(rows)


#: Every condition of the evaluation; the second is the default the targets judge.
DEFAULT_CONDITIONS = _conditions()
#: The condition the targets judge: the model's masks, the corrector's defaults.
DEFAULT_CONDITION = DEFAULT_CONDITIONS[1].name
UNCORRECTED = DEFAULT_CONDITIONS[0].name


# ---------------------------------------------------------------- results


@dataclasses.dataclass(frozen=True)
class CorrectionRow:
    """The keyframes of one family (or all) under one condition, pooled.

    Shares pool the pixels of every keyframe; fidelity and counts are means over keyframes.
    """

    family: str
    condition: str
    scores: tuple[KeyframeScore, ...]

    @property
    def keyframes(self) -> int:
        return len(self.scores)

    @property
    def residual(self) -> float:
        caustic = sum(score.caustic_pixels for score in self.scores)
        return sum(score.residual_pixels for score in self.scores) / caustic if caustic else math.nan

    @property
    def untouched(self) -> float:
        clean = sum(score.clean_pixels for score in self.scores)
        return sum(score.untouched_pixels for score in self.scores) / clean if clean else math.nan

    @property
    def fidelity(self) -> float:
        values = [score.fidelity for score in self.scores if not math.isnan(score.fidelity)]
        return float(np.mean(values)) if values else math.nan

    def _mean(self, name: str) -> float:
        return float(np.mean([getattr(score, name) for score in self.scores])) if self.scores else math.nan

    @property
    def replaced(self) -> float:
        return self._mean("replaced")

    @property
    def unfilled(self) -> float:
        return self._mean("unfilled")

    @property
    def seconds(self) -> float:
        return self._mean("seconds")

    @property
    def sources(self) -> str:
        """``used/tried`` sources, summed over keyframes."""
        return (f"{sum(score.sources_used for score in self.scores)}/"
                f"{sum(score.sources_tried for score in self.scores)}")

    def targets_met(self, uncorrected_fidelity: float) -> dict[str, bool]:
        """Each target's verdict; NaN figures count as not met."""
        return {"residual": bool(self.residual <= MAX_RESIDUAL),
                "fidelity": bool(self.fidelity >= MIN_FIDELITY and self.fidelity > uncorrected_fidelity),
                "untouched": bool(self.untouched >= MIN_UNTOUCHED)}

    def report(self) -> dict[str, Any]:
        return {"family": self.family, "condition": self.condition, "keyframes": self.keyframes,
                "residual": _json(self.residual), "fidelity": _json(self.fidelity),
                "untouched": _json(self.untouched), "replaced_px": _json(self.replaced),
                "unfilled_px": _json(self.unfilled), "sources_used_tried": self.sources,
                "seconds": _json(self.seconds),
                "rejections": sorted({line for score in self.scores for line in score.rejections})}


@dataclasses.dataclass(frozen=True)
class CorrectionTiming:
    """Seconds of one corrected keyframe with one source at one size."""

    size: tuple[int, int]
    seconds: tuple[float, ...]
    replaced: int
    geometry: str = ""

    @property
    def median_s(self) -> float:
        return float(np.median(self.seconds))

    @property
    def target_s(self) -> float:
        """:data:`MAX_SECONDS_640X480` scaled with the pixel count."""
        width, height = self.size
        return MAX_SECONDS_640X480 * width * height / (640 * 480)

    @property
    def meets_target(self) -> bool:
        return self.median_s <= self.target_s


@dataclasses.dataclass(frozen=True)
class CorrectionTimingResult:
    """:func:`time_correction`'s figures, one per size."""

    rows: tuple[CorrectionTiming, ...]
    family: str
    repeats: int

    def lines(self) -> tuple[str, ...]:
        header = ("size", "median s", "target s", "runs s", "geometry", "replaced px", "met")
        rows = [header]
        for row in self.rows:
            width, height = row.size
            rows.append((f"{width}x{height}", f"{row.median_s:.3f}", f"<= {row.target_s:.3g}",
                         " ".join(f"{value:.3f}" for value in row.seconds), row.geometry or "refused",
                         str(row.replaced),
                         "yes" if row.meets_target else "NO"))
        return (f"keyframe corrector time: one target, one source (left frame 0.5 s before), true masks, cameras "
                f"and poses, default settings, {self.family}; median of {self.repeats} after a warm-up",
                *format_table(rows))

    def report(self) -> dict[str, Any]:
        return {"family": self.family, "repeats": self.repeats,
                "rows": [{"size": list(row.size), "median_s": row.median_s, "target_s": row.target_s,
                          "seconds": list(row.seconds), "geometry": row.geometry, "replaced_px": row.replaced,
                          "met": row.meets_target}
                         for row in self.rows]}


@dataclasses.dataclass(frozen=True)
class ReconstructionRow:
    """Table 3 of one family (or all): references, uncorrected, corrected."""

    family: str
    reference: ReconstructionSummary
    uncorrected: ReconstructionSummary
    corrected: ReconstructionSummary

    def sets(self) -> tuple[tuple[str, ReconstructionSummary], ...]:
        return (("reference", self.reference), ("uncorrected", self.uncorrected), ("corrected", self.corrected))


@dataclasses.dataclass(frozen=True)
class CorrectionExample:
    """What a contact sheet shows of one family's target (default condition)."""

    label: str
    image: np.ndarray
    mask: np.ndarray
    corrected: np.ndarray
    reference: np.ndarray
    residual_mask: np.ndarray


@dataclasses.dataclass(frozen=True)
class CorrectionEvaluationResult:
    """Every figure of one run.

    Attributes:
        config: what was asked for.
        families: the families evaluated.
        trained_on: the families the model's metadata names.
        rows: per family (then :data:`ALL_FAMILIES`) and condition.
        reconstruction: Table 3 rows per family (then all), or empty.
        timing: corrector time per size, or None.
        examples: one per sequence when asked for.
        seconds: wall time of the run.
    """

    config: CorrectionEvaluationConfig
    families: tuple[str, ...]
    trained_on: str
    rows: tuple[CorrectionRow, ...]
    reconstruction: tuple[ReconstructionRow, ...]
    timing: CorrectionTimingResult | None
    examples: tuple[CorrectionExample, ...]
    seconds: float

    def row(self, family: str, condition: str) -> CorrectionRow:
        """Raises KeyError: no such row."""
        for row in self.rows:
            if row.family == family and row.condition == condition:
                return row
        raise KeyError((family, condition))

    def _uncorrected_fidelity(self, family: str) -> float:
        try:
            return self.row(family, UNCORRECTED).fidelity
        except KeyError:
            return math.nan

    @property
    def meets_targets(self) -> bool | None:
        """The default condition over every family met every quality target; None when it was not run."""
        try:
            row = self.row(ALL_FAMILIES, DEFAULT_CONDITION)
        except KeyError:
            return None
        return all(row.targets_met(self._uncorrected_fidelity(ALL_FAMILIES)).values())

    def table(self) -> tuple[tuple[str, ...], ...]:
        header = ("family", "condition", "keyframes", f"residual (<= {MAX_RESIDUAL:g})",
                  f"fidelity (>= {MIN_FIDELITY:g}, > uncorrected)", f"untouched (>= {MIN_UNTOUCHED:g})",
                  "replaced px", "unfilled px", "sources used/tried", "s/keyframe", "targets met")
        rows: list[tuple[str, ...]] = [header]
        for row in self.rows:
            corrected = row.condition != UNCORRECTED
            verdict = ""
            if row.condition == DEFAULT_CONDITION:
                met = row.targets_met(self._uncorrected_fidelity(row.family))
                verdict = "yes" if all(met.values()) else "NO: " + ", ".join(k for k, ok in met.items() if not ok)
            rows.append((row.family, row.condition, str(row.keyframes), _fixed(row.residual, 3),
                         _fixed(row.fidelity, 3), _fixed(row.untouched, 4),
                         _fixed(row.replaced, 0) if corrected else "-", _fixed(row.unfilled, 0) if corrected else "-",
                         row.sources if corrected else "-", _fixed(row.seconds, 2) if corrected else "-", verdict))
        return tuple(rows)

    def lines(self) -> tuple[str, ...]:
        config = self.config
        width, height = config.size
        offsets = ", ".join(f"{offset / config.rate_hz:g} s" for offset in config.source_offsets)
        lines = [f"keyframe correction on {', '.join(self.families)} (model trained on: {self.trained_on}); "
                 f"{config.sequences} sequence(s) per family, {width}x{height}; target the left frame at "
                 f"{config.target_index / config.rate_hz:g} s, sources left and right frames {offsets} before it; "
                 f"residual: share of true caustic pixels over {RESIDUAL_RATIO:g}x the reference's luminance; "
                 f"fidelity: correlation of band-passed luminance (sigma {BAND_SIGMAS_PX[0]:g} - "
                 f"{BAND_SIGMAS_PX[1]:g}) with the reference on true caustic pixels; untouched: true non-caustic "
                 f"pixels bit-identical to the input",
                 *format_table(self.table())]
        verdict = self.meets_targets
        if verdict is not None:
            lines.append(f"targets ({DEFAULT_CONDITION}, every family): {'met' if verdict else 'NOT met'}")
        refused = [f"  {row.family}: {line}" for row in self.rows
                   if row.family != ALL_FAMILIES and row.condition == DEFAULT_CONDITION
                   for score in row.scores for line in score.rejections]
        if refused:
            lines += [f"sources refused ({DEFAULT_CONDITION}):", *refused]
        if self.reconstruction:
            lines += ["", f"Structure-from-Motion (paper Table 3): {config.sfm_keyframes} left keyframes "
                          f"{config.source_offsets[0] / config.rate_hz:g} s apart per sequence, left calibration; "
                          f"corrected: each from its neighbours in the set, {DEFAULT_CONDITION}"]
            header = ("family", "set", "images", "registered", "sparse points", "reprojection px", "track length")
            table: list[tuple[str, ...]] = [header]
            for row in self.reconstruction:
                for name, summary in row.sets():
                    table.append((row.family, name, str(summary.images), str(summary.registered),
                                  str(summary.sparse_points), _fixed(summary.mean_reprojection_px, 3),
                                  _fixed(summary.mean_track_length, 2)))
            lines += format_table(table)
        if self.timing is not None:
            lines += ["", *self.timing.lines()]
        lines.append(f"correction evaluation took {self.seconds:.0f} s")
        return tuple(lines)

    def report(self) -> dict[str, Any]:
        config = self.config
        return {"families": list(self.families), "trained_on": self.trained_on,
                "config": {"sequences": config.sequences, "size": list(config.size), "seed": config.seed,
                           "target_index": config.target_index, "source_offsets": list(config.source_offsets),
                           "rate_hz": config.rate_hz, "speed_mps": config.speed_mps,
                           "threshold": config.threshold},
                "targets": {"max_residual": MAX_RESIDUAL, "min_fidelity": MIN_FIDELITY,
                            "min_untouched": MIN_UNTOUCHED, "max_seconds_640x480": MAX_SECONDS_640X480},
                "rows": [row.report() for row in self.rows],
                "reconstruction": [{"family": row.family} | {name: summary.row() for name, summary in row.sets()}
                                   for row in self.reconstruction],
                "timing": self.timing.report() if self.timing else None,
                "met": self.meets_targets, "seconds": self.seconds}


# ---------------------------------------------------------------- configuration and run


@dataclasses.dataclass(frozen=True)
class CorrectionEvaluationConfig:
    """What to measure and on how much.

    Attributes:
        families: scene families; None for those the model never saw.
        sequences: sequences (seeds) per family.
        size: ``(width, height)`` of the frames.
        seed: seed of the first sequence of a family; the others follow it.
        target_index: frame of the target; each sequence lasts until it.
        source_offsets: frames before the target of the sources (left, then right, per offset).
        rate_hz: frame rate.
        speed_mps: forward speed of the rig.
        seabed_texels: seabed raster of the scenes (fewer render faster).
        conditions: the conditions to run (the first should be the uncorrected one).
        reconstruction: run the Structure-from-Motion row (needs pycolmap).
        sfm_keyframes: keyframes of its set, ``source_offsets[0]`` frames apart, the last the target.
        timing_sizes: sizes :func:`time_correction` times (empty: none).
        timing_repeats: timed runs per size.
        examples: keep each sequence's images for :func:`write_sheets`.
        model_path: ONNX model of the mask stage; empty for the shipped one.
        threads: onnxruntime threads.
        threshold: the mask stage's probability threshold.
        long_side: the mask stage's inference long side; None for its default.
    """

    families: tuple[str, ...] | None = None
    sequences: int = 1
    size: tuple[int, int] = DEFAULT_SIZE
    seed: int = EVAL_SEED_BASE
    target_index: int = DEFAULT_TARGET_INDEX
    source_offsets: tuple[int, ...] = DEFAULT_SOURCE_OFFSETS
    rate_hz: float = 10.0
    speed_mps: float = 0.2
    seabed_texels: int = DEFAULT_SEABED_TEXELS
    conditions: tuple[CorrectionCondition, ...] = DEFAULT_CONDITIONS
    reconstruction: bool = True
    sfm_keyframes: int = DEFAULT_SFM_KEYFRAMES
    timing_sizes: tuple[tuple[int, int], ...] = DEFAULT_TIMING_SIZES
    timing_repeats: int = 3
    examples: bool = False
    model_path: str = ""
    threads: int = 2
    threshold: float = 0.5
    long_side: int | None = None

    def __post_init__(self) -> None:
        if self.sequences < 1:
            msg = f"need at least 1 sequence per family, got {self.sequences}"
            raise ConfigError(msg)
        if not self.source_offsets or min(self.source_offsets) < 1:
            msg = f"source offsets must be 1 frame or more, got {self.source_offsets}"
            raise ConfigError(msg)
        if max(self.source_offsets) > self.target_index:
            msg = (f"the target (frame {self.target_index}) must come after every source "
                   f"(offsets {', '.join(map(str, self.source_offsets))} frames)")
            raise ConfigError(msg)
        if self.reconstruction and not 2 <= self.sfm_keyframes <= 1 + self.target_index // self.source_offsets[0]:
            msg = (f"the Structure-from-Motion set needs 2..{1 + self.target_index // self.source_offsets[0]} "
                   f"keyframes {self.source_offsets[0]} frames apart, got {self.sfm_keyframes}")
            raise ConfigError(msg)
        if self.timing_repeats < 1:
            msg = f"need at least 1 timed run, got {self.timing_repeats}"
            raise ConfigError(msg)

    def seeds(self) -> tuple[int, ...]:
        return tuple(self.seed + index for index in range(self.sequences))

    @property
    def seconds(self) -> float:
        """Duration of each sequence: until the target."""
        return self.target_index / self.rate_hz

    def sfm_indices(self) -> tuple[int, ...]:
        """Frames of the Structure-from-Motion set, in time order, the last the target."""
        step = self.source_offsets[0]
        return tuple(self.target_index - step * k for k in range(self.sfm_keyframes - 1, -1, -1))


class _Frames:
    """One sequence's rendered frames and predicted masks, each made once."""

    def __init__(self, sequence: StereoSequence, predict: Callable[[np.ndarray], np.ndarray]) -> None:
        self.sequence = sequence
        self._predict = predict
        self._frames: dict[tuple[int, bool], SynthFrame] = {}
        self._masks: dict[tuple[int, bool], np.ndarray] = {}

    def frame(self, index: int, right: bool = False) -> SynthFrame:
        key = (index, right)
        if key not in self._frames:
            sequence = self.sequence
            self._frames[key] = sequence.right_frame(index) if right else sequence.left_frame(index)
        return self._frames[key]

    def predicted(self, index: int, right: bool = False) -> np.ndarray:
        key = (index, right)
        if key not in self._masks:
            self._masks[key] = self._predict(self.frame(index, right).image)
        return self._masks[key]

    def keyframe(self, index: int, right: bool, masks: str, calibrated: bool) -> Keyframe:
        frame = self.frame(index, right)
        sequence = self.sequence
        camera = (sequence.right_camera if right else sequence.left_camera) if calibrated else None
        mask = frame.mask if masks == TRUTH else self.predicted(index, right)
        side = "right" if right else "left"
        return Keyframe(frame.image, mask, stamp_s=index / sequence.rate_hz, camera=camera,
                        pose=frame.pose if calibrated else None, name=f"{side} {index / sequence.rate_hz:g} s")


def _corrected(target: Keyframe, sources: Sequence[Keyframe],
               config: CorrectionConfig) -> tuple[CorrectionResult, float]:
    start = time.perf_counter()
    result = correct_keyframe(target, sources, config)
    return result, time.perf_counter() - start


class CorrectionEvaluation:
    """The experiments of one configuration.

    Opening it opens the mask stage's model and resolves the families, so that a bad model
    or family fails before anything is rendered.

    Raises:
        ModelError: the model cannot be opened.
        ConfigError: an unknown family, or no family left to evaluate on.
    """

    def __init__(self, config: CorrectionEvaluationConfig) -> None:
        from caustic_ros.evaluation.mask_evaluation import evaluated_model
        from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor

        self.config = config
        mask_config = MaskConfig(model_path=config.model_path, threads=config.threads, threshold=config.threshold)
        if config.long_side is not None:
            mask_config = dataclasses.replace(mask_config, inference_long_side=config.long_side)
        self.processor = MaskProcessor(mask_config)
        model = evaluated_model(self.processor, config.families)
        self.model_name, self.trained_on, self.families = model.name, model.trained_on, model.families

    def lines(self) -> tuple[str, ...]:
        config = self.config
        width, height = config.size
        return (f"model {self.model_name}; trained on: {self.trained_on}",
                f"correction evaluation on: {', '.join(self.families)}; {config.sequences} sequence(s) per family, "
                f"{config.seconds:g} s at {config.rate_hz:g} Hz, {width}x{height}, seeds from {config.seed}",)

    def _sequence(self, family: str, seed: int) -> StereoSequence:
        config = self.config
        return stereo_sequence(family, seconds=config.seconds, seed=seed, rate_hz=config.rate_hz, size=config.size,
                               speed_mps=config.speed_mps, seabed_texels=config.seabed_texels)

    def _predict(self, image: np.ndarray) -> np.ndarray:
        return self.processor.process(image).caustic_mask

    def run(self, announce: Callable[[str], None] | None = None) -> CorrectionEvaluationResult:
        """Render every sequence and run every condition, the reconstruction and the timing asked for.

        Args:
            announce: called with a line after each sequence (progress), or None.
        """
        config = self.config
        say = announce or (lambda line: None)
        start = time.perf_counter()
        scores: dict[tuple[str, str], list[KeyframeScore]] = {}
        examples: list[CorrectionExample] = []
        reconstruction: list[ReconstructionRow] = []
        for family in self.families:
            family_sfm: list[ReconstructionRow] = []
            for seed in config.seeds():
                began = time.perf_counter()
                frames = _Frames(self._sequence(family, seed), self._predict)
                for condition, score, result in self._conditions(frames):
                    for key in ((family, condition.name), (ALL_FAMILIES, condition.name)):
                        scores.setdefault(key, []).append(score)
                    if config.examples and condition.name == DEFAULT_CONDITION and result is not None:
                        target = frames.frame(config.target_index)
                        examples.append(CorrectionExample(
                            label=f"{family}/{seed}", image=target.image, mask=frames.predicted(config.target_index),
                            corrected=result.corrected, reference=target.reference,
                            residual_mask=result.residual_mask))
                if config.reconstruction:
                    family_sfm.append(self._reconstruction(frames, family))
                say(f"{family}/{seed}: {len(config.conditions)} conditions"
                    + (", Structure-from-Motion" if config.reconstruction else "")
                    + f": {time.perf_counter() - began:.0f} s")
            if family_sfm:
                reconstruction.append(_pooled_reconstruction(family, family_sfm))
        if len(reconstruction) > 1:
            reconstruction.append(_pooled_reconstruction(ALL_FAMILIES, reconstruction))
        rows = tuple(CorrectionRow(family, condition.name, tuple(scores[(family, condition.name)]))
                     for family in (*self.families, ALL_FAMILIES) for condition in config.conditions
                     if (family, condition.name) in scores)
        timing = None
        if config.timing_sizes:
            timing = time_correction(config.timing_sizes, family=self.families[0], seed=config.seed,
                                     repeats=config.timing_repeats, rate_hz=config.rate_hz,
                                     offset=config.source_offsets[0], target_index=config.target_index,
                                     seabed_texels=config.seabed_texels)
            say(f"timing at {', '.join(f'{w}x{h}' for w, h in config.timing_sizes)} done")
        return CorrectionEvaluationResult(config=config, families=self.families, trained_on=self.trained_on,
                                          rows=rows, reconstruction=tuple(reconstruction), timing=timing,
                                          examples=tuple(examples), seconds=time.perf_counter() - start)

    def _conditions(self, frames: _Frames):
        """``(condition, score, result or None)`` of the sequence's target under every condition."""
        config = self.config
        index = config.target_index
        target_frame = frames.frame(index)
        for condition in config.conditions:
            if not condition.corrects:
                yield condition, score_keyframe(target_frame.image, target_frame.image, target_frame.reference,
                                                target_frame.mask), None
                continue
            assert condition.config is not None
            target = frames.keyframe(index, False, condition.masks, condition.calibrated)
            sources = [frames.keyframe(index - offset, right, condition.masks, condition.calibrated)
                       for offset in config.source_offsets for right in (False, True)]
            result, seconds = _corrected(target, sources, condition.config)
            yield condition, score_keyframe(result.corrected, target_frame.image, target_frame.reference,
                                            target_frame.mask, result, seconds), result

    def _reconstruction(self, frames: _Frames, family: str) -> ReconstructionRow:
        from caustic_ros.evaluation.reconstruction import reconstruct

        indices = self.config.sfm_indices()
        camera = frames.sequence.left_camera
        keyframes = [frames.keyframe(index, False, PREDICTED, True) for index in indices]
        corrected = []
        for position, keyframe in enumerate(keyframes):
            neighbours = [keyframes[other] for other in (position - 1, position + 1) if 0 <= other < len(keyframes)]
            corrected.append(correct_keyframe(keyframe, neighbours, CorrectionConfig()).corrected)
        seed = frames.sequence.seed
        return ReconstructionRow(
            family=family,
            reference=reconstruct([frames.frame(index).reference for index in indices], camera=camera, seed=seed),
            uncorrected=reconstruct([frames.frame(index).image for index in indices], camera=camera, seed=seed),
            corrected=reconstruct(corrected, camera=camera, seed=seed))


def _pooled_reconstruction(family: str, rows: Sequence[ReconstructionRow]) -> ReconstructionRow:
    """Several sequences' (or families') Table 3 rows as one: counts summed, means weighted by points."""
    from caustic_ros.evaluation.reconstruction import ReconstructionSummary

    if len(rows) == 1:
        return dataclasses.replace(rows[0], family=family)

    def pooled(summaries: Sequence[ReconstructionSummary]) -> ReconstructionSummary:
        points = sum(summary.sparse_points for summary in summaries)

        def weighted(name: str) -> float:
            if not points:
                return math.nan
            return sum(getattr(s, name) * s.sparse_points for s in summaries if s.sparse_points) / points

        return ReconstructionSummary(images=sum(s.images for s in summaries),
                                     registered=sum(s.registered for s in summaries), sparse_points=points,
                                     mean_reprojection_px=weighted("mean_reprojection_px"),
                                     mean_track_length=weighted("mean_track_length"))

    return ReconstructionRow(family=family, reference=pooled([row.reference for row in rows]),
                             uncorrected=pooled([row.uncorrected for row in rows]),
                             corrected=pooled([row.corrected for row in rows]))


def evaluate_correction(config: CorrectionEvaluationConfig, *,
                        announce: Callable[[str], None] | None = None) -> CorrectionEvaluationResult:
    """Open the evaluation of ``config`` and run it (see :class:`CorrectionEvaluation`)."""
    return CorrectionEvaluation(config).run(announce)


# ---------------------------------------------------------------- timing


def time_correction(sizes: Sequence[tuple[int, int]] = DEFAULT_TIMING_SIZES, *, family: str | None = None,
                    seed: int = EVAL_SEED_BASE, repeats: int = 3, rate_hz: float = 10.0,
                    offset: int = DEFAULT_SOURCE_OFFSETS[0], target_index: int = DEFAULT_TARGET_INDEX,
                    seabed_texels: int = DEFAULT_SEABED_TEXELS,
                    config: CorrectionConfig = CorrectionConfig()) -> CorrectionTimingResult:
    """Seconds of :func:`~caustic_ros.core.correction.correct_keyframe` with one source, per size.

    The target is the left frame at ``target_index``, the source the left frame ``offset``
    frames before it, both with true masks, camera models and poses. One untimed warm-up,
    then ``repeats`` timed runs.

    Args:
        sizes: ``(width, height)`` of the frames.
        family: seabed family; None for the first the shipped model never saw.
    """
    if repeats < 1:
        msg = f"need at least 1 timed run, got {repeats}"
        raise ConfigError(msg)
    if family is None:
        from caustic_ros.evaluation.families import shipped_model_held_out_families

        family = shipped_model_held_out_families()[0]
    rows = []
    for size in sizes:
        sequence = stereo_sequence(family, seconds=target_index / rate_hz, seed=seed, rate_hz=rate_hz,
                                   size=tuple(size), seabed_texels=seabed_texels)
        camera = sequence.left_camera
        frames = [sequence.left_frame(index) for index in (target_index, target_index - offset)]
        target, source = (_truth_keyframe(frame, camera, name) for frame, name in zip(frames, ("target", "source")))
        result, _ = _corrected(target, [source], config)
        seconds = tuple(_corrected(target, [source], config)[1] for _ in range(repeats))
        rows.append(CorrectionTiming(size=(int(size[0]), int(size[1])), seconds=seconds, replaced=result.replaced,
                                     geometry=result.sources[0].geometry if result.sources else ""))
    return CorrectionTimingResult(rows=tuple(rows), family=family, repeats=repeats)


def _truth_keyframe(frame: SynthFrame, camera: CameraModel, name: str) -> Keyframe:
    return Keyframe(frame.image, frame.mask, camera=camera, pose=frame.pose, name=name)


# ---------------------------------------------------------------- sheets


def correction_sheet(example: CorrectionExample, *, long_side: int = 640) -> np.ndarray:
    """``(h, 4 w, 3) uint8`` BGR: input | mask | corrected | reference, each scaled to ``long_side``.

    The mask panel shows the model's mask in white and, in red, the masked pixels the
    corrector found no source for.
    """
    height, width = example.image.shape[:2]
    scale = min(1.0, long_side / max(height, width))
    size = (max(1, round(width * scale)), max(1, round(height * scale)))

    def panel(image: np.ndarray) -> np.ndarray:
        bgr = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        return cv2.resize(bgr, size, interpolation=cv2.INTER_AREA) if scale < 1.0 else bgr.copy()

    mask = cv2.cvtColor(example.mask, cv2.COLOR_GRAY2BGR)
    mask[example.residual_mask > 0] = (0, 0, 255)
    panels = [panel(image) for image in (example.image, mask, example.corrected, example.reference)]
    for image, text in zip(panels, ("input", "mask (red: unfilled)", "corrected", "reference")):
        for colour, thickness in (((0, 0, 0), 3), ((255, 255, 255), 1)):
            cv2.putText(image, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, thickness, cv2.LINE_AA)
    return np.hstack(panels)


def write_sheets(examples: Sequence[CorrectionExample], directory: Path, *, long_side: int = 640) -> list[Path]:
    """Write one sheet per family (its sequences stacked) as ``directory/correction_<family>.png``.

    Returns:
        The paths written.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    by_family: dict[str, list[np.ndarray]] = {}
    for example in examples:
        by_family.setdefault(example.label.split("/")[0], []).append(correction_sheet(example, long_side=long_side))
    paths = []
    for family, sheets in by_family.items():
        path = directory / f"correction_{family}.png"
        if not cv2.imwrite(str(path), np.vstack(sheets)):
            msg = f"could not write {path}"
            raise ConfigError(msg)
        paths.append(path)
    return paths


def _fixed(value: float, digits: int) -> str:
    return "-" if math.isnan(value) else f"{value:.{digits}f}"


def _json(value: float) -> float | None:
    return None if math.isnan(value) else float(value)
