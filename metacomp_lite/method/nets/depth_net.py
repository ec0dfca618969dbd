"""DepthNet: Ma et al.'s self-supervised sparse-to-dense network (ICRA 2019), with a width multiplier.

Layout (channel counts at width 1; every count is multiplied by ``width``):

- first layer: separate 3x3 branches, depth 1->16 and image 3->48, concatenated (64);
- encoder: ResNet-18/34 ``layer1..layer4`` without the stem and max-pool (layer1 at full resolution):
  64 @ 1, 128 @ 1/2, 256 @ 1/4, 512 @ 1/8, then ``conv6`` 512->512 3x3 stride 2 (1/16);
- decoder: 3x3 stride-2 transposed convolutions with skip concatenations
  convt5 512->256 (+conv5 = 768), convt4 768->128 (+conv4 = 384), convt3 384->64 (+conv3 = 192),
  convt2 192->64 (+conv2 = 128), convt1 (stride 1) 128->64 (+conv1 = 128), final 1x1 128->1 with bias.

Decoder / first-layer blocks are conv -> norm -> LeakyReLU(0.2) as in Ma's code; the ResNet blocks are
torchvision ``BasicBlock`` s. See docs/decisions.md for every choice made here.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from metacomp_lite.method.nets.resnet import (
    BLOCKS_PER_STAGE,
    check_layers,
    check_norm,
    check_width,
    init_conv_,
    make_norm,
    make_stage,
    scaled,
    zero_init_residual_,
)

__all__ = ["DEPTH_ENCODINGS", "DEPTH_INPUTS", "DepthNet", "IMAGE_MEAN", "IMAGE_STD"]

#: DepthNet's depth inputs: the dense map (CoarseNet's, or the sparse map without CoarseNet), optionally with the
#: sparse map (metres / depth_scale) and CoarseNet's confidence ([0, 1]) as further channels of the depth branch.
DEPTH_INPUTS = ("dense", "dense+sparse", "dense+confidence", "dense+sparse+confidence")

#: How DepthNet's depth channels (the dense map and the sparse one) are encoded before its first layer, for a depth
#: d in metres and ``depth_scale`` s: ``"linear"`` d / s (Ma's; the default), ``"log"`` log(1 + d / s) (0 stays 0, the
#: far range compressed) and ``"inverse"`` s / max(d, residual_floor) where d > 0, else 0 (inverse depth, near range
#: spread out). docs/decisions.md, "What limits DepthNet".
DEPTH_ENCODINGS = ("linear", "log", "inverse")

#: Image normalisation (monodepth2's): (x - 0.45) / 0.225 for x in [0, 1].
IMAGE_MEAN = 0.45
IMAGE_STD = 0.225

_SLOPE = 0.2  # LeakyReLU slope of Ma's conv_bn_relu blocks


class _ConvNormAct(nn.Sequential):
    """(Transposed) convolution, then norm, then LeakyReLU(0.2); the conv has a bias only without a norm."""

    def __init__(self, cin, cout, k, *, stride=1, padding=1, output_padding=0, norm="group", transposed=False):
        use_norm = norm != "none"
        if transposed:
            conv = nn.ConvTranspose2d(
                cin, cout, k, stride=stride, padding=padding, output_padding=output_padding, bias=not use_norm
            )
        else:
            conv = nn.Conv2d(cin, cout, k, stride=stride, padding=padding, bias=not use_norm)
        layers = [conv]
        if use_norm:
            layers.append(make_norm(norm, cout))
        layers.append(nn.LeakyReLU(_SLOPE, inplace=False))
        super().__init__(*layers)


class DepthNet(nn.Module):
    """Sparse/coarse depth + RGB -> dense depth (Ma et al.'s DepthCompletionNet, width-scalable).

    Args:
        layers: ResNet depth of the encoder, 18 or 34 (Ma: 34; the paper's cited net).
        width: channel multiplier (1 = the published network, 0.125 gives 8/16/32/64 stage widths).
        norm: ``"group"`` (default; GroupNorm, see ``resnet.gn_groups``), ``"batch"`` (Ma's BatchNorm) or
            ``"none"``. With ``"group"``/``"none"`` the depth branch of the first layer has no normalisation
            (a per-sample normalisation of a feature linear in depth would erase the metric scale);
            ``"batch"`` reproduces Ma exactly (BatchNorm there too).
        depth_scale: the depth input is divided by this (metres), so it is O(1) like the normalised image;
            also sets the initial output (the final bias makes the untrained output ~``depth_scale`` m).
        output_gain: the output is ``output_gain * y`` (Ma: 100), y the final 1x1 conv.
        eval_clamp: ``None`` (default): the same linear output in train and eval mode. A float m reproduces
            Ma's eval-only clamp ``relu(output - m) + m`` (Ma: 0.9), applied in eval mode only.
        init: ``"kaiming"`` (default: Kaiming-normal convs, zero-initialised residual branches, final layer
            N(0, 1/(output_gain*sqrt(fan_in))) so the initial output varies by ~1 m) or ``"ma"``
            (N(0, 1e-3) everywhere, zero biases, as Ma's ``init_weights``).
        pad_multiple: inputs are replicate-padded bottom/right to a multiple of this (16: four stride-2
            stages) and the output is cropped back.
        output: ``"linear"`` (default; Ma's ``output_gain * y``, the paper's network) or ``"residual"``: a
            multiplicative correction of the dense depth input, ``depth * exp(residual_gain * y)`` with the
            final layer initialised to zero, so the untrained network returns its input map (CoarseNet's)
            and the image pathway can only refine it (docs/decisions.md, "Competent pre-trained models").
        residual_gain: the log-depth gain of ``"residual"`` (0.1: a unit of y is a 10 % change of depth).
        residual_floor: metres; the reference map of ``"residual"`` is ``max(depth, residual_floor)``.
        depth_input: one of :data:`DEPTH_INPUTS`: ``"dense"`` (default: the one depth map given, CoarseNet's or
            the sparse map), ``"dense+sparse"`` (the sparse map too, as a second depth channel; Ma feeds the
            sparse map), ``"dense+confidence"`` (CoarseNet's confidence in [0, 1] as a second channel) or
            ``"dense+sparse+confidence"`` (both: three channels).
        depth_encoding: one of :data:`DEPTH_ENCODINGS`: how the depth channels are scaled before the first layer
            (``"linear"``: d / depth_scale, the default; ``"log"``: log(1 + d / depth_scale); ``"inverse"``:
            depth_scale / max(d, residual_floor), 0 where d = 0). The confidence channel is never encoded.
    """

    def __init__(
        self,
        *,
        layers: int = 18,
        width: float = 1.0,
        norm: str = "group",
        depth_scale: float = 10.0,
        output_gain: float = 100.0,
        eval_clamp: float | None = None,
        init: str = "kaiming",
        pad_multiple: int = 16,
        output: str = "linear",
        residual_gain: float = 0.1,
        residual_floor: float = 0.5,
        depth_input: str = "dense",
        depth_encoding: str = "linear",
    ) -> None:
        super().__init__()
        layers = check_layers(layers)
        width = check_width(width)
        norm = check_norm(norm)
        if not (depth_scale > 0 and math.isfinite(depth_scale)):
            raise ValueError(f"DepthNet: depth_scale must be > 0 (metres), got {depth_scale!r}")
        if not (output_gain > 0 and math.isfinite(output_gain)):
            raise ValueError(f"DepthNet: output_gain must be > 0, got {output_gain!r}")
        if init not in ("kaiming", "ma"):
            raise ValueError(f"DepthNet: init must be 'kaiming' or 'ma', got {init!r}")
        if pad_multiple < 16 or pad_multiple % 16:
            raise ValueError(f"DepthNet: pad_multiple must be a positive multiple of 16, got {pad_multiple!r}")
        self.layers, self.width, self.norm = layers, width, norm
        self.depth_scale, self.output_gain = float(depth_scale), float(output_gain)
        self.eval_clamp = None if eval_clamp is None else float(eval_clamp)
        self.init, self.pad_multiple = init, int(pad_multiple)
        if output not in ("linear", "residual"):
            raise ValueError(f"DepthNet: output must be 'linear' or 'residual', got {output!r}")
        if depth_input not in DEPTH_INPUTS:
            raise ValueError(f"DepthNet: depth_input must be one of {DEPTH_INPUTS}, got {depth_input!r}")
        if not (residual_gain > 0 and math.isfinite(residual_gain)) or not residual_floor > 0:
            raise ValueError(f"DepthNet: residual_gain and residual_floor must be > 0, got "
                             f"{residual_gain!r}, {residual_floor!r}")
        if depth_encoding not in DEPTH_ENCODINGS:
            raise ValueError(f"DepthNet: depth_encoding must be one of {DEPTH_ENCODINGS}, got {depth_encoding!r}")
        self.output, self.depth_input, self.depth_encoding = output, depth_input, depth_encoding
        self.residual_gain, self.residual_floor = float(residual_gain), float(residual_floor)

        c_d, c_img = scaled(16, width), scaled(48, width)
        c1, c2, c3, c4 = (scaled(c, width) for c in (64, 128, 256, 512))
        d_norm = "batch" if norm == "batch" else "none"
        self.conv1_d = _ConvNormAct(1 + depth_input.count("+"), c_d, 3, norm=d_norm)
        self.conv1_img = _ConvNormAct(3, c_img, 3, norm=norm)
        n1, n2, n3, n4 = BLOCKS_PER_STAGE[layers]
        self.layer1 = make_stage(c_d + c_img, c1, n1, stride=1, norm=norm)
        self.layer2 = make_stage(c1, c2, n2, stride=2, norm=norm)
        self.layer3 = make_stage(c2, c3, n3, stride=2, norm=norm)
        self.layer4 = make_stage(c3, c4, n4, stride=2, norm=norm)
        self.conv6 = _ConvNormAct(c4, c4, 3, stride=2, norm=norm)
        up = dict(stride=2, padding=1, output_padding=1, norm=norm, transposed=True)
        self.convt5 = _ConvNormAct(c4, c3, 3, **up)
        self.convt4 = _ConvNormAct(c3 + c4, c2, 3, **up)
        self.convt3 = _ConvNormAct(c2 + c3, c1, 3, **up)
        self.convt2 = _ConvNormAct(c1 + c2, c1, 3, **up)
        self.convt1 = _ConvNormAct(c1 + c1, c1, 3, stride=1, padding=1, norm=norm, transposed=True)
        self.convtf = nn.Conv2d(c1 + c_d + c_img, 1, kernel_size=1, bias=True)
        self._init_weights()

    # ------------------------------------------------------------------ init
    @torch.no_grad()
    def _init_weights(self) -> None:
        for name, m in self.named_modules():
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
                in_resnet = name.startswith("layer")
                init_conv_(m, negative_slope=0.0 if in_resnet else _SLOPE, scheme=self.init)
            elif isinstance(m, (nn.GroupNorm, nn.BatchNorm2d)):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        if self.init == "kaiming":
            for stage in (self.layer1, self.layer2, self.layer3, self.layer4):
                zero_init_residual_(stage)
            fan_in = self.convtf.in_channels
            nn.init.normal_(self.convtf.weight, 0.0, 1.0 / (self.output_gain * math.sqrt(fan_in)))
            nn.init.constant_(self.convtf.bias, self.depth_scale / self.output_gain)
        if self.output == "residual":  # y = 0 at init: the network starts as the identity on its depth input
            nn.init.zeros_(self.convtf.weight)
            nn.init.zeros_(self.convtf.bias)

    # ------------------------------------------------------------------ forward
    def encode_depth(self, depth: torch.Tensor) -> torch.Tensor:
        """A depth channel (metres, 0 = none) as the first layer sees it (``depth_encoding``; dimensionless)."""
        if self.depth_encoding == "log":
            return torch.log1p(depth.clamp_min(0.0) / self.depth_scale)
        if self.depth_encoding == "inverse":
            return torch.where(depth > 0, self.depth_scale / depth.clamp_min(self.residual_floor),
                               torch.zeros_like(depth))
        return depth / self.depth_scale

    def forward(self, image: torch.Tensor, depth: torch.Tensor, sparse: torch.Tensor | None = None,
                confidence: torch.Tensor | None = None) -> torch.Tensor:
        """Predict dense depth.

        Args:
            image: ``(B, 3, H, W)`` RGB in [0, 1].
            depth: ``(B, 1, H, W)`` metres (sparse with 0 = none, or CoarseNet's dense map).
            sparse: ``(B, 1, H, W)`` metres, 0 = none; required by the ``depth_input`` s with ``sparse``, else
                ignored.
            confidence: ``(B, 1, H, W)`` in [0, 1], CoarseNet's; required by the ``depth_input`` s with
                ``confidence``, else ignored.

        Returns:
            ``(B, 1, H, W)`` depth in metres (linear output, may be <= 0 early in training unless
            ``eval_clamp`` is set and the module is in eval mode).
        """
        if image.dim() != 4 or image.shape[1] != 3:
            raise ValueError(f"DepthNet expects image (B,3,H,W), got {tuple(image.shape)}")
        if depth.dim() != 4 or depth.shape[1] != 1:
            raise ValueError(f"DepthNet expects depth (B,1,H,W), got {tuple(depth.shape)}")
        if image.shape[0] != depth.shape[0] or image.shape[-2:] != depth.shape[-2:]:
            raise ValueError(
                f"DepthNet: image {tuple(image.shape)} and depth {tuple(depth.shape)} differ in B, H or W"
            )
        h, w = image.shape[-2:]
        ph, pw = (-h) % self.pad_multiple, (-w) % self.pad_multiple
        x_img = (image - IMAGE_MEAN) / IMAGE_STD
        x_d = self.encode_depth(depth)
        if "sparse" in self.depth_input:
            if sparse is None or sparse.shape != depth.shape:
                raise ValueError(f"DepthNet(depth_input={self.depth_input!r}) needs sparse (B,1,H,W) of depth's "
                                 f"shape, got {None if sparse is None else tuple(sparse.shape)}")
            x_d = torch.cat((x_d, self.encode_depth(sparse)), 1)
        if "confidence" in self.depth_input:
            if confidence is None or confidence.shape != depth.shape:
                raise ValueError(f"DepthNet(depth_input={self.depth_input!r}) needs confidence (B,1,H,W) of depth's "
                                 f"shape, got {None if confidence is None else tuple(confidence.shape)}")
            x_d = torch.cat((x_d, confidence), 1)
        if ph or pw:
            x_img = F.pad(x_img, (0, pw, 0, ph), mode="replicate")
            x_d = F.pad(x_d, (0, pw, 0, ph), mode="replicate")

        conv1 = torch.cat((self.conv1_d(x_d), self.conv1_img(x_img)), 1)
        conv2 = self.layer1(conv1)
        conv3 = self.layer2(conv2)
        conv4 = self.layer3(conv3)
        conv5 = self.layer4(conv4)
        conv6 = self.conv6(conv5)
        y = torch.cat((self.convt5(conv6), conv5), 1)
        y = torch.cat((self.convt4(y), conv4), 1)
        y = torch.cat((self.convt3(y), conv3), 1)
        y = torch.cat((self.convt2(y), conv2), 1)
        y = torch.cat((self.convt1(y), conv1), 1)
        if self.output == "residual":
            ref = depth.clamp_min(self.residual_floor)
            return ref * torch.exp(self.residual_gain * self.convtf(y)[..., :h, :w])
        out = self.output_gain * self.convtf(y)
        if self.eval_clamp is not None and not self.training:
            out = F.relu(out - self.eval_clamp) + self.eval_clamp
        return out[..., :h, :w]
