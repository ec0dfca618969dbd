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
# # 07 — Adaptability to depth sparsity (Tables III and IV)
#
# Models trained on the vkitti-like source at 1, 2.5, 5 and 10 % binomial density, tested on the kitti-like videos
# with their LiDAR sparse maps resampled to 1, 2.5 and 5 %. Table IV repeats the training-density sweep without
# CoarseNet at a 5 % test density. A (*) marks a cell where online adaptation brings no improvement.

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
# one call, so that the models of both tables are trained side by side
cells = X.evaluate_cells(ctx, X.cells_table_3(ctx, seeds=SEEDS) + X.cells_table_4(ctx, seeds=SEEDS))
len(cells)

# %%
t3 = X.report.table_3(X.main_job_store(ctx))
t3.display

# %%
t4 = X.report.table_4(X.main_job_store(ctx))
t4.display

# %% [markdown]
# Table III as heat maps of what online adaptation gains, (X - X+OA) / X in % of X's RMSE, over training density x
# test density: a mismatched test density (off the diagonal) is where the paper's OA helps most.

# %%
fig_table_3 = X.views.figure_table_3(t3)

# %%
X.views.save_outputs(ctx, "07_sparsity", figures={"table_3_gain": fig_table_3},
                     tables={"table_3": t3.numeric, "table_4": t4.numeric, "cells": cells})
X.views.save_paper_figure(fig_table_3, FIGURES_DIR, "figure_table_3")
