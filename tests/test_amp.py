"""Mixed precision for the baseline: bf16 / fp16 autocast on CPU runs, stays close to fp32, resumes exactly;
the meta-methods refuse it (their second-order meta-gradients stay fp32)."""

from __future__ import annotations

import csv
import json

import pytest
import torch

from metacomp_lite.method import checkpoint
from metacomp_lite.method.train import resolve_amp, train

from conftest import TINY_MODEL, one_thread


def _kw(worlds, **over):
    data = {"kind": "vkitti2", "root": str(worlds / "vkitti2"), "options": {"sparse_density": 0.05,
                                                                           "conditions": ["clone"]}}
    return {"method": "lf", "data": data, "model_config": {**TINY_MODEL, "use_coarse": True}, "steps": 3,
            "batch_size": 2, "lr": 1e-3, "seed": 0, "progress": False, "ckpt_every": 1, "device": "cpu", **over}


def _losses(run):
    return [float(r["loss"]) for r in csv.DictReader(open(run / "losses.csv", newline=""))]


def test_resolve_amp():
    cpu = torch.device("cpu")
    assert resolve_amp(False, cpu) is None and resolve_amp(None, cpu) is None
    assert resolve_amp(True, cpu) is torch.bfloat16 and resolve_amp("auto", cpu) is torch.bfloat16
    assert resolve_amp("fp16", cpu) is torch.float16 and resolve_amp("bf16", cpu) is torch.bfloat16
    with pytest.raises(ValueError, match="amp must be"):
        resolve_amp("int8", cpu)


@pytest.mark.parametrize("amp", ["bf16", "fp16"])
def test_amp_baseline_tracks_fp32_and_resumes_exactly(smoke_worlds, tmp_path, amp):
    with one_thread():
        fp32 = train(out_dir=tmp_path / "fp32", **_kw(smoke_worlds))
        whole = train(out_dir=tmp_path / "whole", **_kw(smoke_worlds, amp=amp))
        part = train(out_dir=tmp_path / "part", stop_after=2, **_kw(smoke_worlds, amp=amp))
        train(out_dir=part, **_kw(smoke_worlds, amp=amp))
    assert json.loads((whole / "config.json").read_text())["amp"] == amp
    assert "amp" not in json.loads((fp32 / "config.json").read_text())  # fp32 configs (and hashes) unchanged
    lo, hi = _losses(fp32), _losses(whole)
    assert all(torch.isfinite(torch.tensor(hi)))
    assert hi[0] == pytest.approx(lo[0], rel=1e-2)  # same weights, the forward in low precision
    assert hi[-1] == pytest.approx(lo[-1], rel=5e-2)  # no skipped or diverging step
    a, b = checkpoint.load_weights(whole / "model.safetensors"), checkpoint.load_weights(part / "model.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)
    if amp == "fp16":  # the GradScaler's state travels with the checkpoint
        state = json.loads((part / "checkpoints" / "step-0000003" / "state.json").read_text())
        assert state["scaler"]["scale"] > 0


def test_meta_methods_refuse_amp(smoke_worlds, tmp_path):
    with pytest.raises(ValueError, match="second-order"):
        train(out_dir=tmp_path / "r", **_kw(smoke_worlds, method="dml", amp=True, alpha=1e-4))
