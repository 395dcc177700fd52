"""The Markdown model card written next to a trained ONNX file."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

from caustic_ros.train.architectures import architecture_info
from caustic_ros.train.trainer import TrainConfig, TrainResult


def write_model_card(path: str | os.PathLike[str], *, model_file: str, config: TrainConfig, result: TrainResult,
                     data_description: str, command: str, flops_640x480: float | None = None,
                     reference: bool = False) -> Path:
    """Write ``model.md``: what was trained on what, how, and how well it validated.

    ``reference``: the model is a video model taking the temporal reference too.
    """
    final = result.final
    light_field = architecture_info(config.architecture).output == "log_gain"
    reading = ("the log caustic gain; the mask is G >= 1 + gain_threshold (by default G >= 1.3)" if light_field
               else "threshold the caustic probability at 0.5")
    lines = [
        f"# Caustic segmentation model `{model_file}`",
        "",
        f"- architecture: `{config.architecture}`",
        f"- training data: {data_description}",
        f"- command: `{command}`",
        f"- iterations: {result.iterations} ({result.epochs_completed:.2f} epochs of {config.samples_per_epoch} "
        f"patches), {result.seconds / 60:.1f} min{' (stopped by the time budget)' if result.stopped_by_budget else ''}",
        f"- seed: {config.seed}",
    ]
    if flops_640x480 is not None:
        lines.append(f"- cost: {flops_640x480 / 1e9:.3f} GFLOP per 640x480 frame")
    lines += [
        "",
        "## Input / output",
        "",
        "Input `image` (N, 3, H, W) float32, RGB / 255, any H and W"
        + (", and `reference` (N, 1, H, W) float32, the darkest registered luminance of earlier frames / 255"
           " (`caustic_ros.core.temporal`; a photograph's own luminance)." if reference else ".")
        + " Output per the contract in",
        f"the file's metadata (`caustic_ros.output`): {reading}.",
        "",
        "## Validation (held-out patches, " + ("physical mask G >= 1.3)" if light_field else "probability >= 0.5)"),
        "",
        "| metric | value |",
        "|---|---|",
        f"| caustic F1 | {100 * final.caustic_f1:.2f} % |",
        f"| non-caustic F1 | {100 * final.non_caustic_f1:.2f} % |",
        f"| accuracy | {100 * final.accuracy:.2f} % |",
        f"| precision / recall | {100 * final.precision:.2f} % / {100 * final.recall:.2f} % |",
        f"| loss | {final.loss:.4f} |",
        *([] if math.isnan(final.bright_false_positive) else
          [f"| bright non-caustic objects flagged | {100 * final.bright_false_positive:.2f} % |"]),
        "",
        "## Recipe",
        "",
        "| parameter | value |",
        "|---|---|",
    ]
    lines += [f"| {field.name} | {getattr(config, field.name)} |" for field in dataclasses.fields(config)]
    lines += ["", "## Training log", "", "| iteration | epoch | minutes | lr | train loss | val loss | val acc | val caustic F1 "
              "| val bright flagged |", "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {e.iteration} | {e.epoch:.2f} | {e.seconds / 60:.1f} | {e.learning_rate:g} | {e.train_loss:.4f} | "
              f"{e.validation.loss:.4f} | {100 * e.validation.accuracy:.2f} | {100 * e.validation.caustic_f1:.2f} | "
              f"{_percent(e.validation.bright_false_positive)} |"
              for e in result.history]
    out = Path(path)
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out


def _percent(value: float) -> str:
    return "-" if math.isnan(value) else f"{100 * value:.2f}"
