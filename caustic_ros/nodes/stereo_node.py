"""``caustic_feature_node`` and ``caustic_odometry_node``: the stereo stages, live.

``caustic_feature_node`` subscribes each camera of its rigs (``<cam>/image_raw`` or
``.../compressed``, ``<cam>/caustic_mask`` from ``caustic_mask_node``, ``<cam>/camera_info``),
joins each image with its mask by header stamp, pairs left and right frames by stamp (within
``sync_slop_s``) and runs the features stage: ``<rig>/features`` (``sensor_msgs/PointCloud``,
VINS-Fusion's layout, reliable) and optionally ``<rig>/features_image``. A camera without a
partner is a rig of its own and publishes ``<cam>/features`` (camera 0, point channels zero).
With ``stages`` features and odometry (as ``caustic-ros run`` builds it, fed the masks in
process) it also runs the odometry on its stereo rigs.

``caustic_odometry_node`` subscribes ``<rig>/features`` and the two ``camera_info`` and
publishes ``<rig>/odometry`` (``nav_msgs/Odometry``) and ``<rig>/path``; where tf2 is
importable it also broadcasts ``odom_frame`` -> the camera's optical frame.

Both drive the same stage objects the replay does. Frames are paired before they queue, so
the queue holds whole pairs and what it drops (past ``max_latency_s``, or pushed out of a
full queue) is a pair, never half of one; one worker thread runs the stages, so the
executor never blocks on them. Outputs are advertised at start-up, so that a subscriber has
matched them before the first pair is answered. Every input that gets no answer is counted
under its reason in ``/diagnostics`` (which then says WARN) and logged, rate-limited; stamps
that jump back (a bag played again, a simulator reset) are warned about once per jump and
the chain goes on with the new frames.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud

from caustic_ros.core.visualize import draw_features
from caustic_ros.errors import CausticError, ConfigError, GeometryError, ImageEncodingError
from caustic_ros.io.camera_model import camera_model_from_camera_info
from caustic_ros.io.image_codec import decode_compressed, decode_image
from caustic_ros.nodes.frame_queue import FrameQueues
from caustic_ros.nodes.frame_stats import LEVEL_OK, LEVEL_STALE, LEVEL_WARN, FrameStats
from caustic_ros.nodes.messages import RCLPY_TYPES, message_class
from caustic_ros.nodes.node_main import run_node
from caustic_ros.nodes.parameters import declare_parameter_table
from caustic_ros.nodes.qos_matching import AdaptiveSubscription
from caustic_ros.nodes.stamp_join import NEW_JUMP, StampJoin
from caustic_ros.pipeline.feature_stage import stereo_points_from_cloud
from caustic_ros.pipeline.mask_processor import MaskResult
from caustic_ros.pipeline.odometry_stage import OdometryStage
from caustic_ros.pipeline.output_messages import MESSAGE_TYPE_NAMES, output_message
from caustic_ros.pipeline.stage import BGR8_IMAGE, Frame, Output
from caustic_ros.pipeline.stage_registry import STEREO_ONLY, stereo_stage_factory
from caustic_ros.pipeline.stereo_parameters import STEREO_NODE_PARAMETERS, StereoSettings, stereo_settings
from caustic_ros.pipeline.stereo_runner import CameraPair, StereoRunner, camera_rigs

FEATURE_NODE_NAME = "caustic_feature_node"
CORRECTOR_NODE_NAME = "caustic_corrector_node"
ODOMETRY_NODE_NAME = "caustic_odometry_node"
LOG_THROTTLE_S = 5.0
QOS_REFRESH_S = 0.5
#: Frames that arrive before their camera's first camera_info are held for it (a driver
#: publishes the two together, but DDS delivers each topic on its own and the image may come
#: first; measured here, a driver's first camera_info came 0.9 s after its first image, its
#: first sample waiting for a repair while the reader finished matching the writer): at most
#: this many pairs per rig (2 s of a 10 Hz camera), and only this long after the first of
#: them; a driver that sends no camera_info at all gets its frames failed with the reason.
HELD_BEFORE_INFO = 20
FIRST_INFO_WAIT_S = 2.0
#: Images and masks of one camera waiting for each other, by stamp.
JOIN_DEPTH = 30
IMAGE, MASK = "image", "mask"

#: Why an input got no answer: the diagnostics key ``inputs_dropped_<reason>`` counts each.
#: late: its pair waited past max_latency_s; overflow: pushed out of a full queue by a newer
#: pair; unpaired: no partner of its stamp came (its partner was dropped, or the stamps
#: jumped back before it came); before_camera_info: more pairs came before the first
#: camera_info than are held for it; no_mask / no_image: an image whose mask, or a mask
#: whose image, never came (masks from topics).
DROP_REASONS = ("late", "overflow", "unpaired", "before_camera_info", "no_mask", "no_image")


def _reliable(depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def cameras_given(node: Node) -> bool:
    """Whether ``cameras`` was set at start-up (a params file, ``-p``), not left at its default.

    rclpy keeps start-up values in ``Node._parameter_overrides`` (every release since Foxy).
    """
    return "cameras" in getattr(node, "_parameter_overrides", {})


def node_rigs(settings: StereoSettings, resolve: Any, *, use_cameras: bool) -> tuple[list[CameraPair], dict[str, str]]:
    """The rigs a stereo node runs, and each camera's resolved namespace -> its name as configured.

    With ``use_cameras`` (``cameras`` was given): ``left_camera`` + ``right_camera`` when both
    are among the cameras (under ``rig_namespace`` if set), then the rigs of the others
    (:func:`camera_rigs`: each ``<x>/left`` with ``<x>/right``, the rest single cameras);
    otherwise the one rig ``left_camera`` + ``right_camera``.

    Raises:
        ConfigError: two rigs that would publish under one namespace.
    """
    configured = list(settings.cameras) if use_cameras else [settings.left_camera, settings.right_camera]
    names = {resolve(name): name for name in configured}
    left, right = resolve(settings.left_camera), resolve(settings.right_camera)
    rigs: list[CameraPair] = []
    rest = list(names)
    if left in names and right in names:
        pair = CameraPair.of(left, right)
        if settings.rig_namespace:
            pair = CameraPair(left, right, resolve(settings.rig_namespace))
        rigs.append(pair)
        rest = [camera for camera in rest if camera not in (left, right)]
    rigs.extend(camera_rigs(rest))
    namespaces = [rig.namespace for rig in rigs]
    if len(set(namespaces)) != len(namespaces):
        msg = f"two rigs would publish under one namespace: {', '.join(namespaces)}; set rig_namespace"
        raise ConfigError(msg)
    return rigs, names


@dataclasses.dataclass(frozen=True)
class PairItem:
    """A rig's frames of one instant, waiting for the stages.

    Attributes:
        frames: ``(camera, image, mask)`` per camera, left first: an image message and a mask
            message (masks from topics) or a decoded :class:`Frame` and its :class:`MaskResult`
            (in process).
        received_at: when the later of them was received (monotonic s).
    """

    frames: tuple[tuple[str, Any, Any], ...]
    received_at: float


class _StereoNodeBase(Node):
    """Parameters, the rigs, calibrations, output publishers, per-rig counters and the worker."""

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.settings = stereo_settings(declare_parameter_table(self, STEREO_NODE_PARAMETERS))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.rigs, self.names = node_rigs(self.settings, lambda name: self.resolve_topic_name(name, only_expand=True),
                                          use_cameras=cameras_given(self))
        self.camera_models: dict[str, Any] = {}
        #: Rig namespace -> pairs held until the rig's cameras have a camera_info.
        self._held: dict[str, collections.deque[Any]] = {}
        self._held_cameras: dict[str, tuple[str, ...]] = {}
        self._held_since: dict[str, float] = {}
        self._held_lock = threading.Lock()
        self.stats: dict[str, FrameStats] = {}
        self._output_publishers: dict[str, Any] = {}
        self._publishers_lock = threading.Lock()
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._stopping = False
        self._worker: threading.Thread | None = None
        #: Odometry stage counters seen so far, per rig, to warn of each loss, re-initialisation,
        #: degenerate frame and reset.
        self._odometry_seen: dict[str, tuple[int, int, int, int]] = {}
        self._notices_logged: dict[tuple[str, str], float] = {}

    def _use_rigs(self, rigs: Sequence[CameraPair]) -> None:
        """Subscribe the camera_info of every camera of ``rigs`` and count per rig."""
        self.rigs = list(rigs)
        self.rig_of = {rig.namespace: rig for rig in self.rigs}
        self._rig_locks = {rig.namespace: threading.Lock() for rig in self.rigs}
        self.stats = {rig.namespace: FrameStats() for rig in self.rigs}
        cameras = sorted({camera for rig in self.rigs for camera in rig.cameras})
        self._info_inputs = [
            AdaptiveSubscription(self, CameraInfo, f"{self.names[camera]}/camera_info",
                                 lambda msg, camera=camera: self._on_camera_info(camera, msg),
                                 requested=self.settings.qos_reliability, depth=self.settings.qos_depth,
                                 label=camera)
            for camera in cameras]

    def _start_worker(self, queues: FrameQueues, handle: Any) -> None:
        self._queues = queues

        def work() -> None:
            while True:
                item = queues.take(time.monotonic)
                if item is None:
                    return
                self._handle_safely(handle, item.camera, item.message, item.received_at)

        self._worker = threading.Thread(target=work, name=f"{self.get_name()}_worker", daemon=True)
        self._worker.start()

    def _handle_safely(self, handle: Any, key: Any, item: Any, queued_at: float) -> None:
        try:
            handle(key, item, queued_at)
        except Exception as exc:  # the worker must survive anything a frame can cause
            if self._stopping or not rclpy.ok(context=self.context):
                return
            self._fail(_rig_key(key), f"unexpected error: {exc!r}")

    def _on_set_parameters(self, parameters: list[Any]) -> SetParametersResult:
        values = {spec.name: self.get_parameter(spec.name).value for spec in STEREO_NODE_PARAMETERS}
        values.update({p.name: p.value for p in parameters if p.name in values})
        try:
            settings = stereo_settings(values)
        except CausticError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.settings = settings
        if hasattr(self, "_queues"):
            self._queues.set_max_latency(settings.max_latency_s, [_queue_key(rig.namespace) for rig in self.rigs])
        return SetParametersResult(successful=True)

    def _on_camera_info(self, camera: str, msg: CameraInfo) -> None:
        try:
            model = camera_model_from_camera_info(msg)
        except GeometryError as exc:
            for rig in self.rigs:
                if camera in rig.cameras:
                    self.stats[rig.namespace].failed(time.monotonic(), f"{camera}/camera_info: {exc}")
                    self.get_logger().error(f"{camera}/camera_info: {exc}", throttle_duration_sec=LOG_THROTTLE_S)
            return
        self.camera_models[camera] = model
        with self._held_lock:
            ready = [key for key, cameras in self._held_cameras.items()
                     if self._held.get(key) and all(c in self.camera_models for c in cameras)]
        for key in ready:
            # A token in a queue of its own, not the held items themselves: put back among the
            # rig's pairs they could be pushed out of its queue, or overtaken by newer pairs.
            self._queues.put(_release_key(_rig_key(key)), None, time.monotonic())

    def _work_item(self, queue_key: Any, item: Any, process: Any, inputs: int) -> None:
        """Run ``process(queue_key, item)`` for one item of a rig (a worker), after the items held
        for the rig's first camera_info once they may go; hold ``item`` itself while it must wait.

        One item of a rig at a time: the token that releases held items comes in a queue of its
        own and may be taken by another of several shared workers.
        """
        key = _rig_key(queue_key)
        rig_queue = _queue_key(key)
        with self._rig_locks[key]:
            for earlier in self._due_held(rig_queue, self.rig_of[key].cameras):
                process(rig_queue, earlier)
            if queue_key == _release_key(key):
                return
            if self._hold(rig_queue, item, self.rig_of[key].cameras, inputs):
                return
            process(rig_queue, item)

    def _due_held(self, key: Any, cameras: Sequence[str]) -> list[Any]:
        """The items held under ``key`` that may go now: every camera has a camera_info, or the
        first of them has waited :data:`FIRST_INFO_WAIT_S` (a driver without camera_info: they
        then fail with the reason)."""
        with self._held_lock:
            held = self._held.get(key)
            if not held:
                return []
            calibrated = all(camera in self.camera_models for camera in cameras)
            if not calibrated and time.monotonic() - self._held_since[key] <= FIRST_INFO_WAIT_S:
                return []
            return list(self._held.pop(key))

    def _hold(self, key: Any, item: Any, cameras: Sequence[str], inputs: int) -> bool:
        """Hold ``item`` while one of ``cameras`` has had no camera_info yet, for at most
        :data:`FIRST_INFO_WAIT_S` after the first held item; returns whether it was held."""
        now = time.monotonic()
        with self._held_lock:
            if all(camera in self.camera_models for camera in cameras):
                return False
            since = self._held_since.setdefault(key, now)
            if now - since > FIRST_INFO_WAIT_S:
                return False
            held = self._held.setdefault(key, collections.deque())
            self._held_cameras[key] = tuple(cameras)
            held.append(item)
            while len(held) > HELD_BEFORE_INFO:
                held.popleft()
                self._dropped(_rig_key(key), "before_camera_info", inputs, now)
            return True

    def held_count(self, namespace: str) -> int:
        """Items of the rig ``namespace`` held for its first camera_info."""
        with self._held_lock:
            return len(self._held.get(_queue_key(namespace), ()))

    def _refresh(self, inputs: Sequence[AdaptiveSubscription]) -> None:
        for subscription in inputs:
            subscription.refresh()

    def _advertise(self, topic: str, kind: str) -> Any:
        """The publisher of ``topic``, made on first use (at start-up for every stage output)."""
        with self._publishers_lock:
            publisher = self._output_publishers.get(topic)
            if publisher is None:
                publisher = self.create_publisher(message_class(MESSAGE_TYPE_NAMES[kind]), topic,
                                                  _reliable(max(10, self.settings.qos_depth)))
                self._output_publishers[topic] = publisher
            return publisher

    def _publish(self, outputs: Sequence[Output]) -> None:
        for output in outputs:
            self._advertise(output.topic, output.kind).publish(output_message(output, RCLPY_TYPES))

    def _dropped(self, key: str, reason: str, inputs: int, now: float | None = None) -> None:
        """Count ``inputs`` frames of rig ``key`` that get no answer, and say so (rate-limited)."""
        if inputs <= 0:
            return
        now = time.monotonic() if now is None else now
        stats = self.stats[key]
        for _ in range(inputs):
            stats.dropped(now, reason=reason)
        self.get_logger().warning(
            f"{key or '/'}: dropped inputs ({', '.join(f'{r} {n}' for r, n in self._drops(key).items() if n)} "
            f"so far; see /diagnostics inputs_dropped_*)", throttle_duration_sec=LOG_THROTTLE_S)

    def _drops(self, key: str) -> dict[str, int]:
        by_reason = self.stats[key].snapshot(time.monotonic()).dropped_by_reason
        return {reason: by_reason.get(reason, 0) for reason in DROP_REASONS}

    def _notice(self, key: str, text: str, kind: str = "") -> None:
        """Warn of something that lost nothing but that the user must hear of (status WARN a while).

        With a ``kind``, the log line comes at most every :data:`LOG_THROTTLE_S` per rig and kind
        (the status says each); without, every time (a jump back in time is said once per jump).
        """
        now = time.monotonic()
        self.stats[key].notice(now, text)
        if kind:
            last = self._notices_logged.get((key, kind))
            if last is not None and now - last < LOG_THROTTLE_S:
                return
            self._notices_logged[(key, kind)] = now
        self.get_logger().warning(f"{key or '/'}: {text}")

    def _reject(self, key: str, reason: str, inputs: int = 1) -> None:
        """``inputs`` frames of rig ``key`` that cannot be used (undecodable, a bad camera_info)."""
        now = time.monotonic()
        for _ in range(inputs):
            self.stats[key].rejected(now, reason)
        self.get_logger().warning(f"rejected input: {reason}", throttle_duration_sec=LOG_THROTTLE_S)

    def _fail(self, key: str, reason: str, inputs: int = 1) -> None:
        """``inputs`` frames of rig ``key`` that a stage refused or failed on."""
        now = time.monotonic()
        for _ in range(inputs):
            self.stats[key].failed(now, reason)
        self.get_logger().error(reason, throttle_duration_sec=LOG_THROTTLE_S)

    def _watch_odometry(self, key: str, stage: Any) -> None:
        """Warn, with the reason, when the odometry loses its track, re-initialises or resets at a time jump."""
        counts = stage.counts
        now = (counts.lost, counts.reinitialised, int(getattr(counts, "time_jumps", 0)),
               int(getattr(counts, "degenerate", 0)))
        before = self._odometry_seen.get(key, (0, 0, 0, 0))
        self._odometry_seen[key] = now
        if now[2] > before[2]:
            reason = getattr(counts, "last_time_jump", "")
            self._notice(key, f"odometry reset at a jump back in time{f' ({reason})' if reason else ''}: a new map "
                              "and path from this pair on")
        if now[0] > before[0]:
            self._notice(key, f"odometry lost its track ({counts.last_failure or 'no reason given'}): the pose "
                              "follows the last velocity, then holds", kind="lost")
        if now[1] > before[1]:
            self._notice(key, f"odometry re-initialised after a lost track: a new map from this pair on "
                              f"({now[1]} so far)", kind="reinitialised")
        if now[3] > before[3]:
            reason = getattr(counts, "last_degenerate_reason", "") or "no reason given"
            self._notice(key, f"odometry on degenerate geometry ({reason}): its covariance inflated", kind="degenerate")

    def _status(self, rig: CameraPair, values: dict[str, str]) -> DiagnosticStatus:
        snap = self.stats[rig.namespace].snapshot(time.monotonic())
        level = snap.level
        missing = [camera for camera in rig.cameras if camera not in self.camera_models]
        if missing and level in (LEVEL_OK, LEVEL_STALE):
            level, summary = LEVEL_WARN, "no camera_info yet for " + ", ".join(missing)
        else:
            summary = snap.summary
        drops = {f"inputs_dropped_{reason}": str(snap.dropped_by_reason.get(reason, 0)) for reason in DROP_REASONS}
        common = {"rate_hz": f"{snap.rate_hz:.2f}", "latency_mean_ms": f"{snap.latency_mean_ms:.1f}",
                  "latency_median_ms": f"{snap.latency_median_ms:.1f}",
                  "latency_p95_ms": f"{snap.latency_p95_ms:.1f}", "latency_max_ms": f"{snap.latency_max_ms:.1f}",
                  "inputs_received": str(snap.received), "inputs_processed": str(snap.processed),
                  "inputs_dropped": str(snap.dropped), **drops,
                  "inputs_rejected": str(snap.rejected), "inputs_failed": str(snap.failed),
                  "held_for_camera_info": str(self.held_count(rig.namespace)),
                  "calibrated": str(not missing).lower(), "last_error": snap.last_error}
        return DiagnosticStatus(level=bytes([level]),
                                name=f"{self.get_name()}: {rig.namespace or '/'}", message=summary,
                                hardware_id=rig.namespace or "/",
                                values=[KeyValue(key=k, value=v) for k, v in (common | values).items()])

    def destroy_node(self) -> None:
        self._stopping = True
        if self._worker is not None:  # queues of shared workers are closed by their owner
            self._queues.close()
        if self._worker is not None and self._worker.is_alive():
            self._worker.join(timeout=10.0)
        super().destroy_node()


def _no_drop(key: Any, reason: str, now: float) -> None:
    """A release token pushed out by the next: nothing is lost, the next releases the held items."""


def _queue_key(namespace: str) -> tuple[str, str]:
    """The key of a rig's queue: apart from the cameras' (a single camera's namespace is its rig's)."""
    return ("rig", namespace)


def _release_key(namespace: str) -> tuple[str, str]:
    """The key of the queue whose tokens release a rig's items held for its first camera_info."""
    return ("release", namespace)


def _rig_key(queue_key: Any) -> str:
    return queue_key[1] if isinstance(queue_key, tuple) else queue_key


def _summary_values(prefix: str, summary: dict[str, Any]) -> dict[str, str]:
    return {f"{prefix}.{k}": "" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))
            for k, v in summary.items()}


class CausticStereoNode(_StereoNodeBase):
    """The features stage (with ``stages``: also the odometry and the correction) on each rig.

    Args:
        stages: stereo stages in pipeline order, e.g. ``("features",)``,
            ``("features", "odometry", "correct")`` or ``("correct",)`` (the corrector node);
            a single camera gets those that need no partner (features).
        masks_from_topics: subscribe ``<cam>/caustic_mask`` (a standalone node); False: the
            masks come in process through :meth:`offer` (``caustic-ros run``).
        workers: run the stages on these workers (``caustic-ros run``: the mask node's, see
            :meth:`CausticMaskNode.share_workers`) instead of a thread of the node's own.
    """

    def __init__(self, *, node_name: str = FEATURE_NODE_NAME, stages: Sequence[str] = ("features",),
                 masks_from_topics: bool = True, workers: Any = None, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        settings = self.settings

        stage_factory = stereo_stage_factory(stages, features=settings.features, odometry=settings.odometry,
                                             odom_frame=settings.odom_frame, correction=settings.correction,
                                             schedule=settings.schedule)
        if stage_factory is None:
            msg = f"a stereo node needs features, odometry or correct among its stages, got {', '.join(stages)}"
            raise ConfigError(msg)
        mono_stages = [stage for stage in stages if stage in ("features", "odometry", "correct")
                       and stage not in STEREO_ONLY]
        skipped = [rig for rig in self.rigs if rig.is_mono and not mono_stages]
        for rig in skipped:
            self.get_logger().warning(f"{rig.left}: a single camera gets none of {', '.join(stages)} (they need a "
                                      "stereo rig): skipped")
        rigs = [rig for rig in self.rigs if rig not in skipped]
        if not rigs:
            msg = f"no rig among the cameras {', '.join(self.names)} takes the stages {', '.join(stages)}"
            raise ConfigError(msg)
        self._use_rigs(rigs)
        self.runner = StereoRunner(self.rigs, stage_factory, queue_size=settings.sync_queue_size,
                                   slop_s=settings.sync_slop_s)
        self._rig_of_camera = {camera: rig for rig in self.rigs for camera in rig.cameras}
        self._pairing = {rig.namespace: StampJoin(rig.cameras, queue_size=settings.sync_queue_size,
                                                  slop_s=settings.sync_slop_s) for rig in self.rigs if not rig.is_mono}
        #: Single cameras: the stamp of the last frame, to see a jump back; jumps seen.
        self._mono_last: dict[str, int] = {}
        self._mono_jumps: collections.Counter[str] = collections.Counter()
        self._pair_lock = threading.Lock()
        self._joins: dict[str, StampJoin] = {}
        self._inputs: list[AdaptiveSubscription] = list(self._info_inputs)
        if masks_from_topics:
            compressed = settings.input_transport == "compressed"
            for camera in self._rig_of_camera:
                name = self.names[camera]
                self._joins[camera] = StampJoin((IMAGE, MASK), queue_size=JOIN_DEPTH)
                topic = f"{name}/image_raw/compressed" if compressed else f"{name}/image_raw"
                self._inputs.append(AdaptiveSubscription(
                    self, CompressedImage if compressed else Image, topic,
                    lambda msg, cam=camera: self._on_input(cam, IMAGE, msg),
                    requested=settings.qos_reliability, depth=settings.qos_depth, label=camera))
                self.create_subscription(Image, f"{name}/caustic_mask",
                                         lambda msg, cam=camera: self._on_input(cam, MASK, msg),
                                         _reliable(settings.qos_depth))
        # Every output is advertised now: a subscriber matches it while the first frames are on
        # their way, where a publisher made with the first answer would send it to nobody.
        for (rig, name), kind in self.runner.outputs().items():
            self._advertise(f"{rig.namespace}/{name}", kind)
        if settings.publish_features_image:
            for rig in self.rigs:
                self._advertise(f"{rig.namespace}/features_image", BGR8_IMAGE)
        self._qos_timer = self.create_timer(QOS_REFRESH_S, lambda: self._refresh(self._inputs))
        self._diagnostics_timer = self.create_timer(1.0, self._publish_diagnostics)
        def handle(queue_key: Any, item: Any, queued_at: float) -> None:
            self._work_item(queue_key, item, self._process, 0 if item is None else len(item.frames))

        if workers is None:
            queues = FrameQueues([_queue_key(rig.namespace) for rig in self.rigs], size=settings.queue_size,
                                 max_latency_s=settings.max_latency_s, on_drop=self._on_queue_drop)
            for rig in self.rigs:
                queues.add_queue(_release_key(rig.namespace), size=1, max_latency_s=FIRST_INFO_WAIT_S * 10,
                                 on_drop=_no_drop)
            self._start_worker(queues, handle)
        else:
            for rig in self.rigs:
                for key, size, bound, on_drop in ((_queue_key(rig.namespace), settings.queue_size,
                                                   settings.max_latency_s, self._on_queue_drop),
                                                  (_release_key(rig.namespace), 1, FIRST_INFO_WAIT_S * 10, _no_drop)):
                    self._queues = workers.share_workers(
                        key, lambda queue_key, item, queued_at: self._handle_safely(handle, queue_key, item, queued_at),
                        size=size, max_latency_s=bound, on_drop=on_drop)
        for rig in self.rigs:
            topics = sorted(f"{rig.namespace}/{name}" for (of, name) in self.runner.outputs() if of == rig)
            self.get_logger().info(f"{' + '.join(stage.name for stage in self.runner.stages(rig))} on "
                                   f"{' + '.join(rig.cameras)} -> {', '.join(topics)}"
                                   + ("" if masks_from_topics else " (masks in process)"))

    def _on_queue_drop(self, queue_key: Any, reason: str, now: float) -> None:
        """A pair the queue dropped: every frame of it (called with the queue's lock held)."""
        key = _rig_key(queue_key)
        self._dropped(key, reason, len(self.rig_of[key].cameras), now)

    def offer(self, frame: Frame, mask: MaskResult, received_at: float | None = None) -> None:
        """Hand over a masked frame in process (``caustic-ros run``: no round trip over topics).

        ``received_at`` is when the frame reached the mask node (monotonic s), so that the
        latency bound and the figures count from there.
        """
        if frame.camera in self._rig_of_camera:
            now = time.monotonic()
            self.stats[self._rig_of_camera[frame.camera].namespace].received(now)
            self._frame_ready(frame.camera, frame.stamp_ns, (frame, mask), now if received_at is None else received_at)

    def _on_input(self, camera: str, stream: str, msg: Any) -> None:
        """An image or a mask arrived; once both of one stamp are there, the frame goes on to its pair."""
        stamp = _stamp_ns(msg.header)
        key = self._rig_of_camera[camera].namespace
        with self._pair_lock:
            added = self._joins[camera].add(stream, stamp, msg)
        self._dropped(key, "no_mask", added.unmatched.get(IMAGE, 0))
        self._dropped(key, "no_image", added.unmatched.get(MASK, 0))
        if added.joined is None:
            return
        now = time.monotonic()
        self.stats[key].received(now)
        self._frame_ready(camera, stamp, added.joined.items, now)

    def _frame_ready(self, camera: str, stamp_ns: int, parts: tuple[Any, Any], received_at: float) -> None:
        """A camera's frame with its mask: queue it (a single camera) or pair it with its partner first."""
        rig = self._rig_of_camera[camera]
        key = rig.namespace
        if rig.is_mono:
            with self._pair_lock:
                previous = self._mono_last.get(camera)
                self._mono_last[camera] = stamp_ns
                jumped = previous is not None and stamp_ns < previous
                if jumped:
                    self._mono_jumps[camera] += 1
            if jumped:
                self._warn_jump(key, camera, previous, stamp_ns)
            # Queued as of its receipt: the latency bound is the whole chain's, not this queue's.
            self._queues.put(_queue_key(key), PairItem(frames=((camera, *parts),), received_at=received_at),
                             received_at)
            return
        with self._pair_lock:
            added = self._pairing[key].add(camera, stamp_ns, (camera, *parts, received_at))
        if added.jump == NEW_JUMP:
            self._warn_jump(key, camera, added.previous_stamp_ns, stamp_ns)
        self._dropped(key, "unpaired", added.unmatched_total)
        if added.joined is None:
            return
        frames = tuple(entry[:3] for entry in added.joined.items)
        latest = max(entry[3] for entry in added.joined.items)
        self._queues.put(_queue_key(key), PairItem(frames=frames, received_at=latest), latest)

    def _warn_jump(self, key: str, camera: str, previous_ns: int | None, stamp_ns: int) -> None:
        back = (previous_ns - stamp_ns) * 1e-9 if previous_ns is not None else 0.0
        self._notice(key, f"time jumped back by {back:.3f} s on {camera} (stamp {stamp_ns * 1e-9:.3f} s after "
                          f"{(previous_ns or 0) * 1e-9:.3f} s): a bag played again or a simulator reset; frames of "
                          "the earlier stamps still waiting are dropped as unpaired, the new ones go on")

    def time_jumps(self, rig: CameraPair) -> int:
        if rig.is_mono:
            return self._mono_jumps[rig.left]
        return self._pairing[rig.namespace].jumps

    def _process(self, queue_key: Any, item: PairItem) -> None:
        key = _rig_key(queue_key)
        rig = self.rig_of[key]
        received_at = item.received_at
        frames: list[tuple[Frame, MaskResult]] = []
        for camera, first, second in item.frames:
            if isinstance(first, Frame):
                frame, mask = first, second
            else:
                try:
                    image = decode_compressed(first) if isinstance(first, CompressedImage) else decode_image(first)
                    mask_array = decode_image(second)
                except ImageEncodingError as exc:
                    self._reject(key, f"{camera}: {exc}", inputs=len(item.frames))
                    return
                frame = Frame.from_header(camera, image, first.header, encoding=getattr(first, "encoding", ""))
                mask = MaskResult(mask=mask_array, probability=None, seconds=0.0)
            if frame.camera_model is None and camera in self.camera_models:
                frame = dataclasses.replace(frame, camera_model=self.camera_models[camera])
            frames.append((frame, mask))
        failed_before = self.runner.counts.failed[key]
        done = None
        for frame, mask in frames:
            done = self.runner.offer(frame, {"masks": mask})
        if self.runner.counts.failed[key] > failed_before:
            self._fail(key, self.runner.counts.last_error.get(key, ""), inputs=len(item.frames))
            return
        if done is None:
            return
        outputs = list(done.outputs)
        if self.settings.publish_features_image and "features" in done.results:
            features = done.results["features"].value
            picture = draw_features(done.pair.left.image, features.left_uv, matched=np.isfinite(features.right_uv[:, 0]))
            outputs.append(Output(key, "features_image", BGR8_IMAGE, picture, done.pair.stamp_ns,
                                  done.pair.left.frame_id))
        self._publish(outputs)
        for stage in self.runner.stages(rig):
            if isinstance(stage, OdometryStage):
                self._watch_odometry(key, stage)
        now = time.monotonic()
        for _ in item.frames:
            self.stats[key].processed(now, now - received_at)

    def _publish_diagnostics(self) -> None:
        statuses = []
        for rig in self.rigs:
            key = rig.namespace
            with self._pair_lock:
                waiting = sum(self._pairing[key].waiting(camera) for camera in rig.cameras) if not rig.is_mono else 0
            values = {"cameras": " ".join(rig.cameras), "pairs": str(self.runner.counts.pairs[key]),
                      "pairs_failed": str(self.runner.counts.failed[key]),
                      "frames_unpaired": str(self.stats[key].snapshot(time.monotonic()).dropped_by_reason.get(
                          "unpaired", 0) + self.runner.unpaired(rig)),
                      "frames_waiting_for_partner": str(waiting),
                      "pairs_waiting": str(self._queues.pending(_queue_key(key))),
                      "time_jumps": str(self.time_jumps(rig))}
            for stage in self.runner.stages(rig):
                values.update(_summary_values(stage.name, stage.summary()))
                if isinstance(stage, OdometryStage):
                    values["odometry.state"] = stage.counts.last_state
                    values["odometry.failure"] = stage.counts.last_failure
            statuses.append(self._status(rig, values))
        array = DiagnosticArray(status=statuses)
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(array)


class CausticOdometryNode(_StereoNodeBase):
    """Stereo odometry on ``<rig>/features`` messages (from ``caustic_feature_node``), per stereo rig."""

    def __init__(self, *, node_name: str = ODOMETRY_NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        settings = self.settings
        stereo = [rig for rig in self.rigs if not rig.is_mono]
        for rig in self.rigs:
            if rig.is_mono:
                self.get_logger().warning(f"{rig.left}: a single camera has no stereo odometry: skipped")
        if not stereo:
            msg = f"the odometry needs a stereo rig, and none is among the cameras {', '.join(self.names)}"
            raise ConfigError(msg)
        self._use_rigs(stereo)
        self.stages = {rig.namespace: OdometryStage(rig.namespace, settings.odometry, odom_frame=settings.odom_frame)
                       for rig in self.rigs}
        for rig in self.rigs:
            self.create_subscription(PointCloud, f"{rig.namespace}/features",
                                     lambda msg, key=rig.namespace: self._on_features(key, msg),
                                     _reliable(max(10, settings.qos_depth)))
            for name, kind in self.stages[rig.namespace].outputs().items():
                self._advertise(f"{rig.namespace}/{name}", kind)
        self._qos_timer = self.create_timer(QOS_REFRESH_S, lambda: self._refresh(self._info_inputs))
        self._diagnostics_timer = self.create_timer(1.0, self._publish_diagnostics)
        self._tf = _tf_broadcaster(self)
        queues = FrameQueues([_queue_key(rig.namespace) for rig in self.rigs], size=settings.queue_size,
                             max_latency_s=settings.max_latency_s,
                             on_drop=lambda key, reason, now: self._dropped(_rig_key(key), reason, 1, now))
        for rig in self.rigs:
            queues.add_queue(_release_key(rig.namespace), size=1, max_latency_s=FIRST_INFO_WAIT_S * 10,
                             on_drop=_no_drop)
        self._start_worker(queues, lambda queue_key, item, queued_at: self._work_item(
            queue_key, item, lambda key, received: self._process(key, *received), 1))
        for rig in self.rigs:
            self.get_logger().info(f"odometry on {rig.namespace}/features -> {rig.namespace}/odometry"
                                   + ("" if self._tf else " (tf2 not importable: no odom -> camera transform)"))

    @property
    def stage(self) -> OdometryStage:
        """The first rig's stage (a node of one rig, as it is mostly run)."""
        return self.stages[self.rigs[0].namespace]

    def _on_features(self, key: str, msg: PointCloud) -> None:
        now = time.monotonic()
        self.stats[key].received(now)
        # With its receipt: a message held for the first camera_info keeps its latency.
        self._queues.put(_queue_key(key), (msg, now), now)

    def _process(self, queue_key: Any, msg: PointCloud, received_at: float) -> None:
        key = _rig_key(queue_key)
        rig = self.rig_of[key]
        stage = self.stages[key]
        try:
            ids, left_uv, right_uv = stereo_points_from_cloud(msg)
            result = stage.update(_stamp_ns(msg.header), msg.header.frame_id, ids, left_uv, right_uv,
                                  (rig.left, self.camera_models.get(rig.left)),
                                  (rig.right, self.camera_models.get(rig.right)))
        except GeometryError as exc:
            self._reject(key, str(exc))
            return
        self._publish(result.outputs)
        if self._tf is not None:
            self._broadcast(result.outputs[0])
        self._watch_odometry(key, stage)
        self.stats[key].processed(time.monotonic(), time.monotonic() - received_at)

    def _broadcast(self, output: Output) -> None:
        from geometry_msgs.msg import TransformStamped

        message = output_message(output, RCLPY_TYPES)
        transform = TransformStamped()
        transform.header = message.header
        transform.child_frame_id = message.child_frame_id
        position, orientation = message.pose.pose.position, message.pose.pose.orientation
        transform.transform.translation.x, transform.transform.translation.y = position.x, position.y
        transform.transform.translation.z = position.z
        transform.transform.rotation = orientation
        self._tf.sendTransform(transform)

    def _publish_diagnostics(self) -> None:
        statuses = []
        for rig in self.rigs:
            stage = self.stages[rig.namespace]
            values = _summary_values("odometry", stage.summary())
            values["odometry.state"] = stage.counts.last_state
            values["odometry.failure"] = stage.counts.last_failure
            statuses.append(self._status(rig, values))
        array = DiagnosticArray(status=statuses)
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(array)


def _tf_broadcaster(node: Node) -> Any:
    """A tf2 broadcaster on an apt-installed ROS; None where tf2_ros is not importable (PyPI)."""
    try:
        from tf2_ros import TransformBroadcaster
    except ImportError:
        return None
    return TransformBroadcaster(node)


def _usage(node_class: Any, node_name: str) -> str:
    lines = [f"usage: {node_name} [--help] [--ros-args [-p NAME:=VALUE] [--params-file FILE] [-r FROM:=TO]]",
             "", (node_class.__doc__ or "").strip().splitlines()[0], "", "parameters (name = default):"]
    lines += [f"  {spec.name} = {spec.default!r}: {spec.description} ({spec.expected})"
              for spec in STEREO_NODE_PARAMETERS]
    return "\n".join(lines) + "\n"


def feature_main(args: list[str] | None = None) -> int:
    """``caustic_feature_node [--ros-args ...]``."""
    return run_node(CausticStereoNode, FEATURE_NODE_NAME, lambda: _usage(CausticStereoNode, FEATURE_NODE_NAME), args)


class CausticCorrectorNode(CausticStereoNode):
    """Keyframe correction on a stereo rig: caustic pixels replaced from earlier keyframes.

    Subscribes what ``caustic_feature_node`` does (images, ``<cam>/caustic_mask``,
    ``camera_info``) and publishes ``<cam>/image_corrected``, ``image_rect_corrected``,
    ``correction_mask``, ``residual_mask`` and ``keyframe_disparity`` for each keyframe. On
    its own it places pixels from the keyframes' matches and the calibration; in
    ``caustic-ros run --stages ...,odometry,correct`` it uses the odometry's poses too.
    """

    def __init__(self, *, node_name: str = CORRECTOR_NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name=node_name, stages=("correct",), **kwargs)


def corrector_main(args: list[str] | None = None) -> int:
    """``caustic_corrector_node [--ros-args ...]``."""
    return run_node(CausticCorrectorNode, CORRECTOR_NODE_NAME,
                    lambda: _usage(CausticCorrectorNode, CORRECTOR_NODE_NAME), args)


def odometry_main(args: list[str] | None = None) -> int:
    """``caustic_odometry_node [--ros-args ...]``."""
    return run_node(CausticOdometryNode, ODOMETRY_NODE_NAME, lambda: _usage(CausticOdometryNode, ODOMETRY_NODE_NAME),
                    args)
