"""Write a new rosbag2 directory with MCAP storage, atomically.

Storage: rosbags' MCAP writer with ``CompressionMode.STORAGE`` (zstd-compressed MCAP
chunks). That is the one compression both rosbags and the ``mcap`` reader (and
``ros2 bag``) read transparently: ``MESSAGE`` mode would zstd each payload so that an
MCAP reader sees compressed bytes instead of CDR, and ``FILE`` mode turns the storage
into ``.mcap.zstd``, which MCAP tools cannot open.

Atomicity: the bag is built in a hidden staging directory next to the output
(``.<name>.<random>.partial``) and renamed into place only after its metadata and
extra files are complete, so an interrupted write never leaves a directory at the
output path that looks like a finished bag.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from caustic_ros.errors import BagError

#: Reliable, volatile, keep-last-10: how the package's nodes publish their outputs.
OUTPUT_QOS_DEPTH = 10


def reliable_output_qos() -> tuple[Any, ...]:
    """The offered QoS recorded for the outputs this package adds to a bag."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    return (Qos(history=QosHistory.KEEP_LAST, depth=OUTPUT_QOS_DEPTH, reliability=QosReliability.RELIABLE,
                durability=QosDurability.VOLATILE, deadline=QosTime(0, 0), lifespan=QosTime(0, 0),
                liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=QosTime(0, 0),
                avoid_ros_namespace_conventions=False),)


def check_output_path(output: Path, *, source: Path | None = None, overwrite: bool = False) -> None:
    """Refuse outputs that would touch the input or clobber something unexpectedly.

    Raises:
        BagError: the output is the input, lies inside it, contains it (with
            ``overwrite``), exists without ``overwrite``, or exists as something that
            is not a rosbag2 directory.
    """
    resolved = output.resolve()
    if source is not None:
        src = source.resolve()
        if resolved == src or src in resolved.parents:
            msg = f"refusing to write the output {output} into the input {source}"
            raise BagError(msg)
        if resolved in src.parents:
            msg = f"refusing to write the output {output}: it contains the input {source}"
            raise BagError(msg)
    if output.exists() or output.is_symlink():
        if not overwrite:
            msg = f"output {output} exists already (pass --overwrite to replace it)"
            raise BagError(msg)
        if not output.is_dir() or output.is_symlink():
            msg = f"refusing to replace {output}: it is not a directory"
            raise BagError(msg)
        if any(output.iterdir()) and not (output / "metadata.yaml").is_file():
            msg = f"refusing to replace {output}: it is a non-empty directory but no rosbag2 bag"
            raise BagError(msg)


class BagWriter:
    """Context manager that writes a new rosbag2 MCAP bag at ``path``.

    Example::

        with BagWriter(out, source=inp) as writer:
            conn = writer.add_connection("/cam/caustic_mask", "sensor_msgs/msg/Image")
            writer.write_message(conn, stamp_ns, image_msg)

    Leaving the ``with`` block normally finalises the bag and moves it to ``path``;
    leaving it with an exception deletes the staging directory and leaves ``path``
    (and any bag that was there) untouched.
    """

    def __init__(self, path: str | os.PathLike[str], *, overwrite: bool = False,
                 source: str | os.PathLike[str] | None = None, compress: bool = True) -> None:
        """Check the paths; nothing is created before ``__enter__``.

        Args:
            path: the output bag directory.
            overwrite: replace an existing rosbag2 directory at ``path`` (only once the
                new bag is complete).
            source: the input bag, which the output may not be, lie in or contain.
            compress: zstd-compress the MCAP chunks.

        Raises:
            BagError: see :func:`check_output_path`.
        """
        self.path = Path(path)
        self.overwrite = overwrite
        self.source = Path(source) if source is not None else None
        self.compress = compress
        check_output_path(self.path, source=self.source, overwrite=overwrite)
        from rosbags.typesys import Stores, get_typestore

        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer: Any = None
        self._staging: Path | None = None
        self._extra_files: dict[str, bytes] = {}
        self._connections: dict[tuple[str, str, str, tuple[Any, ...]], Any] = {}
        self.message_count = 0

    def __enter__(self) -> BagWriter:
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        parent = self.path.absolute().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self._staging = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".partial", dir=parent))
        except OSError as exc:
            msg = f"cannot create the output {self.path}: {exc.strerror}"
            raise BagError(msg) from None
        try:
            writer = Writer(self._staging / self.path.name, version=9, storage_plugin=StoragePlugin.MCAP)
            if self.compress:
                writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            writer.open()
        except Exception as exc:  # rosbags WriterError or OSError
            self._discard()
            msg = f"cannot create the output {self.path}: {exc}"
            raise BagError(msg) from None
        self._writer = writer
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        writer, self._writer = self._writer, None
        if exc_type is not None:
            with contextlib.suppress(Exception):
                writer.abort()
            self._discard()
            return
        try:
            writer.close()
            bag_dir = self._staging_bag()
            for name, data in self._extra_files.items():
                (bag_dir / name).write_bytes(data)
            self._move_into_place(bag_dir)
        except BaseException as error:
            self._discard()
            if isinstance(error, BagError):
                raise
            if isinstance(error, Exception):
                msg = f"cannot finish the output {self.path}: {error}"
                raise BagError(msg) from None
            raise
        self._discard()

    def add_connection(self, topic: str, msgtype: str, *, msgdef: str | None = None, rihs01: str | None = None,
                       serialization_format: str = "cdr", offered_qos: Sequence[Any] = ()) -> Any:
        """Register a topic; the same ``(topic, msgtype, format, qos)`` returns the same connection.

        Args:
            topic: topic name.
            msgtype: ROS 2 type, e.g. ``sensor_msgs/msg/Image``.
            msgdef: message definition to store (the input's own for copied topics);
                ``None`` or empty takes it from the Jazzy type store.
            rihs01: type hash to store; ``None`` or empty takes it from the type store.
            serialization_format: ``cdr``.
            offered_qos: rosbags ``Qos`` profiles to record.

        Returns:
            The rosbags connection to pass to :meth:`write_raw` / :meth:`write_message`.

        Raises:
            BagError: the type has no definition anywhere.
        """
        writer = self._open_writer()
        key = (topic, msgtype, serialization_format, tuple(offered_qos))
        if key in self._connections:
            return self._connections[key]
        if not msgdef or not rihs01:
            if msgtype not in self.typestore.fielddefs:
                if not msgdef:
                    msg = f"no message definition for {msgtype} on {topic}"
                    raise BagError(msg)
                # A definition without a hash: rosbag2 only needs the hash as metadata.
                rihs01 = rihs01 or "RIHS01_" + "0" * 64
            else:
                msgdef = msgdef or self.typestore.generate_msgdef(msgtype, ros_version=2)[0]
                rihs01 = rihs01 or self.typestore.hash_rihs01(msgtype)
        try:
            conn = writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=rihs01,
                                         serialization_format=serialization_format,
                                         offered_qos_profiles=list(offered_qos))
        except Exception as exc:  # rosbags WriterError
            msg = f"cannot add {topic} ({msgtype}) to {self.path}: {exc}"
            raise BagError(msg) from None
        self._connections[key] = conn
        return conn

    def write_raw(self, connection: Any, log_time_ns: int, data: bytes | memoryview) -> None:
        """Store serialised bytes unchanged at ``log_time_ns``."""
        self._open_writer().write(connection, log_time_ns, data)
        self.message_count += 1

    def write_message(self, connection: Any, log_time_ns: int, message: object) -> None:
        """Serialise a rosbags message object (Jazzy types) to CDR and store it."""
        data = self.typestore.serialize_cdr(message, connection.msgtype)
        self.write_raw(connection, log_time_ns, data)

    def add_file(self, name: str, data: bytes) -> None:
        """Put an extra file into the bag directory when it is finalised (e.g. a summary)."""
        if "/" in name or name in ("", ".", "..", "metadata.yaml") or name.endswith(".mcap"):
            msg = f"invalid extra file name {name!r}"
            raise BagError(msg)
        self._extra_files[name] = data

    def _open_writer(self) -> Any:
        if self._writer is None:
            msg = f"bag writer for {self.path} is not open"
            raise BagError(msg)
        return self._writer

    def _staging_bag(self) -> Path:
        assert self._staging is not None
        return self._staging / self.path.name

    def _move_into_place(self, bag_dir: Path) -> None:
        # Re-check: something may have appeared at the output while we were writing.
        check_output_path(self.path, source=self.source, overwrite=self.overwrite)
        if not self.path.exists():
            os.rename(bag_dir, self.path)
            return
        assert self._staging is not None
        old = self._staging / f"{self.path.name}.replaced"
        os.rename(self.path, old)
        try:
            os.rename(bag_dir, self.path)
        except OSError:
            os.rename(old, self.path)
            raise

    def _discard(self) -> None:
        staging, self._staging = self._staging, None
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
