"""``caustic-ros eval``: segmentation quality on held-out synthetic scenes (paper Table 1 metrics,
against the physical truth and the paper's label) and how well their caustic light flattens;
``--features`` and ``--odometry``: the stereo stages on held-out synthetic stereo sequences
(``--stress``: and on held-out stress conditions; ``--stereo-sweep``: stereo matching over
altitude); ``--correction``: the keyframe corrector on held-out synthetic stereo sequences.

Scenes are rendered from seeds of their own (``--seed``) in families the model was not
trained on (read from the model's metadata, ``caustic_ros.train_families``), so the
numbers measure generalisation to unseen seabeds, not memory of the training set. The
evaluation itself lives in :mod:`caustic_ros.evaluation.mask_evaluation` (masks; the
flattening in :mod:`caustic_ros.evaluation.light_field_evaluation`) and
:mod:`caustic_ros.evaluation.stereo_evaluation` (features, odometry) and
:mod:`caustic_ros.evaluation.correction_evaluation` (correction); this module parses, prints
and writes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from caustic_ros.cli.sizes import image_size
from caustic_ros.evaluation.mask_evaluation import CROSS_FAMILY_SPLITS, EVAL_SEED_BASE, SplitTraining
from caustic_ros.evaluation.stereo_evaluation import DEFAULT_SECONDS, DEFAULT_SEQUENCES, DEFAULT_SWEEP_FRAMES

#: Sequences per family of ``--video`` unless ``--sequences`` says otherwise.
VIDEO_SEQUENCES = 4

if TYPE_CHECKING:
    import numpy as np


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval", help="caustic F1, non-caustic F1, accuracy on held-out synthetic scenes (physical truth and paper "
                     "label) and their flattening against the calm reference; --features, --odometry: "
                     "the stereo stages on held-out synthetic stereo sequences; --correction: the keyframe corrector")
    parser.add_argument("--model", default="", help="ONNX model (default: the shipped one)")
    parser.add_argument("--families", default="", help="comma-separated scene families "
                        "(default: those the model was not trained on)")
    parser.add_argument("--frames", type=int, default=12, help="frames per family")
    parser.add_argument("--size", type=image_size, default=(640, 480), help="frame size WxH")
    parser.add_argument("--seed", type=int, default=EVAL_SEED_BASE)
    parser.add_argument("--threshold", type=float, default=0.5, help="probability threshold of the model")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--long-side", type=int, default=None, metavar="PX",
                        help="run the model at this longer image side, 0 = the frame's own size "
                             "(default: the mask stage's default)")
    parser.add_argument("--sliding-window", action="store_true", help="also score the paper's sliding window")
    parser.add_argument("--wide-world", action="store_true",
                        help="render the frames in the widened world of light-field training: oblique views, deeper "
                             "water, over-exposure, vignetting, shade patches, natural seabed texture")
    parser.add_argument("--examples", type=Path, default=None,
                        help="write image | reference | truths | prediction | flattened PNGs here")
    parser.add_argument("--json", type=Path, default=None, help="also write the scores here")
    parser.add_argument("--video", action="store_true",
                        help="score a video model (--model, see caustic-ros train --arch causticnet_video): each "
                             "frame of moving-camera sequences at 10 Hz with its temporal reference, next to the "
                             "shipped single-image model")
    parser.add_argument("--features", action="store_true",
                        help="the stereo feature stage instead of the masks: the paper's Fig. 2.7 matching "
                             "experiment on static sequences and the published features' quality on moving ones, "
                             "through the mask and feature stages")
    parser.add_argument("--odometry", action="store_true",
                        help="the stereo odometry instead of the masks: ATE and RPE on moving sequences for the "
                             "caustic-free references, the caustic frames unmasked and with the model's masks")
    parser.add_argument("--stress", nargs="?", const="all", default="", metavar="NAMES",
                        help="with --features/--odometry: also the held-out stress conditions, each a row of its own "
                             "beside the families with its worst sequence next to the mean: weak_seabed "
                             "(low-contrast sand, silt or rock with one strong object), lawnmower (leg, turn, return "
                             "leg at 0.5-1-1.5 m, roll and pitch up to 10 deg, speed +-50 %%), orbit (climbing "
                             "1.5 -> 3 m), hover (0.7 m, 3 cm sway); all, or comma-separated names; --sequences "
                             "sequences each")
    parser.add_argument("--stress-seconds", type=float, default=None,
                        help="with --stress: length of each stress sequence (default: weak_seabed 5, lawnmower 12, "
                             "orbit 12, hover 8)")
    parser.add_argument("--stereo-sweep", action="store_true",
                        help="the stereo matching's altitude sweep: rendered pairs at 0.5, 0.75, 1, 1.5, 2 and 3 m "
                             "through the mask and feature stages, per altitude the true median disparity, the "
                             "share of left features matched in the right image (target >= 70 %%) and of matches "
                             "> 1 px off the truth; alone or with --features/--odometry")
    parser.add_argument("--sweep-frames", type=int, default=None,
                        help="with --stereo-sweep: stereo pairs per altitude and family (default 5)")
    parser.add_argument("--feature-flatten", action=argparse.BooleanOptionalAction, default=True,
                        help="with --features/--odometry: the features divide the light-field model's caustic gain "
                             "out before normalising by the local mean (the feature_flatten parameter; default on; "
                             "--no-feature-flatten only normalises)")
    parser.add_argument("--correction", action="store_true",
                        help="the keyframe corrector instead of the masks: residual caustic light, fidelity and "
                             "untouched pixels of a left keyframe corrected from earlier left and right keyframes, "
                             "with the model's and the true masks, ablations, a Structure-from-Motion row and the "
                             "corrector's time (--examples: input | mask | corrected | reference sheets)")
    parser.add_argument("--no-sfm", action="store_true", help="with --correction: skip the Structure-from-Motion row")
    parser.add_argument("--no-timing", action="store_true", help="with --correction: skip the corrector's timing")
    parser.add_argument("--seconds", type=float, default=None,
                        help=f"with --features/--odometry: length of each moving sequence "
                             f"(default {DEFAULT_SECONDS:g}; the odometry targets assume >= {DEFAULT_SECONDS:g})")
    parser.add_argument("--sequences", type=int, default=None,
                        help=f"sequences per family (default: {VIDEO_SEQUENCES} with --video, "
                             f"{DEFAULT_SEQUENCES} with --features/--odometry, 1 with --correction)")
    parser.add_argument("--sequence-frames", type=int, default=30,
                        help="with --video: frames per sequence; the first second (history filling) is not scored")
    parser.add_argument("--cross-family", action="store_true",
                        help="train one model per cross-family split (paper Table 1 style) and score each on its "
                             "test families; needs the train extra")
    parser.add_argument("--train-minutes", type=float, default=10.0,
                        help="with --cross-family: training budget per split")
    parser.add_argument("--train-frames", type=int, default=240, help="with --cross-family: frames per split")
    parser.add_argument("--splits", type=_split_numbers, default=None, metavar="N[,N...]",
                        help=f"with --cross-family: which splits to run, 1..{len(CROSS_FAMILY_SPLITS)} (default: all)")
    parser.add_argument("--work-dir", type=Path, default=Path("out/cross_family"),
                        help="with --cross-family: where the split models are written")
    footage = parser.add_argument_group(
        "real footage", "--footage DIR: a folder of one camera's frames (image files in name order) with its "
        "calibration becomes a mono dive bag, replayed with masks and features; reported without truth: mask "
        "coverage and where it falls, features per frame and their spread, track life, tracks fitting one "
        "fundamental matrix, next to plain GFTT + LK without masks (--model, --threads, --long-side, --examples, "
        "--json apply). Example: caustic-ros eval --footage frames/ --intrinsics 829.09,829.09,640,360,0.3622,0.2477")
    footage.add_argument("--footage", type=Path, default=None, metavar="DIR", help="the folder of frames")
    footage.add_argument("--camera-info", type=Path, default=None, metavar="FILE",
                         help="with --footage: the camera's calibration (camera_calibration YAML, the frames' size)")
    footage.add_argument("--intrinsics", default=None, metavar="FX,FY,CX,CY[,K1,K2,...]",
                         help="with --footage, instead of --camera-info: pixels of the frames' size, then OpenCV's "
                              "distortion coefficients (k1,k2,p1,p2,k3,...), those left out zero")
    footage.add_argument("--rate", type=float, default=30.0, metavar="HZ", help="with --footage: frames per second")
    parser.set_defaults(func=run)


def _split_numbers(text: str) -> tuple[int, ...]:
    """``1,3`` -> ``(1, 3)``; anything else is an argparse usage error."""
    try:
        numbers = tuple(int(item) for item in text.split(","))
    except ValueError:
        numbers = ()
    if not numbers or not all(1 <= n <= len(CROSS_FAMILY_SPLITS) for n in numbers):
        msg = f"splits must be comma-separated numbers from 1 to {len(CROSS_FAMILY_SPLITS)}, got {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return numbers


def _families(args: argparse.Namespace) -> tuple[str, ...] | None:
    """``--families`` as a tuple; None (the model's held-out families) when not given."""
    if not args.families:
        return None
    return tuple(family.strip() for family in args.families.split(",") if family.strip())


def _print_lines(lines: Iterable[str]) -> None:
    for line in lines:
        print(line)


def _write_examples(sheet: np.ndarray | None, directory: Path | None, name: str) -> None:
    """Write the contact sheet ((H, W, 3) uint8 BGR) as ``directory/name`` and say where."""
    import cv2

    if directory is None or sheet is None:
        return
    directory.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(directory / name), sheet)
    print(f"examples: {directory / name}")


def _train_split(split: SplitTraining) -> int:
    """``caustic-ros train`` of one cross-family split with the shipped model's recipe."""
    from caustic_ros.cli import main as cli_main
    from caustic_ros.cli.train import SHIPPED_RECIPE

    return cli_main(["train", "--synthetic", ",".join(split.families), "--synthetic-frames", str(split.frames),
                     "--budget-minutes", str(split.minutes), *SHIPPED_RECIPE, "--threads", str(split.threads),
                     "--validate-every", "1000000", "--seed", str(split.seed), "--output", str(split.model_path),
                     "--overwrite"])


def run_video(args: argparse.Namespace, width: int, height: int) -> int:
    from caustic_ros.evaluation.mask_evaluation import VideoEvaluation, VideoEvaluationConfig

    evaluation = VideoEvaluation(VideoEvaluationConfig(
        model_path=args.model, families=_families(args),
        sequences=VIDEO_SEQUENCES if args.sequences is None else args.sequences,
        sequence_frames=args.sequence_frames, width=width, height=height, seed=args.seed, threshold=args.threshold,
        threads=args.threads, long_side=args.long_side, examples=bool(args.examples)))
    _print_lines(evaluation.lines())
    result = evaluation.run()
    _print_lines(result.lines())
    _write_examples(result.examples, args.examples, "eval_video_examples.png")
    if args.json:
        args.json.write_text(json.dumps(result.report(), indent=2, default=float))
    return 0


def run_cross_family(args: argparse.Namespace, width: int, height: int) -> int:
    from caustic_ros.evaluation.mask_evaluation import CrossFamilyConfig, evaluate_cross_family

    config = CrossFamilyConfig(splits=args.splits or (), train_minutes=args.train_minutes,
                               train_frames=args.train_frames, frames=args.frames, width=width, height=height,
                               seed=args.seed, threads=args.threads, long_side=args.long_side,
                               work_dir=args.work_dir)
    result = evaluate_cross_family(config, _train_split, announce=lambda line: print(line, flush=True))
    _print_lines(result.lines())
    if args.json:
        args.json.write_text(json.dumps(result.report(), indent=2))
    return 0


def _stress_names(text: str) -> tuple[str, ...]:
    """``--stress`` as names: ``all`` for every stress condition (the evaluation checks them)."""
    from caustic_ros.evaluation.stress_conditions import STRESS_NAMES

    if text == "all":
        return STRESS_NAMES
    return tuple(name.strip() for name in text.split(",") if name.strip())


def run_stereo(args: argparse.Namespace) -> int:
    from caustic_ros.evaluation.stereo_evaluation import StereoEvaluation, StereoEvaluationConfig

    evaluation = StereoEvaluation(StereoEvaluationConfig(
        features=args.features, odometry=args.odometry, families=_families(args),
        sequences=DEFAULT_SEQUENCES if args.sequences is None else args.sequences,
        seconds=DEFAULT_SECONDS if args.seconds is None else args.seconds, size=args.size, seed=args.seed,
        model_path=args.model, threads=args.threads, feature_flatten=args.feature_flatten,
        stress=_stress_names(args.stress), stress_seconds=args.stress_seconds, sweep=args.stereo_sweep,
        sweep_frames=DEFAULT_SWEEP_FRAMES if args.sweep_frames is None else args.sweep_frames))
    _print_lines(evaluation.lines())
    result = evaluation.run(announce=lambda line: print(line, flush=True))
    _print_lines(result.lines())
    if args.json:
        args.json.write_text(json.dumps(result.report(), indent=2))
    return 0


def run_correction(args: argparse.Namespace) -> int:
    from caustic_ros.evaluation.correction_evaluation import (
        CorrectionEvaluation,
        CorrectionEvaluationConfig,
        write_sheets,
    )

    config = CorrectionEvaluationConfig(
        families=_families(args), sequences=1 if args.sequences is None else args.sequences, size=args.size,
        seed=args.seed, reconstruction=not args.no_sfm, examples=bool(args.examples), model_path=args.model,
        threads=args.threads, threshold=args.threshold, long_side=args.long_side)
    if args.no_timing:
        config = dataclasses.replace(config, timing_sizes=())
    evaluation = CorrectionEvaluation(config)
    _print_lines(evaluation.lines())
    result = evaluation.run(announce=lambda line: print(line, flush=True))
    _print_lines(result.lines())
    if args.examples:
        for path in write_sheets(result.examples, args.examples):
            print(f"examples: {path}")
    if args.json:
        args.json.write_text(json.dumps(result.report(), indent=2))
    return 0


def run(args: argparse.Namespace) -> int:
    from caustic_ros.errors import ConfigError
    from caustic_ros.evaluation.mask_evaluation import FrameEvaluation, FrameEvaluationConfig

    width, height = args.size
    stereo = args.features or args.odometry or args.stereo_sweep
    if (args.stress or args.stress_seconds is not None) and not (args.features or args.odometry):
        msg = "--stress adds sequences to --features/--odometry: give either or both"
        raise ConfigError(msg)
    if args.footage is not None:
        from caustic_ros.evaluation.footage_evaluation import FootageEvaluationConfig, evaluate_footage, write_examples

        if stereo or args.correction or args.video or args.cross_family or args.wide_world:
            msg = "--footage evaluates a folder of real frames; run it without the synthetic evaluations' options"
            raise ConfigError(msg)
        result = evaluate_footage(FootageEvaluationConfig(
            folder=args.footage, camera_info=args.camera_info, intrinsics=args.intrinsics, rate_hz=args.rate,
            model_path=args.model, long_side=args.long_side, threads=args.threads, examples=4 if args.examples else 0),
            announce=lambda line: print(line, flush=True))
        _print_lines(result.lines())
        for path in write_examples(result, args.examples) if args.examples else ():
            print(f"examples: {path}")
        if args.json:
            result.write_json(args.json)
        return 0
    if stereo and (args.video or args.cross_family):
        msg = "--features/--odometry evaluate the stereo stages; run --video or --cross-family on their own"
        raise ConfigError(msg)
    if args.correction and (stereo or args.video or args.cross_family):
        msg = ("--correction evaluates the keyframe corrector; run --features/--odometry, --video or --cross-family "
               "on their own")
        raise ConfigError(msg)
    if args.wide_world and (stereo or args.correction or args.video or args.cross_family):
        msg = ("--wide-world renders the frame evaluation's frames; run it without --features/--odometry, "
               "--correction, --video or --cross-family")
        raise ConfigError(msg)
    if args.correction:
        return run_correction(args)
    if stereo:
        return run_stereo(args)
    if args.cross_family:
        return run_cross_family(args, width, height)
    if args.video:
        return run_video(args, width, height)
    evaluation = FrameEvaluation(FrameEvaluationConfig(
        model_path=args.model, families=_families(args), frames=args.frames, width=width, height=height,
        seed=args.seed, threshold=args.threshold, threads=args.threads, long_side=args.long_side,
        sliding_window=args.sliding_window, examples=bool(args.examples), wide_world=args.wide_world))
    _print_lines(evaluation.lines())
    result = evaluation.run()
    _print_lines(result.lines())
    _write_examples(result.examples, args.examples, "eval_examples.png")
    if args.json:
        args.json.write_text(json.dumps(result.report(), indent=2, default=float))
    return 0
