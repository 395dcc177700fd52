"""Mask-stage benchmarks: what they time and how they print and report it."""

from __future__ import annotations

import math
import subprocess
import sys

from caustic_ros.evaluation.benchmarks import (
    BaselineTiming,
    GemmYardstick,
    MaskStageBench,
    ReplayThroughput,
    StageTiming,
    bench_image,
    matmul_gflops,
    time_calls,
)


def timing(**changes: object) -> StageTiming:
    values: dict[str, object] = dict(size=(640, 480), working_size=(640, 480), stage_raw_fps=40.0,
                                     stage_jpeg_fps=35.0, video_stage_raw_fps=None, native_stage_raw_fps=40.0,
                                     native_stage_jpeg_fps=35.0, inference_ms=10.0, gflops_per_frame=1.0,
                                     achieved_gflops=100.0)
    values.update(changes)
    return StageTiming(**values)  # type: ignore[arg-type]


def test_time_calls_warms_up_once_then_times_each_call() -> None:
    calls = []
    times = time_calls(lambda: calls.append(1), 3)
    assert len(calls) == 4 and len(times) == 3 and all(t >= 0 for t in times)


def test_the_gemm_yardstick_is_a_positive_rate() -> None:
    assert matmul_gflops(64, repeats=1) > 0
    assert GemmYardstick(12.34, 2048).lines() == ("machine: float32 matrix multiply 12.3 GFLOP/s "
                                                  "(numpy BLAS, 2048x2048)",)


def test_a_stage_timing_prints_its_target_and_reports_the_baseline_speedup() -> None:
    measured = timing(baseline=BaselineTiming("fcn_resnet101", milliseconds=1000.0, gflops_per_frame=200.0,
                                              achieved_gflops=200.0))
    assert measured.lines()[0].endswith("from JPEG (target >= 30), network at 640x480")
    assert measured.lines()[-1] == ("640x480: fcn_resnet101 1000 ms/frame, 200 GFLOP/frame, 200.0 GFLOP/s "
                                    "-> ours is 100x faster (target >= 100x)")
    report = measured.report()
    assert report["size"] == "640x480" and report["speedup"] == 100.0 and list(report)[-1] == "speedup"


def test_a_baseline_that_was_not_measured_says_why_and_has_no_speedup() -> None:
    missing = timing(baseline=BaselineTiming("fcn_resnet101", error="needs the train extra (torch missing)"))
    assert missing.lines()[-1] == "640x480: fcn_resnet101 not measured: needs the train extra (torch missing)"
    assert "speedup" not in missing.report() and missing.report()["baseline_error"].startswith("needs")
    assert "baseline_error" not in timing().report() and len(timing().lines()) == 2


def test_the_stage_at_the_frames_own_size_is_printed_only_where_it_differs() -> None:
    lines = timing(size=(160, 120)).lines()
    assert any("at the frame's own size 40.0 frames/s" in line for line in lines)
    assert "target" not in lines[0]


def test_the_mask_stage_bench_times_the_stage_and_the_network_at_one_size() -> None:
    bench = MaskStageBench(threads=1)
    assert bench.lines()[0].startswith("model: caustic_seg.onnx (causticnet_gain), 1 threads")
    measured = bench.time_size(64, 48, 1)
    assert measured.size == (64, 48) and measured.working_size == (640, 480)
    assert measured.stage_raw_fps > 0 and measured.native_stage_raw_fps > 0 and measured.video_stage_raw_fps is None
    assert measured.baseline is None and (measured.gflops_per_frame > 0 or math.isnan(measured.gflops_per_frame))
    assert bench_image(64, 48).shape == (48, 64, 3)


def test_replay_throughput_reports_stereo_frames_per_second() -> None:
    replay = ReplayThroughput(frames=60, seconds=3.0, summary_fps=21.0, workers=2, threads=1)
    assert replay.report() == {"frames": 60, "seconds": 3.0, "stereo_fps": 20.0, "summary_fps": 21.0,
                               "workers": 2, "threads": 1}
    assert replay.lines()[0].startswith("replay through the mask stage: 20.0 stereo frames/s (60 stereo frames")


def test_evaluation_imports_neither_ros_nor_the_nodes_nor_the_cli() -> None:
    code = ("import sys; import caustic_ros.evaluation.benchmarks, caustic_ros.evaluation.mask_evaluation; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy' or "
            "m.startswith(('caustic_ros.nodes', 'caustic_ros.cli'))))")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout == "[]\n"
