"""Count the floating-point operations of a segmentation network for one frame size.

FLOPs are multiply-adds x 2 of the convolution, transposed-convolution, linear and
matrix-multiply layers, which dominate these networks; element-wise layers (BN,
activations, resizes) are left out. :func:`onnx_flops` reads an exported file, so the
bench can report FLOPs per frame and GFLOP/s of the shipped model without torch;
:func:`torch_flops` counts a module directly.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np


@dataclasses.dataclass(frozen=True)
class FlopCount:
    """FLOPs of one forward pass of one ``height x width`` frame (batch 1)."""

    flops: int
    height: int
    width: int

    @property
    def gflops(self) -> float:
        return self.flops / 1e9


def onnx_flops(model_path: str | os.PathLike[str], height: int, width: int) -> FlopCount:
    """FLOPs of an ONNX segmentation model on a ``(1, 3, height, width)`` input (and a
    ``(1, 1, height, width)`` reference for video models).

    The output shape of every Conv/ConvTranspose/Gemm/MatMul node is found by running
    the model once on zeros with those tensors exposed as extra outputs, which works for
    any dynamic-shape graph onnxruntime can run.

    Raises:
        caustic_ros.errors.ModelError: the file cannot be read or run.
    """
    import onnx
    import onnxruntime as ort

    from caustic_ros.errors import ModelError

    try:
        proto = onnx.load(str(Path(model_path)))
    except Exception as exc:  # onnx raises DecodeError and OSError variants
        msg = f"cannot read ONNX model {model_path}: {exc}"
        raise ModelError(msg) from None
    graph = proto.graph
    counted = [node for node in graph.node if node.op_type in ("Conv", "ConvTranspose", "Gemm", "MatMul")]
    weights = {init.name: tuple(init.dims) for init in graph.initializer}
    initialised = {init.name for init in graph.initializer}
    feeds = {}
    for value in graph.input:
        if value.name in initialised:
            continue
        channels = value.type.tensor_type.shape.dim[1].dim_value or 3
        feeds[value.name] = np.zeros((1, channels, height, width), np.float32)
    existing = {output.name for output in graph.output} | set(feeds)
    for node in counted:
        for name in (node.input[0], node.output[0]):
            if name not in existing and name not in weights:
                graph.output.append(onnx.ValueInfoProto(name=name))
                existing.add(name)
    options = ort.SessionOptions()
    # Fusions would rename or remove the tensors exposed above.
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    options.intra_op_num_threads = 1
    try:
        session = ort.InferenceSession(proto.SerializeToString(), options, providers=["CPUExecutionProvider"])
        names = [output.name for output in session.get_outputs()]
        values = session.run(names, feeds)
    except Exception as exc:  # onnxruntime raises untyped errors
        msg = f"cannot run ONNX model {model_path} at {width}x{height}: {str(exc).splitlines()[0]}"
        raise ModelError(msg) from None
    shapes: dict[str, tuple[int, ...]] = dict(weights)
    shapes.update({name: value.shape for name, value in zip(names, values)})
    shapes.update({name: feed.shape for name, feed in feeds.items()})
    total = 0
    for node in counted:
        in_shape, out_shape = shapes[node.input[0]], shapes[node.output[0]]
        if node.op_type == "Conv":
            # weight (out, in / groups, kh, kw): each output sums in/groups * kh * kw products.
            total += 2 * int(np.prod(weights[node.input[1]][1:])) * int(np.prod(out_shape))
        elif node.op_type == "ConvTranspose":
            # weight (in, out / groups, kh, kw): each input scatters into out/groups * kh * kw.
            total += 2 * int(np.prod(weights[node.input[1]][1:])) * int(np.prod(in_shape))
        else:
            total += 2 * int(in_shape[-1]) * int(np.prod(out_shape))
    return FlopCount(flops=total, height=height, width=width)


def torch_flops(model: object, height: int, width: int, *, channels: int = 3) -> FlopCount:
    """FLOPs of a torch module on a ``(1, channels, height, width)`` input, counted with hooks."""
    import torch
    from torch import nn

    total = 0

    def conv_hook(module: nn.Module, _inputs: tuple, output: torch.Tensor) -> None:
        nonlocal total
        if isinstance(module, nn.ConvTranspose2d):
            x = _inputs[0]
            total += 2 * x.numel() * module.out_channels // module.groups * int(np.prod(module.kernel_size))
        else:
            per_output = module.in_channels // module.groups * int(np.prod(module.kernel_size))
            total += 2 * per_output * output.numel()

    def linear_hook(module: nn.Linear, _inputs: tuple, output: torch.Tensor) -> None:
        nonlocal total
        total += 2 * module.in_features * output.numel()

    handles = []
    assert isinstance(model, nn.Module)
    for module in model.modules():
        if isinstance(module, (nn.Conv2d, nn.ConvTranspose2d)):
            handles.append(module.register_forward_hook(conv_hook))
        elif isinstance(module, nn.Linear):
            handles.append(module.register_forward_hook(linear_hook))
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            model(torch.zeros(1, channels, height, width))
    finally:
        for handle in handles:
            handle.remove()
        model.train(was_training)
    return FlopCount(flops=total, height=height, width=width)
