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
# # 09 — Every table and figure of the paper, from the result store
#
# Runs from a finished result store without training anything: Tables I–V (ours beside the paper's), the claims
# summary (each claim of the paper marked holds / fails with the numbers), Figures 4–6 and the three schematic
# figures, all written to `FIGURES_DIR` (PNG + PDF, CSV + Markdown + LaTeX) with a README that shows them.
# Tables I, II and V end with the reference rows (`[ref] nearest`, `[ref] classical`, `[ref] CoarseNet only (X)`;
# "—" in the paper column, not ranked), and Figs. 5–6 draw them as horizontal lines.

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
RERUN_NOISE = None  # None: FIGURES_DIR/rerun_check/rerun_noise.json (make rerun-check) when it exists; its folder's
# verdicts.csv names the claims that changed between the check's runs

# %% [markdown]
# Derived values (never in the parameters cell, so that papermill's injected values reach them):

# %%
from metacomp_lite import experiments as X

ctx = X.context(PROFILE, OUT_DIR, device=DEVICE, seed=SEED,
                roots={"vkitti2": VKITTI2_ROOT, "kitti": KITTI_ROOT, "void": VOID_ROOT, "kitti_real": KITTI_REAL_ROOT})
SEEDS = ctx.seeds
print(f"profile {PROFILE}: seeds {SEEDS}, results in {ctx.out}")

# %%
store = X.main_job_store(ctx)
print(f"{len(store)} evaluations in the store")

# %% [markdown]
# The claims are decided with the noise floor of the null row and, when `make rerun-check` has measured it, the rerun
# floor: how far a rerun with other CPU kernels moves a paired difference of two rows (docs/decisions.md, "Verdicts
# that survive a rerun"). Without the measurement the null row's floor decides alone. A claim whose verdict changed
# between the rerun check's two runs even with that floor is called a tie (its evidence says so).

# %%
rerun_noise = X.report.read_rerun_noise(RERUN_NOISE or f"{FIGURES_DIR}/rerun_check")
unstable = X.report.read_unstable(RERUN_NOISE or f"{FIGURES_DIR}/rerun_check")
print("rerun floor:", "measured for " + ", ".join(sorted(rerun_noise)) if rerun_noise else "not measured")
print("verdicts that changed in the rerun check (called ties):", unstable or "none")

# %%
tables = X.report.write_tables(store, FIGURES_DIR, rerun_noise=rerun_noise, unstable=unstable)
claims = X.report.claims(store, rerun_noise=rerun_noise, unstable=unstable)
X.views.claims_frame(claims)

# %%
t1 = tables["tables"]["table_1"]
t1.display[t1.display["Method"].str.startswith("[ref]")]  # the reference rows of Table I

# %%
figures = X.views.paper_figures(ctx, FIGURES_DIR, seed=SEEDS[0])
sorted(figures)

# %%
readme = X.views.paper_readme(ctx, FIGURES_DIR, tables=tables, claims=claims, figures=figures,
                               rerun_noise=rerun_noise)
print(readme)
