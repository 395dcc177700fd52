"""``caustic-ros eval --features --odometry`` and the stereo part of ``caustic-ros bench`` as a user runs them."""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.slow


def test_eval_features_and_odometry_writes_every_experiment(cli, tmp_path):
    report_path = tmp_path / "stereo.json"
    result = cli("eval", "--features", "--odometry", "--size", "160x120", "--seconds", "1.5", "--sequences", "1",
                 "--json", str(report_path))
    assert result.returncode == 0, result.stderr
    report = json.loads(report_path.read_text())
    assert report["families"] == ["seagrass", "boulders"]  # the shipped model's held-out families
    assert set(report) >= {"matching", "feature_quality", "odometry", "verdicts", "config"}
    assert set(report["verdicts"]) == {"matching", "feature_quality", "odometry", "stereo_sweep"}
    assert report["verdicts"]["stereo_sweep"] is None and report["stereo_sweep"] is None  # not asked for
    assert report["matching"]["separations_s"] == [0.5, 1.0]
    assert report["matching"]["target"]["judged_on"] == "correct inliers"
    assert {row["condition"] for row in report["odometry"]["rows"]} == {"caustic-free", "unmasked", "default"}
    assert len(report["odometry"]["rows"]) == 6
    assert {row["family"] for row in report["feature_quality"]["rows"]} == {"seagrass", "boulders", "all"}
    out = result.stdout
    assert "Fig. 2.7 experiment" in out and "ATE % dist (<= 2)" in out and "on caustic (<= 2 %)" in out
    assert "Traceback" not in out + result.stderr


def test_eval_odometry_alone_runs_no_matching(cli, tmp_path):
    report_path = tmp_path / "odometry.json"
    result = cli("eval", "--odometry", "--families", "boulders", "--size", "160x120", "--seconds", "1",
                 "--sequences", "1", "--json", str(report_path))
    assert result.returncode == 0, result.stderr
    report = json.loads(report_path.read_text())
    assert report["matching"] is None and report["feature_quality"] is None
    assert report["odometry"]["rows"][0]["sequence"].startswith("boulders/")


def test_eval_refuses_stereo_experiments_mixed_with_mask_ones_in_one_line(cli):
    result = cli("eval", "--features", "--video")
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        "caustic-ros eval: error: --features/--odometry evaluate the stereo stages; run --video or "
        "--cross-family on their own"]
    too_short = cli("eval", "--features", "--seconds", "0.2")
    assert too_short.returncode == 1 and "at least 1 s" in too_short.stderr
    stress_alone = cli("eval", "--stress")
    assert stress_alone.returncode == 1 and "--stress adds sequences to --features/--odometry" in stress_alone.stderr
    unknown = cli("eval", "--odometry", "--stress", "storm")
    assert unknown.returncode == 1 and "unknown stress condition 'storm'" in unknown.stderr


def test_bench_no_stages_skips_the_stereo_stages(cli, brightness_model, tmp_path):
    report_path = tmp_path / "bench.json"
    result = cli("bench", "--model", str(brightness_model()), "--sizes", "64x48", "--frames", "1", "--baseline",
                 "none", "--no-replay", "--no-live", "--no-stages", "--json", str(report_path))
    assert result.returncode == 0, result.stderr
    assert "stereo_stages" not in json.loads(report_path.read_text())
    assert "stereo stages" not in result.stdout


def test_eval_prints_the_stress_rows_with_the_worst_sequence_next_to_the_mean(cli, tmp_path):
    report_path = tmp_path / "stress.json"
    result = cli("eval", "--odometry", "--features", "--families", "boulders", "--size", "160x120", "--seconds", "1",
                 "--sequences", "2", "--stress", "weak_seabed,hover", "--stress-seconds", "1.2", "--json",
                 str(report_path))
    assert result.returncode == 0, result.stderr
    out = result.stdout
    table = out[out.index("front end per sequence (default)"):].splitlines()
    header = table[1]
    assert "features/frame min" in header and "8x6 cells occupied min" in header and "RPE/m %" in header
    rows = {line.split()[0]: line for line in table[3:6]}
    assert set(rows) == {"boulders", "weak_seabed", "hover"}
    assert "(stress)" in rows["weak_seabed"] and "(stress)" in rows["hover"]
    assert all(" / " in cell for cell in rows["hover"].split("  ") if "%" in cell)  # mean / worst
    assert "weak_seabed (stress)" in out and "hover:boulders/" in out  # feature quality and odometry rows
    report = json.loads(report_path.read_text())
    figures = report["sequence_figures"]
    sequences = {(row["sequence"], row["condition"]) for row in figures["sequences"]}
    assert len(sequences) == 6 * 3  # two sequences each of boulders, weak_seabed and hover, three conditions
    hover = next(s for s in figures["summaries"] if s["group"] == "hover" and s["condition"] == "default")
    assert hover["stress"] and len(hover["sequences"]) == 2
    ate = hover["figures"]["ate_percent"]
    assert ate["worst_sequence"] in hover["sequences"]
    assert report["feature_quality"]["stress"] == ["weak_seabed", "hover"]
    assert {row["group"] for row in report["odometry"]["rows"]} == {"", "weak_seabed", "hover"}


def test_eval_stereo_sweep_alone_prints_each_altitude(cli, tmp_path):
    report_path = tmp_path / "sweep.json"
    result = cli("eval", "--stereo-sweep", "--families", "seagrass", "--size", "320x240", "--sweep-frames", "1",
                 "--json", str(report_path))
    assert result.returncode == 0, result.stderr
    report = json.loads(report_path.read_text())
    assert [row["altitude_m"] for row in report["stereo_sweep"]["rows"]] == [0.5, 0.75, 1.0, 1.5, 2.0, 3.0]
    assert report["feature_quality"] is None and report["odometry"] is None
    disparities = [row["median_disparity_px"] for row in report["stereo_sweep"]["rows"]]
    assert disparities == sorted(disparities, reverse=True)  # the higher, the smaller
    assert "stereo altitude sweep" in result.stdout and "target (>= 70 % matched at every altitude)" in result.stdout
