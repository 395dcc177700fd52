"""Mask evaluation on rendered held-out scenes: what it renders, scores, prints and reports."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from caustic_ros.core.metrics import ConfusionCounts
from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.families import TRAIN_FAMILIES_KEY
from caustic_ros.evaluation.mask_evaluation import (
    CROSS_FAMILY_SPLITS,
    CrossFamilyConfig,
    FrameEvaluation,
    FrameEvaluationConfig,
    ScoreTable,
    SplitTraining,
    evaluate_cross_family,
    evaluation_families,
    percent,
    render_eval_frames,
    render_eval_sequence,
)


def test_rendered_evaluation_frames_repeat_with_their_seed_and_differ_without_it() -> None:
    first = list(render_eval_frames("boulders", 2, 96, 72, seed=3))
    again = list(render_eval_frames("boulders", 2, 96, 72, seed=3))
    other = next(render_eval_frames("boulders", 1, 96, 72, seed=4))
    assert [f.image.shape for f in first] == [(72, 96, 3)] * 2 and first[0].mask.shape == (72, 96)
    assert all(np.array_equal(a.image, b.image) for a, b in zip(first, again))
    assert not np.array_equal(first[0].image, other.image)


def test_an_evaluation_sequence_runs_at_ten_hertz() -> None:
    times = [time_s for time_s, _ in render_eval_sequence("pebbles", 0, 3, 64, 48, seed=1)]
    assert times == pytest.approx([0.0, 0.1, 0.2])


def test_evaluation_families_are_the_named_ones_or_those_the_model_never_saw() -> None:
    metadata = {TRAIN_FAMILIES_KEY: "sand_ripples,pebbles,cobbles,flat_rock,mixed_bright"}
    assert evaluation_families(metadata) == ("seagrass", "boulders")
    assert evaluation_families(metadata, ("pebbles",)) == ("pebbles",)  # named families are taken as named
    with pytest.raises(ConfigError, match="unknown scene families"):
        evaluation_families(metadata, ("coral_reef",))
    everything = {TRAIN_FAMILIES_KEY: "sand_ripples,pebbles,cobbles,flat_rock,seagrass,boulders,mixed_bright"}
    with pytest.raises(ConfigError, match="name --families"):
        evaluation_families(everything)


def test_the_score_table_lists_each_family_then_all_and_reports_the_same_figures() -> None:
    counts = ConfusionCounts()
    truth = np.zeros((4, 4), np.uint8)
    truth[:2] = 255
    counts.add(truth, truth)
    table = ScoreTable.from_counts({"pebbles": {"model": counts}}, {"model": counts})
    lines = table.lines()
    assert lines[0].startswith("families") and set(lines[1]) == {"-"} and len(lines[1]) == len(lines[0])
    assert lines[2].split() == ["pebbles", "model", *["100.00%"] * 5, "-"]  # both F1s exact and within 1 px
    assert lines[3].split()[0] == "all"
    report = table.report()
    assert set(report) == {"pebbles", "all"} and report["all"]["model"]["accuracy"] == 1.0
    assert math.isnan(report["all"]["model"]["bright_false_positive"])


def test_percent_says_dash_where_nothing_was_counted() -> None:
    assert percent(0.1234) == "12.3 %" and percent(float("nan")) == "-"


def test_a_frame_evaluation_scores_model_and_threshold_on_the_same_frames(brightness_model: Any) -> None:
    evaluation = FrameEvaluation(FrameEvaluationConfig(model_path=str(brightness_model()), families=("boulders",),
                                                       frames=1, width=96, height=72, long_side=0, examples=True))
    assert evaluation.lines()[1] == ("evaluating on: boulders (1 frames each, 96x72, seed 10000000); "
                                     "the model runs at 96x72")
    result = evaluation.run()
    assert result.working_size == (96, 72) and result.examples is not None and result.examples.ndim == 3
    report = result.report()
    assert list(report) == ["model", "trained_on", "families", "frames_per_family", "size", "seed", "wide_world",
                            "working_size", "truth", "scores", "paper_label_scores", "targets", "flattening"]
    assert set(report["scores"]) == {"boulders", "all"} and set(report["scores"]["all"]) == {"model", "threshold"}
    assert any(line.startswith("targets (physical truth): caustic F1 >= 85 %") for line in result.lines())


def test_cross_family_trains_only_the_chosen_splits_and_scores_their_test_families(brightness_model: Any,
                                                                                   tmp_path: Path) -> None:
    trained: list[SplitTraining] = []

    def train(split: SplitTraining) -> int:
        trained.append(split)
        brightness_model(split.model_path.name)
        return 0

    announced: list[str] = []
    config = CrossFamilyConfig(splits=(3,), train_minutes=0.5, train_frames=4, frames=1, width=64, height=48,
                               threads=1, work_dir=tmp_path)
    result = evaluate_cross_family(config, train, announce=announced.append)
    assert announced == ["split 3: training on mixed_bright for 0.5 min"]
    assert [(s.index, s.families, s.seed, s.model_path) for s in trained] == [
        (3, ("mixed_bright",), 3, tmp_path / "split3.onnx")]
    assert [(row.test_families, row.method) for row in result.rows] == [
        (CROSS_FAMILY_SPLITS[2][1], "model"), (CROSS_FAMILY_SPLITS[2][1], "threshold")]
    assert len(result.lines()) == 3
    assert result.report()["cross_family"][0]["train"] == ["mixed_bright"]


def test_cross_family_stops_at_a_failed_training(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="training split 1 failed"):
        evaluate_cross_family(CrossFamilyConfig(work_dir=tmp_path), lambda split: 1)
