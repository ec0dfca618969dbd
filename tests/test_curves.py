"""Learning curves and DepthNet's residual output: the properties docs/decisions.md, "Competent pre-trained models"
rests on."""

from __future__ import annotations

import math

import pandas as pd
import pytest
import torch

from metacomp_lite.method import checkpoint
from metacomp_lite.study.learning_curves import kept_steps, learning_curve, plot_learning_curve, reference_levels
from metacomp_lite.method.data import load_sequences
from metacomp_lite.method.model import build_model
from metacomp_lite.method.online import evaluate
from metacomp_lite.study.reference_fills import evaluate_reference
from metacomp_lite.method.train import train

from conftest import TINY_MODEL


def _pair(h=32, w=48, seed=0):
    g = torch.Generator().manual_seed(seed)
    sparse = torch.zeros(1, 1, h, w)
    m = torch.rand(1, 1, h, w, generator=g) < 0.1
    sparse[m] = 2.0 + 20.0 * torch.rand(int(m.sum()), generator=g)
    return torch.rand(1, 3, h, w, generator=g), sparse


def test_residual_output_starts_as_the_coarse_map_and_corrects_it_multiplicatively():
    model = build_model(**TINY_MODEL, output="residual", seed=0).eval()
    image, sparse = _pair()
    coarse = model.forward_coarse(sparse)[0]
    out = model({"image": image, "image_prev": image, "sparse": sparse})
    # untrained: exactly the (floored) coarse map, whatever the image
    torch.testing.assert_close(out["depth"], coarse.clamp_min(model.depth_net.residual_floor), rtol=0, atol=0)
    # a bias b on the final layer scales every pixel by exp(gain * b)
    with torch.no_grad():
        model.depth_net.convtf.bias.fill_(1.0)
    out2 = model({"image": image, "image_prev": image, "sparse": sparse})
    ratio = out2["depth"] / out["depth"]
    torch.testing.assert_close(ratio, torch.full_like(ratio, math.exp(model.depth_net.residual_gain)))
    # L_f on the final depth reaches CoarseNet through the reference map (and the image pathway through y)
    model.zero_grad()
    out2["depth"].mean().backward()
    assert model.coarse_net.nconv1.bias.grad.abs().sum() > 0
    assert model.depth_net.convtf.weight.grad.abs().sum() > 0


def test_linear_output_is_the_paper_default_and_a_model_without_coarsenet_keeps_it():
    assert build_model(**TINY_MODEL).depth_net.output == "linear"
    nc = build_model(**TINY_MODEL, use_coarse=False, output="residual", depth_input="dense+sparse")
    assert nc.depth_net.output == "linear" and nc.depth_net.depth_input == "dense"
    with pytest.raises(ValueError, match="output"):
        build_model(**TINY_MODEL, output="log")


def test_dense_plus_sparse_input_needs_the_sparse_map():
    model = build_model(**TINY_MODEL, depth_input="dense+sparse", seed=0)
    image, sparse = _pair()
    coarse = model.forward_coarse(sparse)[0]
    with pytest.raises(ValueError, match="sparse"):
        model.depth_net(image, coarse)
    a = model.depth_net(image, coarse, sparse)
    b = model.depth_net(image, coarse, torch.zeros_like(sparse))
    assert (a - b).abs().max() > 0  # the second channel is used


@pytest.mark.parametrize("depth_input", ["dense+confidence", "dense+sparse+confidence"])
def test_confidence_input_uses_coarsenets_confidence(depth_input):
    # linear output: the residual one is the identity at init whatever the input
    model = build_model(**TINY_MODEL, depth_input=depth_input, seed=0)
    image, sparse = _pair()
    coarse, conf = model.forward_coarse(sparse)
    assert model.depth_net.conv1_d[0].in_channels == 1 + depth_input.count("+")
    with pytest.raises(ValueError, match="confidence"):
        model.depth_net(image, coarse, sparse)
    a = model.depth_net(image, coarse, sparse, conf)
    assert (a - model.depth_net(image, coarse, sparse, torch.zeros_like(conf))).abs().max() > 0  # the channel is used
    # the model's own forward passes CoarseNet's confidence; forward_depth without one computes the same
    torch.testing.assert_close(model({"image": image, "sparse": sparse}, parts=("depth",))["depth"], a)
    torch.testing.assert_close(model.forward_depth(image, coarse, sparse), a)


@pytest.mark.parametrize("encoding", ["linear", "log", "inverse"])
def test_depth_encoding_is_the_documented_function_of_metres(encoding):
    net = build_model(**TINY_MODEL, depth_encoding=encoding, depth_scale=10.0, residual_floor=0.5, seed=0).depth_net
    d = torch.tensor([[[[0.0, 0.2, 5.0, 10.0, 80.0]]]])
    expected = {"linear": [0.0, 0.02, 0.5, 1.0, 8.0],
                "log": [0.0, math.log(1.02), math.log(1.5), math.log(2.0), math.log(9.0)],
                "inverse": [0.0, 20.0, 2.0, 1.0, 0.125]}[encoding]  # inverse: 0.2 m is read as the 0.5 m floor
    torch.testing.assert_close(net.encode_depth(d), torch.tensor(expected).view(1, 1, 1, 5))
    assert build_model(**TINY_MODEL, depth_encoding=encoding).config["depth_encoding"] == encoding


def test_depth_encoding_changes_only_the_first_layers_input():
    image, sparse = _pair()
    lin = build_model(**TINY_MODEL, output="residual", seed=0)
    log = build_model(**TINY_MODEL, output="residual", depth_encoding="log", seed=0)
    assert lin.depth_net.depth_encoding == "linear"  # Ma's d / depth_scale stays the default
    torch.testing.assert_close(dict(lin.named_parameters()), dict(log.named_parameters()))  # same weights, same seed
    coarse = lin.forward_coarse(sparse)[0]
    # the untrained residual network is the identity on its map whatever the encoding; the linear one is not
    torch.testing.assert_close(log.depth_net(image, coarse), lin.depth_net(image, coarse))
    lin_l = build_model(**TINY_MODEL, seed=0).depth_net
    log_l = build_model(**TINY_MODEL, depth_encoding="log", seed=0).depth_net
    assert (lin_l(image, coarse) - log_l(image, coarse)).abs().max() > 0
    with pytest.raises(ValueError, match="depth_encoding"):
        build_model(**TINY_MODEL, depth_encoding="sqrt")


def test_learning_curve_scores_each_kept_checkpoint_as_the_evaluation_tool_does(smoke_worlds, tmp_path):
    data = {"kind": "vkitti2", "root": str(smoke_worlds / "vkitti2"),
            "options": {"sparse_density": 0.05, "conditions": ["clone"]}}
    run = train(method="lf", data=data, out_dir=tmp_path / "run", model_config=TINY_MODEL, steps=4, batch_size=2,
                lr=1e-3, seed=0, device="cpu", ckpt_every=4, keep_steps=(2, 4), progress=False)
    assert kept_steps(run) == [2, 4]
    seqs = load_sequences("kitti", smoke_worlds / "kitti", split="train")
    sets = {"target train": (seqs, "kitti")}
    curve = learning_curve(run, sets, max_frames=3)
    assert sorted(set(curve["step"])) == [2, 4] and set(curve["row"]) == {"final", "CoarseNet only"}
    # the step-2 row equals the evaluation tool on the step-2 weights, loaded independently
    model = build_model(**TINY_MODEL)
    model.load_state_dict(checkpoint.load_weights(run / "checkpoints" / "step-0000002" / "model.safetensors"))
    direct = evaluate(model.eval(), seqs, mode="none", preset="kitti", max_frames=3)["overall"]
    row = curve[(curve["step"] == 2) & (curve["row"] == "final")].iloc[0]
    assert row["rmse"] == pytest.approx(direct["rmse"], rel=1e-9) and row["mae"] == pytest.approx(direct["mae"])
    # the two checkpoints differ (the curve is not one model scored twice)
    finals = curve[curve["row"] == "final"]["rmse"].tolist()
    assert finals[0] != finals[1]
    levels = reference_levels(sets, max_frames=3)
    ref = evaluate_reference(seqs, "nearest", "kitti", max_frames=3)["overall"]
    assert levels.iloc[0]["rmse"] == pytest.approx(ref["rmse"])
    fig = plot_learning_curve(curve, levels)
    assert len(fig.axes) == 2
    with pytest.raises(FileNotFoundError, match="step 3"):
        learning_curve(run, sets, steps=[3])


def test_a_no_coarse_run_drawn_beside_the_baseline_gets_its_own_line_and_a_log_axis_when_far_above():
    from metacomp_lite.study.learning_curves import NO_COARSE_ROW

    base = pd.DataFrame({"step": [50, 100] * 2, "set": "target", "row": ["final"] * 2 + ["CoarseNet only"] * 2,
                         "rmse": [2700.0, 2650.0, 2800.0, 2790.0], "mae": [1000.0, 990.0, 1100.0, 1090.0]})
    near = plot_learning_curve(base)
    assert near.axes[0].get_yscale() == "linear" and len(near.axes[0].get_lines()) == 2
    far = base.iloc[:2].assign(row=NO_COARSE_ROW, rmse=[7500.0, 11900.0], mae=[5000.0, 7900.0])
    fig = plot_learning_curve(pd.concat([base, far], ignore_index=True))
    lines = fig.axes[0].get_lines()
    assert [ln.get_label() for ln in lines] == ["final", "CoarseNet only", NO_COARSE_ROW]
    assert list(lines[2].get_ydata()) == [7500.0, 11900.0]
    assert fig.axes[0].get_yscale() == "log"  # 11900 > 3 x 2650: both runs stay readable
