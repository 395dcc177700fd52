"""Export a trained network to ONNX following :mod:`caustic_ros.core.model_contract`.

The file takes one input ``image`` ``(N, 3, H, W) float32`` (RGB / 255 unless the
contract says otherwise) with dynamic ``N, H, W`` (video models a second one,
``reference`` ``(N, 1, H, W)``) and returns one output named after
the contract's output kind: ``probability`` ``(N, 1, H, W)`` (the sigmoid is part of the
graph) or ``logits2`` ``(N, 2, H, W)``. The contract and the training facts are stored
in the file's ``metadata_props``.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn

from caustic_ros.core.model_contract import METADATA_PREFIX, ModelContract
from caustic_ros.errors import ModelError

#: Prefix of the training facts (architecture, dataset, seed, epochs, metrics).
TRAINING_METADATA_PREFIX = METADATA_PREFIX + "train."
INPUT_NAME = "image"
REFERENCE_INPUT_NAME = "reference"


class _ContractOutput(nn.Module):
    """Wraps a logit network so that it returns what the contract's output kind says."""

    def __init__(self, model: nn.Module, output: str, channels: int) -> None:
        super().__init__()
        self.model = model
        self.output = output
        self.two_class = channels == 2

    def forward(self, image: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        logits = self.model(image if reference is None else torch.cat([image, reference], dim=1))
        if self.output in ("logits2", "log_gain"):
            return logits
        if self.two_class:
            logits = logits[:, 1:2] - logits[:, 0:1]
        return torch.sigmoid(logits) if self.output == "probability" else logits


def export_onnx(
    model: nn.Module,
    path: str | os.PathLike[str],
    *,
    contract: ModelContract,
    opset: int = 17,
    metadata: Mapping[str, object] | None = None,
    sample_size: tuple[int, int] = (128, 128),
) -> Path:
    """Write ``model`` as an ONNX file that :class:`~caustic_ros.core.segmentation.OnnxSegmenter` loads.

    Args:
        model: a network from :func:`~caustic_ros.train.architectures.build_model`
            (returns ``(N, 1, H, W)`` caustic logits or ``(N, 2, H, W)`` class logits).
        path: the ONNX file to write; written to a temporary file first and renamed, so
            a failed export leaves no partial file.
        contract: input normalisation and output kind; ``contract.output`` must be
            ``probability``, ``logit`` or ``logits2`` and match the network.
        opset: ONNX opset.
        metadata: training facts (architecture, dataset, seed, epochs, metrics);
            stored as strings under ``caustic_ros.train.<key>``.
        sample_size: ``(H, W)`` of the tracing input; the exported axes stay dynamic.

    Returns:
        The written path.

    Raises:
        ModelError: the network's output does not fit the contract or export fails.
    """
    import onnx

    path = Path(path)
    multiple = contract.size_multiple
    height = -(-sample_size[0] // multiple) * multiple
    width = -(-sample_size[1] // multiple) * multiple
    sample = torch.rand(1, 3, height, width)
    inputs: tuple[torch.Tensor, ...] = (sample, torch.rand(1, 1, height, width)) if contract.reference else (sample,)
    names = [INPUT_NAME, REFERENCE_INPUT_NAME][:len(inputs)]
    model = model.eval()
    with torch.no_grad():
        channels = model(torch.cat(inputs, dim=1)).shape[1]
        wrapped = _ContractOutput(model, contract.output, channels).eval()
        probe = wrapped(*inputs)
    expected_channels = 2 if contract.output == "logits2" else 1
    if probe.shape != (1, expected_channels, height, width):
        msg = (f"network output {tuple(probe.shape)} does not fit contract output {contract.output!r} "
               f"for input {tuple(sample.shape)}")
        raise ModelError(msg)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temp_name = tempfile.mkstemp(suffix=".onnx", dir=path.parent)
    os.close(handle)
    temp_path = Path(temp_name)
    # mkstemp makes the file private; a model is a shareable artefact, so honour the umask instead.
    umask = os.umask(0)
    os.umask(umask)
    temp_path.chmod(0o666 & ~umask)
    try:
        with torch.no_grad():
            torch.onnx.export(
                wrapped, inputs, str(temp_path), dynamo=False, opset_version=opset,
                input_names=names, output_names=[contract.output],
                dynamic_axes={**{name: {0: "batch", 2: "height", 3: "width"} for name in names},
                              contract.output: {0: "batch", 2: "height", 3: "width"}},
                do_constant_folding=True,
            )
        proto = onnx.load(str(temp_path))
        entries = dict(contract.to_metadata())
        for key, value in (metadata or {}).items():
            entries[TRAINING_METADATA_PREFIX + key] = str(value)
        del proto.metadata_props[:]
        for key, value in entries.items():
            proto.metadata_props.add(key=key, value=value)
        proto.producer_name = "caustic_ros.train"
        proto.doc_string = f"caustic segmentation, architecture {contract.architecture}, output {contract.output}"
        onnx.checker.check_model(proto)
        onnx.save(proto, str(temp_path))
        temp_path.replace(path)
    except ModelError:
        raise
    except Exception as exc:  # torch.onnx and onnx raise many untyped errors
        msg = f"cannot export {contract.architecture} to {path}: {str(exc).splitlines()[0] if str(exc) else exc!r}"
        raise ModelError(msg) from None
    finally:
        temp_path.unlink(missing_ok=True)
    return path


def read_training_metadata(path: str | os.PathLike[str]) -> dict[str, str]:
    """The ``caustic_ros.train.*`` entries of an exported file, prefix removed."""
    import onnx

    proto = onnx.load(str(path), load_external_data=False)
    return {entry.key[len(TRAINING_METADATA_PREFIX):]: entry.value for entry in proto.metadata_props
            if entry.key.startswith(TRAINING_METADATA_PREFIX)}
