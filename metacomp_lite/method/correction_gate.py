"""A gate on DepthNet's correction of its CoarseNet map, weighted by held-out sparse points (not in the paper).

DepthNet's final depth ``P`` and its input map ``C`` define a log-correction ``u = log(P / max(C, floor))`` (for the
residual output ``u = residual_gain * y`` exactly). The gate scores ``C' = max(C, floor) * exp(alpha * u)``: with
``alpha = 1`` the model's own final depth, with ``alpha = 0`` its CoarseNet map. ``alpha`` is read off the frame's own
input, never the ground truth: a second pass of the model sees the sparse depth without a random share of its
points (``share``), and at those held-out points the measured log-error of the map it makes without them,
``r = log(s / max(C_h, floor))``, is regressed on the correction it makes there, ``u_h``: ``alpha = sum(r u_h) /
sum(u_h^2)`` over the held-out points of every frame of the video so far (the current one included: causal, reset at
each video), clipped to ``[0, alpha_max]``. Where DepthNet's corrections move the map towards the held-out
measurements ``alpha`` stays near 1; where they are noise or point the wrong way it falls to 0 and the gate returns
the map. docs/decisions.md, "A gate on DepthNet's correction", holds the measurements and the choices.

``HeldoutGate`` keeps one video's running sums; ``HeldoutGate.predict(net, cur, index)`` is the gated depth of a frame
(metres). :func:`metacomp_lite.method.online.adapt_online` uses it for ``output="gated"``.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from metacomp_lite.method import defaults as DEF

__all__ = ["HeldoutGate", "hold_out", "gated_depth", "log_correction"]

#: metres; the map's floor when the model does not name one (the residual output's default ``residual_floor``)
DEF_FLOOR = 0.5


def hold_out(sparse: torch.Tensor, share: float, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Split a sparse depth map into the points shown and the points held out.

    Args:
        sparse: ``(B,1,H,W)`` metres, 0 = no point.
        share: the expected fraction of the points held out, in (0, 1).
        generator: the draw (one uniform number per pixel, on the CPU).

    Returns:
        ``(shown, held)``: ``shown`` is ``sparse`` with the held-out points set to 0 (metres); ``held`` a bool mask
        of the held-out points (a subset of ``sparse > 0``).
    """
    if not 0.0 < share < 1.0:
        raise ValueError(f"hold_out: share must be in (0, 1), got {share!r}")
    draw = torch.rand(sparse.shape, generator=generator, dtype=torch.float32).to(sparse.device)
    held = (sparse > 0) & (draw < share)
    return sparse.masked_fill(held, 0.0), held


def log_correction(final: torch.Tensor, coarse: torch.Tensor, floor: float) -> torch.Tensor:
    """``log(final / max(coarse, floor))``: DepthNet's correction of its map (dimensionless; ``floor`` in metres)."""
    return torch.log(final.clamp_min(1e-6) / coarse.clamp_min(floor))


def gated_depth(coarse: torch.Tensor, correction: torch.Tensor, alpha: float, floor: float) -> torch.Tensor:
    """``max(coarse, floor) * exp(alpha * correction)`` (metres): the map at 0, the final depth at 1."""
    return coarse.clamp_min(floor) * torch.exp(alpha * correction)


class HeldoutGate:
    """One video's held-out gate (module docstring): call :meth:`predict` on its frames in order.

    Args:
        share: fraction of each frame's sparse points held out of the second pass (default
            ``defaults.GATE_HOLDOUT_SHARE`` = 0.2).
        alpha_max: the largest weight of the correction (default ``defaults.GATE_ALPHA_MAX`` = 2).
        seed: seed of the held-out draws; the draw of frame ``index`` is the same in every video.
        floor: metres; the map's floor (the residual output's ``residual_floor``; None: read from the model).
        running: True (default): ``alpha`` from the held-out points of every frame so far; False: of the current frame
            alone.
    """

    def __init__(self, *, share: float = DEF.GATE_HOLDOUT_SHARE, alpha_max: float = DEF.GATE_ALPHA_MAX,
                 seed: int = DEF.GATE_SEED, floor: float | None = None, running: bool = True) -> None:
        if not 0.0 < share < 1.0:
            raise ValueError(f"HeldoutGate: share must be in (0, 1), got {share!r}")
        if not (alpha_max > 0 and math.isfinite(alpha_max)):
            raise ValueError(f"HeldoutGate: alpha_max must be a finite number > 0, got {alpha_max!r}")
        self.share, self.alpha_max, self.seed, self.floor = float(share), float(alpha_max), int(seed), floor
        self.running = bool(running)
        self.num = 0.0  # sum of r * u_h over the held-out points so far
        self.den = 0.0  # sum of u_h ** 2
        self.points = 0  # held-out points so far

    @property
    def alpha(self) -> float:
        """The current weight of the correction: 1 (the model as trained) before any held-out point."""
        if self.den <= 0.0:
            return 1.0
        return min(max(self.num / self.den, 0.0), self.alpha_max)

    def _floor(self, net: torch.nn.Module) -> float:
        if self.floor is not None:
            return float(self.floor)
        return float(getattr(net.depth_net, "residual_floor", DEF_FLOOR))

    @torch.no_grad()
    def observe(self, net: torch.nn.Module, cur: dict[str, Any], index: int) -> int:
        """Add frame ``index``'s held-out points to the sums (the model's pass without them); returns their count."""
        floor = self._floor(net)
        if not self.running:
            self.num, self.den, self.points = 0.0, 0.0, 0
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + int(index))
        shown, held = hold_out(cur["sparse"], self.share, g)
        if not bool(held.any()):
            return 0
        coarse_h = net.forward_coarse(shown)[0]
        final_h = net.forward_depth(cur["image"], coarse_h, shown)
        u = log_correction(final_h, coarse_h, floor)[held].double()
        r = torch.log(cur["sparse"][held].double() / coarse_h[held].double().clamp_min(floor))
        self.num += float((r * u).sum())
        self.den += float((u * u).sum())
        self.points += int(held.sum())
        return int(held.sum())

    @torch.no_grad()
    def predict(self, net: torch.nn.Module, cur: dict[str, Any], index: int) -> torch.Tensor:
        """The gated depth of frame ``index`` (``(B,1,H,W)`` metres), after adding its held-out points to the sums.

        ``cur`` holds ``image`` ``(B,3,H,W)`` and ``sparse`` ``(B,1,H,W)`` (metres); ``net`` needs a CoarseNet.
        """
        if getattr(net, "coarse_net", None) is None:
            raise ValueError("HeldoutGate: the gate weighs DepthNet's correction of its CoarseNet map; this model has "
                             "no CoarseNet (use_coarse=False)")
        self.observe(net, cur, index)
        floor = self._floor(net)
        coarse, conf = net.forward_coarse(cur["sparse"])
        final = net.forward_depth(cur["image"], coarse, cur["sparse"], conf)
        return gated_depth(coarse, log_correction(final, coarse, floor), self.alpha, floor)
