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
# # 10 — Meta-learning's budget: BML and DML against their control as meta-training's share grows
#
# The paper meta-trains for 10 epochs beside a 15-epoch baseline. On CPU, BML and DML *continue* the
# $\mathcal{L}_f$ run from one of its checkpoints (weights, Adam state, batches), so that every method makes the same
# number of updates and $\mathcal{L}_f$ itself is the control. This notebook moves that checkpoint: meta-training
# makes 13 % of the updates (the first CPU recipe), the profile's own share (40 % on `quick`) or all of them (from
# scratch), and each point is the paired difference X+OA − $\mathcal{L}_f$+OA in RMSE with the claims' interval over
# the seeds (the trained models) and the noise floor as a band: the larger of the null row's ($\mathcal{L}_f$ continued
# with a $10^{-7}$ weight jitter) and the rerun floor that `make rerun-check` measured, as the claims and notebook 11
# decide; the verdict with the null floor alone is beside it (`docs/decisions.md`, "Meta-learning's share",
# "Noise-floor control").
#
# It trains what the store lacks (the 13 % and 100 % runs: at `quick`, 2 x 3 runs of 40 and of 300 meta steps) and is
# not part of `make reproduce` (its time is in the README); `make meta-budget` runs it, then notebook 09 again.

# %% tags=["parameters"]
PROFILE = "quick"  # smoke | quick | full | paper
OUT_DIR = None  # None: results/<PROFILE>; data, runs, result store, executed notebooks
SEED = 0  # first seed; the profile lists the seeds of the multi-seed tables
DEVICE = "auto"  # "auto": CUDA when present, else CPU
FIGURES_DIR = "paper_figures"
RERUN_NOISE = None  # None: FIGURES_DIR/rerun_check (make rerun-check); a path to another rerun_noise.json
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
SHARES = {v: X.meta_share(ctx, v) for v in X.META_BUDGET_VARIANTS}
rerun_noise = X.report.read_rerun_noise(RERUN_NOISE or f"{FIGURES_DIR}/rerun_check")
print(f"profile {PROFILE}: seeds {SEEDS}; meta-training's shares {SHARES}; results in {ctx.out}")

# %% [markdown]
# ## The cells: every share of BML and DML with OA, the control and the null row, at every seed

# %%
cells = X.cells_meta_budget(ctx) + X.cells_supplementary(ctx, variants=["null"])
rows = X.evaluate_cells(ctx, cells)
rows[["label", "seed", "rmse", "mae"]].sort_values(["label", "seed"])

# %% [markdown]
# ## The curve (below 0: lower RMSE than the control; the grey band: the noise floor)

# %%
frame = X.budget.meta_budget_frame(X.main_job_store(ctx), SHARES, rerun_noise=rerun_noise)
written = X.budget.write_meta_budget(frame, FIGURES_DIR)
frame[["method", "share", "diff", "lo", "hi", "floor", "null_floor", "verdict", "verdict_null_floor"]]

# %%
X.views.save_outputs(ctx, "10_meta_budget", figures={"meta_budget": written["fig"]}, tables={"meta_budget": frame},
                      data={"shares": SHARES, "texts": frame["text"].tolist()})
