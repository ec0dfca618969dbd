"""Tests of metacomp_lite.method.model: MetaCompModel, parameter groups, build_model/config."""

from __future__ import annotations

import json

import pytest
import torch
from torch.func import functional_call

from metacomp_lite.method.model import DEFAULT_MODEL_CONFIG, MetaCompModel, build_model
from metacomp_lite.method.nets import DepthNet, PoseNet

TINY = {"width": 0.125, "pose_width": 0.125}
KEYS = ("depth", "coarse", "confidence", "T_t_to_s", "pose_vec")


def _pair(b=2, h=32, w=48, seed=0):
    g = torch.Generator().manual_seed(seed)
    sparse = (2 + 40 * torch.rand(b, 1, h, w, generator=g)) * (torch.rand(b, 1, h, w, generator=g) < 0.1)
    return {
        "image_prev": torch.rand(b, 3, h, w, generator=g),
        "image": torch.rand(b, 3, h, w, generator=g),
        "sparse": sparse,
        "K": torch.eye(3).expand(b, 3, 3),
    }


def _perturbed(model, scale=0.05, seed=1):
    g = torch.Generator().manual_seed(seed)
    return {n: p.detach() + scale * torch.randn(p.shape, generator=g) for n, p in model.named_parameters()}


@pytest.mark.parametrize("cfg", [dict(TINY), {**TINY, "use_coarse": False}, {**TINY, "norm": "batch"}])
def test_functional_call_equals_load_state_dict(cfg):
    model = build_model(seed=0, **cfg).eval()
    D = _pair()
    before = model(D)
    params = _perturbed(model)
    buffers = {n: b.clone() for n, b in model.named_buffers()}
    out_fc = functional_call(model, {**params, **buffers}, (D,))
    loaded = build_model(seed=123, **cfg).eval()
    loaded.load_state_dict({**params, **buffers}, strict=True)
    out_ld = loaded(D)
    for k in KEYS:
        if out_ld[k] is None:
            assert out_fc[k] is None and k in ("coarse", "confidence") and not model.use_coarse
            continue
        torch.testing.assert_close(out_fc[k], out_ld[k], rtol=1e-6, atol=1e-6)
    assert not torch.allclose(out_fc["depth"], before["depth"])  # the substitution took effect
    torch.testing.assert_close(model(D)["depth"], before["depth"], rtol=0, atol=0)  # module untouched


def test_parts_keyword_through_functional_call():
    model = build_model(seed=0, **TINY)
    D = _pair()
    params = _perturbed(model)
    full = functional_call(model, params, (D,))
    part = functional_call(model, params, (D,), {"parts": ("coarse", "pose")})
    assert part["depth"] is None
    for k in ("coarse", "confidence", "T_t_to_s", "pose_vec"):
        torch.testing.assert_close(part[k], full[k], rtol=0, atol=0)
    with pytest.raises(ValueError, match="unknown parts"):
        model(D, parts=("everything",))


@pytest.mark.parametrize("use_coarse", [True, False])
def test_param_groups_partition_all_parameters(use_coarse):
    model = build_model(seed=0, use_coarse=use_coarse, **TINY)
    groups = model.param_groups()
    assert set(groups) == {"coarse", "depth", "pose"}
    names = [n for n, _ in model.named_parameters()]
    flat = [n for g in groups.values() for n in g]
    assert sorted(flat) == sorted(names) and len(flat) == len(set(flat))
    prefix = {"coarse": "coarse_net.", "depth": "depth_net.", "pose": "pose_net."}
    for g, members in groups.items():
        assert all(n.startswith(prefix[g]) and model.group_of(n) == g for n in members)
    assert groups["depth"] and groups["pose"]
    assert bool(groups["coarse"]) == use_coarse
    with pytest.raises(ValueError, match="no group"):
        model.group_of("something.weight")


def test_without_coarse_net_depthnet_sees_the_sparse_input():
    model = build_model(seed=0, use_coarse=False, **TINY)
    assert model.coarse_net is None
    assert not any(n.startswith("coarse_net.") for n in model.state_dict())
    seen = {}
    model.depth_net.register_forward_pre_hook(lambda m, args: seen.update(depth=args[1]))
    D = _pair()
    out = model(D)
    assert out["coarse"] is None and out["confidence"] is None
    assert torch.equal(seen["depth"], D["sparse"])
    with pytest.raises(ValueError, match="no CoarseNet"):
        model.forward_coarse(D["sparse"])


def test_with_coarse_net_depthnet_sees_the_coarse_map():
    model = build_model(seed=0, **TINY)
    seen = {}
    model.depth_net.register_forward_pre_hook(lambda m, args: seen.update(depth=args[1]))
    out = model(_pair())
    assert torch.equal(seen["depth"], out["coarse"])
    assert out["coarse"].shape == out["depth"].shape == out["confidence"].shape == (2, 1, 32, 48)
    assert out["T_t_to_s"].shape == (2, 4, 4) and out["pose_vec"].shape == (2, 6)


def test_part_methods_agree_with_forward():
    model = build_model(seed=0, **TINY)
    D = _pair()
    out = model(D)
    coarse, conf = model.forward_coarse(D["sparse"])
    torch.testing.assert_close(coarse, out["coarse"], rtol=0, atol=0)
    torch.testing.assert_close(model.forward_depth(D["image"], coarse), out["depth"], rtol=0, atol=0)
    T, vec = model.forward_pose(D["image_prev"], D["image"])
    torch.testing.assert_close(T, out["T_t_to_s"], rtol=0, atol=0)


def test_second_order_meta_gradient_through_functional_call_is_finite():
    model = build_model(seed=0, **TINY)
    D = _pair(b=1, h=16, w=32)
    params = dict(model.named_parameters())

    def loss_of(p):
        out = functional_call(model, p, (D,))
        return out["depth"].mean() + out["coarse"].mean() + (out["pose_vec"] ** 2).sum()

    grads = torch.autograd.grad(loss_of(params), list(params.values()), create_graph=True)
    fast = {n: p - 1e-3 * g for (n, p), g in zip(params.items(), grads)}
    meta = torch.autograd.grad(loss_of(fast), list(params.values()), allow_unused=True)
    assert all(g is None or torch.isfinite(g).all() for g in meta)
    assert any(g is not None and g.abs().sum() > 0 for g in meta)


def test_config_round_trip_and_json():
    model = build_model(seed=0, use_coarse=False, norm="batch", pose_norm="group", **TINY)
    cfg = model.config
    assert set(cfg) == set(DEFAULT_MODEL_CONFIG)
    assert json.loads(json.dumps(cfg)) == cfg
    assert cfg["use_coarse"] is False and cfg["norm"] == "batch" and cfg["pose_norm"] == "group"
    rebuilt = build_model(**cfg)
    a, b = model.state_dict(), rebuilt.state_dict()
    assert list(a) == list(b) and all(a[k].shape == b[k].shape for k in a)
    assert rebuilt.config == cfg
    with pytest.raises(ValueError, match="unknown config keys"):
        build_model(widht=0.5)


def test_constructor_checks():
    d, p = DepthNet(width=0.125), PoseNet(width=0.125)
    with pytest.raises(ValueError, match="needs a coarse_net"):
        MetaCompModel(None, d, p, use_coarse=True)
    model = MetaCompModel(None, d, p, use_coarse=False)
    with pytest.raises(ValueError, match="lacks"):
        model({"image": torch.rand(1, 3, 16, 16)})


def test_same_seed_same_model_and_global_rng_untouched():
    D = _pair()
    torch.manual_seed(7)
    expected_next = torch.rand(3)
    torch.manual_seed(7)
    a = build_model(seed=5, **TINY)
    assert torch.equal(torch.rand(3), expected_next)  # build_model(seed=...) forks the RNG
    b = build_model(seed=5, **TINY)
    c = build_model(seed=6, **TINY)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)
    oa, ob = a(D), b(D)
    for k in KEYS:
        assert torch.equal(oa[k], ob[k])


def test_default_gn_model_is_the_same_function_in_train_and_eval():
    model = build_model(seed=0, **TINY)
    D = _pair()
    a = model.train()(D)
    b = model.eval()(D)
    for k in KEYS:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
