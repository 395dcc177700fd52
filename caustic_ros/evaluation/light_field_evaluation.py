"""How well a frame's caustic light field is divided out: flattened frames against the calm reference.

A light-field model predicts the caustic gain ``G`` of every pixel; dividing it out
(:func:`caustic_ros.core.light_field.flattened`) should leave the frame the camera would
have seen under a calm surface. The renderer gives that frame (``SynthFrame.reference``:
the same pose, the same exposure, its own sensor noise) and the true gain, so on rendered
frames each flattening can be scored against it:

- residual: the share of true caustic pixels (the physical mask, ``G >= 1.3``) whose
  flattened luminance is still at least :data:`RESIDUAL_RATIO` times the reference's.
- fidelity: the Pearson correlation of band-passed luminance (Gaussian sigma 1 px minus
  Gaussian sigma 4 px) of the flattened frame and the reference inside the true caustic
  area: whether the seabed's texture under the light survives.
- error ratio: the whole frame's mean absolute luminance error to the reference over that
  of the frame as it is (which so scores exactly 1).

Luminance: display-encoded grey (Rec. 601 weights on the encoded values, as the
corrector's figures) for the residual and the fidelity, linear light for the error ratio:
the conventions that come nearest the baseline figures first measured (as it is 0.45-0.53
/ 0.77-0.86 / 1.0, the local mean 0.08 / 0.83-0.88 / 0.55). On the default evaluation
frames of seagrass / boulders (12 each, 640x480): residual in display grey 0.64 / 0.64 as
it is and 0.13 / 0.17 for the local mean, in linear light 0.98 and 0.48-0.49 (every pixel
of ``G >= 1.3`` is over 1.25x its calm light before noise); fidelity in display grey
0.59 / 0.69 and 0.62 / 0.72, in linear light 0.56 / 0.63 and 0.59 / 0.68 (both lower than
first measured, display grey the nearer); error ratio of the local mean in linear light
0.52 / 0.55, in display grey 0.53 / 0.61.

Aggregates over frames: the residual pools the pixels (true caustic pixels still lit over
all true caustic pixels); the fidelity is the mean of the frames' correlations (a
correlation does not pool across frames of different contrast; frames with fewer than two
caustic pixels or a flat band are left out); the error ratio pools the errors (summed
absolute errors over summed absolute errors of the frames as they are).

Methods (:data:`FLATTENING_METHODS`): the frame as it is, the local-mean baseline
(:func:`~caustic_ros.core.light_field.local_mean_flattened`), the model's gain field (only
a light-field model has one) and the renderer's true gain, the upper bound that validates
the metrics themselves. numpy/cv2 only.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from caustic_ros.core.light_field import flattened, local_mean_flattened, luminance, refined_gain, to_linear
from caustic_ros.core.metrics import BAND_SIGMAS_PX, band_pass_correlation
from caustic_ros.evaluation.report import format_table, scored_rows

#: A true caustic pixel is still lit when its flattened luminance is at least this times the reference's.
RESIDUAL_RATIO = 1.25
#: Targets of the model's flattening.
MAX_RESIDUAL = 0.05
MIN_FIDELITY = 0.92
MAX_ERROR_RATIO = 0.35

AS_IS = "as is"
LOCAL_MEAN = "local mean"
MODEL = "model"
TRUE_GAIN = "true gain"
#: Every flattening scored, in table order; ``model`` only for light-field models.
FLATTENING_METHODS = (AS_IS, LOCAL_MEAN, MODEL, TRUE_GAIN)


def display_luminance(image: np.ndarray) -> np.ndarray:
    """``(H, W) float32`` 0..1: Rec. 601 grey of the display-encoded values of a uint8 or uint16 image."""
    array = np.asarray(image)
    peak = 255.0 if array.dtype == np.uint8 else 65535.0
    return luminance(array.astype(np.float32) / np.float32(peak))


def linear_luminance(image: np.ndarray) -> np.ndarray:
    """``(H, W) float32`` 0..1: luminance in linear light (decoded with the display gamma)."""
    return luminance(to_linear(np.asarray(image)))


def frame_fidelity(output: np.ndarray, reference: np.ndarray, truth: np.ndarray) -> float:
    """The fidelity of one frame: :func:`~caustic_ros.core.metrics.band_pass_correlation` of the
    display luminance of ``output`` and ``reference`` over ``truth``'s pixels."""
    return band_pass_correlation(display_luminance(output), display_luminance(reference), truth)


@dataclasses.dataclass(frozen=True)
class FlatteningScores:
    """One flattening's figures (module docstring), NaN where nothing was counted."""

    residual: float
    fidelity: float
    error_ratio: float
    frames: int

    def targets_met(self) -> dict[str, bool]:
        """Each figure against :data:`MAX_RESIDUAL`, :data:`MIN_FIDELITY` and :data:`MAX_ERROR_RATIO`."""
        return {"residual": bool(self.residual <= MAX_RESIDUAL), "fidelity": bool(self.fidelity >= MIN_FIDELITY),
                "error_ratio": bool(self.error_ratio <= MAX_ERROR_RATIO)}


@dataclasses.dataclass
class FlatteningCounts:
    """One flattening's sums over any number of frames (see the module's docstring for the pooling)."""

    caustic_pixels: int = 0
    residual_pixels: int = 0
    fidelity_sum: float = 0.0
    fidelity_frames: int = 0
    error: float = 0.0
    as_is_error: float = 0.0
    frames: int = 0

    def add(self, output: np.ndarray, image: np.ndarray, reference: np.ndarray, truth: np.ndarray) -> None:
        """Accumulate one frame.

        Args:
            output: the flattened frame, the image's layout and dtype.
            image: the frame as it is.
            reference: the same view under a calm surface.
            truth: ``(H, W) bool``, the true caustic pixels.

        Raises:
            ValueError: the images or the truth differ in size.
        """
        shapes = {np.shape(output)[:2], np.shape(image)[:2], np.shape(reference)[:2], np.shape(truth)[:2]}
        if len(shapes) != 1:
            msg = f"flattened, image, reference and truth differ in size: {sorted(shapes)}"
            raise ValueError(msg)
        caustic = np.asarray(truth, bool)
        lit = display_luminance(output) >= np.float32(RESIDUAL_RATIO) * display_luminance(reference)
        self.caustic_pixels += int(np.count_nonzero(caustic))
        self.residual_pixels += int(np.count_nonzero(lit & caustic))
        fidelity = frame_fidelity(output, reference, caustic)
        if not math.isnan(fidelity):
            self.fidelity_sum += fidelity
            self.fidelity_frames += 1
        calm = linear_luminance(reference)
        self.error += float(np.abs(linear_luminance(output) - calm).sum(dtype=np.float64))
        self.as_is_error += float(np.abs(linear_luminance(image) - calm).sum(dtype=np.float64))
        self.frames += 1

    def merge(self, other: FlatteningCounts) -> None:
        for field in dataclasses.fields(self):
            setattr(self, field.name, getattr(self, field.name) + getattr(other, field.name))

    def scores(self) -> FlatteningScores:
        return FlatteningScores(
            residual=self.residual_pixels / self.caustic_pixels if self.caustic_pixels else math.nan,
            fidelity=self.fidelity_sum / self.fidelity_frames if self.fidelity_frames else math.nan,
            error_ratio=self.error / self.as_is_error if self.as_is_error > 0 else math.nan,
            frames=self.frames)


def flattened_views(image: np.ndarray, true_gain: np.ndarray, model_gain: np.ndarray | None = None
                    ) -> dict[str, np.ndarray]:
    """The frame flattened by each method of :data:`FLATTENING_METHODS`, in that order.

    Args:
        image: ``(H, W, 3)`` display-encoded BGR (uint8 or uint16).
        true_gain: ``(H, W)`` the renderer's gain field.
        model_gain: ``(H, W)`` a light-field model's gain field (``exp`` of its log gain),
            refined as the mask stage refines it before flattening; None leaves the
            ``model`` entry out.
    """
    views = {AS_IS: image, LOCAL_MEAN: local_mean_flattened(image)}
    if model_gain is not None:
        views[MODEL] = flattened(image, refined_gain(image, model_gain))
    views[TRUE_GAIN] = flattened(image, true_gain)
    return views


def _fixed(value: float, digits: int) -> str:
    return "-" if math.isnan(value) else f"{value:.{digits}f}"


@dataclasses.dataclass(frozen=True)
class FlatteningRow:
    """One flattening's figures on one family (or on ``all`` of them)."""

    label: str
    method: str
    scores: FlatteningScores


@dataclasses.dataclass(frozen=True)
class FlatteningTable:
    """Flattening figures per family and method, then over all families."""

    rows: tuple[FlatteningRow, ...]

    @classmethod
    def from_counts(cls, per_family: Mapping[str, Mapping[str, FlatteningCounts]],
                    totals: Mapping[str, FlatteningCounts]) -> FlatteningTable:
        """The table of ``per_family`` counts (family -> method -> counts), then ``totals`` as ``all``."""
        return cls(tuple(FlatteningRow(*row) for row in scored_rows(per_family, totals)))

    def scores(self, label: str, method: str) -> FlatteningScores | None:
        """The figures of ``method`` on ``label`` (a family or ``all``); None where it was not scored."""
        return next((row.scores for row in self.rows if (row.label, row.method) == (label, method)), None)

    def lines(self) -> tuple[str, ...]:
        """What the figures are, the table, and the model's figures against the targets."""
        header = ("families", "method", f"residual (<= {MAX_RESIDUAL:g})", f"fidelity (>= {MIN_FIDELITY:g})",
                  f"error ratio (<= {MAX_ERROR_RATIO:g})")
        rows = [(row.label, row.method, _fixed(row.scores.residual, 3), _fixed(row.scores.fidelity, 3),
                 _fixed(row.scores.error_ratio, 3)) for row in self.rows]
        return ("flattened frames against the calm reference, inside the physical truth's caustics:",
                f"  residual = true caustic pixels still >= {RESIDUAL_RATIO:g}x the reference's display luminance "
                f"(pooled); fidelity = correlation of band-passed display luminance (sigma {BAND_SIGMAS_PX[0]:g} - "
                f"{BAND_SIGMAS_PX[1]:g} px, frame mean);",
                "  error ratio = mean absolute linear luminance error over the whole frame, over that of the frame "
                "as it is (pooled)",
                *format_table([header, *rows]), self.targets_line())

    def targets_line(self) -> str:
        """The model's figures over all families against the targets, or why there are none."""
        targets = (f"residual <= {MAX_RESIDUAL:g}, fidelity >= {MIN_FIDELITY:g}, error ratio <= "
                   f"{MAX_ERROR_RATIO:g}")
        model = self.scores("all", MODEL)
        if model is None:
            return f"flattening targets: {targets}; no model row (the model predicts a mask, not the light field)"
        met = model.targets_met()
        return (f"flattening targets: residual <= {MAX_RESIDUAL:g} (got {_fixed(model.residual, 3)}), fidelity >= "
                f"{MIN_FIDELITY:g} (got {_fixed(model.fidelity, 3)}), error ratio <= {MAX_ERROR_RATIO:g} "
                f"(got {_fixed(model.error_ratio, 3)}): {sum(met.values())} of 3 met")

    def report(self) -> dict[str, object]:
        """``{"figures": {family or "all": {method: figures}}, "targets": {...}}`` for JSON (NaN as null)."""
        table: dict[str, dict[str, dict[str, float | int | None]]] = {}
        for row in self.rows:
            table.setdefault(row.label, {})[row.method] = {
                key: (None if isinstance(value, float) and math.isnan(value) else value)
                for key, value in dataclasses.asdict(row.scores).items()}
        return {"figures": table, "targets": {"max_residual": MAX_RESIDUAL, "min_fidelity": MIN_FIDELITY,
                                              "max_error_ratio": MAX_ERROR_RATIO}}
