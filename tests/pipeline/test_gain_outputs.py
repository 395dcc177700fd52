"""The mask stage with a light-field model: the mask from the gain, caustic_gain and image_flattened."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from caustic_ros.core.light_field import to_linear
from caustic_ros.errors import ConfigError
from caustic_ros.io.image_codec import decode_image
from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor
from caustic_ros.pipeline.output_messages import MESSAGE_TYPE_NAMES, MessageTypes, output_message
from caustic_ros.pipeline.stage import ENCODED_IMAGE, MONO8_IMAGE, Frame, MaskStage, flattened_encoding

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
#: The test model says log G = 2 * (mean colour / 255 - 0.5).
SLOPE = 2.0


@pytest.fixture
def gain_model(brightness_model):
    return brightness_model("gain.onnx", output="log_gain", gain=SLOPE)


def ramp(encoding_channels: int = 3) -> np.ndarray:
    values = np.tile(np.linspace(0, 255, 64).astype(np.uint8), (48, 1))
    return values if encoding_channels == 1 else np.dstack([values] * encoding_channels)


def expected_gain(image: np.ndarray) -> np.ndarray:
    mean = image.astype(np.float32).mean(axis=2) if image.ndim == 3 else image.astype(np.float32)
    return np.exp(SLOPE * (mean / 255.0 - 0.5))


def test_the_mask_is_where_the_gain_reaches_the_threshold(gain_model) -> None:
    image = ramp()
    for threshold in (0.3, 0.6):
        processor = MaskProcessor(MaskConfig(model_path=str(gain_model), inference_long_side=0,
                                             gain_threshold=threshold, publish_gain=True))
        assert processor.predicts_gain
        result = processor.process(image)
        assert result.gain is not None and result.gain.dtype == np.float32 and result.gain.shape == (48, 64)
        assert np.allclose(result.gain, expected_gain(image), rtol=1e-3)
        caustic = result.mask == 255
        truth = expected_gain(image) >= 1.0 + threshold
        # Only the column at the threshold itself may differ (float rounding).
        assert (caustic != truth).sum() <= 48
        assert caustic[:, -1].all() and not caustic[:, :20].any()


def test_the_stage_publishes_gain_and_flattened_frames_that_decode_to_what_it_computed(gain_model) -> None:
    config = MaskConfig(model_path=str(gain_model), inference_long_side=0, publish_gain=True, publish_flattened=True)
    stage = MaskStage(MaskProcessor(config))
    assert stage.outputs() == {"caustic_mask": MONO8_IMAGE, "caustic_gain": ENCODED_IMAGE,
                               "image_flattened": ENCODED_IMAGE}
    image = ramp()
    frame = Frame(camera="/rov/front", image=image, stamp_ns=5_000_000_001, frame_id="front_optical", encoding="rgb8")
    result = stage.process(frame)
    assert [o.topic for o in result.outputs] == ["/rov/front/caustic_mask", "/rov/front/caustic_gain",
                                                 "/rov/front/image_flattened"]
    types = MessageTypes.from_typestore(TYPESTORE)
    gain_msg, flat_msg = (output_message(output, types) for output in result.outputs[1:])
    for output, message in zip(result.outputs[1:], (gain_msg, flat_msg)):
        again = TYPESTORE.deserialize_cdr(TYPESTORE.serialize_cdr(message, MESSAGE_TYPE_NAMES[output.kind]),
                                          MESSAGE_TYPE_NAMES[output.kind])
        assert (again.header.stamp.sec, again.header.stamp.nanosec, again.header.frame_id) == (5, 1, "front_optical")
    assert gain_msg.encoding == "32FC1" and np.array_equal(decode_image(gain_msg), result.value.gain)
    assert flat_msg.encoding == "rgb8"  # the camera's own encoding
    flat = decode_image(flat_msg)
    assert np.array_equal(flat, result.value.flattened)
    # Divided in linear light: where the model says G > 1 the frame got darker, where G < 1 brighter.
    ratio = to_linear(image[..., 0])[:, 1:] / to_linear(flat[..., 0])[:, 1:]
    assert np.allclose(ratio[:, 10:-10], expected_gain(image)[:, 11:-10], rtol=0.08)


def test_a_mask_only_model_refuses_gain_outputs_with_one_clear_error(brightness_model) -> None:
    with pytest.raises(ConfigError, match="publish_gain needs a light-field model"):
        MaskProcessor(MaskConfig(model_path=str(brightness_model()), publish_gain=True))
    processor = MaskProcessor(MaskConfig(model_path=str(brightness_model())))
    with pytest.raises(ConfigError, match="publish_flattened needs a light-field model"):
        processor.reconfigured(dataclasses.replace(processor.config, publish_flattened=True))
    assert processor.process(ramp()).gain is None


def test_a_changed_gain_threshold_keeps_the_session(gain_model) -> None:
    processor = MaskProcessor(MaskConfig(model_path=str(gain_model), inference_long_side=0))
    stricter = processor.reconfigured(dataclasses.replace(processor.config, gain_threshold=0.8))
    assert stricter.segmenter is processor.segmenter
    assert (stricter.process(ramp()).mask > 0).sum() < (processor.process(ramp()).mask > 0).sum()


def test_flattened_frames_keep_the_camera_encoding_where_they_can() -> None:
    bgr = np.zeros((4, 4, 3), np.uint8)
    assert flattened_encoding("rgb8", bgr) == "rgb8"
    assert flattened_encoding("bgr8", bgr) == "bgr8"
    assert flattened_encoding("bayer_rggb8", bgr) == "bgr8"  # published debayered
    assert flattened_encoding("", bgr) == "bgr8"  # a compressed frame
    assert flattened_encoding("mono16", np.zeros((4, 4), np.uint16)) == "mono16"
    assert flattened_encoding("rgb8", np.zeros((4, 4), np.uint8)) == "mono8"
