"""``caustic-ros synth`` on the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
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


@pytest.mark.slow
def test_synth_flies_the_path_and_altitudes_it_is_given(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rosbags.highlevel import AnyReader

    assert main(["synth", str(tmp_path / "orbit"), "--bag", "--frames", "41", "--size", "64x48", "--families",
                 "boulders", "--path", "orbit", "--altitude", "1,1.4"]) == 0
    assert "orbit at 1.00, 1.40 m" in capsys.readouterr().out
    with AnyReader([tmp_path / "orbit"]) as reader:
        connections = [c for c in reader.connections if c.topic == "/ground_truth/odometry"]
        positions = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z]
                              for m in (reader.deserialize(raw, c.msgtype)
                                        for c, _, raw in reader.messages(connections=connections))])
    assert len(positions) == 41
    # An arc of a circle: the chord between the ends is shorter than the distance flown.
    flown = np.linalg.norm(np.diff(positions[:, :2], axis=0), axis=1).sum()
    assert np.linalg.norm(positions[-1, :2] - positions[0, :2]) < 0.95 * flown
    assert positions[:, 2].max() > positions[0, 2] + 0.05  # after holding 1 m for 3 s it climbs towards 1.4 m
    assert main(["synth", str(tmp_path / "lane"), "--bag", "--path", "lane", "--altitude", "1,2"]) == 1
    assert "a lane flies at one altitude" in capsys.readouterr().err
