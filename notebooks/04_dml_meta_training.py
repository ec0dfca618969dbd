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
# # 04 — Disentangled meta-learning (DML, Algorithm 2)
#
# The inner loop is split in two: **step 1** adapts only CoarseNet with $\mathcal{L}_c$ (the sparse modality),
# $\theta^c_{t+1}=\theta^c_t-\alpha\nabla_{\theta^c}\mathcal{L}_c$; **step 2** computes $\mathcal{L}_f$ with the
# adapted CoarseNet and adapts DepthNet and PoseNet (the image modality). The outer loss $\mathcal{L}_f$ on
# $D_{t+1}$ with all adapted parameters updates $\theta=\{\theta^c,\theta^d,\theta^p\}$ with Adam.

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
runs = X.train_named(ctx, {"DML": dict(method="dml", use_coarse=True, source="vkitti2", train_density=0.05, seed=SEED)})
runs

# %% [markdown]
# ## Does the inner step rehearse the online step, and are BML and DML two algorithms?
#
# MAML's premise is that the inner update *is* the test-time update. Online adaptation takes one Adam step per frame
# at $\gamma$, which moves every weight by about $\gamma$; the paper's inner SGD step at $\alpha = 10^{-7}$ moves
# CoarseNet and PoseNet by $10^{-8}$–$10^{-10}$ of their norm, so DML's step 1 cannot act and the BML and DML
# meta-gradients are equal to ~6 digits. The profiles' inner rule `adam` takes Adam's first step at $\alpha=\gamma$
# (linear below the median $|g|$ of each group, so that its derivative stays bounded; docs/decisions.md, "Inner
# update rule"). Measured on the weights this DML run continues (the L_f checkpoint) and the batch of its first step:
# per group, one inner step beside one online step, and the two meta-gradients (targets: within 3x; >= 1 % apart).

# %%
diagnostic = X.views.inner_step_diagnostic(ctx, runs["DML"])
diagnostic["frame"].round(4)

# %%
diagnostic["targets"]

# %%
fig_loss = X.views.plot_loss_curves(runs)

# %%
fig_pred = X.views.show_predictions(ctx, runs, domain="vkitti2")

# %%
X.views.save_outputs(ctx, "04_dml_meta_training", figures={"loss_curves": fig_loss, "predictions": fig_pred},
                      data={"runs": {k: str(v) for k, v in runs.items()}, "final_losses": X.views.final_losses(runs),
                                 "inner_step_diagnostic": {"rows": diagnostic["rows"], "targets": diagnostic["targets"]}})
