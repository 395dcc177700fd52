"""Segmenters and the ONNX contract, on real onnxruntime sessions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from caustic_ros.core.segmentation import (
    DEFAULT_INFERENCE_LONG_SIDE,
    OnnxSegmenter,
    ThresholdSegmenter,
    make_segmenter,
    mask_from_probability,
)
from caustic_ros.errors import ConfigError, ModelError


def half_bright_image(height: int = 48, width: int = 64) -> np.ndarray:
    image = np.full((height, width, 3), 40, np.uint8)
    image[:, width // 2:] = 230
    return image


@pytest.mark.parametrize("output", ["probability", "logit", "logits2"])
def test_onnx_segmenter_reads_every_output_kind_the_contract_allows(brightness_model, output: str) -> None:
    segmenter = OnnxSegmenter(brightness_model("m.onnx", output=output), threads=1)
    prob = segmenter.probability(half_bright_image())
    assert prob.shape == (48, 64) and prob.dtype == np.float32
    assert prob[:, :32].max() < 0.2 and prob[:, 32:].min() > 0.8


@pytest.mark.parametrize("color_order", ["rgb", "bgr"])
def test_input_follows_the_contract_colour_order_and_scale(brightness_model, color_order: str) -> None:
    # The model sees only its first channel: red for an RGB model, blue for a BGR one.
    path = brightness_model("m.onnx", channel_weights=(3.0, 0.0, 0.0),
                            metadata={"caustic_ros.color_order": color_order})
    segmenter = OnnxSegmenter(path, threads=1)
    image = np.zeros((8, 8, 3), np.uint8)
    image[:, :4, 2] = 255          # red in BGR
    image[:, 4:, 0] = 255          # blue in BGR
    prob = segmenter.probability(image)
    red_caustic = color_order == "rgb"
    assert bool(prob[:, :4].min() > 0.99) == red_caustic
    assert bool(prob[:, 4:].min() > 0.99) != red_caustic
    # pixel / 255: a first channel at 128/255 sits just above the model's 0.5 switch point.
    image[:] = 0
    image[..., 2 if red_caustic else 0] = 128
    expected = 1.0 / (1.0 + np.exp(-30.0 * (128 / 255 - 0.5)))
    assert np.allclose(segmenter.probability(image), expected, atol=1e-4)


def test_sliding_window_averages_to_the_full_frame_result_for_a_pointwise_model(brightness_model) -> None:
    path = brightness_model("m.onnx")
    image = np.random.default_rng(0).integers(0, 255, (150, 290, 3), np.uint8)
    full = OnnxSegmenter(path, threads=1).probability(image)
    tiled = OnnxSegmenter(path, threads=1, sliding_window=True).probability(image)
    np.testing.assert_allclose(tiled, full, atol=1e-5)


def test_inference_scale_returns_probability_at_input_size(brightness_model) -> None:
    segmenter = OnnxSegmenter(brightness_model("m.onnx"), inference_scale=0.5)
    assert segmenter.probability(half_bright_image(61, 83)).shape == (61, 83)


def test_the_network_runs_at_the_working_size_whatever_the_camera_resolution(brightness_model) -> None:
    segmenter = OnnxSegmenter(brightness_model("m.onnx"))
    assert segmenter.inference_long_side == DEFAULT_INFERENCE_LONG_SIDE == 640
    assert segmenter.working_size(4000, 3000) == (640, 480)
    assert segmenter.working_size(160, 120) == (640, 480)
    assert segmenter.working_size(1920, 1080) == (640, 360)
    assert segmenter.working_size(480, 640) == (480, 640)
    assert OnnxSegmenter(brightness_model("m.onnx"), inference_long_side=0).working_size(1280, 960) == (1280, 960)
    halved = OnnxSegmenter(brightness_model("m.onnx"), inference_scale=0.5)
    assert halved.working_size(1280, 960) == (320, 240)


def test_the_working_size_is_described_for_logs(brightness_model) -> None:
    assert OnnxSegmenter(brightness_model("m.onnx")).working_size_description() == "longer side 640 px"
    native = OnnxSegmenter(brightness_model("m.onnx"), inference_long_side=0, inference_scale=0.5)
    assert native.working_size_description() == "each image's own size x 0.5"


@pytest.mark.parametrize("size", [(120, 160), (960, 1280)])
def test_resized_inference_gives_the_probability_at_the_input_size(brightness_model, size) -> None:
    # A per-pixel model is blind to scale, so away from the one edge the resized run and the
    # run at the input's own size agree.
    height, width = size
    image = half_bright_image(height, width)
    resized = OnnxSegmenter(brightness_model("m.onnx")).probability(image)
    native = OnnxSegmenter(brightness_model("m.onnx"), inference_long_side=0).probability(image)
    assert resized.shape == native.shape == (height, width)
    away_from_edge = np.abs(np.arange(width) - width // 2) > 4
    np.testing.assert_allclose(resized[:, away_from_edge], native[:, away_from_edge], atol=1e-4)


@pytest.mark.parametrize("long_side", [-1, 16, 9000])
def test_a_working_size_out_of_range_is_a_config_error(brightness_model, long_side: int) -> None:
    with pytest.raises(ConfigError, match="inference_long_side"):
        OnnxSegmenter(brightness_model("m.onnx"), inference_long_side=long_side)


def test_size_multiple_pads_and_crops_back(brightness_model) -> None:
    path = brightness_model("m.onnx", metadata={"caustic_ros.size_multiple": "16"})
    segmenter = OnnxSegmenter(path)
    assert segmenter.contract.size_multiple == 16
    assert segmenter.probability(half_bright_image(37, 53)).shape == (37, 53)


def test_missing_or_garbage_model_is_a_model_error(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="not found"):
        OnnxSegmenter(tmp_path / "absent.onnx")
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"this is not a protobuf")
    with pytest.raises(ModelError, match="cannot load"):
        OnnxSegmenter(garbage)


def test_bad_contract_metadata_is_a_model_error(brightness_model) -> None:
    path = brightness_model("m.onnx", metadata={"caustic_ros.output": "heatmap"})
    with pytest.raises(ModelError, match="output must be one of"):
        OnnxSegmenter(path)


def test_mask_from_probability_thresholds_and_dilates() -> None:
    prob = np.zeros((21, 21), np.float32)
    prob[10, 10] = 0.9
    assert mask_from_probability(prob, 0.5).sum() == 255
    grown = mask_from_probability(prob, 0.5, margin_px=3)
    assert grown[10, 13] == 255 and grown[10, 14] == 0 and grown.dtype == np.uint8


def test_threshold_baseline_flags_bright_pixels_and_accepts_mono() -> None:
    prob = ThresholdSegmenter().probability(half_bright_image()[:, :, 0])
    assert prob[:, :30].max() < 0.5 < prob[:, 34:].min()


def test_make_segmenter_rejects_unknown_names() -> None:
    with pytest.raises(ConfigError):
        make_segmenter("magic")
