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
# # 08 — Adaptability to image content (Table V)
#
# Models pre-trained on the kitti-like training videos and adapted online on one vkitti-like scene (Scene01)
# rendered under its six conditions: identical geometry and sparse input, different appearance. At the CPU profiles
# each training frame shows the kitti-like LiDAR or, by a seeded coin, a binomial 5 % of its ground truth, the pattern
# of this table's input (`data.kitti_source_pattern = "mix"`; the paper's KITTI training reads the LiDAR alone;
# `docs/decisions.md`, "Why the kitti-pretrained DepthNet is worse than its own input"). The mean and
# the standard deviation over the six conditions measure accuracy and stability. Below the paper's rows, the
# reference rows (docs/decisions.md, "Reference rows") per condition on the same frames: `nearest`, `classical` and
# `CoarseNet only (X)` of the kitti-pretrained models; none of them sees the image, so they do not change with the
# condition.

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
cells = X.run_table_5(ctx, seeds=SEEDS)  # the paper's rows and the reference rows
cells[["label", "condition", "seed", "rmse", "skipped"]]

# %%
t5 = X.report.table_5(X.main_job_store(ctx))
t5.display

# %% [markdown]
# Table V per condition, and beside it the spread across the six conditions (the paper's claim: OA and
# meta-learning make the error less sensitive to appearance, a smaller standard deviation).

# %%
fig_table_5 = X.views.figure_table_5(t5)

# %%
X.views.save_outputs(ctx, "08_appearance", figures={"table_5_conditions": fig_table_5},
                     tables={"table_5": t5.numeric, "cells": cells})
X.views.save_paper_figure(fig_table_5, FIGURES_DIR, "figure_table_5")
