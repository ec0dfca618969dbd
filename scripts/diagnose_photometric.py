"""How much depth signal the photometric loss gives on the vkitti-like source, and whether PoseNet supplies the motion.

The vkitti-like world knows every camera's pose (``extrinsic.txt``; the reader's ``pose``, camera -> world), so
the true motion ``T_{t->t-1} = inv(pose_{t-1}) . pose_t`` and the dense ground truth are both at hand. For each run
folder given (an L_f run of ``scripts/depthnet_factors.py`` with the scanned source), on the source videos of
Scene02 and Scene06 (condition clone, its training pattern; these are training frames: an in-sample check of the
loss, not of a table) and every second frame pair, this script reports:

- PoseNet's translation against the true one: the median of ``|t_pred| / |t_gt|`` and the mean cosine of the two
  directions;
- the photometric term L_ph (:func:`metacomp_lite.method.losses.photometric_term`, the training loss's SSIM + L1
  mix, full resolution) of the warp of I_{t-1} into frame t, for a grid of (depth, pose): the ground-truth depth
  (CoarseNet's map where the ground truth has no value), the same scaled by 1.3 and 0.7, the run's CoarseNet map and
  final depth, and a constant 10 m plane, each with the true pose; the ground truth with no motion (identity); the
  coarse map and the final depth with PoseNet's pose (what training sees).

L_ph(ground truth, true pose) is the loss's floor on these frames; L_ph(coarse, true pose) minus that floor is all
the photometric term could teach DepthNet about correcting the coarse map, given a perfect pose.

    OMP_NUM_THREADS=1 .venv/bin/python scripts/diagnose_photometric.py results/factors RUN [RUN ...]

Prints; writes ``OUT/photometric_diagnosis.csv`` (one row per run and quantity).
"""

from __future__ import annotations

import argparse
import csv
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from metacomp_lite.method.data import load_sequences  # noqa: E402
from metacomp_lite.method.defaults import TRAIN_DENSITY  # noqa: E402
from metacomp_lite.method.losses import photometric_term  # noqa: E402
from metacomp_lite.method.runs import load_trained  # noqa: E402
from metacomp_lite.study import run_specs as specs  # noqa: E402

SCENES, CONDITIONS = ("Scene02", "Scene06"), ("clone",)


def true_motion(prev: dict, cur: dict) -> torch.Tensor:
    """``T_{t->t-1}`` (1, 4, 4) from the two frames' camera -> world poses."""
    T = np.linalg.inv(np.asarray(prev["pose"], dtype=np.float64)) @ np.asarray(cur["pose"], dtype=np.float64)
    return torch.tensor(T, dtype=torch.float32)[None]


def diagnose(net: torch.nn.Module, seqs: list, *, every: int = 2) -> dict[str, float]:
    """The quantities of the module docstring, averaged over the frame pairs (L_ph: means; the length ratio: median)."""
    losses: dict[str, list[float]] = {}
    ratios, cosines = [], []
    with torch.no_grad():
        for seq in seqs:
            for i in range(1, len(seq), every):
                prev, cur = seq[i - 1], seq[i]
                D = {"image_prev": prev["image"][None], "image": cur["image"][None], "K": cur["K"][None],
                     "sparse": cur["sparse"][None]}
                T_gt = true_motion(prev, cur)
                coarse, conf = net.forward_coarse(D["sparse"])
                final = net.forward_depth(D["image"], coarse, D["sparse"], conf)
                gt = cur["gt"][None]
                depth_gt = torch.where(gt > 0, gt, coarse)
                T_net = net.forward_pose(D["image_prev"], D["image"])[0]
                t_pred, t_gt = T_net[0, :3, 3].double(), T_gt[0, :3, 3].double()
                ratios.append(float(t_pred.norm() / t_gt.norm()))
                cosines.append(float(t_pred @ t_gt / (t_pred.norm() * t_gt.norm())))
                grid = {
                    "L_ph ground truth, true pose": (depth_gt, T_gt),
                    "L_ph ground truth x1.3, true pose": (depth_gt * 1.3, T_gt),
                    "L_ph ground truth x0.7, true pose": (depth_gt * 0.7, T_gt),
                    "L_ph coarse map, true pose": (coarse, T_gt),
                    "L_ph final depth, true pose": (final, T_gt),
                    "L_ph 10 m plane, true pose": (torch.full_like(coarse, 10.0), T_gt),
                    "L_ph ground truth, no motion": (depth_gt, torch.eye(4)[None]),
                    "L_ph coarse map, PoseNet": (coarse, T_net),
                    "L_ph final depth, PoseNet": (final, T_net),
                }
                for k, (depth, T) in grid.items():
                    losses.setdefault(k, []).append(float(photometric_term(depth, D, T)))
    out = {"PoseNet |t| / true |t| (median)": float(np.median(ratios)),
           "PoseNet translation cosine (mean)": float(np.mean(cosines)), "frame pairs": float(len(ratios))}
    out.update({k: float(np.mean(v)) for k, v in losses.items()})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", help="results folder with data/ (the worlds)")
    ap.add_argument("runs", nargs="+", help="L_f run folders trained on the scanned vkitti-like source")
    args = ap.parse_args()
    torch.set_num_threads(1)
    ctx = specs.context("quick", args.out, device="cpu", progress=False)
    seqs = load_sequences("vkitti2", ctx.roots["vkitti2"], scenes=list(SCENES), conditions=list(CONDITIONS),
                          sparse_density=TRAIN_DENSITY, sparse_pattern="scan")
    rows = []
    for run in args.runs:
        net = load_trained(Path(run), device="cpu").eval()
        res = diagnose(net, seqs)
        for k, v in res.items():
            rows.append({"run": Path(run).name, "pose_scale": net.config["pose_scale"], "quantity": k,
                         "value": round(v, 5)})
            print(f"{Path(run).name:40s} {k:40s} {v:.4f}")
    with open(Path(args.out) / "photometric_diagnosis.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
