"""Caustic segmentation networks (paper Sec. 3.1 and 4.1) and the project's real-time one.

Every network built here maps an ``(N, 3, H, W) float32`` RGB image scaled to 0..1
(``causticnet_video``: ``(N, 4, H, W)``, the image and its temporal reference's
luminance) to logits of the same height and width:

* ``(N, 1, H, W)`` caustic logit for the project's own networks (``causticnet``,
  ``unet``, ``segnet``); the exported ONNX adds the sigmoid and declares
  ``output = probability``.
* ``(N, 1, H, W)`` log caustic gain for ``causticnet_gain``, exported as ``output = log_gain``.
* ``(N, 2, H, W)`` (non-caustic, caustic) logits for the torchvision FCN/DeepLabV3
  models of the paper; exported as ``output = logits2``.

:func:`caustic_logit` turns either into the one-channel caustic logit the loss uses
(for two classes, softmax cross-entropy equals BCE on ``logit_1 - logit_0``).
"""

from __future__ import annotations

import dataclasses
import math

import torch
import torch.nn.functional as F
from torch import nn

from caustic_ros.core.light_field import GAIN_LOGIT_SCALE, GAIN_THRESHOLD
from caustic_ros.core.model_contract import REFERENCE_KIND, ModelContract
from caustic_ros.errors import ConfigError

#: Every architecture :func:`build_model` knows; the first is the default.
ARCHITECTURES = (
    "causticnet",
    "causticnet_video",
    "causticnet_gain",
    "causticnet_gain_fullres",
    "unet",
    "segnet",
    "fcn_resnet50",
    "fcn_resnet101",
    "deeplabv3_resnet50",
    "deeplabv3_resnet101",
)
DEFAULT_ARCHITECTURE = ARCHITECTURES[0]


@dataclasses.dataclass(frozen=True)
class ArchitectureInfo:
    """What the exporter and the trainer need to know about an architecture.

    Attributes:
        name: one of :data:`ARCHITECTURES`.
        output: the contract output kind of the exported model (``probability`` or
            ``logits2``).
        size_multiple: input height and width must be multiples of this; the segmenter
            reflect-pads to it.
        paper: whether the paper trained this network (Table 1).
        reference: the network also takes the temporal reference (the darkest registered
            luminance of earlier frames, :mod:`caustic_ros.core.temporal`) as a fourth
            input channel; exported as a second input ``reference``.
    """

    name: str
    output: str
    size_multiple: int
    paper: bool
    reference: bool = False

    def contract(self) -> ModelContract:
        """The ONNX I/O contract of this architecture's exported model (RGB / 255 input)."""
        return ModelContract(output=self.output, size_multiple=self.size_multiple, architecture=self.name,
                             reference=REFERENCE_KIND if self.reference else "")


_INFO = {
    "causticnet": ArchitectureInfo("causticnet", "probability", 1, False),
    "causticnet_video": ArchitectureInfo("causticnet_video", "probability", 1, False, reference=True),
    # Padded to a multiple of its coarsest stride: an odd-sized input made the stride-2
    # stages sample the last row and column unevenly, a line along the border of the mask.
    "causticnet_gain": ArchitectureInfo("causticnet_gain", "log_gain", 8, False),
    "causticnet_gain_fullres": ArchitectureInfo("causticnet_gain_fullres", "log_gain", 8, False),
    "unet": ArchitectureInfo("unet", "probability", 16, True),
    "segnet": ArchitectureInfo("segnet", "probability", 32, True),
    "fcn_resnet50": ArchitectureInfo("fcn_resnet50", "logits2", 1, True),
    "fcn_resnet101": ArchitectureInfo("fcn_resnet101", "logits2", 1, True),
    "deeplabv3_resnet50": ArchitectureInfo("deeplabv3_resnet50", "logits2", 1, True),
    "deeplabv3_resnet101": ArchitectureInfo("deeplabv3_resnet101", "logits2", 1, True),
}


def architecture_info(name: str) -> ArchitectureInfo:
    """Look up an architecture; raises :class:`ConfigError` for unknown names."""
    try:
        return _INFO[name]
    except KeyError:
        msg = f"unknown architecture {name!r}; choose one of {', '.join(ARCHITECTURES)}"
        raise ConfigError(msg) from None


def build_model(name: str = DEFAULT_ARCHITECTURE) -> nn.Module:
    """Build an untrained network by name (no pretrained weights are downloaded).

    Returns:
        A module whose ``forward`` takes ``(N, 3, H, W)`` float32 and returns logits,
        see the module docstring.

    Raises:
        ConfigError: ``name`` is not in :data:`ARCHITECTURES`.
    """
    architecture_info(name)
    if name == "causticnet":
        return CausticNet()
    if name == "causticnet_video":
        return CausticNet(in_channels=4)
    if name == "causticnet_gain":
        return CausticNet()
    if name == "causticnet_gain_fullres":
        return CausticNet(full_resolution_head=True)
    if name == "unet":
        return UNet()
    if name == "segnet":
        return SegNet()
    return _TorchvisionSegmentation(name)


def caustic_logit(output: torch.Tensor, kind: str = "probability") -> torch.Tensor:
    """``(N, 1 or 2, H, W)`` network output of contract output ``kind`` -> ``(N, 1, H, W)``
    caustic logit (for ``log_gain``: that of the mask at the default gain threshold)."""
    if kind == "log_gain":
        return (output - math.log1p(GAIN_THRESHOLD)) / GAIN_LOGIT_SCALE
    if output.shape[1] == 2:
        return output[:, 1:2] - output[:, 0:1]
    return output


# --------------------------------------------------------------------------------------
# CausticNet: the real-time default.


def _conv_bn_relu(in_ch: int, out_ch: int, *, stride: int = 1, kernel: int = 3) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(in_ch, out_ch, kernel, stride=stride, padding=kernel // 2, bias=False),
        nn.BatchNorm2d(out_ch),
        nn.ReLU(inplace=True),
    )


class SeparableBlock(nn.Module):
    """Depthwise 3x3 (optionally dilated or strided) + pointwise 1x1, BN, ReLU.

    With equal channels and stride 1 the block is residual, so deep stacks of dilated
    blocks train from scratch with plain SGD.
    """

    def __init__(self, in_ch: int, out_ch: int, *, stride: int = 1, dilation: int = 1) -> None:
        super().__init__()
        self.depthwise = nn.Conv2d(in_ch, in_ch, 3, stride=stride, padding=dilation, dilation=dilation,
                                   groups=in_ch, bias=False)
        self.depthwise_bn = nn.BatchNorm2d(in_ch)
        self.pointwise = nn.Conv2d(in_ch, out_ch, 1, bias=False)
        self.pointwise_bn = nn.BatchNorm2d(out_ch)
        self.residual = stride == 1 and in_ch == out_ch

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.depthwise_bn(self.depthwise(x)))
        y = self.pointwise_bn(self.pointwise(y))
        if self.residual:
            y = y + x
        return F.relu(y)


class CausticNet(nn.Module):
    """A small encoder-decoder for caustic networks, fast on two CPU cores.

    Layout (resolution relative to the input):

    * 1/2: a full 3x3 stride-2 convolution (16 ch) keeps the colour edges of thin
      (2-6 px) caustic lines; it is also the detail skip of the decoder.
    * 1/4: separable blocks, 32 ch (the second skip).
    * 1/8: 64 ch separable blocks with dilations 1, 2, 4, 8 and a global-context
      branch, giving a receptive field of several hundred pixels so that the network
      can judge a bright patch by its shape and surroundings (a caustic mesh versus a
      white stone, shell or target).
    * decoder: 1x1 projection to the skip's width, bilinear upsampling, addition and a
      separable block, back to 1/2, then a 1-channel logit that is bilinearly upsampled to the input size.
    * optional full-resolution head: a 3x3 convolution over the image and the upsampled
      logit (8 ch) and a 1x1 back to one channel, added to the upsampled logit. The 1/2
      resolution logit blurs the edges of 2-6 px lines, which a field divided out of the
      frame leaves as bright fringes; the head puts them back where the frame's own edges
      are. Its last layer starts at zero, so training starts from the plain network.

    Every upsampling uses the skip's own size, so any ``H, W`` works (no padding).
    """

    def __init__(self, width: int = 16, in_channels: int = 3, *, full_resolution_head: bool = False) -> None:
        super().__init__()
        c1, c2, c3 = width, 2 * width, 4 * width
        self.stem = _conv_bn_relu(in_channels, c1, stride=2)                                     # 1/2
        self.down2 = nn.Sequential(SeparableBlock(c1, c2, stride=2), SeparableBlock(c2, c2))  # 1/4
        self.down3 = SeparableBlock(c2, c3, stride=2)                                  # 1/8
        self.context = nn.Sequential(*(SeparableBlock(c3, c3, dilation=d) for d in (1, 2, 4, 8)))
        self.global_context = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(c3, c3, 1), nn.Sigmoid())
        # Project to the skip's width at the coarse resolution, then add: far cheaper than
        # concatenating and mixing at the fine one.
        self.project3 = nn.Sequential(nn.Conv2d(c3, c2, 1, bias=False), nn.BatchNorm2d(c2))
        self.fuse2 = SeparableBlock(c2, c2)
        self.project2 = nn.Sequential(nn.Conv2d(c2, c1, 1, bias=False), nn.BatchNorm2d(c1))
        self.fuse1 = SeparableBlock(c1, c1)
        self.head = nn.Conv2d(c1, 1, 1)
        self.full_resolution_head: nn.Module | None = None
        if full_resolution_head:
            head_width = 8
            last = nn.Conv2d(head_width, 1, 1)
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)
            self.full_resolution_head = nn.Sequential(_conv_bn_relu(in_channels + 1, head_width), last)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        half = self.stem(image)                      # (N, c1, H/2, W/2)
        quarter = self.down2(half)                   # (N, c2, H/4, W/4)
        eighth = self.context(self.down3(quarter))   # (N, c3, H/8, W/8)
        # Scene-level gain: overall brightness/turbidity changes how bright a caustic looks.
        eighth = eighth * self.global_context(eighth)
        up = F.interpolate(self.project3(eighth), size=quarter.shape[-2:], mode="bilinear", align_corners=False)
        quarter = self.fuse2(F.relu(up + quarter))
        up = F.interpolate(self.project2(quarter), size=half.shape[-2:], mode="bilinear", align_corners=False)
        half = self.fuse1(F.relu(up + half))
        logit = F.interpolate(self.head(half), size=image.shape[-2:], mode="bilinear", align_corners=False)
        if self.full_resolution_head is None:
            return logit
        return logit + self.full_resolution_head(torch.cat([image, logit], dim=1))


# --------------------------------------------------------------------------------------
# The paper's networks.


class UNet(nn.Module):
    """U-Net (Ronneberger et al. 2015) as trained in the paper, 4 poolings, bilinear up.

    ``H`` and ``W`` must be multiples of 16.
    """

    def __init__(self, base: int = 64) -> None:
        super().__init__()
        widths = [base, 2 * base, 4 * base, 8 * base, 16 * base]
        self.encoders = nn.ModuleList()
        in_ch = 3
        for width in widths:
            self.encoders.append(nn.Sequential(_conv_bn_relu(in_ch, width), _conv_bn_relu(width, width)))
            in_ch = width
        self.decoders = nn.ModuleList()
        for skip_width in reversed(widths[:-1]):
            self.decoders.append(nn.Sequential(_conv_bn_relu(in_ch + skip_width, skip_width),
                                               _conv_bn_relu(skip_width, skip_width)))
            in_ch = skip_width
        self.head = nn.Conv2d(in_ch, 1, 1)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        skips = []
        x = image
        for index, encoder in enumerate(self.encoders):
            if index:
                x = F.max_pool2d(x, 2)
            x = encoder(x)
            skips.append(x)
        for decoder, skip in zip(self.decoders, reversed(skips[:-1])):
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = decoder(torch.cat([x, skip], dim=1))
        return self.head(x)


class SegNet(nn.Module):
    """SegNet (Badrinarayanan et al. 2017): VGG16-BN encoder, decoder unpooling with the
    encoder's max-pooling indices. ``H`` and ``W`` must be multiples of 32."""

    _STAGES = ((64, 2), (128, 2), (256, 3), (512, 3), (512, 3))

    def __init__(self) -> None:
        super().__init__()
        self.encoders = nn.ModuleList()
        in_ch = 3
        for width, depth in self._STAGES:
            layers = [_conv_bn_relu(in_ch if i == 0 else width, width) for i in range(depth)]
            self.encoders.append(nn.Sequential(*layers))
            in_ch = width
        self.decoders = nn.ModuleList()
        reversed_stages = list(reversed(self._STAGES))
        for index, (width, depth) in enumerate(reversed_stages):
            out_ch = reversed_stages[index + 1][0] if index + 1 < len(reversed_stages) else 64
            layers = [_conv_bn_relu(width, width) for _ in range(depth - 1)]
            layers.append(_conv_bn_relu(width, out_ch))
            self.decoders.append(nn.Sequential(*layers))
        self.head = nn.Conv2d(64, 1, 3, padding=1)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = image
        pooled = []
        for encoder in self.encoders:
            x = encoder(x)
            before = x
            x, index = F.max_pool2d(x, 2, return_indices=True)
            pooled.append((before, index))
        for decoder, (before, index) in zip(self.decoders, reversed(pooled)):
            x = decoder(_max_unpool(x, index, before))
        return self.head(x)


def _max_unpool(x: torch.Tensor, index: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """``F.max_unpool2d`` as a scatter, which exports to ONNX (the aten op does not).

    Args:
        x: ``(N, C, h, w)`` pooled values.
        index: ``(N, C, h, w)`` int64 flat positions in the ``H * W`` plane of ``like``.
        like: ``(N, C, H, W)`` the tensor that was pooled; gives the output shape.
    """
    flat = torch.zeros_like(like).flatten(2)
    return flat.scatter(2, index.flatten(2), x.flatten(2)).view_as(like)


class _TorchvisionSegmentation(nn.Module):
    """A torchvision FCN/DeepLabV3 with 2 classes, returning its ``out`` logits only."""

    def __init__(self, name: str) -> None:
        super().__init__()
        from torchvision.models import segmentation

        factory = getattr(segmentation, name)
        self.net = factory(weights=None, weights_backbone=None, num_classes=2, aux_loss=False)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image)["out"]
