"""Writing rosbag2 MCAP bags that rosbags and the mcap reader both read, without ever
touching the input or leaving a half-written bag behind."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.typesys import Stores, get_typestore

from caustic_ros.errors import BagError
from caustic_ros.io.bag_writer import BagWriter

JAZZY = get_typestore(Stores.ROS2_JAZZY)
LATCHED = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, QosTime(0, 0),
              QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)


def string_message(text: str) -> object:
    return JAZZY.types["std_msgs/msg/String"](data=text)


def write_two_topics(path, **options):
    with BagWriter(path, **options) as writer:
        notes = writer.add_connection("/notes", "std_msgs/msg/String", offered_qos=(LATCHED,))
        raw = writer.add_connection("/raw", "std_msgs/msg/String")
        writer.write_message(notes, 10, string_message("first"))
        writer.write_raw(raw, 20, bytes(JAZZY.serialize_cdr(string_message("second"), "std_msgs/msg/String")))
    return path


def test_written_bag_reads_back_with_rosbags_including_qos(tmp_path):
    path = write_two_topics(tmp_path / "out")
    with AnyReader([path]) as reader:
        read = [(c.topic, t, reader.deserialize(d, c.msgtype).data) for c, t, d in reader.messages()]
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert read == [("/notes", 10, "first"), ("/raw", 20, "second")]
    assert qos["/notes"] == [LATCHED]


def test_written_bag_decodes_with_the_mcap_reader_and_uses_zstd_chunks(tmp_path):
    path = write_two_topics(tmp_path / "out")
    with (path / "out.mcap").open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        chunk_compressions = {chunk.compression for chunk in reader.get_summary().chunk_indexes}
        decoded = [(channel.topic, message.log_time, ros.data)
                   for _, channel, message, ros in reader.iter_decoded_messages()]
    assert chunk_compressions == {"zstd"}
    assert decoded == [("/notes", 10, "first"), ("/raw", 20, "second")]


def test_a_carried_message_definition_is_stored_verbatim(tmp_path):
    msgdef, _ = JAZZY.generate_msgdef("std_msgs/msg/String", ros_version=2)
    custom = msgdef + "\n# recorded on the dive rig\n"
    with BagWriter(tmp_path / "out") as writer:
        conn = writer.add_connection("/notes", "std_msgs/msg/String", msgdef=custom,
                                     rihs01=JAZZY.hash_rihs01("std_msgs/msg/String"))
        writer.write_message(conn, 1, string_message("x"))
    with (tmp_path / "out" / "out.mcap").open("rb") as stream:
        schemas = make_reader(stream).get_summary().schemas
    assert [schema.data.decode() for schema in schemas.values()] == [custom]


def test_an_existing_output_is_refused_without_overwrite(tmp_path):
    path = write_two_topics(tmp_path / "out")
    before = (path / "metadata.yaml").read_bytes()
    with pytest.raises(BagError, match="exists already"):
        BagWriter(path)
    assert (path / "metadata.yaml").read_bytes() == before


def test_overwrite_replaces_a_previous_bag_only_once_the_new_one_is_complete(tmp_path):
    path = write_two_topics(tmp_path / "out")
    with pytest.raises(RuntimeError), BagWriter(path, overwrite=True) as writer:
        conn = writer.add_connection("/other", "std_msgs/msg/String")
        writer.write_message(conn, 5, string_message("interrupted"))
        raise RuntimeError("interrupted")
    with AnyReader([path]) as reader:  # the old bag survived the failed run
        assert {c.topic for c in reader.connections} == {"/notes", "/raw"}
    with BagWriter(path, overwrite=True) as writer:
        conn = writer.add_connection("/other", "std_msgs/msg/String")
        writer.write_message(conn, 5, string_message("replacement"))
    with AnyReader([path]) as reader:
        assert {c.topic for c in reader.connections} == {"/other"}


def test_overwrite_never_replaces_a_directory_that_is_no_bag(tmp_path):
    keep = tmp_path / "photos"
    keep.mkdir()
    (keep / "dive.jpg").write_bytes(b"\xff\xd8")
    with pytest.raises(BagError, match="no rosbag2 bag"):
        BagWriter(keep, overwrite=True)
    assert (keep / "dive.jpg").exists()


def test_an_interrupted_write_leaves_nothing_that_looks_like_a_bag(tmp_path):
    path = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt), BagWriter(path) as writer:
        conn = writer.add_connection("/notes", "std_msgs/msg/String")
        writer.write_message(conn, 1, string_message("x"))
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_while_writing_the_output_path_does_not_exist_yet(tmp_path):
    path = tmp_path / "out"
    with BagWriter(path) as writer:
        conn = writer.add_connection("/notes", "std_msgs/msg/String")
        writer.write_message(conn, 1, string_message("x"))
        assert not path.exists()
    assert (path / "metadata.yaml").is_file()


@pytest.mark.parametrize("relation", ["same", "inside", "contains"])
def test_the_output_may_not_be_inside_equal_to_or_around_the_input(tmp_path, relation, recorded_bag):
    recording = recorded_bag("rosbag2_mcap")
    output = {"same": recording.path, "inside": recording.path / "masks",
              "contains": recording.path.parent}[relation]
    with pytest.raises(BagError, match="refusing to write the output .* the input"):
        BagWriter(output, source=recording.path, overwrite=True)


def test_extra_files_land_in_the_finished_bag_directory(tmp_path):
    path = tmp_path / "out"
    with BagWriter(path) as writer:
        writer.add_file("replay_summary.json", b"{}")
        with pytest.raises(BagError):
            writer.add_file("metadata.yaml", b"")
    assert (path / "replay_summary.json").read_bytes() == b"{}"


def test_an_image_written_as_a_message_keeps_its_pixels(tmp_path):
    pixels = np.arange(12, dtype=np.uint8)
    image_type, header_type, time_type = (JAZZY.types[name] for name in (
        "sensor_msgs/msg/Image", "std_msgs/msg/Header", "builtin_interfaces/msg/Time"))
    image = image_type(header=header_type(stamp=time_type(sec=3, nanosec=4), frame_id="cam"), height=3, width=4,
                       encoding="mono8", is_bigendian=0, step=4, data=pixels)
    with BagWriter(tmp_path / "out") as writer:
        writer.write_message(writer.add_connection("/cam/caustic_mask", "sensor_msgs/msg/Image"), 99, image)
    with AnyReader([tmp_path / "out"]) as reader:
        (conn, log_time, data), = reader.messages()
        back = reader.deserialize(data, conn.msgtype)
    assert log_time == 99 and back.header.stamp.sec == 3 and np.array_equal(back.data, pixels)
