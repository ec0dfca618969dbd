"""Online adaptation: the protocol (score first, then adapt; reset per video), the modes, skips and averaging."""

from __future__ import annotations

import copy
import math

import pandas as pd
import pytest
import torch

from metacomp_lite import online
from metacomp_lite.data import load_sequences
from metacomp_lite.losses import loss_f
from metacomp_lite.metrics import depth_metrics
from metacomp_lite.model import build_model
from metacomp_lite.online import EVAL_PRESETS, adapt_online, evaluate

from conftest import TINY_MODEL

LR = 1e-3


class ListSequence:
    """An in-memory sequence (frames may be edited, e.g. to inject a NaN)."""

    def __init__(self, name, items):
        self.name = name
        self.items = items

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


@pytest.fixture(scope="module")
def videos(smoke_worlds):
    seqs = load_sequences("kitti", smoke_worlds / "kitti", split="val")
    return [ListSequence(s.name, [s[i] for i in range(len(s))]) for s in seqs]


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
            pred = online._predict(model, {k: (v.unsqueeze(0) if torch.is_tensor(v) else v) for k, v in item.items()})
            assert r["rmse"] == pytest.approx(_score(pred, item["gt"])["rmse"], rel=1e-6)
            assert math.isnan(r["loss"])


class Spy:
    """Records, for each optimizer step of adapt_online, which parameter groups changed."""

    def __init__(self, monkeypatch):
        self.steps = []
        real = online._step

        def spy(optimizer, loss, params, guard, **kw):
            net = self.net
            before = _params(net)
            ok = real(optimizer, loss, params, guard, **kw)
            after = _params(net)
            self.steps.append({net.group_of(k) for k in before if not torch.equal(before[k], after[k])})
            return ok

        monkeypatch.setattr(online, "_step", spy)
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
            pred = online._predict(net, {k: b(v) for k, v in f2.items() if torch.is_tensor(v)})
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
