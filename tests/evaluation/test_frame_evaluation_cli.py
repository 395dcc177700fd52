"""``caustic-ros eval`` on single frames as a user runs it: both truths, the tolerant F1 and the flattening."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest

pytestmark = pytest.mark.slow

SMALL = ("--families", "seagrass,boulders", "--frames", "1", "--size", "96x72", "--long-side", "0", "--threads", "1")


@pytest.fixture(scope="module")
def gain_model() -> Path:
    """The shipped model, a light-field one (no torch needed: this also runs where only the runtime is)."""
    from caustic_ros.core.segmentation import OnnxSegmenter, default_model_path

    assert OnnxSegmenter(default_model_path(), threads=1).predicts_gain
    return default_model_path()


def test_eval_of_a_light_field_model_prints_both_truths_the_tolerant_f1_and_the_flattening(cli, gain_model,
                                                                                          tmp_path):
    result = cli("eval", "--model", str(gain_model), *SMALL, "--json", str(tmp_path / "eval.json"),
                 "--examples", str(tmp_path / "look"))
    assert result.returncode == 0, result.stderr
    out = result.stdout
    physical, paper, flattening = (out.index("masks against the physical truth"),
                                   out.index("masks against the paper's label"),
                                   out.index("flattened frames against the calm reference"))
    assert physical < out.index("targets (physical truth)") < paper < flattening
    assert out.count("within 1 px") == 4  # two tolerant F1 columns in each truth's table
    rows = [line.split() for line in out[flattening:].splitlines()]
    assert {" ".join(row[1:-3]) for row in rows if row[:1] == ["all"]} == {"as is", "local mean", "model",
                                                                           "true gain"}
    assert out.rstrip().splitlines()[-2].startswith("flattening targets: residual <= 0.05 (got ")
    report = json.loads((tmp_path / "eval.json").read_text())
    figures = report["flattening"]["figures"]["all"]
    assert figures["as is"]["error_ratio"] == 1.0 and set(figures) == {"as is", "local mean", "model", "true gain"}
    assert figures["true gain"]["residual"] <= 0.05 and figures["true gain"]["error_ratio"] <= 0.35
    assert report["truth"] == "physical" and set(report["paper_label_scores"]) == {"seagrass", "boulders", "all"}
    sheet = cv2.imread(str(tmp_path / "look" / "eval_examples.png"))
    assert sheet is not None and sheet.shape[1] == 8 * (320 + 4) + 4  # flattened by the model and the local mean


def test_eval_of_a_mask_only_model_still_scores_and_flattens_without_a_model_row(cli, brightness_model, tmp_path):
    result = cli("eval", *SMALL, "--model", str(brightness_model()), "--json", str(tmp_path / "eval.json"))
    assert result.returncode == 0, result.stderr
    assert "masks against the physical truth" in result.stdout and "masks against the paper's label" in result.stdout
    assert "no model row (the model predicts a mask, not the light field)" in result.stdout
    figures = json.loads((tmp_path / "eval.json").read_text())["flattening"]["figures"]["all"]
    assert set(figures) == {"as is", "local mean", "true gain"}


def test_eval_wide_world_renders_the_widened_frames(cli, tmp_path):
    default = cli("eval", *SMALL, "--json", str(tmp_path / "default.json"))
    wide = cli("eval", *SMALL, "--wide-world", "--json", str(tmp_path / "wide.json"))
    assert default.returncode == 0 and wide.returncode == 0, wide.stderr
    assert "widened world" in wide.stdout and "widened world" not in default.stdout
    reports = [json.loads((tmp_path / name).read_text()) for name in ("default.json", "wide.json")]
    assert [report["wide_world"] for report in reports] == [False, True]
    assert reports[0]["scores"]["all"] != reports[1]["scores"]["all"]


def test_eval_wide_world_is_refused_with_the_other_evaluations(cli):
    result = cli("eval", "--wide-world", "--video")
    assert result.returncode == 1 and "--wide-world renders the frame evaluation's frames" in result.stderr
    assert "Traceback" not in result.stderr
