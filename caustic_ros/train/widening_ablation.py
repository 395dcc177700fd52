"""Which widening of the synthetic world moves the held-out score (``caustic-ros train --widening-ablation``).

One light-field model is trained per variant of the world: every factor of
:func:`~caustic_ros.synth.scene.widened_scene`, none of them, and every factor but one.
The variants share the seed, so they render the same scenes frame for frame but for what
the left-out factor changes, and train from the same initial weights on the same patch
draws. Each model is scored on the families it did not see, in the default world and in
the widened one. A factor helps where leaving it out lowers the score.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from caustic_ros.core.metrics import SegmentationScores
from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.mask_evaluation import percent
from caustic_ros.synth.scene import WIDENING_FACTORS
from caustic_ros.train.augment import AugmentConfig
from caustic_ros.train.trainer import TrainConfig

ALL = "all"
NONE = "none"


def ablation_variants(factors: Sequence[str] = WIDENING_FACTORS) -> tuple[tuple[str, frozenset[str]], ...]:
    """``(name, factors)``: all of them, none, then all but each one."""
    every = frozenset(factors)
    return ((ALL, every), (NONE, frozenset()),
            *((f"all but {factor}", every - {factor}) for factor in factors))


@dataclasses.dataclass(frozen=True)
class AblationRow:
    """One variant's held-out scores in both worlds (model masks against the physical truth)."""

    variant: str
    factors: frozenset[str]
    default_world: SegmentationScores
    wide_world: SegmentationScores
    minutes: float


@dataclasses.dataclass(frozen=True)
class AblationResult:
    """The variants' scores; :meth:`lines` prints them with their difference to ``all``."""

    rows: tuple[AblationRow, ...]
    families: tuple[str, ...]
    held_out: tuple[str, ...]
    frames: int
    iterations: int
    eval_frames: int

    def lines(self) -> tuple[str, ...]:
        reference = next((row for row in self.rows if row.variant == ALL), None)
        header = (f"{'variant':<28} {'default world: caustic F1':>25} {'bright':>8} "
                  f"{'widened world: caustic F1':>26} {'bright':>8}")
        lines = [f"widening ablation: {self.frames} frames of {', '.join(self.families)} per variant, "
                 f"{self.iterations} iterations each; scored on {', '.join(self.held_out)} "
                 f"({self.eval_frames} frames each, physical truth)",
                 header, "-" * len(header)]
        for row in self.rows:
            cells = []
            for world in ("default_world", "wide_world"):
                scores: SegmentationScores = getattr(row, world)
                delta = ""
                if reference is not None and row is not reference:
                    delta = f" ({100 * (scores.caustic_f1 - getattr(reference, world).caustic_f1):+.1f})"
                cells.append(f"{100 * scores.caustic_f1:>6.2f}%{delta:<8}")
                cells.append(percent(scores.bright_false_positive))
            lines.append(f"{row.variant:<28} {cells[0]:>25} {cells[1]:>8} {cells[2]:>26} {cells[3]:>8}")
        lines.append("(in brackets: points against 'all'; a factor helps where leaving it out lowers the score)")
        return tuple(lines)

    def report(self) -> dict[str, object]:
        return {"families": list(self.families), "held_out": list(self.held_out), "frames": self.frames,
                "iterations": self.iterations, "eval_frames": self.eval_frames,
                "variants": [{"variant": row.variant, "factors": sorted(row.factors), "minutes": row.minutes,
                              "default_world": dataclasses.asdict(row.default_world),
                              "wide_world": dataclasses.asdict(row.wide_world)} for row in self.rows]}


def run_widening_ablation(config: TrainConfig, families: Sequence[str], frames: int, *, size: tuple[int, int],
                          seed: int, augment: AugmentConfig = AugmentConfig(), eval_frames: int = 12,
                          eval_size: tuple[int, int] = (640, 480),
                          variants: Sequence[tuple[str, frozenset[str]]] | None = None,
                          log: Callable[[str], None] = print) -> AblationResult:
    """Train and score one light-field model per variant (:func:`ablation_variants` by default).

    Validation frames (for the training log only) are the same for every variant: the
    fully widened world.

    Raises:
        ConfigError: ``config`` is not a light-field architecture, an unknown family, or
            no family left to score on.
    """
    from caustic_ros.evaluation.mask_evaluation import FrameEvaluation, FrameEvaluationConfig
    from caustic_ros.synth.seabed import SCENE_FAMILIES
    from caustic_ros.train.architectures import architecture_info
    from caustic_ros.train.data import render_synthetic_images
    from caustic_ros.train.export import export_onnx
    from caustic_ros.train.trainer import train

    info = architecture_info(config.architecture)
    if info.output != "log_gain":
        msg = f"the widening ablation trains light-field models; {config.architecture} is not one"
        raise ConfigError(msg)
    unknown = [family for family in families if family not in SCENE_FAMILIES]
    if unknown:
        msg = f"unknown scene families {', '.join(unknown)}; known: {', '.join(SCENE_FAMILIES)}"
        raise ConfigError(msg)
    held_out = tuple(family for family in SCENE_FAMILIES if family not in families)
    if not held_out:
        msg = "the ablation scores on families it did not train on; leave at least one out of --synthetic"
        raise ConfigError(msg)
    variants = tuple(variants) if variants is not None else ablation_variants()
    validation = render_synthetic_images(families, max(len(families), frames // 10), size=size, seed=seed + 10_007,
                                         frames_per_scene=1, light_field=True, widening=WIDENING_FACTORS)
    rows: list[AblationRow] = []
    iterations = 0
    with tempfile.TemporaryDirectory(prefix="caustic-ablation-") as folder:
        for name, factors in variants:
            start = time.monotonic()
            log(f"{name}: rendering {frames} frames")
            images = render_synthetic_images(families, frames, size=size, seed=seed, light_field=True,
                                             widening=factors)
            result = train(config, images, validation, augment=augment)
            iterations = result.iterations
            path = Path(folder) / f"variant_{len(rows)}.onnx"
            export_onnx(result.model, path, contract=info.contract(),
                        metadata={"architecture": config.architecture, "families": ",".join(families)})
            scores = []
            for wide in (False, True):
                evaluation = FrameEvaluation(FrameEvaluationConfig(model_path=str(path), families=held_out,
                                                                   frames=eval_frames, width=eval_size[0],
                                                                   height=eval_size[1], wide_world=wide))
                scores.append(evaluation.run().table.scores("all", "model"))
            row = AblationRow(name, factors, scores[0], scores[1], (time.monotonic() - start) / 60)
            rows.append(row)
            log(f"{name}: caustic F1 {100 * row.default_world.caustic_f1:.2f} % default world, "
                f"{100 * row.wide_world.caustic_f1:.2f} % widened world ({row.minutes:.1f} min)")
    return AblationResult(tuple(rows), tuple(families), held_out, frames, iterations, eval_frames)
