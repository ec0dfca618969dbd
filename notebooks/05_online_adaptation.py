# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 05 — Online adaptation and the evaluation tool (Table I, Figs. 5 and 6)
#
# The protocol of the paper's evaluation tool, exactly: for each target video, reset to the pre-trained model
# (and a fresh Adam); for each frame, **score first** with the current weights, **then adapt** on that frame
# ($D_t=(I_{t-1},I_t,S_t)$; frame 0 has no previous frame and is only scored). Mean over the frames of a video,
# then over the videos. OA uses each method's own scheme: $\mathcal{L}_f$ for the baseline, $\mathcal{L}_{f+c}$
# for BML, and for DML Eq. 7 (pose first, CoarseNet with $\mathcal{L}_c$, then DepthNet and PoseNet with
# $\mathcal{L}_f$).
#
# Rows (a)–(j) of Table I on the kitti-like videos and on the two real KITTI videos, and below them the reference rows
# (docs/decisions.md, "Reference rows"), scored by the same tool on the same frames: `nearest` (each pixel takes the
# depth of the nearest sparse point), `classical` (the morphological fill of Ku et al. 2018,
# `metacomp_lite.study.reference_fills`) and `CoarseNet only (X)` (the coarse map of method X's model, without OA). They
# are not ranked with the paper's rows.

# %% tags=["parameters"]
PROFILE = "quick"  # smoke | quick | full | paper
OUT_DIR = None  # None: results/<PROFILE>; data, runs, result store, executed notebooks
SEED = 0  # first seed; the profile lists the seeds of the multi-seed tables
DEVICE = "auto"  # "auto": CUDA when present, else CPU
FIGURES_DIR = "paper_figures"
VKITTI2_ROOT = None  # a real Virtual KITTI 2 root replaces the vkitti-like world
KITTI_ROOT = None  # a real KITTI (depth completion + raw) root replaces the kitti-like world
VOID_ROOT = None  # a real VOID root replaces the void-like world
KITTI_REAL_ROOT = None  # None: the committed real sample data/kitti_snippet

# %% [markdown]
# Derived values (never in the parameters cell, so that papermill's injected values reach them):

# %%
from metacomp_lite import experiments as X

ctx = X.context(PROFILE, OUT_DIR, device=DEVICE, seed=SEED,
                roots={"vkitti2": VKITTI2_ROOT, "kitti": KITTI_ROOT, "void": VOID_ROOT, "kitti_real": KITTI_REAL_ROOT})
SEEDS = ctx.seeds
print(f"profile {PROFILE}: seeds {SEEDS}, results in {ctx.out}")

# %%
# Table I (the paper's rows and the reference rows) and the supplementary variants (first-order BML / DML), in one
# call so that every missing model is trained side by side
cells = X.evaluate_cells(ctx, X.cells_table_1(ctx, seeds=SEEDS) + X.cells_supplementary(ctx, seeds=SEEDS))
cells[["label", "target", "seed", "rmse", "mae", "irmse", "imae", "skipped"]]

# %%
references = cells[cells["label"].isin(X.report.REFERENCE_ROWS)]
references[["label", "target", "seed", "rmse", "mae", "irmse", "imae"]]

# %%
t1 = X.report.table_1(X.main_job_store(ctx), target="kitti")
t1.display

# %%
t1_real = X.report.table_1(X.main_job_store(ctx), target="kitti_real")
t1_real.display

# %% [markdown]
# ## Controls: the variants against L_f continued
#
# BML and DML continue the L_f run's checkpoint (its weights, Adam state and batches), so the L_f row made the same
# number of updates from the same start: it is their control. The supplementary table adds first-order BML / DML;
# its summary gives each OA row's paired difference to L_f+OA with a 95 % interval over the seeds (the trained models),
# beside the noise-floor control L_f-NULL (L_f continued with a 1e-7 weight jitter: training noise alone).

# %%
supplementary = X.report.table_supplementary(X.main_job_store(ctx))
print(supplementary.summary)
supplementary.display

# %% [markdown]
# ## PoseNet against the real ego-motion (OXTS)
#
# The second real drive carries its GPS/IMU poses, so PoseNet's $T_{t\to t-1}$ can be checked against the camera's
# true motion (metres, degrees): before OA (the pre-trained weights) and along the online protocol (at frame t, the
# weights adapted on frames < t, which also score frame t's depth). Translation error metric (`t_err_m`) and up to
# the video's least-squares scale (`t_err_scaled_m`; on CPU PoseNet's steps are a few % of the true ones, so the
# scaled error is the one to read); `t_dir_deg` and `scale` separate direction from length. Models of the first
# seed, Table I's L_f, BML and DML with CoarseNet (`metacomp_lite.study.pose_check`).

# %%
pose_frames = X.pose.pose_check(ctx, seed=SEEDS[0])
pose_summary = X.pose.pose_table(pose_frames)
fig_pose = X.pose.figure_pose(pose_frames)
pose_summary

# %% [markdown]
# ## Supplementary table S2: the online-adaptation rules a user would pick instead
#
# Is meta-learning better than a simpler way to adapt online? Each rule of the field, under this notebook's
# protocol (score first, then adapt; reset per video), applied to the L_f model and to the DML model: `norm` (the
# GroupNorm affine parameters only: BN-Adapt's analogue), `decoder` (DepthNet's decoder only), `mad` (one block per
# frame, MAD's sampler), `reset` (the model's own OA, restored to the pre-trained weights on a loss spike: MADNet),
# `k3` (three steps per frame) and `gamma` (full adaptation at the rate selected again on this model). Every rate
# was selected on the kitti-like *train* videos with the L_f model (`scripts/select_online_rules.py`,
# docs/decisions.md "Online adaptation rules"). At the profile's `table_s2.n_seeds` seeds (quick: seed 0 only);
# the frames per second are measured in this run. Cells already in the store are read back, not timed again.

# %%
import time

t0 = time.perf_counter()
rule_cells = X.run_rules(ctx)
s2_seconds = time.perf_counter() - t0
print(f"S2: {len(rule_cells)} cells in {s2_seconds:.0f} s (evaluations {rule_cells['seconds'].sum():.0f} s)")
s2 = X.report.table_rules(X.main_job_store(ctx), "kitti")
print(s2.summary)
s2.display

# %%
s2_real = X.report.table_rules(X.main_job_store(ctx), "kitti_real")
print(s2_real.summary)
s2_real.display

# %%
fig_s2 = X.figures.figure_rules(s2)

# %% [markdown]
# ## RMSE against the adaptation step (the panels of Fig. 5 on the short video, the curve of Fig. 6 on the long one)

# %%
curves = X.views.curves_for(ctx, target="kitti", seed=SEEDS[0])
ref_curves = X.views.reference_curves_for(ctx, target="kitti", seed=SEEDS[0])  # horizontal lines: the reference rows
fig5 = X.views.figure_5_from(curves, video="short", references=ref_curves)
fig6 = X.views.figure_6_from(curves, video="long", references=ref_curves)

# %%
X.views.save_outputs(ctx, "05_online_adaptation", figures={"fig5": fig5, "fig6": fig6, "posenet_oxts": fig_pose,
                                                        "fig_s2": fig_s2},
                      tables={"table_1": t1.numeric, "table_1_real": t1_real.numeric, "cells": cells,
                              "table_s1": supplementary.numeric, "table_s2": s2.numeric, "table_s2_real": s2_real.numeric,
                              "rule_cells": rule_cells, "references": references, "posenet_oxts": pose_summary,
                              "posenet_oxts_frames": pose_frames},
                      data={"table_s2_seconds": round(s2_seconds, 1)})
