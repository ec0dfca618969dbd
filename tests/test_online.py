"""Online adaptation: the protocol (score first, then adapt; reset per video), the modes, skips and averaging."""

from __future__ import annotations

import copy
import math

import pandas as pd
import pytest
import torch

from metacomp_lite.method import online
from metacomp_lite.method.losses import loss_f
from metacomp_lite.method.metrics import depth_metrics
from metacomp_lite.method.model import build_model
from metacomp_lite.method.online import EVAL_PRESETS, adapt_online, evaluate

from fixtures import ListSequence, grab_adapted_copies
from conftest import TINY_MODEL

LR = 1e-3


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return build_model(**TINY_MODEL, use_coarse=True).eval()


def _params(m):
    return {k: v.detach().clone() for k, v in m.named_parameters()}


def _score(pred, gt):
    p = EVAL_PRESETS["kitti"]
    return depth_metrics(pred.clamp(p["pred_min"], p["pred_max"]), gt, min_depth=p["min_depth"],
                         max_depth=p["max_depth"])


def test_adapt_online_never_modifies_the_pretrained_model(model, videos):
    before = _params(model)
    for mode in online.MODES:
        adapt_online(model, videos[0], mode, LR, max_frames=3, device="cpu")
    after = _params(model)
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_none_is_inference_only(model, videos):
    rows, _ = adapt_online(model, videos[0], "none", LR, device="cpu")
    with torch.no_grad():
        for r in rows:
            item = videos[0][r["index"]]
            pred = online.predict(model, {k: (v.unsqueeze(0) if torch.is_tensor(v) else v) for k, v in item.items()})
            assert r["rmse"] == pytest.approx(_score(pred, item["gt"])["rmse"], rel=1e-6)
            assert math.isnan(r["loss"])


class Spy:
    """Records, for each optimizer step of adapt_online, which parameter groups changed."""

    def __init__(self, monkeypatch):
        self.steps = []
        real = online.guarded_step

        def spy(optimizer, loss, params, guard, **kw):
            net = self.net
            before = _params(net)
            ok = real(optimizer, loss, params, guard, **kw)
            after = _params(net)
            self.steps.append({net.group_of(k) for k in before if not torch.equal(before[k], after[k])})
            return ok

        monkeypatch.setattr(online, "guarded_step", spy)
        real_copy = copy.deepcopy

        def grab(obj, *a, **k):
            out = real_copy(obj, *a, **k)
            if isinstance(obj, torch.nn.Module):
                self.net = out
            return out

        monkeypatch.setattr(online.copy, "deepcopy", grab)


@pytest.mark.parametrize("mode", ["lf", "bml"])
def test_lf_and_bml_change_all_groups(model, videos, monkeypatch, mode):
    spy = Spy(monkeypatch)
    adapt_online(model, videos[0], mode, LR, max_frames=3, device="cpu")
    assert len(spy.steps) == 2  # frames 1 and 2 (frame 0 has no previous frame)
    assert all(s == {"coarse", "depth", "pose"} for s in spy.steps)


def test_dml_step_1_changes_only_coarse_and_step_2_only_depth_and_pose(model, videos, monkeypatch):
    spy = Spy(monkeypatch)
    adapt_online(model, videos[0], "dml", LR, max_frames=3, device="cpu")
    assert spy.steps == [{"coarse"}, {"depth", "pose"}, {"coarse"}, {"depth", "pose"}]


@pytest.mark.parametrize("mode", ["lf", "bml", "dml"])
def test_score_first_then_adapt(model, videos, mode):
    seq = videos[1]
    base, _ = adapt_online(model, seq, "none", LR, max_frames=3, device="cpu")
    rows, _ = adapt_online(model, seq, mode, LR, max_frames=3, device="cpu")
    for i in (0, 1):  # frame 0 is never adapted on; frame 1 is scored before its own update
        assert rows[i]["rmse"] == base[i]["rmse"] and rows[i]["mae"] == base[i]["mae"]
    assert rows[2]["rmse"] != base[2]["rmse"]
    if mode == "lf":  # frame 2 is scored by the model after exactly one update, the one made on frame 1
        net = copy.deepcopy(model)
        opt = torch.optim.Adam(net.parameters(), lr=LR)
        f0, f1, f2 = (seq[i] for i in range(3))
        b = lambda t: t.unsqueeze(0)  # noqa: E731
        D = {"image_prev": b(f0["image"]), "image": b(f1["image"]), "sparse": b(f1["sparse"]), "K": b(f1["K"])}
        loss_f(net(D), D).backward()
        opt.step()
        with torch.no_grad():
            pred = online.predict(net, {k: b(v) for k, v in f2.items() if torch.is_tensor(v)})
        assert rows[2]["rmse"] == pytest.approx(_score(pred, f2["gt"])["rmse"], rel=1e-6)


def test_reset_per_video(model, videos):
    alone = evaluate(model, [videos[1]], mode="dml", lr=LR, device="cpu")["frames"]
    after = evaluate(model, [videos[0], videos[1]], mode="dml", lr=LR, device="cpu")["frames"]
    after = after[after["video"] == videos[1].name].reset_index(drop=True)
    pd.testing.assert_frame_equal(alone.drop(columns="seconds"), after.drop(columns="seconds"))


def test_non_finite_loss_skips_the_update_and_is_counted(model, videos):
    seq = ListSequence("nan", [dict(item) for item in videos[1].items])
    bad = seq.items[1]["sparse"].clone()
    bad[bad > 0] = float("nan")
    seq.items[1]["sparse"] = bad
    rows, _ = adapt_online(model, seq, "lf", LR, max_frames=4, device="cpu")
    assert [r["skipped"] for r in rows] == [0, 1, 0, 0]
    # the skipped update left the weights untouched: frame 2 scores like the pre-trained model
    base, _ = adapt_online(model, seq, "none", LR, max_frames=4, device="cpu")
    assert rows[2]["rmse"] == base[2]["rmse"]
    assert all(math.isfinite(r["rmse"]) for r in rows[2:])


def test_evaluate_averages_frames_then_videos_and_writes_its_tables(model, videos, tmp_path):
    res = evaluate(model, videos, mode="lf", lr=LR, device="cpu", out_dir=tmp_path)
    per_video = res["frames"].groupby("video")["rmse"].mean()
    assert res["overall"]["rmse"] == pytest.approx(per_video.mean())
    assert res["overall"]["rmse"] != pytest.approx(res["frames"]["rmse"].mean())  # videos differ in length
    frames = pd.read_csv(tmp_path / "frames.csv")
    assert {"video", "frame", "mae", "rmse", "imae", "irmse", "loss", "skipped"} <= set(frames.columns)
    assert (tmp_path / "summary.json").exists() and (tmp_path / "curves.csv").exists()


def test_dml_mode_needs_coarse_net(videos):
    torch.manual_seed(0)
    no_coarse = build_model(**TINY_MODEL, use_coarse=False)
    with pytest.raises(ValueError, match="CoarseNet"):
        adapt_online(no_coarse, videos[0], "dml", LR, device="cpu")


# ------------------------------------------------------------------------------------------------------------------
# Eq. (7) and the single steps of lf / bml pinned against a reference written here: the whole model run through
# torch.func.functional_call on explicit parameter dicts, gradients by torch.autograd.grad, Adam by hand.
# ------------------------------------------------------------------------------------------------------------------
from torch.func import functional_call  # noqa: E402

from metacomp_lite.method.losses import loss_c  # noqa: E402

REF_LR = 1e-3
REF_ATOL = 1e-10  # float64: the code and the reference agree to ~1e-15 (the comparisons' tolerance)
# The paper's weights (Sec. IV-B) written out, and a photometric-only variant in which L_ph and the pose carry the
# whole gradient (the tiny untrained model's L_f is otherwise almost all L_sd).
WEIGHTS = {"paper": ({"w_sd": 1.0, "w_ph": 2.0, "w_sm": 0.1}, {"w_csd": 1.0, "w_cph": 2.0}, 0.1),
           "photometric": ({"w_sd": 0.0, "w_ph": 2.0, "w_sm": 0.1}, {"w_csd": 0.0, "w_cph": 2.0}, 0.1)}


def _as_double(seq, n):
    return ListSequence(seq.name, [{k: (v.double() if torch.is_tensor(v) and v.is_floating_point() else v)
                                    for k, v in seq[i].items()} for i in range(n)])


def _adam(theta, grads, state, lr, b1=0.9, b2=0.999, eps=1e-8):
    """torch.optim.Adam's update (defaults), by hand, on the parameters that received a gradient."""
    new = dict(theta)
    for name, g in grads.items():
        if g is None:
            continue
        m, v, t = state.get(name, (torch.zeros_like(g), torch.zeros_like(g), 0))
        m, v, t = b1 * m + (1 - b1) * g, b2 * v + (1 - b2) * g * g, t + 1
        state[name] = (m, v, t)
        new[name] = theta[name] - lr * (m / (1 - b1 ** t)) / ((v / (1 - b2 ** t)).sqrt() + eps)
    return new


def reference_online(model, seq, mode, weights, *, lr=REF_LR, prev_is_current=False, identity_pose=False,
                     stale_coarse=False, lam_override=None):
    """The online protocol by hand: for frames t >= 1, score (the depth of the current weights), then one step on
    D_t = (I_{t-1}, I_t, S_t). Returns (parameters after the last frame, {t: depth scored at t}).

    lf: Adam on L_f over all parameters. bml: Adam on L_f + lambda L_c over all parameters.
    dml (Eq. 7): theta^c <- Adam on L_c(theta^c, theta^p) ; then theta^{d,p} <- Adam on
    L_f(theta^c_new, theta^d, theta^p), the final depth computed through the *updated* CoarseNet.
    The keywords make the mistakes the tests must see: the current image as the previous one, an identity pose,
    DML's step 2 through the stale CoarseNet, another lambda."""
    f_w, c_w, lam = weights
    lam = lam if lam_override is None else lam_override
    names = [n for n, _ in model.named_parameters()]
    coarse = [n for n in names if n.startswith("coarse_net.")]
    depth_pose = [n for n in names if n.startswith(("depth_net.", "pose_net."))]
    theta = {n: p.detach().clone() for n, p in model.named_parameters()}
    state: dict = {}
    scored = {}
    b = lambda t: t.unsqueeze(0)  # noqa: E731
    for t in range(1, len(seq)):
        prev, cur = seq[t - 1], seq[t]
        D = {"image_prev": b(cur["image"] if prev_is_current else prev["image"]), "image": b(cur["image"]),
             "sparse": b(cur["sparse"]), "K": b(cur["K"])}

        def run(params):
            out = dict(functional_call(model, params, (D,)))
            if identity_pose:
                out["T_t_to_s"] = torch.eye(4, dtype=out["T_t_to_s"].dtype).expand_as(out["T_t_to_s"])
            return out

        def grads(loss, params, wrt):
            gs = torch.autograd.grad(loss, [params[n] for n in wrt], allow_unused=True)
            return dict(zip(wrt, gs))

        leaves = {n: v.clone().requires_grad_(True) for n, v in theta.items()}
        out = run(leaves)
        scored[t] = out["depth"].detach().squeeze(0)
        if mode in ("lf", "bml"):
            loss = loss_f(out, D, **f_w)
            if mode == "bml":
                loss = loss + lam * loss_c(out, D, **c_w)
            theta = _adam(theta, grads(loss, leaves, names), state, lr)
        else:
            theta_c = _adam(theta, grads(loss_c(out, D, **c_w), leaves, coarse), state, lr)
            at = theta if stale_coarse else theta_c
            leaves2 = {n: v.clone().requires_grad_(n in depth_pose) for n, v in at.items()}
            step2 = _adam(at, grads(loss_f(run(leaves2), D, **f_w), leaves2, depth_pose), state, lr)
            theta = {**step2, **{n: theta_c[n] for n in coarse}}
    return theta, scored


def _max_diff(a, b):
    return max(float((a[k] - b[k]).abs().max()) for k in a)


def adapted(model, seq, mode, weights, monkeypatch):
    """adapt_online on ``seq`` (every frame); returns (the adapted copy's parameters at the end, the kept depth)."""
    grabbed = grab_adapted_copies(monkeypatch)
    f_w, c_w, lam = weights
    # the paper's weights are not passed: adapt_online's own defaults must be them
    kw = None if weights is WEIGHTS["paper"] else {**f_w, **c_w, "lam": lam}
    rows, kept = adapt_online(model, seq, mode, REF_LR, loss_kwargs=kw, explode_ratio=None,
                              keep_frames=range(len(seq)), device="cpu")
    monkeypatch.undo()
    assert len(grabbed) == 1, "adapt_online is expected to adapt one deep copy of the model"
    assert [r["skipped"] for r in rows] == [0] * len(seq)
    return {k: v.detach() for k, v in grabbed[0].named_parameters()}, kept


@pytest.fixture(scope="module")
def double_model():
    torch.manual_seed(0)
    return build_model(**TINY_MODEL, use_coarse=True).double().eval()


@pytest.fixture(scope="module")
def double_video(videos):
    return _as_double(videos[0], 4)  # frame 0 scored only, three adaptations (Adam's later steps see magnitudes)


@pytest.mark.parametrize("weights", sorted(WEIGHTS))
@pytest.mark.parametrize("mode", ["lf", "bml", "dml"])
def test_online_step_matches_the_reference(double_model, double_video, monkeypatch, mode, weights):
    got, kept = adapted(double_model, double_video, mode, WEIGHTS[weights], monkeypatch)
    ref, scored = reference_online(double_model, double_video, mode, WEIGHTS[weights])
    assert set(got) == set(ref)
    assert _max_diff(got, ref) < REF_ATOL
    for t, depth in scored.items():  # score first, then adapt: frame t is scored by the weights after t-1 steps
        torch.testing.assert_close(kept[t], depth, rtol=1e-9, atol=1e-9)
    if mode == "dml":  # Eq. 7 moved every group
        moved = {double_model.group_of(k) for k, v in double_model.named_parameters() if not torch.equal(v, got[k])}
        assert moved == {"coarse", "depth", "pose"}


@pytest.mark.parametrize(("weights", "mode", "mistake"), [
    ("photometric", "lf", {"prev_is_current": True}), ("photometric", "lf", {"identity_pose": True}),
    ("photometric", "bml", {"prev_is_current": True}), ("photometric", "bml", {"identity_pose": True}),
    ("photometric", "dml", {"prev_is_current": True}), ("photometric", "dml", {"identity_pose": True}),
    ("photometric", "dml", {"stale_coarse": True}), ("paper", "dml", {"stale_coarse": True}),
    ("paper", "dml", {"prev_is_current": True}), ("paper", "bml", {"lam_override": 1.0})])
def test_the_online_fixture_sees_each_mistake(double_model, double_video, mode, mistake, weights):
    """The reference comparison above is sensitive: each mistake moves the adapted weights far beyond its tolerance."""
    ref, _ = reference_online(double_model, double_video, mode, WEIGHTS[weights])
    bad, _ = reference_online(double_model, double_video, mode, WEIGHTS[weights], **mistake)
    assert _max_diff(bad, ref) > 1e4 * REF_ATOL


@pytest.mark.parametrize("config", [{"output": "residual"}, {"depth_input": "dense+sparse"}],
                         ids=["residual", "dense+sparse"])
@pytest.mark.parametrize("mode", ["bml", "dml"])
def test_online_step_matches_the_reference_for_other_depth_net_configs(double_video, monkeypatch, mode, config):
    """Eq. 7 and the bml step do not depend on DepthNet's parameterisation: the reference runs the whole model."""
    from metacomp_lite.method.model import DEFAULT_MODEL_CONFIG

    if not set(config) <= set(DEFAULT_MODEL_CONFIG):
        pytest.skip(f"no model config key {sorted(set(config) - set(DEFAULT_MODEL_CONFIG))}")
    torch.manual_seed(0)
    model = build_model(**TINY_MODEL, **config, use_coarse=True).double().eval()
    got, _ = adapted(model, double_video, mode, WEIGHTS["photometric"], monkeypatch)
    ref, _ = reference_online(model, double_video, mode, WEIGHTS["photometric"])
    assert _max_diff(got, ref) < REF_ATOL
