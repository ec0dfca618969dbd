"""Small ResNet pieces shared by DepthNet and PoseNet: width scaling, normalisation choice, residual stages.

The residual blocks are torchvision's own ``BasicBlock`` (ResNet-18/34), built with arbitrary plane counts
so that a width multiplier can shrink the networks for CPU runs. Nothing here downloads weights.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torchvision.models.resnet import BasicBlock

__all__ = [
    "BLOCKS_PER_STAGE",
    "NORMS",
    "scaled",
    "gn_groups",
    "make_norm",
    "make_stage",
    "init_conv_",
    "zero_init_residual_",
]

#: Number of BasicBlocks in layer1..layer4 for the supported depths.
BLOCKS_PER_STAGE: dict[int, tuple[int, int, int, int]] = {18: (2, 2, 2, 2), 34: (3, 4, 6, 3)}

#: Accepted values of the ``norm`` keyword.
NORMS = ("group", "batch", "none")

#: GroupNorm rule: at most this many groups ...
GN_MAX_GROUPS = 32
#: ... and at least this many channels per group (fewer channels than this: one group).
GN_MIN_CHANNELS_PER_GROUP = 4


def scaled(channels: int, width: float) -> int:
    """Channel count of a layer after the width multiplier.

    Args:
        channels: channel count at width 1 (the published network).
        width: multiplier (> 0).

    Returns:
        ``max(1, round(channels * width))``.
    """
    return max(1, int(round(channels * width)))


def check_width(width: float, *, name: str = "width") -> float:
    """Validate a width multiplier and return it as float (raises ValueError when not finite and > 0)."""
    width = float(width)
    if not math.isfinite(width) or width <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {width!r}")
    return width


def check_layers(layers: int, *, name: str = "layers") -> int:
    """Validate a ResNet depth (18 or 34) and return it."""
    if layers not in BLOCKS_PER_STAGE:
        raise ValueError(f"{name} must be one of {sorted(BLOCKS_PER_STAGE)}, got {layers!r}")
    return int(layers)


def check_norm(norm: str, *, name: str = "norm") -> str:
    """Validate a normalisation name (one of :data:`NORMS`) and return it."""
    if norm not in NORMS:
        raise ValueError(f"{name} must be one of {NORMS}, got {norm!r}")
    return norm


def gn_groups(channels: int) -> int:
    """Number of GroupNorm groups for a layer with ``channels`` channels.

    Rule: the largest divisor of ``channels`` that is at most
    ``min(32, channels // 4)`` (at least 1). So every group holds >= 4 channels and there are never more
    than the 32 groups of the GroupNorm paper: 8 ch -> 2 groups, 64 -> 16, 128 and more -> 32,
    fewer than 8 ch -> 1 group (layer-norm over that layer).

    Args:
        channels: number of channels (>= 1).

    Returns:
        the group count, a divisor of ``channels``.
    """
    limit = max(1, min(GN_MAX_GROUPS, channels // GN_MIN_CHANNELS_PER_GROUP))
    for g in range(limit, 0, -1):
        if channels % g == 0:
            return g
    return 1


class ChannelBias(nn.Module):
    """A learnable per-channel additive bias; stands in for the norm layer when ``norm="none"``.

    torchvision's BasicBlock convolutions have no bias; with no normalisation this module gives each of
    them the bias that the normalisation's shift would otherwise provide. Input/output ``(B,C,H,W)``.
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Add the bias. Args: x (B,C,H,W). Returns: (B,C,H,W)."""
        return x + self.bias.view(1, -1, 1, 1)


def make_norm(norm: str, channels: int) -> nn.Module:
    """Normalisation layer for ``channels`` channels.

    Args:
        norm: ``"group"`` (GroupNorm, :func:`gn_groups` groups, affine), ``"batch"`` (BatchNorm2d with
            running statistics, as in Ma et al. and monodepth2) or ``"none"`` (:class:`ChannelBias`).
        channels: number of channels.

    Returns:
        the module.
    """
    check_norm(norm)
    if norm == "group":
        return nn.GroupNorm(gn_groups(channels), channels)
    if norm == "batch":
        return nn.BatchNorm2d(channels)
    return ChannelBias(channels)


def make_stage(inplanes: int, planes: int, blocks: int, *, stride: int, norm: str) -> nn.Sequential:
    """One ResNet stage (``layerN``) of torchvision ``BasicBlock`` s with arbitrary plane counts.

    The first block carries the stride and, when the stride or the channel count changes, the usual
    1x1-conv + norm projection shortcut (torchvision's layout).

    Args:
        inplanes: input channels.
        planes: output channels of every block.
        blocks: number of blocks.
        stride: stride of the first block (1 or 2).
        norm: see :func:`make_norm`.

    Returns:
        ``nn.Sequential`` mapping ``(B,inplanes,H,W)`` to ``(B,planes,ceil(H/stride),ceil(W/stride))``.
    """
    norm_layer = lambda c: make_norm(norm, c)  # noqa: E731
    downsample = None
    if stride != 1 or inplanes != planes:
        downsample = nn.Sequential(
            nn.Conv2d(inplanes, planes, kernel_size=1, stride=stride, bias=False), norm_layer(planes)
        )
    layers = [BasicBlock(inplanes, planes, stride=stride, downsample=downsample, norm_layer=norm_layer)]
    for _ in range(1, blocks):
        layers.append(BasicBlock(planes, planes, norm_layer=norm_layer))
    return nn.Sequential(*layers)


def _fan_in(module: nn.Module) -> int:
    w = module.weight
    k = w[0, 0].numel()
    if isinstance(module, nn.ConvTranspose2d):
        # weight is (in, out, kh, kw); each output pixel sums in * kh * kw / stride^2 terms on average
        stride = module.stride[0] * module.stride[1]
        return max(1, int(round(w.shape[0] * k / stride)))
    return w.shape[1] * k


def init_conv_(module: nn.Module, *, negative_slope: float = 0.0, scheme: str = "kaiming") -> None:
    """Initialise one Conv2d / ConvTranspose2d in place.

    Args:
        module: the layer.
        negative_slope: slope of the (leaky) ReLU that follows (0 for ReLU); sets the Kaiming gain.
        scheme: ``"kaiming"`` (normal, fan-in, gain ``sqrt(2/(1+slope^2))``; fan-in of a transposed conv is
            ``in*k*k/stride^2``) or ``"ma"`` (Ma et al.: N(0, 1e-3)). Biases are set to 0 in both.
    """
    if scheme == "ma":
        nn.init.normal_(module.weight, mean=0.0, std=1e-3)
    elif scheme == "kaiming":
        gain = math.sqrt(2.0 / (1.0 + negative_slope**2))
        nn.init.normal_(module.weight, mean=0.0, std=gain / math.sqrt(_fan_in(module)))
    else:
        raise ValueError(f"init must be 'kaiming' or 'ma', got {scheme!r}")
    if module.bias is not None:
        nn.init.zeros_(module.bias)


def zero_init_residual_(stage: nn.Sequential) -> None:
    """Make every BasicBlock of ``stage`` start as identity + ReLU (Goyal et al.'s zero-gamma trick).

    With a norm layer, its scale (``bn2.weight``) is set to 0; with ``norm="none"`` (``bn2`` is a
    :class:`ChannelBias`) the block's second convolution is zeroed instead.
    """
    for block in stage:
        if isinstance(block.bn2, ChannelBias):
            nn.init.zeros_(block.conv2.weight)
        else:
            nn.init.zeros_(block.bn2.weight)
