"""Offline replay: run the mask stage over a recorded bag and write a new bag.

Every input message is copied unchanged (topic, type, log time, CDR bytes; see
:mod:`caustic_ros.io.bag_reader` for ROS 1 inputs), and for every camera frame the
same :class:`MaskProcessor` the live ``caustic_mask_node`` uses (paper Sec. 3.1)
adds ``<cam>/caustic_mask`` (and optionally ``<cam>/caustic_probability``) with the
source image's header and log time.

The run's summary is stored inside the output bag directory as
``replay_summary.json`` (rosbag2 readers ignore extra files there); it is written
before the bag is moved into place, so a bag with a summary is a complete bag.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, Protocol, TextIO

import numpy as np

from caustic_ros.errors import BagError, ConfigError, GeometryError, ImageEncodingError
from caustic_ros.io.bag_reader import Bag, BagConnection, BagDamage, open_bag
from caustic_ros.io.bag_writer import BagWriter, reliable_output_qos
from caustic_ros.io.camera_model import camera_model_from_camera_info
from caustic_ros.io.image_codec import decode_any
from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor, MaskResult
from caustic_ros.pipeline.output_messages import MESSAGE_TYPE_NAMES, MessageTypes, output_message
from caustic_ros.pipeline.params import normalize_camera
from caustic_ros.pipeline.stage import Frame, MaskStage, StageResult
from caustic_ros.pipeline.stage_registry import STEREO_ONLY
from caustic_ros.pipeline.stereo_runner import CameraPair, StereoRunner, StereoStage, camera_rigs

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
RAW_SUFFIX = "/image_raw"
COMPRESSED_SUFFIX = "/image_raw/compressed"
#: image_transport publishes a CompressedImage on ``<image topic>/compressed``.
COMPRESSED_TRANSPORT_SUFFIX = "/compressed"
MASK_SUFFIX = "/caustic_mask"
PROBABILITY_SUFFIX = "/caustic_probability"
SUMMARY_FILE_NAME = "replay_summary.json"


@dataclasses.dataclass(frozen=True)
class ReplayConfig:
    """What a replay does.

    Attributes:
        mask: the mask stage's parameters (the live node's).
        cameras: camera namespaces to process; empty finds them from the bag's
            ``<cam>/image_raw`` and ``<cam>/image_raw/compressed`` topics.
        require_cameras: every camera of ``cameras`` must be in the bag. ``False`` suits
            cameras read from a params file, which may describe a bigger rig than the
            one recorded: the ones there are masked, a warning names the others, and
            only none at all is an error.
        images: image topics of any name (sensor_msgs/Image or CompressedImage) to mask
            instead of the cameras; each topic's outputs go to its namespace
            (``/front/image_rect`` -> ``/front/caustic_mask``).
        input_transport: ``auto`` reads ``<cam>/image_raw`` where recorded and the
            compressed topic otherwise; ``raw`` or ``compressed`` insists on one (the
            live node's ``input_transport`` parameter).
        require_transport: ``raw`` or ``compressed`` must be recorded for every camera.
            ``False`` suits a params file's transport, which says how the camera arrives
            live: a camera recorded only the other way is read that way, with a warning.
        overwrite: replace an existing output bag (only once the new one is complete).
        compress: zstd-compress the output's MCAP chunks.
        stereo_stages: ``stereo_stages(pair)`` -> the stereo stages (features, odometry) a
            stereo pair of cameras (``<rig>/left``, ``<rig>/right``) goes through after its
            masks, in order; ``None``: masks only.
        stereo_queue_size, stereo_slop_s: how left and right frames are paired by stamp
            (message_filters' queue size and slop).
        workers: background threads that decode and segment frames while the main
            thread copies and writes; 0 does everything in the calling thread. With
            several workers and ``mask.threads`` 0 each frame's inference gets
            ``usable_cores() // workers`` onnxruntime threads (see :func:`replay_mask_config`).
    """

    mask: MaskConfig = dataclasses.field(default_factory=MaskConfig)
    cameras: tuple[str, ...] = ()
    require_cameras: bool = True
    require_transport: bool = True
    images: tuple[str, ...] = ()
    input_transport: str = "auto"
    overwrite: bool = False
    compress: bool = True
    workers: int = 2
    stereo_stages: Callable[[CameraPair], Sequence[StereoStage]] | None = None
    stereo_queue_size: int = 10
    stereo_slop_s: float = 0.01


@dataclasses.dataclass(frozen=True)
class CameraStream:
    """One camera's image source in the bag and the topics the replay adds for it."""

    camera: str
    image_topic: str
    image_msgtype: str
    mask_topic: str
    probability_topic: str


@dataclasses.dataclass(frozen=True)
class CameraReport:
    """Per-camera counts: frames masked, frames rejected, mean caustic fraction (0..1), and
    with a video model the mean number of earlier frames in the temporal reference and how
    often its history restarted (gaps, failed registration).

    ``camera`` is the namespace the outputs went to, ``/`` for top-level topics
    (``/image`` -> ``/caustic_mask``); ``image_topic`` is the topic that was masked.
    """

    camera: str
    image_topic: str
    frames: int
    rejected: int
    mask_coverage_mean: float | None
    reference_frames_mean: float | None = None
    temporal_restarts: int | None = None


@dataclasses.dataclass(frozen=True)
class ReplaySummary:
    """The outcome of :func:`replay_bag`; also stored as ``replay_summary.json``."""

    input: str
    output: str
    input_format: str
    byte_identical_passthrough: bool
    messages_in: int
    messages_out: int
    cameras: tuple[CameraReport, ...]
    frames: int
    rejected: int
    input_damaged: bool
    damage: BagDamage | None
    wall_seconds: float
    frames_per_second: float
    mask_seconds_mean: float | None
    mask_coverage_mean: float | None
    model_name: str
    model_sha256: str | None
    mask_config: MaskConfig
    workers: int
    warnings: tuple[str, ...]
    #: Per stereo rig namespace: pairs processed, frames without partner, pairs a stage
    #: refused, and each stereo stage's own summary.
    stereo: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)

    @property
    def summary_path(self) -> Path:
        return Path(self.output) / SUMMARY_FILE_NAME

    def to_json(self) -> str:
        """The summary as indented JSON."""
        record = dataclasses.asdict(self)
        record["cameras"] = {report.camera: {k: v for k, v in dataclasses.asdict(report).items() if k != "camera"}
                             for report in self.cameras}
        return json.dumps(record, indent=2, sort_keys=False) + "\n"

    def one_line(self) -> str:
        """A one-line human summary for the end of a run."""
        per_camera = ", ".join(f"{report.camera or '/'} {report.frames}" for report in self.cameras)
        coverage = "n/a" if self.mask_coverage_mean is None else f"{100.0 * self.mask_coverage_mean:.1f} %"
        line = (f"{self.input} -> {self.output}: {self.messages_in} messages copied, {self.frames} masks "
                f"({per_camera}), {self.rejected} rejected, {self.frames_per_second:.1f} frames/s, "
                f"caustic coverage {coverage}")
        if self.damage is not None:
            lost = "unknown" if self.damage.lost_messages is None else str(self.damage.lost_messages)
            line += f"; INPUT DAMAGED: {self.damage.unreadable_bytes} bytes unreadable, {lost} messages lost"
        return line


class ReplayProgress(Protocol):
    """Receives progress while :func:`replay_bag` runs."""

    def update(self, messages_done: int, messages_total: int | None, frames: int, elapsed: float) -> None: ...

    def warn(self, text: str) -> None: ...

    def close(self, *, completed: bool) -> None: ...


class TerminalProgress:
    """A one-line ``\\r`` progress bar with frames per second and the time left on a terminal stream.

    The time left is extrapolated from the share of messages done so far; the final
    line says how long the whole replay took instead. On a stream that is not a TTY it
    draws nothing while running and prints the final state once when the replay
    completes; ``quiet`` suppresses the bar entirely. Warnings are always printed,
    each on its own line.
    """

    def __init__(self, stream: TextIO | None = None, *, quiet: bool = False, interval: float = 0.25,
                 width: int = 28) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.is_tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.quiet = quiet
        self.interval = interval
        self.width = width
        self._last_draw = -1.0
        self._state: tuple[int, int | None, int, float] | None = None
        self._drawn = False

    def update(self, messages_done: int, messages_total: int | None, frames: int, elapsed: float) -> None:
        self._state = (messages_done, messages_total, frames, elapsed)
        if self.is_tty and not self.quiet and elapsed - self._last_draw >= self.interval:
            self._last_draw = elapsed
            self.stream.write("\r" + self._format(*self._state) + "\x1b[K")
            self.stream.flush()
            self._drawn = True

    def warn(self, text: str) -> None:
        if self._drawn:
            self.stream.write("\r\x1b[K")
        self.stream.write(f"warning: {text}\n")
        self._drawn = False
        self._last_draw = -1.0
        self.stream.flush()

    def close(self, *, completed: bool = True) -> None:
        if completed and self._state is not None and not self.quiet:
            prefix, suffix = ("\r", "\x1b[K") if self._drawn else ("", "")
            self.stream.write(prefix + self._format(*self._state, final=True) + suffix + "\n")
        elif self._drawn:
            self.stream.write("\n")  # keep the error that follows on a line of its own
        self.stream.flush()
        self._drawn = False

    def _format(self, done: int, total: int | None, frames: int, elapsed: float, *, final: bool = False) -> str:
        fps = frames / elapsed if elapsed > 0 else 0.0
        if final:
            timing = f", done in {format_duration(elapsed)}"
        elif total and done > 0 and elapsed > 0:
            timing = f", ETA {format_duration(elapsed * max(0, total - done) / done)}"
        else:
            timing = ""  # nothing done yet to extrapolate from, or no message count in the bag's index
        if total:
            fraction = min(1.0, done / total)
            filled = int(round(fraction * self.width))
            bar = "#" * filled + "-" * (self.width - filled)
            return (f"replay [{bar}] {100.0 * fraction:5.1f} % {done}/{total} msgs, {frames} frames, "
                    f"{fps:.1f} fps{timing}")
        return f"replay {done} msgs, {frames} frames, {fps:.1f} fps{timing}"


def format_duration(seconds: float) -> str:
    """``42`` -> ``0:42``, ``3725`` -> ``1:02:05``: minutes and seconds, hours only when there are any."""
    whole = max(0, int(round(seconds)))
    hours, rest = divmod(whole, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def image_namespace(topic: str, msgtype: str) -> str:
    """The namespace an image topic's outputs go to (``""`` for the top level).

    ``/front/image_rect`` -> ``/front``; a CompressedImage on ``/front/image_rect/compressed``
    (image_transport's name for it) -> ``/front``; ``/image`` -> ``""``, so its mask is
    ``/caustic_mask``.
    """
    base = topic.rstrip("/")
    if msgtype == COMPRESSED_TYPE:
        base = base.removesuffix(COMPRESSED_TRANSPORT_SUFFIX)
    return base.rpartition("/")[0]


def find_camera_streams(connections: Iterable[BagConnection], cameras: Sequence[str] = (),
                        transport: str = "auto", *, images: Sequence[str] = (),
                        require_cameras: bool = True, require_transport: bool = True) -> tuple[CameraStream, ...]:
    """Pick each camera's image topic: ``<cam>/image_raw`` if recorded, else the compressed one.

    Args:
        connections: the bag's connections.
        cameras: explicit camera namespaces; empty finds every camera in the bag.
        transport: ``auto``, or ``raw`` / ``compressed`` to use only that kind of topic.
        images: image topics of any name (sensor_msgs/Image or CompressedImage) to
            mask instead of ``<cam>/image_raw`` discovery; outputs go to each topic's
            namespace (:func:`image_namespace`).
        require_transport: with ``False`` ``transport`` is a preference: a camera recorded
            only the other way is read that way.
        require_cameras: with ``False`` a camera of ``cameras`` that is not in the bag
            is left out (see :func:`missing_cameras`); only none at all is an error.

    Raises:
        ConfigError: an explicit camera has no image topic in the bag; an image topic
            that is not in the bag, not an image, or sharing its output namespace with
            another; ``images`` together with ``cameras``.
        BagError: no camera was given and the bag has no ``<cam>/image_raw[/compressed]`` topic.
    """
    connections = list(connections)
    if images:
        if cameras:
            msg = "give either image topics or camera namespaces, not both"
            raise ConfigError(msg)
        return _named_image_streams(connections, images)
    return _discovered_streams(connections, cameras, transport, require_cameras, require_transport)


def missing_cameras(cameras: Sequence[str], streams: Sequence[CameraStream]) -> tuple[str, ...]:
    """The camera namespaces of ``cameras`` that ``streams`` has no image topic for."""
    found = {stream.camera or "/" for stream in streams}
    return tuple(cam for cam in map(normalize_camera, cameras) if cam not in found)


def _stream(camera: str, topic: str, msgtype: str) -> CameraStream:
    return CameraStream(camera=camera, image_topic=topic, image_msgtype=msgtype, mask_topic=camera + MASK_SUFFIX,
                        probability_topic=camera + PROBABILITY_SUFFIX)


def _image_topics(connections: Sequence[BagConnection]) -> dict[str, str]:
    """Topic -> image message type, for every Image and CompressedImage topic of the bag."""
    topics: dict[str, str] = {}
    for conn in connections:
        if conn.msgtype in (IMAGE_TYPE, COMPRESSED_TYPE):
            topics.setdefault(conn.topic, conn.msgtype)
    return dict(sorted(topics.items()))


def _describe_image_topics(topics: dict[str, str]) -> str:
    if not topics:
        return "none"
    return ", ".join(f"{topic} ({msgtype.rpartition('/')[2]})" for topic, msgtype in topics.items())


def _named_image_streams(connections: Sequence[BagConnection], images: Sequence[str]) -> tuple[CameraStream, ...]:
    image_topics = _image_topics(connections)
    types = {conn.topic: conn.msgtype for conn in connections}
    streams: list[CameraStream] = []
    by_namespace: dict[str, str] = {}
    for name in dict.fromkeys("/" + topic.strip().strip("/") for topic in images):  # in order, once each
        msgtype = image_topics.get(name)
        if msgtype is None:
            what = f"is {types[name]}, not an image" if name in types else "is not in the bag"
            msg = f"image topic {name} {what}; image topics there: {_describe_image_topics(image_topics)}"
            raise ConfigError(msg)
        camera = image_namespace(name, msgtype)
        if camera in by_namespace:
            msg = (f"image topics {by_namespace[camera]} and {name} would both write {camera}{MASK_SUFFIX}; "
                   f"name one image topic per namespace")
            raise ConfigError(msg)
        by_namespace[camera] = name
        streams.append(_stream(camera, name, msgtype))
    if not streams:
        msg = "no image topics named"
        raise ConfigError(msg)
    return tuple(streams)


def _discovered_streams(connections: Sequence[BagConnection], cameras: Sequence[str], transport: str,
                        require_cameras: bool, require_transport: bool = True) -> tuple[CameraStream, ...]:
    if transport not in ("auto", "raw", "compressed"):
        msg = f"input transport must be auto, raw or compressed, got {transport!r}"
        raise ConfigError(msg)
    recorded: dict[str, dict[str, str]] = {}  # camera -> {"raw" | "compressed": topic}, whatever the transport
    for conn in connections:
        if conn.msgtype == IMAGE_TYPE and conn.topic.endswith(RAW_SUFFIX):
            recorded.setdefault(conn.topic.removesuffix(RAW_SUFFIX), {})["raw"] = conn.topic
        elif conn.msgtype == COMPRESSED_TYPE and conn.topic.endswith(COMPRESSED_SUFFIX):
            recorded.setdefault(conn.topic.removesuffix(COMPRESSED_SUFFIX), {})["compressed"] = conn.topic
    # Without require_transport the transport is a preference: a camera recorded only the
    # other way is read that way (a live params file says how the camera arrives live, and
    # recorders often keep image_raw/compressed).
    sources = {cam: {kind: topic for kind, topic in found.items() if transport in ("auto", kind)}
               or ({} if require_transport else dict(found)) for cam, found in recorded.items()}
    sources = {cam: found for cam, found in sources.items() if found}
    image_topics = _image_topics(connections)
    wanted_topics = {"auto": f"{RAW_SUFFIX} or {COMPRESSED_SUFFIX}", "raw": RAW_SUFFIX,
                     "compressed": COMPRESSED_SUFFIX}[transport]
    if not cameras and not sources:
        kinds = " or ".join(f"<cam>{suffix}" for suffix in wanted_topics.split(" or "))
        msg = f"no camera image topics ({kinds}) in the bag; its image topics: {_describe_image_topics(image_topics)}"
        if recorded:
            msg += f"; the input transport is {transport}: --input-transport auto reads the others"
        elif image_topics:
            msg += "; name the ones to mask with --images TOPIC[,TOPIC...]"
        raise BagError(msg)
    wanted = [normalize_camera(cam) for cam in cameras] if cameras else sorted(sources)
    streams = []
    missing = []
    for cam in wanted:
        cam = cam if cam != "/" else ""
        found = sources.get(cam, {})
        if not found:
            missing.append(cam)
            continue
        msgtype = IMAGE_TYPE if "raw" in found else COMPRESSED_TYPE
        streams.append(_stream(cam, found.get("raw") or found["compressed"], msgtype))
    if missing and (require_cameras or not streams):
        msg = _missing_cameras_message(missing, bool(streams), wanted_topics, transport, recorded, image_topics)
        raise ConfigError(msg)
    return tuple(streams)


def _missing_cameras_message(missing: Sequence[str], some_found: bool, wanted_topics: str, transport: str,
                             recorded: dict[str, dict[str, str]], image_topics: dict[str, str]) -> str:
    """Why cameras were not found, with what the bag does hold and how to read it."""
    names = ", ".join(cam or "/" for cam in missing)
    if len(missing) == 1:
        line = f"camera {names} has no {wanted_topics} topic in the bag"
    elif some_found:
        line = f"cameras {names} have no {wanted_topics} topic in the bag"
    else:
        line = f"none of the cameras {names} has a {wanted_topics} topic in the bag"
    there = ", ".join(f"{cam or '/'} ({' and '.join(sorted(found))})" for cam, found in sorted(recorded.items()))
    line += f" (cameras there: {there or 'none'})"
    if any(cam in recorded for cam in missing):
        line += f"; the input transport is {transport}: --input-transport auto reads either"
    covered = {topic for found in recorded.values() for topic in found.values()}
    others = [topic for topic in image_topics if topic not in covered]
    if others:
        line += f"; other image topics: {', '.join(others)} (name them with --images)"
    return line


def replay_mask_config(config: ReplayConfig) -> MaskConfig:
    """The mask parameters a replay runs with: ``config.mask``, with its automatic thread count resolved.

    Offline there is a queue of frames, so frames run side by side, one onnxruntime
    thread each on a 2-core machine, sharing one session: small convolutions split over
    threads wait on each other, whole frames do not (measured here: 26 stereo frames/s
    with two workers of one thread against 21 with one worker of two).
    """
    if config.workers <= 1 or config.mask.threads != 0:
        return config.mask
    return dataclasses.replace(config.mask, threads=max(1, usable_cores() // config.workers))


def usable_cores() -> int:
    """Cores this process may run on (a container's CPU set, not the host's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # platforms without affinity masks
        return os.cpu_count() or 1


def replay_bag(input_path: str | Path, output_path: str | Path, *, config: ReplayConfig,
               progress: ReplayProgress | None = None, processor: MaskProcessor | None = None) -> ReplaySummary:
    """Copy a bag and add a caustic mask for every camera frame.

    Args:
        input_path: rosbag2 directory, ``.mcap``, ``.db3`` or ROS 1 ``.bag``; never written.
        output_path: the new rosbag2 (MCAP) directory.
        config: what to do.
        progress: receives progress and warnings (e.g. :class:`TerminalProgress`).
        processor: an already built mask stage to reuse; by default one is built
            from ``config.mask``.

    Returns:
        The summary, also stored as ``OUTPUT/replay_summary.json``.

    Raises:
        BagError: the input cannot be read at all, has no camera image topics, or the
            output cannot be written.
        ConfigError: a camera that is not in the bag (with ``require_cameras``, else
            only when none is), an image topic that is not an image in the bag, or
            invalid mask parameters.
        ModelError: the segmentation model cannot be loaded or run.
    """
    # Absolute and resolved, so that the summary names both the same way whatever the caller passed.
    input_path, output_path = Path(input_path).resolve(), Path(output_path).resolve()
    start = time.perf_counter()
    warnings: list[str] = []

    def warn(text: str) -> None:
        warnings.append(text)
        if progress is not None:
            progress.warn(text)

    try:
        with open_bag(input_path) as bag:
            streams = find_camera_streams(bag.connections, config.cameras, config.input_transport,
                                          images=config.images, require_cameras=config.require_cameras,
                                          require_transport=config.require_transport)
            preferred = {"raw": IMAGE_TYPE, "compressed": COMPRESSED_TYPE}.get(config.input_transport)
            other_way = [stream.image_topic for stream in streams
                         if preferred is not None and stream.image_msgtype != preferred and not config.images]
            if other_way:
                warn(f"input_transport is {config.input_transport}, but the bag holds only "
                     f"{', '.join(other_way)} for {'that camera' if len(other_way) == 1 else 'those cameras'}: "
                     f"reading {'it' if len(other_way) == 1 else 'them'}")
            absent = missing_cameras(config.cameras, streams) if not config.images else ()
            if absent:
                transport = {"raw": RAW_SUFFIX, "compressed": COMPRESSED_SUFFIX}.get(
                    config.input_transport, f"{RAW_SUFFIX} or {COMPRESSED_SUFFIX}")
                warn(f"cameras not in the bag, skipped: {', '.join(absent)} (no {transport} topic); masking "
                     f"{', '.join(stream.camera or '/' for stream in streams)}")
            processor = processor or MaskProcessor(replay_mask_config(config))
            _refuse_output_topics_in_input(bag.connections, streams, MaskStage(processor).outputs())
            with BagWriter(output_path, overwrite=config.overwrite, source=input_path,
                           compress=config.compress) as writer:
                stereo = _stereo_runner(config, streams, bag.connections, warn)
                stage = _MaskStage(streams, bag.connections, MaskStage(processor), writer, warn, config.workers,
                                   stereo)
                messages_in = _copy_and_mask(bag, writer, stage, progress, start)
                damage = bag.damage
                if damage is not None:
                    lost = "an unknown number of" if damage.lost_messages is None else str(damage.lost_messages)
                    warn(f"input is damaged: {damage.reason}; {damage.unreadable_bytes} bytes unreadable, "
                         f"{lost} messages lost; the readable part was processed")
                if stereo is not None:
                    _warn_of_refused_pairs(stereo, warn)
                summary = _summarise(input_path, output_path, bag.format.value, bag.byte_identical, messages_in,
                                     writer.message_count, stage, damage, time.perf_counter() - start, processor,
                                     config.workers, warnings)
                if stereo is not None:
                    summary = dataclasses.replace(summary, stereo=_stereo_summary(stereo))
                writer.add_file(SUMMARY_FILE_NAME, summary.to_json().encode("utf-8"))
    except BaseException:
        if progress is not None:
            progress.close(completed=False)
        raise
    if progress is not None:
        progress.close(completed=True)
    return summary


def _copy_and_mask(bag: Bag, writer: BagWriter, stage: _MaskStage, progress: ReplayProgress | None,
                   start: float) -> int:
    """Copy every message unchanged and hand camera frames to the mask stage; returns the count."""
    copied = {id(conn): writer.add_connection(conn.topic, conn.msgtype, msgdef=conn.msgdef, rihs01=conn.rihs01,
                                              serialization_format=conn.serialization_format,
                                              offered_qos=conn.offered_qos)
              for conn in bag.connections}
    messages_in = 0
    total = bag.message_count
    try:
        for message in bag.messages():
            writer.write_raw(copied[id(message.connection)], message.log_time_ns, message.data)
            messages_in += 1
            stage.handle(message.connection, message.log_time_ns, message.data, bag.deserialize)
            if progress is not None:
                progress.update(messages_in, total, stage.frames_total, time.perf_counter() - start)
        stage.flush()
    finally:
        stage.close()
    if progress is not None:
        progress.update(messages_in, total, stage.frames_total, time.perf_counter() - start)
    return messages_in


def _stereo_runner(config: ReplayConfig, streams: Sequence[CameraStream], connections: Sequence[BagConnection],
                   warn: Callable[[str], None]) -> StereoRunner | None:
    """The stereo stages over every ``<rig>/left`` + ``<rig>/right`` pair of the masked cameras,
    and the features of every other camera on its own."""
    if config.stereo_stages is None:
        return None
    pairs = camera_rigs([stream.camera for stream in streams])
    runner = StereoRunner(pairs, config.stereo_stages, queue_size=config.stereo_queue_size,
                          slop_s=config.stereo_slop_s)
    mono = [rig.left or "/" for rig in pairs if rig.is_mono]
    if mono:
        # What a rig would have run that a single camera cannot: named, so nothing is left out in silence.
        rig_stages = [stage.name for stage in config.stereo_stages(CameraPair.of("/left", "/right"))]
        skipped = [name for name in rig_stages if name in STEREO_ONLY]
        if skipped:
            warn(f"{', '.join(mono)}: no stereo partner (<rig>/left and <rig>/right), so features only "
                 f"({' and '.join(skipped)} {'needs' if len(skipped) == 1 else 'need'} a stereo rig)")
    existing = {conn.topic for conn in connections}
    clashes = sorted(f"{pair.namespace}/{name}" for pair, name in runner.outputs()
                     if f"{pair.namespace}/{name}" in existing)
    if clashes:
        msg = (f"the input already has {clashes[0]}; replaying a replayed bag would mix two streams on one "
               f"topic (replay the original recording)")
        raise BagError(msg)
    return runner


def _warn_of_refused_pairs(runner: StereoRunner, warn: Callable[[str], None]) -> None:
    """One line per rig whose stages refused frames, with the last reason: none is lost in silence."""
    for rig in runner.rigs:
        failed = runner.counts.failed[rig.namespace]
        if failed:
            what = "frames" if rig.is_mono else "stereo pairs"
            warn(f"{rig.namespace or '/'}: {failed} {what} skipped, nothing made of them; last: "
                 f"{runner.counts.last_error.get(rig.namespace, '')}")


def _stereo_summary(runner: StereoRunner) -> dict[str, dict[str, Any]]:
    summary = {}
    for pair in runner.rigs:
        record: dict[str, Any] = {"left": pair.left, "right": pair.right,
                                  "pairs": runner.counts.pairs[pair.namespace],
                                  "unpaired_frames": runner.unpaired(pair),
                                  "failed_pairs": runner.counts.failed[pair.namespace],
                                  "last_error": runner.counts.last_error.get(pair.namespace, "")}
        for stage in runner.stages(pair):
            describe = getattr(stage, "summary", None)
            if describe is not None:
                record[stage.name] = describe()
        summary[pair.namespace or "/"] = record
    return summary


def _refuse_output_topics_in_input(connections: Sequence[BagConnection], streams: Sequence[CameraStream],
                                   outputs: Iterable[str]) -> None:
    existing = {conn.topic for conn in connections}
    names = list(outputs)
    for stream in streams:
        clashes = [f"{stream.camera}/{name}" for name in names if f"{stream.camera}/{name}" in existing]
        if clashes:
            msg = (f"the input already has {clashes[0]}; replaying a replayed bag would mix two mask streams "
                   f"on one topic (choose the cameras or replay the original recording)")
            raise BagError(msg)


@dataclasses.dataclass(frozen=True)
class _FrameOutcome:
    """A frame's stage result (or why it was rejected), computed off the writing thread."""

    stream: CameraStream
    log_time_ns: int
    result: StageResult | None
    error: str
    frame: Frame | None = None


class _MaskStage:
    """Decodes camera frames, runs the processor and writes the mask messages.

    With ``workers`` > 0 decoding and segmentation run in that many background threads
    while the calling thread copies messages and compresses chunks (OpenCV, numpy,
    onnxruntime and zstd release the GIL); masks are still written by the caller, in
    frame order, with their source's log time. A video model needs each camera's frames
    one after the other, in order: then every camera gets one worker of its own.
    """

    def __init__(self, streams: Sequence[CameraStream], connections: Sequence[BagConnection],
                 stage: MaskStage, writer: BagWriter, warn: Any, workers: int = 1,
                 stereo: StereoRunner | None = None) -> None:
        processor = stage.processor
        self._executors: dict[str, ThreadPoolExecutor] = {}
        if workers > 0 and processor.temporal:
            self._executors = {stream.camera: ThreadPoolExecutor(max_workers=1, thread_name_prefix="mask")
                               for stream in streams}
        elif workers > 0:
            shared = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="mask")
            self._executors = {stream.camera: shared for stream in streams}
        self._pending: collections.deque[Future[_FrameOutcome]] = collections.deque()
        self._max_pending = 2 * max(workers, len(set(map(id, self._executors.values())))) + 2
        self.stage = stage
        self.processor = processor
        self.writer = writer
        self.warn = warn
        self.invert = processor.config.invert_mask
        qos = reliable_output_qos()
        self.streams = {stream.image_topic: stream for stream in streams}
        self.by_connection = {id(conn): self.streams[conn.topic] for conn in connections
                              if conn.topic in self.streams and conn.msgtype == self.streams[conn.topic].image_msgtype}
        self.output_conns = {(stream.camera, name): writer.add_connection(f"{stream.camera}/{name}",
                                                                          MESSAGE_TYPE_NAMES[kind], offered_qos=qos)
                             for stream in streams for name, kind in stage.outputs().items()}
        self.frames = {stream.camera: 0 for stream in streams}
        self.rejected = {stream.camera: 0 for stream in streams}
        self.coverage_sum = {stream.camera: 0.0 for stream in streams}
        self.reference_frames_sum = {stream.camera: 0 for stream in streams}
        self.mask_seconds = 0.0
        self.frames_total = 0
        self._warned: set[str] = set()
        self._types = MessageTypes.from_typestore(writer.typestore)
        # Calibrations: each camera's newest camera_info before a frame goes with the frame.
        self.camera_models: dict[str, Any] = {}
        self.info_cameras = {id(conn): stream.camera for conn in connections for stream in streams
                             if conn.msgtype == CAMERA_INFO_TYPE and conn.topic == f"{stream.camera}/camera_info"}
        self.stereo = stereo
        self.stereo_conns = ({(pair, name): writer.add_connection(f"{pair.namespace}/{name}", MESSAGE_TYPE_NAMES[kind],
                                                                  offered_qos=qos)
                              for (pair, name), kind in stereo.outputs().items()} if stereo else {})
        self._log_times: dict[tuple[str, int], int] = {}

    def handle(self, connection: BagConnection, log_time_ns: int, data: bytes | memoryview, deserialize: Any) -> None:
        """Mask one message if it is a camera frame; writes happen here, in the caller's thread."""
        stream = self.by_connection.get(id(connection))
        if stream is None:
            if id(connection) in self.info_cameras:
                self._calibration(self.info_cameras[id(connection)], connection.topic, data, deserialize)
            return
        model = self.camera_models.get(stream.camera)
        executor = self._executors.get(stream.camera)
        if executor is None:
            self._finish(self._compute(stream, log_time_ns, data, deserialize, model))
            return
        self._pending.append(executor.submit(self._compute, stream, log_time_ns, data, deserialize, model))
        while self._pending and (len(self._pending) > self._max_pending or self._pending[0].done()):
            self._finish(self._pending.popleft().result())

    def flush(self) -> None:
        """Write the masks of every frame still being computed, and count unpaired stereo frames."""
        while self._pending:
            self._finish(self._pending.popleft().result())
        if self.stereo is not None:
            self.stereo.flush()

    def close(self) -> None:
        for future in self._pending:
            future.cancel()
        for executor in set(self._executors.values()):
            executor.shutdown(wait=True)
        self._executors = {}

    def _calibration(self, camera: str, topic: str, data: bytes | memoryview, deserialize: Any) -> None:
        try:
            self.camera_models[camera] = camera_model_from_camera_info(deserialize(data, CAMERA_INFO_TYPE))
        except (BagError, GeometryError) as exc:
            if topic not in self._warned:
                self._warned.add(topic)
                self.warn(f"ignoring a camera_info on {topic}: {exc} (further bad ones there are not reported)")

    def _compute(self, stream: CameraStream, log_time_ns: int, data: bytes | memoryview,
                 deserialize: Any, camera_model: Any = None) -> _FrameOutcome:
        try:
            message = deserialize(data, stream.image_msgtype)
            image = decode_any(message, stream.image_msgtype)
        except (BagError, ImageEncodingError) as exc:
            return _FrameOutcome(stream, log_time_ns, None, str(exc))
        except Exception as exc:  # a decoder tripping over bytes no camera wrote is still one bad frame
            return _FrameOutcome(stream, log_time_ns, None, f"undecodable image ({type(exc).__name__}: {exc})")
        frame = Frame.from_header(stream.camera, image, message.header, camera_model,
                                  encoding=getattr(message, "encoding", ""))
        try:
            result = self.stage.process(frame)
        except ImageEncodingError as exc:  # a decodable image the mask stage cannot take; ModelError propagates
            return _FrameOutcome(stream, log_time_ns, None, str(exc))
        return _FrameOutcome(stream, log_time_ns, result, "", frame)

    def _finish(self, outcome: _FrameOutcome) -> None:
        stream, result = outcome.stream, outcome.result
        if result is None:
            self._reject(stream, outcome.error)
            return
        for output in result.outputs:
            self.writer.write_message(self.output_conns[(stream.camera, output.name)], outcome.log_time_ns,
                                      output_message(output, self._types))
        self._count(stream, result.value)
        if self.stereo is not None and outcome.frame is not None:
            self._stereo(outcome.frame, result, outcome.log_time_ns)

    def _stereo(self, frame: Frame, result: StageResult, log_time_ns: int) -> None:
        """Pair the frame with its rig partner and write what the stereo stages make of the pair,
        logged when the later of the two images was (the outputs cannot exist before both)."""
        assert self.stereo is not None
        if frame.camera_model is None and frame.camera in self.camera_models:
            # Recorders log a frame's camera_info just before or just after its image; by the
            # time a frame's mask is written the one after has been read too.
            frame = dataclasses.replace(frame, camera_model=self.camera_models[frame.camera])
        self._log_times[(frame.camera, frame.stamp_ns)] = log_time_ns
        done = self.stereo.offer(frame, {self.stage.name: result.value})
        if done is None:
            return
        log_time = self._log_times.pop((done.pair.left.camera, done.pair.left.stamp_ns), log_time_ns)
        if done.pair.right is not None:
            log_time = max(log_time, self._log_times.pop((done.pair.right.camera, done.pair.right.stamp_ns),
                                                         log_time_ns))
        for output in done.outputs:
            self.writer.write_message(self.stereo_conns[(done.rig, output.name)], log_time,
                                      output_message(output, self._types))

    def _count(self, stream: CameraStream, result: MaskResult) -> None:
        white = np.count_nonzero(result.mask) / result.mask.size
        self.coverage_sum[stream.camera] += (1.0 - white) if self.invert else white
        self.reference_frames_sum[stream.camera] += result.reference_frames
        self.frames[stream.camera] += 1
        self.frames_total += 1
        self.mask_seconds += result.seconds

    def _reject(self, stream: CameraStream, reason: str) -> None:
        self.rejected[stream.camera] += 1
        if stream.image_topic not in self._warned:
            self._warned.add(stream.image_topic)
            self.warn(f"skipping a bad frame on {stream.image_topic}: {reason} (further bad frames there are "
                      f"only counted)")


def _summarise(input_path: Path, output_path: Path, input_format: str, byte_identical: bool, messages_in: int,
               messages_out: int, stage: _MaskStage, damage: BagDamage | None, wall: float,
               processor: MaskProcessor, workers: int, warnings: Sequence[str]) -> ReplaySummary:
    reports = []
    temporal = processor.temporal
    for stream in stage.streams.values():
        frames_here = stage.frames[stream.camera]
        coverage = stage.coverage_sum[stream.camera] / frames_here if frames_here else None
        reports.append(CameraReport(
            camera=stream.camera or "/", image_topic=stream.image_topic, frames=frames_here,
            rejected=stage.rejected[stream.camera], mask_coverage_mean=coverage,
            reference_frames_mean=(stage.reference_frames_sum[stream.camera] / frames_here
                                   if temporal and frames_here else None),
            temporal_restarts=processor.history(stream.camera).resets if temporal else None))
    frames = stage.frames_total
    model_path = getattr(processor.segmenter, "path", None)
    return ReplaySummary(
        input=str(input_path), output=str(output_path), input_format=input_format,
        byte_identical_passthrough=byte_identical, messages_in=messages_in, messages_out=messages_out,
        cameras=tuple(reports), frames=frames, rejected=sum(stage.rejected.values()), input_damaged=damage is not None,
        damage=damage, wall_seconds=round(wall, 3), frames_per_second=round(frames / wall, 2) if wall > 0 else 0.0,
        mask_seconds_mean=stage.mask_seconds / frames if frames else None,
        mask_coverage_mean=sum(stage.coverage_sum.values()) / frames if frames else None,
        model_name=processor.segmenter.name, model_sha256=_sha256(Path(model_path)) if model_path else None,
        mask_config=processor.config, workers=workers, warnings=tuple(warnings))


def _sha256(path: Path) -> str | None:
    try:
        with path.open("rb") as stream:
            return hashlib.file_digest(stream, "sha256").hexdigest()
    except OSError:
        return None


__all__ = ["CameraReport", "CameraStream", "ReplayConfig", "ReplayProgress", "ReplaySummary", "TerminalProgress",
           "find_camera_streams", "format_duration", "image_namespace", "missing_cameras", "replay_bag",
           "replay_mask_config"]
