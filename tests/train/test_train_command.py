"""``caustic-ros train`` (caustic_ros/cli/train.py) end to end on a toy R-CAUSTIC folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest

from caustic_ros.cli import main
from caustic_ros.core.segmentation import OnnxSegmenter

TINY = ["--epochs", "1", "--samples-per-epoch", "32", "--batch-size", "8", "--patch-size", "64",
        "--validate-every", "2", "--threads", "1"]


def test_train_writes_an_onnx_model_with_its_card_and_metadata(toy_dataset: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    output = tmp_path / "out" / "model.onnx"
    assert main(["train", "--data", str(toy_dataset), *TINY, "--seed", "4", "--zoom", "0.8,1.5",
                 "--output", str(output)]) == 0
    log = capsys.readouterr().out
    assert "5 training and 1 validation images" in log
    assert "iter      2" in log and "caustic F1" in log
    metadata = {p.key: p.value for p in onnx.load(str(output)).metadata_props}
    assert metadata["caustic_ros.architecture"] == "causticnet"
    assert metadata["caustic_ros.train.seed"] == "4"
    assert metadata["caustic_ros.train.iterations"] == "4"
    assert "val_caustic_f1" in "".join(metadata)
    card = (tmp_path / "out" / "model.md").read_text()
    assert "causticnet" in card and "caustic F1" in card and "--seed 4" in card and "--zoom 0.8,1.5" in card
    image = np.random.default_rng(0).integers(0, 256, (50, 70, 3), dtype=np.uint8)
    assert OnnxSegmenter(output).probability(image).shape == (50, 70)


def test_train_refuses_to_replace_an_existing_model(toy_dataset: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    output = tmp_path / "model.onnx"
    output.write_bytes(b"precious")
    assert main(["train", "--data", str(toy_dataset), *TINY, "--output", str(output)]) == 1
    assert "--overwrite" in capsys.readouterr().err
    assert output.read_bytes() == b"precious"


def test_train_without_data_or_with_a_broken_folder_fails_in_one_line(tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--output", str(tmp_path / "m.onnx")]) == 1
    assert "--data" in capsys.readouterr().err
    (tmp_path / "broken" / "train").mkdir(parents=True)
    (tmp_path / "broken" / "train" / "img_1.jpg").write_bytes(b"")
    assert main(["train", "--data", str(tmp_path / "broken"), "--output", str(tmp_path / "m.onnx")]) == 1
    err = capsys.readouterr().err
    assert "gts_<id>" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m.onnx").exists()


def test_unknown_architectures_are_refused(toy_dataset: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--data", str(toy_dataset), "--arch", "vgg", "--output", str(tmp_path / "m.onnx")]) == 1
    assert "unknown architecture" in capsys.readouterr().err


def test_the_video_network_trains_on_rendered_sequences_with_their_references(tmp_path: Path,
                                                                              capsys: pytest.CaptureFixture[str]) -> None:
    output = tmp_path / "video.onnx"
    assert main(["train", "--synthetic", "pebbles,cobbles", "--synthetic-frames", "6", "--synthetic-size", "160x120",
                 "--arch", "causticnet_video", *TINY, "--output", str(output)]) == 0
    log = capsys.readouterr().out
    assert "rendering 6 + 2 video frames" in log
    segmenter = OnnxSegmenter(output)
    assert segmenter.takes_reference
    assert segmenter.metadata["caustic_ros.reference"] == "luma_darkest"
    card = (tmp_path / "video.md").read_text()
    assert "`reference` (N, 1, H, W)" in card and "registered with caustic_seg.onnx" in card


def test_the_video_network_refuses_image_datasets(toy_dataset: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--data", str(toy_dataset), "--arch", "causticnet_video",
                 "--output", str(tmp_path / "m.onnx")]) == 1
    err = capsys.readouterr().err
    assert "no earlier frames" in err and len(err.strip().splitlines()) == 1
