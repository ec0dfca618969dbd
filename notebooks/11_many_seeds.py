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
# # 11 — Table I's question at many seeds: does meta-learning beat its control?
#
# The main job trains three models per method, and every meta-vs-control difference it measures (0.1-0.5 % of RMSE)
# is the size of what a change of CPU kernels does to a trained model. Its power analysis says that resolving a 1 %
# difference needs 20-40 trained models (`docs/decisions.md`, "Verdicts that survive a rerun"). This notebook trains
# Table I's models with CoarseNet — $\mathcal{L}_f$, BML, DML and the noise-floor control (null row) — at seeds
# 0 ... `N_SEEDS` − 1 and asks the paper's question with as many models as the budget allows:
#
# - each comparison is a paired difference over the shared (video, seed) units, with a Student-t interval over the
#   per-seed means (the trained model is the unit of replication);
# - its noise floor is the larger of the null row's (at the same seeds) and the rerun floor measured by
#   `make rerun-check` on the profile's own seeds (`paper_figures/rerun_check/rerun_noise.json`, held out: the
#   extra seeds are not rerun); a comparison *holds* only when its interval lies beyond the floor (the band rule);
# - beside it stands the paper's own effect (its Table I), and whether our interval, widened by the floor, excludes it.
#
# The profile's own seeds are the cells of Table I and of the supplementary table, so after `make reproduce` only the
# further seeds are trained. The extra seeds stay out of the paper's tables (`X.main_job_store`). Not part of
# `make reproduce` (its time is in the README); `make many-seeds` runs it, then notebook 09 again.

# %% tags=["parameters"]
PROFILE = "quick"  # smoke | quick | full | paper
OUT_DIR = None  # None: results/<PROFILE>; data, runs, result store, executed notebooks
SEED = 0  # first seed; the profile lists the seeds of the multi-seed tables
N_SEEDS = 15  # trained models per method: seeds 0 ... N_SEEDS - 1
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
SEEDS = list(range(SEED, SEED + N_SEEDS))
rerun_noise = X.report.read_rerun_noise(RERUN_NOISE or f"{FIGURES_DIR}/rerun_check")
print(f"profile {PROFILE}: seeds {SEEDS} (the main job's: {ctx.seeds}); rerun floor "
      f"{'measured' if rerun_noise else 'none (null floor alone)'}; results in {ctx.out}")

# %% [markdown]
# ## The cells: L_f, BML, DML and the null row, with and without OA, at every seed

# %%
rows = X.evaluate_cells(ctx, X.cells_many_seeds(ctx, seeds=SEEDS))
rows[["label", "seed", "rmse", "mae"]].sort_values(["label", "seed"])

# %% [markdown]
# ## The comparisons at all seeds (RMSE, mm; `rel`, `bound_rel` and `paper_rel` in fractions of the control)
#
# `bound_rel`: the largest effect the interval, widened by the floor, admits; larger effects are ruled out.

# %%
store = X.read_store(ctx)
frame = X.seeds.many_seeds_frame(store, SEEDS, rerun_noise=rerun_noise)
frame[["comparison", "diff", "lo", "hi", "rel", "floor", "verdict", "verdict_null_floor", "detectable", "bound_rel",
       "paper_rel", "paper_excluded"]]

# %% [markdown]
# ## How the intervals narrow as trained models are added, and how many the 1 % question needs

# %%
running = X.seeds.running_frame(store, SEEDS, rerun_noise=rerun_noise)
needed = X.seeds.design_needs(store, SEEDS, frame)
needed

# %% [markdown]
# ## What DepthNet adds over its own CoarseNet map, per trained model (L_f, no OA, RMSE)
#
# The main job's `figure_depthnet_gain` gives this at the profile's seeds as one ratio of means; here it is a
# gain per seed with a Student-t interval over the seeds, against the DepthNet issue's 10 % bar (kitti-like val
# videos) and 0 (`vs_bar`, `vs_zero`: where the interval lies). Only scoring: the models are the study's L_f runs.
# The rows with output `gated` score the same models under the held-out correction gate (not in the paper;
# docs/decisions.md, "A gate on DepthNet's correction").

# %%
gain = X.seeds.depthnet_gain_seeds(store, SEEDS)
gain

# %%
head = X.seeds.table_head(PROFILE, SEEDS, needed, held_out=bool(rerun_noise))
written = X.seeds.write_many_seeds(frame, running, FIGURES_DIR, head=head, gain=gain)
X.views.save_outputs(ctx, "11_many_seeds", figures={"many_seeds": written["fig"]},
                     tables={"many_seeds": frame, "many_seeds_running": running,
                             "depthnet_gain_seeds": gain},
                     data={"seeds": SEEDS, "texts": frame["text"].tolist(), "seeds_needed": needed})
