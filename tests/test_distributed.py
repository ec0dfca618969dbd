"""Data parallel under torchrun (2 CPU processes, gloo): the same updates, tables and resume as one process.

One torchrun job (``tests/distributed_worker.py``, module-scoped fixture) does all the distributed work; the
tests compare its outputs with single-process references computed here. Both sides use one thread per
process, so the comparisons are not blurred by thread-count-dependent float rounding.

Tolerances (docs/decisions.md): in float64 the distributed gradients and weights equal the
single-process ones to ~1e-15 (gradients) and ~1e-13 (weights) relative: the sums are only reordered. In float32 the logged losses agree to
~1e-7 relative; the weights after Adam agree to ~1e-5 absolute, because Adam divides each gradient element
by its own magnitude, so an element whose gradient is at rounding level moves by up to lr either way (one
process run with 1 or with 2 threads differs as much) -- hence the float32 weight check is on the norm of
the difference relative to the norm of the update.
"""

from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import torch

from metacomp_lite.method import checkpoint
from metacomp_lite.method.distributed import assign_videos, shard_bounds
from metacomp_lite.method.model import build_model
from metacomp_lite.method.train import train

from conftest import TINY_MODEL, one_thread
from distributed_worker import float64_steps

REPO = Path(__file__).resolve().parents[1]
WORKER = Path(__file__).resolve().parent / "distributed_worker.py"
MODEL = {**TINY_MODEL, "use_coarse": True}
TRAIN = {"lf": 3, "bml": 2, "dml": 2}  # method -> global batch (3 over 2 ranks: an uneven 1 + 2 split)
STEPS, LR, ALPHA = 2, 1e-3, 1e-3  # alpha large enough that the inner step changes L_out by ~80 %


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _data(worlds: Path, conditions=("clone", "fog")) -> dict:
    return {"kind": "vkitti2", "root": str(worlds / "vkitti2"),
            "options": {"sparse_density": 0.05, "conditions": list(conditions)}}


def _train_kwargs(worlds: Path, method: str, out_dir: Path) -> dict:
    return dict(method=method, data=_data(worlds), out_dir=str(out_dir), model_config=MODEL, steps=STEPS,
                batch_size=TRAIN[method], lr=LR, alpha=ALPHA, seed=0, progress=False, ckpt_every=1, device="cpu")


def _eval_kwargs(worlds: Path) -> dict:
    return {"data": _data(worlds, ("clone", "fog", "rain")), "mode": "dml", "lr": 1e-4, "max_frames": 3,
            "keep_frames": [1], "preset": "vkitti2"}


def _spec64(worlds: Path, out: Path) -> dict:
    return {"data": _data(worlds), "model_config": MODEL, "batch_size": 3, "steps": STEPS, "lr": LR,
            "alpha": ALPHA, "methods": ["lf", "bml", "dml"], "out": str(out)}


# ----------------------------------------------------------------------------------- pure helpers

def test_shard_bounds_tile_the_global_batch_in_order():
    for n in range(2, 9):
        for world in range(1, n + 1):
            bounds = [shard_bounds(n, rank=r, world=world) for r in range(world)]
            assert bounds[0][0] == 0 and bounds[-1][1] == n
            assert all(a[1] == b[0] for a, b in zip(bounds, bounds[1:]))
            assert max(h - l for l, h in bounds) - min(h - l for l, h in bounds) <= 1
    with pytest.raises(ValueError, match="batch_size >= world"):
        shard_bounds(1, rank=0, world=2)


def test_assign_videos_covers_every_video_once_and_balances_frames():
    lengths = [8, 5, 5, 3, 9, 1]
    parts = assign_videos(lengths, 2)
    assert sorted(i for p in parts for i in p) == list(range(6))
    loads = [sum(lengths[i] for i in p) for p in parts]
    assert abs(loads[0] - loads[1]) <= max(lengths)
    assert assign_videos(lengths, 2) == parts  # deterministic
    assert assign_videos([4], 3) == [[0], [], []]


# ----------------------------------------------------------------------------------- torchrun job

@pytest.fixture(scope="module")
def ddp_job(smoke_worlds, tmp_path_factory):
    """Run the whole distributed plan once under torchrun (2 ranks, gloo); returns its folders."""
    root = tmp_path_factory.mktemp("ddp")
    runs = root / "runs"
    kit = _eval_kwargs(smoke_worlds)
    plan = {
        "threads": 1,
        "steps64": _spec64(smoke_worlds, root / "steps64"),
        "train": [_train_kwargs(smoke_worlds, m, runs / m) for m in TRAIN]
        + [{**_train_kwargs(smoke_worlds, "dml", runs / "dml_resumed"), "stop_after": 1},
           _train_kwargs(smoke_worlds, "dml", runs / "dml_resumed")],
        "evaluate": [{"run": str(runs / "lf"), "out_dir": str(root / "eval"), **kit}],
        "cli": [
            {"argv": ["train", "--method", "lf", "--data", f"vkitti2:{smoke_worlds / 'vkitti2'}", "--profile",
                      "smoke", "--out", str(root / "cli_run"), "--steps", "1", "--option", 'conditions=["clone"]',
                      "--device", "cpu"], "stdout": str(root / "cli_train")},
            {"argv": ["adapt", "--checkpoint", str(root / "cli_run"), "--data", f"kitti:{smoke_worlds / 'kitti'}",
                      "--mode", "none", "--profile", "smoke", "--out", str(root / "cli_eval"), "--option",
                      "split=val", "--device", "cpu"], "stdout": str(root / "cli_adapt")},
        ],
    }
    (root / "plan.json").write_text(json.dumps(plan))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
           "--master_port", str(_free_port()), str(WORKER), str(root / "plan.json")]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=420)
    assert proc.returncode == 0, f"torchrun failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    return {"root": root, "runs": runs, "plan": plan, "seconds": time.perf_counter() - t0, "stderr": proc.stderr}


def _flat(d: dict[str, torch.Tensor]) -> torch.Tensor:
    return torch.cat([d[k].reshape(-1).double() for k in sorted(d)])


@pytest.mark.distributed
@pytest.mark.parametrize("method", ["lf", "bml", "dml"])
def test_float64_split_batch_step_equals_the_whole_batch_step(ddp_job, smoke_worlds, method):
    """Second-order BML/DML and the baseline: 2 ranks on a 1 + 2 split of each batch of 3 = one process."""
    spec = ddp_job["plan"]["steps64"]
    with one_thread():
        w_ref, g_ref = float64_steps(method, spec, lo=0, hi=spec["batch_size"])
    ranks = [checkpoint.load_weights(Path(spec["out"]) / f"{method}-rank{r}.safetensors") for r in (0, 1)]
    assert all(torch.equal(ranks[0][k], ranks[1][k]) for k in ranks[0])  # bit-identical replicas
    w = {k[2:]: v for k, v in ranks[0].items() if k.startswith("w.")}
    g = {k[2:]: v for k, v in ranks[0].items() if k.startswith("g.")}
    assert w.keys() == w_ref.keys() and g.keys() == g_ref.keys()
    grad_err = float((_flat(g) - _flat(g_ref)).abs().max() / _flat(g_ref).abs().max())
    weight_err = float((_flat(w) - _flat(w_ref)).abs().max() / _flat(w_ref).abs().max())
    assert grad_err < 1e-12, grad_err  # observed ~4e-16: the same sums, reordered
    assert weight_err < 1e-11, weight_err  # observed <= 9e-14 after two Adam steps


def _losses(run: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(open(run / "losses.csv", newline="")))


@pytest.mark.distributed
@pytest.mark.parametrize("method", list(TRAIN))
def test_train_under_torchrun_matches_one_process(ddp_job, smoke_worlds, tmp_path, method):
    run = ddp_job["runs"] / method
    with one_thread():
        ref = train(**_train_kwargs(smoke_worlds, method, tmp_path / method))
    # rank 0 alone wrote a complete, self-describing run folder with one loss row per step
    assert json.loads((run / "config.json").read_text()) == json.loads((ref / "config.json").read_text())
    assert json.loads((run / "final.json").read_text())["world_size"] == 2
    rows, ref_rows = _losses(run), _losses(ref)
    assert [r["step"] for r in rows] == [str(s) for s in range(1, STEPS + 1)]
    for r, q in zip(rows, ref_rows):  # the global batch's losses (the ranks' shares summed)
        for key in r:
            if key not in ("step", "epoch", "seconds"):
                assert float(r[key]) == pytest.approx(float(q[key]), rel=1e-5, abs=1e-9), (key, r, q)
    a = _flat(checkpoint.load_weights(run / "model.safetensors"))
    b = _flat(checkpoint.load_weights(ref / "model.safetensors"))
    torch.manual_seed(0)
    w0 = _flat(build_model(**MODEL).state_dict())
    # the update agrees to 1 % in norm (observed ~1e-5..1e-4; without the inner all-reduce ~0.66)
    assert float((a - b).norm() / (b - w0).norm()) < 1e-2
    assert float((a - b).abs().max()) < 2 * LR * STEPS  # Adam's per-element bound: no element runs away


@pytest.mark.distributed
def test_resume_under_torchrun_is_bit_identical(ddp_job):
    whole, resumed = ddp_job["runs"] / "dml", ddp_job["runs"] / "dml_resumed"
    a = checkpoint.load_weights(whole / "model.safetensors")
    b = checkpoint.load_weights(resumed / "model.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert len(_losses(resumed)) == STEPS  # no row duplicated by the resume
    assert [r["loss"] for r in _losses(resumed)] == [r["loss"] for r in _losses(whole)]


@pytest.mark.distributed
def test_distributed_evaluation_writes_the_single_process_tables(ddp_job, smoke_worlds, tmp_path):
    from metacomp_lite.method.data import load_sequences
    from metacomp_lite.method.online import evaluate
    from metacomp_lite.method.train import load_trained

    kw = _eval_kwargs(smoke_worlds)
    data = kw.pop("data")
    seqs = load_sequences(data["kind"], data["root"], **data["options"])
    assert len(seqs) == 6  # two scenes x three conditions: rank 0 gets videos 0, 2, 4 and rank 1 1, 3, 5
    with one_thread():
        ref = evaluate(load_trained(ddp_job["runs"] / "lf", device="cpu"), seqs, out_dir=tmp_path / "ref",
                       device="cpu", **kw)
    out = ddp_job["root"] / "eval"
    frames = pd.read_csv(out / "frames.csv")
    ref_frames = pd.read_csv(tmp_path / "ref" / "frames.csv")
    assert list(frames["video"]) == list(ref_frames["video"])  # the order of the input list
    pd.testing.assert_frame_equal(frames.drop(columns="seconds"), ref_frames.drop(columns="seconds"),
                                  check_exact=True)
    for name in ("videos.csv", "curves.csv"):
        assert (out / name).read_text() == (tmp_path / "ref" / name).read_text(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["overall"] == json.loads((tmp_path / "ref" / "summary.json").read_text())["overall"]
    assert summary["overall"] == ref["overall"]


@pytest.mark.distributed
def test_cli_under_torchrun_only_rank_0_prints_and_writes(ddp_job):
    root = ddp_job["root"]
    assert (root / "cli_run" / "final.json").exists()
    assert len(_losses(root / "cli_run")) == 1
    assert (root / "cli_eval" / "frames.csv").exists()
    frames = pd.read_csv(root / "cli_eval" / "frames.csv")
    assert frames["video"].nunique() == 2  # both kitti-like val videos, gathered from the two ranks
    for what in ("cli_train", "cli_adapt"):
        assert (root / f"{what}.rank1.txt").read_text() == ""
        assert (root / f"{what}.rank0.txt").read_text().strip()
    assert json.loads((root / "cli_adapt.rank0.txt").read_text())["out"] == str(root / "cli_eval")
