"""What ``caustic-ros eval --features --odometry`` measures: the stereo stages on held-out seabeds.

Sequences are rendered at 10 Hz from the seabed families the segmentation model's metadata
says it never saw (:mod:`caustic_ros.evaluation.families`: seagrass and boulders for the
shipped model), which no feature or odometry default was tuned on either
(:mod:`caustic_ros.core.features` measured the training families only). Three experiments:

- ``--features``, the paper's Fig. 2.7 experiment on static sequences
  (:mod:`caustic_ros.evaluation.held_out_matching`), and the published features' quality on
  moving sequences through the mask and feature stages
  (:mod:`caustic_ros.evaluation.feature_quality`);
- ``--odometry``, the stereo odometry's ATE and RPE on the same moving sequences, for the
  caustic-free references, the caustic frames unmasked and the default
  (:mod:`caustic_ros.evaluation.odometry_evaluation`).

The moving sequences are rendered once for both; every condition runs through its own
stereo stages (:mod:`caustic_ros.evaluation.stage_runs`). With ``stress``, the held-out
stress conditions of :mod:`caustic_ros.evaluation.stress_conditions` (a weak seabed with
one strong object; lawnmower, orbit and hover paths with rotation and range) run too, each
a row of its own beside the families. Every figure of every sequence, and per family and
stress condition the mean next to the worst sequence, is in
:mod:`caustic_ros.evaluation.sequence_figures`. ``sweep`` adds the stereo matching's
altitude sweep (:mod:`caustic_ros.evaluation.stereo_sweep`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.mask_evaluation import EVAL_SEED_BASE

if TYPE_CHECKING:
    from caustic_ros.evaluation.feature_quality import FeatureQualityResult
    from caustic_ros.evaluation.held_out_matching import HeldOutMatching
    from caustic_ros.evaluation.odometry_evaluation import OdometryEvaluationResult
    from caustic_ros.evaluation.sequence_figures import SequenceFiguresResult
    from caustic_ros.evaluation.stereo_sequences import StereoSample, StereoSequence
    from caustic_ros.evaluation.stereo_sweep import StereoSweepResult
    from caustic_ros.pipeline.feature_stage import StereoFeatureSet

# The experiments' modules render and run the stages; they are imported where used, so that
# the command line (which reads the defaults below) starts without them.

#: Default run: two sequences per family, of the odometry's shortest length
#: (:data:`~caustic_ros.evaluation.stereo_sequences.ODOMETRY_MIN_SECONDS`), at 640x480.
DEFAULT_SEQUENCES = 2
DEFAULT_SECONDS = 5.0
DEFAULT_SIZE = (640, 480)
#: Forward speed of the moving rig, as the synthetic dive bags fly.
DEFAULT_SPEED_MPS = 0.2
#: Stereo pairs per altitude and family of the altitude sweep.
DEFAULT_SWEEP_FRAMES = 5


@dataclasses.dataclass(frozen=True)
class StereoEvaluationConfig:
    """What to measure and on how much.

    Attributes:
        features: run the Fig. 2.7 experiment and the feature quality.
        odometry: run the odometry.
        families: scene families; None for those the model never saw.
        sequences: moving (and static) sequences per family.
        seconds: duration of each moving sequence; the static ones last the longest frame
            separation that fits within it.
        size: ``(width, height)`` of the frames.
        seed: seed of the first sequence of a family; the others follow it.
        separations_s: frame separations of the Fig. 2.7 pairs (those longer than
            ``seconds`` are left out); None for the experiment's
            (:data:`~caustic_ros.evaluation.matching_experiment.DEFAULT_SEPARATIONS_S`).
        speed_mps: forward speed of the moving rig.
        model_path: ONNX model of the mask stage; empty for the shipped one.
        threads: onnxruntime threads of the mask stage.
        feature_flatten: the features divide a light-field model's caustic gain out before
            normalising by the local mean (``feature_flatten``, the default); off, they only
            normalise. A mask-only model gives no gain: its frames are only normalised.
        stress: names of the stress conditions to run beside the families
            (:data:`~caustic_ros.evaluation.stress_conditions.STRESS_NAMES`), each ``sequences`` times.
        stress_seconds: duration of each stress sequence; None for each condition's own.
        sweep: run the stereo matching's altitude sweep on the families.
        sweep_frames: stereo pairs per altitude and family of the sweep.
    """

    features: bool = True
    odometry: bool = True
    families: tuple[str, ...] | None = None
    sequences: int = DEFAULT_SEQUENCES
    seconds: float = DEFAULT_SECONDS
    size: tuple[int, int] = DEFAULT_SIZE
    seed: int = EVAL_SEED_BASE
    separations_s: tuple[float, ...] | None = None
    speed_mps: float = DEFAULT_SPEED_MPS
    model_path: str = ""
    threads: int = 2
    feature_flatten: bool = True
    stress: tuple[str, ...] = ()
    stress_seconds: float | None = None
    sweep: bool = False
    sweep_frames: int = DEFAULT_SWEEP_FRAMES

    def __post_init__(self) -> None:
        from caustic_ros.evaluation.stress_conditions import stress_condition

        if not (self.features or self.odometry or self.sweep):
            msg = "nothing to evaluate: ask for features, odometry, the stereo sweep or several"
            raise ConfigError(msg)
        for name in self.stress:
            stress_condition(name)
        if self.stress and not (self.features or self.odometry):
            msg = "the stress conditions are sequences of the features and odometry: ask for either or both"
            raise ConfigError(msg)
        if self.stress_seconds is not None and not self.stress_seconds >= 1.0:
            msg = f"stress sequences must last at least 1 s, got {self.stress_seconds} s"
            raise ConfigError(msg)
        if self.sweep_frames < 1:
            msg = f"the stereo sweep needs at least 1 pair per altitude, got {self.sweep_frames}"
            raise ConfigError(msg)
        if self.sequences < 1:
            msg = f"need at least 1 sequence per family, got {self.sequences}"
            raise ConfigError(msg)
        if not self.seconds >= 1.0:
            msg = f"moving sequences must last at least 1 s (the relative pose error's step), got {self.seconds} s"
            raise ConfigError(msg)
        if self.features and not self.matching_separations_s:
            msg = (f"no Fig. 2.7 frame separation fits in {self.seconds:g} s "
                   f"(separations {', '.join(f'{s:g}' for s in self._separations())} s)")
            raise ConfigError(msg)

    def _separations(self) -> tuple[float, ...]:
        from caustic_ros.evaluation.matching_experiment import DEFAULT_SEPARATIONS_S

        return DEFAULT_SEPARATIONS_S if self.separations_s is None else tuple(self.separations_s)

    @property
    def matching_separations_s(self) -> tuple[float, ...]:
        """The separations of the Fig. 2.7 pairs that fit within ``seconds``."""
        return tuple(s for s in self._separations() if 0.0 < s <= self.seconds + 1e-9)

    def seeds(self) -> tuple[int, ...]:
        """The seeds of a family's sequences."""
        return tuple(self.seed + index for index in range(self.sequences))


@dataclasses.dataclass(frozen=True)
class StereoEvaluationResult:
    """Every experiment that ran, with the setting.

    Attributes:
        config: what was asked for.
        families: the families evaluated.
        trained_on: the families the model's metadata names.
        matching: the Fig. 2.7 experiment (``features``), else None.
        feature_quality: the published features' quality (``features``), else None.
        odometry: the odometry's ATE and RPE (``odometry``), else None.
        seconds: wall time of the whole run.
        sequence_figures: every moving sequence's figures, and per family and stress
            condition their mean and worst (``features`` or ``odometry``), else None.
        sweep: the stereo matching's altitude sweep (``sweep``), else None.
    """

    config: StereoEvaluationConfig
    families: tuple[str, ...]
    trained_on: str
    matching: HeldOutMatching | None
    feature_quality: FeatureQualityResult | None
    odometry: OdometryEvaluationResult | None
    seconds: float
    sequence_figures: SequenceFiguresResult | None = None
    sweep: StereoSweepResult | None = None

    @property
    def verdicts(self) -> dict[str, bool | None]:
        """Each experiment's target verdict (None where it did not run or could not be judged)."""
        return {"matching": self.matching.meets_target if self.matching else None,
                "feature_quality": self.feature_quality.meets_targets if self.feature_quality else None,
                "odometry": self.odometry.meets_targets if self.odometry else None,
                "stereo_sweep": self.sweep.meets_target if self.sweep else None}

    def lines(self) -> tuple[str, ...]:
        """Every experiment's table, a blank line between them, and the run's wall time."""
        blocks = [block.lines() for block in (self.matching, self.feature_quality, self.odometry,
                                              self.sequence_figures, self.sweep)
                  if block is not None]
        lines: list[str] = []
        for block in blocks:
            lines.extend([*block, ""])
        lines.append(f"stereo evaluation took {self.seconds:.0f} s")
        return tuple(lines)

    def report(self) -> dict[str, Any]:
        """JSON-ready results of every experiment that ran."""
        config = self.config
        return {"families": list(self.families), "trained_on": self.trained_on,
                "config": {"sequences": config.sequences, "seconds": config.seconds, "size": list(config.size),
                           "seed": config.seed, "separations_s": list(config.matching_separations_s),
                           "speed_mps": config.speed_mps, "rate_hz": 10.0, "stress": list(config.stress),
                           "stress_seconds": config.stress_seconds, "sweep_frames": config.sweep_frames},
                "matching": self.matching.report() if self.matching else None,
                "feature_quality": self.feature_quality.report() if self.feature_quality else None,
                "odometry": self.odometry.report() if self.odometry else None,
                "sequence_figures": self.sequence_figures.report() if self.sequence_figures else None,
                "stereo_sweep": self.sweep.report() if self.sweep else None,
                "verdicts": self.verdicts, "seconds": self.seconds}


class StereoEvaluation:
    """The experiments of one configuration.

    Opening it opens the mask stage's model and resolves the families, so that a bad model
    or family fails before anything is rendered.

    Raises:
        ModelError: the model cannot be opened.
        ConfigError: an unknown family, or no family left to evaluate on.
    """

    def __init__(self, config: StereoEvaluationConfig) -> None:
        from caustic_ros.evaluation.mask_evaluation import evaluated_model
        from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor

        self.config = config
        self.processor = MaskProcessor(MaskConfig(model_path=config.model_path, threads=config.threads))
        #: The features divide the gain out: asked for, and a light-field model to give it.
        self.flattens = config.feature_flatten and self.processor.predicts_gain
        model = evaluated_model(self.processor, config.families)
        self.model_name, self.trained_on, self.families = model.name, model.trained_on, model.families

    def lines(self) -> tuple[str, ...]:
        """What is about to run."""
        config = self.config
        width, height = config.size
        parts = [name for name, on in (("features", config.features), ("odometry", config.odometry),
                                       ("stereo sweep", config.sweep)) if on]
        lines = [f"model {self.model_name}; trained on: {self.trained_on}",
                 f"stereo evaluation ({', '.join(parts)}) on: {', '.join(self.families)}; {config.sequences} "
                 f"sequences per family, {config.seconds:g} s at 10 Hz, {width}x{height}, seeds from {config.seed}; "
                 f"features {'flatten the light field, then ' if self.flattens else ''}normalise by the local mean"]
        if config.stress:
            from caustic_ros.evaluation.stress_conditions import stress_condition

            for name in config.stress:
                condition = stress_condition(name)
                seconds = condition.seconds if config.stress_seconds is None else config.stress_seconds
                lines.append(f"stress condition {name}: {config.sequences} sequences of {seconds:g} s, "
                             f"{condition.description}"
                             + ("" if condition.family else f", over {', '.join(self.families)} in turn"))
        return tuple(lines)

    def moving_sequences(self) -> list[StereoSequence]:
        """The moving sequences, family by family."""
        from caustic_ros.evaluation.stereo_sequences import stereo_sequence

        config = self.config
        return [stereo_sequence(family, seconds=config.seconds, seed=seed, size=config.size,
                                speed_mps=config.speed_mps) for family in self.families for seed in config.seeds()]

    def static_sequences(self) -> list[StereoSequence]:
        """The static sequences of the Fig. 2.7 experiment, family by family."""
        from caustic_ros.evaluation.stereo_sequences import stereo_sequence

        config = self.config
        seconds = max(config.matching_separations_s)
        return [stereo_sequence(family, seconds=seconds, seed=seed, size=config.size, static=True)
                for family in self.families for seed in config.seeds()]

    def stress_sequences(self) -> list[tuple[str, StereoSequence]]:
        """The stress conditions' sequences with their condition's name, condition by condition."""
        from caustic_ros.evaluation.stress_conditions import stress_condition, stress_sequences

        config = self.config
        return [(name, sequence) for name in config.stress
                for sequence in stress_sequences(stress_condition(name), families=self.families,
                                                 sequences=config.sequences, seed=config.seed, size=config.size,
                                                 seconds=config.stress_seconds)]

    def run(self, announce: Callable[[str], None] | None = None) -> StereoEvaluationResult:
        """Render every sequence and run the experiments asked for.

        Args:
            announce: called with a line after each sequence (progress), or None.
        """
        from caustic_ros.core.features import FeatureConfig
        from caustic_ros.evaluation.feature_quality import FeatureQualityCollector
        from caustic_ros.evaluation.held_out_matching import run_held_out_matching
        from caustic_ros.evaluation.odometry_evaluation import OdometryEvaluationResult, odometry_row
        from caustic_ros.evaluation.sequence_figures import SequenceFigureCollector, sequence_figures_result
        from caustic_ros.evaluation.stage_runs import CONDITIONS, run_stages_on_sequence
        from caustic_ros.evaluation.stereo_sweep import run_stereo_sweep
        from caustic_ros.pipeline.stage import MaskStage
        from caustic_ros.pipeline.stage_registry import DEFAULT_STAGES, stereo_stage_factory

        config = self.config
        say = announce or (lambda line: None)
        start = time.perf_counter()
        matching = None
        mask_stage = MaskStage(self.processor)
        features = FeatureConfig(flatten=config.feature_flatten)
        sweep = None
        if config.sweep:
            sweep = run_stereo_sweep(self.families, mask_stage, frames=config.sweep_frames, seed=config.seed,
                                     size=config.size, stage_factory=stereo_stage_factory(("masks", "features"),
                                                                                          features=features),
                                     announce=say)
        if not (config.features or config.odometry):
            return StereoEvaluationResult(config=config, families=self.families, trained_on=self.trained_on,
                                          matching=None, feature_quality=None, odometry=None,
                                          seconds=time.perf_counter() - start, sweep=sweep)
        if config.features:
            statics = self.static_sequences()
            matching = run_held_out_matching(statics, lambda image: self.processor.process(image).caustic_mask,
                                             separations_s=config.matching_separations_s, features=features,
                                             gain=lambda image: self.processor.process(image).gain)
            say(f"Fig. 2.7 experiment on {len(statics)} static sequences: {time.perf_counter() - start:.0f} s")
        stages = DEFAULT_STAGES if config.odometry else ("masks", "features")
        factory = stereo_stage_factory(stages, features=features)
        collector = FeatureQualityCollector() if config.features else None
        per_sequence = SequenceFigureCollector()

        def on_features(condition: str, sample: StereoSample, value: StereoFeatureSet) -> None:
            if collector is not None:
                collector(condition, sample, value)
            per_sequence(condition, sample, value)

        odometry_rows = []
        moving: list[tuple[str, StereoSequence]] = [("", sequence) for sequence in self.moving_sequences()]
        for stress, sequence in moving + self.stress_sequences():
            began = time.perf_counter()
            group = stress or sequence.family
            label = (f"{sequence.family}/{sequence.seed}" if stress in ("", sequence.family)
                     else f"{stress}:{sequence.family}/{sequence.seed}")
            if collector is not None:
                collector.start_sequence(label, group, sequence.left_camera, sequence.right_camera,
                                         sequence.duration_s, stress=bool(stress))
            per_sequence.start_sequence(label, group, sequence.left_camera, sequence.right_camera)
            runs = run_stages_on_sequence(sequence, mask_stage=mask_stage, conditions=CONDITIONS,
                                          stage_factory=factory, on_features=on_features)
            if config.odometry:
                odometry_rows.extend(odometry_row(sequence, runs[condition], label=label, group=stress)
                                     for condition in CONDITIONS)
            failed = sum(run.failed for run in runs.values())
            say(f"{label}: {len(sequence)} stereo frames through {', '.join(stages)} under "
                f"{', '.join(CONDITIONS)}: {time.perf_counter() - began:.0f} s"
                + (f" ({failed} pairs refused)" if failed else ""))
        odometry = (OdometryEvaluationResult(rows=tuple(odometry_rows), seconds=config.seconds, image_size=config.size)
                    if config.odometry else None)
        figures = sequence_figures_result(per_sequence.figures(odometry_rows), stress_groups=config.stress)
        return StereoEvaluationResult(config=config, families=self.families, trained_on=self.trained_on,
                                      matching=matching,
                                      feature_quality=collector.result() if collector is not None else None,
                                      odometry=odometry, seconds=time.perf_counter() - start,
                                      sequence_figures=figures, sweep=sweep)


def evaluate_stereo(config: StereoEvaluationConfig, *,
                    announce: Callable[[str], None] | None = None) -> StereoEvaluationResult:
    """Open the evaluation of ``config`` and run it (see :class:`StereoEvaluation`)."""
    return StereoEvaluation(config).run(announce)

