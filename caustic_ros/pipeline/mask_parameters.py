"""The ``caustic_mask_node`` parameters: names, defaults, ranges and validation (no rclpy).

The node declares every entry of :data:`MASK_NODE_PARAMETERS` with a
``ParameterDescriptor`` built from it and validates changes with
:func:`validate_mask_node_values`, so that a parameter file, ``--ros-args -p`` and a
runtime ``set_parameters`` call are all checked by the same code.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from caustic_ros.errors import ConfigError
from caustic_ros.pipeline.mask_processor import MaskConfig
from caustic_ros.pipeline.parameter_table import MASK_STAGE_PARAMETERS, ParameterSpec, check_values

INPUT_TRANSPORTS = ("raw", "compressed")
#: ``auto`` subscribes with what the topic's publishers offer, as rosbag2's recorder does.
QOS_RELIABILITIES = ("auto", "reliable", "best_effort")

#: The cameras a node takes without a ``cameras`` parameter: one stereo rig.
CAMERAS_DEFAULT = ("/stereo/left", "/stereo/right")

#: The node's own parameters, next to the mask stage's.
NODE_ONLY_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("cameras", list(CAMERAS_DEFAULT),
                  "camera namespaces; each gets <cam>/image_raw in and <cam>/caustic_mask out; a relative name "
                  "(front) resolves under the node's namespace", read_only=True),
    ParameterSpec("input_transport", "raw", "raw: <cam>/image_raw (sensor_msgs/Image); compressed: "
                  "<cam>/image_raw/compressed (sensor_msgs/CompressedImage, jpeg/png)",
                  choices=INPUT_TRANSPORTS, read_only=True),
    ParameterSpec("publish_compressed_mask", False, "also publish <cam>/caustic_mask/compressed "
                  "(sensor_msgs/CompressedImage, png) as image_transport would, for links with little bandwidth"),
    ParameterSpec("qos_reliability", "auto", "image subscription reliability: auto matches what each topic's "
                  "publishers offer (reliable if all are, else best effort) and follows them as they come and go; "
                  "reliable or best_effort force it (a per-topic qos_overrides.<topic>.subscription.reliability "
                  "wins over both)", choices=QOS_RELIABILITIES, read_only=True),
    ParameterSpec("qos_depth", 10, "keep-last depth of image subscriptions and mask publishers (a second of a "
                  "10 Hz camera: frames the node takes late are dropped and counted, where frames pushed out of a "
                  "shallower DDS history would be lost unseen)", 1, 100,
                  read_only=True),
    ParameterSpec("queue_size", 8, "frames waiting per camera for the mask stage; when full the oldest is "
                  "dropped (1 = only the newest frame is kept)", 1, 100, read_only=True),
    ParameterSpec("max_latency_s", 0.5, "a frame that has waited longer than this for the mask stage is dropped "
                  "and counted, so that masks stay current when the stage falls behind", 0.01, 60.0),
    ParameterSpec("workers", 0, "threads that mask frames, each camera's frames one at a time and in order, "
                  "different cameras side by side; 0 = one per camera, at most the cores the process may use "
                  "(with threads 0, each inference then gets the cores shared among the workers)", 0, 64,
                  read_only=True),
    ParameterSpec("diagnostics_period", 1.0, "seconds between /diagnostics messages", 0.1, 60.0, read_only=True),
)

MASK_NODE_PARAMETERS: tuple[ParameterSpec, ...] = NODE_ONLY_PARAMETERS + MASK_STAGE_PARAMETERS

PARAMETERS_BY_NAME = {spec.name: spec for spec in MASK_NODE_PARAMETERS}
#: Parameters whose change needs a new processor.
PROCESSOR_PARAMETERS = frozenset(spec.name for spec in MASK_STAGE_PARAMETERS)


@dataclasses.dataclass(frozen=True)
class MaskNodeSettings:
    """Validated values of every :data:`MASK_NODE_PARAMETERS` entry."""

    cameras: tuple[str, ...]
    input_transport: str
    publish_compressed_mask: bool
    qos_reliability: str
    qos_depth: int
    queue_size: int
    max_latency_s: float
    workers: int
    diagnostics_period: float
    mask: MaskConfig


def validate_mask_node_values(values: dict[str, Any]) -> MaskNodeSettings:
    """Check a complete set of parameter values and build the settings.

    Args:
        values: parameter name -> value for every entry of :data:`MASK_NODE_PARAMETERS`.

    Raises:
        ConfigError: the first value out of range, not among the choices, or of the
            wrong kind, in the words of :meth:`ParameterSpec.check`.
    """
    node = check_values(NODE_ONLY_PARAMETERS, values)
    cameras = tuple(node["cameras"])
    bad = [camera for camera in cameras if not is_camera_name(camera)]
    if not cameras or bad:
        msg = (f"cameras must be camera namespaces like /stereo/left (absolute) or front (relative to the "
               f"node's namespace), got {list(cameras)}")
        raise ConfigError(msg)
    if len(set(cameras)) != len(cameras):
        msg = f"cameras lists a namespace twice: {list(cameras)}"
        raise ConfigError(msg)
    mask = MaskConfig.from_parameters(check_values(MASK_STAGE_PARAMETERS, values))
    mask.validate()
    return MaskNodeSettings(**(node | {"cameras": cameras}), mask=mask)


def is_camera_name(name: str) -> bool:
    """A ROS namespace: absolute (``/stereo/left``) or relative (``front``, ``~/cam``), no empty tokens.

    Tokens follow ROS naming (letters, digits, underscores, not starting with a digit).
    """
    body = name[1:] if name.startswith("/") else name.removeprefix("~/") if name.startswith("~/") else name
    tokens = body.split("/")
    return bool(body) and all(token and (token[0].isalpha() or token[0] == "_")
                              and all(c.isascii() and (c.isalnum() or c == "_") for c in token) for token in tokens)


def default_values() -> dict[str, Any]:
    return {spec.name: spec.default for spec in MASK_NODE_PARAMETERS}
