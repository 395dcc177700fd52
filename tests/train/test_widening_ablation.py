"""The widening ablation (caustic_ros/train/widening_ablation.py) and its command line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from caustic_ros.cli import main
from caustic_ros.errors import ConfigError
from caustic_ros.synth.scene import WIDENING_FACTORS
from caustic_ros.train.trainer import TrainConfig
from caustic_ros.train.widening_ablation import ablation_variants, run_widening_ablation

TINY = dict(architecture="causticnet_gain", epochs=1, batch_size=4, samples_per_epoch=8, patch_size=64,
            validate_every=2, validation_patches=4, threads=1, seed=1)
TRAINED = ("sand_ripples", "pebbles", "cobbles", "flat_rock", "seagrass", "mixed_bright")


def test_the_variants_are_all_none_and_all_but_each_factor() -> None:
    variants = dict(ablation_variants())
    assert variants["all"] == frozenset(WIDENING_FACTORS) and variants["none"] == frozenset()
    for factor in WIDENING_FACTORS:
        assert variants[f"all but {factor}"] == frozenset(WIDENING_FACTORS) - {factor}
    assert len(variants) == len(WIDENING_FACTORS) + 2


def test_each_variant_is_trained_and_scored_on_the_families_it_did_not_see() -> None:
    variants = ablation_variants()[:1] + (("all but shade", frozenset(WIDENING_FACTORS) - {"shade"}),)
    logged: list[str] = []
    result = run_widening_ablation(TrainConfig(**TINY), TRAINED, 6, size=(96, 72), seed=2, eval_frames=1,
                                   eval_size=(128, 96), variants=variants, log=logged.append)
    assert result.held_out == ("boulders",)
    assert [row.variant for row in result.rows] == ["all", "all but shade"]
    for row in result.rows:
        for scores in (row.default_world, row.wide_world):
            assert 0.0 <= scores.caustic_f1 <= 1.0 and 0.0 <= scores.non_caustic_f1 <= 1.0
    lines = "\n".join(result.lines())
    assert "scored on boulders" in lines and "all but shade" in lines and "points against 'all'" in lines
    assert sum("rendering 6 frames" in line for line in logged) == 2
    report = json.loads(json.dumps(result.report()))
    assert report["variants"][1]["factors"] == sorted(set(WIDENING_FACTORS) - {"shade"})


def test_the_ablation_refuses_a_mask_only_architecture_and_a_split_with_nothing_held_out() -> None:
    with pytest.raises(ConfigError, match="light-field"):
        run_widening_ablation(TrainConfig(**{**TINY, "architecture": "causticnet"}), TRAINED, 6, size=(96, 72),
                              seed=2)
    with pytest.raises(ConfigError, match="unknown scene families kelp"):
        run_widening_ablation(TrainConfig(**TINY), ("pebbles", "kelp"), 6, size=(96, 72), seed=2)
    with pytest.raises(ConfigError, match="leave at least one out"):
        run_widening_ablation(TrainConfig(**TINY), (*TRAINED, "boulders"), 6, size=(96, 72), seed=2)


def test_the_ablation_command_wants_a_json_report_and_synthetic_families(tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    base = ["train", "--widening-ablation", "--arch", "causticnet_gain"]
    assert main([*base, "--synthetic", "pebbles", "--output", str(tmp_path / "a.onnx")]) == 1
    assert ".json" in capsys.readouterr().err
    assert main([*base, "--synthetic", "all", "--output", str(tmp_path / "a.json")]) == 1
    err = capsys.readouterr().err
    assert "leaving some out" in err and len(err.strip().splitlines()) == 1
    assert main(["train", "--synthetic", "pebbles", "--widen", "shade", "--output", str(tmp_path / "m.onnx")]) == 1
    assert "not a light-field architecture" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_a_light_field_training_records_the_widening_it_was_given(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    from caustic_ros.core.segmentation import OnnxSegmenter

    output = tmp_path / "gain.onnx"
    assert main(["train", "--synthetic", "pebbles", "--synthetic-frames", "3", "--synthetic-size", "96x72",
                 "--arch", "causticnet_gain", "--widen", "shade,oblique", "--epochs", "1", "--samples-per-epoch",
                 "8", "--batch-size", "4", "--patch-size", "64", "--validate-every", "2", "--threads", "1",
                 "--output", str(output)]) == 0
    card = (tmp_path / "gain.md").read_text()
    assert "world widened by oblique, shade" in card and "--widen oblique,shade" in card
    assert "world widened by oblique, shade" in OnnxSegmenter(output).metadata["caustic_ros.train.dataset"]
