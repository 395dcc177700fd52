"""The offline tools as a user runs them: ``mask``, ``demo``, ``eval``, ``bench``."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from caustic_ros.synth.camera import PinholeCamera
from caustic_ros.synth.dive_bag import write_dive_bag
from caustic_ros.synth.render import render_frame
from caustic_ros.synth.scene import sample_scene_config

pytestmark = pytest.mark.slow


def rendered_image(path: Path, seed: int = 0) -> Path:
    config = sample_scene_config("pebbles", np.random.default_rng(seed))
    frame = render_frame(config, time_s=1.0, camera=PinholeCamera.from_fov(96, 72), seed=seed)
    cv2.imwrite(str(path), frame.image)
    return path


def test_mask_writes_one_same_sized_mask_per_image_and_never_touches_inputs(cli, brightness_model, tmp_path):
    images = [rendered_image(tmp_path / "a.png", 1), rendered_image(tmp_path / "b.jpg", 2)]
    before = [p.read_bytes() for p in images]
    result = cli("mask", *map(str, images), "--output-dir", str(tmp_path / "masks"), "--model",
                 str(brightness_model()), "--probability")
    assert result.returncode == 0, result.stderr
    for path in images:
        mask = cv2.imread(str(tmp_path / "masks" / f"{path.stem}_mask.png"), cv2.IMREAD_UNCHANGED)
        assert mask.shape == (72, 96) and set(np.unique(mask)) <= {0, 255}
        assert (tmp_path / "masks" / f"{path.stem}_probability.png").exists()
    assert [p.read_bytes() for p in images] == before


def test_mask_gain_and_flatten_write_a_float_tiff_and_a_flattened_png(cli, brightness_model, tmp_path):
    image = rendered_image(tmp_path / "a.png", 3)
    model = brightness_model("gain.onnx", output="log_gain", gain=2.0)
    result = cli("mask", str(image), "--output-dir", str(tmp_path / "out"), "--model", str(model), "--gain",
                 "--flatten", "--gain-threshold", "0.1", "--long-side", "0")
    assert result.returncode == 0, result.stderr
    gain = cv2.imread(str(tmp_path / "out" / "a_gain.tiff"), cv2.IMREAD_UNCHANGED)
    flat = cv2.imread(str(tmp_path / "out" / "a_flattened.png"), cv2.IMREAD_UNCHANGED)
    source = cv2.imread(str(image), cv2.IMREAD_UNCHANGED)
    assert gain.dtype == np.float32 and gain.shape == (72, 96)
    # the test model: log G = 2 (mean colour - 0.5), so brighter pixels have more gain
    expected = np.exp(2.0 * (source.astype(np.float32).mean(axis=2) / 255.0 - 0.5))
    assert np.allclose(gain, expected, rtol=0.02)
    assert flat.shape == source.shape and flat.dtype == np.uint8
    lit = gain > 1.05
    assert (flat[lit].astype(int).sum(axis=-1) < source[lit].astype(int).sum(axis=-1)).mean() > 0.9
    refused = cli("mask", str(image), "--output-dir", str(tmp_path / "no"), "--model", str(brightness_model()),
                  "--gain")
    assert refused.returncode != 0
    assert refused.stderr.strip().count("\n") == 0 and "light-field model" in refused.stderr
    assert "Traceback" not in refused.stderr


def test_mask_long_side_changes_the_working_size_not_the_mask_size(cli, brightness_model, tmp_path):
    image = rendered_image(tmp_path / "a.png")
    for long_side in ("0", "200"):
        result = cli("mask", str(image), "--output-dir", str(tmp_path / long_side), "--model", str(brightness_model()),
                     "--long-side", long_side)
        assert result.returncode == 0, result.stderr
        assert cv2.imread(str(tmp_path / long_side / "a_mask.png"), cv2.IMREAD_UNCHANGED).shape == (72, 96)
    refused = cli("mask", str(image), "--output-dir", str(tmp_path / "bad"), "--long-side", "10")
    assert refused.returncode == 1 and "inference_long_side" in refused.stdout + refused.stderr
    assert "Traceback" not in refused.stdout + refused.stderr


def test_mask_reports_each_unreadable_image_in_one_line_masks_the_others_and_exits_non_zero(cli, tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    (tmp_path / "empty.jpg").write_bytes(b"")
    good = rendered_image(tmp_path / "good.png")
    result = cli("mask", str(bad), str(tmp_path / "missing.png"), str(good), str(tmp_path / "empty.jpg"),
                 "--output-dir", str(tmp_path / "out"), "--segmenter", "threshold")
    assert result.returncode == 1
    assert result.stderr.splitlines() == [
        f"caustic-ros mask: error: cannot read image {bad}: not an image OpenCV can decode",
        f"caustic-ros mask: error: cannot read image {tmp_path / 'missing.png'}: no such file",
        f"caustic-ros mask: error: cannot read image {tmp_path / 'empty.jpg'}: not an image OpenCV can decode"]
    assert result.stdout.startswith(f"{good} -> {tmp_path / 'out' / 'good_mask.png'}")  # only what was written
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["good_mask.png"]


@pytest.mark.parametrize("case", ["a file", "under a file"])
def test_mask_into_an_output_dir_that_cannot_be_one_is_one_error_line(cli, tmp_path, case):
    (tmp_path / "taken").write_text("a file")
    target = tmp_path / "taken" if case == "a file" else tmp_path / "taken" / "masks"
    result = cli("mask", str(rendered_image(tmp_path / "a.png")), "--output-dir", str(target),
                 "--segmenter", "threshold")
    assert result.returncode == 1 and result.stdout == ""
    assert len(result.stderr.splitlines()) == 1 and str(target) in result.stderr, result.stderr
    assert result.stderr.startswith("caustic-ros mask: error:") and "Traceback" not in result.stderr
    assert (tmp_path / "taken").read_text() == "a file"


def test_demo_replays_a_dive_and_writes_bag_contact_sheet_odometry_plot_and_summary(cli, tmp_path):
    bag = tmp_path / "dive"
    write_dive_bag(bag, seed=4, frames=12, rate_hz=10.0, size=(320, 240), compressed=True)
    params = tmp_path / "params.yaml"
    params.write_text("caustic_mask_node:\n  ros__parameters:\n    segmenter: threshold\n")
    result = cli("demo", "--bag", str(bag), "--output", str(tmp_path / "demo"), "--params", str(params))
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "demo" / "dive_masked" / "replay_summary.json").read_text())
    assert summary["frames"] == 24 and summary["rejected"] == 0
    stereo = summary["stereo"]["/stereo"]
    assert stereo["pairs"] == 12 and stereo["features"]["features_per_frame_median"] > 50
    assert stereo["odometry"]["tracked"] >= 10
    sheet = cv2.imread(str(tmp_path / "demo" / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] > 3 * 240 and sheet.shape[1] > 4 * 320  # image|mask|overlay|features
    assert cv2.imread(str(tmp_path / "demo" / "odometry.png")) is not None
    odometry = json.loads((tmp_path / "demo" / "odometry.json").read_text())[0]
    assert odometry["topic"] == "/stereo/odometry" and odometry["ate_percent_of_distance"] < 5.0
    assert "/stereo/odometry: 12 poses" in result.stdout
    # 12 frames at 10 Hz: keyframes at 0, 0.5 and 1.0 s, the first with nothing earlier to fill from.
    assert stereo["correct"]["keyframes"] == 3 and stereo["correct"]["corrected"] == 2
    correction = cv2.imread(str(tmp_path / "demo" / "correction_sheet.png"))
    assert correction is not None and correction.shape[1] > 5 * 320  # keyframe|mask|corrected|replaced|disparity
    assert "2 of 3 keyframes corrected" in result.stdout
    again = cli("demo", "--bag", str(bag), "--output", str(tmp_path / "demo"), "--params", str(params))
    assert again.returncode == 1 and "exists" in again.stderr  # never replaces without --overwrite


def test_demo_without_its_bag_is_one_clear_error(cli, tmp_path):
    result = cli("demo", "--bag", str(tmp_path / "missing"), "--output", str(tmp_path / "out"))
    assert result.returncode == 1 and result.stderr.count("\n") == 1 and "not found" in result.stderr


def test_eval_scores_the_model_and_the_threshold_baseline_on_named_families(cli, brightness_model, tmp_path):
    result = cli("eval", "--model", str(brightness_model()), "--families", "boulders,seagrass", "--frames", "1",
                 "--size", "96x72", "--json", str(tmp_path / "scores.json"), "--examples", str(tmp_path / "look"))
    assert result.returncode == 0, result.stderr
    scores = json.loads((tmp_path / "scores.json").read_text())["scores"]
    assert set(scores) == {"boulders", "seagrass", "all"}
    for method in ("model", "threshold"):
        assert 0.0 <= scores["all"][method]["accuracy"] <= 1.0
    assert "caustic F1" in result.stdout and (tmp_path / "look" / "eval_examples.png").exists()
    report = json.loads((tmp_path / "scores.json").read_text())
    assert report["working_size"] == [640, 480]  # 96x72 frames enlarged to the default working size
    native = cli("eval", "--model", str(brightness_model()), "--families", "boulders", "--frames", "1",
                 "--size", "96x72", "--long-side", "0", "--json", str(tmp_path / "native.json"))
    assert native.returncode == 0, native.stderr
    assert json.loads((tmp_path / "native.json").read_text())["working_size"] == [96, 72]


def test_eval_video_scores_sequences_with_their_history_next_to_the_single_image_model(cli, video_model, tmp_path):
    result = cli("eval", "--video", "--model", str(video_model), "--families", "pebbles", "--sequences", "1",
                 "--sequence-frames", "12", "--size", "320x240", "--json", str(tmp_path / "video.json"),
                 "--examples", str(tmp_path / "look"))
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "video.json").read_text())
    assert set(report["scores"]["all"]) == {"video", "single-image", "threshold"}
    assert report["reference_frames_mean"] > 1.0
    assert "temporal reference:" in result.stdout
    assert (tmp_path / "look" / "eval_video_examples.png").exists()


def test_eval_video_needs_a_video_model(cli):
    result = cli("eval", "--video", "--families", "boulders")  # the shipped model sees single images
    assert result.returncode == 1 and "not a video model" in result.stderr


def test_eval_refuses_unknown_families(cli, brightness_model):
    result = cli("eval", "--model", str(brightness_model()), "--families", "coral_reef", "--frames", "1")
    assert result.returncode == 1 and "unknown scene families" in result.stderr


def test_bench_times_a_video_model_on_a_sequence_too(cli, video_model, tmp_path):
    result = cli("bench", "--model", str(video_model), "--sizes", "160x120", "--frames", "3", "--baseline", "none",
                 "--no-replay", "--no-live", "--json", str(tmp_path / "bench.json"))
    assert result.returncode == 0, result.stderr
    row = json.loads((tmp_path / "bench.json").read_text())["sizes"][0]
    assert row["video_stage_raw_fps"] > 0 and row["gflops_per_frame"] > 0
    assert "mask stage on video" in result.stdout


def test_bench_prints_frames_per_second_and_flops_per_size(cli, brightness_model, tmp_path):
    result = cli("bench", "--model", str(brightness_model()), "--sizes", "64x48,96x72", "--frames", "2",
                 "--baseline", "none", "--no-replay", "--no-live", "--json", str(tmp_path / "bench.json"))
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "bench.json").read_text())
    assert [row["size"] for row in report["sizes"]] == ["64x48", "96x72"]
    assert all(row["stage_raw_fps"] > 0 and row["gflops_per_frame"] > 0 for row in report["sizes"])
    assert [row["working_size"] for row in report["sizes"]] == ["640x480", "640x480"]
    assert all(row["native_stage_raw_fps"] > row["stage_raw_fps"] for row in report["sizes"])  # less to compute
    assert report["matmul_gflops"] > 0


def test_eval_cross_family_trains_one_model_per_split_and_scores_its_test_families(cli, tmp_path):
    result = cli("eval", "--cross-family", "--train-minutes", "0.05", "--train-frames", "4", "--frames", "1",
                 "--size", "96x72", "--threads", "1", "--work-dir", str(tmp_path / "splits"),
                 "--json", str(tmp_path / "cross.json"), timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    rows = json.loads((tmp_path / "cross.json").read_text())["cross_family"]
    assert len(rows) == 6 and {row["method"] for row in rows} == {"model", "threshold"}
    assert all(not set(row["train"]) & set(row["test"]) for row in rows)
    assert len(list((tmp_path / "splits").glob("split*.onnx"))) == 3


def test_eval_cross_family_runs_only_the_chosen_splits(cli, tmp_path):
    result = cli("eval", "--cross-family", "--splits", "3", "--train-minutes", "0.05", "--train-frames", "4",
                 "--frames", "1", "--size", "96x72", "--threads", "1", "--work-dir", str(tmp_path / "splits"),
                 "--json", str(tmp_path / "cross.json"), timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    rows = json.loads((tmp_path / "cross.json").read_text())["cross_family"]
    assert {tuple(row["train"]) for row in rows} == {("mixed_bright",)}
    assert [p.name for p in (tmp_path / "splits").glob("*.onnx")] == ["split3.onnx"]


@pytest.mark.parametrize("splits", ["0", "4", "1,x", ""])
def test_eval_rejects_split_numbers_outside_the_table(cli, splits):
    result = cli("eval", "--cross-family", "--splits", splits)
    assert result.returncode == 2 and "splits must be" in result.stderr
    assert "Traceback" not in result.stderr
