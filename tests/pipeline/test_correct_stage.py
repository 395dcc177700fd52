"""The correct stage on a rendered stereo dive, after masks, features and odometry, as replay and nodes run it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from caustic_ros.core.correction import CorrectionConfig
from caustic_ros.errors import ConfigError
from caustic_ros.evaluation.stereo_sequences import stereo_sequence
from caustic_ros.pipeline.correct_stage import CorrectStage, KeyframeSchedule
from caustic_ros.pipeline.feature_stage import FeatureStage
from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor
from caustic_ros.pipeline.odometry_stage import OdometryStage
from caustic_ros.pipeline.output_messages import MESSAGE_TYPE_NAMES, MessageTypes, output_message
from caustic_ros.pipeline.stage import DISPARITY_IMAGE, Frame, MaskStage
from caustic_ros.pipeline.stereo_runner import CameraPair, StereoRunner

LEFT, RIGHT = "/stereo/left", "/stereo/right"


@pytest.fixture(scope="module")
def dive():
    """A 2 s dive at 320x240 with the shipped model's masks and its ground truth."""
    sequence = stereo_sequence("pebbles", seconds=2.0, seed=5, size=(320, 240), seabed_texels=512)
    masks = MaskStage(MaskProcessor(MaskConfig()))
    frames = []
    for sample in sequence:
        stamp_ns = int(round(sample.stamp_s * 1e9))
        pair = []
        for camera, rendered, model in ((LEFT, sample.left, sequence.left_camera),
                                        (RIGHT, sample.right, sequence.right_camera)):
            frame = Frame(camera, rendered.image, stamp_ns, camera.strip("/").replace("/", "_"), model)
            pair.append((frame, masks.process(frame).value, rendered))
        frames.append(pair)
    return sequence, frames


def _run(frames, stages):
    rig = CameraPair.of(LEFT, RIGHT)
    runner = StereoRunner([rig], stages)
    done = []
    for (left, left_mask, left_truth), (right, right_mask, _) in frames:
        runner.offer(left, {"masks": left_mask})
        outcome = runner.offer(right, {"masks": right_mask})
        assert outcome is not None, runner.counts.last_error
        done.append((outcome, left_truth))
    return runner, done


def _bright_share(image: np.ndarray, reference: np.ndarray, caustic: np.ndarray) -> float:
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)
    calm = cv2.cvtColor(reference, cv2.COLOR_BGR2GRAY).astype(np.float32)
    return float(np.mean(grey[caustic] > 1.25 * calm[caustic]))


def test_keyframes_are_corrected_from_earlier_ones_with_the_odometry_poses(dive) -> None:
    _, frames = dive
    runner, done = _run(frames, lambda rig: [FeatureStage(rig.namespace), OdometryStage(rig.namespace),
                                             CorrectStage(rig)])
    stage = runner.stages(runner.rigs[0])[2]
    corrected = [(outcome, truth) for outcome, truth in done if outcome.results["correct"].value]
    # 21 pairs at 10 Hz, a keyframe each 0.5 s (5), the first has nothing earlier to fill from.
    assert stage.counts.keyframes == 5 and len(corrected) == 4
    before, after = [], []
    for outcome, truth in corrected:
        topics = {output.topic: output for output in outcome.outputs}
        assert {"/stereo/left/image_corrected", "/stereo/left/correction_mask",
                "/stereo/left/residual_mask"} <= set(topics)
        assert topics["/stereo/left/image_corrected"].payload.encoding == "bgr8"  # what the frames said: nothing
        image = topics["/stereo/left/image_corrected"].payload.image
        replaced = topics["/stereo/left/correction_mask"].payload > 0
        assert topics["/stereo/left/image_corrected"].stamp_ns == outcome.pair.stamp_ns
        assert np.array_equal(image[~replaced], outcome.pair.left.image[~replaced])
        caustic = truth.mask > 0
        before.append(_bright_share(outcome.pair.left.image, truth.reference, caustic))
        after.append(_bright_share(image, truth.reference, caustic))
    assert np.mean(after) < 0.7 * np.mean(before), (before, after)
    assert stage.summary()["corrected"] == 4


def test_disparity_images_are_filled_as_stereo_image_proc_fills_them(dive) -> None:
    _, frames = dive
    schedule = KeyframeSchedule(keyframe_interval_s=0.5)
    runner, done = _run(frames[:11], lambda rig: [FeatureStage(rig.namespace), OdometryStage(rig.namespace),
                                                  CorrectStage(rig, CorrectionConfig(geometry="rectified"),
                                                               schedule)])
    disparities = [output for outcome, _ in done for output in outcome.outputs if output.kind == DISPARITY_IMAGE]
    assert disparities and all(output.topic == "/stereo/left/keyframe_disparity" for output in disparities)
    from rosbags.typesys import Stores, get_typestore
    message = output_message(disparities[0], MessageTypes.from_typestore(get_typestore(Stores.ROS2_JAZZY)))
    assert MESSAGE_TYPE_NAMES[DISPARITY_IMAGE] == "stereo_msgs/msg/DisparityImage"
    assert message.image.encoding == "32FC1" and message.delta_d == pytest.approx(1 / 16)
    assert message.f > 0 and message.t > 0  # calibrated, and metric from the odometry
    values = np.frombuffer(message.image.data.tobytes(), np.float32)
    assert np.all(values >= message.min_disparity - 1) and np.all(values <= message.max_disparity)


def test_corrected_images_keep_the_cameras_own_8_bit_encoding(dive) -> None:
    import dataclasses

    from rosbags.typesys import Stores, get_typestore

    from caustic_ros.io.image_codec import decode_image

    _, frames = dive
    rgb = [tuple((dataclasses.replace(frame, encoding="rgb8"), mask, truth) for frame, mask, truth in pair)
           for pair in frames[:6]]
    _, done = _run(rgb, lambda rig: [CorrectStage(rig)])
    corrected = [output for outcome, _ in done for output in outcome.outputs
                 if output.topic == "/stereo/left/image_corrected"]
    assert len(corrected) == 1 and corrected[0].payload.encoding == "rgb8"
    message = output_message(corrected[0], MessageTypes.from_typestore(get_typestore(Stores.ROS2_JAZZY)))
    assert message.encoding == "rgb8"
    assert np.array_equal(decode_image(message), corrected[0].payload.image)  # decoded back to BGR, unchanged


def test_without_odometry_the_pairs_are_uncalibrated_or_from_their_own_matches(dive) -> None:
    _, frames = dive
    runner, done = _run(frames, lambda rig: [CorrectStage(rig)])
    stage = runner.stages(runner.rigs[0])[0]
    assert stage.counts.keyframes == 5
    assert stage.counts.corrected == 4 and stage.counts.replaced_px > 0


def test_cameras_outside_the_rig_namespace_are_refused() -> None:
    with pytest.raises(ConfigError, match="must lie under the rig namespace"):
        CorrectStage(CameraPair("/front/left", "/back/right", "/rig"))
    with pytest.raises(ConfigError, match="keyframe interval"):
        KeyframeSchedule(keyframe_interval_s=0.0)
