"""Stress conditions, per-sequence figures with the worst next to the mean, and the stereo altitude sweep."""

from __future__ import annotations

import math

import numpy as np
import pytest

from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.sequence_figures import (
    FIGURES,
    SequenceFigureCollector,
    SequenceFigures,
    occupied_cell_share,
    sequence_figures_result,
    summarise,
)
from caustic_ros.evaluation.stage_runs import CAUSTIC_FREE, DEFAULT, run_stages_on_sequence
from caustic_ros.evaluation.stereo_evaluation import StereoEvaluationConfig
from caustic_ros.evaluation.stress_conditions import STRESS_NAMES, stress_condition, stress_sequences

SIZE = (160, 120)


def test_an_occupied_cell_counts_once_and_points_outside_the_image_not_at_all() -> None:
    assert occupied_cell_share(np.zeros((0, 2)), 640, 480) == 0.0
    one_cell = np.array([[1.0, 1.0], [10.0, 20.0], [70.0, 70.0]])
    assert occupied_cell_share(one_cell, 640, 480) == pytest.approx(1 / 48)
    corners = np.array([[0.0, 0.0], [639.0, 0.0], [0.0, 479.0], [639.0, 479.0], [700.0, 10.0], [-1.0, 3.0]])
    assert occupied_cell_share(corners, 640, 480) == pytest.approx(4 / 48)
    grid = np.array([[40.0 + 80 * c, 40.0 + 80 * r] for r in range(6) for c in range(8)])
    assert occupied_cell_share(grid, 640, 480) == 1.0


def test_the_worst_sequence_is_the_fewest_features_and_the_largest_error() -> None:
    figures = [SequenceFigures("a/1", "sand", DEFAULT, median_features=300, min_features=250, ate_percent=0.2,
                               caustic_share=0.01, rpe_per_metre_percent=float("nan")),
               SequenceFigures("a/2", "sand", DEFAULT, median_features=40, min_features=5, ate_percent=3.0,
                               caustic_share=0.03, rpe_per_metre_percent=1.5)]
    by_key = {figure.key: figure for figure in FIGURES}
    features = summarise(figures, by_key["median_features"])
    assert (features.mean, features.worst, features.worst_sequence) == (170.0, 40.0, "a/2")
    ate = summarise(figures, by_key["ate_percent"])
    assert ate.worst == 3.0 and ate.worst_sequence == "a/2" and ate.mean == pytest.approx(1.6)
    per_metre = summarise(figures, by_key["rpe_per_metre_percent"])
    assert per_metre.measured == 1 and per_metre.worst == 1.5  # a hover's missing RPE/m is left out
    failed = summarise([*figures, SequenceFigures("a/3", "sand", DEFAULT, ate_percent=math.inf)],
                       by_key["ate_percent"])
    assert failed.worst_sequence == "a/3" and math.isinf(failed.worst) and math.isinf(failed.mean)
    result = sequence_figures_result([*figures, SequenceFigures("w/1", "hover", DEFAULT, ate_percent=math.inf)],
                                     stress_groups=("hover",))
    table = result.table()
    assert [row[0] for row in table[1:]] == ["sand", "hover (stress)"]
    ate_column = table[0].index("ATE % path")
    assert table[1][ate_column] == "1.60 / 3.00" and table[2][ate_column] == "failed / failed"
    report = result.report()
    hover = next(s for s in report["summaries"] if s["group"] == "hover")
    assert hover["stress"] and hover["figures"]["ate_percent"]["worst"] == "failed"
    assert {row["sequence"] for row in report["sequences"]} == {"a/1", "a/2", "w/1"}


def test_the_stress_conditions_fly_their_paths_over_the_families_in_turn() -> None:
    lawnmower = stress_sequences(stress_condition("lawnmower"), families=("seagrass", "boulders"), sequences=3,
                                 seed=40, size=SIZE, seconds=2.0)
    assert [s.family for s in lawnmower] == ["seagrass", "boulders", "seagrass"]
    assert [s.seed for s in lawnmower] == [40, 41, 42] and all(s.path == "lawnmower" for s in lawnmower)
    assert len(lawnmower[0]) == 21
    weak = stress_sequences(stress_condition("weak_seabed"), families=(), sequences=1, seed=40, size=SIZE)
    assert weak[0].family == "weak_seabed" and weak[0].duration_s == pytest.approx(5.0)
    with pytest.raises(ConfigError, match="unknown stress condition 'storm'"):
        stress_condition("storm")
    with pytest.raises(ConfigError, match="needs families"):
        stress_sequences(stress_condition("orbit"), families=(), sequences=1, seed=0, size=SIZE)
    with pytest.raises(ConfigError, match="unknown stress condition"):
        StereoEvaluationConfig(stress=("storm",))
    with pytest.raises(ConfigError, match="features and odometry"):
        StereoEvaluationConfig(features=False, odometry=False, sweep=True, stress=STRESS_NAMES)
    assert StereoEvaluationConfig(features=False, odometry=False, sweep=True).sweep


@pytest.mark.slow
def test_per_sequence_figures_of_a_hover_through_the_real_stages(brightness_model) -> None:
    from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor
    from caustic_ros.pipeline.stage import MaskStage

    sequence = stress_sequences(stress_condition("hover"), families=("boulders",), sequences=1, seed=3,
                                size=(320, 240), seconds=1.5)[0]
    collector = SequenceFigureCollector()
    collector.start_sequence("hover:boulders/3", "hover", sequence.left_camera, sequence.right_camera)
    mask_stage = MaskStage(MaskProcessor(MaskConfig(model_path=str(brightness_model()), threads=1)))
    runs = run_stages_on_sequence(sequence, mask_stage=mask_stage, conditions=(CAUSTIC_FREE, DEFAULT),
                                  on_features=collector)
    from caustic_ros.evaluation.odometry_evaluation import odometry_row

    rows = [odometry_row(sequence, runs[condition], label="hover:boulders/3", group="hover")
            for condition in (CAUSTIC_FREE, DEFAULT)]
    figures = {f.condition: f for f in collector.figures(rows)}
    free = figures[CAUSTIC_FREE]
    assert free.frames == len(sequence) and free.group == "hover"
    assert free.min_features <= free.median_features and free.min_features > 0
    assert 0.0 < free.min_cell_share <= 1.0
    assert 0.0 <= free.stereo_matched_share <= 1.0 and 0.0 <= free.tracked_share <= 1.0
    assert math.isnan(free.rpe_per_metre_percent)  # a hover flies no metre
    assert free.ate_m < 0.05 or math.isinf(free.ate_m)


@pytest.mark.slow
def test_the_altitude_sweep_measures_the_true_disparity_and_the_feature_stages_matches(brightness_model) -> None:
    from caustic_ros.evaluation.stereo_sweep import MIN_MATCHED_SHARE, run_stereo_sweep
    from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor
    from caustic_ros.pipeline.stage import MaskStage

    mask_stage = MaskStage(MaskProcessor(MaskConfig(model_path=str(brightness_model()), threads=1)))
    result = run_stereo_sweep(("seagrass",), mask_stage, altitudes_m=(0.5, 2.0), frames=2, size=(320, 240))
    assert [row.altitude_m for row in result.rows] == [0.5, 2.0] and len(result.family_rows) == 2
    focal = (320 / 2) / np.tan(np.deg2rad(35.0))
    for row in result.rows:
        assert row.flown_altitude_m == pytest.approx(row.altitude_m, abs=0.05)
        # Seagrass lies nearly flat: the features sit about one altitude below the camera.
        assert row.median_disparity_px == pytest.approx(focal * 0.12 / row.altitude_m, rel=0.15)
        assert row.frames == 2 and 0 < row.matched <= row.features and 0 <= row.wrong <= row.matched
        assert row.meets_target == (row.matched_share >= MIN_MATCHED_SHARE)
    lines = result.lines()
    assert "true median disparity px" in lines[1] and lines[-1].startswith("target (>= 70 % matched")
    assert result.report()["rows"][0]["matched_share"] == pytest.approx(result.rows[0].matched_share)
