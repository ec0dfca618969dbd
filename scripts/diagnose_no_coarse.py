"""Where a trained model's error lies: at the sparse input points or between them, and with what sign.

Used for the "(-)" models (no CoarseNet) of Table I, which score worse than the nearest fill of their own input
(docs/decisions.md, "Models without CoarseNet"). It reads the kitti-like *train* videos only (never the reported
val videos) and scores each run's final weights without adaptation, with the evaluation preset's ranges and clamps.

    .venv/bin/python scripts/diagnose_no_coarse.py results/quick lf_vkitti2_d0.05_s0-... lf-nc_vkitti2_d0.05_s0-...

Prints, per run and for the nearest fill: RMSE (m) over all gt pixels, at the gt pixels that hold an input point
and between them; the mean signed error between them (m, prediction - gt); the 99th percentile of the prediction
against that of the ground truth (m). Writes nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from metacomp_lite.study import run_specs as specs
from metacomp_lite.method.data import load_sequences
from metacomp_lite.method.online import EVAL_PRESETS, predict
from metacomp_lite.study.reference_fills import nearest_fill
from metacomp_lite.method.runs import load_trained


def error_by_support(pred: np.ndarray, gt: np.ndarray, sparse: np.ndarray, preset: dict) -> dict[str, float]:
    """Errors of one frame (metres): all scored pixels, those holding an input point, those between points."""
    pred = np.clip(pred, preset["pred_min"], preset["pred_max"])
    scored = (gt > preset["min_depth"]) & (gt <= preset["max_depth"])
    at, off = scored & (sparse > 0), scored & ~(sparse > 0)
    e = pred - gt
    rms = lambda m: float(np.sqrt((e[m] ** 2).mean())) if m.any() else float("nan")  # noqa: E731
    return {"rmse": rms(scored), "rmse_at_points": rms(at), "rmse_between": rms(off),
            "bias_between": float(e[off].mean()), "p99_pred": float(np.percentile(pred[scored], 99)),
            "p99_gt": float(np.percentile(gt[scored], 99))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("results", help="a results folder of `make reproduce` (holds data/ and runs/)")
    ap.add_argument("runs", nargs="+", help="run folder names under RESULTS/runs")
    ap.add_argument("--profile", default="quick")
    ap.add_argument("--max-frames", type=int, default=24, help="first frames of each train video")
    args = ap.parse_args()
    ctx = specs.context(args.profile, args.results)
    spec, preset_name = specs.target_spec(ctx, "kitti")
    seqs = load_sequences(spec["kind"], spec["root"], **{**spec["options"], "split": "train"},
                          max_frames=args.max_frames)
    preset = EVAL_PRESETS[preset_name]
    models = {name: load_trained(Path(args.results) / "runs" / name, device="cpu").eval() for name in args.runs}
    rows: dict[str, list[dict[str, float]]] = {name: [] for name in [*models, "nearest"]}
    with torch.no_grad():
        for seq in seqs:
            for i in range(len(seq)):
                item = seq[i]
                gt, sparse = item["gt"].squeeze().numpy(), item["sparse"].squeeze().numpy()
                cur = {"image": item["image"][None], "sparse": item["sparse"][None]}
                for name, net in models.items():
                    rows[name].append(error_by_support(predict(net, cur).squeeze().numpy(), gt, sparse, preset))
                rows["nearest"].append(error_by_support(nearest_fill(sparse), gt, sparse, preset))
    print(f"{sum(len(s) for s in seqs)} frames of {len(seqs)} kitti-like train videos; metres; mean over frames")
    for name, frames in rows.items():
        mean = {k: float(np.nanmean([f[k] for f in frames])) for k in frames[0]}
        print(f"{name:45s} " + "  ".join(f"{k} {v:7.2f}" for k, v in mean.items()))


if __name__ == "__main__":
    main()
