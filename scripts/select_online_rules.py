"""Select the rate gamma (and the reset ratio) of each online-adaptation rule on the kitti-like TRAIN videos.

The rates of the simpler rules (modes ``norm``, ``decoder``, ``mad``, k steps per frame, the loss-spike reset) are
chosen as gamma = 1e-3 was for full adaptation (docs/decisions.md, "Online adaptation"): with the L_f model, on the
kitti-like *train* videos, never on the val videos that the tables report; the lowest RMSE (frames -> video ->
videos) wins. Every evaluation is a row of the CSV (written after each one, so an interrupted run keeps its rows):
rule, mode, lr, steps_per_frame, reset_ratio, rmse and mae (mm), frames, resets, seconds (adaptation wall time,
the sum of the frames' ``seconds``) and fps (frames per second of that wall time).

    OMP_NUM_THREADS=1 .venv/bin/python scripts/select_online_rules.py --lf-run runs/lf \
        --kitti-root work_data/kitti --out results/rule_selection.csv

The L_f model: ``metacomp prepare synthetic --profile quick --out work_data`` and
``metacomp train --method lf --data vkitti2:work_data/vkitti2 --profile quick --out runs/lf`` (README, "The command
line"). One process, one thread (``--threads``); ~5 min at the quick profile on one core.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import torch

from metacomp_lite.study import run_specs as specs
from metacomp_lite.method.data import load_sequences
from metacomp_lite.method.online import evaluate
from metacomp_lite.method.runs import load_trained

#: The candidates: (rule, mode, steps_per_frame, reset_ratio, rates). lf at k = 1 is the rule whose gamma = 1e-3 was
#: selected before (its row checks that choice on the same model); the reset ratio is selected at that gamma.
GRID = [
    ("lf", "lf", 1, None, [3e-4, 1e-3, 3e-3, 1e-2, 3e-2]),
    ("norm", "norm", 1, None, [1e-3, 3e-3, 1e-2, 3e-2, 1e-1, 3e-1, 1.0]),
    ("decoder", "decoder", 1, None, [3e-4, 1e-3, 3e-3, 1e-2]),
    ("mad", "mad", 1, None, [1e-4, 3e-4, 1e-3, 3e-3, 1e-2]),
    ("lf_k3", "lf", 3, None, [1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2]),
    ("lf_reset_1.2", "lf", 1, 1.2, [1e-3]),
    ("lf_reset_1.5", "lf", 1, 1.5, [1e-3]),
    ("lf_reset_2", "lf", 1, 2.0, [1e-3]),
    ("lf_reset_3", "lf", 1, 3.0, [1e-3]),
]
FIELDS = ["rule", "mode", "lr", "steps_per_frame", "reset_ratio", "rmse", "mae", "frames", "resets", "seconds",
          "fps"]


def train_videos(profile: str, kitti_root: Path):
    """The kitti-like train videos, read with the options the tables read the val videos with (split = train)."""
    ctx = specs.context(profile, kitti_root.parent, roots={"kitti": str(kitti_root)}, progress=False)
    data, preset = specs.target_spec(ctx, "kitti")
    opts = {**data["options"], "split": "train"}
    return load_sequences(data["kind"], data["root"], **opts), preset


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lf-run", required=True, type=Path, help="a finished L_f run folder")
    ap.add_argument("--kitti-root", required=True, type=Path, help="the kitti-like world (its train split is used)")
    ap.add_argument("--out", required=True, type=Path, help="the CSV to write")
    ap.add_argument("--profile", default="quick")
    ap.add_argument("--rules", nargs="*", help="a subset of the rules (default: all of GRID)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--append", action="store_true",
                    help="keep the rows already in --out and run only the (rule, lr) pairs it lacks")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    seqs, preset = train_videos(args.profile, args.kitti_root)
    model = load_trained(args.lf_run, device="cpu")
    grid = [("none", "none", 1, None, [0.0])] + [g for g in GRID if not args.rules or g[0] in args.rules]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    if args.append and args.out.exists():
        with open(args.out, newline="") as fh:
            done = {(r["rule"], float(r["lr"])) for r in csv.DictReader(fh)}
    with open(args.out, "a" if done else "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        if not done:
            w.writeheader()
        for rule, mode, k, ratio, rates in grid:
            for lr in rates:
                if (rule, float(lr)) in done:
                    continue
                extra = {"reset_ratio": ratio} if ratio is not None else {}
                t0 = time.perf_counter()
                res = evaluate(model, seqs, mode=mode, lr=lr, steps_per_frame=k, preset=preset, device="cpu",
                               **extra)
                fr = res["frames"]
                secs = float(fr["seconds"].sum())
                row = {"rule": rule, "mode": mode, "lr": lr, "steps_per_frame": k,
                       "reset_ratio": "" if ratio is None else ratio, "rmse": round(res["overall"]["rmse"], 2),
                       "mae": round(res["overall"]["mae"], 2), "frames": len(fr),
                       "resets": int((fr["status"] == "reset").sum()), "seconds": round(secs, 2),
                       "fps": round(len(fr) / secs, 2) if secs > 0 else math.nan}
                w.writerow(row)
                fh.flush()
                print(f"{rule:>14} lr={lr:g}: RMSE {row['rmse']:.1f} mm, {row['fps']} fps "
                      f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
