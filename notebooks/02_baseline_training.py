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
# # 02 — Baseline training with $\mathcal{L}_f$
#
# The self-supervised baseline: Adam on
# $\mathcal{L}_f = w_{sd}\mathcal{L}_{sd} + w_{ph}\mathcal{L}_{ph} + w_{sm}\mathcal{L}_{sm}$ (paper Eq. 4) on
# the vkitti-like source at 5 % binomial density, with CoarseNet (rows (e)/(f) of Table I) and without it
# (the "(-)" rows (a)/(b): the sparse depth goes straight into DepthNet). Training pairs are
# $D_t = (I_{t-1}, I_t, S_t)$ from consecutive frames.
#
# Runs are cached by their configuration: re-running this notebook reuses finished runs and resumes
# interrupted ones from their last checkpoint.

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
# both models in one call, so that they train side by side (profile "workers")
runs = X.train_named(ctx, {
    "L_f(-)": dict(method="lf", use_coarse=False, source="vkitti2", train_density=0.05, seed=SEED),
    "L_f": dict(method="lf", use_coarse=True, source="vkitti2", train_density=0.05, seed=SEED),
})
runs

# %% [markdown]
# ## Loss curves

# %%
fig_loss = X.views.plot_loss_curves(runs)

# %% [markdown]
# ## Learning curve: error without adaptation against training step
#
# Every kept checkpoint of the L_f run (with CoarseNet) is scored by the evaluation tool without online
# adaptation on *training* data only: a source scene and the target's train videos (never the reported val
# videos, so nothing read off this curve is chosen on them). Beside the final depth: the run's own CoarseNet
# map ("CoarseNet only") and the nearest sparse point (dashed), the references a learned completion must beat.
#
# The L_f(-) run (no CoarseNet) is scored the same way. Its DepthNet sees the sparse depth itself, so it can
# lower $\mathcal{L}_{sd}$ by copying its input points, whatever it predicts between them; whether its error
# falls with training is read off this curve (docs/decisions.md, "Models without CoarseNet").

# %%
import pandas as pd

curve_sets = X.curve_sets(ctx)
curve = pd.concat([
    X.curves.learning_curve(runs["L_f"], curve_sets, max_frames=ctx.profile["curve"]["max_frames"]),
    X.curves.learning_curve(runs["L_f(-)"], curve_sets, max_frames=ctx.profile["curve"]["max_frames"],
                             label=X.curves.NO_COARSE_ROW)], ignore_index=True)
levels = X.curves.reference_levels(curve_sets, max_frames=ctx.profile["curve"]["max_frames"])
fig_curve = X.curves.plot_learning_curve(curve, levels)
curve.pivot_table(index="step", columns=["set", "row"], values="rmse").round(0)

# %% [markdown]
# ## What DepthNet adds over its own CoarseNet map, per target
#
# The same L_f model (with CoarseNet, no OA) on every target of the paper's tables that it or its twins are scored
# on: Table I's kitti-like val videos and real KITTI frames, Table II's void-pretrained model on the kitti-like videos
# and Table V's kitti-pretrained model on the vkitti-like Scene01 (mean of the six conditions). Each bar pair is the
# final depth beside its own `CoarseNet only` map, the label the gain 1 - final / coarse; the nearest and classical
# fills of the same frames are the marks. In green the same model under the held-out correction gate (not in the
# paper): DepthNet's correction weighted by how well it predicts 20 % of the frame's own sparse points held out of a
# second pass, so that it is kept where the frame's measurements confirm it and dropped where they do not
# (docs/decisions.md, "A gate on DepthNet's correction"). These are the cells of notebooks 05, 06 and 08 (the same
# keys): after a main job nothing is scored twice. Per trained model with an interval: notebook 11
# (`paper_figures/table_depthnet_gain_seeds`).
#
# On the kitti-like train videos the binomial source left the gain at 2-5 % of RMSE for every factor tried (width,
# source frames, loss terms, schedule); the source's LiDAR-like scan and width 1/4 lift it to about 9 %, while giving
# DepthNet the sparse points beside the map makes it worse (`scripts/depthnet_factors.py`, docs/decisions.md,
# "Competent pre-trained models"). Much of that 9 % corrected an under-trained map: with CoarseNet stepped at 3x the
# rate (the quick recipe since 2026-12-22, `train.<method>.lr_scale`) the final depth is better and DepthNet adds
# about 4 % over the better map (docs/decisions.md, "CoarseNet's rate"). The capacity curve
# (`paper_figures/figure_capacity`) sets the gain against the CPU seconds of training per width.

# %%
X.evaluate_cells(ctx, X.cells_depthnet_gain(ctx))
gain, fig_gain = X.views.depthnet_gain_figure(ctx, FIGURES_DIR, save=True)
gain.round(2)

# %% [markdown]
# ## A few predictions against the ground truth (source domain)

# %%
fig_pred = X.views.show_predictions(ctx, runs, domain="vkitti2")

# %%
X.views.save_outputs(ctx, "02_baseline_training",
                      figures={"loss_curves": fig_loss, "predictions": fig_pred, "learning_curve": fig_curve,
                               "depthnet_gain": fig_gain},
                      tables={"depthnet_gain": gain},
                      data={"runs": {k: str(v) for k, v in runs.items()}, "final_losses": X.views.final_losses(runs),
                                 "learning_curve": curve.to_dict(orient="records"),
                                 "references": levels.to_dict(orient="records")})
X.curves.save_figure(fig_curve, FIGURES_DIR, "figure_learning_curve", data=curve, references=levels)
