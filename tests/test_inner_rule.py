"""The inner update rule of BML / DML: "paper" is the literal SGD step, "matched" moves every parameter
group as far as the first Adam step of online adaptation (gamma * sqrt(n)), and under it DML's step 1 and BML's
inner step move their groups by a stated minimum."""

from __future__ import annotations

import math

import pytest
import torch

from metacomp_lite.method.data import pair_t
from metacomp_lite.method.meta import (ADAM_EPS, INNER_RULES, bml_inner, bml_outer_loss, dml_inner, dml_outer_loss,
                                       parameters_of, sgd_update)
from metacomp_lite.method.model import build_model

from conftest import TINY_MODEL

GAMMA = 1e-3  # the CPU profiles' online rate
GROUPS = ("coarse", "depth", "pose")
#: Stated minimum of the matched rule: each moved group by >= 1e-4 of its norm (measured on TINY_MODEL at gamma =
#: 1e-3: coarse 1.6e-3, depth 7.4e-3, pose 8.5e-3); the paper rule moves coarse by ~1e-9, pose by ~1e-12.
MIN_RELATIVE = 1e-4


def _batch(b: int = 2, h: int = 32, w: int = 48, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)

    def image():
        x = torch.rand(b, 3, h // 4, w // 4, generator=g)
        return torch.nn.functional.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)

    def sparse():
        d = 2 + 8 * torch.rand(b, 1, h, w, generator=g)
        return d * (torch.rand(b, 1, h, w, generator=g) < 0.2)

    K = torch.tensor([[40.0, 0, w / 2], [0, 40.0, h / 2], [0, 0, 1]]).expand(b, 3, 3).clone()
    return {"image_prev": image(), "image": image(), "image_next": image(), "sparse": sparse(),
            "sparse_next": sparse(), "gt": sparse(), "gt_next": sparse(), "K": K}


@pytest.fixture(scope="module")
def setup():
    torch.manual_seed(0)
    model = build_model(use_coarse=True, **TINY_MODEL)
    params = {k: v.detach().clone().requires_grad_(True) for k, v in parameters_of(model).items()}
    return model, params, _batch()


def _group_stats(model, before: dict, after: dict) -> dict[str, tuple[float, float, int]]:
    """group -> (||after - before||, that over ||before||, elements)."""
    out = {}
    for g in GROUPS:
        keys = [k for k in before if model.group_of(k) == g]
        d = math.sqrt(sum(float((after[k] - before[k]).detach().double().pow(2).sum()) for k in keys))
        n = math.sqrt(sum(float(before[k].detach().double().pow(2).sum()) for k in keys))
        out[g] = (d, d / n, sum(before[k].numel() for k in keys))
    return out


def test_rules_are_declared_and_checked(setup):
    model, params, batch = setup
    assert INNER_RULES == ("paper", "matched", "adam")
    with pytest.raises(ValueError, match="inner_rule"):
        bml_inner(model, params, pair_t(batch), alpha=GAMMA, inner_rule="sgd")


def test_paper_rule_is_unchanged_sgd(setup):
    """The default is the paper's SGD step, theta - alpha * g (float64, so that the tiny step is resolved), and
    naming the rule changes nothing."""
    model, _, batch = setup
    model = build_model(use_coarse=True, **TINY_MODEL).double()
    params = {k: v.detach().clone().requires_grad_(True) for k, v in parameters_of(model).items()}
    D = {k: v.double() for k, v in pair_t(batch).items()}
    alpha = 1e-7
    fast, l_in = bml_inner(model, params, D, alpha=alpha)
    explicit, _ = bml_inner(model, params, D, alpha=alpha, inner_rule="paper")
    grads = torch.autograd.grad(l_in, list(params.values()), allow_unused=True, create_graph=True)
    for (k, p), g in zip(params.items(), grads):
        assert torch.equal(explicit[k], fast[k]), k
        if g is None:
            assert fast[k] is p, k
            continue
        assert torch.allclose(fast[k] - p, -alpha * g, rtol=1e-4, atol=1e-15), k  # a few ulps of theta


@pytest.mark.parametrize("seed", range(5))
def test_matched_rule_moves_each_group_by_gamma_sqrt_n(seed):
    """Property: whatever the gradient's scale and direction, each group moves by gamma * sqrt(n_group), along -g."""
    gen = torch.Generator().manual_seed(seed)
    shapes = {f"g{j}.p{i}": tuple(int(s) for s in torch.randint(1, 9, (int(torch.randint(1, 4, (1,), generator=gen)),),
                                                              generator=gen))
              for j in range(3) for i in range(int(torch.randint(1, 4, (1,), generator=gen)))}
    params = {k: torch.randn(s, generator=gen, dtype=torch.float64).requires_grad_(True) for k, s in shapes.items()}
    scale = 10.0 ** float(torch.empty(1).uniform_(-6, 6, generator=gen))
    weights = {k: torch.randn(s, generator=gen, dtype=torch.float64) for k, s in shapes.items()}
    loss = scale * sum((weights[k] * p + 0.5 * p ** 3).sum() for k, p in params.items())
    gamma = 10.0 ** float(torch.empty(1).uniform_(-5, -1, generator=gen))
    grads = dict(zip(params, torch.autograd.grad(loss, list(params.values()), retain_graph=True)))
    new = sgd_update(params, loss, list(params), alpha=gamma, first_order=False, rule="matched",
                     group_of=lambda n: n.split(".")[0])
    for j in range(3):
        keys = [k for k in params if k.startswith(f"g{j}.")]
        n = sum(params[k].numel() for k in keys)
        step = torch.cat([(new[k] - params[k]).detach().flatten() for k in keys])
        g = torch.cat([grads[k].detach().flatten() for k in keys])
        n_eff = float(((g.abs() / (g.abs() + ADAM_EPS)) ** 2).sum())  # Adam's first step: lr * g / (|g| + eps)
        assert float(step.norm()) == pytest.approx(gamma * math.sqrt(n_eff), rel=1e-9)
        if float(g.abs().min()) > 1e-3:  # every |g| >> eps: n_eff = n
            assert float(step.norm()) == pytest.approx(gamma * math.sqrt(n), rel=1e-4)
        assert torch.allclose(step / step.norm(), -g / g.norm(), atol=1e-12)


def _adam_first_step(model, params, loss_of) -> dict[str, tuple[float, float, int]]:
    """Per group: the displacement of one torch Adam step at lr = GAMMA from fresh moments (what online adaptation
    makes on a video's first adapted frame)."""
    net = build_model(use_coarse=True, **TINY_MODEL)
    net.load_state_dict({k: v.detach() for k, v in params.items()}, strict=False)
    before = {k: v.detach().clone() for k, v in net.named_parameters()}
    opt = torch.optim.Adam(net.parameters(), lr=GAMMA)
    loss_of(net).backward()
    opt.step()
    return _group_stats(model, before, dict(net.named_parameters()))


def test_matched_rule_moves_each_group_as_adams_first_step(setup):
    """The displacement the matched rule rehearses: one Adam step from fresh moments; equal per group (PoseNet's
    zero-initialised output layer leaves most of its gradient exactly 0 at first: those elements stay, as in Adam)."""
    model, params, batch = setup
    from metacomp_lite.method.losses import loss_fc  # noqa: PLC0415
    D = pair_t(batch)
    adam = _adam_first_step(model, params, lambda net: loss_fc(net(D), D))
    fast, _ = bml_inner(model, params, D, alpha=GAMMA, inner_rule="matched", reduction="mean")
    matched = _group_stats(model, params, fast)
    for g in GROUPS:
        assert matched[g][0] == pytest.approx(adam[g][0], rel=1e-3), g
        assert matched[g][0] <= GAMMA * math.sqrt(matched[g][2]) * (1 + 1e-6), g


def _above_floor(model, params, loss, names, q=0.5) -> dict[str, torch.Tensor]:
    """name -> (the mask of the elements whose |g| is at least the group's ``q``-quantile (the adam rule's floor), |g|)."""
    grads = dict(zip(names, torch.autograd.grad(loss, [params[n] for n in names], retain_graph=True,
                                                allow_unused=True)))
    out = {}
    for g in GROUPS:
        keys = [k for k in names if model.group_of(k) == g and grads[k] is not None]
        if not keys:
            continue
        flat = torch.cat([grads[k].detach().abs().flatten() for k in keys])
        kth = flat.kthvalue(min(flat.numel(), int(math.floor(q * (flat.numel() - 1))) + 1)).values + ADAM_EPS
        out.update({k: (grads[k].detach().abs() >= kth, grads[k].detach().abs()) for k in keys})
    return out


@pytest.mark.parametrize("rule", ["matched", "adam"])
def test_dml_step_1_moves_coarse_net_and_nothing_else_by_the_stated_minimum(setup, rule):
    model, params, batch = setup
    after1, after2, _ = dml_inner(model, params, pair_t(batch), alpha=GAMMA, inner_rule=rule)
    s1 = _group_stats(model, params, after1)
    if rule == "matched":
        assert s1["coarse"][0] == pytest.approx(GAMMA * math.sqrt(s1["coarse"][2]), rel=1e-3)  # a few |g| ~ eps
    else:  # at least the half of CoarseNet above the median moves by gamma each: >= gamma * sqrt(n / 2)
        assert s1["coarse"][0] >= GAMMA * math.sqrt(s1["coarse"][2] / 2) * (1 - 1e-3)
    assert s1["coarse"][1] >= MIN_RELATIVE
    for k in params:  # step 1 passes DepthNet and PoseNet through untouched (the same tensors)
        if model.group_of(k) != "coarse":
            assert after1[k] is params[k], k
    s2 = _group_stats(model, after1, after2)  # step 2: DepthNet and PoseNet only
    assert s2["coarse"][0] == 0.0
    for g in ("depth", "pose"):
        assert s2[g][1] >= MIN_RELATIVE, g
    # the paper's rule at its alpha hardly moves CoarseNet: what the matched and adam rules repair
    paper1, _, _ = dml_inner(model, params, pair_t(batch), alpha=1e-7)
    assert _group_stats(model, params, paper1)["coarse"][1] < 1e-6


@pytest.mark.parametrize("rule", ["matched", "adam"])
def test_bml_inner_step_moves_all_three_groups_by_the_stated_minimum(setup, rule):
    model, params, batch = setup
    fast, _ = bml_inner(model, params, pair_t(batch), alpha=GAMMA, inner_rule=rule)
    stats = _group_stats(model, params, fast)
    for g in GROUPS:
        assert stats[g][1] >= MIN_RELATIVE, g
    paper, _ = bml_inner(model, params, pair_t(batch), alpha=1e-7)
    assert _group_stats(model, params, paper)["pose"][1] < 1e-6


@pytest.mark.parametrize("rule", ["matched", "adam"])
def test_rule_tells_bml_and_dml_apart(setup, rule):
    """Under the matched and adam rules the two meta-gradients differ by >= 1 % / >= 0.2 % on this tiny model and
    random batch (measured 2.8e-2 / 5.4e-3; the adam rule at the quick sizes: 6.5e-2, benchmarks/results/inner_step.json);
    the paper rule at 1e-7: ~1e-6."""
    model, params, batch = setup

    def metagrad(outer, **kw):
        l_out, _ = outer(model, params, batch, **kw)
        return torch.cat([g.flatten() for g in torch.autograd.grad(l_out, list(params.values()))])

    def rel(a, b):
        return float((a - b).norm() / a.norm())

    matched = rel(metagrad(bml_outer_loss, alpha=GAMMA, inner_rule=rule),
                  metagrad(dml_outer_loss, alpha=GAMMA, inner_rule=rule))
    paper = rel(metagrad(bml_outer_loss, alpha=1e-7), metagrad(dml_outer_loss, alpha=1e-7))
    assert matched >= {"matched": 1e-2, "adam": 2e-3}[rule]
    assert paper < 1e-4


def test_train_records_the_rule_only_when_not_the_default(smoke_worlds, tmp_path):
    """config.json (hence the run hash) of a "paper" run is unchanged; another rule is recorded; an unknown rule is
    an error before anything is written."""
    from metacomp_lite.method import atomic  # noqa: PLC0415
    from metacomp_lite.method.train import train  # noqa: PLC0415

    data = {"kind": "vkitti2", "root": str(smoke_worlds / "vkitti2"), "options": {"conditions": ["clone"]}}
    kw = dict(method="dml", data=data, model_config={**TINY_MODEL, "use_coarse": True}, steps=1, batch_size=2,
              progress=False, seed=0)
    with pytest.raises(ValueError, match="inner_rule"):
        train(out_dir=tmp_path / "bad", inner_rule="sgd", **kw)
    assert not (tmp_path / "bad").exists()
    paper = atomic.read_json(train(out_dir=tmp_path / "paper", alpha=1e-7, **kw) / "config.json")
    assert "inner_rule" not in paper
    matched = atomic.read_json(train(out_dir=tmp_path / "matched", alpha=GAMMA, inner_rule="matched", **kw)
                               / "config.json")
    assert matched.pop("inner_rule") == "matched"
    assert {k: v for k, v in matched.items() if k != "alpha"} == {k: v for k, v in paper.items() if k != "alpha"}


def test_profiles_use_the_adam_rule_at_the_online_rate():
    """Every profile's BML/DML inner step is the adam rule at the profile's online rate gamma; the paper's SGD at
    1e-7 is the variant "paper"; the resolver passes the rule, its floor and the continued warm start to train()."""
    from metacomp_lite import experiments as X  # noqa: PLC0415
    from metacomp_lite.study.profiles import PROFILES  # noqa: PLC0415

    for name, prof in PROFILES.items():
        for method in ("bml", "dml"):
            assert prof["train"][method]["inner_rule"] == "adam", (name, method)
            assert prof["train"][method]["alpha"] == prof["online"]["lr"], (name, method)
        assert prof["train"]["variants"]["paper"] == {"inner_rule": "paper", "alpha": 1e-7}
    kw = X.train_arguments("quick", method="bml", data={"kind": "vkitti2", "root": "/x"}, out_dir="/y",
                           use_coarse=True, seed=0, device="cpu", lf_run="/z")
    assert (kw["inner_rule"], kw["inner_floor"], kw["alpha"], kw["init_continue"]) == ("adam", 0.5, 1e-3, True)
    assert kw["init_from"] == "/z/checkpoints/step-0000180"
    kw = X.train_arguments("quick", method="bml", data={"kind": "vkitti2", "root": "/x"}, out_dir="/y",
                           use_coarse=True, seed=0, device="cpu", lf_run="/z", variant="paper")
    assert "inner_rule" not in kw and kw["alpha"] == 1e-7  # "paper" is train()'s default: config.json as before
    assert X.train_arguments("quick", method="dml", data={"kind": "vkitti2", "root": "/x"}, out_dir="/y",
                             lf_run="/z", variant="fo")["first_order"] is True
    with pytest.raises(ValueError, match="variant"):
        X.train_arguments("quick", method="lf", data={"kind": "vkitti2", "root": "/x"}, out_dir="/y", variant="fo")


def test_bench_inner_step_reports_every_group_rule_and_target(tmp_path):
    """benchmarks/bench_inner_step.py at a tiny size: the keys of its JSON (no numeric targets asserted here)."""
    import sys  # noqa: PLC0415
    from pathlib import Path  # noqa: PLC0415

    bench = Path(__file__).resolve().parents[1] / "benchmarks"
    sys.path.insert(0, str(bench))
    try:
        import bench_inner_step  # noqa: PLC0415
        import common  # noqa: PLC0415

        threads = torch.get_num_threads()
        res = bench_inner_step.run(profile="smoke", threads=1, height=16, width=32, batch=2, model_width=0.0625,
                                   warm_steps=1)
        torch.set_num_threads(threads)
        path = common.write_result(tmp_path, res)
    finally:
        sys.path.remove(str(bench))
    assert path.name == "inner_step.json"
    for rule in INNER_RULES:
        assert set(res["targets"][rule]) == {"displacement_within_3x", "metagrad_diff_at_least_1pct"}
        assert math.isfinite(res["ratios"][f"metagrad_{rule}_bml_vs_dml"])
        for m in ("bml", "dml"):
            for g in GROUPS:
                assert res["ratios"][f"{m}_{rule}_{g}_inner_over_online"] >= 0.0
    assert res["targets"]["matched"]["displacement_within_3x"] and res["targets"]["adam"]["displacement_within_3x"]


def test_adam_rule_is_adams_first_step_above_the_median(setup):
    """Above its group's median |g| every weight takes torch Adam's first step (lr * sign(g)); below it moves less,
    in the same direction; no weight moves by more than gamma."""
    model, params, batch = setup
    from metacomp_lite.method.losses import loss_fc  # noqa: PLC0415
    D = pair_t(batch)
    net = build_model(use_coarse=True, **TINY_MODEL)
    net.load_state_dict({k: v.detach() for k, v in params.items()}, strict=False)
    opt = torch.optim.Adam(net.parameters(), lr=GAMMA)
    loss_fc(net(D), D, reduction="sum").backward()
    opt.step()
    fast, l_in = bml_inner(model, params, D, alpha=GAMMA, inner_rule="adam")
    above = _above_floor(model, params, l_in, list(params))
    counts = {g: [0, 0, 0] for g in GROUPS}  # above the floor, all, with a gradient beyond eps
    for k, p in net.named_parameters():
        step, adam = (fast[k] - params[k]).detach(), (p - params[k]).detach()
        if k not in above:  # the loss does not reach it: neither rule moves it
            assert float(step.abs().max()) == 0.0 and float(adam.abs().max()) == 0.0, k
            continue
        m, a = above[k]
        c = counts[model.group_of(k)]
        c[0], c[1], c[2] = c[0] + int(m.sum()), c[1] + m.numel(), c[2] + int((a > ADAM_EPS).sum())
        # torch Adam's first step is lr * g / (|g| + eps): it falls short of lr * sign(g) by lr * eps / (|g| + eps)
        tol = 2e-2 * GAMMA + GAMMA * ADAM_EPS / (a + ADAM_EPS)
        assert bool(((step - adam).abs() <= tol)[m].all()), k
        assert bool((step[~m].abs() <= GAMMA * (1 + 1e-3)).all()), k
        assert bool((step[~m] * adam[~m] >= 0).all()), k
    for g, (n_above, n_all, n_live) in counts.items():  # the upper half, or every live gradient when the median is 0
        assert n_above >= min(n_all // 2, n_live) * 0.99, g


def test_adam_rule_jacobian_on_a_quadratic():
    """On L = 1/2 p^T A p (g = A p, H = A) and L_out = c . p', d L_out / d p = c - alpha * A (c * 1[|g| < m] / m),
    m the median of |g| (+ eps), computed by hand; the first-order gradient is c."""
    gen = torch.Generator().manual_seed(3)
    n = 9
    B = torch.randn(n, n, generator=gen, dtype=torch.float64)
    A = B @ B.T + torch.eye(n, dtype=torch.float64)
    p = torch.randn(n, generator=gen, dtype=torch.float64).requires_grad_(True)
    c = torch.randn(n, generator=gen, dtype=torch.float64)
    alpha = 0.01
    for first_order in (False, True):
        loss = 0.5 * p @ A @ p
        new = sgd_update({"p": p}, loss, ["p"], alpha=alpha, first_order=first_order, rule="adam")
        (grad,) = torch.autograd.grad((c * new["p"]).sum(), [p])
        g = (A @ p).detach()
        m = g.abs().kthvalue(int(math.floor(0.5 * (n - 1))) + 1).values + ADAM_EPS
        assert torch.allclose(new["p"].detach(), p.detach() - alpha * g / torch.clamp(g.abs(), min=m))
        expect = c if first_order else c - alpha * A @ (c * (g.abs() < m).double() / m)
        assert torch.allclose(grad, expect, atol=1e-12), first_order
    with pytest.raises(ValueError, match="inner_floor"):
        sgd_update({"p": p}, 0.5 * p @ A @ p, ["p"], alpha=alpha, first_order=False, rule="adam", floor=1.5)
