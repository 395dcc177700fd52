"""``caustic_mask_node``: caustic masks for every configured camera, live (paper Sec. 3.1).

Per camera namespace ``<cam>`` it subscribes ``<cam>/image_raw`` (or
``<cam>/image_raw/compressed``) and publishes ``<cam>/caustic_mask`` (mono8, 255 =
caustic, the source's header and size) and optionally ``<cam>/caustic_probability``.
The node only converts messages and drives :class:`MaskProcessor`, the same mask stage
the offline replay uses.

The subscription callbacks only queue the message (a few frames per camera, dropped only
past the latency bound or a full queue, every drop counted); worker threads mask them, each
camera's frames one at a time and in order, different cameras side by side, so that the
two frames of a stereo pair are masked together. Undecodable input is logged (throttled),
counted as rejected in ``/diagnostics`` and skipped. A camera whose stamps jump back (a bag
played in a loop, a simulator reset) is warned about once per jump and goes on.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import threading
import time
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage, Image

from caustic_ros.core.segmentation import OnnxSegmenter
from caustic_ros.errors import CausticError, ConfigError, ImageEncodingError
from caustic_ros.io.image_codec import decode_compressed, decode_image
from caustic_ros.nodes.node_main import run_node
from caustic_ros.nodes.frame_queue import OVERFLOW, FrameQueues
from caustic_ros.nodes.frame_stats import LEVEL_OK, LEVEL_STALE, LEVEL_WARN, FrameStats
from caustic_ros.nodes.parameters import declare_parameter_table
from caustic_ros.nodes.qos_matching import RELIABILITY_SETTINGS, AdaptiveSubscription
from caustic_ros.pipeline.mask_parameters import (
    MASK_NODE_PARAMETERS,
    PROCESSOR_PARAMETERS,
    MaskNodeSettings,
    validate_mask_node_values,
)
from caustic_ros.nodes.messages import RCLPY_TYPES, message_class
from caustic_ros.pipeline.mask_processor import MaskConfig, MaskProcessor, MaskResult
from caustic_ros.pipeline.output_messages import MESSAGE_TYPE_NAMES, output_message
from caustic_ros.pipeline.params import is_known_parameter, unknown_parameters_message
from caustic_ros.pipeline.stage import Frame, MaskStage

NODE_NAME = "caustic_mask_node"
#: Seconds between two log lines about the same kind of bad input.
LOG_THROTTLE_S = 5.0
#: How often each camera's publishers are looked at again, to follow their QoS.
QOS_REFRESH_S = 0.5

USAGE = f"""usage: {NODE_NAME} [--help] [--ros-args [-p NAME:=VALUE] [--params-file FILE] [-r FROM:=TO] ...]

Caustic masks for every configured camera: <cam>/image_raw (or <cam>/image_raw/compressed)
in, <cam>/caustic_mask (mono8, 255 = caustic) out, /diagnostics per camera.

examples:
  {NODE_NAME} --ros-args --params-file config/stereo_mask.yaml
  {NODE_NAME} --ros-args -r __ns:=/rov -p "cameras:=[front]" -p threshold:=0.4

parameters (name = default: description):
"""


def usage() -> str:
    """The ``--help`` text: usage, examples and every parameter with its default."""
    lines = [USAGE]
    for spec in MASK_NODE_PARAMETERS:
        lines.append(f"  {spec.name} = {spec.default!r}: {spec.description} ({spec.expected}"
                     f"{', read-only' if spec.read_only else ''})")
    lines.append("  qos_overrides.<image topic>.subscription.reliability / .depth: per-topic QoS override")
    return "\n".join(lines) + "\n"


@dataclasses.dataclass
class CameraChannel:
    """One camera's topics and counters.

    ``namespace`` is the camera's fully resolved namespace (``front`` under ``/rov`` is
    ``/rov/front``); ``name`` is the camera as configured, from which the topics are made
    so that remaps apply to them.
    """

    name: str
    namespace: str
    stats: FrameStats
    input: AdaptiveSubscription | None = None
    #: The stamp of the last frame masked (ns), to see a jump back; jumps seen so far.
    last_stamp_ns: int | None = None
    time_jumps: int = 0
    #: Output topic name (``caustic_mask``) -> its publisher, for the outputs the stage has on.
    publishers: dict[str, Any] = dataclasses.field(default_factory=dict)


class CausticMaskNode(Node):
    """Subscribes camera images, publishes caustic masks and ``/diagnostics``."""

    def __init__(self, *, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.settings = validate_mask_node_values(declare_parameter_table(self, MASK_NODE_PARAMETERS))
        # ROS ignores values for parameters a node does not declare; a typo would go unseen.
        unknown = sorted(name for name in getattr(self, "_parameter_overrides", {}) if not is_known_parameter(name))
        if unknown:
            self.get_logger().warning(f"{unknown_parameters_message(unknown)}: ignored")
        self._workers = self.settings.workers or max(1, min(len(self.settings.cameras), usable_cores()))
        self._stage = MaskStage(MaskProcessor(self._worker_mask_config(self.settings)),
                                compressed_mask=self.settings.publish_compressed_mask)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        compressed = self.settings.input_transport == "compressed"
        output_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.settings.qos_depth,
                                reliability=ReliabilityPolicy.RELIABLE)
        self._output_qos = output_qos
        self._channels: list[CameraChannel] = []
        for name in self.settings.cameras:
            namespace = self.resolve_topic_name(name, only_expand=True)
            self._channels.append(CameraChannel(name=name, namespace=namespace, stats=FrameStats()))
        by_namespace = {channel.namespace: channel for channel in self._channels}
        if len(by_namespace) != len(self._channels):
            msg = f"cameras name one namespace twice once resolved: {[c.namespace for c in self._channels]}"
            raise ConfigError(msg)
        self._queues = FrameQueues([channel.namespace for channel in self._channels],
                                   size=self.settings.queue_size, max_latency_s=self.settings.max_latency_s,
                                   on_drop=lambda camera, reason, now: by_namespace[camera].stats.dropped(
                                       now, reason=reason), exclusive=True)
        for channel in self._channels:
            topic = f"{channel.name}/image_raw/compressed" if compressed else f"{channel.name}/image_raw"
            resolved = self.resolve_topic_name(topic)
            reliability, depth, requested_by = self._subscription_qos(resolved)
            channel.input = AdaptiveSubscription(
                self, CompressedImage if compressed else Image, topic,
                lambda msg, ch=channel: self._on_image(ch, msg),
                requested=reliability, depth=depth, label=channel.namespace, requested_by=requested_by)
        self._warm_up(self._stage.processor)
        self._publishers_lock = threading.Lock()
        self._sync_publishers(self._stage)
        self._qos_timer = self.create_timer(QOS_REFRESH_S, self._refresh_subscriptions)
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diagnostics_timer = self.create_timer(self.settings.diagnostics_period, self._publish_diagnostics)
        self._stopping = False
        #: Called from a worker with every masked frame, its result and when the frame was
        #: received (monotonic s); ``caustic-ros run`` hands them to the stereo stages this
        #: way, without a round trip over topics. Each camera's frames come in order.
        self.result_listeners: list[Callable[[Frame, MaskResult, float], None]] = []
        #: Queue key -> handler of the work other nodes hand these workers (:meth:`share_workers`).
        self._handlers: dict[Hashable, Callable[[Hashable, Any, float], None]] = {}
        self._worker_threads = [threading.Thread(target=self._work, name=f"{node_name}_worker{index}", daemon=True)
                                for index in range(self._workers)]
        for worker in self._worker_threads:
            worker.start()
        processor = self._stage.processor
        segmenter = processor.segmenter
        working = f" at {segmenter.working_size_description()}" if isinstance(segmenter, OnnxSegmenter) else ""
        if processor.temporal:
            temporal = processor.config.temporal
            working += f", with up to {temporal.frames} earlier frames {temporal.interval_s:g} s apart"
        self.get_logger().info(
            f"segmenter {segmenter.name}{working} on "
            f"{', '.join(c.namespace for c in self._channels)} ({self.settings.input_transport}; queue "
            f"{self.settings.queue_size} frames, at most {self.settings.max_latency_s:g} s old; {self._workers} "
            f"worker{'s' if self._workers > 1 else ''} of {self._stage.processor.config.threads or 'auto'} "
            f"onnxruntime thread{'s' if self._stage.processor.config.threads != 1 else ''})")

    @staticmethod
    def _warm_up(processor: MaskProcessor) -> None:
        """Mask two blank frames before any camera's: onnxruntime's first runs of a session
        allocate and choose kernels (measured at 640x480 on a busy 2-core machine: 130-200 ms for
        each of the first four frames, 35 ms after), and a camera's first frames would wait
        behind them."""
        blank = np.zeros((480, 640, 3), np.uint8)
        for index in range(2):
            try:
                processor.process(blank, stream="warm-up", stamp_s=float(index))
            except CausticError:
                return  # a model that cannot take it fails on the first real frame, with its reason

    def _worker_mask_config(self, settings: MaskNodeSettings) -> MaskConfig:
        """The mask stage's configuration, with ``threads`` 0 resolved to the cores shared among
        the workers: onnxruntime's own choice is every core for each inference, and workers
        running side by side would then spin against each other (measured live: a busy stereo
        worker beside them slowed to half its speed)."""
        if settings.mask.threads or self._workers <= 1:
            return settings.mask
        return dataclasses.replace(settings.mask, threads=max(1, usable_cores() // self._workers))

    def _subscription_qos(self, topic: str) -> tuple[str, int, str]:
        """Reliability, depth and the deciding parameter for one image topic: the standard
        ``qos_overrides.<topic>.subscription.*`` parameters where given, else the node's."""
        prefix = f"qos_overrides.{topic}.subscription"
        reliability = self.declare_parameter(
            f"{prefix}.reliability", self.settings.qos_reliability,
            ParameterDescriptor(description=f"reliability of the {topic} subscription",
                                additional_constraints=f"one of: {', '.join(RELIABILITY_SETTINGS)}",
                                read_only=True)).value
        depth = self.declare_parameter(
            f"{prefix}.depth", self.settings.qos_depth,
            ParameterDescriptor(description=f"keep-last depth of the {topic} subscription", read_only=True)).value
        if reliability not in RELIABILITY_SETTINGS:
            msg = f"{prefix}.reliability must be one of {', '.join(RELIABILITY_SETTINGS)}, got {reliability!r}"
            raise ConfigError(msg)
        if not isinstance(depth, int) or isinstance(depth, bool) or not 1 <= depth <= 100:
            msg = f"{prefix}.depth must be an integer in [1, 100], got {depth!r}"
            raise ConfigError(msg)
        overridden = reliability != self.settings.qos_reliability
        return reliability, depth, f"{prefix}.reliability" if overridden else "qos_reliability"

    def _refresh_subscriptions(self) -> None:
        for channel in self._channels:
            if channel.input is not None:
                channel.input.refresh()

    # --- parameters ----------------------------------------------------------------------

    def _current_values(self, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        values = {spec.name: self.get_parameter(spec.name).value for spec in MASK_NODE_PARAMETERS}
        values.update(overrides or {})
        return values

    def _on_set_parameters(self, parameters: list[Any]) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters if p.name in {s.name for s in MASK_NODE_PARAMETERS}}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            settings = validate_mask_node_values(self._current_values(changes))
            processor = (self._stage.processor.reconfigured(self._worker_mask_config(settings))
                         if PROCESSOR_PARAMETERS & changes.keys() else self._stage.processor)
        except CausticError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.settings = settings
        self._queues.max_latency_s = settings.max_latency_s
        # One reference swap: the worker picks the new stage up with its next frame.
        self._stage = MaskStage(processor, compressed_mask=settings.publish_compressed_mask)
        if PROCESSOR_PARAMETERS & changes.keys():
            self.get_logger().info(f"mask stage reconfigured: {', '.join(sorted(changes))}")
        return SetParametersResult(successful=True)

    def _sync_publishers(self, stage: MaskStage) -> None:
        """Advertise exactly the outputs the stage has on (from the worker once running, so that
        a publisher is never destroyed while a frame is published on it)."""
        wanted = stage.outputs()
        with self._publishers_lock:
            for channel in self._channels:
                for name in [name for name in channel.publishers if name not in wanted]:
                    self.destroy_publisher(channel.publishers.pop(name))
                for name, kind in wanted.items():
                    if name not in channel.publishers:
                        channel.publishers[name] = self.create_publisher(
                            message_class(MESSAGE_TYPE_NAMES[kind]), f"{channel.name}/{name}", self._output_qos)

    # --- frames --------------------------------------------------------------------------

    def _on_image(self, channel: CameraChannel, msg: Any) -> None:
        now = time.monotonic()
        channel.stats.received(now)
        self._queues.put(channel.namespace, msg, now)

    def share_workers(self, key: Hashable, handler: Callable[[Hashable, Any, float], None], *, size: int,
                      max_latency_s: float, on_drop: Callable[[Hashable, str, float], None]) -> FrameQueues:
        """Let this node's workers run ``handler(key, item, queued_at)`` on what is queued under
        ``key``, before any frame to mask; returns the queues to put the items in.

        ``caustic-ros run`` queues the stereo pairs the masks complete here: the workers that
        masked a pair's frames run its stereo stages before they take the next frames, so that
        no more threads than cores compete, and frames that cannot be kept up with are dropped
        (as late) before any work went into them. One item of ``key`` at a time, in order.
        """
        self._queues.add_queue(key, size=size, max_latency_s=max_latency_s, on_drop=on_drop, first=True)
        self._handlers[key] = handler
        return self._queues

    def _work(self) -> None:
        by_namespace = {channel.namespace: channel for channel in self._channels}
        while True:
            item = self._queues.take(time.monotonic)
            if item is None:
                return
            handler = self._handlers.get(item.camera)
            if handler is not None:
                try:
                    handler(item.camera, item.message, item.received_at)
                finally:
                    self._queues.release(item.camera)
                continue
            channel = by_namespace[item.camera]
            try:
                self._process(channel, item.message, item.received_at)
            except Exception as exc:  # the worker must survive anything a frame can cause
                if self._stopping or not rclpy.ok(context=self.context):
                    return
                channel.stats.failed(time.monotonic(), f"{type(exc).__name__}: {exc}")
                self.get_logger().error(f"{channel.namespace}: unexpected error: {exc!r}",
                                        throttle_duration_sec=LOG_THROTTLE_S)
            finally:
                self._queues.release(item.camera)

    def _process(self, channel: CameraChannel, msg: Any, received_at: float) -> None:
        stage = self._stage
        try:
            image = decode_compressed(msg) if isinstance(msg, CompressedImage) else decode_image(msg)
            frame = Frame.from_header(channel.namespace, image, msg.header, encoding=getattr(msg, "encoding", ""))
            self._check_time(channel, frame.stamp_ns)
            result = stage.process(frame)
        except ImageEncodingError as exc:
            channel.stats.rejected(time.monotonic(), str(exc))
            self.get_logger().warning(f"{channel.namespace}: rejected frame: {exc}",
                                      throttle_duration_sec=LOG_THROTTLE_S)
            return
        except CausticError as exc:
            channel.stats.failed(time.monotonic(), str(exc))
            self.get_logger().error(f"{channel.namespace}: mask stage failed: {exc}",
                                    throttle_duration_sec=LOG_THROTTLE_S)
            return
        self._sync_publishers(stage)
        for output in result.outputs:
            channel.publishers[output.name].publish(output_message(output, RCLPY_TYPES))
        channel.stats.processed(time.monotonic(), time.monotonic() - received_at)
        for listener in self.result_listeners:
            listener(frame, result.value, received_at)

    def _check_time(self, channel: CameraChannel, stamp_ns: int) -> None:
        """Warn once per jump back of a camera's stamps; the stage restarts a video model's history itself."""
        previous, channel.last_stamp_ns = channel.last_stamp_ns, stamp_ns
        if previous is None or stamp_ns >= previous:
            return
        channel.time_jumps += 1
        text = (f"time jumped back by {(previous - stamp_ns) * 1e-9:.3f} s (stamp {stamp_ns * 1e-9:.3f} s after "
                f"{previous * 1e-9:.3f} s): a bag played again or a simulator reset; going on")
        channel.stats.notice(time.monotonic(), text)
        self.get_logger().warning(f"{channel.namespace}: {text}")

    # --- diagnostics ---------------------------------------------------------------------

    def diagnostic_statuses(self) -> list[DiagnosticStatus]:
        now = time.monotonic()
        statuses = []
        for channel in sorted(self._channels, key=lambda c: c.namespace):
            snap = channel.stats.snapshot(now)
            processor = self._stage.processor
            history = processor.history(channel.namespace) if processor.temporal else None
            subscription = channel.input
            assert subscription is not None
            decision = subscription.decision
            values = {
                "rate_hz": f"{snap.rate_hz:.2f}",
                "latency_mean_ms": f"{snap.latency_mean_ms:.1f}",
                "latency_median_ms": f"{snap.latency_median_ms:.1f}",
                "latency_p95_ms": f"{snap.latency_p95_ms:.1f}",
                "latency_max_ms": f"{snap.latency_max_ms:.1f}",
                "frames_received": str(snap.received),
                "frames_processed": str(snap.processed),
                "frames_dropped": str(snap.dropped),
                "frames_dropped_late": str(snap.dropped_late),
                "frames_dropped_overflow": str(snap.dropped_by_reason.get(OVERFLOW, 0)),
                "frames_rejected": str(snap.rejected),
                "frames_failed": str(snap.failed),
                "frames_waiting": str(self._queues.pending(channel.namespace)),
                "window_s": f"{channel.stats.window_s:g}",
                "image_topic": subscription.topic,
                "qos": subscription.describe(),
                "publishers": str(len(decision.offered)),
                "incompatible_publishers": str(decision.incompatible),
                "segmenter": processor.segmenter.name,
                "temporal_reference_frames": str(history.depth if history is not None else 0),
                "temporal_resets": str(history.resets if history is not None else 0),
                "time_jumps": str(channel.time_jumps),
                "last_error": snap.last_error,
            }
            level, message = snap.level, snap.summary
            if decision.incompatible and level in (LEVEL_OK, LEVEL_STALE):  # the likelier reason for no frames
                level = LEVEL_WARN
                message = f"{decision.incompatible} publisher(s) offer QoS incompatible with {decision.reliability}"
            statuses.append(DiagnosticStatus(
                level=bytes([level]), name=f"{self.get_name()}: {channel.namespace}",
                message=message, hardware_id=channel.namespace,
                values=[KeyValue(key=k, value=v) for k, v in values.items()]))
        return statuses

    def _publish_diagnostics(self) -> None:
        array = DiagnosticArray(status=self.diagnostic_statuses())
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(array)

    def destroy_node(self) -> None:
        self._stopping = True
        self._queues.close()
        for worker in self._worker_threads:
            if worker.is_alive():
                worker.join(timeout=10.0)
        super().destroy_node()


def usable_cores() -> int:
    """Cores this process may run on (a container's CPU set, not the host's count)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def main(args: list[str] | None = None) -> int:
    """``caustic_mask_node [--ros-args ...]``; returns the process exit status."""
    return run_node(CausticMaskNode, NODE_NAME, usage, args)


if __name__ == "__main__":
    sys.exit(main())
