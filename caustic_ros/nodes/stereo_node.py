"""``caustic_feature_node`` and ``caustic_odometry_node``: the stereo stages, live.

``caustic_feature_node`` subscribes each camera of a rig (``<cam>/image_raw`` or
``.../compressed``, ``<cam>/caustic_mask`` from ``caustic_mask_node``, ``<cam>/camera_info``),
joins each image with its mask by header stamp, pairs left and right frames with the
package's approximate-time synchronizer and runs the features stage: ``<rig>/features``
(``sensor_msgs/PointCloud``, VINS-Fusion's layout, reliable) and optionally
``<rig>/features_image``. With ``stages`` features and odometry (as ``caustic-ros run`` builds
it, fed the masks in process) it also runs the odometry.

``caustic_odometry_node`` subscribes ``<rig>/features`` and the two ``camera_info`` and
publishes ``<rig>/odometry`` (``nav_msgs/Odometry``) and ``<rig>/path``; where tf2 is
importable it also broadcasts ``odom_frame`` -> the camera's optical frame.

Both drive the same stage objects the replay does; frames wait in a short queue for one
worker thread, so the executor never blocks on the stages.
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
from caustic_ros.nodes.node_main import run_node
from caustic_ros.nodes.frame_queue import LATE, FrameQueues
from caustic_ros.nodes.frame_stats import LEVEL_OK, LEVEL_STALE, LEVEL_WARN, FrameStats
from caustic_ros.nodes.messages import RCLPY_TYPES, message_class
from caustic_ros.nodes.parameters import declare_parameter_table
from caustic_ros.nodes.qos_matching import AdaptiveSubscription
from caustic_ros.pipeline.feature_stage import stereo_points_from_cloud
from caustic_ros.pipeline.mask_processor import MaskResult
from caustic_ros.pipeline.odometry_stage import OdometryStage
from caustic_ros.pipeline.output_messages import MESSAGE_TYPE_NAMES, output_message
from caustic_ros.pipeline.stage import BGR8_IMAGE, Frame, Output
from caustic_ros.pipeline.stage_registry import stereo_stage_factory
from caustic_ros.pipeline.stereo_parameters import STEREO_NODE_PARAMETERS, stereo_settings
from caustic_ros.pipeline.stereo_runner import CameraPair, StereoRunner

FEATURE_NODE_NAME = "caustic_feature_node"
CORRECTOR_NODE_NAME = "caustic_corrector_node"
ODOMETRY_NODE_NAME = "caustic_odometry_node"
LOG_THROTTLE_S = 5.0
QOS_REFRESH_S = 0.5
#: Frames that arrive before their camera's first camera_info are held for it (a driver
#: publishes the two together, but DDS delivers each topic on its own and the image may come
#: first): at most this many per queue, and only this long after the first of them; a
#: driver that sends no camera_info at all gets its frames failed with the reason after that.
HELD_BEFORE_INFO = 8
FIRST_INFO_WAIT_S = 2.0
#: Images and masks of one camera waiting for each other, by stamp.
JOIN_DEPTH = 30


def _reliable(depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class _StereoNodeBase(Node):
    """Parameters, the rig's names, calibrations, the output publishers and the worker."""

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.settings = stereo_settings(declare_parameter_table(self, STEREO_NODE_PARAMETERS))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        left = self.resolve_topic_name(self.settings.left_camera, only_expand=True)
        right = self.resolve_topic_name(self.settings.right_camera, only_expand=True)
        pair = CameraPair.of(left, right)
        if self.settings.rig_namespace:
            pair = CameraPair(left, right, self.resolve_topic_name(self.settings.rig_namespace, only_expand=True))
        self.pair = pair
        self.names = {left: self.settings.left_camera, right: self.settings.right_camera}
        self.camera_models: dict[str, Any] = {}
        #: Queue key -> (frame, received) held until the cameras it needs have a camera_info.
        self._held: dict[str, collections.deque[Any]] = {}
        self._held_cameras: dict[str, tuple[str, ...]] = {}
        self._held_since: dict[str, float] = {}
        self._held_lock = threading.Lock()
        self.stats = FrameStats()
        self._output_publishers: dict[str, Any] = {}
        self._info_inputs = [
            AdaptiveSubscription(self, CameraInfo, f"{name}/camera_info",
                                 lambda msg, camera=camera: self._on_camera_info(camera, msg),
                                 requested=self.settings.qos_reliability, depth=self.settings.qos_depth,
                                 label=camera)
            for camera, name in self.names.items()]
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._stopping = False
        self._worker: threading.Thread | None = None
        self._last_error = ""

    def _start_worker(self, queues: FrameQueues, handle: Any) -> None:
        self._queues = queues

        def work() -> None:
            while True:
                item = queues.take(time.monotonic)
                if item is None:
                    return
                try:
                    handle(item.camera, item.message, item.received_at)
                except Exception as exc:  # the worker must survive anything a frame can cause
                    if self._stopping or not rclpy.ok(context=self.context):
                        return
                    self._fail(f"unexpected error: {exc!r}")

        self._worker = threading.Thread(target=work, name=f"{self.get_name()}_worker", daemon=True)
        self._worker.start()

    def _on_set_parameters(self, parameters: list[Any]) -> SetParametersResult:
        values = {spec.name: self.get_parameter(spec.name).value for spec in STEREO_NODE_PARAMETERS}
        values.update({p.name: p.value for p in parameters if p.name in values})
        try:
            settings = stereo_settings(values)
        except CausticError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.settings = settings
        if hasattr(self, "_queues"):
            self._queues.max_latency_s = settings.max_latency_s
        return SetParametersResult(successful=True)

    def _on_camera_info(self, camera: str, msg: CameraInfo) -> None:
        try:
            self.camera_models[camera] = camera_model_from_camera_info(msg)
        except GeometryError as exc:
            self._reject(f"{camera}/camera_info: {exc}")
            return
        with self._held_lock:
            ready = [key for key, cameras in self._held_cameras.items()
                     if key in self._held and all(c in self.camera_models for c in cameras)]
            released = [(key, self._held.pop(key)) for key in ready]
        for key, frames in released:
            for item in frames:
                self._queues.put(key, item, time.monotonic())

    def _held_for_calibration(self, key: str, item: Any, cameras: Sequence[str]) -> bool:
        """Hold ``item`` (worker thread) while one of ``cameras`` has had no camera_info yet.

        Returns False once they all have one, and from :data:`FIRST_INFO_WAIT_S` after the first
        held frame on (a driver without camera_info: the frames then fail with the reason).
        """
        now = time.monotonic()
        with self._held_lock:
            if all(camera in self.camera_models for camera in cameras):
                return False
            since = self._held_since.setdefault(key, now)
            if now - since > FIRST_INFO_WAIT_S:
                timed_out = self._held.pop(key, None)
            else:
                held = self._held.setdefault(key, collections.deque())
                self._held_cameras[key] = tuple(cameras)
                held.append(item)
                while len(held) > HELD_BEFORE_INFO:
                    held.popleft()
                    self.stats.dropped(now)
                return True
        for earlier in timed_out or ():
            self._queues.put(key, earlier, now)
        return False

    def _refresh(self, inputs: Sequence[AdaptiveSubscription]) -> None:
        for subscription in inputs:
            subscription.refresh()

    def _publish(self, outputs: Sequence[Output]) -> None:
        for output in outputs:
            publisher = self._output_publishers.get(output.topic)
            if publisher is None:
                publisher = self.create_publisher(message_class(MESSAGE_TYPE_NAMES[output.kind]), output.topic,
                                                  _reliable(self.settings.qos_depth))
                self._output_publishers[output.topic] = publisher
            publisher.publish(output_message(output, RCLPY_TYPES))

    def _reject(self, reason: str) -> None:
        self.stats.rejected(time.monotonic(), reason)
        self.get_logger().warning(f"rejected input: {reason}", throttle_duration_sec=LOG_THROTTLE_S)

    def _fail(self, reason: str) -> None:
        self.stats.failed(time.monotonic(), reason)
        self.get_logger().error(reason, throttle_duration_sec=LOG_THROTTLE_S)

    def _status(self, values: dict[str, str]) -> DiagnosticStatus:
        snap = self.stats.snapshot(time.monotonic())
        level = snap.level
        if self.camera_models.keys() < {self.pair.left, self.pair.right} and level in (LEVEL_OK, LEVEL_STALE):
            level, summary = LEVEL_WARN, "no camera_info yet for " + ", ".join(
                camera for camera in (self.pair.left, self.pair.right) if camera not in self.camera_models)
        else:
            summary = snap.summary
        common = {"rate_hz": f"{snap.rate_hz:.2f}", "latency_mean_ms": f"{snap.latency_mean_ms:.1f}",
                  "latency_p95_ms": f"{snap.latency_p95_ms:.1f}", "inputs_received": str(snap.received),
                  "inputs_processed": str(snap.processed), "inputs_dropped": str(snap.dropped),
                  "inputs_rejected": str(snap.rejected), "inputs_failed": str(snap.failed),
                  "calibrated": str(self.camera_models.keys() >= {self.pair.left, self.pair.right}).lower(),
                  "last_error": snap.last_error}
        return DiagnosticStatus(level=bytes([level]),
                                name=f"{self.get_name()}: {self.pair.namespace or '/'}", message=summary,
                                hardware_id=self.pair.namespace or "/",
                                values=[KeyValue(key=k, value=v) for k, v in (common | values).items()])

    def destroy_node(self) -> None:
        self._stopping = True
        if hasattr(self, "_queues"):
            self._queues.close()
        if self._worker is not None and self._worker.is_alive():
            self._worker.join(timeout=10.0)
        super().destroy_node()


class CausticStereoNode(_StereoNodeBase):
    """The features stage (with ``stages``: also the odometry and the correction) on a stereo rig.

    Args:
        stages: stereo stages in pipeline order, e.g. ``("features",)``,
            ``("features", "odometry", "correct")`` or ``("correct",)`` (the corrector node).
        masks_from_topics: subscribe ``<cam>/caustic_mask`` (a standalone node); False: the
            masks come in process through :meth:`offer` (``caustic-ros run``).
    """

    def __init__(self, *, node_name: str = FEATURE_NODE_NAME, stages: Sequence[str] = ("features",),
                 masks_from_topics: bool = True, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        settings = self.settings

        stage_factory = stereo_stage_factory(stages, features=settings.features, odometry=settings.odometry,
                                             odom_frame=settings.odom_frame, correction=settings.correction,
                                             schedule=settings.schedule)
        if stage_factory is None:
            msg = f"a stereo node needs features, odometry or correct among its stages, got {', '.join(stages)}"
            raise ConfigError(msg)
        self.runner = StereoRunner([self.pair], stage_factory, queue_size=settings.sync_queue_size,
                                   slop_s=settings.sync_slop_s)
        self._images: dict[str, dict[int, Any]] = {camera: {} for camera in self.names}
        self._masks: dict[str, dict[int, Any]] = {camera: {} for camera in self.names}
        self._join_lock = threading.Lock()
        self._inputs: list[AdaptiveSubscription] = list(self._info_inputs)
        if masks_from_topics:
            compressed = settings.input_transport == "compressed"
            for camera, name in self.names.items():
                topic = f"{name}/image_raw/compressed" if compressed else f"{name}/image_raw"
                self._inputs.append(AdaptiveSubscription(
                    self, CompressedImage if compressed else Image, topic,
                    lambda msg, cam=camera: self._on_input(cam, self._images, self._masks, msg),
                    requested=settings.qos_reliability, depth=settings.qos_depth, label=camera))
                self.create_subscription(Image, f"{name}/caustic_mask",
                                         lambda msg, cam=camera: self._on_input(cam, self._masks, self._images, msg),
                                         _reliable(settings.qos_depth))
        self._qos_timer = self.create_timer(QOS_REFRESH_S, lambda: self._refresh(self._inputs))
        self._diagnostics_timer = self.create_timer(1.0, self._publish_diagnostics)
        self._start_worker(FrameQueues(list(self.names), size=settings.queue_size * 2,
                                       max_latency_s=settings.max_latency_s,
                                       on_drop=lambda camera, reason, now: self.stats.dropped(now, late=reason == LATE)),
                           self._process)
        topics = sorted({f"{rig.namespace}/{name}" for rig, name in self.runner.outputs()})
        self.get_logger().info(f"{' + '.join(stages)} on {self.pair.left} + {self.pair.right} -> "
                               f"{', '.join(topics)}" + ("" if masks_from_topics else " (masks in process)"))

    def offer(self, frame: Frame, mask: MaskResult) -> None:
        """Hand over a masked frame in process (``caustic-ros run``: no round trip over topics)."""
        if frame.camera in self.names:
            self.stats.received(time.monotonic())
            self._queues.put(frame.camera, (frame, mask), time.monotonic())

    def _on_input(self, camera: str, mine: dict[str, dict[int, Any]], other: dict[str, dict[int, Any]],
                  msg: Any) -> None:
        """An image or a mask arrived; once both of one stamp are there, queue the frame."""
        stamp = _stamp_ns(msg.header)
        with self._join_lock:
            partner = other[camera].pop(stamp, None)
            if partner is None:
                mine[camera][stamp] = msg
                for waiting in (mine[camera], other[camera]):
                    while len(waiting) > JOIN_DEPTH:
                        del waiting[min(waiting)]
                return
        image, mask = (msg, partner) if mine is self._images else (partner, msg)
        self.stats.received(time.monotonic())
        self._queues.put(camera, (image, mask), time.monotonic())

    def _process(self, camera: str, item: Any, received_at: float) -> None:
        first, second = item
        if not (isinstance(first, Frame) and first.camera_model is not None) \
                and self._held_for_calibration(camera, item, (camera,)):
            return
        if isinstance(first, Frame):
            frame, mask = first, second
        else:
            try:
                image = decode_compressed(first) if isinstance(first, CompressedImage) else decode_image(first)
                mask_array = decode_image(second)
            except ImageEncodingError as exc:
                self._reject(f"{camera}: {exc}")
                return
            frame = Frame.from_header(camera, image, first.header, encoding=getattr(first, "encoding", ""))
            mask = MaskResult(mask=mask_array, probability=None, seconds=0.0)
        if frame.camera_model is None and camera in self.camera_models:
            frame = dataclasses.replace(frame, camera_model=self.camera_models[camera])
        failed_before = self.runner.counts.failed[self.pair.namespace]
        done = self.runner.offer(frame, {"masks": mask})
        if self.runner.counts.failed[self.pair.namespace] > failed_before:
            self._fail(self.runner.counts.last_error.get(self.pair.namespace, ""))
            return
        if done is None:
            return
        outputs = list(done.outputs)
        if self.settings.publish_features_image and "features" in done.results:
            features = done.results["features"].value
            picture = draw_features(done.pair.left.image, features.left_uv, matched=np.isfinite(features.right_uv[:, 0]))
            outputs.append(Output(self.pair.namespace, "features_image", BGR8_IMAGE, picture, done.pair.stamp_ns,
                                  done.pair.left.frame_id))
        self._publish(outputs)
        self.stats.processed(time.monotonic(), time.monotonic() - received_at)

    def _publish_diagnostics(self) -> None:
        values = {"pairs": str(self.runner.counts.pairs[self.pair.namespace]),
                  "pairs_failed": str(self.runner.counts.failed[self.pair.namespace]),
                  "frames_unpaired": str(self.runner.unpaired(self.pair))}
        for stage in self.runner.stages(self.pair):
            for key, value in stage.summary().items():
                values[f"{stage.name}.{key}"] = "" if value is None else (f"{value:.3f}" if isinstance(value, float)
                                                                          else str(value))
        array = DiagnosticArray(status=[self._status(values)])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(array)


class CausticOdometryNode(_StereoNodeBase):
    """Stereo odometry on ``<rig>/features`` messages (from ``caustic_feature_node``)."""

    def __init__(self, *, node_name: str = ODOMETRY_NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        settings = self.settings
        self.stage = OdometryStage(self.pair.namespace, settings.odometry, odom_frame=settings.odom_frame)
        self.create_subscription(PointCloud, f"{self.pair.namespace}/features", self._on_features,
                                 _reliable(max(10, settings.qos_depth)))
        self._qos_timer = self.create_timer(QOS_REFRESH_S, lambda: self._refresh(self._info_inputs))
        self._diagnostics_timer = self.create_timer(1.0, self._publish_diagnostics)
        self._tf = _tf_broadcaster(self)
        self._start_worker(FrameQueues(["features"], size=settings.queue_size, max_latency_s=settings.max_latency_s,
                                       on_drop=lambda camera, reason, now: self.stats.dropped(now, late=reason == LATE)),
                           self._process)
        self.get_logger().info(f"odometry on {self.pair.namespace}/features -> {self.pair.namespace}/odometry"
                               + ("" if self._tf else " (tf2 not importable: no odom -> camera transform)"))

    def _on_features(self, msg: PointCloud) -> None:
        self.stats.received(time.monotonic())
        self._queues.put("features", msg, time.monotonic())

    def _process(self, key: str, msg: PointCloud, received_at: float) -> None:
        if self._held_for_calibration(key, msg, (self.pair.left, self.pair.right)):
            return
        try:
            ids, left_uv, right_uv = stereo_points_from_cloud(msg)
            result = self.stage.update(_stamp_ns(msg.header), msg.header.frame_id, ids, left_uv, right_uv,
                                       (self.pair.left, self.camera_models.get(self.pair.left)),
                                       (self.pair.right, self.camera_models.get(self.pair.right)))
        except GeometryError as exc:
            self._reject(str(exc))
            return
        self._publish(result.outputs)
        if self._tf is not None:
            self._broadcast(result.outputs[0])
        self.stats.processed(time.monotonic(), time.monotonic() - received_at)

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
        values = {f"odometry.{k}": "" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))
                  for k, v in self.stage.summary().items()}
        values["odometry.state"] = self.stage.counts.last_state
        values["odometry.failure"] = self.stage.counts.last_failure
        array = DiagnosticArray(status=[self._status(values)])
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

