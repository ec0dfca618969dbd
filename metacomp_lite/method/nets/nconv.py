"""Normalized convolution (Eldesokey et al., "Confidence propagation through CNNs...", TPAMI 2019).

``NConv2d`` is a convolution of data with a confidence: the output is the confidence-weighted average of
the data in the window, plus a bias, and an output confidence. ``CoarseNet`` is NConv's unguided
multi-scale network (stacked NConv2d layers with weights shared across scales); it turns sparse depth into
a coarse dense depth map and its confidence.

Positivity of the weights is a reparameterisation evaluated inside ``forward`` (W = softplus_beta(V)
with V the stored parameter), never a hook or an in-place projection, so
``torch.func.functional_call`` with substituted ("fast") parameters and higher-order gradients work.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from scipy.stats import poisson
from torch import nn

__all__ = ["NConv2d", "CoarseNet", "poisson_kernel", "inverse_softplus"]


def poisson_kernel(kernel_size: int) -> np.ndarray:
    """NConv's Poisson init kernel: the outer product of two Poisson(mu = k/2) pmf vectors.

    Args:
        kernel_size: k.

    Returns:
        ``(k, k)`` float64 array, entry ``[i, j] = pmf(i; k/2) * pmf(j; k/2)`` for ``i, j = 0..k-1``.
    """
    p = poisson.pmf(np.arange(kernel_size), mu=kernel_size / 2.0)
    return np.outer(p, p)


def inverse_softplus(w: torch.Tensor, beta: float) -> torch.Tensor:
    """V with ``softplus_beta(V) = w`` for ``w > 0`` (numerically stable in float64 internally).

    Args:
        w: positive tensor (any shape).
        beta: softplus sharpness.

    Returns:
        tensor of ``w``'s shape and dtype.
    """
    if bool((w <= 0).any()):
        raise ValueError("inverse_softplus needs strictly positive values")
    x = beta * w.double()
    # log(expm1(x)) = x + log(1 - exp(-x)), stable for large x
    v = x + torch.log(-torch.expm1(-x))
    return (v / beta).to(w.dtype)


class NConv2d(nn.Module):
    """Normalized convolution layer with non-negative weights.

    With data x, confidence c and effective weights ``W = softplus_beta(V) >= 0``::

        denom = conv(c, W),  nomin = conv(x * c, W)
        x_out = nomin / (denom + eps) + b
        c_out = denom / sum(W)     (sum per output channel over in_channels x kH x kW; in [0, 1])

    Zero padding of x and c means "no measurement" outside the image. Where no confidence reaches a pixel,
    ``x_out = b`` and ``c_out = 0`` exactly (no NaN).

    Args:
        in_channels: input channels (of x and of c).
        out_channels: output channels.
        kernel_size: odd square kernel size k.
        padding: zero padding (k // 2 keeps the size).
        init: ``"poisson"`` (NConv's 'p': softplus_beta(V) = Poisson kernel + ``init_noise`` * U[0,1)) or
            ``"kaiming"`` (NConv's 'k': V ~ Kaiming-uniform, so W = softplus of it, which is what NConv's
            first training forward produces).
        beta: softplus sharpness (NConv: 10).
        bias_init: initial value of the bias b (NConv: 0.01), in the data's unit.
        init_noise: amplitude of the U[0,1) noise added to the Poisson kernel (NConv: 1; 0 gives the pure
            Poisson kernel). The noise breaks the symmetry between output channels.
        eps: the denominator's regulariser (see docs/decisions.md for why 1e-8, not NConv's 1e-20).
        channels_last: run the two convolutions in channels-last memory layout (same result to float
            rounding; ~2x faster fwd+bwd on CPU for these 1-4 channel convolutions). Off by default.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        *,
        padding: int,
        init: str = "poisson",
        beta: float = 10.0,
        bias_init: float = 0.01,
        init_noise: float = 1.0,
        eps: float = 1e-8,
        channels_last: bool = False,
    ) -> None:
        super().__init__()
        if in_channels < 1 or out_channels < 1 or kernel_size < 1:
            raise ValueError("NConv2d: in_channels, out_channels and kernel_size must be >= 1")
        if init not in ("poisson", "kaiming"):
            raise ValueError(f"NConv2d: init must be 'poisson' or 'kaiming', got {init!r}")
        if beta <= 0 or eps <= 0:
            raise ValueError("NConv2d: beta and eps must be > 0")
        self.in_channels = in_channels
        self.out_channels = out_channels
        self.kernel_size = kernel_size
        self.padding = padding
        self.beta = float(beta)
        self.eps = float(eps)
        self.init = init
        self.channels_last = bool(channels_last)
        # V: the unconstrained stored parameter; the layer's weights are softplus_beta(V).
        self.weight_raw = nn.Parameter(torch.empty(out_channels, in_channels, kernel_size, kernel_size))
        self.bias = nn.Parameter(torch.full((out_channels,), float(bias_init)))
        self.reset_parameters(init_noise=init_noise)

    @torch.no_grad()
    def reset_parameters(self, *, init_noise: float = 1.0) -> None:
        """Re-draw the raw weights (see the class docstring for the schemes); the bias is left alone."""
        if self.init == "poisson":
            w = torch.from_numpy(poisson_kernel(self.kernel_size)).to(self.weight_raw.dtype)
            w = w.expand_as(self.weight_raw).clone()
            if init_noise:
                w = w + init_noise * torch.rand_like(w)
            self.weight_raw.copy_(inverse_softplus(w, self.beta))
        else:
            nn.init.kaiming_uniform_(self.weight_raw, a=math.sqrt(5))

    def effective_weight(self, weight_raw: torch.Tensor | None = None) -> torch.Tensor:
        """The non-negative weights ``softplus_beta(V)``, shape ``(out, in, k, k)``."""
        v = self.weight_raw if weight_raw is None else weight_raw
        return F.softplus(v, beta=self.beta)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalized convolution.

        Args:
            x: data ``(B, in, H, W)`` (any unit; the output has the same unit).
            c: confidence ``(B, in, H, W)`` in [0, 1].

        Returns:
            ``(x_out, c_out)``, each ``(B, out, H', W')`` (``H' = H + 2*padding - k + 1``); c_out in [0, 1].
        """
        if x.shape != c.shape or x.dim() != 4 or x.shape[1] != self.in_channels:
            raise ValueError(
                f"NConv2d expects x and c of equal shape (B,{self.in_channels},H,W), "
                f"got {tuple(x.shape)} and {tuple(c.shape)}"
            )
        w = self.effective_weight()
        xc = x * c
        if self.channels_last:
            c = c.contiguous(memory_format=torch.channels_last)
            xc = xc.contiguous(memory_format=torch.channels_last)
        denom = F.conv2d(c, w, padding=self.padding).clamp_min(0.0)
        nomin = F.conv2d(xc, w, padding=self.padding)
        if self.channels_last:
            denom, nomin = denom.contiguous(), nomin.contiguous()
        x_out = nomin / (denom + self.eps) + self.bias.view(1, -1, 1, 1)
        w_sum = w.sum(dim=(1, 2, 3)).clamp_min(self.eps).view(1, -1, 1, 1)
        c_out = (denom / w_sum).clamp(0.0, 1.0)
        return x_out, c_out

    def extra_repr(self) -> str:
        return (
            f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, "
            f"padding={self.padding}, beta={self.beta}, init={self.init!r}"
        )


def _downsample(x: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """NConv's downsampling: 2x2 max-pool of c, x taken at the argmax (per channel), pooled c / 4.

    Args:
        x, c: ``(B, C, H, W)`` with even H and W.

    Returns:
        ``(x_ds, c_ds)``, each ``(B, C, H/2, W/2)``.
    """
    c_ds, idx = F.max_pool2d(c, kernel_size=2, stride=2, return_indices=True)
    b, ch, h, w = idx.shape
    x_ds = torch.gather(x.flatten(2), 2, idx.flatten(2)).view(b, ch, h, w)
    return x_ds, c_ds / 4.0


def _upsample(t: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Nearest-neighbour upsampling to ``size`` (exact x2 here). Args: t (B,C,h,w). Returns (B,C,*size)."""
    return F.interpolate(t, size=size, mode="nearest", align_corners=None)


class CoarseNet(nn.Module):
    """NConv's unguided multi-scale network: sparse depth -> coarse dense depth and its confidence.

    Layers (``n = num_channels``): nconv1 1->n 5x5; nconv2, nconv3 n->n 5x5; nconv4..6 2n->n 3x3; nconv7
    n->1 1x1 (Kaiming init, the rest Poisson). nconv2 is applied at four scales and nconv3 at two (weights
    shared across scales); scales are linked by :func:`_downsample` and nearest upsampling of x and c with
    concatenation of the skip.

    Any H, W: the input is zero-padded at the bottom/right to a multiple of 8 (three 2x poolings) with
    confidence 0 there (padding is "no measurement", so the padded pixels only add empty cells), and the
    output is cropped back.

    Args:
        num_channels: n (NConv: 2).
        beta, eps, init_noise, bias_init, channels_last: passed to every :class:`NConv2d`.
    """

    def __init__(
        self,
        num_channels: int = 2,
        *,
        beta: float = 10.0,
        eps: float = 1e-8,
        init_noise: float = 1.0,
        bias_init: float = 0.01,
        channels_last: bool = False,
    ) -> None:
        super().__init__()
        n = int(num_channels)
        if n < 1:
            raise ValueError(f"CoarseNet: num_channels must be >= 1, got {num_channels!r}")
        self.num_channels = n
        self.beta, self.eps, self.init_noise, self.bias_init = float(beta), float(eps), float(init_noise), float(bias_init)
        self.channels_last = bool(channels_last)
        kw = dict(beta=beta, eps=eps, bias_init=bias_init, init_noise=init_noise, channels_last=channels_last)
        self.nconv1 = NConv2d(1, n, 5, padding=2, init="poisson", **kw)
        self.nconv2 = NConv2d(n, n, 5, padding=2, init="poisson", **kw)
        self.nconv3 = NConv2d(n, n, 5, padding=2, init="poisson", **kw)
        self.nconv4 = NConv2d(2 * n, n, 3, padding=1, init="poisson", **kw)
        self.nconv5 = NConv2d(2 * n, n, 3, padding=1, init="poisson", **kw)
        self.nconv6 = NConv2d(2 * n, n, 3, padding=1, init="poisson", **kw)
        self.nconv7 = NConv2d(n, 1, 1, padding=0, init="kaiming", **kw)

    def forward(self, sparse: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Densify a sparse depth map.

        Args:
            sparse: ``(B, 1, H, W)`` metres, 0 = no measurement; input confidence is ``sparse > 0``.

        Returns:
            ``(coarse, confidence)``: ``(B, 1, H, W)`` metres and ``(B, 1, H, W)`` in [0, 1]. With no valid
            point at all, coarse = nconv7's bias and confidence = 0 everywhere.
        """
        if sparse.dim() != 4 or sparse.shape[1] != 1:
            raise ValueError(f"CoarseNet expects sparse depth (B,1,H,W), got {tuple(sparse.shape)}")
        h, w = sparse.shape[-2:]
        ph, pw = (-h) % 8, (-w) % 8
        c0 = (sparse > 0).to(sparse.dtype)
        x0 = sparse * c0
        if ph or pw:
            x0 = F.pad(x0, (0, pw, 0, ph), mode="constant", value=0.0)
            c0 = F.pad(c0, (0, pw, 0, ph), mode="constant", value=0.0)

        x1, c1 = self.nconv1(x0, c0)
        x1, c1 = self.nconv2(x1, c1)
        x1, c1 = self.nconv3(x1, c1)
        # scale 1/2
        x2, c2 = self.nconv2(*_downsample(x1, c1))
        x2, c2 = self.nconv3(x2, c2)
        # scale 1/4
        x3, c3 = self.nconv2(*_downsample(x2, c2))
        # scale 1/8
        x4, c4 = self.nconv2(*_downsample(x3, c3))
        # back up, concatenating the skips (x and c separately)
        s3, s2, s1 = x3.shape[-2:], x2.shape[-2:], x1.shape[-2:]
        x34, c34 = self.nconv4(torch.cat((x3, _upsample(x4, s3)), 1), torch.cat((c3, _upsample(c4, s3)), 1))
        x23, c23 = self.nconv5(
            torch.cat((x2, _upsample(x34, s2)), 1), torch.cat((c2, _upsample(c34, s2)), 1)
        )
        xo, co = self.nconv6(torch.cat((_upsample(x23, s1), x1), 1), torch.cat((_upsample(c23, s1), c1), 1))
        xo, co = self.nconv7(xo, co)
        return xo[..., :h, :w], co[..., :h, :w]
