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
from caustic_ros.core.segmentation import DEFAULT_INFERENCE_LONG_SIDE
from caustic_ros.core.temporal import TemporalConfig
from caustic_ros.pipeline.mask_processor import MaskConfig

MASK_POLARITIES = ("caustic_white", "clean_white")
INPUT_TRANSPORTS = ("raw", "compressed")
QOS_RELIABILITIES = ("reliable", "best_effort")


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter: default, description, numeric range or allowed strings."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False


MASK_NODE_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("cameras", ["/stereo/left", "/stereo/right"],
                  "camera namespaces; each gets <cam>/image_raw in and <cam>/caustic_mask out", read_only=True),
    ParameterSpec("input_transport", "raw", "raw: <cam>/image_raw (sensor_msgs/Image); compressed: "
                  "<cam>/image_raw/compressed (sensor_msgs/CompressedImage, jpeg/png)",
                  choices=INPUT_TRANSPORTS, read_only=True),
    ParameterSpec("segmenter", "onnx", "onnx: the segmentation network; threshold: the paper's brightness "
                  "baseline", choices=("onnx", "threshold")),
    ParameterSpec("model_path", "", "ONNX model following caustic_ros.core.model_contract; empty = the shipped "
                  "caustic_ros/models/caustic_seg.onnx"),
    ParameterSpec("temporal_frames", TemporalConfig.frames, "video models only (a model_path trained with "
                  "caustic-ros train --arch causticnet_video): earlier frames of the same camera, registered "
                  "onto the current one, whose darkest view tells seabed from moving caustics; 0 = every frame "
                  "on its own, by the shipped single-image model", 0, 16),
    ParameterSpec("temporal_interval_s", TemporalConfig.interval_s, "video models only: least time between the "
                  "earlier frames kept; caustics need a few tenths of a second to move on", 0.0, 10.0),
    ParameterSpec("threshold", 0.5, "caustic probability at or above which a pixel is masked", 0.01, 0.99),
    ParameterSpec("margin_px", 0, "dilate the caustic mask by this radius (keeps features off caustic borders)",
                  0, 64),
    ParameterSpec("threads", 0, "onnxruntime intra-op threads; 0 = onnxruntime's choice", 0, 64),
    ParameterSpec("sliding_window", False, "infer on 128 px tiles with stride 32 and average (paper Sec. 4.1.1) "
                  "instead of one full-frame pass"),
    ParameterSpec("inference_long_side", DEFAULT_INFERENCE_LONG_SIDE, "run the network with the image resized "
                  "so that its longer side has this many px (the scale the shipped model was measured best at, "
                  "whatever the camera's resolution); 0 = the camera's own size", 0, 8192),
    ParameterSpec("inference_scale", 1.0, "a further resize factor on that working size; below 1 trades "
                  "detail for speed", 0.05, 4.0),
    ParameterSpec("publish_probability", False, "also publish <cam>/caustic_probability (mono8 0..255)"),
    ParameterSpec("mask_polarity", "caustic_white", "caustic_white: 255 = caustic (the contract); "
                  "clean_white: 255 = clean, for consumers that want a feature-detection mask",
                  choices=MASK_POLARITIES),
    ParameterSpec("qos_reliability", "reliable", "image subscription reliability; reliable is the measured "
                  "loss-free default, best_effort matches sensor-data publishers", choices=QOS_RELIABILITIES,
                  read_only=True),
    ParameterSpec("qos_depth", 5, "keep-last depth of image subscriptions and mask publishers", 1, 100,
                  read_only=True),
    ParameterSpec("diagnostics_period", 1.0, "seconds between /diagnostics messages", 0.1, 60.0, read_only=True),
)

PARAMETERS_BY_NAME = {spec.name: spec for spec in MASK_NODE_PARAMETERS}
#: Parameters whose change needs a new processor (a new model session).
PROCESSOR_PARAMETERS = frozenset({"segmenter", "model_path", "threshold", "margin_px", "threads",
                                  "sliding_window", "inference_scale", "inference_long_side", "publish_probability",
                                  "mask_polarity", "temporal_frames", "temporal_interval_s"})


@dataclasses.dataclass(frozen=True)
class MaskNodeSettings:
    """Validated values of every :data:`MASK_NODE_PARAMETERS` entry."""

    cameras: tuple[str, ...]
    input_transport: str
    qos_reliability: str
    qos_depth: int
    diagnostics_period: float
    mask: MaskConfig


def validate_mask_node_values(values: dict[str, Any]) -> MaskNodeSettings:
    """Check a complete set of parameter values and build the settings.

    Args:
        values: parameter name -> value for every entry of :data:`MASK_NODE_PARAMETERS`.

    Raises:
        ConfigError: the first value out of range, not among the choices, or of the
            wrong kind.
    """
    for spec in MASK_NODE_PARAMETERS:
        value = values[spec.name]
        if spec.choices and value not in spec.choices:
            msg = f"{spec.name} must be one of {', '.join(spec.choices)}, got {value!r}"
            raise ConfigError(msg)
        if spec.low is not None and spec.high is not None and not spec.low <= value <= spec.high:
            msg = f"{spec.name} must be in [{spec.low:g}, {spec.high:g}], got {value}"
            raise ConfigError(msg)
    cameras = tuple(str(c) for c in values["cameras"])
    if not cameras or any(not c.startswith("/") or c.endswith("/") or "//" in c for c in cameras):
        msg = f"cameras must be absolute namespaces like /stereo/left, got {list(cameras)}"
        raise ConfigError(msg)
    if len(set(cameras)) != len(cameras):
        msg = f"cameras lists a namespace twice: {list(cameras)}"
        raise ConfigError(msg)
    mask = MaskConfig(
        segmenter=values["segmenter"],
        model_path=values["model_path"],
        threads=int(values["threads"]),
        threshold=float(values["threshold"]),
        margin_px=int(values["margin_px"]),
        sliding_window=bool(values["sliding_window"]),
        inference_scale=float(values["inference_scale"]),
        inference_long_side=int(values["inference_long_side"]),
        publish_probability=bool(values["publish_probability"]),
        invert_mask=values["mask_polarity"] == "clean_white",
        temporal_frames=int(values["temporal_frames"]),
        temporal_interval_s=float(values["temporal_interval_s"]),
    )
    mask.validate()
    return MaskNodeSettings(
        cameras=cameras,
        input_transport=values["input_transport"],
        qos_reliability=values["qos_reliability"],
        qos_depth=int(values["qos_depth"]),
        diagnostics_period=float(values["diagnostics_period"]),
        mask=mask,
    )


def default_values() -> dict[str, Any]:
    return {spec.name: spec.default for spec in MASK_NODE_PARAMETERS}
