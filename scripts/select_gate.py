"""Choose the held-out correction gate's settings on frames no table reports (docs/decisions.md, "A gate on DepthNet's
correction"): Table I's L_f models (seeds 0-2) on the kitti-like *train* videos (the first 24 frames of each) and on
the real drive 0013's frames 40-119 at the protocol's 5 % (quick scores its first 39), and Table V's L_f model on the
vkitti-like Scene02 (a Table I source scene, not Table V's Scene01) under its six conditions at 5 %. Each model is
scored without online adaptation as its final depth, its CoarseNet map, and its final depth under the gate at each
setting of ``SETTINGS``; writes ``OUT/gate_selection.csv`` (RMSE / MAE in mm, the gain over the map in %, the mean
weight alpha) and prints it.

    OMP_NUM_THREADS=1 .venv/bin/python scripts/select_gate.py results/quick [--out docs]
    OMP_NUM_THREADS=1 .venv/bin/python scripts/select_gate.py results/quick --oa [--out docs]
    OMP_NUM_THREADS=1 .venv/bin/python scripts/select_gate.py results/quick --draws [--out docs]

``--draws``: instead, a check of a reported number, not a choice: Table I's real frames (the protocol's 5 %, every
frame quick scores) under the gate with the held-out draws of seeds 0, 1 and 2, for Table I's L_f models at the
seeds the store has (``OUT/gate_draws.csv``): does "the gated depth is not worse than its map" depend on the draw?

``--oa``: instead, the same models with L_f's online adaptation (mode ``lf``, the profile's online rate) on the
kitti-like train videos and the real frames 40-119, their final depth and their final depth under the gate at the
default setting (``OUT/gate_selection_oa.csv``): does the gate help or hurt a model that adapts?

The store folder must hold the trained runs (a finished ``make reproduce`` of the quick profile); nothing is trained.
"""
import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import pandas as pd  # noqa: E402
import torch  # noqa: E402

from diagnose_real_pattern import _unreported_frames  # noqa: E402  (this folder)
from metacomp_lite.method import atomic  # noqa: E402
from metacomp_lite.method.data import load_sequences  # noqa: E402
from metacomp_lite.method.defaults import CONDITIONS, TEST_DENSITY, TRAIN_DENSITY  # noqa: E402
from metacomp_lite.method.online import evaluate  # noqa: E402
from metacomp_lite.method.runs import load_trained  # noqa: E402
from metacomp_lite.study import run_specs as specs  # noqa: E402

#: (name, HeldoutGate options): the held-out share, and one alpha per frame instead of the running one
SETTINGS = (("share0.1", {"share": 0.1}), ("share0.2", {"share": 0.2}), ("share0.4", {"share": 0.4}),
            ("share0.2-per-frame", {"share": 0.2, "running": False}))


def _sets(ctx: specs.Context) -> list[tuple[str, list, str, list[tuple[int, Path]]]]:
    """(set name, sequences, preset, [(seed, run folder)]) of every set scored."""
    kspec, kpreset = specs.target_spec(ctx, "kitti")
    ktrain = load_sequences(kspec["kind"], kspec["root"], **{**kspec["options"], "split": "train", "max_frames": 24})
    t1 = [(s, Path(specs.run_spec(ctx, method="lf", source="vkitti2", train_density=TRAIN_DENSITY, seed=s)["out_dir"]))
          for s in (0, 1, 2)]
    rspec, rpreset = specs.target_spec(ctx, "kitti_real")
    real = _unreported_frames(rspec, TEST_DENSITY)
    scene02 = [s for c in CONDITIONS for s in load_sequences("vkitti2", ctx.roots["vkitti2"], scenes=["Scene02"],
                                                             conditions=[c], sparse_density=TEST_DENSITY)]
    t5 = [(0, Path(specs.run_spec(ctx, method="lf", source="kitti", train_density=None, seed=0)["out_dir"]))]
    return [("kitti-like train videos", ktrain, kpreset, t1), ("real frames 40-119, 5 %", real, rpreset, t1[:2]),
            ("vkitti-like Scene02, 6 conditions (Table V's model)", scene02, "vkitti2", t5)]


def _oa(ctx: specs.Context, out: Path) -> None:
    """``--oa``: L_f+OA's final depth and gated depth (default gate) on the first two sets of :func:`_sets`."""
    rows = []
    lr = float(ctx.profile["online"]["lr"])
    for name, seqs, preset, runs in _sets(ctx)[:2]:
        for seed, run in runs:
            net = load_trained(run, device="cpu").eval()
            kw = dict(mode="lf", lr=lr, preset=preset, device="cpu")
            for label, extra in (("final depth", {}), ("gated", {"output": "gated"})):
                o = evaluate(net, seqs, **kw, **extra)["overall"]
                rows.append({"set": name, "run": run.name, "seed": seed, "output": f"{label} +OA",
                             "rmse": round(o["rmse"], 1), "mae": round(o["mae"], 1)})
                print(rows[-1], flush=True)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / "gate_selection_oa.csv", pd.DataFrame(rows).to_csv(index=False))


def _draws(ctx: specs.Context, out: Path, seeds: range = range(7)) -> None:
    """``--draws``: the real target's gated gain over the map at gate seeds 0-2, per model seed."""
    spec, preset = specs.target_spec(ctx, "kitti_real")
    seqs = load_sequences(spec["kind"], spec["root"], **spec["options"])
    rows = []
    for seed in seeds:
        lf = specs.run_spec(ctx, method="lf", source="vkitti2", train_density=TRAIN_DENSITY, seed=seed)
        run = Path(lf["out_dir"])
        if not (run / "final.json").exists():
            continue
        net = load_trained(run, device="cpu").eval()
        kw = dict(mode="none", preset=preset, device="cpu", max_frames=ctx.profile["online"].get("max_frames"))
        coarse = evaluate(net, seqs, output="coarse", **kw)["overall"]["rmse"]
        for draw in (0, 1, 2):
            o = evaluate(net, seqs, output="gated", gate_options={"seed": draw}, **kw)["overall"]
            rows.append({"seed": seed, "gate_seed": draw, "rmse": round(o["rmse"], 1), "rmse_coarse": round(coarse, 1),
                         "gain_pct": round(100 * (1 - o["rmse"] / coarse), 3)})
            print(rows[-1], flush=True)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / "gate_draws.csv", pd.DataFrame(rows).to_csv(index=False))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("store", help="a quick profile's results folder (data/ and runs/)")
    ap.add_argument("--out", default="docs", help="folder of gate_selection.csv")
    ap.add_argument("--oa", action="store_true", help="with L_f's online adaptation, default gate only")
    ap.add_argument("--draws", action="store_true", help="the reported real frames at three held-out draws (a check)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    ctx = specs.context("quick", args.store, device="cpu", progress=False)
    if args.oa:
        _oa(ctx, Path(args.out))
        return
    if args.draws:
        _draws(ctx, Path(args.out))
        return
    rows = []
    for name, seqs, preset, runs in _sets(ctx):
        for seed, run in runs:
            if not (run / "final.json").exists():
                sys.exit(f"{run}: not a finished run (train the quick profile first)")
            net = load_trained(run, device="cpu").eval()
            kw = dict(mode="none", preset=preset, device="cpu")
            coarse = evaluate(net, seqs, output="coarse", **kw)["overall"]
            scored = [("final depth", evaluate(net, seqs, **kw), None)]
            for label, opts in SETTINGS:
                scored.append((f"gated {label}", evaluate(net, seqs, output="gated", gate_options=opts, **kw), opts))
            for label, res, _ in scored:
                o = res["overall"]
                alpha = res["frames"]["gate_alpha"].mean() if "gate_alpha" in res["frames"] else float("nan")
                rows.append({"set": name, "run": run.name, "seed": seed, "output": label, "rmse": round(o["rmse"], 1),
                             "mae": round(o["mae"], 1), "rmse_coarse": round(coarse["rmse"], 1),
                             "gain_pct": round(100 * (1 - o["rmse"] / coarse["rmse"]), 2),
                             "mean_alpha": round(float(alpha), 3)})
                print(rows[-1], flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / "gate_selection.csv", pd.DataFrame(rows).to_csv(index=False))


if __name__ == "__main__":
    main()
