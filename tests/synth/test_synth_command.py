"""``caustic-ros synth`` on the command line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from caustic_ros.cli import main


def test_synth_writes_a_dataset_split(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["synth", str(tmp_path / "ds"), "--families", "boulders", "--count", "2", "--size", "64x48",
                 "--split", "test", "--seed", "3"])
    assert code == 0
    manifest = json.loads((tmp_path / "ds" / "test" / "manifest.json").read_text())
    assert [frame["family"] for frame in manifest["frames"]] == ["boulders", "boulders"]
    assert "2 images" in capsys.readouterr().out


def test_synth_refuses_to_overwrite_and_names_the_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["synth", str(tmp_path), "--families", "pebbles", "--count", "1", "--size", "32x24"]
    assert main(args) == 0
    assert main(args) == 1
    assert "--overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0


def test_synth_rejects_unknown_families(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synth", str(tmp_path), "--families", "lava"]) == 1
    assert "unknown families lava" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_synth_writes_a_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synth", str(tmp_path / "bag"), "--bag", "--compressed", "--frames", "2", "--size", "64x48",
                 "--families", "cobbles"]) == 0
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
    assert "/stereo/right/image_raw/compressed x2" in capsys.readouterr().out
