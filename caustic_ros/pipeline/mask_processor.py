"""The mask stage, shared by ``caustic_mask_node`` and ``caustic-ros replay``."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from caustic_ros.core.segmentation import (
    DEFAULT_INFERENCE_LONG_SIDE,
    Segmenter,
    check_inference_long_side,
    make_segmenter,
    mask_from_probability,
    probability_to_mono8,
)
from caustic_ros.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class MaskConfig:
    """Parameters of the mask stage (the node's and the replay's ``mask.*`` parameters)."""

    segmenter: str = "onnx"
    model_path: str = ""
    threads: int = 0
    threshold: float = 0.5
    margin_px: int = 0
    sliding_window: bool = False
    inference_scale: float = 1.0
    inference_long_side: int = DEFAULT_INFERENCE_LONG_SIDE
    publish_probability: bool = False
    invert_mask: bool = False

    def validate(self) -> None:
        """Raise :class:`ConfigError` on the first out-of-range value."""
        if not 0.0 < self.threshold < 1.0:
            raise ConfigError(f"threshold must be in (0, 1), got {self.threshold}")
        if not 0 <= self.margin_px <= 64:
            raise ConfigError(f"margin_px must be in [0, 64], got {self.margin_px}")
        if not 0 <= self.threads <= 64:
            raise ConfigError(f"threads must be in [0, 64], got {self.threads}")
        check_inference_long_side(self.inference_long_side)
        if self.segmenter not in ("onnx", "threshold"):
            raise ConfigError(f"segmenter must be onnx or threshold, got {self.segmenter!r}")


@dataclasses.dataclass(frozen=True)
class MaskResult:
    """One frame's output: ``mask`` (H, W) uint8 255 = caustic (unless inverted),
    ``probability`` (H, W) uint8 0..255 or None, and the processing time in seconds."""

    mask: np.ndarray
    probability: np.ndarray | None
    seconds: float


class MaskProcessor:
    """Decoded image in, caustic mask out; holds the one model session."""

    def __init__(self, config: MaskConfig, segmenter: Segmenter | None = None) -> None:
        config.validate()
        self.config = config
        self.segmenter = segmenter or make_segmenter(
            config.segmenter,
            model_path=config.model_path or None,
            threads=config.threads,
            sliding_window=config.sliding_window,
            inference_scale=config.inference_scale,
            inference_long_side=config.inference_long_side,
        )

    def process(self, image: np.ndarray) -> MaskResult:
        """Segment one ``(H, W)`` or ``(H, W, C)`` image (see :func:`to_bgr8`)."""
        start = time.perf_counter()
        probability = self.segmenter.probability(image)
        mask = mask_from_probability(probability, self.config.threshold, self.config.margin_px)
        if self.config.invert_mask:
            mask = 255 - mask
        prob8 = probability_to_mono8(probability) if self.config.publish_probability else None
        return MaskResult(mask=mask, probability=prob8, seconds=time.perf_counter() - start)
