"""Caustic-mask quality on rendered scenes of held-out seabed families (paper Table 1 metrics).

Scenes are rendered from seeds of their own, far from any training seed, in families the
model's metadata says it never saw, so the figures measure generalisation to unseen
seabeds rather than memory of the training set. Three evaluations:

- :class:`FrameEvaluation`: single rendered frames, the model next to the brightness
  threshold (and optionally the paper's sliding window), against two truths: the physical
  mask (the light at least 1.3x a calm surface's, :func:`physical_truth`, the headline) and
  the paper's label (the R-CAUSTIC difference mask); and how well the frames flatten
  (:mod:`caustic_ros.evaluation.light_field_evaluation`), by the model's gain field when it
  predicts one; ``wide_world`` renders them in the widened world of training
  (:func:`caustic_ros.synth.scene.widened_scene`);
- :class:`VideoEvaluation`: moving-camera sequences at 10 Hz through the mask processor,
  each frame with its temporal reference, next to the shipped single-image model;
- :func:`evaluate_cross_family`: one model trained per split of families (paper Table 1
  style) and scored on the split's other families.

Bright objects count as false positives only where no caustic light reaches them (the
renderer's irradiance decides for the paper's label, the gain of the light for the
physical truth, :func:`unlit_bright_objects`). Every F1 comes with its 1-pixel
boundary-tolerant twin (:mod:`caustic_ros.core.metrics`). Every result record prints
through ``lines()`` and goes to JSON through ``report()``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from caustic_ros.core.metrics import BOUNDARY_TOLERANCE_PX, ConfusionCounts, SegmentationScores
from caustic_ros.evaluation.report import scored_rows

if TYPE_CHECKING:
    import numpy as np

    from caustic_ros.core.segmentation import Segmenter
    from caustic_ros.evaluation.light_field_evaluation import FlatteningTable
    from caustic_ros.synth.render import SynthFrame

#: Seeds of evaluation scenes start here, far from any training seed.
EVAL_SEED_BASE = 10_000_000
#: Frame rate of the evaluation sequences.
VIDEO_RATE_HZ = 10.0
#: Frames of a sequence before it is scored: the temporal history fills in the first second.
VIDEO_WARM_UP_FRAMES = 10
#: Stream of the evaluation seed that widens a frame's scene, apart from the one that samples it,
#: so that the default frames stay what they were.
_WIDE_WORLD_STREAM = 0x31DE
#: The two truths of :class:`FrameEvaluation`, headline first.
PHYSICAL = "physical"
PAPER_LABEL = "paper label"
#: Targets of the model's masks against the physical truth.
MIN_CAUSTIC_F1 = 0.85
MIN_NON_CAUSTIC_F1 = 0.95
MAX_BRIGHT_FLAGGED = 0.05

#: Cross-family splits in the spirit of the paper's Table 1 (train on some seabeds, test on
#: others): similar backgrounds grouped, plus one single-family training.
CROSS_FAMILY_SPLITS: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = (
    (("sand_ripples", "pebbles", "cobbles"), ("flat_rock", "seagrass", "boulders")),
    (("flat_rock", "seagrass", "boulders", "mixed_bright"), ("sand_ripples", "pebbles", "cobbles")),
    (("mixed_bright",), ("sand_ripples", "flat_rock", "seagrass", "boulders")),
)

_TOLERANT = f"within {BOUNDARY_TOLERANCE_PX} px"
_TABLE_HEADER = (f"{'families':<28} {'method':<14} {'caustic F1':>10} {_TOLERANT:>11} {'non-caustic F1':>15} "
                 f"{_TOLERANT:>11} {'accuracy':>9} {'bright flagged':>14}")


def render_eval_frames(family: str, count: int, width: int, height: int, seed: int, *,
                       wide_world: bool = False) -> Iterator[SynthFrame]:
    """Render ``count`` independent frames of one scene family, deterministic in ``seed``.

    Every frame is a new scene of ``family`` seen by a camera of random field of view
    (60..90 degrees), most of them JPEG-compressed as a camera would.

    Args:
        family: one of ``synth.seabed.SCENE_FAMILIES``.
        count: frames to render.
        width, height: frame size in pixels.
        seed: evaluation seed (:data:`EVAL_SEED_BASE` by default in the CLI).
        wide_world: widen each scene as training's light-field frames are (oblique views,
            deeper water, over-exposure, vignetting, shade patches, natural seabed texture),
            from a random stream of its own: the same scenes, cameras and wave times as
            without it.

    Yields:
        Rendered frames: ``image`` (H, W, 3) uint8 BGR, ``mask`` (H, W) uint8 ground truth,
        ``unlit_bright_objects`` (H, W) bool.
    """
    import numpy as np

    from caustic_ros.synth.camera import PinholeCamera
    from caustic_ros.synth.render import render_frame
    from caustic_ros.synth.scene import sample_scene_config
    from caustic_ros.synth.seabed import SCENE_FAMILIES

    family_index = SCENE_FAMILIES.index(family)
    from caustic_ros.synth.scene import widened_scene

    widen = widened_scene if wide_world else None
    for i in range(count):
        rng = np.random.default_rng([seed, family_index, i])
        config = sample_scene_config(family, rng)
        camera = PinholeCamera.from_fov(width, height, horizontal_fov_deg=float(rng.uniform(60.0, 90.0)))
        jpeg = int(rng.integers(75, 96)) if rng.random() < 0.7 else None
        shade_seed = None
        if widen is not None:
            config, shade_seed = widen(config, np.random.default_rng([seed, family_index, i, _WIDE_WORLD_STREAM]))
        yield render_frame(config, time_s=float(rng.uniform(0.0, 20.0)), camera=camera,
                           seed=int(rng.integers(0, 2**31 - 1)), jpeg_quality=jpeg, shade_seed=shade_seed)


def physical_truth(frame: SynthFrame) -> np.ndarray:
    """``(H, W) bool``: the pixels whose light is at least ``1 + GAIN_THRESHOLD`` times a calm surface's."""
    from caustic_ros.core.light_field import mask_from_gain

    return mask_from_gain(frame.gain)


def unlit_bright_objects(frame: SynthFrame, truth: str) -> np.ndarray:
    """``(H, W) bool``: the bright objects on which no caustic light falls, by ``truth``'s measure.

    The paper's label: :attr:`SynthFrame.unlit_bright_objects` (no more sunlight than
    under a calm surface, and outside the label). The physical truth: no more light seen
    than under a calm surface (gain at most 1); it keeps the unlit pixels next to caustic
    lines that the label's blur takes in.
    """
    if truth == PAPER_LABEL:
        return frame.unlit_bright_objects
    return frame.bright_object_mask & (frame.gain <= 1.0)


def render_eval_sequence(family: str, index: int, frames: int, width: int, height: int,
                         seed: int) -> Iterator[tuple[float, SynthFrame]]:
    """Render one moving-camera sequence of ``family`` at 10 Hz, deterministic in ``seed``.

    Args:
        family: one of ``synth.seabed.SCENE_FAMILIES``.
        index: which sequence of the family (each is a scene and trajectory of its own).
        frames: frames to render.
        width, height: frame size in pixels.
        seed: evaluation seed.

    Yields:
        ``(time_s, frame)``: seconds since the sequence's first frame, and the frame as
        :func:`render_eval_frames` yields it.
    """
    import numpy as np

    from caustic_ros.synth.camera import PinholeCamera
    from caustic_ros.synth.render import render_frame, sample_trajectory
    from caustic_ros.synth.scene import sample_scene_config
    from caustic_ros.synth.seabed import SCENE_FAMILIES

    rng = np.random.default_rng([seed, SCENE_FAMILIES.index(family), index, 0x5EC])
    config = sample_scene_config(family, rng)
    camera = PinholeCamera.from_fov(width, height, horizontal_fov_deg=float(rng.uniform(60.0, 90.0)))
    trajectory = sample_trajectory(config, rng)
    start = float(rng.uniform(0.0, 600.0))
    jpeg = int(rng.integers(75, 96))
    noise_seed = int(rng.integers(0, 2**31 - 1))
    for k in range(frames):
        time_s = k / VIDEO_RATE_HZ
        yield time_s, render_frame(config, time_s=start + time_s, camera=camera, pose=trajectory.pose_at(time_s),
                                   seed=noise_seed + k, jpeg_quality=jpeg)


def score_frame(segmenter: Segmenter, frame: SynthFrame, counts: ConfusionCounts,
                threshold: float = 0.5) -> np.ndarray:
    """Segment one rendered frame and add it to ``counts``.

    Bright objects count as false positives only where no caustic falls on them.

    Args:
        segmenter: anything with ``probability(image) -> (H, W) float32 0..1``.
        frame: a rendered frame with ``image``, ``mask`` and ``unlit_bright_objects``.
        counts: accumulated in place.
        threshold: probability above which a pixel is caustic.

    Returns:
        The prediction, ``(H, W) uint8``, 255 = caustic.
    """
    from caustic_ros.core.segmentation import mask_from_probability

    predicted = mask_from_probability(segmenter.probability(frame.image), threshold)
    counts.add(predicted, frame.mask, frame.unlit_bright_objects)
    return predicted


def score_families(segmenters: Mapping[str, Segmenter], families: Sequence[str], frames: int, width: int,
                   height: int, seed: int) -> dict[str, ConfusionCounts]:
    """Confusion counts per segmenter name, all scored on the same rendered frames of ``families``."""
    counts = {name: ConfusionCounts() for name in segmenters}
    for family in families:
        for frame in render_eval_frames(family, frames, width, height, seed):
            for name, segmenter in segmenters.items():
                score_frame(segmenter, frame, counts[name])
    return counts


def evaluation_families(metadata: Mapping[str, str], named: Sequence[str] | None = None) -> tuple[str, ...]:
    """The families to evaluate on: ``named`` as given, or those the model's metadata says it never saw.

    Raises:
        ConfigError: ``named`` has an unknown family, or the model saw every family.
    """
    from caustic_ros.errors import ConfigError
    from caustic_ros.evaluation.families import held_out_families, trained_families
    from caustic_ros.synth.seabed import SCENE_FAMILIES

    if named is not None:
        unknown = [family for family in named if family not in SCENE_FAMILIES]
        if unknown:
            msg = f"unknown scene families {unknown}; known: {', '.join(SCENE_FAMILIES)}"
            raise ConfigError(msg)
        return tuple(named)
    if set(SCENE_FAMILIES) <= set(trained_families(metadata)):
        msg = "the model was trained on every scene family; name --families to evaluate"
        raise ConfigError(msg)
    return held_out_families(metadata, SCENE_FAMILIES)


@dataclasses.dataclass(frozen=True)
class EvaluatedModel:
    """The model an evaluation runs and the families it runs on.

    Attributes:
        name: the model file's name.
        trained_on: the families its metadata says it was trained on (``unknown`` if it does not say).
        families: the families to evaluate on (:func:`evaluation_families`).
    """

    name: str
    trained_on: str
    families: tuple[str, ...]


def evaluated_model(processor: Any, named: Sequence[str] | None = None) -> EvaluatedModel:
    """What :class:`EvaluatedModel` says of a mask processor's ONNX model.

    Raises:
        ConfigError: as :func:`evaluation_families`.
    """
    from caustic_ros.core.segmentation import OnnxSegmenter
    from caustic_ros.evaluation.families import TRAIN_FAMILIES_KEY

    segmenter = processor.segmenter
    assert isinstance(segmenter, OnnxSegmenter)
    return EvaluatedModel(name=segmenter.path.name, trained_on=segmenter.metadata.get(TRAIN_FAMILIES_KEY, "unknown"),
                          families=evaluation_families(segmenter.metadata, named))


def percent(share: float) -> str:
    """A share as ``12.3 %``; ``-`` where nothing was counted (NaN)."""
    return "-" if math.isnan(share) else f"{100 * share:.1f} %"


@dataclasses.dataclass(frozen=True)
class ScoreRow:
    """The scores of one method on one family (or on ``all`` of them)."""

    label: str
    method: str
    scores: SegmentationScores


@dataclasses.dataclass(frozen=True)
class ScoreTable:
    """Scores per family and method, then over all families."""

    rows: tuple[ScoreRow, ...]

    @classmethod
    def from_counts(cls, per_family: Mapping[str, Mapping[str, ConfusionCounts]],
                    totals: Mapping[str, ConfusionCounts]) -> ScoreTable:
        """The table of ``per_family`` counts (family -> method -> counts), then ``totals`` as ``all``."""
        return cls(tuple(ScoreRow(*row) for row in scored_rows(per_family, totals)))

    def scores(self, label: str, method: str) -> SegmentationScores:
        """The scores of ``method`` on ``label`` (a family or ``all``)."""
        return next(row.scores for row in self.rows if (row.label, row.method) == (label, method))

    def lines(self) -> tuple[str, ...]:
        """Header, rule, then one line per family and method: each F1 exact and within
        :data:`~caustic_ros.core.metrics.BOUNDARY_TOLERANCE_PX`, accuracy in %, bright objects flagged."""
        rows = tuple(f"{row.label:<28} {row.method:<14} {100 * row.scores.caustic_f1:>9.2f}% "
                     f"{100 * row.scores.caustic_f1_tolerant:>10.2f}% {100 * row.scores.non_caustic_f1:>14.2f}% "
                     f"{100 * row.scores.non_caustic_f1_tolerant:>10.2f}% {100 * row.scores.accuracy:>8.2f}% "
                     f"{percent(row.scores.bright_false_positive):>14}" for row in self.rows)
        return (_TABLE_HEADER, "-" * len(_TABLE_HEADER), *rows)

    def report(self) -> dict[str, dict[str, dict[str, float]]]:
        """``{family or "all": {method: scores as a dict}}`` for JSON."""
        table: dict[str, dict[str, dict[str, float]]] = {}
        for row in self.rows:
            table.setdefault(row.label, {})[row.method] = dataclasses.asdict(row.scores)
        return table


def _long_side(long_side: int | None) -> int:
    from caustic_ros.core.segmentation import DEFAULT_INFERENCE_LONG_SIDE

    return DEFAULT_INFERENCE_LONG_SIDE if long_side is None else long_side


def _targets_line(scores: SegmentationScores, bright_flagged: str) -> str:
    return (f"targets: caustic F1 >= 90 % (got {100 * scores.caustic_f1:.2f} %), non-caustic F1 >= 97 % "
            f"(got {100 * scores.non_caustic_f1:.2f} %), bright objects flagged <= 5 % (got {bright_flagged})")


def _physical_targets_line(scores: SegmentationScores, baseline: SegmentationScores) -> str:
    return (f"targets (physical truth): caustic F1 >= {100 * MIN_CAUSTIC_F1:g} % (got {100 * scores.caustic_f1:.2f} "
            f"%), non-caustic F1 >= {100 * MIN_NON_CAUSTIC_F1:g} % (got {100 * scores.non_caustic_f1:.2f} %), unlit "
            f"bright objects flagged <= {100 * MAX_BRIGHT_FLAGGED:g} % (got {percent(scores.bright_false_positive)}, "
            f"threshold baseline {percent(baseline.bright_false_positive)})")


def _merged(per_family: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """Per-method counts (anything with ``merge``) summed over the families."""
    totals: dict[str, Any] = {}
    for counts in per_family.values():
        for method, count in counts.items():
            totals.setdefault(method, type(count)()).merge(count)
    return totals


@dataclasses.dataclass(frozen=True)
class FrameEvaluationConfig:
    """What :class:`FrameEvaluation` renders and how the model runs.

    Attributes:
        model_path: ONNX model; empty for the shipped one.
        families: scene families to render; None for those the model never saw.
        frames: frames per family.
        width, height: frame size in pixels.
        seed: evaluation seed.
        threshold: probability threshold of the model (the brightness baseline keeps 0.5).
        threads: onnxruntime intra-op threads.
        long_side: longer image side the model runs at, 0 for the frame's own size, None
            for the mask stage's default.
        sliding_window: also score the paper's sliding window.
        examples: keep image | reference | truths | predictions | flattened tiles of the
            first two frames per family.
        wide_world: render the frames in the widened world (:func:`render_eval_frames`).
    """

    model_path: str = ""
    families: tuple[str, ...] | None = None
    frames: int = 12
    width: int = 640
    height: int = 480
    seed: int = EVAL_SEED_BASE
    threshold: float = 0.5
    threads: int = 2
    long_side: int | None = None
    sliding_window: bool = False
    examples: bool = False
    wide_world: bool = False


@dataclasses.dataclass(frozen=True)
class FrameEvaluationResult:
    """Scores of the model and its baselines on rendered frames.

    Attributes:
        model_path: the ONNX file scored.
        trained_on: the families its metadata names (``unknown`` when it names none).
        families: the families scored.
        frames: frames per family.
        width, height: frame size.
        seed: evaluation seed.
        working_size: ``(w, h)`` the network ran at.
        table: mask scores per family and method against the physical truth.
        paper_table: the same against the paper's label.
        flattening: flattened frames against the calm reference, per family and method
            (:mod:`caustic_ros.evaluation.light_field_evaluation`).
        wide_world: the frames were rendered in the widened world.
        examples: contact sheet (image | reference | truths | model overlay | threshold |
            flattened), (H, W, 3) uint8 BGR, or None when not asked for.
    """

    model_path: Path
    trained_on: str
    families: tuple[str, ...]
    frames: int
    width: int
    height: int
    seed: int
    working_size: tuple[int, int]
    table: ScoreTable
    paper_table: ScoreTable
    flattening: FlatteningTable
    wide_world: bool = False
    examples: np.ndarray | None = dataclasses.field(default=None, compare=False, repr=False)

    def lines(self) -> tuple[str, ...]:
        """The mask scores against both truths, the model's against the targets, then the flattening."""
        from caustic_ros.core.light_field import GAIN_THRESHOLD

        return (f"masks against the physical truth (caustic where the light is >= {1 + GAIN_THRESHOLD:g}x a calm "
                f"surface's):",
                *self.table.lines(),
                _physical_targets_line(self.table.scores("all", "model"), self.table.scores("all", "threshold")),
                "masks against the paper's label (the R-CAUSTIC difference mask):",
                *self.paper_table.lines(),
                *self.flattening.lines())

    def report(self) -> dict[str, object]:
        """The figures for JSON: ``scores`` against the physical truth, ``paper_label_scores``, ``flattening``."""
        return {"model": str(self.model_path), "trained_on": self.trained_on, "families": list(self.families),
                "frames_per_family": self.frames, "size": [self.width, self.height], "seed": self.seed,
                "wide_world": self.wide_world, "working_size": list(self.working_size), "truth": PHYSICAL,
                "scores": self.table.report(), "paper_label_scores": self.paper_table.report(),
                "targets": {"min_caustic_f1": MIN_CAUSTIC_F1, "min_non_caustic_f1": MIN_NON_CAUSTIC_F1,
                            "max_bright_flagged": MAX_BRIGHT_FLAGGED, "tolerance_px": BOUNDARY_TOLERANCE_PX},
                "flattening": self.flattening.report()}


class FrameEvaluation:
    """The model, the brightness threshold (and the sliding window) on the same rendered frames.

    Opening it opens the model's onnxruntime sessions and resolves the families, so that a
    bad model or family fails before anything is rendered.

    Raises:
        ModelError: the model cannot be opened.
        ConfigError: an unknown family, or no family left to evaluate on.
    """

    def __init__(self, config: FrameEvaluationConfig) -> None:
        from caustic_ros.core.segmentation import OnnxSegmenter, ThresholdSegmenter
        from caustic_ros.evaluation.families import TRAIN_FAMILIES_KEY

        self.config = config
        long_side = _long_side(config.long_side)
        self.model = OnnxSegmenter(config.model_path or None, threads=config.threads, inference_long_side=long_side)
        self.methods: dict[str, Segmenter] = {"model": self.model, "threshold": ThresholdSegmenter()}
        if config.sliding_window:
            self.methods["model-sliding"] = OnnxSegmenter(config.model_path or None, threads=config.threads,
                                                          sliding_window=True, inference_long_side=long_side)
        self.families = evaluation_families(self.model.metadata, config.families)
        self.trained_on = self.model.metadata.get(TRAIN_FAMILIES_KEY, "unknown")

    def lines(self) -> tuple[str, ...]:
        """What is about to be scored: the model, its training families, the frames and the working size."""
        config = self.config
        working = "x".join(map(str, self.model.working_size(config.width, config.height)))
        world = ", widened world" if config.wide_world else ""
        return (f"model {self.model.path.name}; trained on: {self.trained_on}",
                f"evaluating on: {', '.join(self.families)} ({config.frames} frames each, "
                f"{config.width}x{config.height}, seed {config.seed}{world}); the model runs at {working}")

    def _model_gain(self, image: np.ndarray) -> np.ndarray | None:
        """The model's gain field of ``image``, None for a model that predicts a mask."""
        import numpy as np

        from caustic_ros.core.light_field import GAIN_RANGE

        if not self.model.predicts_gain:
            return None
        # Clipped in log space: an untrained model's log gain can overflow exp.
        low, high = np.log(np.asarray(GAIN_RANGE, np.float32))
        return np.exp(np.clip(self.model.log_gain(image), low, high))

    def run(self) -> FrameEvaluationResult:
        """Render every family's frames, score each method's masks against both truths and flatten them."""
        from caustic_ros.core.segmentation import mask_from_probability
        from caustic_ros.core.visualize import contact_sheet, overlay_mask
        from caustic_ros.evaluation.light_field_evaluation import (
            LOCAL_MEAN,
            MODEL,
            FlatteningCounts,
            FlatteningTable,
            flattened_views,
        )

        config = self.config
        truths = (PHYSICAL, PAPER_LABEL)
        counts: dict[str, dict[str, dict[str, ConfusionCounts]]] = {truth: {} for truth in truths}
        flattening: dict[str, dict[str, FlatteningCounts]] = {}
        example_rows = []
        for family in self.families:
            for truth in truths:
                counts[truth][family] = {name: ConfusionCounts() for name in self.methods}
            flattening[family] = {}
            frames = render_eval_frames(family, config.frames, config.width, config.height, config.seed,
                                        wide_world=config.wide_world)
            for index, frame in enumerate(frames):
                # The brightness baseline has no probability scale of its own to tune.
                predictions = {name: mask_from_probability(segmenter.probability(frame.image),
                                                           config.threshold if name != "threshold" else 0.5)
                               for name, segmenter in self.methods.items()}
                physical = physical_truth(frame)
                for truth, mask in ((PHYSICAL, physical), (PAPER_LABEL, frame.mask)):
                    objects = unlit_bright_objects(frame, truth)
                    for name, predicted in predictions.items():
                        counts[truth][family][name].add(predicted, mask, objects)
                views = flattened_views(frame.image, frame.gain, self._model_gain(frame.image))
                for method, view in views.items():
                    flattening[family].setdefault(method, FlatteningCounts()).add(view, frame.image, frame.reference,
                                                                                  physical)
                if config.examples and index < 2:
                    example_rows.append([frame.image, frame.reference, physical.astype("uint8") * 255, frame.mask,
                                         overlay_mask(frame.image, predictions["model"]), predictions["threshold"],
                                         *([views[MODEL]] if MODEL in views else []), views[LOCAL_MEAN]])
        titles = ["image", "calm reference", "physical truth", "paper label", "model overlay", "threshold",
                  *(["flattened: model"] if self.model.predicts_gain else []), "flattened: local mean"]
        examples = contact_sheet(example_rows, titles=titles) if config.examples else None
        tables = {truth: ScoreTable.from_counts(counts[truth], _merged(counts[truth])) for truth in truths}
        return FrameEvaluationResult(
            model_path=self.model.path, trained_on=self.trained_on, families=self.families, frames=config.frames,
            width=config.width, height=config.height, seed=config.seed,
            working_size=self.model.working_size(config.width, config.height),
            table=tables[PHYSICAL], paper_table=tables[PAPER_LABEL],
            flattening=FlatteningTable.from_counts(flattening, _merged(flattening)), wide_world=config.wide_world,
            examples=examples)


@dataclasses.dataclass(frozen=True)
class VideoEvaluationConfig:
    """What :class:`VideoEvaluation` renders and how the models run.

    Attributes:
        model_path: the video model (ONNX, taking a temporal reference).
        families: scene families to render; None for those the model never saw.
        sequences: sequences per family.
        sequence_frames: frames per sequence; the first :data:`VIDEO_WARM_UP_FRAMES` fill
            the history and are not scored.
        width, height: frame size in pixels.
        seed: evaluation seed.
        threshold: probability threshold of both models.
        threads: onnxruntime intra-op threads.
        long_side: as in :class:`FrameEvaluationConfig`.
        examples: keep image | reference | truth | video | single-image tiles of the last
            frame of each family's first sequence.
    """

    model_path: str = ""
    families: tuple[str, ...] | None = None
    sequences: int = 4
    sequence_frames: int = 30
    width: int = 640
    height: int = 480
    seed: int = EVAL_SEED_BASE
    threshold: float = 0.5
    threads: int = 2
    long_side: int | None = None
    examples: bool = False


@dataclasses.dataclass(frozen=True)
class VideoEvaluationResult:
    """Scores of the video model, the single-image model and the threshold on the same sequences.

    Attributes:
        model_path, trained_on, families, width, height, seed: as in :class:`FrameEvaluationResult`.
        sequences: sequences per family.
        sequence_frames: frames per sequence.
        table: scores per family and method (``video``, ``single-image``, ``threshold``).
        temporal_frames: earlier frames a full temporal reference is built from.
        reference_frames: earlier frames each scored frame's reference was built from.
        registration_restarts: times a camera stream's history restarted after a failed registration.
        examples: contact sheet, (H, W, 3) uint8 BGR, or None when not asked for.
    """

    model_path: Path
    trained_on: str
    families: tuple[str, ...]
    sequences: int
    sequence_frames: int
    width: int
    height: int
    seed: int
    table: ScoreTable
    temporal_frames: int
    reference_frames: tuple[int, ...]
    registration_restarts: int
    examples: np.ndarray | None = dataclasses.field(default=None, compare=False, repr=False)

    @property
    def reference_frames_mean(self) -> float:
        """Mean number of earlier frames in the scored frames' references."""
        return sum(self.reference_frames) / max(1, len(self.reference_frames))

    def lines(self) -> tuple[str, ...]:
        """The score table, how full the temporal references were, and the video model against the targets."""
        full = sum(1 for depth in self.reference_frames if depth == self.temporal_frames)
        overall = self.table.scores("all", "video")
        return (*self.table.lines(),
                f"temporal reference: {full} of {len(self.reference_frames)} scored frames had all "
                f"{self.temporal_frames} earlier frames, mean {self.reference_frames_mean:.2f}; registration "
                f"restarted {self.registration_restarts} times",
                _targets_line(overall, percent(overall.bright_false_positive)))

    def report(self) -> dict[str, object]:
        """The figures for JSON."""
        return {"model": str(self.model_path), "trained_on": self.trained_on, "families": list(self.families),
                "sequences": self.sequences, "sequence_frames": self.sequence_frames,
                "size": [self.width, self.height], "seed": self.seed, "scores": self.table.report(),
                "reference_frames_mean": self.reference_frames_mean,
                "registration_restarts": self.registration_restarts}


class VideoEvaluation:
    """A video model through the mask processor on moving-camera sequences, next to the single-image model.

    Raises:
        ConfigError: too few sequences or frames, a model that takes no temporal reference,
            an unknown family, or no family left to evaluate on.
        ModelError: a model cannot be opened.
    """

    NAMES = ("video", "single-image", "threshold")

    def __init__(self, config: VideoEvaluationConfig) -> None:
        from caustic_ros.core.segmentation import OnnxSegmenter
        from caustic_ros.errors import ConfigError
        from caustic_ros.evaluation.families import TRAIN_FAMILIES_KEY
        from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor

        if config.sequence_frames <= VIDEO_WARM_UP_FRAMES or config.sequences < 1:
            msg = f"--video needs --sequences >= 1 and --sequence-frames > {VIDEO_WARM_UP_FRAMES}"
            raise ConfigError(msg)
        self.config = config
        long_side = _long_side(config.long_side)
        self.video = MaskProcessor(MaskConfig(model_path=config.model_path, threads=config.threads,
                                              threshold=config.threshold, inference_long_side=long_side))
        if not self.video.temporal:
            msg = f"{self.video.segmenter.name} is not a video model (it takes no temporal reference)"
            raise ConfigError(msg)
        assert isinstance(self.video.segmenter, OnnxSegmenter)
        self.segmenter = self.video.segmenter
        self.single = OnnxSegmenter(None, threads=config.threads, inference_long_side=long_side)
        self.families = evaluation_families(self.segmenter.metadata, config.families)
        self.trained_on = self.segmenter.metadata.get(TRAIN_FAMILIES_KEY, "unknown")

    def lines(self) -> tuple[str, ...]:
        """What is about to be scored: the model, its training families and the sequences."""
        config = self.config
        return (f"video model {self.segmenter.path.name}; trained on: {self.trained_on}",
                f"evaluating on: {', '.join(self.families)} ({config.sequences} sequences of "
                f"{config.sequence_frames} frames each at {VIDEO_RATE_HZ:g} Hz, {config.width}x{config.height}, "
                f"seed {config.seed}; the first {VIDEO_WARM_UP_FRAMES} frames of each sequence fill the history "
                f"and are not scored)")

    def run(self) -> VideoEvaluationResult:
        """Render every family's sequences, run them through the processor and score the three methods."""
        from caustic_ros.core.segmentation import ThresholdSegmenter, mask_from_probability
        from caustic_ros.core.visualize import contact_sheet, overlay_mask

        config = self.config
        per_family = {family: {name: ConfusionCounts() for name in self.NAMES} for family in self.families}
        totals = {name: ConfusionCounts() for name in self.NAMES}
        depths: list[int] = []
        example_rows = []
        threshold = ThresholdSegmenter()
        for family in self.families:
            for sequence in range(config.sequences):
                stream = f"{family}/{sequence}"
                frames = render_eval_sequence(family, sequence, config.sequence_frames, config.width, config.height,
                                              config.seed)
                for k, (time_s, frame) in enumerate(frames):
                    result = self.video.process(frame.image, stream=stream, stamp_s=time_s)
                    if k < VIDEO_WARM_UP_FRAMES:
                        continue
                    depths.append(result.reference_frames)
                    truth, objects = frame.mask, frame.unlit_bright_objects
                    predictions = {
                        "video": result.mask,
                        "single-image": mask_from_probability(self.single.probability(frame.image), config.threshold),
                        "threshold": mask_from_probability(threshold.probability(frame.image)),
                    }
                    for name, predicted in predictions.items():
                        per_family[family][name].add(predicted, truth, objects)
                    if config.examples and sequence == 0 and k == config.sequence_frames - 1:
                        example_rows.append([frame.image, result.reference, frame.mask,
                                             overlay_mask(frame.image, result.mask),
                                             overlay_mask(frame.image, predictions["single-image"])])
            for name in self.NAMES:
                totals[name].merge(per_family[family][name])
        restarts = sum(self.video.history(f"{family}/{n}").resets
                       for family in self.families for n in range(config.sequences))
        examples = (contact_sheet(example_rows, titles=["image", "temporal reference", "ground truth", "video model",
                                                        "single-image model"])
                    if config.examples else None)
        return VideoEvaluationResult(
            model_path=self.segmenter.path, trained_on=self.trained_on, families=self.families,
            sequences=config.sequences, sequence_frames=config.sequence_frames, width=config.width,
            height=config.height, seed=config.seed, table=ScoreTable.from_counts(per_family, totals),
            temporal_frames=self.video.config.temporal_frames, reference_frames=tuple(depths),
            registration_restarts=restarts, examples=examples)


@dataclasses.dataclass(frozen=True)
class SplitTraining:
    """One cross-family split's model to train: synthetic frames of ``families`` into ``model_path``.

    Attributes:
        index: the split's number, 1-based, in :data:`CROSS_FAMILY_SPLITS`.
        families: synthetic families to train on.
        frames: synthetic training frames.
        minutes: training budget.
        threads: torch threads.
        seed: training seed (the split's number, so that splits differ).
        model_path: where the ONNX model goes (replaced if there).
    """

    index: int
    families: tuple[str, ...]
    frames: int
    minutes: float
    threads: int
    seed: int
    model_path: Path


#: Trains one split's model and returns an exit status, 0 for success; ``caustic-ros eval``
#: runs ``caustic-ros train`` with the shipped model's recipe.
TrainSplit = Callable[[SplitTraining], int]


@dataclasses.dataclass(frozen=True)
class CrossFamilyConfig:
    """What :func:`evaluate_cross_family` trains and scores.

    Attributes:
        splits: 1-based numbers of the :data:`CROSS_FAMILY_SPLITS` to run; empty for all.
        train_minutes: training budget per split.
        train_frames: synthetic training frames per split.
        frames: scored frames per test family.
        width, height: scored frame size.
        seed: evaluation seed.
        threads: torch and onnxruntime threads.
        long_side: as in :class:`FrameEvaluationConfig`.
        work_dir: where the split models are written.
    """

    splits: tuple[int, ...] = ()
    train_minutes: float = 10.0
    train_frames: int = 240
    frames: int = 12
    width: int = 640
    height: int = 480
    seed: int = EVAL_SEED_BASE
    threads: int = 2
    long_side: int | None = None
    work_dir: Path = Path("out/cross_family")


@dataclasses.dataclass(frozen=True)
class CrossFamilyRow:
    """One split's scores of one method on its test families."""

    train_families: tuple[str, ...]
    test_families: tuple[str, ...]
    method: str
    scores: SegmentationScores


@dataclasses.dataclass(frozen=True)
class CrossFamilyResult:
    """The split models and the threshold on each split's test families (paper Table 1 layout)."""

    rows: tuple[CrossFamilyRow, ...]
    train_minutes: float
    frames: int
    width: int
    height: int

    def lines(self) -> tuple[str, ...]:
        """Header, then one line per split and method."""
        header = (f"{'training families':<42} {'testing families':<42} {'method':<10} {'caustic F1':>10} "
                  f"{'non-caustic F1':>15} {'accuracy':>9} {'bright flagged':>15}")
        return (header, *(f"{','.join(row.train_families):<42} {','.join(row.test_families):<42} {row.method:<10} "
                          f"{100 * row.scores.caustic_f1:>9.2f}% {100 * row.scores.non_caustic_f1:>14.2f}% "
                          f"{100 * row.scores.accuracy:>8.2f}% {percent(row.scores.bright_false_positive):>15}"
                          for row in self.rows))

    def report(self) -> dict[str, object]:
        """The figures for JSON."""
        rows = [{"train": list(row.train_families), "test": list(row.test_families), "method": row.method,
                 **dataclasses.asdict(row.scores)} for row in self.rows]
        return {"cross_family": rows, "train_minutes": self.train_minutes, "frames_per_family": self.frames,
                "size": [self.width, self.height]}


def evaluate_cross_family(config: CrossFamilyConfig, train: TrainSplit,
                          announce: Callable[[str], None] | None = None) -> CrossFamilyResult:
    """Train one model per split with ``train`` and score it and the threshold on the split's test families.

    Args:
        config: the splits, training budget and scored frames.
        train: trains one split's model (see :data:`TrainSplit`).
        announce: called with one line before each split trains (training takes minutes).

    Raises:
        ConfigError: a split's training failed.
    """
    from caustic_ros.core.segmentation import OnnxSegmenter, ThresholdSegmenter
    from caustic_ros.errors import ConfigError

    config.work_dir.mkdir(parents=True, exist_ok=True)
    rows: list[CrossFamilyRow] = []
    for index, (train_families, test_families) in enumerate(CROSS_FAMILY_SPLITS, start=1):
        if config.splits and index not in config.splits:
            continue
        model_path = config.work_dir / f"split{index}.onnx"
        if announce is not None:
            announce(f"split {index}: training on {', '.join(train_families)} for {config.train_minutes:g} min")
        status = train(SplitTraining(index=index, families=train_families, frames=config.train_frames,
                                     minutes=config.train_minutes, threads=config.threads, seed=index,
                                     model_path=model_path))
        if status != 0:
            msg = f"training split {index} failed"
            raise ConfigError(msg)
        segmenters: dict[str, Segmenter] = {
            "model": OnnxSegmenter(model_path, threads=config.threads,
                                   inference_long_side=_long_side(config.long_side)),
            "threshold": ThresholdSegmenter()}
        counts = score_families(segmenters, test_families, config.frames, config.width, config.height, config.seed)
        rows.extend(CrossFamilyRow(train_families, test_families, name, counts[name].scores())
                    for name in ("model", "threshold"))
    return CrossFamilyResult(rows=tuple(rows), train_minutes=config.train_minutes, frames=config.frames,
                             width=config.width, height=config.height)
