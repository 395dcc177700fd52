"""``caustic-ros train``: train a caustic segmentation network and export it to ONNX (paper Sec. 4.1.1)."""

from __future__ import annotations

import argparse
import math
import shlex
from pathlib import Path
from typing import TYPE_CHECKING

from caustic_ros.cli.sizes import image_size
from caustic_ros.errors import ConfigError

if TYPE_CHECKING:
    from caustic_ros.train.augment import AugmentConfig
    from caustic_ros.train.trainer import TrainConfig


#: The options the shipped model was trained with beyond the paper's defaults (the model card
#: has its whole command); ``caustic-ros eval --cross-family`` trains its split models with them.
SHIPPED_RECIPE = ("--patch-size", "288", "--batch-size", "12", "--samples-per-epoch", "2000", "--dice", "0.5",
                  "--bright-weight", "24")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train", help="train a segmentation network (paper recipe) and export ONNX + model card",
        description="Defaults are the paper's recipe: 128 px patches, SGD lr 0.01, momentum 0.9, weight "
                    "decay 5e-4, batch 60, 30 epochs of 10000 patches, lr / 10 after epoch 20.")
    parser.add_argument("--data", nargs="+", type=Path, default=[], metavar="ROOT",
                        help="dataset roots in the R-CAUSTIC layout (<root>/<split>/img_<id>, gts_<id>)")
    parser.add_argument("--synthetic", default="", metavar="FAMILIES",
                        help="also train on frames of the synthetic world: comma-separated families or 'all'")
    parser.add_argument("--synthetic-frames", type=int, default=210, help="synthetic training frames to render")
    parser.add_argument("--synthetic-size", type=image_size, default=(384, 288), metavar="WxH",
                        help="synthetic frame size")
    parser.add_argument("--widen", type=_widening, default=None, metavar="FACTORS",
                        help="light-field architectures: the widenings of the synthetic world, comma-separated "
                             "from oblique, deep, overexposed, vignetting, shade, natural_texture, or 'all' or "
                             "'none' (default: shade)")
    parser.add_argument("--widening-ablation", action="store_true",
                        help="instead of one model, train one light-field model per widening of the world (all, "
                             "none, all but each) on the --synthetic families and score each on the others; "
                             "--output is then a JSON report")
    parser.add_argument("--arch", default="causticnet", help="architecture (see caustic_ros.train.architectures)")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--budget-minutes", type=float, default=None,
                        help="stop after this much wall time (lr schedule scaled to it) and still export")
    parser.add_argument("--lr", type=float, default=0.01)
    parser.add_argument("--batch-size", type=int, default=60)
    parser.add_argument("--patch-size", type=int, default=128)
    parser.add_argument("--samples-per-epoch", type=int, default=10_000)
    parser.add_argument("--dice", type=float, default=0.0, help="weight of a soft Dice term added to the BCE")
    parser.add_argument("--bright-weight", type=float, default=1.0,
                        help="loss weight of bright non-caustic object pixels (synthetic frames only; 1 = plain BCE)")
    parser.add_argument("--validate-every", type=int, default=100, help="iterations between validation logs")
    parser.add_argument("--val-fraction", type=float, default=0.1,
                        help="share of images held out when the data has no val split")
    parser.add_argument("--max-side", type=int, default=1600, help="downscale dataset images to this longer side")
    parser.add_argument("--pool-size", type=int, default=200, help="dataset images held in memory per epoch")
    parser.add_argument("--no-augment", action="store_true", help="plain random crops only")
    parser.add_argument("--zoom", type=_zoom_range, default=None, metavar="LO,HI",
                        help="log-uniform zoom of training patches, 0.5 makes caustics 2x thinner; zooms below "
                             "patch size / frame height are raised to it (default: 0.5,2)")
    parser.add_argument("--first-pass-model", type=Path, default=None, metavar="ONNX",
                        help="video architectures: the single-image model whose mask guides registration "
                             "(default: the shipped one; the mask node must use the same)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch's default)")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    parser.add_argument("--output", type=Path, default=Path("model.onnx"), help="ONNX file; model.md goes next to it")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    parser.set_defaults(func=run)



def run(args: argparse.Namespace) -> int:
    import numpy as np

    from caustic_ros.datasets.rcaustic import find_samples
    from caustic_ros.train.architectures import architecture_info
    from caustic_ros.train.data import ImagePool, load_limited, render_synthetic_images, split_samples
    from caustic_ros.train.export import export_onnx
    from caustic_ros.train.flops import torch_flops
    from caustic_ros.train.model_card import write_model_card
    from caustic_ros.train.trainer import LogEntry, train

    info = architecture_info(args.arch)
    if args.widening_ablation:
        return _run_widening_ablation(args)
    if not args.data and not args.synthetic:
        msg = "give --data ROOT... and/or --synthetic FAMILIES"
        raise ConfigError(msg)
    if info.reference and args.data:
        msg = f"{args.arch} learns from video; image datasets (--data) have no earlier frames, use --synthetic"
        raise ConfigError(msg)
    output: Path = args.output
    if output.suffix.lower() != ".onnx":
        msg = f"--output must end in .onnx, got {output}"
        raise ConfigError(msg)
    card = output.with_suffix(".md")
    for path in (output, card):
        if path.exists() and not args.overwrite:
            msg = f"{path} exists; pass --overwrite to replace it"
            raise ConfigError(msg)
    config = _train_config(args)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    rng = np.random.default_rng([args.seed, 0xDA7A])
    training_images: list = []
    validation_images: list = []
    described: list[str] = []
    pool = None
    if args.data:
        samples = [sample for root in args.data for sample in find_samples(root)]
        split = split_samples(samples, validation_fraction=args.val_fraction, seed=args.seed)
        print(f"data: {len(split.train)} training and {len(split.validation)} validation images "
              f"from {', '.join(str(r) for r in args.data)}", flush=True)
        pool = ImagePool(split.train, capacity=args.pool_size, max_side=args.max_side, rng=rng)
        validation_images.extend(load_limited(s, args.max_side) for s in split.validation)
        described.append(f"{len(split.train)} images from {', '.join(str(r) for r in args.data)}")
    synthetic_families: tuple[str, ...] = ()
    if args.synthetic:
        from caustic_ros.synth.seabed import SCENE_FAMILIES

        families = SCENE_FAMILIES if args.synthetic == "all" else tuple(
            name.strip() for name in args.synthetic.split(",") if name.strip())
        size = args.synthetic_size
        val_count = max(len(families), round(args.synthetic_frames * args.val_fraction))
        kind = "video frames" if info.reference else "frames"
        print(f"synthetic: rendering {args.synthetic_frames} + {val_count} {kind} of {', '.join(families)} "
              f"at {size[0]}x{size[1]}", flush=True)
        if info.reference:
            from caustic_ros.core.segmentation import OnnxSegmenter
            from caustic_ros.core.temporal import FIRST_PASS_LONG_SIDE
            from caustic_ros.train.data import render_synthetic_sequences

            first_pass = OnnxSegmenter(args.first_pass_model, threads=1, inference_long_side=FIRST_PASS_LONG_SIDE)
            training_images = render_synthetic_sequences(families, args.synthetic_frames, size=size, seed=args.seed,
                                                         first_pass=first_pass, progress=_progress)
            validation_images.extend(render_synthetic_sequences(families, val_count, size=size,
                                                                seed=args.seed + 10_007, first_pass=first_pass,
                                                                sample_every=5))
            described.append(f"{args.synthetic_frames} synthetic {size[0]}x{size[1]} video frames at 10 Hz with "
                             f"their temporal references, registered with {first_pass.path.name} "
                             f"({', '.join(families)})")
        else:
            light_field = info.output == "log_gain"
            if args.widen is not None and not light_field:
                msg = f"--widen widens the world of light-field training; {args.arch} is not a light-field architecture"
                raise ConfigError(msg)
            training_images = render_synthetic_images(families, args.synthetic_frames, size=size, seed=args.seed,
                                                      light_field=light_field, widening=args.widen,
                                                      progress=_progress)
            validation_images.extend(render_synthetic_images(families, val_count, size=size,
                                                             seed=args.seed + 10_007, frames_per_scene=1,
                                                             light_field=light_field, widening=args.widen))
            described.append(f"{args.synthetic_frames} synthetic {size[0]}x{size[1]} frames ({', '.join(families)})"
                             + (f", {_widening_description(args.widen)}, gain fields and physical masks"
                                if light_field else ""))
        synthetic_families = tuple(families)
    if pool is not None:
        pool.extra = tuple(training_images)
    training = pool if pool is not None else training_images

    def log(entry: LogEntry) -> None:
        v = entry.validation
        print(f"iter {entry.iteration:6d} epoch {entry.epoch:5.2f} {entry.seconds / 60:5.1f} min lr {entry.learning_rate:g} "
              f"loss {entry.train_loss:.4f} | val loss {v.loss:.4f} acc {100 * v.accuracy:.2f} % "
              f"caustic F1 {100 * v.caustic_f1:.2f} % (P {100 * v.precision:.1f} R {100 * v.recall:.1f})"
              + ("" if math.isnan(v.bright_false_positive) else f" bright flagged {100 * v.bright_false_positive:.1f} %"),
              flush=True)

    augment = _augment(args)
    result = train(config, training, validation_images, augment=augment, log=log)  # type: ignore[arg-type]
    final = result.final
    data_description = "; ".join(described)
    metadata = {
        "architecture": args.arch, "dataset": data_description, "seed": args.seed,
        "epochs": f"{result.epochs_completed:.3f}", "iterations": result.iterations,
        "val_accuracy": f"{final.accuracy:.5f}", "val_caustic_f1": f"{final.caustic_f1:.5f}",
        "val_non_caustic_f1": f"{final.non_caustic_f1:.5f}", "val_loss": f"{final.loss:.5f}",
        "recipe": f"SGD lr {config.learning_rate} momentum {config.momentum} wd {config.weight_decay} "
                  f"batch {config.batch_size} patch {config.patch_size} dice {config.dice_weight} "
                  f"bright weight {config.bright_weight}",
    }
    if synthetic_families:
        # caustic-ros eval scores the families a model has not seen (caustic_ros.train.families).
        metadata["families"] = ",".join(synthetic_families)
    export_onnx(result.model, output, contract=info.contract(), metadata=metadata)
    flops = torch_flops(result.model, 480, 640, channels=4 if info.reference else 3).flops
    write_model_card(card, model_file=output.name, config=config, result=result, data_description=data_description,
                     command=_command_line(args), flops_640x480=flops, reference=info.reference)
    print(f"wrote {output} and {card}: {result.iterations} iterations, val accuracy {100 * final.accuracy:.2f} %, "
          f"caustic F1 {100 * final.caustic_f1:.2f} %", flush=True)
    return 0


def _train_config(args: argparse.Namespace) -> TrainConfig:
    from caustic_ros.train.trainer import TrainConfig

    config = TrainConfig(architecture=args.arch, epochs=args.epochs, learning_rate=args.lr,
                         batch_size=args.batch_size, patch_size=args.patch_size,
                         samples_per_epoch=args.samples_per_epoch, budget_minutes=args.budget_minutes,
                         dice_weight=args.dice, bright_weight=args.bright_weight,
                         validate_every=args.validate_every, seed=args.seed, threads=args.threads,
                         device=args.device)
    config.validate()
    return config


def _augment(args: argparse.Namespace) -> AugmentConfig:
    from caustic_ros.train.augment import AugmentConfig

    return AugmentConfig.none() if args.no_augment else AugmentConfig(
        **({} if args.zoom is None else {"scale_range": args.zoom}))


def _run_widening_ablation(args: argparse.Namespace) -> int:
    import json

    from caustic_ros.train.widening_ablation import run_widening_ablation

    if args.data or not args.synthetic or args.synthetic == "all":
        msg = "--widening-ablation trains on synthetic families only: give --synthetic FAMILIES, leaving some out"
        raise ConfigError(msg)
    output: Path = args.output
    if output.suffix.lower() != ".json":
        msg = f"with --widening-ablation, --output is the JSON report and must end in .json, got {output}"
        raise ConfigError(msg)
    if output.exists() and not args.overwrite:
        msg = f"{output} exists; pass --overwrite to replace it"
        raise ConfigError(msg)
    families = tuple(name.strip() for name in args.synthetic.split(",") if name.strip())
    config = _train_config(args)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    augment = _augment(args)
    result = run_widening_ablation(config, families, args.synthetic_frames, size=args.synthetic_size,
                                   seed=args.seed, augment=augment,
                                   log=lambda line: print(line, flush=True))
    for line in result.lines():
        print(line)
    output.write_text(json.dumps(result.report(), indent=2) + "\n")
    print(f"wrote {output}")
    return 0


def _zoom_range(text: str) -> tuple[float, float]:
    try:
        low, high = (float(part) for part in text.split(","))
    except ValueError:
        msg = f"expected LO,HI such as 0.5,2, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None
    if not 0.05 <= low <= high <= 8.0:
        msg = f"zoom needs 0.05 <= LO <= HI <= 8, got {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return low, high


def _widening(text: str) -> frozenset[str]:
    from caustic_ros.synth.scene import parse_widening

    try:
        return parse_widening(text)
    except ConfigError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _widening_description(factors: frozenset[str] | None) -> str:
    from caustic_ros.synth.scene import TRAINING_WIDENING, WIDENING_FACTORS

    if factors is None:
        factors = frozenset(TRAINING_WIDENING)
    if factors == frozenset(WIDENING_FACTORS):
        return "widened world (all factors)"
    if not factors:
        return "world not widened"
    return "world widened by " + ", ".join(f for f in WIDENING_FACTORS if f in factors)


def _progress(done: int, total: int) -> None:
    if done == total or done % 20 == 0:
        print(f"  rendered {done}/{total}", flush=True)


def _command_line(args: argparse.Namespace) -> str:
    """The options that shaped the model, as a command line that repeats the training."""
    parts = ["caustic-ros", "train"]
    if args.data:
        parts += ["--data", *(str(root) for root in args.data)]
    if args.synthetic:
        parts += ["--synthetic", args.synthetic, "--synthetic-frames", str(args.synthetic_frames),
                  "--synthetic-size", "{}x{}".format(*args.synthetic_size)]
    if args.widen is not None:
        from caustic_ros.synth.scene import WIDENING_FACTORS

        parts += ["--widen", ",".join(f for f in WIDENING_FACTORS if f in args.widen) or "none"]
    if args.first_pass_model is not None:
        parts += ["--first-pass-model", str(args.first_pass_model)]
    parts += ["--arch", args.arch, "--epochs", str(args.epochs), "--lr", str(args.lr), "--batch-size",
              str(args.batch_size), "--patch-size", str(args.patch_size), "--samples-per-epoch",
              str(args.samples_per_epoch), "--dice", str(args.dice), "--bright-weight", str(args.bright_weight),
              "--seed", str(args.seed)]
    if args.budget_minutes:
        parts += ["--budget-minutes", str(args.budget_minutes)]
    if args.no_augment:
        parts.append("--no-augment")
    elif args.zoom is not None:
        parts += ["--zoom", "{:g},{:g}".format(*args.zoom)]
    parts += ["--output", str(args.output)]
    return " ".join(shlex.quote(part) for part in parts)
