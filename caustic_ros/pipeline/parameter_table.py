"""Parameter tables: one declaration per parameter, one check and one message for every caller.

A stage's parameters are declared once as :class:`ParameterSpec` entries. The live node
builds its ``ParameterDescriptor`` from them, the params-file reader and the command line
check values against them, so a value is accepted or refused with the same words
everywhere (``threshold must be a number in [0.01, 0.99], got 0.005``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

from caustic_ros.core.light_field import GAIN_THRESHOLD
from caustic_ros.core.segmentation import DEFAULT_INFERENCE_LONG_SIDE
from caustic_ros.core.temporal import TemporalConfig
from caustic_ros.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter.

    Attributes:
        name: the ROS parameter name.
        default: its default; its Python type is the parameter's type.
        description: what it does, for ``ParameterDescriptor.description`` and the docs.
        low, high: inclusive numeric range, if any.
        also: values accepted outside ``[low, high]`` (``0`` = "the image's own size").
        choices: the allowed strings, if any.
        read_only: fixed once the node runs.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    also: tuple[Any, ...] = ()
    choices: tuple[str, ...] = ()
    read_only: bool = False

    @property
    def kind(self) -> str:
        """``bool``, ``int``, ``float``, ``str`` or ``str_list``."""
        return "str_list" if isinstance(self.default, (list, tuple)) else type(self.default).__name__

    @property
    def expected(self) -> str:
        """What a valid value looks like, in words: ``a number in [0.01, 0.99]``."""
        noun = {"bool": "true or false", "int": "an integer", "float": "a number", "str": "a string",
                "str_list": "a list of strings"}[self.kind]
        if self.choices:
            return f"one of {', '.join(self.choices)}"
        if self.low is not None and self.high is not None:
            low, high = (f"{self.low:g}", f"{self.high:g}")
            also = "".join(f"{value:g} or " for value in self.also)
            return f"{also}{noun} in [{low}, {high}]"
        return noun

    def check(self, value: Any) -> Any:
        """Return ``value`` if it fits the spec (ints widened to floats for float parameters).

        Raises:
            ConfigError: ``<name> must be <expected>, got <value>``.
        """
        kind = self.kind
        fits = {
            "bool": isinstance(value, bool),
            "int": isinstance(value, int) and not isinstance(value, bool),
            "float": isinstance(value, (int, float)) and not isinstance(value, bool),
            "str": isinstance(value, str),
            "str_list": isinstance(value, (list, tuple)) and all(isinstance(item, str) for item in value),
        }[kind]
        if fits and kind == "float":
            value = float(value)
        if fits and self.choices:
            fits = value in self.choices
        if fits and self.low is not None and self.high is not None and value not in self.also:
            fits = self.low <= value <= self.high
        if not fits:
            msg = f"{self.name} must be {self.expected}, got {value!r}"
            raise ConfigError(msg)
        return value


def check_values(specs: Iterable[ParameterSpec], values: Mapping[str, Any]) -> dict[str, Any]:
    """Check ``values[spec.name]`` for every spec; returns the checked values.

    Raises:
        ConfigError: the first value that does not fit.
    """
    return {spec.name: spec.check(values[spec.name]) for spec in specs}


#: The mask stage's parameters (:class:`caustic_ros.pipeline.mask_processor.MaskConfig`),
#: shared by the live node, the params-file reader, the replay and ``caustic-ros mask``.
MASK_STAGE_PARAMETERS: tuple[ParameterSpec, ...] = (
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
                  "whatever the camera's resolution); 0 = the camera's own size", 32, 8192, also=(0,)),
    ParameterSpec("inference_scale", 1.0, "a further resize factor on that working size; below 1 trades "
                  "detail for speed", 0.05, 4.0),
    ParameterSpec("gain_threshold", GAIN_THRESHOLD, "light-field models (the shipped one): a pixel is caustic "
                  "where the waves give it at least 1 + this times the light of a calm surface (0.3: 1.3x); "
                  "mask-only models ignore it", 0.01, 10.0),
    ParameterSpec("publish_probability", False, "also publish <cam>/caustic_probability (mono8 0..255; for a "
                  "light-field model the mask confidence, 128 at the gain threshold)"),
    ParameterSpec("publish_gain", False, "light-field models: also publish <cam>/caustic_gain (32FC1, the light "
                  "relative to a calm surface: 1.0 = calm, 2.0 = twice the light)"),
    ParameterSpec("publish_flattened", False, "light-field models: also publish <cam>/image_flattened (the frame "
                  "with the caustic light divided out in linear light, in the camera's encoding)"),
    ParameterSpec("mask_polarity", "caustic_white", "caustic_white: 255 = caustic (the contract); "
                  "clean_white: 255 = clean, for consumers that want a feature-detection mask",
                  choices=("caustic_white", "clean_white")),
)
