"""BML / DML meta-steps: second-order meta-gradients, first-order variant, and which groups each step moves."""

from __future__ import annotations

import math

import pytest
import torch

from metacomp_lite.meta import (bml_outer_loss, bml_step, dml_inner, dml_outer_loss, dml_step, forward_with,
                                parameters_of)
from metacomp_lite.losses import loss_f, loss_fc
from metacomp_lite.data import pair_t, pair_t1
from metacomp_lite.model import build_model

TINY = {"width": 0.0625, "pose_width": 0.0625, "layers": 18, "pose_layers": 18}


def make_batch(b: int = 2, h: int = 32, w: int = 48, *, dtype=torch.float64, seed: int = 0) -> dict:
    """A triplet batch of smooth random images, 20 % sparse depth in 2-10 m, and a plausible K."""
    g = torch.Generator().manual_seed(seed)

    def image():
        x = torch.rand(b, 3, h // 4, w // 4, generator=g, dtype=dtype)
        return torch.nn.functional.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)

    def sparse():
        d = 2 + 8 * torch.rand(b, 1, h, w, generator=g, dtype=dtype)
        return d * (torch.rand(b, 1, h, w, generator=g, dtype=dtype) < 0.2)

    K = torch.tensor([[40.0, 0, w / 2], [0, 40.0, h / 2], [0, 0, 1]], dtype=dtype).expand(b, 3, 3).clone()
    return {"image_prev": image(), "image": image(), "image_next": image(), "sparse": sparse(),
            "sparse_next": sparse(), "gt": sparse(), "gt_next": sparse(), "K": K}


def tiny_model(use_coarse: bool = True, seed: int = 0) -> torch.nn.Module:
    torch.manual_seed(seed)
    return build_model(use_coarse=use_coarse, **TINY).double()


# Finite differences need F(theta) = L_out(theta - alpha grad L_in(theta)) to be smooth. With ReLU, max-pooling,
# L1 terms, bilinear sampling at integer offsets or NConv's arg-max on tied confidences, grad L_in jumps at kinks,
# so F is only piecewise continuous and a central difference measures the jumps. The checks therefore use smooth
# twins of those pieces (softplus, average pooling, an SSIM-only photometric term, dense sparse input and a
# non-identity pose); the meta-learning code under test is unchanged.
SMOOTH_LOSS = {"alpha": 1.0, "w_sm": 0.0}


def smooth_model(use_coarse: bool = True) -> torch.nn.Module:
    model = tiny_model(use_coarse)
    for mod in list(model.modules()):
        for cname, child in list(mod.named_children()):
            if isinstance(child, (torch.nn.ReLU, torch.nn.LeakyReLU)):
                setattr(mod, cname, torch.nn.Softplus(beta=5.0))
            elif isinstance(child, torch.nn.MaxPool2d):
                setattr(mod, cname, torch.nn.AvgPool2d(3, 2, 1))
    with torch.no_grad():  # a clear camera motion: no target pixel sits exactly on the image border
        model.pose_net.pose2.bias.copy_(torch.tensor([3.0, -2.0, 1.0, 17.0, -13.0, 31.0], dtype=torch.float64))
    return model


def smooth_batch(b: int = 2) -> dict:
    batch = make_batch(b)
    g = torch.Generator().manual_seed(5)
    for key in ("sparse", "sparse_next"):
        batch[key] = 2 + 8 * torch.rand(batch[key].shape, generator=g, dtype=torch.float64)
    return batch


def _direction(params: dict, seed: int) -> dict:
    gen = torch.Generator().manual_seed(seed)
    u = {k: torch.randn(v.shape, generator=gen, dtype=v.dtype) for k, v in params.items()}
    norm = math.sqrt(float(_dot(u, u)))
    return {k: v / norm for k, v in u.items()}


def _central_difference(F, params: dict, u: dict, eps: float) -> float:
    plus = {k: (v.detach() + eps * u[k]).requires_grad_(True) for k, v in params.items()}
    minus = {k: (v.detach() - eps * u[k]).requires_grad_(True) for k, v in params.items()}
    return (float(F(plus).detach()) - float(F(minus).detach())) / (2 * eps)


def _dot(a: dict, b: dict) -> torch.Tensor:
    return sum((a[k] * b[k]).sum() for k in a)


@pytest.mark.parametrize("outer", [bml_outer_loss, dml_outer_loss])
def test_meta_gradient_matches_finite_differences(outer):
    model = smooth_model()
    batch = smooth_batch()
    params = {k: v.detach().clone().requires_grad_(True) for k, v in parameters_of(model).items()}

    def F(p):
        return outer(model, p, batch, alpha=1e-5, loss_kwargs=SMOOTH_LOSS)[0]

    g2 = dict(zip(params, torch.autograd.grad(F(params), list(params.values()))))
    u = _direction(params, seed=1)
    fd = _central_difference(F, params, u, eps=1e-5)
    assert float(_dot(g2, u)) == pytest.approx(fd, rel=1e-5)
    # the inner step matters at this alpha: the meta-gradient differs from the plain gradient at theta
    plain = outer(model, params, batch, alpha=0.0, loss_kwargs=SMOOTH_LOSS)[0]
    g0 = dict(zip(params, torch.autograd.grad(plain, list(params.values()))))
    assert abs(float(_dot(g0, u)) - fd) > 100 * abs(float(_dot(g2, u)) - fd)


def test_first_order_bml_drops_exactly_the_hessian_term():
    """g_2nd - g_1st = -alpha H_in v with v = grad L_out at the adapted parameters (full, non-smooth losses)."""
    model = tiny_model()
    batch = make_batch()
    params = {k: v.detach().clone().requires_grad_(True) for k, v in parameters_of(model).items()}
    alpha = 1e-5
    g2 = dict(zip(params, torch.autograd.grad(bml_outer_loss(model, params, batch, alpha=alpha)[0],
                                              list(params.values()))))
    g1 = dict(zip(params, torch.autograd.grad(bml_outer_loss(model, params, batch, alpha=alpha, first_order=True)[0],
                                              list(params.values()))))
    D_t = pair_t(batch)
    l_in = loss_fc(forward_with(model, params, D_t), D_t, reduction="sum")
    grad_in = torch.autograd.grad(l_in, list(params.values()), create_graph=True)
    hv = torch.autograd.grad(grad_in, list(params.values()), grad_outputs=[g1[k] for k in params])
    dropped = {k: -alpha * h for k, h in zip(params, hv)}
    diff = {k: g2[k] - g1[k] for k in params}
    resid = {k: diff[k] - dropped[k] for k in params}
    den = math.sqrt(float(_dot(diff, diff)))
    assert den > 1e-3 * math.sqrt(float(_dot(g1, g1)))  # the second-order term is not negligible here
    assert math.sqrt(float(_dot(resid, resid))) <= 1e-8 * den


def _changed(before: dict, after: dict) -> set[str]:
    return {k for k in before if not torch.equal(before[k], after[k])}


def test_dml_inner_step_1_moves_only_coarse_step_2_only_depth_and_pose():
    model = tiny_model()
    batch = make_batch()
    params = {k: v.detach().clone().requires_grad_(True) for k, v in parameters_of(model).items()}
    after1, after2, _ = dml_inner(model, params, pair_t(batch), alpha=0.05)
    groups = {k: model.group_of(k) for k in params}
    moved1 = _changed(params, after1)
    assert moved1 and {groups[k] for k in moved1} == {"coarse"}
    moved2 = _changed(after1, after2)
    assert {groups[k] for k in moved2} == {"depth", "pose"}
    assert "depth_net.convtf.weight" in moved2 and "pose_net.pose2.weight" in moved2


@pytest.mark.parametrize("step", [bml_step, dml_step])
def test_outer_step_updates_all_three_groups(step):
    model = tiny_model()
    batch = make_batch()
    before = {k: v.detach().clone() for k, v in model.named_parameters()}
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    info = step(model, opt, batch, alpha=0.01)
    assert math.isfinite(info["loss"])
    moved = {model.group_of(k) for k in _changed(before, dict(model.named_parameters()))}
    assert moved == {"coarse", "depth", "pose"}


def test_bml_without_coarse_uses_lf_inner_loss():
    model = tiny_model(use_coarse=False)
    batch = make_batch()
    params = {k: v.detach().clone().requires_grad_(True) for k, v in parameters_of(model).items()}
    l_out, info = bml_outer_loss(model, params, batch, alpha=0.0)
    # alpha = 0: the adapted parameters are the original ones, so L_out is plain L_f on D_{t+1}
    D1 = pair_t1(batch)
    assert float(l_out.detach()) == pytest.approx(float(loss_f(model(D1), D1, reduction="sum").detach()), rel=1e-10)
    assert math.isfinite(info["loss_in"])


def test_dml_refuses_a_model_without_coarse_net():
    with pytest.raises(ValueError, match="CoarseNet"):
        dml_inner(tiny_model(use_coarse=False), parameters_of(tiny_model(use_coarse=False)),
                  pair_t(make_batch()), alpha=0.1)
