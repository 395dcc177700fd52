"""``caustic-ros eval``: segmentation quality on held-out synthetic scenes (paper Table 1 metrics).

Scenes are rendered from seeds of their own (``--seed``) in families the model was not
trained on (read from the model's metadata, ``caustic_ros.train_families``), so the
numbers measure generalisation to unseen seabeds, not memory of the training set.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from caustic_ros.cli.sizes import image_size

#: Metadata key under which ``caustic-ros train`` records the synthetic families it used.
TRAIN_FAMILIES_KEY = "caustic_ros.train.families"
#: Seeds of evaluation scenes start here, far from any training seed.
EVAL_SEED_BASE = 10_000_000

#: Cross-family splits in the spirit of the paper's Table 1 (train on some seabeds, test on
#: others): similar backgrounds grouped, plus one single-family training.
CROSS_FAMILY_SPLITS: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = (
    (("sand_ripples", "pebbles", "cobbles"), ("flat_rock", "seagrass", "boulders")),
    (("flat_rock", "seagrass", "boulders", "mixed_bright"), ("sand_ripples", "pebbles", "cobbles")),
    (("mixed_bright",), ("sand_ripples", "flat_rock", "seagrass", "boulders")),
)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("eval", help="caustic F1, non-caustic F1, accuracy on held-out synthetic scenes")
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
    parser.add_argument("--examples", type=Path, default=None, help="write image | truth | prediction PNGs here")
    parser.add_argument("--json", type=Path, default=None, help="also write the scores here")
    parser.add_argument("--video", action="store_true",
                        help="score a video model (--model, see caustic-ros train --arch causticnet_video): each "
                             "frame of moving-camera sequences at 10 Hz with its temporal reference, next to the "
                             "shipped single-image model")
    parser.add_argument("--sequences", type=int, default=4, help="with --video: sequences per family")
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


def held_out_families(metadata: dict[str, str], families: tuple[str, ...]) -> tuple[str, ...]:
    trained = {f for f in metadata.get(TRAIN_FAMILIES_KEY, "").split(",") if f}
    return tuple(f for f in families if f not in trained)


def render_eval_frames(family: str, count: int, width: int, height: int, seed: int):
    """Yield ``count`` frames of ``family``, deterministic in ``seed``."""
    import numpy as np

    from caustic_ros.synth.camera import PinholeCamera
    from caustic_ros.synth.render import render_frame
    from caustic_ros.synth.scene import sample_scene_config
    from caustic_ros.synth.seabed import SCENE_FAMILIES

    family_index = SCENE_FAMILIES.index(family)
    for i in range(count):
        rng = np.random.default_rng([seed, family_index, i])
        config = sample_scene_config(family, rng)
        camera = PinholeCamera.from_fov(width, height, horizontal_fov_deg=float(rng.uniform(60.0, 90.0)))
        jpeg = int(rng.integers(75, 96)) if rng.random() < 0.7 else None
        yield render_frame(config, time_s=float(rng.uniform(0.0, 20.0)), camera=camera,
                           seed=int(rng.integers(0, 2**31 - 1)), jpeg_quality=jpeg)


def score_frame(segmenter, frame, counts, threshold: float = 0.5):
    """Segment one rendered frame, add it to ``counts`` and return the ``(H, W) uint8`` prediction.

    Bright objects count as false positives only where no caustic falls on them.
    """
    from caustic_ros.core.segmentation import mask_from_probability

    predicted = mask_from_probability(segmenter.probability(frame.image), threshold)
    counts.add(predicted, frame.mask, frame.unlit_bright_objects)
    return predicted


def score_families(segmenters: dict, families: tuple[str, ...], frames: int, width: int, height: int,
                   seed: int) -> dict:
    """Confusion counts per segmenter name on the same rendered frames of ``families``."""
    from caustic_ros.core.metrics import ConfusionCounts

    counts = {name: ConfusionCounts() for name in segmenters}
    for family in families:
        for frame in render_eval_frames(family, frames, width, height, seed):
            for name, segmenter in segmenters.items():
                score_frame(segmenter, frame, counts[name])
    return counts


#: Frames of a 10 Hz sequence before it is scored: the temporal history fills in the first second.
VIDEO_RATE_HZ = 10.0
VIDEO_WARM_UP_FRAMES = 10


def render_eval_sequence(family: str, index: int, frames: int, width: int, height: int, seed: int):
    """Yield ``(time_s, frame)`` of one moving-camera sequence at 10 Hz, deterministic in ``seed``."""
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


def run_video(args: argparse.Namespace, width: int, height: int) -> int:
    import cv2

    from caustic_ros.core.metrics import ConfusionCounts
    from caustic_ros.core.segmentation import OnnxSegmenter, ThresholdSegmenter, mask_from_probability
    from caustic_ros.core.visualize import contact_sheet, overlay_mask
    from caustic_ros.errors import ConfigError
    from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor

    if args.sequence_frames <= VIDEO_WARM_UP_FRAMES or args.sequences < 1:
        raise ConfigError(f"--video needs --sequences >= 1 and --sequence-frames > {VIDEO_WARM_UP_FRAMES}")
    video = MaskProcessor(MaskConfig(model_path=args.model, threads=args.threads, threshold=args.threshold,
                                     inference_long_side=_long_side(args)))
    if not video.temporal:
        raise ConfigError(f"{video.segmenter.name} is not a video model (it takes no temporal reference)")
    assert isinstance(video.segmenter, OnnxSegmenter)
    single = OnnxSegmenter(None, threads=args.threads, inference_long_side=_long_side(args))
    families = _families(args, video.segmenter.metadata)
    trained = video.segmenter.metadata.get(TRAIN_FAMILIES_KEY, "unknown")
    print(f"video model {video.segmenter.path.name}; trained on: {trained}")
    print(f"evaluating on: {', '.join(families)} ({args.sequences} sequences of {args.sequence_frames} frames each "
          f"at {VIDEO_RATE_HZ:g} Hz, {width}x{height}, seed {args.seed}; the first {VIDEO_WARM_UP_FRAMES} frames of "
          f"each sequence fill the history and are not scored)")
    names = ("video", "single-image", "threshold")
    per_family = {family: {name: ConfusionCounts() for name in names} for family in families}
    totals = {name: ConfusionCounts() for name in names}
    depths: list[int] = []
    example_rows = []
    threshold = ThresholdSegmenter()
    for family in families:
        for sequence in range(args.sequences):
            stream = f"{family}/{sequence}"
            for k, (time_s, frame) in enumerate(render_eval_sequence(family, sequence, args.sequence_frames,
                                                                      width, height, args.seed)):
                result = video.process(frame.image, stream=stream, stamp_s=time_s)
                if k < VIDEO_WARM_UP_FRAMES:
                    continue
                depths.append(result.reference_frames)
                truth, objects = frame.mask, frame.unlit_bright_objects
                predictions = {
                    "video": result.mask,
                    "single-image": mask_from_probability(single.probability(frame.image), args.threshold),
                    "threshold": mask_from_probability(threshold.probability(frame.image)),
                }
                for name, predicted in predictions.items():
                    per_family[family][name].add(predicted, truth, objects)
                if args.examples and sequence == 0 and k == args.sequence_frames - 1:
                    example_rows.append([frame.image, result.reference, frame.mask,
                                         overlay_mask(frame.image, result.mask),
                                         overlay_mask(frame.image, predictions["single-image"])])
        for name in names:
            totals[name].merge(per_family[family][name])
    report: dict[str, object] = {"model": str(video.segmenter.path), "trained_on": trained, "families": list(families),
                                 "sequences": args.sequences, "sequence_frames": args.sequence_frames,
                                 "size": [width, height], "seed": args.seed,
                                 "scores": _print_scores(per_family, totals)}
    full = sum(1 for d in depths if d == video.config.temporal_frames)
    resets = sum(video.history(f"{f}/{n}").resets for f in families for n in range(args.sequences))
    print(f"temporal reference: {full} of {len(depths)} scored frames had all {video.config.temporal_frames} earlier "
          f"frames, mean {sum(depths) / max(1, len(depths)):.2f}; registration restarted {resets} times")
    overall = totals["video"].scores()
    print(f"targets: caustic F1 >= 90 % (got {100 * overall.caustic_f1:.2f} %), non-caustic F1 >= 97 % "
          f"(got {100 * overall.non_caustic_f1:.2f} %), bright objects flagged <= 5 % "
          f"(got {_percent(overall.bright_false_positive)})")
    report["reference_frames_mean"] = sum(depths) / max(1, len(depths))
    report["registration_restarts"] = resets
    if args.examples:
        args.examples.mkdir(parents=True, exist_ok=True)
        sheet = contact_sheet(example_rows, titles=["image", "temporal reference", "ground truth", "video model",
                                                   "single-image model"])
        cv2.imwrite(str(args.examples / "eval_video_examples.png"), sheet)
        print(f"examples: {args.examples / 'eval_video_examples.png'}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2, default=float))
    return 0


def run_cross_family(args: argparse.Namespace, width: int, height: int) -> int:
    from caustic_ros.cli import main as cli_main
    from caustic_ros.cli.train import SHIPPED_RECIPE
    from caustic_ros.core.segmentation import OnnxSegmenter, ThresholdSegmenter
    from caustic_ros.errors import ConfigError

    args.work_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for index, (train_families, test_families) in enumerate(CROSS_FAMILY_SPLITS, start=1):
        if args.splits and index not in args.splits:
            continue
        model_path = args.work_dir / f"split{index}.onnx"
        print(f"split {index}: training on {', '.join(train_families)} for {args.train_minutes:g} min", flush=True)
        status = cli_main(["train", "--synthetic", ",".join(train_families), "--synthetic-frames",
                           str(args.train_frames), "--budget-minutes", str(args.train_minutes), *SHIPPED_RECIPE,
                           "--threads", str(args.threads), "--validate-every", "1000000", "--seed", str(index),
                           "--output", str(model_path), "--overwrite"])
        if status != 0:
            raise ConfigError(f"training split {index} failed")
        counts = score_families({"model": OnnxSegmenter(model_path, threads=args.threads,
                                                        inference_long_side=_long_side(args)),
                                 "threshold": ThresholdSegmenter()}, test_families, args.frames, width, height,
                                args.seed)
        rows.append((train_families, test_families, counts["model"].scores(), counts["threshold"].scores()))
    print(f"{'training families':<42} {'testing families':<42} {'method':<10} {'caustic F1':>10} "
          f"{'non-caustic F1':>15} {'accuracy':>9} {'bright flagged':>15}")
    report = []
    for train_families, test_families, model, baseline in rows:
        for name, scores in (("model", model), ("threshold", baseline)):
            print(f"{','.join(train_families):<42} {','.join(test_families):<42} {name:<10} "
                  f"{100 * scores.caustic_f1:>9.2f}% {100 * scores.non_caustic_f1:>14.2f}% {100 * scores.accuracy:>8.2f}% "
                  f"{_percent(scores.bright_false_positive):>15}")
            report.append({"train": list(train_families), "test": list(test_families), "method": name,
                           **scores.__dict__})
    if args.json:
        args.json.write_text(json.dumps({"cross_family": report, "train_minutes": args.train_minutes,
                                         "frames_per_family": args.frames, "size": [width, height]}, indent=2))
    return 0


def _families(args: argparse.Namespace, metadata: dict[str, str]) -> tuple[str, ...]:
    """``--families``, checked, or the families the model's metadata says it never saw."""
    from caustic_ros.errors import ConfigError
    from caustic_ros.synth.seabed import SCENE_FAMILIES

    if args.families:
        families = tuple(f.strip() for f in args.families.split(",") if f.strip())
        unknown = [f for f in families if f not in SCENE_FAMILIES]
        if unknown:
            raise ConfigError(f"unknown scene families {unknown}; known: {', '.join(SCENE_FAMILIES)}")
        return families
    families = held_out_families(metadata, SCENE_FAMILIES)
    if not families:
        raise ConfigError("the model was trained on every scene family; name --families to evaluate")
    return families


def _print_scores(per_family: dict, totals: dict) -> dict:
    """Print the score table (per family, then all) and return it for the JSON report."""
    header = f"{'families':<28} {'method':<14} {'caustic F1':>10} {'non-caustic F1':>15} {'accuracy':>9} " \
             f"{'bright FP':>10}"
    print(header)
    print("-" * len(header))
    table: dict[str, dict] = {}
    for label, counts in [*per_family.items(), ("all", totals)]:
        for name, count in counts.items():
            scores = count.scores()
            print(f"{label:<28} {name:<14} {100 * scores.caustic_f1:>9.2f}% {100 * scores.non_caustic_f1:>14.2f}% "
                  f"{100 * scores.accuracy:>8.2f}% {_percent(scores.bright_false_positive):>10}")
            table.setdefault(label, {})[name] = scores.__dict__
    return table


def _long_side(args: argparse.Namespace) -> int:
    from caustic_ros.core.segmentation import DEFAULT_INFERENCE_LONG_SIDE

    return DEFAULT_INFERENCE_LONG_SIDE if args.long_side is None else args.long_side


def _percent(share: float) -> str:
    """A share as ``12.3 %``; ``-`` where nothing was counted (NaN)."""
    return "-" if math.isnan(share) else f"{100 * share:.1f} %"


def run(args: argparse.Namespace) -> int:
    import cv2

    from caustic_ros.core.metrics import ConfusionCounts
    from caustic_ros.core.segmentation import OnnxSegmenter, ThresholdSegmenter
    from caustic_ros.core.visualize import contact_sheet, overlay_mask

    width, height = args.size
    if args.cross_family:
        return run_cross_family(args, width, height)
    if args.video:
        return run_video(args, width, height)
    model = OnnxSegmenter(args.model or None, threads=args.threads, inference_long_side=_long_side(args))
    methods = {"model": model, "threshold": ThresholdSegmenter()}
    if args.sliding_window:
        methods["model-sliding"] = OnnxSegmenter(args.model or None, threads=args.threads, sliding_window=True,
                                                 inference_long_side=_long_side(args))
    families = _families(args, model.metadata)
    trained = model.metadata.get(TRAIN_FAMILIES_KEY, "unknown")
    print(f"model {model.path.name}; trained on: {trained}")
    working = "x".join(map(str, model.working_size(width, height)))
    print(f"evaluating on: {', '.join(families)} ({args.frames} frames each, {width}x{height}, seed {args.seed}); "
          f"the model runs at {working}")

    totals = {name: ConfusionCounts() for name in methods}
    per_family: dict[str, dict[str, ConfusionCounts]] = {}
    example_rows = []
    for family in families:
        per_family[family] = {name: ConfusionCounts() for name in methods}
        for index, frame in enumerate(render_eval_frames(family, args.frames, width, height, args.seed)):
            predictions = {name: score_frame(segmenter, frame, per_family[family][name],
                                             args.threshold if name != "threshold" else 0.5)
                           for name, segmenter in methods.items()}
            if args.examples and index < 2:
                example_rows.append([frame.image, frame.mask, overlay_mask(frame.image, predictions["model"]),
                                     predictions["threshold"]])
        for name in methods:
            totals[name].merge(per_family[family][name])

    report: dict[str, object] = {"model": str(model.path), "trained_on": trained, "families": list(families),
                                 "frames_per_family": args.frames, "size": [width, height], "seed": args.seed,
                                 "working_size": list(model.working_size(width, height)),
                                 "scores": _print_scores(per_family, totals)}
    overall = totals["model"].scores()
    print(f"targets: caustic F1 >= 90 % (got {100 * overall.caustic_f1:.2f} %), non-caustic F1 >= 97 % "
          f"(got {100 * overall.non_caustic_f1:.2f} %), bright objects flagged <= 5 % "
          f"(got {100 * overall.bright_false_positive:.1f} %, threshold baseline "
          f"{100 * totals['threshold'].scores().bright_false_positive:.1f} %)")
    if args.examples:
        args.examples.mkdir(parents=True, exist_ok=True)
        sheet = contact_sheet(example_rows, titles=["image", "ground truth", "model overlay", "threshold"])
        cv2.imwrite(str(args.examples / "eval_examples.png"), sheet)
        print(f"examples: {args.examples / 'eval_examples.png'}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2, default=float))
    return 0
