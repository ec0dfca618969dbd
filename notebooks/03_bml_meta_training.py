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
# # 03 — Basic meta-learning (BML, Algorithm 1)
#
# MAML on consecutive frames: for a batch of triplets, the inner step adapts all parameters on
# $D_t=(I_{t-1},I_t,S_t)$ with $\mathcal{L}_{in}=\sum_i\mathcal{L}_{f+c}$ and one inner step of size $\alpha$;
# the outer step evaluates $\mathcal{L}_{out}=\sum_i\mathcal{L}_f$ with the adapted parameters on
# $D_{t+1}=(I_t,I_{t+1},S_{t+1})$ and updates the original parameters with Adam ($\beta$), **through** the inner
# step (second order, `torch.func.functional_call` + `autograd.grad(create_graph=True)`).
# Without CoarseNet ("BML(-)") there is no $\mathcal{L}_c$ and the inner loss is $\mathcal{L}_f$.
#
# The inner step (`inner_rule="adam"` in every profile): Adam's first step at $\alpha=\gamma$, the online rate, i.e.
# $\theta'=\theta-\alpha\,g/\max(|g|, m_G)$ with $m_G$ the median $|g|$ of each group (CoarseNet, DepthNet, PoseNet):
# the update online adaptation takes on a frame, rehearsed during meta-training, as MAML assumes. The paper's
# literal SGD step at $\alpha=10^{-7}$ is the variant `"paper"`: at that rate it moves the model ~$10^4$ times less
# than one online step (notebook 04 and `benchmarks/bench_inner_step.py` measure both; `docs/decisions.md`, "Inner
# update rule"). The CPU profiles *continue* the $\mathcal{L}_f$ run of notebook 02 from its step 180 (weights, Adam
# state and batches), so $\mathcal{L}_f$ is the control of BML and DML ("Fair controls").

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
runs = X.train_named(ctx, {
    "BML(-)": dict(method="bml", use_coarse=False, source="vkitti2", train_density=0.05, seed=SEED),
    "BML": dict(method="bml", use_coarse=True, source="vkitti2", train_density=0.05, seed=SEED),
})
runs

# %% [markdown]
# ## Loss curves: inner loss on $D_t$ and outer loss on $D_{t+1}$

# %%
fig_loss = X.views.plot_loss_curves(runs)

# %%
fig_pred = X.views.show_predictions(ctx, runs, domain="vkitti2")

# %%
X.views.save_outputs(ctx, "03_bml_meta_training", figures={"loss_curves": fig_loss, "predictions": fig_pred},
                      data={"runs": {k: str(v) for k, v in runs.items()}, "final_losses": X.views.final_losses(runs)})
