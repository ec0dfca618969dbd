"""The held-out correction gate: the split, the two ends of the blend, the weight it reads off held-out points, its
causality, and that it changes what is scored, never how a model adapts."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from metacomp_lite.method import correction_gate as G
from metacomp_lite.method.model import build_model
from metacomp_lite.method.online import adapt_online

from conftest import TINY_MODEL


def test_hold_out_splits_the_points_it_is_given():
    g = torch.Generator().manual_seed(3)
    sparse = torch.rand(1, 1, 100, 200, generator=g) * 50
    sparse[torch.rand(sparse.shape, generator=g) < 0.5] = 0
    shown, held = G.hold_out(sparse, 0.2, torch.Generator().manual_seed(0))
    assert not bool((held & (sparse <= 0)).any())  # only points are held out
    assert torch.equal(shown + sparse * held, sparse)  # the two parts give the map back
    assert not bool((shown[held] != 0).any())
    share = float(held.sum()) / float((sparse > 0).sum())
    assert 0.18 < share < 0.22  # ~10000 points: the share within 10 % of 0.2
    again = G.hold_out(sparse, 0.2, torch.Generator().manual_seed(0))[1]
    assert torch.equal(again, held)  # the draw is its seed's
    with pytest.raises(ValueError, match="share"):
        G.hold_out(sparse, 1.0, g)


class FieldNet(nn.Module):
    """A model whose map is a constant ``c0`` m whatever the input and whose DepthNet multiplies it by ``exp(u)``, a
    fixed field: the ground truth of a held-out point is set by the test."""

    def __init__(self, u: torch.Tensor, c0: float = 10.0):
        super().__init__()
        self.u, self.c0 = u, c0
        self.coarse_net = nn.Identity()
        self.depth_net = nn.Module()
        self.depth_net.residual_floor = 0.5

    def forward_coarse(self, sparse):
        return torch.full_like(sparse, self.c0), torch.ones_like(sparse)

    def forward_depth(self, image, depth_in, sparse=None, confidence=None):
        return depth_in * torch.exp(self.u)


def _frame(u, beta, c0=10.0, seed=0):
    """Sparse points at 30 % of the pixels whose depth is ``c0 exp(beta u)``: the correction is right by ``beta``."""
    g = torch.Generator().manual_seed(seed)
    truth = c0 * torch.exp(beta * u)
    sparse = torch.where(torch.rand(u.shape, generator=g) < 0.3, truth, torch.zeros_like(truth))
    return {"image": torch.zeros(1, 3, *u.shape[-2:]), "sparse": sparse}


@pytest.mark.parametrize("beta, alpha", [(1.0, 1.0), (0.5, 0.5), (0.0, 0.0), (-1.0, 0.0), (3.0, 2.0)])
def test_the_weight_is_the_share_of_the_correction_the_held_out_points_confirm(beta, alpha):
    u = 0.2 * torch.randn(1, 1, 32, 48, generator=torch.Generator().manual_seed(1))
    net = FieldNet(u)
    gate = G.HeldoutGate(share=0.2, alpha_max=2.0)
    depth = gate.predict(net, _frame(u, beta), 0)
    assert gate.points > 0
    assert gate.alpha == pytest.approx(alpha, abs=1e-6)  # regression of r = beta u on u: beta, clipped to [0, 2]
    assert torch.allclose(depth, 10.0 * torch.exp(alpha * u), rtol=1e-5)


def test_the_blend_ends_at_the_map_and_at_the_final_depth():
    torch.manual_seed(0)
    net = build_model(**TINY_MODEL, use_coarse=True, output="residual").eval()
    with torch.no_grad():  # a non-zero correction: the residual output's last layer starts at 0
        for p in net.depth_net.parameters():
            p.add_(0.05 * torch.randn_like(p))
        sparse = torch.zeros(1, 1, 32, 64)
        sparse[..., ::3, ::5] = 5 + 20 * torch.rand(1, 1, 11, 13)
        coarse = net.forward_coarse(sparse)[0]
        final = net.forward_depth(torch.rand(1, 3, 32, 64), coarse, sparse)
    u = G.log_correction(final, coarse, 0.5)
    assert float(u.abs().max()) > 1e-3
    assert torch.allclose(G.gated_depth(coarse, u, 1.0, 0.5), final, rtol=1e-5)
    assert torch.equal(G.gated_depth(coarse, u, 0.0, 0.5), coarse.clamp_min(0.5))


def test_the_weight_of_a_frame_reads_no_later_frame():
    u = 0.2 * torch.randn(1, 1, 32, 48, generator=torch.Generator().manual_seed(2))
    net = FieldNet(u)
    frames = [_frame(u, 1.0, seed=1), _frame(u, 0.0, seed=2), _frame(u, 1.0, seed=3)]
    other = [frames[0], frames[1], _frame(u, -1.0, seed=4)]
    a, b = G.HeldoutGate(), G.HeldoutGate()
    out_a = [a.predict(net, f, i) for i, f in enumerate(frames)]
    out_b = [b.predict(net, f, i) for i, f in enumerate(other)]
    assert all(torch.equal(x, y) for x, y in zip(out_a[:2], out_b[:2]))
    assert 0.0 < a.alpha < 1.0  # the running sums: frame 0 says 1, frame 1 says 0
    assert not torch.equal(out_a[2], out_b[2])
    assert G.HeldoutGate().alpha == 1.0  # no evidence yet: the model as trained
    per_frame = G.HeldoutGate(running=False)
    for i, f in enumerate(frames[:2]):
        per_frame.predict(net, f, i)
    assert per_frame.alpha == pytest.approx(0.0, abs=1e-6)  # frame 1's own points only: its correction is wrong


def test_gated_scores_change_what_is_scored_not_the_adaptation(videos):
    torch.manual_seed(0)
    net = build_model(**TINY_MODEL, use_coarse=True, output="residual").eval()
    seq = videos[0]
    for mode in ("none", "lf", "dml"):
        plain, _ = adapt_online(net, seq, mode, 1e-3, max_frames=3, device="cpu")
        gated, _ = adapt_online(net, seq, mode, 1e-3, max_frames=3, device="cpu", output="gated")
        for p, q in zip(plain, gated):
            assert (math.isnan(p["loss"]) and math.isnan(q["loss"])) or p["loss"] == q["loss"]  # the same updates
            assert math.isfinite(q["rmse"]) and 0.0 <= q["gate_alpha"] <= 2.0
    # an untrained residual DepthNet is the identity on its map: every gated frame scores what the map scores
    coarse, _ = adapt_online(net, seq, "none", max_frames=3, device="cpu", output="coarse")
    gated, _ = adapt_online(net, seq, "none", max_frames=3, device="cpu", output="gated")
    assert [r["rmse"] for r in gated] == pytest.approx([r["rmse"] for r in coarse], rel=1e-6)


def test_the_gate_refuses_a_model_without_a_map(videos):
    net = build_model(**TINY_MODEL, use_coarse=False).eval()
    with pytest.raises(ValueError, match="no CoarseNet"):
        adapt_online(net, videos[0], "none", max_frames=1, device="cpu", output="gated")
    with pytest.raises(ValueError, match="gate_options"):
        adapt_online(net, videos[0], "none", max_frames=1, device="cpu", gate_options={"share": 0.1})
    with pytest.raises(ValueError, match="alpha_max"):
        G.HeldoutGate(alpha_max=float("inf"))
