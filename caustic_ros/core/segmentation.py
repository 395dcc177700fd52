"""Caustic segmentation: per-pixel caustic probability and binary masks (paper Sec. 3.1).

Every segmenter maps an ``(H, W, 3) uint8`` BGR image to an ``(H, W) float32``
caustic probability in 0..1; :func:`mask_from_probability` turns that into the
published mask, ``(H, W) uint8``, 255 = caustic.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from caustic_ros.core.image_format import to_bgr8
from caustic_ros.core.light_field import GAIN_THRESHOLD, gain_confidence
from caustic_ros.core.model_contract import ModelContract
from caustic_ros.errors import ConfigError, ModelError

#: The paper's sliding window for training and testing (Sec. 4.1.1): 128 px, stride 32.
SLIDING_WINDOW_SIZE = 128
SLIDING_WINDOW_STRIDE = 32

#: Longer image side, in pixels, at which the network runs unless told otherwise. The
#: caustic cells of a frame span a fixed share of it whatever the camera's resolution, so a
#: fixed working size shows the network cells and lines at the scale it learned. Measured
#: with ``caustic-ros eval --long-side`` on frames from 160x120 to 4000x3000 (model card): at
#: 640 the shipped model scores as well as at 800 or 960 for less work; at their own size
#: 4000x3000 frames lose 0.11 caustic F1, and 160x120 frames flag three times as many
#: bright-object pixels.
DEFAULT_INFERENCE_LONG_SIDE = 640


def check_inference_long_side(value: int) -> None:
    """Raise :class:`ConfigError` unless ``value`` is 0 (the input's own size) or in [32, 8192]."""
    if value != 0 and not 32 <= value <= 8192:
        msg = f"inference_long_side must be 0 (input size) or in [32, 8192], got {value}"
        raise ConfigError(msg)


class Segmenter(Protocol):
    """Anything that returns a caustic probability per pixel."""

    name: str

    def probability(self, image: np.ndarray) -> np.ndarray:
        """``(H, W, 3) uint8`` BGR in, ``(H, W) float32`` probability in 0..1 out."""
        ...


def default_model_path() -> Path:
    """The model shipped inside the package."""
    return Path(__file__).resolve().parent.parent / "models" / "caustic_seg.onnx"


def mask_from_probability(probability: np.ndarray, threshold: float = 0.5, margin_px: int = 0) -> np.ndarray:
    """Threshold a probability map and optionally grow the caustic region.

    Args:
        probability: ``(H, W) float32`` in 0..1.
        threshold: pixels with probability ``>= threshold`` are caustic.
        margin_px: safety margin; the mask is dilated by a disc of this radius so that
            feature detectors stay clear of caustic borders.

    Returns:
        ``(H, W) uint8``, 255 = caustic, 0 = clean.
    """
    mask = np.where(probability >= threshold, np.uint8(255), np.uint8(0))
    if margin_px > 0:
        size = 2 * margin_px + 1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        mask = cv2.dilate(mask, kernel)
    return mask


def probability_to_mono8(probability: np.ndarray) -> np.ndarray:
    """``(H, W) float32`` 0..1 to ``(H, W) uint8`` 0..255 for the probability topic."""
    return (np.clip(probability, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


#: Level of the thresholding baseline on the image's own lightness range (1st to 99.5th
#: percentile). 0.4 gives its best caustic F1 on the synthetic training families (0.70;
#: 0.35: 0.69, 0.5: 0.65, 0.75: 0.31), and there it flags about half of the white stones,
#: shells and targets, as the paper found thresholding to do.
THRESHOLD_LEVEL = 0.4


class ThresholdSegmenter:
    """The paper's thresholding baseline (Table 2): bright pixels are caustics.

    Works on the L channel of CIELAB after a light blur; the probability is a soft
    step around ``level`` so that the same threshold/margin logic applies.
    """

    name = "threshold"

    def __init__(self, level: float = THRESHOLD_LEVEL, *, adaptive: bool = True) -> None:
        if not 0.0 < level < 1.0:
            msg = f"threshold level must be in (0, 1), got {level}"
            raise ConfigError(msg)
        self.level = level
        self.adaptive = adaptive

    def probability(self, image: np.ndarray) -> np.ndarray:
        bgr = to_bgr8(image)
        lightness = cv2.cvtColor(bgr, cv2.COLOR_BGR2LAB)[:, :, 0].astype(np.float32) / 255.0
        lightness = cv2.GaussianBlur(lightness, (5, 5), 0)
        if self.adaptive:
            # Scale to the image's own range so that exposure changes move the level.
            low, high = np.percentile(lightness, (1.0, 99.5))
            lightness = (lightness - low) / max(float(high - low), 1e-3)
        return np.clip(0.5 + (lightness - self.level) * 10.0, 0.0, 1.0).astype(np.float32)


class OnnxSegmenter:
    """A segmentation network in ONNX following :mod:`caustic_ros.core.model_contract`.

    One onnxruntime session per instance, created here and reused for every frame.
    """

    def __init__(
        self,
        model_path: str | os.PathLike[str] | None = None,
        *,
        threads: int = 0,
        sliding_window: bool = False,
        window: int = SLIDING_WINDOW_SIZE,
        stride: int = SLIDING_WINDOW_STRIDE,
        inference_scale: float = 1.0,
        inference_long_side: int = DEFAULT_INFERENCE_LONG_SIDE,
    ) -> None:
        """Load a model.

        Args:
            model_path: ONNX file; ``None`` picks the shipped default model.
            threads: intra-op threads for onnxruntime; 0 lets onnxruntime choose.
            sliding_window: run on ``window``-px tiles with ``stride`` and average the
                overlaps (paper Sec. 4.1.1) instead of one full-frame pass.
            inference_long_side: resize the image so that its longer side has this
                many pixels before inference, and the probability back to the input
                size after; 0 runs at the input's own size.
            inference_scale: a further factor on that working size; below 1 trades
                detail for speed.

        Raises:
            ModelError: the file is missing, not ONNX, or breaks the contract.
            ConfigError: a numeric option is out of range.
        """
        path = Path(model_path) if model_path else default_model_path()
        if threads < 0:
            msg = f"threads must be >= 0, got {threads}"
            raise ConfigError(msg)
        if not 0.05 <= inference_scale <= 4.0:
            msg = f"inference_scale must be in [0.05, 4], got {inference_scale}"
            raise ConfigError(msg)
        check_inference_long_side(inference_long_side)
        if sliding_window and (window < 8 or not 0 < stride <= window):
            msg = f"sliding window needs window >= 8 and 0 < stride <= window, got {window}/{stride}"
            raise ConfigError(msg)
        if not path.is_file():
            msg = f"segmentation model not found: {path}"
            raise ModelError(msg)
        try:
            import onnxruntime as ort
        except ImportError:
            msg = ("onnxruntime is not installed: pip install onnxruntime (on a ROS install: rosdep install "
                   "--from-paths src --ignore-src -y; in a source checkout: make setup)")
            raise ModelError(msg) from None
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        try:
            self._session = ort.InferenceSession(str(path), sess_options=options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own untyped errors for bad files
            msg = f"cannot load segmentation model {path}: {str(exc).splitlines()[0]}"
            raise ModelError(msg) from None
        inputs = self._session.get_inputs()
        metadata = self._session.get_modelmeta().custom_metadata_map
        self.contract = ModelContract.from_metadata(metadata)
        expected = 2 if self.contract.reference else 1
        if len(inputs) != expected or any(len(i.shape) != 4 for i in inputs):
            what = "(N, 3, H, W) image and (N, 1, H, W) reference inputs" if expected == 2 else "one (N, 3, H, W) input"
            msg = f"model {path.name} must take {what}"
            raise ModelError(msg)
        self._input_name = inputs[0].name
        self._reference_name = inputs[1].name if expected == 2 else ""
        self._output_name = self._session.get_outputs()[0].name
        self.metadata = dict(metadata)
        self.path = path
        self.name = f"onnx:{path.name}"
        self.sliding_window = sliding_window
        self.window = window
        self.stride = stride
        self.inference_scale = inference_scale
        self.inference_long_side = inference_long_side
        contract = self.contract
        self._mean = np.asarray(contract.mean, np.float32).reshape(1, 3, 1, 1)
        self._inv_std = (1.0 / np.asarray(contract.std, np.float32)).reshape(1, 3, 1, 1)

    @property
    def takes_reference(self) -> bool:
        """A video model: it also takes the temporal reference (:mod:`caustic_ros.core.temporal`)."""
        return bool(self._reference_name)

    def probability(self, image: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """Caustic probability at the image's own size.

        Args:
            image: see :func:`to_bgr8`.
            reference: video models only: ``(h, w) uint8`` temporal reference at the
                image's size or the working size; None (a photograph) uses the image's own
                luminance. Single-image models ignore it.
        """
        bgr = to_bgr8(image)
        return _at_size(self.working_probability(self.to_working_size(bgr), reference), bgr.shape[:2])

    def log_gain(self, image: np.ndarray) -> np.ndarray:
        """A light-field model's log caustic gain at the image's own size (``(H, W) float32``).

        Raises:
            ModelError: the model predicts no gain.
        """
        if not self.predicts_gain:
            msg = f"model {self.path.name} predicts a mask, not the caustic gain (output {self.contract.output})"
            raise ModelError(msg)
        bgr = to_bgr8(image)
        return _at_size(self.working_output(self.to_working_size(bgr)), bgr.shape[:2])

    def to_working_size(self, bgr: np.ndarray) -> np.ndarray:
        """A BGR image resized to :meth:`working_size` (the same array when no resizing is needed)."""
        height, width = bgr.shape[:2]
        size = self.working_size(width, height)
        if size == (width, height):
            return bgr
        # Area averaging when shrinking keeps thin caustic lines; when enlarging it would
        # replicate pixels, so enlarge bilinearly.
        shrinking = size[0] * size[1] < width * height
        return cv2.resize(bgr, size, interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)

    @property
    def predicts_gain(self) -> bool:
        """A light-field model: it predicts the caustic gain, and the mask follows from it."""
        return self.contract.output == "log_gain"

    def working_probability(self, bgr: np.ndarray, reference: np.ndarray | None = None, *,
                            full_frame: bool = False, gain_threshold: float = GAIN_THRESHOLD) -> np.ndarray:
        """Probability of an image already at the working size (see :meth:`probability`).

        ``full_frame`` runs one pass even where the segmenter is set to the sliding window.
        A light-field model's probability is the mask confidence at ``gain_threshold``
        (:func:`~caustic_ros.core.light_field.gain_confidence`).
        """
        plane = self.working_output(bgr, reference, full_frame=full_frame)
        return gain_confidence(plane, gain_threshold) if self.predicts_gain else plane

    def working_output(self, bgr: np.ndarray, reference: np.ndarray | None = None, *,
                       full_frame: bool = False) -> np.ndarray:
        """What the model says of an image at the working size: the caustic probability, or a
        light-field model's log gain (:attr:`predicts_gain`)."""
        if self.takes_reference:
            height, width = bgr.shape[:2]
            if reference is None:
                reference = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
            elif reference.shape[:2] != (height, width):
                reference = cv2.resize(reference, (width, height), interpolation=cv2.INTER_AREA)
            if reference.ndim != 2 or reference.dtype != np.uint8:
                msg = f"a temporal reference must be (H, W) uint8, got {reference.shape} {reference.dtype}"
                raise ModelError(msg)
        else:
            reference = None
        if self.sliding_window and not full_frame:
            return self._sliding_window(bgr, reference)
        references = None if reference is None else _reference_tensor(reference[None])
        return self._run(self._to_tensor(bgr[None]), references)[0]

    def working_size(self, width: int, height: int) -> tuple[int, int]:
        """``(width, height)`` at which the network sees a ``width x height`` image."""
        scale = self.inference_scale
        if self.inference_long_side:
            scale *= self.inference_long_side / max(width, height)
        if abs(scale - 1.0) < 1e-9:
            return width, height
        return max(8, round(width * scale)), max(8, round(height * scale))

    def working_size_description(self) -> str:
        """The working size in words, for logs and reports."""
        text = f"longer side {self.inference_long_side} px" if self.inference_long_side else "each image's own size"
        return text if self.inference_scale == 1.0 else f"{text} x {self.inference_scale:g}"

    def _to_tensor(self, batch_bgr: np.ndarray) -> np.ndarray:
        # (N, H, W, 3) uint8 -> (N, 3, H, W) float32 as the contract says. OpenCV's blob
        # packing does the channel swap, layout change and scaling in one pass, about three
        # times faster than numpy's transpose and cast.
        tensor = cv2.dnn.blobFromImages(list(batch_bgr), scalefactor=1.0 / 255.0,
                                        swapRB=self.contract.color_order == "rgb")
        if self.contract.mean != (0.0, 0.0, 0.0) or self.contract.std != (1.0, 1.0, 1.0):
            tensor = (tensor - self._mean) * self._inv_std
        return np.ascontiguousarray(tensor)

    def _run(self, tensor: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """``(N, 3, H, W)`` float32 (and the ``(N, 1, H, W)`` reference) -> ``(N, H, W)`` float32
        probability (log gain for a light-field model)."""
        height, width = tensor.shape[2:]
        multiple = self.contract.size_multiple
        pad_h, pad_w = (-height) % multiple, (-width) % multiple
        if pad_h or pad_w:
            tensor = np.pad(tensor, ((0, 0), (0, 0), (0, pad_h), (0, pad_w)), mode="reflect")
            if reference is not None:
                reference = np.pad(reference, ((0, 0), (0, 0), (0, pad_h), (0, pad_w)), mode="reflect")
        feeds = {self._input_name: tensor}
        if reference is not None:
            feeds[self._reference_name] = reference
        try:
            out = self._session.run([self._output_name], feeds)[0]
        except Exception as exc:  # onnxruntime raises untyped errors on shape mismatches
            msg = f"model {self.path.name} failed on a {width}x{height} input: {str(exc).splitlines()[0]}"
            raise ModelError(msg) from None
        out = np.asarray(out, np.float32)
        if out.ndim != 4 or out.shape[0] != tensor.shape[0] or out.shape[2:] != tensor.shape[2:]:
            msg = f"model {self.path.name} returned shape {out.shape} for input {tensor.shape}"
            raise ModelError(msg)
        kind = self.contract.output
        if kind == "logits2":
            if out.shape[1] != 2:
                msg = f"model {self.path.name} declares logits2 but returns {out.shape[1]} channels"
                raise ModelError(msg)
            prob = _sigmoid(out[:, 1] - out[:, 0])
        elif kind == "logit":
            prob = _sigmoid(out[:, 0])
        else:  # probability, or a light-field model's log gain
            prob = out[:, 0]
        return prob[:, :height, :width].astype(np.float32, copy=False)

    def _sliding_window(self, bgr: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        height, width = bgr.shape[:2]
        win, stride = self.window, self.stride
        pad_h, pad_w = max(0, win - height), max(0, win - width)
        if pad_h or pad_w:
            bgr = cv2.copyMakeBorder(bgr, 0, pad_h, 0, pad_w, cv2.BORDER_REFLECT_101)
            if reference is not None:
                reference = cv2.copyMakeBorder(reference, 0, pad_h, 0, pad_w, cv2.BORDER_REFLECT_101)
        full_h, full_w = bgr.shape[:2]
        ys = _window_starts(full_h, win, stride)
        xs = _window_starts(full_w, win, stride)
        total = np.zeros((full_h, full_w), np.float32)
        count = np.zeros((full_h, full_w), np.float32)
        corners = [(y, x) for y in ys for x in xs]
        batch_size = 32
        for start in range(0, len(corners), batch_size):
            chunk = corners[start:start + batch_size]
            tiles = np.stack([bgr[y:y + win, x:x + win] for y, x in chunk])
            references = (None if reference is None
                          else _reference_tensor(np.stack([reference[y:y + win, x:x + win] for y, x in chunk])))
            probs = self._run(self._to_tensor(tiles), references)
            for (y, x), prob in zip(chunk, probs):
                total[y:y + win, x:x + win] += prob
                count[y:y + win, x:x + win] += 1.0
        return (total / count)[:height, :width]


def _reference_tensor(batch_luma: np.ndarray) -> np.ndarray:
    """``(N, H, W) uint8`` -> ``(N, 1, H, W)`` float32 / 255, the contract's reference layout."""
    return np.ascontiguousarray(batch_luma[:, None], dtype=np.float32) * np.float32(1.0 / 255.0)


def _at_size(plane: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A working-size output plane brought back to ``(height, width) = shape``."""
    height, width = shape
    if plane.shape == (height, width):
        return plane
    return cv2.resize(plane, (width, height), interpolation=cv2.INTER_LINEAR)


def _sigmoid(logit: np.ndarray) -> np.ndarray:
    # The tanh form cannot overflow, unlike 1 / (1 + exp(-x)) for large negative logits.
    return 0.5 * (1.0 + np.tanh(0.5 * logit))


def _window_starts(length: int, window: int, stride: int) -> list[int]:
    starts = list(range(0, length - window + 1, stride))
    if starts[-1] != length - window:
        starts.append(length - window)
    return starts


def make_segmenter(
    kind: str,
    *,
    model_path: str | None = None,
    threads: int = 0,
    sliding_window: bool = False,
    inference_scale: float = 1.0,
    inference_long_side: int = DEFAULT_INFERENCE_LONG_SIDE,
    threshold_level: float = THRESHOLD_LEVEL,
) -> Segmenter:
    """Build a segmenter by name: ``onnx`` (a contract-following model) or ``threshold``."""
    if kind == "onnx":
        return OnnxSegmenter(model_path or None, threads=threads, sliding_window=sliding_window,
                             inference_scale=inference_scale, inference_long_side=inference_long_side)
    if kind == "threshold":
        return ThresholdSegmenter(threshold_level)
    msg = f"unknown segmenter {kind!r}; choose onnx or threshold"
    raise ConfigError(msg)
