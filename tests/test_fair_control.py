"""Fair controls: meta-training warm-started with ``init_continue`` continues the L_f run's
checkpoint (its weights, Adam state, step count, so its batches and augmentation draws), so that the L_f run itself
is the control of BML / DML: the same warm start, optimiser state, batches and number of updates."""

from __future__ import annotations

import pytest
import torch

from metacomp_lite.method import atomic, checkpoint
from metacomp_lite.method.model import build_model
from metacomp_lite.method.train import train

from conftest import TINY_MODEL


def _kw(smoke_worlds):
    data = {"kind": "vkitti2", "root": str(smoke_worlds / "vkitti2"), "options": {"conditions": ["clone"]}}
    return dict(data=data, model_config={**TINY_MODEL, "use_coarse": True}, batch_size=2, lr=1e-3, seed=3,
                progress=False, augment={"jitter": 0.1, "flip": 0.5})


def _weights(run):
    return checkpoint.load_weights(run / "model.safetensors")


def test_lf_continued_from_its_checkpoint_is_the_uninterrupted_run(smoke_worlds, tmp_path):
    """Continuing L_f's step-2 checkpoint for 2 steps ends bit-identical to the 4-step run: the optimiser state, the
    data order and the augmentation draws all continue. From the weights alone (a fresh Adam) it does not."""
    kw = _kw(smoke_worlds)
    full = train(method="lf", out_dir=tmp_path / "full", steps=4, keep_steps=(2,), **kw)
    ckpt = full / "checkpoints" / "step-0000002"
    cont = train(method="lf", out_dir=tmp_path / "cont", steps=2, init_from=str(ckpt), init_continue=True, **kw)
    fresh = train(method="lf", out_dir=tmp_path / "fresh", steps=2, init_from=str(ckpt), **kw)
    a, b, c = _weights(full), _weights(cont), _weights(fresh)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)
    assert atomic.read_json(cont / "final.json")["steps"] == 4  # the step count goes on: 2 + 2
    assert atomic.read_json(cont / "config.json")["init_continue"] is True
    assert "init_continue" not in atomic.read_json(fresh / "config.json")


def test_meta_run_continues_the_adam_state_at_the_meta_rate(smoke_worlds, tmp_path):
    """A DML run continued from L_f's checkpoint starts from its Adam moments (step count N + its own steps) and
    takes them at its own rate ``lr``."""
    kw = _kw(smoke_worlds)
    lf = train(method="lf", out_dir=tmp_path / "lf", steps=2, **kw)
    ckpt = lf / "checkpoints" / "step-0000002"
    dml = train(method="dml", out_dir=tmp_path / "dml", steps=1, init_from=str(ckpt), init_continue=True,
                alpha=1e-3, inner_rule="adam", **{**kw, "lr": 5e-4})
    model = build_model(**{**TINY_MODEL, "use_coarse": True})
    opt = torch.optim.Adam(model.parameters(), lr=1.0)
    state = checkpoint.load_checkpoint(dml / "checkpoints" / "step-0000003", model=model, optimizer=opt)
    assert state["step"] == 3
    assert all(g["lr"] == 5e-4 for g in opt.param_groups)
    assert {int(s["step"]) for s in opt.state_dict()["state"].values()} == {3}  # 2 of L_f + 1 of DML
    with pytest.raises(ValueError, match="init_continue"):
        train(method="dml", out_dir=tmp_path / "bad", steps=1, init_continue=True, **kw)


def test_the_noise_floor_control_is_the_continued_run_with_its_weights_moved_by_one_rounding(smoke_worlds, tmp_path):
    """The null row: L_f continued from the same checkpoint with ``init_jitter=1e-7``. Its starting weights are
    the checkpoint's moved by about 1e-7 relative (zeros stay zero); it is a different run (config, hash) that
    ends near, but not at, the uninterrupted L_f."""
    from metacomp_lite.method.train import jitter_weights
    torch.manual_seed(0)
    model = build_model(**{**TINY_MODEL, "use_coarse": True})
    before = {k: v.clone() for k, v in model.state_dict().items()}
    jitter_weights(model, 1e-7, seed=3)
    after = model.state_dict()
    rel = max(float(((after[k] - before[k]).abs() / before[k].abs().clamp_min(1e-30)).max()) for k in before
              if before[k].is_floating_point())
    assert 0 < rel < 1e-6  # moved, by a few 1e-7 at most (|z| < 5 and float32 rounding)
    assert all(torch.equal(after[k][before[k] == 0], before[k][before[k] == 0]) for k in before)
    torch.manual_seed(0)
    again = build_model(**{**TINY_MODEL, "use_coarse": True})
    torch.manual_seed(123)  # the global generator plays no part in the draws
    jitter_weights(again, 1e-7, seed=3)
    assert all(torch.equal(again.state_dict()[k], after[k]) for k in after)  # drawn from the seed alone

    kw = _kw(smoke_worlds)
    full = train(method="lf", out_dir=tmp_path / "full", steps=4, keep_steps=(2,), **kw)
    ckpt = str(full / "checkpoints" / "step-0000002")
    null = train(method="lf", out_dir=tmp_path / "null", steps=2, init_from=ckpt, init_continue=True, init_jitter=1e-7,
                 **kw)
    a, b = _weights(full), _weights(null)
    assert not all(torch.equal(a[k], b[k]) for k in a)
    assert max(float((a[k] - b[k]).abs().max()) for k in a) < 1e-3  # a rounding apart, not a different model
    assert atomic.read_json(null / "config.json")["init_jitter"] == 1e-7
