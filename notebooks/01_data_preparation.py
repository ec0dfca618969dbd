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
# # 01 — Data preparation
#
# The paper trains on **Virtual KITTI 2** (source) and adapts online on **KITTI** (target); Table II trains on
# **VOID**. None of them can be downloaded here, so this notebook renders procedural stand-ins and writes them
# **in the real datasets' on-disk layouts** (`docs/data_layouts.md`), so the same readers serve the real data:
#
# * *vkitti-like*: driving scenes rendered under the six VKITTI conditions (clone, fog, morning, overcast, rain,
#   sunset) with identical geometry; sparse input drawn at read time by **binomial sampling** of the valid depth
#   (5 % in the paper, other densities for Tables III/IV);
# * *kitti-like*: other streets, sensor effects, moving cars, a simulated 64-ring LiDAR for the sparse input;
# * *void-like*: indoor rooms, hand-held motion, ~0.5 % sparse points on textured corners;
# * the **real KITTI frames** committed in `data/kitti_snippet/` (78 consecutive raw frames converted to the
#   depth-completion layout).
#
# Pointing a `*_ROOT` parameter at a real dataset replaces its stand-in: the notebook then only validates it.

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

from data_prep.prepare import prepare_data

# %% [markdown]
# ## Build (or validate) the data of the profile

# %%
manifest = prepare_data(ctx, seed=SEED)
X.views.manifest_table(manifest)

# %% [markdown]
# ## Sample frames of each domain and condition
# Image, sparse input, ground truth and coloured depth for one frame of each domain, and one frame of a
# vkitti-like scene under its six conditions (same depth, different appearance).

# %%
fig_domains = X.views.show_domains(ctx)

# %%
fig_conditions = X.views.show_conditions(ctx)

# %% [markdown]
# ## Densities and depth ranges
# Fraction of pixels with a sparse point and with ground truth per frame, and the distribution of ground-truth
# depth per domain (KITTI-like: up to 80 m; VOID-like: 0.2–5 m).

# %%
stats = X.views.domain_statistics(ctx)
stats.groupby("domain")[["sparse_density", "gt_density", "depth_min", "depth_max"]].mean()

# %%
fig_hist = X.views.density_histograms(stats)

# %% [markdown]
# ## Write the manifest and the figures

# %%
X.views.save_outputs(ctx, "01_data_preparation", figures={"domains": fig_domains, "conditions": fig_conditions,
                                                           "histograms": fig_hist},
                      tables={"frame_statistics": stats}, data={"manifest": manifest})
