"""Reading every supported bag layout, and failing or recovering cleanly on damaged ones."""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import pytest
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from caustic_ros.errors import BagError
from caustic_ros.io.bag_reader import BagFormat, open_bag

BAG_KINDS = ("rosbag2_mcap", "rosbag2_sqlite3", "bare_mcap", "bare_db3", "rosbag1")

SENSOR_QOS = Qos(QosHistory.KEEP_LAST, 5, QosReliability.BEST_EFFORT, QosDurability.VOLATILE, QosTime(0, 0),
                 QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)


@pytest.mark.parametrize("kind", BAG_KINDS)
def test_every_layout_yields_each_recorded_message_with_its_cdr_bytes_and_log_time(recorded_bag, kind):
    recording = recorded_bag(kind)
    with open_bag(recording.path) as bag:
        read = [(m.connection.topic, m.connection.msgtype, m.log_time_ns, bytes(m.data)) for m in bag.messages()]
        assert bag.damage is None
        assert bag.message_count == len(recording.messages)
        assert bag.byte_identical is (kind != "rosbag1")
    assert read == [(m.topic, m.msgtype, m.log_time_ns, m.data) for m in recording.messages]


@pytest.mark.parametrize("kind", BAG_KINDS)
def test_connections_carry_ros2_definitions_and_hashes(recorded_bag, kind):
    with open_bag(recorded_bag(kind).path) as bag:
        image = next(c for c in bag.connections if c.topic == "/stereo/left/image_raw")
    assert image.msgtype == "sensor_msgs/msg/Image"
    assert image.rihs01.startswith("RIHS01_")
    assert "uint32 height" in image.msgdef
    # A ROS 2 definition: the ROS 1 header's seq must not leak into the converted type.
    assert "uint32 seq" not in image.msgdef


def test_offered_qos_of_the_recording_is_reported(recorded_bag):
    recording = recorded_bag("rosbag2_mcap", qos=(SENSOR_QOS,))
    with open_bag(recording.path) as bag:
        assert all(conn.offered_qos == (SENSOR_QOS,) for conn in bag.connections)


def test_deserialize_decodes_a_converted_ros1_image(recorded_bag):
    with open_bag(recorded_bag("rosbag1").path) as bag:
        message = next(m for m in bag.messages() if m.connection.topic == "/stereo/right/image_raw")
        image = bag.deserialize(message.data, message.connection.msgtype)
    assert (image.height, image.width, image.step, image.encoding) == (48, 64, 68, "mono8")
    assert image.header.frame_id == "right"


def test_deserialize_raises_bag_error_on_bytes_that_are_no_such_message(recorded_bag):
    with open_bag(recorded_bag("bare_mcap").path) as bag, pytest.raises(BagError, match="cannot deserialize"):
        bag.deserialize(b"\x00\x01\x00\x00\x05", "sensor_msgs/msg/Image")


def _one_line_error(path: Path) -> str:
    with pytest.raises(BagError) as caught:
        with open_bag(path) as bag:
            list(bag.messages())
    text = str(caught.value)
    assert "\n" not in text
    return text


def test_a_missing_path_is_reported(tmp_path):
    assert "bag not found" in _one_line_error(tmp_path / "nothing.mcap")


def test_an_empty_directory_is_no_rosbag2_bag(tmp_path):
    (tmp_path / "empty").mkdir()
    assert "no metadata.yaml" in _one_line_error(tmp_path / "empty")


@pytest.mark.parametrize("name", ["garbage.mcap", "garbage.bag", "garbage.db3"])
def test_garbage_files_are_rejected_by_their_magic_bytes(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(os.urandom(4096))
    assert "bad magic" in _one_line_error(path)


def test_an_unknown_suffix_is_an_unsupported_format(tmp_path):
    path = tmp_path / "dive.txt"
    path.write_text("not a bag")
    assert "unsupported bag" in _one_line_error(path)


def test_a_database_without_its_tables_is_rejected(recorded_bag):
    recording = recorded_bag("bare_db3")
    with sqlite3.connect(recording.path) as connection:
        connection.execute("DROP TABLE messages")
    assert "missing tables" in _one_line_error(recording.path)


def test_a_sqlite_file_that_is_not_a_database_is_rejected(tmp_path):
    path = tmp_path / "broken.db3"
    path.write_bytes(b"SQLite format 3\x00" + os.urandom(4096))
    assert "not a database" in _one_line_error(path)


def test_an_mcap_cut_before_its_first_chunk_ends_has_nothing_to_recover(recorded_bag):
    recording = recorded_bag("bare_mcap")
    data = recording.path.read_bytes()
    recording.path.write_bytes(data[: len(data) // 2])  # the whole small bag is one chunk
    assert "without one complete chunk" in _one_line_error(recording.path)


def test_an_mcap_without_footer_is_read_completely_and_marked_damaged(recorded_bag):
    recording = recorded_bag("bare_mcap")
    data = recording.path.read_bytes()
    recording.path.write_bytes(data[:-37])  # footer record (29 bytes) + closing magic (8)
    with open_bag(recording.path) as bag:
        read = [bytes(m.data) for m in bag.messages()]
        damage = bag.damage
    assert read == [m.data for m in recording.messages]
    assert damage is not None and "no footer" in damage.reason
    assert damage.lost_messages == 0


@pytest.mark.parametrize("kind", ["bare_mcap", "rosbag2_mcap"])
def test_an_mcap_cut_in_half_yields_its_complete_chunks_and_counts_the_loss(recorded_bag, tmp_path, kind):
    # 320x240 frames make rosbags close a 1 MiB chunk every few frame sets.
    path = tmp_path / ("long.mcap" if kind == "bare_mcap" else "long")
    recording = recorded_bag(kind, path=path, frames=12, width=320, height=240)
    storage = path if kind == "bare_mcap" else next(path.glob("*.mcap"))
    data = storage.read_bytes()
    storage.write_bytes(data[: len(data) // 2])
    with open_bag(path) as bag:
        read = [(m.connection.topic, m.log_time_ns, bytes(m.data)) for m in bag.messages()]
        damage = bag.damage
    expected = [(m.topic, m.log_time_ns, m.data) for m in recording.messages]
    assert 0 < len(read) < len(expected)
    assert read == expected[: len(read)]  # a prefix, every recovered message intact
    assert damage is not None and "truncated" in damage.reason
    assert 0 < damage.unreadable_bytes < len(data) // 2
    if kind == "rosbag2_mcap":  # metadata.yaml still says how many there were
        assert damage.lost_messages == len(expected) - len(read)


def test_the_format_is_told_from_the_path(recorded_bag):
    formats = {}
    for kind in BAG_KINDS:
        with open_bag(recorded_bag(kind).path) as bag:
            formats[kind] = bag.format
    assert formats == {"rosbag2_mcap": BagFormat.ROSBAG2, "rosbag2_sqlite3": BagFormat.ROSBAG2,
                       "bare_mcap": BagFormat.MCAP, "bare_db3": BagFormat.SQLITE3, "rosbag1": BagFormat.ROSBAG1}
