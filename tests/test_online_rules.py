"""The simpler online-adaptation rules (modes norm / decoder / mad, k steps per frame, the loss-spike reset): what
each one changes, pinned to the bit after every frame, and the reset back to the pre-trained state."""

from __future__ import annotations

import pytest
import torch

from metacomp_lite import cli
from metacomp_lite.method import online
from metacomp_lite.method.model import build_model
from metacomp_lite.method.online import adapt_online, mad_blocks, rule_parameters

from conftest import TINY_MODEL
from fixtures import ListSequence, grab_adapted_copies

LR = 1e-3


@pytest.fixture(scope="module")
def long_video(videos):
    return max(videos, key=len)


@pytest.fixture(scope="module", params=[True, False], ids=["coarse", "no_coarse"])
def model(request):
    torch.manual_seed(0)
    return build_model(**TINY_MODEL, use_coarse=request.param).eval()


def _params(m):
    return {k: v.detach().clone() for k, v in m.named_parameters()}


def run_watched(model, seq, mode, monkeypatch, **kw):
    """adapt_online, with the adapted copy's parameters recorded after every frame: (rows, [params after frame i])."""
    after = []
    grabbed = grab_adapted_copies(monkeypatch)
    try:
        rows, _ = adapt_online(model, seq, mode, LR, device="cpu", explode_ratio=None,
                               on_frame=lambda _: after.append(_params(grabbed[0])), **kw)
    finally:
        monkeypatch.undo()
    assert len(grabbed) == 1
    return rows, after


def _changed(a, b):
    return {k for k in a if not torch.equal(a[k], b[k])}


# ------------------------------------------------------------------------------------------------ the sets

def test_norm_parameters_are_exactly_the_affine_parameters_of_the_normalisation_layers(model):
    names = set(rule_parameters(model, "norm"))
    norms = {f"{m}.{p}" for m, mod in model.named_modules() if isinstance(mod, torch.nn.GroupNorm)
             for p, _ in mod.named_parameters(recurse=False)}
    assert names == norms and names
    assert all(n.endswith((".weight", ".bias")) for n in names)
    # DepthNet and PoseNet both normalise; CoarseNet has no norm layer
    assert {model.group_of(n) for n in names} == {"depth", "pose"}


def test_norm_mode_refuses_a_model_without_normalisation():
    torch.manual_seed(0)
    plain = build_model(**{**TINY_MODEL, "norm": "none"})
    with pytest.raises(ValueError, match="normalisation"):
        rule_parameters(plain, "norm")


def test_decoder_parameters_are_depth_nets_decoder(model):
    names = rule_parameters(model, "decoder")
    assert names and all(n.startswith(tuple(f"depth_net.{m}." for m in online.DECODER_MODULES)) for n in names)
    enc = [n for n, _ in model.named_parameters() if n.startswith(("depth_net.layer", "depth_net.conv1_"))]
    assert enc and not set(enc) & set(names)
    assert "depth_net.convtf.weight" in names and "depth_net.convt5.0.weight" in names


def test_mad_blocks_partition_the_parameters(model):
    blocks = mad_blocks(model)
    flat = [n for names in blocks.values() for n in names]
    assert sorted(flat) == sorted(n for n, _ in model.named_parameters())
    assert len(flat) == len(set(flat))  # no parameter in two blocks
    assert all(blocks.values())
    assert ("coarse" in blocks) == model.use_coarse


# ------------------------------------------------------------------------------------------------ what a frame changes

@pytest.mark.parametrize("mode", ["norm", "decoder"])
def test_a_fixed_set_rule_changes_only_its_set_after_every_frame(model, long_video, monkeypatch, mode):
    allowed = set(rule_parameters(model, mode))
    rows, after = run_watched(model, long_video, mode, monkeypatch, max_frames=5)
    before = _params(model)
    assert _changed(before, after[0]) == set()  # frame 0 is scored, not adapted on
    for i in range(1, len(after)):
        moved = _changed(after[i - 1], after[i])
        assert moved and moved <= allowed, (i, sorted(moved - allowed)[:3])
    # the set does move as a whole over the video: every allowed tensor changed, nothing else did
    assert _changed(before, after[-1]) == allowed


def test_mad_changes_exactly_the_block_it_drew_on_every_frame(model, long_video, monkeypatch):
    blocks = {b: set(n) for b, n in mad_blocks(model).items()}
    rows, after = run_watched(model, long_video, "mad", monkeypatch)
    assert rows[0]["block"] == ""
    drawn = []
    for i in range(1, len(after)):
        b = rows[i]["block"]
        moved = _changed(after[i - 1], after[i])
        assert b in blocks and moved and moved <= blocks[b], (i, b)
        drawn.append(b)
    assert len(set(drawn)) > 1  # blocks are drawn, not fixed


def test_mad_draws_are_seeded_and_every_video_starts_the_sampler_again(model, long_video):
    a, _ = adapt_online(model, long_video, "mad", LR, device="cpu")
    b, _ = adapt_online(model, long_video, "mad", LR, device="cpu")
    c, _ = adapt_online(model, long_video, "mad", LR, device="cpu", mad_seed=1)
    assert [r["block"] for r in a] == [r["block"] for r in b]
    assert [r["rmse"] for r in a] == [r["rmse"] for r in b]
    assert [r["block"] for r in a] != [r["block"] for r in c]


def test_mad_sampler_credits_the_gain_to_the_block_updated_last():
    s = online.MadSampler(["a", "b", "c"], decay=0.5, rate=1.0, seed=0)
    s.observe(10.0)
    first = s.sample()
    s.observe(7.0)  # expected 10 (two equal losses), seen 7: gain 3 for the block drawn before
    assert s.scores[s.blocks.index(first)] == pytest.approx(3.0)
    assert sum(s.scores) == pytest.approx(3.0)
    p = s.probabilities()
    assert p[s.blocks.index(first)] == max(p) and sum(p) == pytest.approx(1.0)
    second = s.sample()
    s.observe(7.0)  # expected 2*7 - 10 = 4, seen 7: gain -3 for the second block; the first decays to 1.5
    if second == first:
        assert s.scores[s.blocks.index(first)] == pytest.approx(0.5 * 3.0 - 3.0)
    else:
        assert s.scores[s.blocks.index(first)] == pytest.approx(1.5)
        assert s.scores[s.blocks.index(second)] == pytest.approx(-3.0)


# ------------------------------------------------------------------------------------------------ k steps per frame

class CountSteps:
    def __init__(self, monkeypatch):
        self.n = 0
        real = online.guarded_step

        def counted(*a, **k):
            self.n += 1
            return real(*a, **k)

        monkeypatch.setattr(online, "guarded_step", counted)


@pytest.mark.parametrize("mode", ["lf", "bml", "dml", "norm", "decoder", "mad"])
def test_steps_per_frame_is_honoured_by_every_mode(long_video, monkeypatch, mode):
    torch.manual_seed(0)
    model = build_model(**TINY_MODEL, use_coarse=True).eval()
    per_step = 2 if mode == "dml" else 1  # Eq. 7 makes two steps (CoarseNet, then DepthNet and PoseNet)
    counts = {}
    rows = {}
    for k in (1, 3):
        spy = CountSteps(monkeypatch)
        rows[k], _ = adapt_online(model, long_video, mode, LR, steps_per_frame=k, max_frames=4, device="cpu",
                                  explode_ratio=None)
        counts[k] = spy.n
        monkeypatch.undo()
    assert counts[1] == 3 * per_step and counts[3] == 3 * 3 * per_step  # frames 1..3 are adapted on
    for i in (0, 1):  # scored before any update: the same whatever k
        assert rows[3][i]["rmse"] == rows[1][i]["rmse"]
    assert rows[3][2]["rmse"] != rows[1][2]["rmse"]  # frame 2 is scored after k updates


def test_steps_per_frame_must_be_a_positive_integer(long_video):
    torch.manual_seed(0)
    model = build_model(**TINY_MODEL, use_coarse=True).eval()
    for bad in (0, 1.5):
        with pytest.raises(ValueError, match="steps_per_frame"):
            adapt_online(model, long_video, "lf", LR, steps_per_frame=bad, device="cpu")


# ------------------------------------------------------------------------------------------------ the reset

SPIKE = 5  # the frame whose sparse input is corrupted (frames 1-3 fill the reference window, 4 is checked)


def _spiked(seq):
    items = [dict(item) for item in seq.items]
    items[SPIKE]["sparse"] = items[SPIKE]["sparse"] * 30.0  # L_sd explodes on that frame only
    return ListSequence(seq.name + "_spike", items)


@pytest.mark.parametrize("mode", ["lf", "dml", "norm", "mad"])
def test_a_loss_spike_restores_the_pretrained_weights_and_optimiser(long_video, monkeypatch, mode):
    torch.manual_seed(0)
    model = build_model(**TINY_MODEL, use_coarse=True).eval()
    seq = _spiked(long_video)
    assert len(seq) >= SPIKE + 3
    rows, after = run_watched(model, seq, mode, monkeypatch, reset_ratio=3.0, reset_window=3)
    status = [r["status"] for r in rows]
    assert status == ["not_adapted"] + ["adapted"] * (SPIKE - 1) + ["reset"] + ["adapted"] * (len(seq) - SPIKE - 1)
    assert _changed(_params(model), after[SPIKE - 1])  # adaptation had moved the weights before the spike
    assert _changed(_params(model), after[SPIKE]) == set()  # back to the pre-trained weights, to the bit
    # ... and to a fresh Adam, fresh guards and sampler: the rest of the video is exactly a new start at the spike
    fresh = ListSequence(seq.name, seq.items[SPIKE:])
    again, _ = adapt_online(model, fresh, mode, LR, device="cpu", explode_ratio=None, reset_ratio=3.0,
                            reset_window=3)
    for r, g in zip(rows[SPIKE + 1:], again[1:]):
        assert (r["rmse"], r["mae"], r["loss"], r.get("block")) == (g["rmse"], g["mae"], g["loss"], g.get("block"))
    # without the reset rule the spike is adapted on, and the weights stay away from the pre-trained ones
    plain, plain_after = run_watched(model, seq, mode, monkeypatch)
    assert "reset" not in [r["status"] for r in plain] and _changed(_params(model), plain_after[SPIKE])
    assert plain[SPIKE + 1]["rmse"] != rows[SPIKE + 1]["rmse"]


def test_no_spike_no_reset(long_video):
    torch.manual_seed(0)
    model = build_model(**TINY_MODEL, use_coarse=True).eval()
    a, _ = adapt_online(model, long_video, "lf", LR, device="cpu", reset_ratio=1e6)
    b, _ = adapt_online(model, long_video, "lf", LR, device="cpu")
    assert [r["status"] for r in a] == [r["status"] for r in b] and "reset" not in {r["status"] for r in a}
    assert [r["rmse"] for r in a] == [r["rmse"] for r in b]


def test_reset_options_are_checked(long_video):
    torch.manual_seed(0)
    model = build_model(**TINY_MODEL, use_coarse=True).eval()
    with pytest.raises(ValueError, match="reset_ratio"):
        adapt_online(model, long_video, "lf", LR, reset_ratio=0.0, device="cpu")
    with pytest.raises(ValueError, match="reset_window"):
        adapt_online(model, long_video, "lf", LR, reset_ratio=2.0, reset_window=0, device="cpu")


# ------------------------------------------------------------------------------------------------ the command line

@pytest.mark.parametrize("mode", ["norm", "decoder", "mad"])
def test_cli_adapt_accepts_the_rules(mode, tmp_path):
    args = cli.build_parser().parse_args(["adapt", "--checkpoint", str(tmp_path), "--data", f"kitti:{tmp_path}",
                                          "--mode", mode, "--out", str(tmp_path / "o"), "--reset-ratio", "3",
                                          "--steps-per-frame", "2"])
    assert args.mode == mode and args.reset_ratio == 3.0 and args.steps_per_frame == 2
    assert cli.ONLINE_MODES == online.MODES  # the flag's choices are the modes adapt_online accepts
