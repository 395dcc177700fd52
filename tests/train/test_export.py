"""Exported ONNX files match torch and load in the package's own segmenter."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from caustic_ros.core.model_contract import ModelContract
from caustic_ros.core.segmentation import OnnxSegmenter
from caustic_ros.errors import ModelError
from caustic_ros.train.architectures import architecture_info, build_model
from caustic_ros.train.export import export_onnx, read_training_metadata
from caustic_ros.train.flops import onnx_flops, torch_flops


def _trained_looking(name: str) -> torch.nn.Module:
    torch.manual_seed(3)
    model = build_model(name)
    # Non-trivial batch-norm statistics, so that the export has to carry them.
    model.train()
    with torch.no_grad():
        for _ in range(2):
            model(torch.rand(4, 3, 64, 64))
    return model.eval()


@pytest.mark.parametrize("name", ["causticnet", "segnet"])
def test_onnxruntime_matches_torch_at_two_sizes(tmp_path: Path, name: str) -> None:
    model = _trained_looking(name)
    path = export_onnx(model, tmp_path / f"{name}.onnx", contract=architecture_info(name).contract(),
                       metadata={"seed": 3})
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["image"]
    assert [o.name for o in session.get_outputs()] == ["probability"]
    sizes = [(64, 96), (96, 64)] if name == "segnet" else [(48, 80), (101, 67)]
    for height, width in sizes:
        image = torch.rand(2, 3, height, width)
        with torch.no_grad():
            expected = torch.sigmoid(model(image)).numpy()
        actual = session.run(None, {"image": image.numpy()})[0]
        assert actual.shape == (2, 1, height, width)
        assert np.abs(actual - expected).max() < 1e-4


def test_the_package_segmenter_returns_the_exported_probabilities(tmp_path: Path) -> None:
    model = _trained_looking("causticnet")
    path = export_onnx(model, tmp_path / "m.onnx", contract=architecture_info("causticnet").contract(),
                       metadata={"architecture": "causticnet", "dataset": "toy", "epochs": 1})
    # At the network's own input size: this checks the export, not the working-size resize.
    segmenter = OnnxSegmenter(path, threads=1, inference_long_side=0)
    assert segmenter.contract == architecture_info("causticnet").contract()
    bgr = np.random.default_rng(0).integers(0, 256, (45, 70, 3), dtype=np.uint8)
    rgb = torch.from_numpy(np.ascontiguousarray(bgr[..., ::-1].transpose(2, 0, 1))).float()[None] / 255.0
    with torch.no_grad():
        expected = torch.sigmoid(model(rgb))[0, 0].numpy()
    assert np.abs(segmenter.probability(bgr) - expected).max() < 1e-4
    assert read_training_metadata(path) == {"architecture": "causticnet", "dataset": "toy", "epochs": "1"}


@pytest.mark.slow
def test_torchvision_models_export_two_class_logits(tmp_path: Path) -> None:
    model = build_model("fcn_resnet50").eval()
    path = export_onnx(model, tmp_path / "fcn.onnx", contract=architecture_info("fcn_resnet50").contract(),
                       sample_size=(64, 64))
    proto = onnx.load(str(path))
    assert proto.graph.output[0].name == "logits2"
    metadata = {p.key: p.value for p in proto.metadata_props}
    assert metadata["caustic_ros.output"] == "logits2"
    bgr = np.random.default_rng(1).integers(0, 256, (64, 80, 3), dtype=np.uint8)
    rgb = torch.from_numpy(np.ascontiguousarray(bgr[..., ::-1].transpose(2, 0, 1))).float()[None] / 255.0
    with torch.no_grad():
        expected = torch.softmax(model(rgb), dim=1)[0, 1].numpy()
    assert np.abs(OnnxSegmenter(path, threads=1, inference_long_side=0).probability(bgr) - expected).max() < 1e-4


def test_a_contract_that_does_not_fit_the_network_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="does not fit"):
        export_onnx(build_model("causticnet"), tmp_path / "bad.onnx", contract=ModelContract(output="logits2"))
    assert not list(tmp_path.iterdir())


def test_onnx_and_torch_flop_counts_agree(tmp_path: Path) -> None:
    model = build_model("causticnet").eval()
    path = export_onnx(model, tmp_path / "m.onnx", contract=architecture_info("causticnet").contract())
    counted = onnx_flops(path, 120, 160)
    assert counted.flops == torch_flops(model, 120, 160).flops
    assert counted.gflops == pytest.approx(counted.flops / 1e9)
    # Convolutions scale with the pixel count.
    assert onnx_flops(path, 240, 320).flops == pytest.approx(4 * counted.flops, rel=0.02)


def test_the_mask_of_an_exported_model_has_the_image_size(tmp_path: Path) -> None:
    path = export_onnx(_trained_looking("causticnet"), tmp_path / "m.onnx",
                       contract=architecture_info("causticnet").contract())
    image = cv2.cvtColor(np.full((31, 47), 128, np.uint8), cv2.COLOR_GRAY2BGR)
    probability = OnnxSegmenter(path).probability(image)
    assert probability.shape == (31, 47) and probability.dtype == np.float32
    assert ((probability >= 0) & (probability <= 1)).all()


def test_a_video_model_exports_image_and_reference_inputs(tmp_path: Path) -> None:
    torch.manual_seed(4)
    model = build_model("causticnet_video")
    model.train()
    with torch.no_grad():
        model(torch.rand(4, 4, 64, 64))
    model.eval()
    contract = architecture_info("causticnet_video").contract()
    assert contract.reference == "luma_darkest"
    path = export_onnx(model, tmp_path / "video.onnx", contract=contract)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [(i.name, i.shape[1]) for i in session.get_inputs()] == [("image", 3), ("reference", 1)]
    image, reference = torch.rand(1, 3, 40, 56), torch.rand(1, 1, 40, 56)
    with torch.no_grad():
        expected = torch.sigmoid(model(torch.cat([image, reference], 1))).numpy()
    actual = session.run(None, {"image": image.numpy(), "reference": reference.numpy()})[0]
    assert np.abs(actual - expected).max() < 1e-4

    segmenter = OnnxSegmenter(path, threads=1, inference_long_side=0)
    assert segmenter.takes_reference
    assert segmenter.contract == contract
    bgr = np.random.default_rng(1).integers(0, 256, (40, 56, 3), dtype=np.uint8)
    luma = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    darker = (luma // 2).astype(np.uint8)
    rgb = torch.from_numpy(np.ascontiguousarray(bgr[..., ::-1].transpose(2, 0, 1))).float()[None] / 255.0
    with torch.no_grad():
        as_photo = torch.sigmoid(model(torch.cat([rgb, torch.from_numpy(luma).float()[None, None] / 255.0], 1)))
        with_reference = torch.sigmoid(model(torch.cat([rgb, torch.from_numpy(darker).float()[None, None] / 255.0], 1)))
    # A photograph is its own reference; a given reference is used, at the image size or the working size.
    np.testing.assert_allclose(segmenter.probability(bgr), as_photo[0, 0].numpy(), atol=1e-4)
    np.testing.assert_allclose(segmenter.probability(bgr, darker), with_reference[0, 0].numpy(), atol=1e-4)
    assert np.abs(segmenter.probability(bgr, darker) - segmenter.probability(bgr)).max() > 1e-3
    sliding = OnnxSegmenter(path, threads=1, inference_long_side=0, sliding_window=True, window=32, stride=8)
    assert sliding.probability(bgr, darker).shape == (40, 56)
    with pytest.raises(ModelError, match="reference"):
        segmenter.probability(bgr, darker.astype(np.float32))


def test_a_model_declaring_a_reference_must_take_two_inputs(tmp_path: Path) -> None:
    model = _trained_looking("causticnet")
    path = export_onnx(model, tmp_path / "m.onnx", contract=architecture_info("causticnet").contract())
    proto = onnx.load(str(path))
    proto.metadata_props.add(key="caustic_ros.reference", value="luma_darkest")
    onnx.save(proto, str(path))
    with pytest.raises(ModelError, match="reference inputs"):
        OnnxSegmenter(path)
    proto.metadata_props[-1].value = "optical_flow"
    onnx.save(proto, str(path))
    with pytest.raises(ModelError, match="reference must be"):
        OnnxSegmenter(path)
