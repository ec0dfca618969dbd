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
# # 06 — A far source domain: pre-training on VOID (Table II)
#
# The same three methods pre-trained on the void-like indoor world (0.2–5 m, ~0.5 % sparse points, 4:3 images)
# and adapted online on the kitti-like videos: a large gap in depth range, density, resolution and content.
# Below the paper's rows, the reference rows (docs/decisions.md, "Reference rows") on the same frames: `nearest`,
# `classical` (the same fills as Table I: they use no training data) and `CoarseNet only (X)` of the void-pretrained
# models.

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
SEEDS = ctx.grid_seeds  # Tables II-V: the profile's grid.seeds (Table I has ctx.seeds)
print(f"profile {PROFILE}: seeds {SEEDS}, results in {ctx.out}")

# %%
cells = X.run_table_2(ctx, seeds=SEEDS)  # the paper's rows and the reference rows
cells[["label", "seed", "rmse", "mae", "irmse", "imae", "skipped"]]

# %%
t2 = X.report.table_2(X.main_job_store(ctx))
t2.display

# %% [markdown]
# The same rows with DepthNet's **linear output** (Ma's, the paper profile's): the CPU profiles' residual output
# `coarse · exp(0.1 y)` inherits CoarseNet's metric scale, so the void-pretrained model above keeps little of the
# paper's domain gap (its L_f scores 7x its vkitti-pretrained L_f). The linear-output models learn their scale on the
# void-like world, as the paper's do; the claims of Table II are decided on the block whose L_f is furthest above
# Table I's (`docs/decisions.md`, "Table II's domain gap with Ma's linear output"). The reference rows here are the
# fills only.

# %%
t2_linear = (X.report.table_2(X.main_job_store(ctx), variant="linear") if "linear" in ctx.profile.get("table_2_variants", [])
             else None)
t2_linear.display if t2_linear is not None else "this profile has no linear-output block"

# %% [markdown]
# The same models frame by frame, as Fig. 5 shows Table I: RMSE against the adaptation step on the longest kitti-like
# video, each method without OA (dashed) and with OA (solid), beside the fills and the method's own CoarseNet map.
# Where the paper's void-pretrained L_f starts far above its +OA row (9984 vs 2889 mm), a curve that falls over the
# first frames is the domain gap being repaired; flat curves mean there was little gap to repair.

# %%
fig_table_2 = X.views.figure_table_2(ctx, seed=SEEDS[0])

# %%
X.views.save_outputs(ctx, "06_domain_gap_void", figures={"table_2_curves": fig_table_2},
                     tables={"table_2": t2.numeric, "cells": cells,
                             **({"table_2_linear": t2_linear.numeric} if t2_linear is not None else {})})
X.views.save_paper_figure(fig_table_2, FIGURES_DIR, "figure_table_2")
