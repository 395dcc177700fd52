"""The mask stage, shared by ``caustic_mask_node`` and ``caustic-ros replay``."""

from __future__ import annotations

import copy
import dataclasses
import threading
import time
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np

from caustic_ros.core.image_format import to_bgr8
from caustic_ros.core.light_field import GAIN_THRESHOLD, flattened, gain_confidence, refined_gain
from caustic_ros.core.segmentation import (
    DEFAULT_INFERENCE_LONG_SIDE,
    OnnxSegmenter,
    Segmenter,
    default_model_path,
    make_segmenter,
    mask_from_probability,
    probability_to_mono8,
)
from caustic_ros.core.temporal import FIRST_PASS_LONG_SIDE, TemporalConfig, TemporalReference
from caustic_ros.errors import ConfigError, ImageEncodingError
from caustic_ros.pipeline.parameter_table import MASK_STAGE_PARAMETERS, check_values


#: Smallest image side the mask stage takes. A smaller frame cannot show a caustic cell with
#: the lines around it, and the network's coarsest stage (1/8) would see under two pixels.
MIN_IMAGE_SIDE = 16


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
    gain_threshold: float = GAIN_THRESHOLD
    publish_probability: bool = False
    publish_gain: bool = False
    publish_flattened: bool = False
    invert_mask: bool = False
    temporal_frames: int = TemporalConfig.frames
    temporal_interval_s: float = TemporalConfig.interval_s

    @property
    def temporal(self) -> TemporalConfig:
        """How video models build each camera's temporal reference (single-image models ignore it)."""
        return TemporalConfig(frames=self.temporal_frames, interval_s=self.temporal_interval_s)

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> MaskConfig:
        """The configuration from parameter values of :data:`MASK_STAGE_PARAMETERS` (the inverse
        of :meth:`as_parameters`); other names in ``values`` are ignored."""
        fields = {spec.name: values[spec.name] for spec in MASK_STAGE_PARAMETERS if spec.name != "mask_polarity"}
        return cls(**fields, invert_mask=values["mask_polarity"] == "clean_white")

    def as_parameters(self) -> dict[str, object]:
        """The configuration as the parameter values of :data:`MASK_STAGE_PARAMETERS`."""
        values: dict[str, object] = {spec.name: getattr(self, spec.name) for spec in MASK_STAGE_PARAMETERS
                                     if spec.name != "mask_polarity"}
        values["mask_polarity"] = "clean_white" if self.invert_mask else "caustic_white"
        return values

    def validate(self) -> None:
        """Raise :class:`ConfigError` on the first value the parameter table refuses."""
        check_values(MASK_STAGE_PARAMETERS, self.as_parameters())
        self.temporal.validate()


@dataclasses.dataclass(frozen=True)
class MaskResult:
    """One frame's output: ``mask`` (H, W) uint8 255 = caustic (unless inverted),
    ``probability`` (H, W) uint8 0..255 or None, and the processing time in seconds."""

    mask: np.ndarray
    probability: np.ndarray | None
    seconds: float
    #: Earlier frames in the temporal reference (0 for single-image models and photographs).
    reference_frames: int = 0
    #: The temporal reference at the working size, ``(h, w) uint8``, or None.
    reference: np.ndarray | None = None
    #: ``mask`` is 255 = clean (``mask_polarity: clean_white``) rather than 255 = caustic.
    inverted: bool = False
    #: A light-field model's caustic gain at the image's size, ``(H, W) float32`` (1 = calm);
    #: None for mask-only models.
    gain: np.ndarray | None = None
    #: The frame with the gain (refined against the frame's edges,
    #: :func:`~caustic_ros.core.light_field.refined_gain`) divided out, the input's layout and
    #: dtype, where ``publish_flattened``; else None.
    flattened: np.ndarray | None = None

    @property
    def caustic_mask(self) -> np.ndarray:
        """``(H, W) uint8`` 255 = caustic, whatever the published polarity."""
        return 255 - self.mask if self.inverted else self.mask


class MaskProcessor:
    """Decoded image in, caustic mask out; holds the model sessions and, for video models,
    each camera's temporal history."""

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
        self._check_light_field(config)
        #: With a video model: the shipped single-image model, which masks caustics for
        #: registration (the video model was trained on references registered with it) and
        #: masks every frame that has no earlier frames yet, and photographs (all frames
        #: with ``temporal_frames`` 0). It runs on images already at the working size (or
        #: the first pass's smaller one).
        self.single: OnnxSegmenter | None = None
        if isinstance(self.segmenter, OnnxSegmenter) and self.segmenter.takes_reference:
            self.single = OnnxSegmenter(default_model_path(), threads=config.threads,
                                        sliding_window=config.sliding_window, inference_long_side=0)
        self._histories: dict[str, TemporalReference] = {}
        self._histories_lock = threading.Lock()

    @property
    def predicts_gain(self) -> bool:
        """The model is a light-field one: it predicts the caustic gain, the mask follows from it."""
        return isinstance(self.segmenter, OnnxSegmenter) and self.segmenter.predicts_gain

    def _check_light_field(self, config: MaskConfig) -> None:
        if (config.publish_gain or config.publish_flattened) and not self.predicts_gain:
            what = "publish_gain" if config.publish_gain else "publish_flattened"
            model = getattr(self.segmenter, "name", config.segmenter)
            msg = (f"{what} needs a light-field model (contract output log_gain, see caustic-ros train --arch "
                   f"causticnet_gain); {model} predicts a mask only")
            raise ConfigError(msg)

    def reconfigured(self, config: MaskConfig) -> MaskProcessor:
        """A processor with ``config`` that keeps what the change does not touch.

        The model sessions stay when only the thresholds, margin, polarity or the optional
        outputs change (no reload of the ONNX file, which takes a fraction of a second and
        would stall a live camera), and each camera's temporal history stays unless the
        history's own settings change.

        Raises:
            ConfigError: an invalid ``config``.
        """
        config.validate()
        session_fields = ("segmenter", "model_path", "threads", "sliding_window", "inference_scale",
                          "inference_long_side")
        if any(getattr(config, name) != getattr(self.config, name) for name in session_fields):
            return MaskProcessor(config)
        self._check_light_field(config)
        processor = copy.copy(self)
        processor.config = config
        if config.temporal != self.config.temporal:
            processor._histories = {}
            processor._histories_lock = threading.Lock()
        return processor

    @property
    def temporal(self) -> bool:
        """Frames of a stream are segmented with their temporal reference (in time order, one at a time)."""
        return self.single is not None and self.config.temporal_frames > 0

    def history(self, stream: str) -> TemporalReference:
        """The temporal history of one camera stream."""
        with self._histories_lock:
            if stream not in self._histories:
                self._histories[stream] = TemporalReference(self.config.temporal)
            return self._histories[stream]

    def process(self, image: np.ndarray, *, stream: str = "", stamp_s: float | None = None) -> MaskResult:
        """Segment one ``(H, W)`` or ``(H, W, C)`` image (see :func:`to_bgr8`).

        Args:
            image: the decoded frame.
            stream: which camera it comes from; each has its own temporal history.
            stamp_s: its capture time. With a video model, frames of one stream must come
                in time order; a frame without a stamp is masked as a photograph.

        Raises:
            ImageEncodingError: an image smaller than :data:`MIN_IMAGE_SIDE` on a side.
        """
        height, width = image.shape[:2]
        if min(height, width) < MIN_IMAGE_SIDE:
            msg = (f"image {width}x{height} is too small to hold a caustic cell "
                   f"(at least {MIN_IMAGE_SIDE}x{MIN_IMAGE_SIDE} px)")
            raise ImageEncodingError(msg)
        start = time.perf_counter()
        depth, reference, log_gain = 0, None, None
        if self.single is not None:
            assert isinstance(self.segmenter, OnnxSegmenter)
            bgr = to_bgr8(image)
            working = self.segmenter.to_working_size(bgr)
            gain_threshold = self.config.gain_threshold
            if stamp_s is None or not self.temporal:
                probability = self.single.working_probability(working, gain_threshold=gain_threshold)
            else:
                history = self.history(stream)
                # The registration was tuned on the full-frame first pass (128 px tiles of a
                # 320 px image would see too little of each caustic cell) at the default gain
                # threshold, which a mask threshold chosen for the output leaves as it was.
                reference = history.reference(working, stamp_s, self.single.working_probability(
                    _shrink(working, FIRST_PASS_LONG_SIDE), full_frame=True))
                depth = history.depth
                probability = (self.segmenter.working_probability(working, reference) if depth
                               else self.single.working_probability(working, gain_threshold=gain_threshold))
            if probability.shape != bgr.shape[:2]:
                probability = cv2.resize(probability, (bgr.shape[1], bgr.shape[0]), interpolation=cv2.INTER_LINEAR)
        elif self.predicts_gain:
            assert isinstance(self.segmenter, OnnxSegmenter)
            log_gain = self.segmenter.log_gain(image)
            probability = gain_confidence(log_gain, self.config.gain_threshold)
        else:
            probability = self.segmenter.probability(image)
        mask = mask_from_probability(probability, self.config.threshold, self.config.margin_px)
        if self.config.invert_mask:
            mask = 255 - mask
        prob8 = probability_to_mono8(probability) if self.config.publish_probability else None
        gain = field = None
        # Always kept for a light-field model: the features stage divides it out downstream.
        if log_gain is not None:
            gain = np.exp(log_gain).astype(np.float32)
            if self.config.publish_flattened:
                source = image if image.dtype in (np.uint8, np.uint16) else to_bgr8(image)
                field = flattened(source, refined_gain(source, gain))
        return MaskResult(mask=mask, probability=prob8, seconds=time.perf_counter() - start, reference_frames=depth,
                          reference=reference, inverted=self.config.invert_mask, gain=gain, flattened=field)


def _shrink(bgr: np.ndarray, long_side: int) -> np.ndarray:
    height, width = bgr.shape[:2]
    scale = long_side / max(height, width)
    if scale >= 1.0:
        return bgr
    return cv2.resize(bgr, (max(8, round(width * scale)), max(8, round(height * scale))), interpolation=cv2.INTER_AREA)
