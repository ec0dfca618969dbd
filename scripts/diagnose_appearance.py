"""Why the kitti-pretrained DepthNet is worse than its own CoarseNet map on the vkitti-like world (Table V's setting).

Table V pre-trains on the kitti-like train split and scores vkitti-like Scene01 under six conditions. This script
reads a vkitti-like scene that Table V does not report (default ``Scene02``, one of the source scenes of Table I;
never Scene01) under every condition, at the evaluated 5 % binomial density, and scores the Table V L_f model
(trained here by :func:`metacomp_lite.study.run_specs.run_spec` exactly as the grid trains it, or reused) without
adaptation, with the evaluation preset's range and clamps:

- per condition: RMSE (mm) of the final depth, of CoarseNet only, of the final depth with a grey image (the image
  replaced by its per-frame mean colour: what the depth pathway alone makes of the coarse map), and nearest fill;
- per ground-truth depth range (m): RMSE final / coarse and the mean log-correction ``log(final / coarse)``
  (the residual output's ``0.1 y``) with its mean |.|;
- where the correction deviates from 1 by more than 5 %: the share of such pixels and the share among them that
  moved the coarse map towards the ground truth.

    OMP_NUM_THREADS=1 .venv/bin/python scripts/diagnose_appearance.py results/factors [--scene Scene02] [--run RUN]

``--run``: score these run folders instead of (beside) the grid's Table V L_f run. Prints; writes
``OUT/appearance_diagnosis.csv`` (one row per run, condition and depth range).
"""

from __future__ import annotations

import argparse
import csv
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from metacomp_lite.study import run_specs as specs  # noqa: E402
from metacomp_lite.method.data import load_sequences  # noqa: E402
from metacomp_lite.method.defaults import CONDITIONS, TEST_DENSITY  # noqa: E402
from metacomp_lite.method.online import EVAL_PRESETS  # noqa: E402
from metacomp_lite.study.reference_fills import nearest_fill  # noqa: E402
from metacomp_lite.method.runs import load_trained  # noqa: E402
from metacomp_lite.method.train import train  # noqa: E402

BINS = ((0.0, 10.0), (10.0, 20.0), (20.0, 40.0), (40.0, 80.0))


def frame_arrays(net, item) -> dict[str, np.ndarray]:
    """Final depth, coarse map, final depth with a grey image (metres, (H, W))."""
    image, sparse = item["image"][None], item["sparse"][None]
    coarse, conf = net.forward_coarse(sparse)
    grey = image.mean(dim=(2, 3), keepdim=True).expand_as(image)
    return {"final": net.forward_depth(image, coarse, sparse, conf)[0, 0].numpy(),
            "coarse": coarse[0, 0].numpy(),
            "grey": net.forward_depth(grey, coarse, sparse, conf)[0, 0].numpy()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", help="results folder with data/ (the worlds) and runs/")
    ap.add_argument("--scene", default="Scene02", help="a vkitti-like scene Table V does not report (not Scene01)")
    ap.add_argument("--run", nargs="*", default=[], help="further run folders to diagnose")
    ap.add_argument("--in-domain", action="store_true",
                    help="also score each run on the kitti-like train videos it was trained on (final vs coarse)")
    args = ap.parse_args()
    if args.scene in ("Scene01", "01", "1"):
        raise SystemExit("Scene01 is Table V's reported scene: diagnose on another one")
    torch.set_num_threads(1)
    ctx = specs.context("quick", args.out, device="cpu", progress=False)
    spec = specs.run_spec(ctx, method="lf", source="kitti", train_density=None, seed=0)
    train(**{**spec["kwargs"], "progress": False})
    runs = {"L_f (Table V)": Path(spec["out_dir"]), **{Path(r).name: Path(r) for r in args.run}}
    preset = EVAL_PRESETS["vkitti2"]
    if args.in_domain:  # what the same DepthNet does on its own (kitti-like, LiDAR-input) training videos
        from metacomp_lite.method.online import evaluate  # noqa: PLC0415

        kspec, kpreset = specs.target_spec(ctx, "kitti")
        kseqs = load_sequences(kspec["kind"], kspec["root"], **{**kspec["options"], "split": "train"})
        for label, run in runs.items():
            net = load_trained(run, device="cpu").eval()
            fin = evaluate(net, kseqs, mode="none", preset=kpreset, device="cpu")["overall"]
            coa = evaluate(net, kseqs, mode="none", preset=kpreset, device="cpu", output="coarse")["overall"]
            print(f"{label}: kitti-like train videos, final {fin['rmse']:.1f} / {fin['mae']:.1f} mm, CoarseNet only "
                  f"{coa['rmse']:.1f} / {coa['mae']:.1f} mm (RMSE / MAE), gain {100 * (1 - fin['rmse'] / coa['rmse']):.2f} %")
    rows = []
    for label, run in runs.items():
        net = load_trained(run, device="cpu").eval()
        for cond in CONDITIONS:
            seqs = load_sequences("vkitti2", ctx.roots["vkitti2"], scenes=[args.scene], conditions=[cond],
                                  sparse_density=TEST_DENSITY)
            acc: dict[str, list[np.ndarray]] = {k: [] for k in ("gt", "final", "coarse", "grey", "nearest")}
            per_frame: dict[str, list[float]] = {k: [] for k in ("final", "coarse", "grey", "nearest")}
            with torch.no_grad():
                for seq in seqs:
                    for i in range(len(seq)):
                        item = seq[i]
                        gt = item["gt"][0].numpy()
                        m = (gt > preset["min_depth"]) & (gt <= preset["max_depth"])
                        maps = frame_arrays(net, item)
                        maps["nearest"] = nearest_fill(item["sparse"][0].numpy())
                        for k, v in maps.items():
                            v = np.clip(v, preset["pred_min"], preset["pred_max"])
                            per_frame[k].append(float(np.sqrt(((v[m] - gt[m]) ** 2).mean())) * 1000)
                            acc[k].append(v[m])
                        acc["gt"].append(gt[m])
            cat = {k: np.concatenate(v) for k, v in acc.items()}
            logr = np.log(cat["final"] / cat["coarse"])
            big = np.abs(logr) > np.log(1.05)
            towards = np.abs(cat["final"] - cat["gt"]) < np.abs(cat["coarse"] - cat["gt"])
            base = {"run": label, "scene": args.scene, "condition": cond}
            rows.append({**base, "range_m": "all", **{f"rmse_{k}": round(float(np.mean(v)), 1)
                                                      for k, v in per_frame.items()},
                         "mean_log_corr": round(float(logr.mean()), 4), "mean_abs_log_corr": round(float(np.abs(logr).mean()), 4),
                         "share_corr_gt5pct": round(float(big.mean()), 3),
                         "share_towards_gt_of_those": round(float(towards[big].mean()) if big.any() else float("nan"), 3),
                         "pixels": int(cat["gt"].size)})
            for lo, hi in BINS:
                b = (cat["gt"] > lo) & (cat["gt"] <= hi)
                if not b.any():
                    continue
                rm = lambda k: round(float(np.sqrt(((cat[k][b] - cat["gt"][b]) ** 2).mean())) * 1000, 1)  # noqa: E731
                rows.append({**base, "range_m": f"{lo:g}-{hi:g}", "rmse_final": rm("final"), "rmse_coarse": rm("coarse"),
                             "rmse_grey": rm("grey"), "rmse_nearest": rm("nearest"),
                             "mean_log_corr": round(float(logr[b].mean()), 4),
                             "mean_abs_log_corr": round(float(np.abs(logr[b]).mean()), 4),
                             "share_corr_gt5pct": round(float(big[b].mean()), 3),
                             "share_towards_gt_of_those": round(float(towards[b & big].mean()) if (b & big).any()
                                                                else float("nan"), 3),
                             "pixels": int(b.sum())})
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(Path(args.out) / "appearance_diagnosis.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    print("RMSE per frame-mean over the scene's frames (all ranges) / per pooled pixels (depth ranges), mm")
    for r in rows:
        print("  ".join(f"{k}={r.get(k, '')}" for k in keys if k not in ("scene",)))


if __name__ == "__main__":
    main()
