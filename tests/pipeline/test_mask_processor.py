"""The mask stage with a video model: photographs on their own, video with each camera's history."""

from __future__ import annotations

import numpy as np
import pytest

from caustic_ros.core.segmentation import OnnxSegmenter, default_model_path
from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor


@pytest.fixture(scope="module")
def dive():
    """A 10 Hz moving-camera sequence of a held-out seabed family, as ``(time_s, frame)``."""
    from caustic_ros.evaluation.mask_evaluation import render_eval_sequence

    return list(render_eval_sequence("boulders", 1, 12, 320, 240, seed=7))


@pytest.fixture
def video(video_model) -> MaskProcessor:
    return MaskProcessor(MaskConfig(model_path=str(video_model), threads=1))


def test_a_video_model_runs_next_to_the_shipped_single_image_one(video, video_model):
    assert video.temporal
    assert video.segmenter.path == video_model
    assert video.single is not None and video.single.path == default_model_path()
    assert not video.single.takes_reference
    assert not MaskProcessor(MaskConfig()).temporal  # the shipped model sees each frame on its own


def test_each_stream_builds_its_own_history_from_stamped_frames(video, dive):
    depths = {"left": [], "right": []}
    for time_s, frame in dive:
        for stream in depths:
            result = video.process(frame.image, stream=f"/{stream}", stamp_s=50.0 + time_s)
            depths[stream].append(result.reference_frames)
            assert result.mask.shape == frame.mask.shape
            assert result.reference is not None and result.reference.shape == (480, 640)  # the working size
    assert depths["left"] == depths["right"]
    assert depths["left"][0] == 0 and depths["left"][-1] == 4
    assert video.history("/left").resets == 0


def test_the_video_model_sees_the_seabed_under_the_caustics(video, dive):
    for time_s, frame in dive:
        result = video.process(frame.image, stream="cam", stamp_s=time_s)
    truth = frame.mask > 0
    # The excess-light model flags what is brighter than the reference: with four earlier
    # frames the reference is dark under today's caustics, so they are found.
    recall = np.count_nonzero((result.mask > 0) & truth) / np.count_nonzero(truth)
    assert result.reference_frames == 4 and recall > 0.8, recall


def test_photographs_and_first_frames_are_masked_by_the_single_image_model(video, dive):
    single = OnnxSegmenter(default_model_path(), threads=1)
    _, frame = dive[-1]
    photo = video.process(frame.image)
    assert photo.reference_frames == 0 and photo.reference is None
    assert np.array_equal(photo.mask > 0, single.probability(frame.image) >= 0.5)
    first = video.process(frame.image, stream="new camera", stamp_s=3.0)
    assert first.reference_frames == 0
    assert np.array_equal(first.mask, photo.mask)


def test_no_earlier_frames_means_every_frame_goes_to_the_single_image_model(video_model, dive):
    processor = MaskProcessor(MaskConfig(model_path=str(video_model), temporal_frames=0, threads=1))
    assert not processor.temporal
    single = OnnxSegmenter(default_model_path(), threads=1)
    for k, (_, frame) in enumerate(dive[:3]):
        result = processor.process(frame.image, stream="cam", stamp_s=0.1 * k)
        assert result.reference_frames == 0 and result.reference is None
        assert np.array_equal(result.mask > 0, single.probability(frame.image) >= 0.5)


def test_the_single_image_models_masks_follow_the_gain_threshold(video_model, dive):
    stricter = MaskProcessor(MaskConfig(model_path=str(video_model), gain_threshold=0.8, threads=1))
    _, frame = dive[-1]
    photo = stricter.process(frame.image)
    single = OnnxSegmenter(default_model_path(), threads=1)
    # The same decision up to where resampling the field and the confidence differ: edges.
    assert np.mean((photo.mask > 0) == (single.log_gain(frame.image) >= np.float32(np.log(1.8)))) > 0.995
    assert 0 < np.count_nonzero(photo.mask) < np.count_nonzero(single.probability(frame.image) >= 0.5)


def test_the_first_pass_runs_full_frame_even_with_the_sliding_window(video_model, dive):
    tiled = MaskProcessor(MaskConfig(model_path=str(video_model), sliding_window=True, threads=1))
    full = MaskProcessor(MaskConfig(model_path=str(video_model), threads=1))
    for k, (_, frame) in enumerate(dive[:6]):
        tiled_result = tiled.process(frame.image, stream="cam", stamp_s=0.3 * k)
        full_result = full.process(frame.image, stream="cam", stamp_s=0.3 * k)
        assert tiled_result.reference_frames == full_result.reference_frames
        if full_result.reference is not None:
            assert np.array_equal(tiled_result.reference, full_result.reference)
    assert full_result.reference_frames > 0


def test_a_single_image_model_ignores_the_temporal_settings():
    processor = MaskProcessor(MaskConfig(model_path=str(default_model_path()), temporal_frames=4))
    assert not processor.temporal and processor.single is None
    image = np.full((48, 64, 3), 90, np.uint8)
    assert processor.process(image, stream="cam", stamp_s=1.0).reference_frames == 0


def test_a_threshold_or_margin_change_keeps_the_model_session_and_a_model_change_does_not(tmp_path):
    from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor

    processor = MaskProcessor(MaskConfig(segmenter="threshold"))
    image = np.full((48, 64, 3), 20, np.uint8)
    image[:, :32] = 250
    tighter = processor.reconfigured(MaskConfig(segmenter="threshold", threshold=0.3, margin_px=3))
    assert tighter.segmenter is processor.segmenter
    assert (tighter.process(image).mask[:, 34] == 255).all() and (processor.process(image).mask[:, 34] == 0).all()
    other = processor.reconfigured(MaskConfig(segmenter="threshold", sliding_window=True))
    assert other.segmenter is not processor.segmenter
