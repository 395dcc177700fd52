"""``caustic-ros bench``: speed of the mask stage, side by side with the paper's best network,
and of the stereo stages after it.

Measures on this machine, single process:
- the machine's float32 matrix-multiply GFLOP/s (numpy/BLAS), as the yardstick;
- the mask stage per frame: decode of a ``sensor_msgs/Image`` (and of a JPEG
  ``CompressedImage``) + inference + publish-ready mono8 mask message, at each size;
  with a video model also on a moving-camera sequence, where every frame adds the
  first pass, registration and the temporal reference;
- FLOPs per frame of the model and the GFLOP/s it achieves;
- FCN-ResNet101 (paper Table 1's best) exported to ONNX at the same input size with
  random weights, timed on the same onnxruntime settings (needs the ``train`` extra);
- replay throughput in stereo frames/s through the mask stage on a synthetic dive bag;
- the feature and odometry stages at 640x480 beside a busy mask stage, and the replay with
  masks, features and odometry (``--no-stages`` skips them);
- the keyframe corrector: one keyframe corrected from one source at each size
  (``--no-correction`` skips it);
- the live node over DDS, one run per driver QoS pairing (``nodes/stream_bench.py``);
- the whole live chain: ``caustic-ros run`` (masks, features, odometry) fed rendered 640x480
  stereo pairs with camera_info by a driver process, pairs answered, latency and drops by
  reason (``nodes/chain_bench.py``; ``--chain-only`` runs just this).

The measurements live in :mod:`caustic_ros.evaluation.benchmarks`,
:mod:`caustic_ros.evaluation.stage_benchmarks` and
:mod:`caustic_ros.evaluation.correction_evaluation`; this module parses, prints and writes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from caustic_ros.cli.sizes import image_sizes


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bench", help="measure mask-stage speed against FCN-ResNet101")
    parser.add_argument("--model", default="", help="ONNX model (default: the shipped one)")
    parser.add_argument("--sizes", type=image_sizes, default=[(640, 480), (1280, 960)],
                        help="comma-separated WxH list")
    parser.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads")
    parser.add_argument("--frames", type=int, default=30, help="timed frames per size")
    parser.add_argument("--long-side", type=int, default=None, metavar="PX",
                        help="working size of the mask stage as configured (default: the mask stage's default); "
                             "the stage is also timed at each frame's own size")
    parser.add_argument("--baseline", default="fcn_resnet101", help="paper architecture to compare with, "
                        "or 'none'")
    parser.add_argument("--baseline-frames", type=int, default=2)
    parser.add_argument("--no-replay", action="store_true", help="skip the mask-stage replay throughput run")
    parser.add_argument("--no-stages", action="store_true",
                        help="skip the stereo stages: features and odometry beside a busy mask stage at 640x480, "
                             "and the replay with masks, features and odometry")
    parser.add_argument("--no-correction", action="store_true",
                        help="skip the keyframe corrector (one keyframe corrected from one source at each size)")
    parser.add_argument("--correction-runs", type=int, default=3,
                        help="timed keyframe corrections per size (median reported)")
    parser.add_argument("--no-live", action="store_true",
                        help="skip the live runs: the mask node (frame loss per QoS pairing, latency and memory over "
                             "DDS) and the whole chain")
    parser.add_argument("--live-seconds", type=float, default=8.0, help="seconds each live pairing streams")
    parser.add_argument("--live-rate", type=float, default=10.0, help="stereo frames per second of the live runs")
    parser.add_argument("--no-chain", action="store_true",
                        help="skip the live chain load test (caustic-ros run fed a stereo driver over DDS) but not the "
                             "mask node's")
    parser.add_argument("--chain-only", action="store_true", help="run only the live chain load test")
    parser.add_argument("--chain-rates", type=_rates, default=[10.0], metavar="HZ[,HZ...]",
                        help="stereo pairs per second of the chain runs (default 10)")
    parser.add_argument("--chain-pairs", type=int, default=50, help="stereo pairs the driver sends per pass")
    parser.add_argument("--chain-passes", type=int, default=1,
                        help="passes of the dive; each after the first starts its stamps over (a bag in a loop)")
    parser.add_argument("--chain-threads", type=int, default=0,
                        help="the chain's onnxruntime threads parameter (0: its default, the cores shared among the "
                             "mask workers)")
    parser.add_argument("--chain-size", type=image_sizes, default=[(640, 480)], metavar="WxH",
                        help="frame size of the chain runs")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    parser.set_defaults(func=run)


def _rates(text: str) -> list[float]:
    try:
        rates = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        rates = []
    if not rates or any(not rate > 0 for rate in rates):
        msg = f"rates must be a comma-separated list of positive numbers, got {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return rates


def run(args: argparse.Namespace) -> int:
    from caustic_ros.evaluation.benchmarks import GemmYardstick, MaskStageBench, replay_throughput

    results: dict[str, object] = {}
    if args.chain_only:
        results["live_chain"] = _live_chain(args)
        if args.json:
            args.json.write_text(json.dumps(results, indent=2))
        return 0
    gemm = GemmYardstick.measure()
    results["matmul_gflops"] = gemm.gflops
    _print_lines(gemm.lines())

    bench = MaskStageBench(args.model, threads=args.threads, long_side=args.long_side)
    _print_lines(bench.lines())
    baseline = None if args.baseline == "none" else args.baseline
    rows = []
    for width, height in args.sizes:
        timing = bench.time_size(width, height, args.frames, baseline=baseline,
                                 baseline_frames=args.baseline_frames)
        rows.append(timing.report())
        _print_lines(timing.lines())
    results["sizes"] = rows

    if not args.no_replay:
        replay = replay_throughput(args.model)
        results["replay"] = replay.report()
        _print_lines(replay.lines())
    if not args.no_stages:
        results["stereo_stages"] = _stereo_stages(args)
    if not args.no_correction:
        results["correction"] = _correction(args)
    if not args.no_live:
        results["live_node"] = _live_pairings(args, args.sizes)
    if not (args.no_live or args.no_chain):
        results["live_chain"] = _live_chain(args)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


def _print_lines(lines: tuple[str, ...]) -> None:
    for line in lines:
        print(line)


def _stereo_stages(args: argparse.Namespace) -> dict[str, object]:
    """The feature and odometry stages beside a busy mask stage, then the replay with all stages."""
    from caustic_ros.evaluation.stage_benchmarks import stage_replay_throughput, time_stereo_stages

    timing = time_stereo_stages(args.model, threads=args.threads)
    _print_lines(timing.lines())
    replay = stage_replay_throughput(args.model)
    _print_lines(replay.lines())
    return {"timing": timing.report(), "replay": replay.report()}


def _correction(args: argparse.Namespace) -> dict[str, object]:
    """One keyframe corrected from one source, at each size."""
    from caustic_ros.evaluation.correction_evaluation import time_correction

    timing = time_correction([tuple(size) for size in args.sizes], repeats=args.correction_runs)
    _print_lines(timing.lines())
    return timing.report()


def _live_pairings(args: argparse.Namespace, sizes: list[tuple[int, int]]) -> list[dict]:
    """Frame loss from a stereo driver through the live node, for each driver QoS and profile."""
    from caustic_ros.nodes.stream_bench import StreamCase, measure_stream

    print(f"live caustic_mask_node (qos_reliability auto), stereo bgr8 at {args.live_rate:g} Hz for "
          f"{args.live_seconds:g} s per pairing; the driver in its own process:")
    rows = []
    for width, height in sizes:
        for reliability in ("reliable", "best_effort"):
            for profile in (False, True):
                case = StreamCase(width=width, height=height, rate_hz=args.live_rate, seconds=args.live_seconds,
                                  driver_reliability=reliability, driver_profile=profile, model_path=args.model,
                                  threads=args.threads)
                result = measure_stream(case)
                print(f"  {result.one_line()}")
                rows.append(dataclasses.asdict(result) | {"masked_percent": result.masked_percent,
                                                          "lost_in_transport": result.lost_in_transport})
    peak = max(row["peak_rss_mb"] for row in rows)
    print(f"  node peak RSS {peak:.0f} MB (target < 500 MB)")
    return rows


def _live_chain(args: argparse.Namespace) -> list[dict]:
    """The whole chain live: stereo pairs from a driver process through ``caustic-ros run``, per rate and driver profile."""
    import os
    import tempfile

    from caustic_ros.nodes.chain_bench import ChainCase, measure_chain, render_dive

    ((width, height),) = args.chain_size[:1]
    print(f"live chain (caustic-ros run: masks, features, odometry; the shipped model, threads "
          f"{args.chain_threads or 'auto'}), {width}x{height} bgr8 stereo with camera_info from a driver in its own "
          f"process, reliable; target >= 95 % of pairs answered at 10 Hz, p95 latency <= 250 ms; load now "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores:")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for rate in args.chain_rates:
            dive = None
            for profile in (False, True):
                case = ChainCase(width=width, height=height, rate_hz=rate, pairs=args.chain_pairs,
                                 passes=args.chain_passes, driver_profile=profile, model_path=args.model,
                                 threads=args.chain_threads)
                if dive is None:
                    dive = render_dive(case, Path(tmp) / f"dive_{rate:g}.npz")
                result = measure_chain(case, dive=dive)
                for line in result.lines():
                    print(f"  {line}")
                rows.append(result.report())
    return rows