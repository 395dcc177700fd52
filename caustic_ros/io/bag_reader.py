"""Read recorded bags as raw CDR messages: rosbag2 directories, bare ``.mcap`` and
``.db3`` files, and ROS 1 ``.bag`` files.

Messages come out exactly as stored for rosbag2 inputs (byte-identical CDR). ROS 1
messages are converted to CDR with rosbags' byte-level ``ros1_to_cdr`` (or migrated
where a type's ROS 2 wire format differs, as ``rosbags-convert`` does), so for ROS 1
the guarantee is CDR-equivalence, not byte identity.

An MCAP file that rosbags cannot open (no footer, cut in the middle) is read a second
time with the ``mcap`` package's sequential stream reader: every complete record
before the damage is recovered, and the loss is reported in :attr:`Bag.damage`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

from caustic_ros.errors import BagError

#: First bytes of each storage format, to tell a garbage file from a damaged bag.
MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"


class BagFormat(enum.Enum):
    """How the bag is stored on disk."""

    ROSBAG2 = "rosbag2"  # a directory with metadata.yaml
    MCAP = "mcap"  # a bare .mcap file
    SQLITE3 = "sqlite3"  # a bare .db3 file
    ROSBAG1 = "rosbag1"  # a ROS 1 .bag file


@dataclasses.dataclass(frozen=True)
class BagConnection:
    """One recorded topic/type pair, with what a writer needs to re-create it.

    Attributes:
        id: connection id, unique within the bag.
        topic: topic name.
        msgtype: ROS 2 type name, e.g. ``sensor_msgs/msg/Image``.
        msgdef: ROS 2 message definition text (``ros2msg`` or ``ros2idl``), or ``""``
            when the bag has none and the type is unknown.
        rihs01: ROS 2 type hash (``RIHS01_...``) or ``""``.
        serialization_format: ``cdr`` for every message this reader yields.
        offered_qos: the recording's offered QoS profiles (rosbags ``Qos``), may be empty.
        message_count: messages on this connection according to the bag's index
            (0 where the index is lost).
    """

    id: int
    topic: str
    msgtype: str
    msgdef: str
    rihs01: str
    serialization_format: str
    offered_qos: tuple[Any, ...]
    message_count: int


@dataclasses.dataclass(frozen=True)
class BagMessage:
    """One message: its connection, log (receive) time in ns and CDR bytes."""

    connection: BagConnection
    log_time_ns: int
    data: bytes | memoryview


@dataclasses.dataclass(frozen=True)
class BagDamage:
    """What could not be read from a damaged bag.

    Attributes:
        reason: one line, e.g. ``MCAP file ends inside a chunk record``.
        unreadable_bytes: bytes of the file(s) after the last complete record.
        lost_messages: messages the bag's metadata announces but that were not
            recovered, or ``None`` where nothing says how many there were.
    """

    reason: str
    unreadable_bytes: int
    lost_messages: int | None


class _Source(Protocol):
    connections: tuple[BagConnection, ...]
    message_count: int | None

    def messages(self) -> Iterator[BagMessage]: ...

    def deserialize(self, data: bytes | memoryview, msgtype: str) -> object: ...

    def damage(self) -> BagDamage | None: ...


class Bag:
    """An open bag; what :func:`open_bag` yields.

    Attributes:
        path: the path that was opened.
        format: how it is stored.
        connections: every connection, in bag order.
        message_count: total messages according to the index, ``None`` if unknown.
        byte_identical: ``True`` when :meth:`messages` yields the stored bytes
            unchanged (rosbag2 inputs); ``False`` for converted ROS 1 messages.
    """

    def __init__(self, path: Path, bag_format: BagFormat, source: _Source) -> None:
        self.path = path
        self.format = bag_format
        self._source = source
        self.connections = source.connections
        self.message_count = source.message_count
        self.byte_identical = bag_format is not BagFormat.ROSBAG1

    def messages(self) -> Iterator[BagMessage]:
        """Yield every readable message in storage order.

        Raises:
            BagError: the bag breaks in a way that cannot be recovered from.
        """
        try:
            yield from self._source.messages()
        except BagError:
            raise
        except Exception as exc:  # rosbags, sqlite and struct raise their own errors
            msg = f"cannot read bag {self.path}: {_one_line(exc)}"
            raise BagError(msg) from None

    def deserialize(self, data: bytes | memoryview, msgtype: str) -> object:
        """Deserialize CDR ``data`` of ``msgtype`` into a rosbags message object.

        Raises:
            BagError: the bytes do not decode as ``msgtype``.
        """
        try:
            return self._source.deserialize(data, msgtype)
        except Exception as exc:  # rosbags SerdeError, struct.error, IndexError on short data
            msg = f"cannot deserialize a {msgtype} message: {_one_line(exc)}"
            raise BagError(msg) from None

    @property
    def damage(self) -> BagDamage | None:
        """What was lost; final once :meth:`messages` is exhausted, ``None`` if intact."""
        return self._source.damage()


@contextlib.contextmanager
def open_bag(path: str | Path) -> Iterator[Bag]:
    """Open a bag for reading.

    Args:
        path: a rosbag2 directory, a bare ``.mcap`` or ``.db3`` file, or a ROS 1 ``.bag``.

    Yields:
        The open :class:`Bag`.

    Raises:
        BagError: with one line, for a missing path, an unsupported or garbage file,
            a database without its tables, or an MCAP file with nothing recoverable.
    """
    path = Path(path)
    bag_format = detect_format(path)
    stack = contextlib.ExitStack()
    with stack:
        source = _open_source(path, bag_format, stack)
        yield Bag(path, bag_format, source)


def detect_format(path: Path) -> BagFormat:
    """Tell the storage format from the path and the file's first bytes.

    Raises:
        BagError: the path is missing, or is no bag of a supported format.
    """
    if not path.exists():
        msg = f"bag not found: {path}"
        raise BagError(msg)
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            msg = f"{path} is not a rosbag2 directory (no metadata.yaml)"
            raise BagError(msg)
        return BagFormat.ROSBAG2
    expected = {".mcap": (BagFormat.MCAP, MCAP_MAGIC), ".db3": (BagFormat.SQLITE3, SQLITE_MAGIC),
                ".bag": (BagFormat.ROSBAG1, ROSBAG1_MAGIC)}
    if path.suffix not in expected:
        msg = f"unsupported bag {path}: expected a rosbag2 directory, .mcap, .db3 or ROS 1 .bag"
        raise BagError(msg)
    bag_format, magic = expected[path.suffix]
    with path.open("rb") as stream:
        head = stream.read(len(magic))
    if head != magic:
        what = "empty" if not head else f"not a {bag_format.value} file (bad magic bytes)"
        msg = f"cannot read bag {path}: {what}"
        raise BagError(msg)
    return bag_format


def _open_source(path: Path, bag_format: BagFormat, stack: contextlib.ExitStack) -> _Source:
    try:
        return stack.enter_context(_RosbagsSource.opened(path, bag_format))
    except BagError as exc:
        mcap_files = _mcap_files(path, bag_format)
        if not mcap_files:
            raise
        reason = str(exc).removeprefix(f"cannot read bag {path}: ")
        return _McapStreamSource(path, mcap_files, reason, _announced_count(path, bag_format))


def _mcap_files(path: Path, bag_format: BagFormat) -> list[Path]:
    """The MCAP storage files of a bag, for the recovery reader."""
    if bag_format is BagFormat.MCAP:
        return [path]
    if bag_format is BagFormat.ROSBAG2:
        info = _rosbag2_info(path)
        if info.get("storage_identifier") == "mcap" and not info.get("compression_mode"):
            return [path / name for name in info.get("relative_file_paths", []) if (path / name).is_file()]
    return []


def _rosbag2_info(path: Path) -> dict[str, Any]:
    import yaml

    try:
        loaded = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))
        info = loaded["rosbag2_bagfile_information"]
    except Exception:  # an unreadable metadata file just means no recovery hints
        return {}
    return info if isinstance(info, dict) else {}


def _announced_count(path: Path, bag_format: BagFormat) -> int | None:
    if bag_format is not BagFormat.ROSBAG2:
        return None
    count = _rosbag2_info(path).get("message_count")
    return count if isinstance(count, int) else None


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text.rstrip(".")


def _jazzy_typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class _RosbagsSource:
    """Every intact bag, through ``rosbags.highlevel.AnyReader``."""

    def __init__(self, path: Path, bag_format: BagFormat, reader: Any) -> None:
        self._reader = reader
        self._converters: dict[int, Callable[[bytes | memoryview], bytes | memoryview]] = {}
        if bag_format is BagFormat.ROSBAG1:
            self._typestore = self._ros2_typestore_for_ros1(reader)
        else:
            self._typestore = reader.typestore
        self._raw_connections = list(reader.connections)
        self.connections = tuple(self._describe(conn, bag_format) for conn in self._raw_connections)
        self._by_raw = {(conn.id, id(conn.owner)): out for conn, out in zip(self._raw_connections, self.connections)}
        total = sum(conn.msgcount for conn in self._raw_connections)
        self.message_count = total if total or not self._raw_connections else None

    @classmethod
    @contextlib.contextmanager
    def opened(cls, path: Path, bag_format: BagFormat) -> Iterator[_RosbagsSource]:
        from rosbags.highlevel import AnyReader

        try:
            reader = AnyReader([path], default_typestore=_jazzy_typestore())
            reader.open()
        except Exception as exc:  # AnyReaderError, ReaderError, apsw/sqlite errors, struct.error
            msg = f"cannot read bag {path}: {_one_line(exc)}"
            raise BagError(msg) from None
        try:
            yield cls(path, bag_format, reader)
        finally:
            with contextlib.suppress(Exception):
                reader.close()

    @staticmethod
    def _ros2_typestore_for_ros1(reader: Any) -> Any:
        """Jazzy types plus the bag's own types that Jazzy lacks, ROS 2 header."""
        from rosbags.convert.converter import STATIC_MSGTYPE_RENAMES
        from rosbags.typesys import get_types_from_msg

        typestore = _jazzy_typestore()
        missing: dict[str, Any] = {}
        for conn in reader.connections:
            msgtype = STATIC_MSGTYPE_RENAMES.get(conn.msgtype, conn.msgtype)
            if msgtype not in typestore.fielddefs:
                msgdef, _ = reader.typestore.generate_msgdef(conn.msgtype, ros_version=2)
                types = get_types_from_msg(msgdef, msgtype)
                missing.update({name: fields for name, fields in types.items()
                                if name not in typestore.fielddefs})
        if missing:
            typestore.register(missing)
        return typestore

    def _describe(self, conn: Any, bag_format: BagFormat) -> BagConnection:
        from rosbags.interfaces import ConnectionExtRosbag2, MessageDefinitionFormat

        if bag_format is BagFormat.ROSBAG1:
            return self._describe_ros1(conn)
        msgdef = conn.msgdef.data if conn.msgdef.format is not MessageDefinitionFormat.NONE else ""
        rihs01 = conn.digest if conn.digest.startswith("RIHS01_") else ""
        if (not msgdef or not rihs01) and conn.msgtype in self._typestore.fielddefs:
            msgdef = msgdef or self._typestore.generate_msgdef(conn.msgtype, ros_version=2)[0]
            rihs01 = rihs01 or self._typestore.hash_rihs01(conn.msgtype)
        ext = conn.ext
        qos = tuple(ext.offered_qos_profiles) if isinstance(ext, ConnectionExtRosbag2) else ()
        fmt = ext.serialization_format if isinstance(ext, ConnectionExtRosbag2) else "cdr"
        return BagConnection(id=conn.id, topic=conn.topic, msgtype=conn.msgtype, msgdef=msgdef, rihs01=rihs01,
                             serialization_format=fmt, offered_qos=qos, message_count=conn.msgcount)

    def _describe_ros1(self, conn: Any) -> BagConnection:
        from rosbags.convert.converter import LATCH, STATIC_MSGTYPE_RENAMES, generate_message_converter

        msgtype = STATIC_MSGTYPE_RENAMES.get(conn.msgtype, conn.msgtype)
        convert = generate_message_converter(self._reader.typestore, self._typestore, conn.msgtype, msgtype, {},
                                             src_is2=False, dst_is2=True)
        self._converters[conn.id] = convert
        msgdef, _ = self._typestore.generate_msgdef(msgtype, ros_version=2)
        qos = tuple(LATCH) if getattr(conn.ext, "latching", 0) else ()
        return BagConnection(id=conn.id, topic=conn.topic, msgtype=msgtype, msgdef=msgdef,
                             rihs01=self._typestore.hash_rihs01(msgtype), serialization_format="cdr",
                             offered_qos=qos, message_count=conn.msgcount)

    def messages(self) -> Iterator[BagMessage]:
        by_raw = self._by_raw
        converters = self._converters
        for conn, log_time_ns, data in self._reader.messages():
            out = by_raw[(conn.id, id(conn.owner))]
            convert = converters.get(conn.id)
            yield BagMessage(out, log_time_ns, convert(data) if convert else data)

    def deserialize(self, data: bytes | memoryview, msgtype: str) -> object:
        return self._typestore.deserialize_cdr(data, msgtype)

    def damage(self) -> BagDamage | None:
        return None


class _McapStreamSource:
    """Recovery reader: every complete record of MCAP files rosbags cannot open.

    Reads sequentially with ``mcap.stream_reader.StreamReader`` and stops at the
    first record that is cut off; a chunk that is complete but fails to decompress
    is skipped and counted.
    """

    def __init__(self, path: Path, files: list[Path], open_error: str, announced: int | None) -> None:
        self._path = path
        self._files = files
        self._open_error = open_error
        self._announced = announced
        self._damage_reason = ""
        self._unreadable_bytes = 0
        self._recovered = 0
        self._finished = False
        schemas: dict[int, Any] = {}
        channels: dict[int, Any] = {}
        for file in files:
            self._scan_definitions(file, schemas, channels)
        if not channels:
            msg = f"cannot read bag {path}: truncated or corrupt MCAP without one complete chunk ({open_error})"
            raise BagError(msg)
        self._typestore = self._typestore_from_schemas(schemas.values())
        self._by_channel = {cid: self._describe(channel, schemas.get(channel.schema_id))
                            for cid, channel in sorted(channels.items())}
        self.connections = tuple(self._by_channel.values())
        self.message_count = announced

    @staticmethod
    def _scan_definitions(file: Path, schemas: dict[int, Any], channels: dict[int, Any]) -> None:
        from mcap.records import Channel, Schema
        from mcap.stream_reader import StreamReader

        with file.open("rb") as stream:
            try:
                for record in StreamReader(stream, record_size_limit=1 << 32).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
            except Exception:  # the damage itself is measured while reading messages
                return

    def _typestore_from_schemas(self, schemas: Any) -> Any:
        from rosbags.typesys import get_types_from_idl, get_types_from_msg

        typestore = _jazzy_typestore()
        for schema in schemas:
            text = schema.data.decode("utf-8", "replace")
            try:
                types = (get_types_from_msg(text, schema.name) if schema.encoding == "ros2msg"
                         else get_types_from_idl(text))
            except Exception:  # an unparsable schema leaves the Jazzy definition in place
                continue
            new = {name: fields for name, fields in types.items() if name not in typestore.fielddefs}
            if new:
                typestore.register(new)
        return typestore

    def _describe(self, channel: Any, schema: Any) -> BagConnection:
        from rosbags.rosbag2.metadata import parse_qos

        msgtype = schema.name if schema is not None else ""
        msgdef = schema.data.decode("utf-8", "replace") if schema is not None else ""
        if schema is not None and schema.encoding == "ros2idl" and not msgdef.startswith("=" * 80):
            msgdef = f"{'=' * 80}\nIDL: {msgtype}\n{msgdef}"
        rihs01 = ""
        if msgtype in self._typestore.fielddefs:
            rihs01 = self._typestore.hash_rihs01(msgtype)
            msgdef = msgdef or self._typestore.generate_msgdef(msgtype, ros_version=2)[0]
        try:
            qos = tuple(parse_qos(channel.metadata.get("offered_qos_profiles", "")) or ())
        except Exception:  # QoS metadata is advisory; a broken entry is dropped
            qos = ()
        return BagConnection(id=channel.id, topic=channel.topic, msgtype=msgtype, msgdef=msgdef, rihs01=rihs01,
                             serialization_format=channel.message_encoding, offered_qos=qos, message_count=0)

    def messages(self) -> Iterator[BagMessage]:
        for file in self._files:
            yield from self._file_messages(file)
        self._finished = True

    def _file_messages(self, file: Path) -> Iterator[BagMessage]:
        from mcap.records import Chunk, DataEnd, Footer, Message, Statistics
        from mcap.stream_reader import StreamReader, breakup_chunk

        size = file.stat().st_size
        with file.open("rb") as stream:
            reader = StreamReader(stream, emit_chunks=True, record_size_limit=1 << 32)
            good_end = 0
            in_summary = False
            try:
                for record in reader.records:
                    if isinstance(record, Chunk):
                        try:
                            inner = breakup_chunk(record)
                        except Exception as exc:  # corrupt compressed data inside a complete record
                            self._note(f"{file.name}: skipped an undecodable chunk ({_one_line(exc)})",
                                       len(record.data))
                            inner = []
                        for item in inner:
                            if isinstance(item, Message):
                                yield from self._emit(item)
                    elif isinstance(record, Message):
                        yield from self._emit(record)
                    elif isinstance(record, DataEnd):
                        in_summary = True
                    elif isinstance(record, Statistics) and len(self._files) == 1 and self._announced is None:
                        # The file's own count survives when only its tail is cut off.
                        self._announced = record.message_count
                    good_end = stream.tell()
                    if isinstance(record, Footer):
                        return
            except Exception as exc:  # mcap's EndOfFile, InvalidMagic, struct.error at the cut
                detail = _one_line(exc)
                if in_summary:
                    reason = f"{file.name} is cut inside its summary section (no footer); its data section is complete"
                else:
                    reason = f"{file.name} is truncated or corrupt inside its data section ({detail})"
                self._note(reason, size - good_end)
                return
            self._note(f"{file.name} has no footer", size - good_end)

    def _emit(self, message: Any) -> Iterator[BagMessage]:
        connection = self._by_channel.get(message.channel_id)
        if connection is None:
            self._note("messages on a channel whose definition is lost were dropped", 0)
            return
        self._recovered += 1
        yield BagMessage(connection, message.log_time, message.data)

    def _note(self, reason: str, unreadable_bytes: int) -> None:
        if not self._damage_reason:
            self._damage_reason = reason
        self._unreadable_bytes += unreadable_bytes

    def deserialize(self, data: bytes | memoryview, msgtype: str) -> object:
        return self._typestore.deserialize_cdr(data, msgtype)

    def damage(self) -> BagDamage:
        lost = None
        if self._announced is not None and self._finished:
            lost = max(0, self._announced - self._recovered)
        reason = self._damage_reason or f"rosbags could not open it ({self._open_error})"
        return BagDamage(reason=reason, unreadable_bytes=self._unreadable_bytes, lost_messages=lost)
