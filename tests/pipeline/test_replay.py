"""``caustic-ros replay``: every input message copied unchanged, one mask per frame with
its source's stamp, log time and size, damaged inputs processed as far as they can be."""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from caustic_ros.errors import BagError, ConfigError
from caustic_ros.io.bag_reader import open_bag
from caustic_ros.io.image_codec import decode_any
from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor
from caustic_ros.pipeline.replay import (
    ReplayConfig,
    TerminalProgress,
    find_camera_streams,
    format_duration,
    replay_bag,
    replay_mask_config,
)

BAG_KINDS = ("rosbag2_mcap", "rosbag2_sqlite3", "bare_mcap", "bare_db3", "rosbag1")
THRESHOLD = ReplayConfig(mask=MaskConfig(segmenter="threshold"))
SOURCES = {"/stereo/left": "/stereo/left/image_raw", "/stereo/right": "/stereo/right/image_raw",
           "/down": "/down/image_raw/compressed"}


def read_output(path: Path) -> list[tuple[str, str, int, bytes]]:
    with AnyReader([path]) as reader:
        return [(c.topic, c.msgtype, t, bytes(d)) for c, t, d in reader.messages()]


def decoded_output(path: Path, topic: str) -> list[tuple[int, object]]:
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:  # AnyReader reads every connection when given none
            return []
        return [(t, reader.deserialize(d, c.msgtype)) for c, t, d in reader.messages(connections=conns)]


@pytest.mark.parametrize("kind", BAG_KINDS)
def test_every_input_message_is_copied_with_its_bytes_type_and_log_time(recorded_bag, tmp_path, kind, digest_of):
    recording = recorded_bag(kind)
    before = digest_of(recording.path)
    summary = replay_bag(recording.path, tmp_path / "out", config=THRESHOLD)
    output = read_output(tmp_path / "out")
    copied = [entry for entry in output if not entry[0].endswith(("/caustic_mask", "/caustic_probability"))]
    assert copied == [(m.topic, m.msgtype, m.log_time_ns, m.data) for m in recording.messages]
    assert summary.messages_in == len(recording.messages)
    assert summary.byte_identical_passthrough is (kind != "rosbag1")
    assert digest_of(recording.path) == before  # the input was never written


@pytest.mark.parametrize("kind", BAG_KINDS)
def test_each_frame_gets_one_mask_with_its_source_stamp_log_time_and_size(recorded_bag, tmp_path, kind):
    recording = recorded_bag(kind)
    replay_bag(recording.path, tmp_path / "out", config=THRESHOLD)
    for camera, source in SOURCES.items():
        frames = recording.frames(source)
        masks = decoded_output(tmp_path / "out", f"{camera}/caustic_mask")
        assert len(masks) == len(frames)
        for frame, (log_time, mask) in zip(frames, masks):
            stamp = mask.header.stamp.sec * 10**9 + mask.header.stamp.nanosec
            assert (log_time, stamp) == (frame.log_time_ns, frame.stamp_ns)
            assert (mask.height, mask.width, mask.encoding, mask.step) == (48, 64, "mono8", 64)
            assert set(np.unique(mask.data)) <= {0, 255}


def test_masks_are_what_the_live_mask_stage_computes_for_each_decoded_frame(recorded_bag, tmp_path):
    recording = recorded_bag("rosbag2_mcap")
    replay_bag(recording.path, tmp_path / "out", config=THRESHOLD)
    processor = MaskProcessor(MaskConfig(segmenter="threshold"))
    with open_bag(recording.path) as bag:
        for camera, source in SOURCES.items():
            frames = [m for m in bag.messages() if m.connection.topic == source]
            masks = decoded_output(tmp_path / "out", f"{camera}/caustic_mask")
            for frame, (_, mask) in zip(frames, masks, strict=True):
                image = decode_any(bag.deserialize(frame.data, frame.connection.msgtype), frame.connection.msgtype)
                expected = processor.process(image).mask
                assert np.array_equal(np.asarray(mask.data).reshape(48, 64), expected)
                assert 0 < np.count_nonzero(expected) < expected.size  # the bands are found, the seabed is not


def test_recorded_qos_and_message_definitions_are_carried_over(recorded_bag, tmp_path):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    sensor_qos = Qos(QosHistory.KEEP_LAST, 5, QosReliability.BEST_EFFORT, QosDurability.VOLATILE, QosTime(0, 0),
                     QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
    recording = recorded_bag("rosbag2_sqlite3", qos=(sensor_qos,))
    replay_bag(recording.path, tmp_path / "out", config=THRESHOLD)
    with AnyReader([recording.path]) as source, AnyReader([tmp_path / "out"]) as output:
        recorded = {c.topic: (c.msgdef.data, c.digest, c.ext.offered_qos_profiles) for c in source.connections}
        written = {c.topic: (c.msgdef.data, c.digest, c.ext.offered_qos_profiles) for c in output.connections}
    assert {topic: written[topic] for topic in recorded} == recorded
    assert written["/stereo/left/caustic_mask"][2][0].reliability == QosReliability.RELIABLE


def test_the_output_decodes_with_the_mcap_reader_too(recorded_bag, tmp_path):
    recording = recorded_bag("rosbag1")
    replay_bag(recording.path, tmp_path / "out", config=THRESHOLD)
    with (tmp_path / "out" / "out.mcap").open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        topics = [channel.topic for _, channel, _, _ in reader.iter_decoded_messages()]
    assert len(topics) == len(recording.messages) + 3 * 4
    assert topics.count("/stereo/right/caustic_mask") == 4


def test_frames_masked_side_by_side_are_written_as_one_thread_writes_them(recorded_bag, tmp_path):
    recording = recorded_bag("rosbag2_mcap")
    replay_bag(recording.path, tmp_path / "serial", config=ReplayConfig(mask=THRESHOLD.mask, workers=0))
    summary = replay_bag(recording.path, tmp_path / "parallel", config=ReplayConfig(mask=THRESHOLD.mask, workers=3))
    assert summary.workers == 3
    # Same messages at the same log times (ties between an image and its mask may be stored either way).
    assert sorted(read_output(tmp_path / "parallel")) == sorted(read_output(tmp_path / "serial"))


def test_parallel_replay_gives_each_worker_its_share_of_the_cores_unless_threads_are_set():
    cores = len(os.sched_getaffinity(0))
    assert replay_mask_config(ReplayConfig(workers=2)).threads == max(1, cores // 2)
    assert replay_mask_config(ReplayConfig(workers=1)).threads == 0          # onnxruntime's own choice
    assert replay_mask_config(ReplayConfig(mask=MaskConfig(threads=3), workers=2)).threads == 3


def test_the_summary_is_stored_in_the_output_and_counts_everything(recorded_bag, tmp_path):
    recording = recorded_bag("bare_mcap")
    summary = replay_bag(recording.path, tmp_path / "out", config=THRESHOLD)
    stored = json.loads((tmp_path / "out" / "replay_summary.json").read_text())
    assert stored["messages_in"] == len(recording.messages) == summary.messages_in
    assert stored["messages_out"] == len(recording.messages) + 12
    assert {cam: report["frames"] for cam, report in stored["cameras"].items()} == {cam: 4 for cam in SOURCES}
    assert stored["input_damaged"] is False and stored["rejected"] == 0
    assert 0.0 < stored["mask_coverage_mean"] < 1.0
    assert stored["frames_per_second"] > 0 and stored["model_name"] == "threshold"
    assert stored["workers"] == ReplayConfig().workers


def test_bad_images_are_skipped_counted_warned_once_per_topic_and_still_copied(recorded_bag, tmp_path):
    recording = recorded_bag("rosbag2_mcap", bad_frame=True)
    warnings = []

    class Collect:
        def update(self, *args): ...
        def warn(self, text): warnings.append(text)
        def close(self, *, completed): assert completed

    summary = replay_bag(recording.path, tmp_path / "out", config=THRESHOLD, progress=Collect())
    reports = {report.camera: (report.frames, report.rejected) for report in summary.cameras}
    assert reports == {"/stereo/left": (4, 1), "/stereo/right": (4, 0), "/down": (4, 1)}
    assert summary.rejected == 2
    assert len(warnings) == 2 and {"/stereo/left/image_raw", "/down/image_raw/compressed"} == {
        warning.split(" on ")[1].split(":")[0] for warning in warnings}
    copied = [e[0] for e in read_output(tmp_path / "out")]
    assert copied.count("/stereo/left/image_raw") == copied.count("/down/image_raw/compressed") == 5


def test_an_onnx_model_with_probability_output_and_clean_white_polarity(recorded_bag, brightness_model, tmp_path):
    model = brightness_model()
    recording = recorded_bag("rosbag2_sqlite3")
    config = ReplayConfig(mask=MaskConfig(segmenter="onnx", model_path=str(model), publish_probability=True,
                                          invert_mask=True), cameras=("/stereo/left",))
    summary = replay_bag(recording.path, tmp_path / "out", config=config)
    probabilities = decoded_output(tmp_path / "out", "/stereo/left/caustic_probability")
    masks = decoded_output(tmp_path / "out", "/stereo/left/caustic_mask")
    assert len(probabilities) == len(masks) == 4
    assert decoded_output(tmp_path / "out", "/stereo/right/caustic_mask") == []
    # clean_white: 255 = clean, so a confident caustic pixel (probability 255) is 0 in the mask.
    probability = np.asarray(probabilities[0][1].data)
    mask = np.asarray(masks[0][1].data)
    assert np.all(mask[probability > 200] == 0) and np.all(mask[probability < 50] == 255)
    assert summary.model_sha256 == hashlib.sha256(model.read_bytes()).hexdigest()
    assert summary.model_name == "onnx:tiny.onnx"


class FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize("stream_type", [io.StringIO, FakeTerminal])
def test_progress_draws_carriage_return_lines_only_on_a_terminal_and_ends_with_one_line(recorded_bag, tmp_path,
                                                                                          stream_type):
    stream = stream_type()
    progress = TerminalProgress(stream, interval=0.0)
    replay_bag(recorded_bag("bare_mcap").path, tmp_path / "out", config=THRESHOLD, progress=progress)
    text = stream.getvalue()
    final = text.rstrip("\n").split("\r")[-1]
    assert re.search(r"100\.0 % 20/20 msgs, 12 frames, \d+\.\d fps, done in \d:\d\d(\x1b\[K)?$", final), final
    assert text.count("\n") == 1
    assert ("\r" in text) is (stream_type is FakeTerminal)


def test_the_progress_line_extrapolates_the_time_left_from_the_messages_done():
    stream = FakeTerminal()
    progress = TerminalProgress(stream, interval=0.0, width=10)
    progress.update(0, 200, 0, 0.0)
    progress.update(60, 200, 30, 10.0)
    progress.update(190, 200, 114, 38.0)
    lines = [line.removesuffix("\x1b[K") for line in stream.getvalue().split("\r") if line]
    assert lines[0] == "replay [----------]   0.0 % 0/200 msgs, 0 frames, 0.0 fps"  # nothing to extrapolate from
    assert lines[1] == "replay [###-------]  30.0 % 60/200 msgs, 30 frames, 3.0 fps, ETA 0:23"
    assert lines[2].endswith("95.0 % 190/200 msgs, 114 frames, 3.0 fps, ETA 0:02")
    progress.update(200, 200, 120, 3725.0)
    progress.close(completed=True)
    assert stream.getvalue().endswith("200/200 msgs, 120 frames, 0.0 fps, done in 1:02:05\x1b[K\n")


def test_without_a_message_count_the_progress_line_has_no_time_left():
    stream = FakeTerminal()
    TerminalProgress(stream, interval=0.0).update(40, None, 20, 4.0)
    assert stream.getvalue() == "\rreplay 40 msgs, 20 frames, 5.0 fps\x1b[K"


@pytest.mark.parametrize("seconds, text", [(0.2, "0:00"), (42, "0:42"), (61.6, "1:02"), (3600, "1:00:00"),
                                           (-3, "0:00")])
def test_durations_read_as_minutes_and_seconds(seconds, text):
    assert format_duration(seconds) == text


def test_an_explicit_camera_missing_from_the_bag_is_a_config_error(recorded_bag):
    with open_bag(recorded_bag("bare_mcap").path) as bag, pytest.raises(ConfigError, match="/stereo/middle"):
        find_camera_streams(bag.connections, ["/stereo/middle"])


def test_raw_images_are_preferred_over_their_compressed_twin(recorded_bag):
    with open_bag(recorded_bag("bare_mcap").path) as bag:
        streams = find_camera_streams(bag.connections)
    assert {s.camera: s.image_topic for s in streams} == SOURCES


def test_a_compressed_transport_reads_only_compressed_topics(recorded_bag):
    with open_bag(recorded_bag("bare_mcap").path) as bag:
        streams = find_camera_streams(bag.connections, transport="compressed")
        with pytest.raises(ConfigError, match="no /image_raw/compressed topic"):
            find_camera_streams(bag.connections, ["/stereo/left"], transport="compressed")
    assert [(s.camera, s.image_topic) for s in streams] == [("/down", "/down/image_raw/compressed")]


def test_replaying_a_replayed_bag_is_refused_instead_of_mixing_masks(recorded_bag, tmp_path):
    recording = recorded_bag("bare_mcap")
    replay_bag(recording.path, tmp_path / "once", config=THRESHOLD)
    with pytest.raises(BagError, match="already has /down/caustic_mask"):
        replay_bag(tmp_path / "once", tmp_path / "twice", config=THRESHOLD)
    assert not (tmp_path / "twice").exists()


def test_a_truncated_mcap_is_processed_as_far_as_it_goes_and_the_loss_reported(recorded_bag, tmp_path):
    recording = recorded_bag("rosbag2_mcap", path=tmp_path / "long", frames=12, width=320, height=240)
    storage = next(recording.path.glob("*.mcap"))
    storage.write_bytes(storage.read_bytes()[: storage.stat().st_size // 2])
    summary = replay_bag(recording.path, tmp_path / "out", config=THRESHOLD)
    stored = json.loads((tmp_path / "out" / "replay_summary.json").read_text())
    assert stored["input_damaged"] is True and summary.damage is not None
    assert stored["damage"]["lost_messages"] == len(recording.messages) - summary.messages_in > 0
    assert 0 < summary.frames < 36
    assert any("input is damaged" in warning for warning in summary.warnings)


def test_cli_replays_with_a_params_file_and_prints_one_summary_line(recorded_bag, cli, tmp_path):
    recording = recorded_bag("rosbag1")
    params = tmp_path / "mask.yaml"
    params.write_text("/**:\n  ros__parameters:\n    segmenter: threshold\n"
                      "caustic_mask_node:\n  ros__parameters:\n    margin_px: 1\n    cameras: [/down]\n")
    result = cli("replay", str(recording.path), "--output", str(tmp_path / "out"), "--params", str(params))
    assert result.returncode == 0, result.stderr
    assert "4 masks (/down 4)" in result.stdout
    stored = json.loads((tmp_path / "out" / "replay_summary.json").read_text())
    assert stored["mask_config"]["margin_px"] == 1 and list(stored["cameras"]) == ["/down"]


def _damage(tmp_path: Path, recorded_bag, case: str) -> Path:
    if case == "empty directory":
        (tmp_path / "empty").mkdir()
        return tmp_path / "empty"
    if case == "garbage file":
        (tmp_path / "garbage.mcap").write_bytes(os.urandom(3000))
        return tmp_path / "garbage.mcap"
    if case == "missing path":
        return tmp_path / "nowhere"
    if case == "db3 missing tables":
        import sqlite3

        path = recorded_bag("bare_db3").path
        with sqlite3.connect(path) as connection:
            connection.execute("DROP TABLE topics")
        return path
    path = recorded_bag("bare_mcap").path
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # "mcap cut in half": the small bag's only chunk is gone
    return path


@pytest.mark.parametrize("case", ["mcap cut in half", "db3 missing tables", "garbage file", "empty directory",
                                  "missing path"])
def test_cli_reports_unreadable_inputs_in_one_line_and_writes_nothing(recorded_bag, cli, tmp_path, case):
    path = _damage(tmp_path, recorded_bag, case)
    result = cli("replay", str(path), "--output", str(tmp_path / "out"), "--segmenter", "threshold")
    assert result.returncode != 0
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert result.stderr.startswith("caustic-ros replay: error:") and "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists()


def test_cli_processes_an_mcap_without_footer_and_says_it_is_damaged(recorded_bag, cli, tmp_path):
    path = recorded_bag("bare_mcap").path
    path.write_bytes(path.read_bytes()[:-37])
    result = cli("replay", str(path), "--output", str(tmp_path / "out"), "--segmenter", "threshold")
    assert result.returncode == 0, result.stderr
    assert "warning: input is damaged" in result.stderr and "INPUT DAMAGED" in result.stdout
    assert json.loads((tmp_path / "out" / "replay_summary.json").read_text())["input_damaged"] is True


@pytest.mark.parametrize("problem, text", [("exists", "exists already"), ("params", "threshold must be a number")])
def test_cli_refuses_an_existing_output_and_a_bad_params_file(recorded_bag, cli, tmp_path, problem, text, digest_of):
    recording = recorded_bag("bare_mcap")
    (tmp_path / "out").mkdir()
    params = tmp_path / "bad.yaml"
    params.write_text("caustic_mask_node:\n  ros__parameters:\n    threshold: high\n")
    args = ["--params", str(params)] if problem == "params" else ["--segmenter", "threshold"]
    output = tmp_path / "out" if problem == "exists" else tmp_path / "fresh"
    result = cli("replay", str(recording.path), "--output", str(output), *args)
    assert result.returncode != 0 and text in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
    assert list((tmp_path / "out").iterdir()) == [] and not (tmp_path / "fresh").exists()


@pytest.fixture(scope="module")
def small_dive(tmp_path_factory):
    """A short stereo dive of the synthetic world, 10 Hz, as the demo bag but small."""
    from caustic_ros.synth.dive_bag import write_dive_bag

    path = tmp_path_factory.mktemp("dive") / "dive"
    write_dive_bag(path, seed=3, frames=12, size=(320, 240), compressed=True, family="pebbles")
    return path


def test_a_video_model_sees_each_camera_in_order_with_its_own_history(small_dive, video_model, tmp_path):
    mask = MaskConfig(model_path=str(video_model))
    serial = replay_bag(small_dive, tmp_path / "serial", config=ReplayConfig(mask=mask, workers=0))
    parallel = replay_bag(small_dive, tmp_path / "parallel", config=ReplayConfig(mask=mask, workers=2))
    assert serial.model_name == "onnx:excess_light.onnx"
    # Each camera's frames go through its history one after the other, whatever the workers.
    assert sorted(read_output(tmp_path / "parallel")) == sorted(read_output(tmp_path / "serial"))
    for report in parallel.cameras:
        assert report.frames == 12
        assert report.reference_frames_mean is not None and report.reference_frames_mean > 1.0
        assert report.temporal_restarts == 0
    record = json.loads(parallel.summary_path.read_text())
    assert record["mask_config"]["temporal_frames"] == 4
    # The same masks as the mask stage computes frame by frame with the header stamps.
    processor = MaskProcessor(mask)
    with open_bag(small_dive) as bag:
        frames = [m for m in bag.messages() if m.connection.topic == "/stereo/left/image_raw/compressed"]
        masks = decoded_output(tmp_path / "serial", "/stereo/left/caustic_mask")
        for frame, (_, mask) in zip(frames, masks, strict=True):
            message = bag.deserialize(frame.data, frame.connection.msgtype)
            stamp = message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec
            expected = processor.process(decode_any(message, frame.connection.msgtype), stream="/stereo/left",
                                         stamp_s=stamp)
            assert np.array_equal(np.asarray(mask.data).reshape(240, 320), expected.mask)
    assert processor.history("/stereo/left").depth == 4


def test_a_single_image_model_reports_no_temporal_reference(small_dive, tmp_path):
    summary = replay_bag(small_dive, tmp_path / "out", config=ReplayConfig())
    assert summary.model_name == "onnx:caustic_seg.onnx"
    assert all(report.reference_frames_mean is None for report in summary.cameras)


def test_the_correct_stage_writes_corrected_keyframes_with_their_source_stamps(small_dive, tmp_path):
    from caustic_ros.pipeline.stage_registry import parse_stages, stereo_stage_factory

    stages = parse_stages("masks,features,odometry,correct")
    summary = replay_bag(small_dive, tmp_path / "out",
                         config=ReplayConfig(stereo_stages=stereo_stage_factory(stages)))
    images = dict(decoded_output(tmp_path / "out", "/stereo/left/image_raw/compressed"))
    corrected = decoded_output(tmp_path / "out", "/stereo/left/image_corrected")
    replaced = dict(decoded_output(tmp_path / "out", "/stereo/left/correction_mask"))
    # 12 frames at 10 Hz: keyframes at 0, 0.5 and 1.0 s; the first has nothing earlier to fill from.
    assert len(corrected) == 2 and set(replaced) == {log_time for log_time, _ in corrected}
    for log_time, message in corrected:
        assert message.header.stamp == images[log_time].header.stamp
        image = decode_any(message, "sensor_msgs/msg/Image")
        source = decode_any(images[log_time], "sensor_msgs/msg/CompressedImage")
        kept = decode_any(replaced[log_time], "sensor_msgs/msg/Image") == 0
        assert np.array_equal(image[kept], source[kept]) and not kept.all()
    record = json.loads(summary.summary_path.read_text())
    stereo = next(iter(record["stereo"].values()))
    assert stereo["correct"]["corrected"] == 2 and stereo["correct"]["keyframes"] == 3


def test_cli_replay_writes_the_gain_and_flattened_frames_of_a_light_field_model(recorded_bag, cli, brightness_model,
                                                                               tmp_path):
    recording = recorded_bag("rosbag2_mcap")
    model = brightness_model("gain.onnx", output="log_gain", gain=2.0)
    result = cli("replay", str(recording.path), "--output", str(tmp_path / "out"), "--model", str(model),
                 "--gain", "--flatten", "--stages", "masks", "--long-side", "0")
    assert result.returncode == 0, result.stderr
    for camera, source in SOURCES.items():
        frames = recording.frames(source)
        gains = decoded_output(tmp_path / "out", f"{camera}/caustic_gain")
        flats = decoded_output(tmp_path / "out", f"{camera}/image_flattened")
        assert len(gains) == len(flats) == len(frames)
        for frame, (log_time, gain), (_, flat) in zip(frames, gains, flats):
            assert log_time == frame.log_time_ns
            assert gain.encoding == "32FC1" and (gain.height, gain.width) == (48, 64)
            values = decode_any(gain, "sensor_msgs/msg/Image")
            assert values.dtype == np.float32 and 0.3 < values.min() <= values.max() < 3.0
            assert (flat.height, flat.width) == (48, 64)
    refused = cli("replay", str(recording.path), "--output", str(tmp_path / "no"), "--segmenter", "threshold",
                  "--gain")
    assert refused.returncode != 0 and "light-field model" in refused.stderr and "Traceback" not in refused.stderr
    assert not (tmp_path / "no").exists()
