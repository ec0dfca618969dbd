"""Training: the baseline lowers L_f on its own data; checkpoints resume bit-identically, also after kill -9."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
from torch.utils.data import default_collate

from metacomp_lite.method import checkpoint
from metacomp_lite.method.data import pair_t
from metacomp_lite.method.losses import loss_f
from metacomp_lite.method.model import build_model
from metacomp_lite.method.train import load_trained, load_training_data, train

from conftest import TINY_MODEL

REPO = Path(__file__).resolve().parents[1]


def _data(worlds: Path) -> dict:
    return {"kind": "vkitti2", "root": str(worlds / "vkitti2"), "options": {"sparse_density": 0.05,
                                                                           "conditions": ["clone", "fog"]}}


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return checkpoint.load_weights(run / "model.safetensors")


def _mean_lf(model: torch.nn.Module, data: dict, n: int = 8) -> float:
    ds = load_training_data(data)
    batch = default_collate([ds[i] for i in range(min(n, len(ds)))])
    D = pair_t(batch)
    with torch.no_grad():
        return float(loss_f(model(D), D))


def test_baseline_training_lowers_lf_on_its_own_data(smoke_worlds, tmp_path):
    data = _data(smoke_worlds)
    run = train(method="lf", data=data, out_dir=tmp_path / "run", model_config={**TINY_MODEL, "use_coarse": True},
                steps=40, batch_size=4, lr=2e-3, seed=0, progress=False, ckpt_every=20)
    torch.manual_seed(0)
    start = build_model(**TINY_MODEL, use_coarse=True).eval()
    assert _mean_lf(load_trained(run), data) < 0.8 * _mean_lf(start, data)
    # the run folder describes itself
    for name in ("config.json", "losses.csv", "model.safetensors", "final.json", "checkpoints/latest.json"):
        assert (run / name).exists(), name


@pytest.mark.parametrize("method", ["lf", "dml"])
def test_resume_after_interruption_is_bit_identical(smoke_worlds, tmp_path, method):
    kw = dict(method=method, data=_data(smoke_worlds), model_config={**TINY_MODEL, "use_coarse": True}, steps=5,
              batch_size=2, lr=1e-3, alpha=1e-4, seed=3, progress=False, ckpt_every=2)
    whole = train(out_dir=tmp_path / "whole", **kw)
    part = train(out_dir=tmp_path / "part", stop_after=3, **kw)  # stops after step 3; last checkpoint: step 2
    assert not (part / "final.json").exists()
    assert checkpoint.latest_checkpoint(part).name == "step-0000002"
    train(out_dir=tmp_path / "part", **kw)
    a, b = _weights(whole), _weights(part)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    rows = (part / "losses.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 5  # header + one row per step, none duplicated by the resume


def test_kill_9_during_training_then_resume_is_bit_identical(smoke_worlds, tmp_path):
    kw = dict(method="lf", data=_data(smoke_worlds), model_config={**TINY_MODEL, "use_coarse": False}, steps=6,
              batch_size=2, lr=1e-3, seed=1, progress=False, ckpt_every=2)
    whole = train(out_dir=tmp_path / "whole", **kw)
    script = textwrap.dedent(f"""
        import os, signal
        import torch
        torch.set_num_threads({torch.get_num_threads()})  # bit-identity on CPU holds for one thread count
        from metacomp_lite.method.train import train
        def die(step, info):
            if step == 5:
                os.kill(os.getpid(), signal.SIGKILL)
        train(out_dir={str(tmp_path / 'killed')!r}, on_step=die, **{kw!r})
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    killed = tmp_path / "killed"
    assert checkpoint.latest_checkpoint(killed).name == "step-0000004"
    assert not (killed / "model.safetensors").exists()
    train(out_dir=killed, **kw)
    a, b = _weights(whole), _weights(killed)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_different_run_in_the_same_folder_is_refused(smoke_worlds, tmp_path):
    kw = dict(data=_data(smoke_worlds), model_config={**TINY_MODEL, "use_coarse": True}, steps=1, batch_size=2,
              seed=0, progress=False)
    train(method="lf", out_dir=tmp_path / "r", **kw)
    with pytest.raises(ValueError, match="different run"):
        train(method="lf", out_dir=tmp_path / "r", **{**kw, "seed": 1})


def test_dml_needs_coarse_net(smoke_worlds, tmp_path):
    with pytest.raises(ValueError, match="use_coarse"):
        train(method="dml", data=_data(smoke_worlds), out_dir=tmp_path / "r",
              model_config={**TINY_MODEL, "use_coarse": False}, steps=1, progress=False)


def test_pickle_and_foreign_checkpoints_are_refused(tmp_path):
    pkl = tmp_path / "weights.pt"
    torch.save({"a": torch.zeros(1)}, pkl)
    with pytest.raises(ValueError, match="safetensors"):
        checkpoint.load_weights(pkl)
    from safetensors.torch import save_file

    foreign = tmp_path / "foreign.safetensors"
    save_file({"a": torch.zeros(1)}, str(foreign))
    with pytest.raises(ValueError, match="not a metacomp-lite"):
        checkpoint.load_weights(foreign)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x80\x04not safetensors at all")
    with pytest.raises(ValueError, match="not a safetensors file"):
        checkpoint.load_weights(garbage)


def test_lr_scale_steps_each_part_at_its_own_rate(smoke_worlds, tmp_path):
    # Adam's first step is lr * m_hat / (sqrt(v_hat) + eps): the same gradients, so a part's first displacement
    # scales exactly with its rate, and the parts left at 1 move as in the one-group run
    kw = dict(method="lf", data=_data(smoke_worlds), model_config={**TINY_MODEL, "use_coarse": True}, steps=1,
              batch_size=2, lr=1e-3, seed=0, progress=False)
    torch.manual_seed(0)
    init = build_model(**TINY_MODEL, use_coarse=True, seed=0).state_dict()
    one = _weights(train(out_dir=tmp_path / "one", **kw))
    scaled = _weights(train(out_dir=tmp_path / "scaled", lr_scale={"coarse": 0.25, "pose": 1.0}, **kw))
    assert init.keys() >= one.keys()
    for name in one:
        if not one[name].is_floating_point() or torch.equal(one[name], init[name]):
            continue
        factor = 0.25 if name.startswith("coarse_net.") else 1.0
        torch.testing.assert_close(scaled[name] - init[name], factor * (one[name] - init[name]),
                                   rtol=1e-3, atol=2e-7)  # float32 rounding of w + step; a step is ~1e-3
    cfg = (tmp_path / "scaled" / "config.json").read_text()
    assert '"lr_scale"' in cfg and '"lr_scale"' not in (tmp_path / "one" / "config.json").read_text()
    with pytest.raises(ValueError, match="lr_scale"):
        train(out_dir=tmp_path / "bad", lr_scale={"encoder": 0.5}, **kw)
    with pytest.raises(ValueError, match="lr_scale"):
        train(out_dir=tmp_path / "bad", lr_scale={"depth": 0.0}, **kw)
    assert not (tmp_path / "bad").exists()


def test_a_continued_run_with_lr_scale_keeps_its_parts_rates(smoke_worlds, tmp_path):
    # the profiles' warm start: BML/DML continue step N of the L_f run (its Adam groups); L_f continued the same way
    # is the L_f run itself, bit for bit, and DML loads the three groups
    kw = dict(data=_data(smoke_worlds), model_config={**TINY_MODEL, "use_coarse": True}, batch_size=2, lr=1e-3,
              alpha=1e-4, seed=0, progress=False, lr_scale={"coarse": 3.0})
    whole = train(method="lf", out_dir=tmp_path / "lf", steps=4, keep_steps=(2,), **kw)
    ckpt = str(whole / "checkpoints" / "step-0000002")
    cont = train(method="lf", out_dir=tmp_path / "cont", steps=2, init_from=ckpt, init_continue=True, **kw)
    a, b = _weights(whole), _weights(cont)
    assert all(torch.equal(a[k], b[k]) for k in a)
    dml = train(method="dml", out_dir=tmp_path / "dml", steps=2, init_from=ckpt, init_continue=True, **kw)
    assert (dml / "final.json").exists()
    with pytest.raises(ValueError):  # the optimiser state of three groups does not fit a one-group run
        train(method="lf", out_dir=tmp_path / "one", steps=2, init_from=ckpt, init_continue=True,
              **{**kw, "lr_scale": None})


def test_cosine_lr_schedule_hits_its_endpoints_and_decreases():
    from metacomp_lite.method.train import lr_at

    total, lr = 300, 1e-3
    assert lr_at(0, total, lr, "cosine") == pytest.approx(lr)
    assert lr_at(total, total, lr, "cosine") == pytest.approx(0.0, abs=1e-18)
    assert lr_at(total, total, lr, "cosine", final=0.1) == pytest.approx(1e-4)
    assert lr_at(total // 2, total, lr, "cosine", final=0.1) == pytest.approx((1e-3 + 1e-4) / 2)
    seq = [lr_at(s, total, lr, "cosine") for s in range(total + 1)]
    assert all(a > b for a, b in zip(seq, seq[1:]))
    assert all(lr_at(s, total, lr) == lr for s in (0, 7, total))  # constant: the default
    with pytest.raises(ValueError, match="lr_schedule"):
        lr_at(0, total, lr, "linear")
