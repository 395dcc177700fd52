"""The I/O contract every caustic segmentation ONNX model follows.

Input
    One tensor, float32, shape ``(N, 3, H, W)``, any ``H`` and ``W`` (dynamic axes),
    colour order ``color_order`` (default RGB), values ``(pixel / 255 - mean) / std``
    with ``mean`` and ``std`` per channel (default 0 and 1, i.e. plain ``pixel / 255``).
    Models whose layers need sizes divisible by ``size_multiple`` get reflect-padded
    input; the output is cropped back.

Reference (video models only)
    A second input ``reference``, float32 ``(N, 1, H, W)``, ``pixel / 255`` (no mean or
    std): the darkest registered luminance of the frame and a few earlier frames
    (``reference = luma_darkest``, :mod:`caustic_ros.core.temporal`). A photograph has no
    earlier frames; its reference is its own luminance.

Output
    The first output, float32, either ``(N, 1, H, W)`` caustic probability in 0..1
    (``output = probability``), ``(N, 1, H, W)`` caustic logit (``output = logit``), or
    ``(N, 2, H, W)`` logits of (non-caustic, caustic) (``output = logits2``, what the
    torchvision segmentation models of the paper produce), or ``(N, 1, H, W)`` natural log
    of the caustic gain of the light, ``G = E / E_calm`` (``output = log_gain``, the
    light-field models, :mod:`caustic_ros.core.light_field`): the mask is
    ``G >= 1 + gain_threshold``, chosen at run time.

The values live in the ONNX file's ``metadata_props`` under the keys below, so a model
carries its own contract; a model without them gets the defaults.
"""

from __future__ import annotations

import dataclasses

from caustic_ros.errors import ModelError

METADATA_PREFIX = "caustic_ros."
#: The one kind of temporal reference a video model can declare.
REFERENCE_KIND = "luma_darkest"
OUTPUT_KINDS = ("probability", "logit", "logits2", "log_gain")


@dataclasses.dataclass(frozen=True)
class ModelContract:
    """How to feed a model and how to read what it returns."""

    color_order: str = "rgb"
    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    std: tuple[float, float, float] = (1.0, 1.0, 1.0)
    output: str = "probability"
    size_multiple: int = 1
    architecture: str = "unknown"
    #: ``""`` for single-image models, :data:`REFERENCE_KIND` for video models.
    reference: str = ""

    def to_metadata(self) -> dict[str, str]:
        """Metadata entries to store in the ONNX file."""
        return {
            METADATA_PREFIX + "contract_version": "1",
            METADATA_PREFIX + "color_order": self.color_order,
            METADATA_PREFIX + "mean": ",".join(f"{v:g}" for v in self.mean),
            METADATA_PREFIX + "std": ",".join(f"{v:g}" for v in self.std),
            METADATA_PREFIX + "output": self.output,
            METADATA_PREFIX + "size_multiple": str(self.size_multiple),
            METADATA_PREFIX + "architecture": self.architecture,
        } | ({METADATA_PREFIX + "reference": self.reference} if self.reference else {})

    @classmethod
    def from_metadata(cls, metadata: dict[str, str]) -> ModelContract:
        """Read a contract from ONNX metadata, filling defaults for missing keys.

        Raises:
            ModelError: a key holds a value the contract does not allow.
        """
        values = {k[len(METADATA_PREFIX):]: v for k, v in metadata.items() if k.startswith(METADATA_PREFIX)}
        defaults = cls()
        try:
            contract = cls(
                color_order=values.get("color_order", defaults.color_order).lower(),
                mean=_triple(values.get("mean"), defaults.mean),
                std=_triple(values.get("std"), defaults.std),
                output=values.get("output", defaults.output).lower(),
                size_multiple=int(values.get("size_multiple", defaults.size_multiple)),
                architecture=values.get("architecture", defaults.architecture),
                reference=values.get("reference", defaults.reference).lower(),
            )
        except ValueError as exc:
            msg = f"model metadata is malformed: {exc}"
            raise ModelError(msg) from None
        if contract.color_order not in ("rgb", "bgr"):
            msg = f"model metadata color_order must be rgb or bgr, not {contract.color_order!r}"
            raise ModelError(msg)
        if contract.output not in OUTPUT_KINDS:
            msg = f"model metadata output must be one of {', '.join(OUTPUT_KINDS)}, not {contract.output!r}"
            raise ModelError(msg)
        if contract.reference not in ("", REFERENCE_KIND):
            msg = f"model metadata reference must be {REFERENCE_KIND!r} or absent, not {contract.reference!r}"
            raise ModelError(msg)
        if contract.size_multiple < 1 or any(s <= 0 for s in contract.std):
            msg = "model metadata size_multiple must be >= 1 and std > 0"
            raise ModelError(msg)
        return contract


def _triple(text: str | None, default: tuple[float, float, float]) -> tuple[float, float, float]:
    if text is None:
        return default
    parts = [float(p) for p in text.split(",")]
    if len(parts) == 1:
        parts *= 3
    if len(parts) != 3:
        msg = f"expected 1 or 3 comma-separated numbers, got {text!r}"
        raise ValueError(msg)
    return (parts[0], parts[1], parts[2])
