"""``caustic_mask_node``: caustic masks for every configured camera, live (paper Sec. 3.1).

Per camera namespace ``<cam>`` it subscribes ``<cam>/image_raw`` (or
``<cam>/image_raw/compressed``) and publishes ``<cam>/caustic_mask`` (mono8, 255 =
caustic, the source's header and size) and optionally ``<cam>/caustic_probability``.
The node only converts messages and drives :class:`MaskProcessor`, the same mask stage
the offline replay uses.

Frames are never queued behind a slow model: the subscription keeps the newest message
per camera and counts the ones it replaces as dropped; a worker thread segments the
newest frame of each camera in turn. Undecodable input is logged (throttled), counted
as rejected in ``/diagnostics`` and skipped.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage, Image

from caustic_ros.core.segmentation import OnnxSegmenter
from caustic_ros.errors import CausticError, ConfigError, ImageEncodingError
from caustic_ros.io.image_codec import ImageFields, decode_compressed, decode_image, encode_image
from caustic_ros.nodes.dds_profile import apply_fastdds_profile
from caustic_ros.nodes.frame_stats import FrameStats
from caustic_ros.pipeline.mask_parameters import (
    MASK_NODE_PARAMETERS,
    PROCESSOR_PARAMETERS,
    MaskNodeSettings,
    ParameterSpec,
    validate_mask_node_values,
)
from caustic_ros.pipeline.mask_processor import MaskProcessor

NODE_NAME = "caustic_mask_node"
#: Seconds between two log lines about the same kind of bad input.
LOG_THROTTLE_S = 5.0


def descriptor_for(spec: ParameterSpec) -> ParameterDescriptor:
    """A ``ParameterDescriptor`` with the spec's description, range and read-only flag."""
    descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.choices:
        descriptor.additional_constraints = f"one of: {', '.join(spec.choices)}"
    if spec.low is not None and spec.high is not None:
        if isinstance(spec.default, float):
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                                  to_value=float(spec.high), step=0.0)]
        else:
            descriptor.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return descriptor


def image_message(fields: ImageFields, header: Any) -> Image:
    msg = Image(height=fields.height, width=fields.width, encoding=fields.encoding,
                is_bigendian=fields.is_bigendian, step=fields.step)
    msg.header = header
    msg.data = fields.data
    return msg


@dataclasses.dataclass
class CameraChannel:
    """One camera's topics, its newest unprocessed frame and its counters."""

    namespace: str
    mask_publisher: Any
    probability_publisher: Any
    stats: FrameStats
    pending: Any = None  # (message, receive time) or None
    subscription: Any = None


class CausticMaskNode(Node):
    """Subscribes camera images, publishes caustic masks and ``/diagnostics``."""

    def __init__(self, *, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        for spec in MASK_NODE_PARAMETERS:
            self.declare_parameter(spec.name, spec.default, descriptor_for(spec))
        self.settings = validate_mask_node_values(self._current_values())
        self._processor = MaskProcessor(self.settings.mask)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        compressed = self.settings.input_transport == "compressed"
        reliability = ReliabilityPolicy.RELIABLE if self.settings.qos_reliability == "reliable" \
            else ReliabilityPolicy.BEST_EFFORT
        input_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.settings.qos_depth,
                               reliability=reliability)
        output_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.settings.qos_depth,
                                reliability=ReliabilityPolicy.RELIABLE)
        self._wake = threading.Condition()
        self._stopping = False
        self._channels: list[CameraChannel] = []
        for namespace in self.settings.cameras:
            channel = CameraChannel(
                namespace=namespace,
                mask_publisher=self.create_publisher(Image, f"{namespace}/caustic_mask", output_qos),
                probability_publisher=self.create_publisher(Image, f"{namespace}/caustic_probability", output_qos),
                stats=FrameStats(),
            )
            topic = f"{namespace}/image_raw/compressed" if compressed else f"{namespace}/image_raw"
            channel.subscription = self.create_subscription(
                CompressedImage if compressed else Image, topic,
                lambda msg, ch=channel: self._on_image(ch, msg), input_qos)
            self._channels.append(channel)
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diagnostics_timer = self.create_timer(self.settings.diagnostics_period, self._publish_diagnostics)
        self._worker = threading.Thread(target=self._work, name=f"{node_name}_worker", daemon=True)
        self._worker.start()
        segmenter = self._processor.segmenter
        working = f" at {segmenter.working_size_description()}" if isinstance(segmenter, OnnxSegmenter) else ""
        if self._processor.temporal:
            temporal = self._processor.config.temporal
            working += f", with up to {temporal.frames} earlier frames {temporal.interval_s:g} s apart"
        self.get_logger().info(
            f"segmenter {self._processor.segmenter.name}{working} on {', '.join(self.settings.cameras)} "
            f"({self.settings.input_transport}, {self.settings.qos_reliability} depth {self.settings.qos_depth})")

    # --- parameters ----------------------------------------------------------------------

    def _current_values(self, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        values = {spec.name: self.get_parameter(spec.name).value for spec in MASK_NODE_PARAMETERS}
        values.update(overrides or {})
        return values

    def _on_set_parameters(self, parameters: list[Any]) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters}
        try:
            settings = validate_mask_node_values(self._current_values(changes))
            processor = MaskProcessor(settings.mask) if PROCESSOR_PARAMETERS & changes.keys() else None
        except CausticError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.settings = settings
        if processor is not None:
            self._processor = processor  # one reference swap: the worker picks it up on its next frame
            self.get_logger().info(f"mask stage reconfigured: {', '.join(sorted(changes))}")
        return SetParametersResult(successful=True)

    # --- frames --------------------------------------------------------------------------

    def _on_image(self, channel: CameraChannel, msg: Any) -> None:
        now = time.monotonic()
        channel.stats.received(now)
        with self._wake:
            if channel.pending is not None:
                channel.stats.dropped(now)
            channel.pending = (msg, now)
            self._wake.notify()

    def _next_frame(self) -> tuple[CameraChannel, Any, float] | None:
        """Block until some camera has a frame; take cameras in turn so none starves."""
        with self._wake:
            while not self._stopping:
                for channel in self._channels:
                    if channel.pending is not None:
                        msg, received_at = channel.pending
                        channel.pending = None
                        # Rotate so that the next search starts after this camera.
                        index = self._channels.index(channel)
                        self._channels = self._channels[index + 1:] + self._channels[:index + 1]
                        return channel, msg, received_at
                self._wake.wait(timeout=0.5)
        return None

    def _work(self) -> None:
        while True:
            item = self._next_frame()
            if item is None:
                return
            try:
                self._process(*item)
            except Exception as exc:  # the worker must survive anything a frame can cause
                if self._stopping or not rclpy.ok(context=self.context):
                    return
                item[0].stats.failed(time.monotonic(), f"{type(exc).__name__}: {exc}")
                self.get_logger().error(f"{item[0].namespace}: unexpected error: {exc!r}",
                                        throttle_duration_sec=LOG_THROTTLE_S)

    def _process(self, channel: CameraChannel, msg: Any, received_at: float) -> None:
        try:
            image = decode_compressed(msg) if isinstance(msg, CompressedImage) else decode_image(msg)
        except ImageEncodingError as exc:
            channel.stats.rejected(time.monotonic(), str(exc))
            self.get_logger().warning(f"{channel.namespace}: rejected frame: {exc}",
                                      throttle_duration_sec=LOG_THROTTLE_S)
            return
        processor = self._processor
        stamp = msg.header.stamp
        try:
            result = processor.process(image, stream=channel.namespace, stamp_s=stamp.sec + 1e-9 * stamp.nanosec)
        except CausticError as exc:
            channel.stats.failed(time.monotonic(), str(exc))
            self.get_logger().error(f"{channel.namespace}: mask stage failed: {exc}",
                                    throttle_duration_sec=LOG_THROTTLE_S)
            return
        channel.mask_publisher.publish(image_message(encode_image(result.mask, "mono8"), msg.header))
        if result.probability is not None:
            channel.probability_publisher.publish(
                image_message(encode_image(result.probability, "mono8"), msg.header))
        channel.stats.processed(time.monotonic(), time.monotonic() - received_at)

    # --- diagnostics ---------------------------------------------------------------------

    def diagnostic_statuses(self) -> list[DiagnosticStatus]:
        now = time.monotonic()
        statuses = []
        for channel in sorted(self._channels, key=lambda c: c.namespace):
            snap = channel.stats.snapshot(now)
            history = self._processor.history(channel.namespace) if self._processor.temporal else None
            values = {
                "rate_hz": f"{snap.rate_hz:.2f}",
                "latency_mean_ms": f"{snap.latency_mean_ms:.1f}",
                "latency_max_ms": f"{snap.latency_max_ms:.1f}",
                "frames_received": str(snap.received),
                "frames_processed": str(snap.processed),
                "frames_dropped": str(snap.dropped),
                "frames_rejected": str(snap.rejected),
                "frames_failed": str(snap.failed),
                "window_s": f"{channel.stats.window_s:g}",
                "segmenter": self._processor.segmenter.name,
                "temporal_reference_frames": str(history.depth if history is not None else 0),
                "temporal_resets": str(history.resets if history is not None else 0),
                "last_error": snap.last_error,
            }
            statuses.append(DiagnosticStatus(
                level=bytes([snap.level]), name=f"{self.get_name()}: {channel.namespace}",
                message=snap.summary, hardware_id=channel.namespace,
                values=[KeyValue(key=k, value=v) for k, v in values.items()]))
        return statuses

    def _publish_diagnostics(self) -> None:
        array = DiagnosticArray(status=self.diagnostic_statuses())
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(array)

    def destroy_node(self) -> None:
        with self._wake:
            self._stopping = True
            self._wake.notify_all()
        if self._worker.is_alive():
            self._worker.join(timeout=10.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``caustic_mask_node [--ros-args ...]``; returns the process exit status."""
    try:
        profile = apply_fastdds_profile()
    except ConfigError as exc:
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
        return 1
    rclpy.init(args=args)
    node = None
    try:
        node = CausticMaskNode()
        if profile is not None:
            node.get_logger().info(f"Fast DDS profile {profile}")
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except CausticError as exc:
        # Startup configuration errors: one clear line, non-zero exit.
        rclpy.logging.get_logger(NODE_NAME).fatal(str(exc))
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
