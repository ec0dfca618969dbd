"""BML / DML meta-steps: second-order meta-gradients, first-order variant, and which groups each step moves."""

from __future__ import annotations

import math

import pytest
import torch

from metacomp_lite.method.meta import (bml_outer_loss, bml_step, dml_inner, dml_outer_loss, dml_step, forward_with,
                                       parameters_of)
from metacomp_lite.method.losses import loss_f, loss_fc
from metacomp_lite.method.data import pair_t, pair_t1
from metacomp_lite.method.model import build_model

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


# ------------------------------------------------------------------------------------------------------------------
# Algorithms 1 and 2 pinned against an independent reference built here from the losses, torch.func.functional_call
# on the whole model and explicit parameter dicts (nothing of meta.py's inner code is used).
# ------------------------------------------------------------------------------------------------------------------
from torch.func import functional_call  # noqa: E402

from metacomp_lite.method.losses import loss_c  # noqa: E402

# The paper's constants, stated here literally (Sec. IV-B), so that a changed default also changes the reference.
PAPER_F = {"w_sd": 1.0, "w_ph": 2.0, "w_sm": 0.1, "alpha": 0.85}
PAPER_C = {"w_csd": 1.0, "w_cph": 2.0, "alpha": 0.85}
PAPER_LAMBDA = 0.1
# An inner step large enough to matter (the meta-gradient differs from the plain gradient at theta by more than
# 100 %) and small enough not to overshoot: with the tiny model's L_sd gradients (~1e4) alpha = 1e-4 multiplies the
# outer loss by ten. At 3e-6 the mistakes below move the meta-gradient by 2e-8 (L_f as BML's inner loss) to 0.14
# (D_t and D_{t+1} swapped), relative, while the code matches the reference to ~1e-21 in float64.
ALPHA_REF = 3e-6
REF_RTOL = 1e-12


def _pairs(batch: dict) -> tuple[dict, dict]:
    """D_t = (I_{t-1}, I_t, S_t) and D_{t+1} = (I_t, I_{t+1}, S_{t+1}), built from the triplet's keys."""
    D_t = {"image_prev": batch["image_prev"], "image": batch["image"], "sparse": batch["sparse"], "K": batch["K"]}
    D_t1 = {"image_prev": batch["image"], "image": batch["image_next"], "sparse": batch["sparse_next"],
            "K": batch["K"]}
    return D_t, D_t1


def _run(model, params: dict, D: dict) -> dict:
    return functional_call(model, params, (D,))


def _lf(model, params, D):
    return loss_f(_run(model, params, D), D, reduction="sum", **PAPER_F)


def _sgd(params: dict, loss: torch.Tensor, names: list[str], alpha: float) -> dict:
    grads = torch.autograd.grad(loss, [params[n] for n in names], create_graph=True, allow_unused=True)
    new = dict(params)
    for n, g in zip(names, grads):
        if g is not None:
            new[n] = params[n] - alpha * g
    return new


def _names(model, *groups: str) -> list[str]:
    return [n for n, _ in model.named_parameters() if n.split(".", 1)[0] in {f"{g}_net" for g in groups}]


def reference_bml(model, theta: dict, batch: dict, alpha: float, *, swap: bool = False,
                  inner_lf_only: bool = False) -> torch.Tensor:
    """Algorithm 1: theta' = theta - alpha grad sum_i L_{f+c}(theta; D_t^i); return sum_i L_f(theta'; D_{t+1}^i).

    ``swap`` / ``inner_lf_only``: the two mistakes the test must be able to see (D_t and D_{t+1} exchanged, L_f as
    the inner loss)."""
    D_t, D_t1 = _pairs(batch)
    if swap:
        D_t, D_t1 = D_t1, D_t
    out = _run(model, theta, D_t)
    l_in = loss_f(out, D_t, reduction="sum", **PAPER_F)
    if not inner_lf_only:
        l_in = l_in + PAPER_LAMBDA * loss_c(out, D_t, reduction="sum", **PAPER_C)
    fast = _sgd(theta, l_in, list(theta), alpha)
    return _lf(model, fast, D_t1)


def reference_dml(model, theta: dict, batch: dict, alpha: float, *, swap: bool = False,
                  stale_coarse: bool = False, one_step: bool = False,
                  total_derivative: bool = False, w_csd: float = PAPER_C["w_csd"]) -> tuple[torch.Tensor, dict, dict]:
    """Algorithm 2. Step 1: theta^c' = theta^c - alpha grad_{theta^c} sum_i L_c(theta^c, theta^p; D_t^i).
    Step 2: theta^{d,p}' = theta^{d,p} - alpha grad_{theta^{d,p}} sum_i L_f(theta^c', theta^d, theta^p; D_t^i), the
    partial gradient, theta^c' an argument: PoseNet runs on fresh aliases of theta^p, and the gradient is taken at
    those, so the path theta^p -> grad L_c -> theta^c' is not counted (the outer gradient still takes every path).
    Returns (sum_i L_f(theta'; D_{t+1}^i), parameters after step 1, after step 2).

    Mistakes it can make on purpose: ``swap`` (D_t <-> D_{t+1}), ``stale_coarse`` (step 2 through the un-adapted
    CoarseNet), ``one_step`` (the BML-like single step on L_f over all parameters at once), ``total_derivative``
    (step 2's gradient in theta^p also through theta^c'(theta^p))."""
    D_t, D_t1 = _pairs(batch)
    if swap:
        D_t, D_t1 = D_t1, D_t
    coarse, depth_pose = _names(model, "coarse"), _names(model, "depth", "pose")
    if one_step:
        after2 = _sgd(theta, _lf(model, theta, D_t), list(theta), alpha)
        return _lf(model, after2, D_t1), theta, after2
    after1 = _sgd(theta, loss_c(_run(model, theta, D_t), D_t, reduction="sum", **{**PAPER_C, "w_csd": w_csd}),
                  coarse, alpha)
    at = {**after1, **{n: theta[n] for n in coarse}} if stale_coarse else after1
    if not total_derivative:
        at = {n: (v.view_as(v) if n in depth_pose else v) for n, v in at.items()}
    after2 = _sgd(at, _lf(model, at, D_t), depth_pose, alpha)
    if stale_coarse:
        after2 = {**after2, **{n: after1[n] for n in coarse}}
    return _lf(model, after2, D_t1), after1, after2


def _leaves(model) -> dict:
    return {k: v.detach().clone().requires_grad_(True) for k, v in parameters_of(model).items()}


def _grad(loss, theta: dict) -> dict:
    gs = torch.autograd.grad(loss, list(theta.values()), allow_unused=True)
    return {k: (torch.zeros_like(v) if g is None else g) for (k, v), g in zip(theta.items(), gs)}


def _flat(d: dict) -> torch.Tensor:
    return torch.cat([d[k].detach().reshape(-1) for k in sorted(d)])


def _rel(a: dict, b: dict) -> float:
    fa, fb = _flat(a), _flat(b)
    return float((fa - fb).norm() / fb.norm())


def _step_gradient(step, model, batch, alpha) -> dict:
    """The gradient that bml_step / dml_step hand to the optimizer: read off an SGD(lr=1) step, theta - theta_new."""
    before = {k: v.detach().clone() for k, v in model.named_parameters()}
    opt = torch.optim.SGD(model.parameters(), lr=1.0)
    info = step(model, opt, batch, alpha=alpha)
    assert math.isfinite(info["loss"])
    return {k: before[k] - v.detach() for k, v in model.named_parameters()}, info


@pytest.fixture(scope="module")
def ref_batch():
    return make_batch()


def test_reference_sees_the_mistakes_it_must_catch(ref_batch):
    """The fixture is sensitive: each mistake moves the meta-gradient by far more than the comparison tolerance."""
    model = tiny_model()
    theta = _leaves(model)
    g = _grad(reference_dml(model, theta, ref_batch, ALPHA_REF)[0], theta)
    for bad in ({"swap": True}, {"stale_coarse": True}, {"one_step": True}):
        assert _rel(_grad(reference_dml(model, theta, ref_batch, ALPHA_REF, **bad)[0], theta), g) > 1e3 * REF_RTOL, bad
    g0 = _grad(reference_dml(model, theta, ref_batch, 0.0)[0], theta)
    assert _rel(g0, g) > 1e-3  # the inner steps matter at ALPHA_REF
    gb = _grad(reference_bml(model, theta, ref_batch, ALPHA_REF), theta)
    for bad in ({"swap": True}, {"inner_lf_only": True}):
        assert _rel(_grad(reference_bml(model, theta, ref_batch, ALPHA_REF, **bad), theta), gb) > 1e3 * REF_RTOL, bad
    assert _rel(_grad(reference_bml(model, theta, ref_batch, 0.0), theta), gb) > 1e-3


def test_dml_matches_algorithm_2(ref_batch):
    model = tiny_model()
    theta = _leaves(model)
    l_ref, ref1, ref2 = reference_dml(model, theta, ref_batch, ALPHA_REF)
    g_ref = _grad(l_ref, theta)
    groups = {k: model.group_of(k) for k in theta}
    # the public pieces: the two inner steps (step 1 moves CoarseNet only, step 2 DepthNet and PoseNet only)
    after1, after2, inner = dml_inner(model, theta, pair_t(ref_batch), alpha=ALPHA_REF)
    for k in theta:
        torch.testing.assert_close(after1[k], ref1[k], rtol=REF_RTOL, atol=1e-15)
        torch.testing.assert_close(after2[k], ref2[k], rtol=REF_RTOL, atol=1e-15)
    assert {groups[k] for k in theta if not torch.equal(after1[k], theta[k])} == {"coarse"}
    assert {groups[k] for k in theta if not torch.equal(after2[k], after1[k])} == {"depth", "pose"}
    D_t, _ = _pairs(ref_batch)
    assert float(inner["loss_in1"].detach()) == pytest.approx(
        float(loss_c(_run(model, theta, D_t), D_t, reduction="sum", **PAPER_C).detach()), rel=1e-12)
    # the outer loss and the meta-gradient the Adam step of dml_step receives
    l_out, info = dml_outer_loss(model, theta, ref_batch, alpha=ALPHA_REF)
    assert float(l_out.detach()) == pytest.approx(float(l_ref.detach()), rel=1e-12)
    g_step, info = _step_gradient(dml_step, model, ref_batch, ALPHA_REF)
    assert info["loss_out"] == pytest.approx(float(l_ref.detach()), rel=1e-12)
    assert _rel(g_step, g_ref) < REF_RTOL
    assert {groups[k] for k in g_step if g_step[k].abs().max() > 0} == {"coarse", "depth", "pose"}


def test_dml_step_2_takes_the_partial_gradient_in_pose(ref_batch):
    """Step 2 steps on grad_{theta^p} L_f(theta^c', theta^d, theta^p) with theta^c' an argument (Algorithm 2), not the
    total derivative through theta^c' = theta^c - alpha grad L_c(theta^c, theta^p). The two differ only through L_c's
    photometric term, so the check uses L_c = its photometric term alone and a step (alpha = 1) that moves PoseNet by
    ~1e-2, where the total derivative moves it ~1e-4 elsewhere: far outside the tolerance."""
    from metacomp_lite.method.meta import group_names

    model = tiny_model()
    theta = _leaves(model)
    alpha, kw = 1.0, {"w_csd": 0.0}
    _, _, ref2 = reference_dml(model, theta, ref_batch, alpha, w_csd=0.0)
    _, _, tot2 = reference_dml(model, theta, ref_batch, alpha, w_csd=0.0, total_derivative=True)
    _, after2, _ = dml_inner(model, theta, pair_t(ref_batch), alpha=alpha, loss_kwargs=kw)
    pose = group_names(model, theta, "pose")

    def flat(d):
        return torch.cat([d[n].detach().reshape(-1) - theta[n].detach().reshape(-1) for n in pose])

    step = flat(ref2)
    assert float(step.norm()) > 1e-3
    assert float((flat(after2) - step).norm() / step.norm()) < 1e-10
    assert float((flat(tot2) - step).norm() / step.norm()) > 1e-4  # the mistake this test must see
    # and the meta-gradient is the reference's at this step
    l_out, _ = dml_outer_loss(model, theta, ref_batch, alpha=alpha, loss_kwargs=kw)
    l_ref = reference_dml(model, theta, ref_batch, alpha, w_csd=0.0)[0]
    assert _rel(_grad(l_out, theta), _grad(l_ref, theta)) < REF_RTOL


def test_bml_matches_algorithm_1(ref_batch):
    model = tiny_model()
    theta = _leaves(model)
    l_ref = reference_bml(model, theta, ref_batch, ALPHA_REF)
    g_ref = _grad(l_ref, theta)
    l_out, info = bml_outer_loss(model, theta, ref_batch, alpha=ALPHA_REF)
    assert float(l_out.detach()) == pytest.approx(float(l_ref.detach()), rel=1e-12)
    D_t, _ = _pairs(ref_batch)
    out = _run(model, theta, D_t)
    l_in = loss_f(out, D_t, reduction="sum", **PAPER_F) + PAPER_LAMBDA * loss_c(out, D_t, reduction="sum", **PAPER_C)
    assert info["loss_in"] == pytest.approx(float(l_in.detach()), rel=1e-12)
    g_step, info = _step_gradient(bml_step, model, ref_batch, ALPHA_REF)
    assert info["loss_out"] == pytest.approx(float(l_ref.detach()), rel=1e-12)
    assert _rel(g_step, g_ref) < REF_RTOL


@pytest.mark.parametrize("outer", [bml_outer_loss, dml_outer_loss])
def test_at_alpha_zero_the_outer_loss_is_lf_on_the_next_pair(outer, ref_batch):
    model = tiny_model()
    theta = _leaves(model)
    _, D_t1 = _pairs(ref_batch)
    l_out, _ = outer(model, theta, ref_batch, alpha=0.0)
    assert float(l_out.detach()) == pytest.approx(float(_lf(model, theta, D_t1).detach()), rel=1e-12)
    g = _grad(l_out, theta)
    assert _rel(g, _grad(_lf(model, theta, D_t1), theta)) < REF_RTOL


OTHER_CONFIGS = [
    pytest.param("bml", {"output": "residual"}, id="bml-residual"),
    pytest.param("dml", {"output": "residual"}, id="dml-residual"),
    pytest.param("bml", {"depth_input": "dense+sparse"}, id="bml-dense+sparse"),
    pytest.param("dml", {"depth_input": "dense+sparse"}, id="dml-dense+sparse"),  # DepthNet gets the sparse map too
]


@pytest.mark.parametrize(("algorithm", "config"), OTHER_CONFIGS)
def test_meta_steps_match_the_reference_for_other_depth_net_configs(algorithm, config, ref_batch):
    """The algorithms do not depend on DepthNet's parameterisation: the reference runs the whole model."""
    from metacomp_lite.method.model import DEFAULT_MODEL_CONFIG

    if not set(config) <= set(DEFAULT_MODEL_CONFIG):
        pytest.skip(f"no model config key {sorted(set(config) - set(DEFAULT_MODEL_CONFIG))}")
    torch.manual_seed(0)
    model = build_model(**TINY, **config).double()
    theta = _leaves(model)
    if algorithm == "dml":
        l_ref, l_out = reference_dml(model, theta, ref_batch, ALPHA_REF)[0], dml_outer_loss(
            model, theta, ref_batch, alpha=ALPHA_REF)[0]
    else:
        l_ref, l_out = reference_bml(model, theta, ref_batch, ALPHA_REF), bml_outer_loss(
            model, theta, ref_batch, alpha=ALPHA_REF)[0]
    assert float(l_out.detach()) == pytest.approx(float(l_ref.detach()), rel=1e-12)
    assert _rel(_grad(l_out, theta), _grad(l_ref, theta)) < REF_RTOL
