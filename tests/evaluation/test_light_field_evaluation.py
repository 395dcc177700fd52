"""The frame evaluation's two truths and its flattening figures, on real renders and real ONNX models."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from caustic_ros.core.light_field import from_linear, mask_from_gain, to_linear
from caustic_ros.core.metrics import ConfusionCounts
from caustic_ros.core.segmentation import ThresholdSegmenter, mask_from_probability
from caustic_ros.evaluation.light_field_evaluation import (
    AS_IS,
    LOCAL_MEAN,
    MAX_ERROR_RATIO,
    MAX_RESIDUAL,
    MIN_FIDELITY,
    MODEL,
    TRUE_GAIN,
    FlatteningCounts,
)
from caustic_ros.evaluation.mask_evaluation import (
    FrameEvaluation,
    FrameEvaluationConfig,
    physical_truth,
    render_eval_frames,
    unlit_bright_objects,
)
from caustic_ros.synth.camera import PinholeCamera
from caustic_ros.synth.render import render_frame
from caustic_ros.synth.scene import sample_scene_config
from caustic_ros.synth.seabed import SCENE_FAMILIES

#: The shipped model's held-out families, small frames: each renders in well under a second.
FAMILIES = ("seagrass", "boulders")
SIZE = (96, 72)


def write_log_gain_model(path: Path, *, slope: float = 0.0) -> Path:
    """A real ONNX light-field model following the contract: ``log G = slope * (mean colour - 0.5)``
    (``slope`` 0: a calm surface everywhere)."""
    import onnx
    from onnx import TensorProto, helper

    from caustic_ros.core.model_contract import ModelContract

    weight = helper.make_tensor("w", TensorProto.FLOAT, [1, 3, 1, 1], [slope / 3.0] * 3)
    bias = helper.make_tensor("b", TensorProto.FLOAT, [1], [-slope / 2.0])
    graph = helper.make_graph(
        [helper.make_node("Conv", ["image", "w", "b"], ["log_gain"])], "brightness_gain",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["n", 3, "h", "w"])],
        [helper.make_tensor_value_info("log_gain", TensorProto.FLOAT, ["n", 1, "h", "w"])],
        initializer=[weight, bias])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for key, value in ModelContract(output="log_gain", architecture="brightness_gain").to_metadata().items():
        model.metadata_props.add(key=key, value=value)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def _evaluate(model: Path | str, **options: Any) -> Any:
    config = FrameEvaluationConfig(model_path=str(model), families=FAMILIES, frames=2, width=SIZE[0], height=SIZE[1],
                                   long_side=0, threads=1, **options)
    return FrameEvaluation(config).run()


@pytest.fixture(scope="module")
def calm_model_result(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The evaluation of a light-field model that sees a calm surface everywhere."""
    return _evaluate(write_log_gain_model(tmp_path_factory.mktemp("calm") / "calm.onnx"), examples=True)


def _textured_frame(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A calm reference with fine texture, a smooth gain field of 0.6..2.4 and the frame it lights."""
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.random((96, 128)).astype(np.float32), (0, 0), 1.5)
    texture = (texture - texture.min()) / (texture.max() - texture.min())
    reference = from_linear(np.dstack([0.05 + 0.25 * texture] * 3))
    field = cv2.GaussianBlur(rng.random((96, 128)).astype(np.float32), (0, 0), 3.0)
    gain = (0.6 + 1.8 * (field - field.min()) / (field.max() - field.min())).astype(np.float32)
    return reference, from_linear(to_linear(reference) * gain[..., None]), gain


def test_dividing_the_true_gain_out_gives_the_reference_back_and_the_frame_as_it_is_does_not() -> None:
    from caustic_ros.core.light_field import flattened

    reference, image, gain = _textured_frame()
    truth = mask_from_gain(gain)
    as_is, true_gain = FlatteningCounts(), FlatteningCounts()
    as_is.add(image, image, reference, truth)
    true_gain.add(flattened(image, gain), image, reference, truth)
    assert as_is.scores().error_ratio == 1.0 and as_is.scores().residual > 0.3
    scores = true_gain.scores()
    assert scores.residual == 0.0 and scores.fidelity > 0.99 > as_is.scores().fidelity and scores.error_ratio < 0.05


def test_the_residual_reads_display_grey_and_the_error_ratio_linear_light() -> None:
    reference = np.full((4, 4, 3), 100, np.uint8)
    # 1.5x the reference's linear light is only 1.2x its display value: not a residual.
    brighter = from_linear(to_linear(reference) * 1.5)
    counts = FlatteningCounts()
    counts.add(brighter, brighter, reference, np.ones((4, 4), bool))
    assert counts.scores().residual == 0.0
    # 1.7x its linear light is 1.27x its display value: still lit.
    lit = from_linear(to_linear(reference) * 1.7)
    counts.add(lit, lit, reference, np.ones((4, 4), bool))
    assert counts.scores().residual == pytest.approx(0.5)
    # Half the way back in linear light halves the error; in display values it would not.
    image = from_linear(to_linear(reference) * 2.0)
    halfway = from_linear(to_linear(reference) * 1.5)
    ratio = FlatteningCounts()
    ratio.add(halfway, image, reference, np.zeros((4, 4), bool))
    assert ratio.scores().error_ratio == pytest.approx(0.5, abs=0.02)
    assert math.isnan(ratio.scores().residual)  # no caustic pixel to be lit


def test_flattening_counts_refuse_images_of_different_sizes() -> None:
    with pytest.raises(ValueError, match="differ in size"):
        FlatteningCounts().add(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5, 3), np.uint8),
                               np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), bool))


def test_the_true_gain_meets_every_flattening_target_on_rendered_frames_and_the_frame_as_it_is_scores_one(
        calm_model_result: Any) -> None:
    table = calm_model_result.flattening
    true_gain = table.scores("all", TRUE_GAIN)
    assert true_gain.residual <= MAX_RESIDUAL and true_gain.fidelity >= MIN_FIDELITY
    assert true_gain.error_ratio <= MAX_ERROR_RATIO
    assert all(table.scores(family, AS_IS).error_ratio == 1.0 for family in (*FAMILIES, "all"))
    local_mean = table.scores("all", LOCAL_MEAN)
    assert true_gain.error_ratio < local_mean.error_ratio < 1.0
    assert local_mean.residual < table.scores("all", AS_IS).residual
    assert true_gain.frames == 2 * len(FAMILIES)


def test_a_model_that_sees_a_calm_surface_flattens_nothing_and_masks_nothing(calm_model_result: Any) -> None:
    table = calm_model_result.flattening
    assert [row.method for row in table.rows if row.label == "all"] == [AS_IS, LOCAL_MEAN, MODEL, TRUE_GAIN]
    assert table.scores("all", MODEL) == table.scores("all", AS_IS)  # a gain of 1 leaves every pixel as it is
    assert calm_model_result.table.scores("all", "model").caustic_f1 == 0.0
    lines = calm_model_result.lines()
    assert lines[-1].startswith("flattening targets: residual <= 0.05 (got ") and lines[-1].endswith("0 of 3 met")
    # image | reference | two truths | model overlay | threshold | flattened by the model and the local mean
    assert calm_model_result.examples.shape[1] == 8 * (320 + 4) + 4


def test_the_physical_table_scores_against_the_gain_and_the_paper_table_against_the_label(
        calm_model_result: Any) -> None:
    physical, paper = ConfusionCounts(), ConfusionCounts()
    threshold = ThresholdSegmenter()
    for family in FAMILIES:
        for frame in render_eval_frames(family, 2, *SIZE, seed=calm_model_result.seed):
            predicted = mask_from_probability(threshold.probability(frame.image))
            physical.add(predicted, frame.gain >= 1.3, unlit_bright_objects(frame, "physical"))
            paper.add(predicted, frame.mask, frame.unlit_bright_objects)
    assert calm_model_result.table.scores("all", "threshold") == physical.scores()
    assert calm_model_result.paper_table.scores("all", "threshold") == paper.scores()
    assert physical.scores().caustic_f1 != paper.scores().caustic_f1
    lines = calm_model_result.lines()
    assert lines[0].startswith("masks against the physical truth") and "within 1 px" in lines[1]
    assert lines[1 + 2 + 6].startswith("targets (physical truth): caustic F1 >= 85 %")
    assert "non-caustic F1 >= 95 %" in lines[9] and "flagged <= 5 %" in lines[9]
    assert lines[10].startswith("masks against the paper's label")
    report = calm_model_result.report()
    assert report["truth"] == "physical" and set(report["paper_label_scores"]["all"]) == {"model", "threshold"}
    assert report["scores"]["all"]["threshold"]["caustic_f1_tolerant"] >= report["scores"]["all"]["threshold"][
        "caustic_f1"]
    assert report["flattening"]["figures"]["all"][AS_IS]["error_ratio"] == 1.0


def test_a_mask_only_model_has_no_model_flattening_row(brightness_model: Any) -> None:
    result = _evaluate(brightness_model(), examples=True)
    assert {row.method for row in result.flattening.rows} == {AS_IS, LOCAL_MEAN, TRUE_GAIN}
    assert result.flattening.scores("all", MODEL) is None
    assert "no model row" in result.lines()[-1]
    assert result.examples.shape[1] == 7 * (320 + 4) + 4


def test_unlit_bright_objects_of_the_physical_truth_are_those_seen_no_brighter_than_calm() -> None:
    config = sample_scene_config("mixed_bright", np.random.default_rng([0, 0x5ADE]))
    frame = render_frame(config, time_s=2.0, camera=PinholeCamera.from_fov(*SIZE), seed=1)
    physical = unlit_bright_objects(frame, "physical")
    assert physical.any() and not (physical & physical_truth(frame)).any()
    assert (physical & (frame.mask > 0)).any()  # unlit, but inside the label's blurred margin
    assert np.array_equal(unlit_bright_objects(frame, "paper label"), frame.unlit_bright_objects)


def test_the_default_frames_are_rendered_as_before_and_the_wide_world_changes_them() -> None:
    family = "boulders"
    rng = np.random.default_rng([5, SCENE_FAMILIES.index(family), 0])
    config = sample_scene_config(family, rng)
    camera = PinholeCamera.from_fov(*SIZE, horizontal_fov_deg=float(rng.uniform(60.0, 90.0)))
    jpeg = int(rng.integers(75, 96)) if rng.random() < 0.7 else None
    before = render_frame(config, time_s=float(rng.uniform(0.0, 20.0)), camera=camera,
                          seed=int(rng.integers(0, 2**31 - 1)), jpeg_quality=jpeg)
    default = next(render_eval_frames(family, 1, *SIZE, seed=5))
    wide = next(render_eval_frames(family, 1, *SIZE, seed=5, wide_world=True))
    again = next(render_eval_frames(family, 1, *SIZE, seed=5, wide_world=True))
    assert np.array_equal(default.image, before.image) and np.array_equal(default.gain, before.gain)
    assert wide.time_s == default.time_s and not np.array_equal(wide.image, default.image)
    assert np.array_equal(wide.image, again.image)


def test_the_wide_world_is_said_in_the_evaluation_line(brightness_model: Any) -> None:
    evaluation = FrameEvaluation(FrameEvaluationConfig(model_path=str(brightness_model()), families=("boulders",),
                                                       frames=1, width=SIZE[0], height=SIZE[1], long_side=0,
                                                       wide_world=True))
    assert "seed 10000000, widened world)" in evaluation.lines()[1]
    result = evaluation.run()
    assert result.wide_world and result.report()["wide_world"] is True
