"""Every size and hyper-parameter of a run, per profile, in one visible place.

Profiles (the README gives each one's measured time and disk size):

- ``smoke``: the tests. Tiny worlds, a handful of steps: every notebook runs in seconds. Numbers mean nothing.
- ``quick``: the default main job (``make reproduce``): all tables and figures at reduced size on 2 CPU cores.
- ``full``: CPU, hours: larger worlds, longer training, more seeds.
- ``paper``: GPU cluster with the real datasets (KITTI-DC, VKITTI2, VOID) at the paper's resolution and
  hyper-parameters (Sec. IV-B). Dataset roots are parameters; nothing here points to a real path.

``get_profile(name)`` returns a deep copy, so callers may change it freely; ``resolve(name, **overrides)``
applies dotted overrides (``resolve("quick", **{"train.lf.steps": 10})``).
"""

from __future__ import annotations

import copy
from typing import Any

from ..method import defaults as D

CONDITIONS = D.CONDITIONS

# Ma et al.'s training augmentation (colour jitter 0.1, horizontal flip), used by the CPU profiles: it lowered the
# target error of the quick L_f model on the kitti-like train videos (docs/decisions.md).
_AUGMENT = {"jitter": 0.1, "flip": 0.5}

# ----------------------------------------------------------------------------------------------------------
# Model sizes. ``width`` multiplies every channel count of Ma et al.'s DepthNet / monodepth2's PoseNet
# (width 1 = the paper's networks, ResNet-18 encoder of 16.0 M parameters).
# ----------------------------------------------------------------------------------------------------------
# output "residual": DepthNet corrects CoarseNet's map multiplicatively, starting from it (docs/decisions.md,
# "Competent pre-trained models"); the paper profile keeps Ma's linear output.
_MODEL_CPU = {"layers": 18, "width": 0.125, "pose_layers": 18, "pose_width": 0.125, "norm": "group",
              "output": "residual"}
#: what the quick and full profiles change in ``_MODEL_CPU`` (the smoke profile keeps width 1/8 and the paper's
#: pose scale 0.01, for speed and so that its tests stay as they are)
_MODEL_CPU_WIDER = {"width": 0.25, "pose_scale": 0.1}
#: the quick and full profiles step CoarseNet at 3x the rate of DepthNet and PoseNet: at one rate of 1e-3 the 300
#: updates under-train CoarseNet's map, and DepthNet spends its correction on that (kitti-like *train* videos, seeds
#: 0-2: final RMSE / MAE 2535 / 943 -> 2487 / 848 mm, CoarseNet's map 2789 -> 2588; void-like source 2832 -> 2709;
#: docs/decisions.md, "CoarseNet's rate"). The smoke profile keeps one rate, as it keeps width 1/8.
_LR_SCALE_CPU = {"coarse": 3.0}
_MODEL_PAPER = {"layers": 34, "width": 1.0, "pose_layers": 18, "pose_width": 1.0, "norm": "group"}


def _train(steps_lf: int, steps_meta: int, batch: int, *, alpha: float, lr: float, meta_lr: float,
           epochs_lf: int | None = None, epochs_meta: int | None = None, ckpt_every: int = 50,
           warm_start: int | None = None, curve_every: int | None = None,
           augment: dict[str, float] | None = None, inner_rule: str = D.INNER_RULE,
           inner_floor: float = D.INNER_FLOOR, budget: dict[str, int | None] | None = None,
           linear_variant: bool = True, lr_scale: dict[str, float] | None = None) -> dict[str, Any]:
    """Training hyper-parameters of the three methods (baseline L_f, BML, DML).

    ``warm_start=N``: meta-training starts from step N of the L_f run of the same cell, and the L_f run lasts
    N + ``steps_meta`` steps, so that every method makes the same number of updates (docs/decisions.md).
    None: everything from scratch (the paper profile). ``curve_every=K``: the L_f run also keeps its checkpoints
    every K steps, for the learning curve of notebook 02. ``augment``: colour jitter and flip of every method's
    training triplets (:func:`metacomp_lite.method.augment.augment_triplets`), the same for every method.
    ``inner_rule``: BML/DML's inner step (:data:`metacomp_lite.method.meta.INNER_RULES`): every profile uses "adam",
    Adam's first step at ``alpha`` = the profile's online rate gamma, linear below the ``inner_floor`` quantile of
    |g| per group, so that the inner step rehearses the online step (docs/decisions.md, "Inner update rule"); the
    paper's literal rule, SGD at 1e-7, is the variant ``"paper"`` of ``variants`` below.
    ``lr_scale``: ``{"coarse": a, ...}``, every method steps that part of the model at ``a`` times its rate
    (:func:`metacomp_lite.method.train.train`'s ``lr_scale``); None: one rate for the whole model (the paper's).
    With ``warm_start``, meta-training *continues* the L_f run's checkpoint (``init_continue``: its Adam state, its
    step count, hence the same batches and augmentation draws as L_f's steps N + 1 ... N + steps_meta), so the L_f
    row is the control of BML/DML: same warm start, optimiser state, batches and number of updates.
    ``budget``: the meta-budget variants (notebook 10's curve), ``{name: N}``: BML/DML continue the L_f run's step
    N for the rest of its steps (N = None: meta-training from scratch for all of them), against the same control;
    the L_f run keeps those checkpoints too.
    ``variants``: supplementary runs (:func:`metacomp_lite.experiments.run_spec`'s ``variant``), each a set of
    overrides of the method's hyper-parameters: ``fo`` first order, ``paper`` the paper's inner rule (BML/DML);
    ``null`` the noise-floor control (L_f continued from the meta runs' checkpoint with its weights jittered by
    1e-7, relative: docs/decisions.md, "Noise-floor control"). A variant's ``methods`` (default BML and DML) are
    the methods it applies to. ``linear_variant``: the variant ``linear`` (all three methods; a ``model`` override,
    DepthNet's linear output, Ma's): Table II's second block, whose BML/DML continue the linear L_f run
    (docs/decisions.md, "Table II's domain gap with Ma's linear output"); the paper profile has it off (its output is
    already linear).
    """
    total_lf = steps_lf + (steps_meta if warm_start else 0)
    lf = {"steps": total_lf, "epochs": epochs_lf, "batch_size": batch, "lr": lr, "ckpt_every": ckpt_every}
    keep = set([warm_start] if warm_start else []) | set(range(curve_every, total_lf + 1, curve_every)
                                                          if curve_every else [])
    keep |= {n for n in (budget or {}).values() if n}
    if keep:
        lf["keep_steps"] = sorted(keep)
    meta = {"steps": steps_meta, "epochs": epochs_meta, "batch_size": batch, "lr": meta_lr, "alpha": alpha,
            "first_order": False, "ckpt_every": ckpt_every, "init_from_lf": bool(warm_start),
            "init_step": warm_start, "init_continue": bool(warm_start), "inner_rule": inner_rule,
            "inner_floor": inner_floor}
    if augment:
        lf["augment"] = meta["augment"] = dict(augment)
    if lr_scale:  # every method steps each part at its factor of lr (meta: of beta): BML/DML continue L_f's optimiser
        lf["lr_scale"] = dict(lr_scale)
        meta["lr_scale"] = dict(lr_scale)
    variants = {"fo": {"first_order": True}, "paper": {"inner_rule": "paper", "alpha": D.META_ALPHA},
                # the noise-floor control: L_f itself, from the meta runs' start (or from scratch without a warm
                # start), its initial weights jittered by NULL_JITTER (relative); "methods": whom a variant applies to
                "null": {"methods": ["lf"], "init_jitter": D.NULL_JITTER,
                         **({"init_from_lf": True, "init_step": warm_start, "init_continue": True,
                             "steps": steps_meta, "keep_steps": []} if warm_start else {})}}
    if linear_variant:  # Table II's block with Ma's linear output: the same three methods, their own L_f warm start
        variants["linear"] = {"methods": ["lf", "bml", "dml"], "model": {"output": "linear"}}
    for name, n in (budget or {}).items():  # the meta-budget curve: another share of the same 300 updates
        variants[name] = ({"init_step": n, "steps": total_lf - n} if n else
                          {"init_from_lf": False, "init_continue": False, "init_step": None, "steps": total_lf})
    return {"lf": lf, "bml": dict(meta), "dml": dict(meta), "variants": variants}


def _online_rules(scale: float = 1.0) -> dict[str, dict[str, Any]]:
    """The simpler online-adaptation rules of supplementary table S2 (:func:`metacomp_lite.method.online.adapt_online`):
    each rule's ``mode`` (None: the adapted model's own +OA mode, lf for L_f, dml for DML), Adam rate ``lr`` (gamma),
    ``steps_per_frame`` and ``reset_ratio``. The rates were selected on the kitti-like *train* videos with the quick
    L_f model (``scripts/select_online_rules.py``; the table in docs/decisions.md, "Online adaptation rules"),
    never on the val videos; ``scale`` multiplies every rate (the paper profile: its gamma 1e-6 over the CPU's 1e-3,
    not selected there: no real data here)."""
    rules = {
        "norm": {"mode": "norm", "lr": RULE_RATES["norm"]},
        "decoder": {"mode": "decoder", "lr": RULE_RATES["decoder"]},
        "mad": {"mode": "mad", "lr": RULE_RATES["mad"]},
        "reset": {"mode": None, "lr": 1e-3, "reset_ratio": RULE_RESET_RATIO},  # at full adaptation's online.lr
        "k3": {"mode": None, "lr": RULE_RATES["k3"], "steps_per_frame": 3},
        "gamma": {"mode": None, "lr": RULE_RATES["gamma"]},
    }
    for r in rules.values():
        r["lr"] = r["lr"] * scale
    return rules


#: The selected rates (Adam's gamma) of the rules, on the kitti-like train videos with the quick L_f model
#: (docs/decisions.md, "Online adaptation rules"): ``gamma`` is full adaptation's rate selected again on that model
#: under the same protocol (the tables keep the profile's ``online.lr``, chosen before on an earlier model).
RULE_RATES = {"norm": 1e-1, "decoder": 3e-3, "mad": 3e-4, "k3": 1e-2, "gamma": 1e-2}
#: The loss-spike reset's ratio to the median loss of a video's first adapted frames, selected alike.
RULE_RESET_RATIO = 2.0
#: Supplementary table S2's cells: the first ``n_seeds`` of Table I's seeds, the targets, the adapted models.
_TABLE_S2 = {"n_seeds": 1, "targets": ["kitti", "kitti_real"], "methods": ["lf", "dml"]}


PROFILES: dict[str, dict[str, Any]] = {
    "smoke": {
        "seeds": [0],
        "workers": 1,  # processes for independent runs of the grid (experiments.train_models / evaluate_cells)
        "threads": 1,  # torch threads per run (None: torch's default); tiny runs gain nothing from more
        "model": dict(_MODEL_CPU),
        "data": {
            "vkitti2": {"height": 32, "width": 112, "scenes": 2, "frames": 6, "conditions": list(CONDITIONS),
                        "geometry": "kitti"},
            "kitti": {"height": 32, "width": 112, "videos": {"train": [6], "val": [5, 8]}},
            "void": {"height": 48, "width": 64, "sequences": {"train": [6], "test": [5]}},
            "kitti_real_downscale": 2,  # the committed 64x224 real sample read at 32x112
            "vkitti2_source_pattern": "scan",  # as quick, so that the smoke runs take its path
            "kitti_source_pattern": "mix",  # as quick
        },
        "train": _train(2, 2, 2, alpha=1e-3, lr=1e-3, meta_lr=1e-3, ckpt_every=2, warm_start=2, curve_every=2,
                        augment=_AUGMENT, budget={"share13": 3, "share100": None}),
        "curve": {"max_frames": 4},
        "online": {"lr": 1e-3, "steps_per_frame": 1, "max_frames": 6},
        "grid": {"train_densities": [0.01, 0.05], "test_densities": [0.01, 0.05], "seeds": [0]},
        "supplementary": ["fo", "null"],
        "online_rules": _online_rules(),
        "table_s2": {**_TABLE_S2, "targets": ["kitti"]},
        # Table II's second block: the same rows with DepthNet's linear output (Ma's), the block with a domain gap
        "table_2_variants": ["linear"],
    },
    "quick": {
        # seeds of Table I and the supplementary table (the meta-learning claims); "grid.seeds": Tables II-V
        "seeds": [0, 1, 2],
        "workers": 2,  # two single-threaded runs side by side use the 2 cores best (small convolutions)
        "threads": 1,
        # DepthNet at width 1/4 and PoseNet's output scale 0.1: the one recipe change that lifts DepthNet's gain over
        # its CoarseNet map at three seeds on the kitti-like *train* videos (4.6 -> 9.0 %, mean of seeds 0-2), at
        # 1.5x a step's cost (1.7x a run, two side by side; docs/decisions.md, "The factor study's seed" and
        # "The quick recipe of 2026-12-21")
        "model": {**_MODEL_CPU, **_MODEL_CPU_WIDER},
        "data": {
            # geometry "kitti": VKITTI is a virtual clone of KITTI's scenes, so the source shares the target's layout
            # and camera and differs in appearance (docs/decisions.md, "Competent pre-trained models")
            # 9 scenes: three times the source geometries of the first quick profile (measured in docs/decisions.md)
            "vkitti2": {"height": 64, "width": 224, "scenes": 9, "frames": 24, "conditions": list(CONDITIONS),
                        "geometry": "kitti"},
            # val: 4 videos, 320 frames (>= 4 videos, >= 300 frames for the claims: docs/decisions.md, "Claims decided
            # by statistics")
            "kitti": {"height": 64, "width": 224, "videos": {"train": [24, 24, 24], "val": [60, 80, 80, 100]}},
            "void": {"height": 96, "width": 128, "sequences": {"train": [40, 40], "test": [20]}},
            "kitti_real_downscale": 1,
            # the first 39 frames of each of the two real videos: the 78 real frames per evaluation of the one-video
            # sample, so the second video costs no time (docs/decisions.md, "Real KITTI: a second drive ...")
            "kitti_real_max_frames": 39,
            # the source's sparse input: the kitti-like LiDAR's rings cast on the vkitti-like ground truth instead of
            # the paper's binomial 5 % (DepthNet's gain over its CoarseNet map on the kitti-like *train* videos: 3.2 %
            # binomial, 7.3 % scan; docs/decisions.md, "The source's sensor pattern")
            "vkitti2_source_pattern": "scan",
            # Table V's kitti-like source: each frame its LiDAR or a binomial 5 % of its ground truth (a seeded coin),
            # so that the kitti-pretrained DepthNet has seen the pattern Table V's vkitti-like target has (chosen on the
            # unreported Scene02 and the kitti-like train videos: docs/decisions.md, "Why the kitti-pretrained
            # DepthNet is worse than its own input")
            "kitti_source_pattern": "mix",
        },
        # alpha = gamma = 1e-3: the "adam" inner rule takes the online step (docs/decisions.md, "Inner update rule");
        # lr = beta = 1e-3 (the paper's ratio beta = baseline lr, at the rate that trains in 300 steps).
        # 180 + 120: every method makes 300 updates; BML/DML continue L_f's step 180 (optimiser state and batches), so
        # meta-training makes 40 % of them (the paper: 10 meta epochs beside 15 baseline ones; docs/decisions.md,
        # "Meta-learning's share"); the meta-budget curve adds 13 % (step 260) and 100 % (from scratch)
        "train": _train(180, 120, 4, alpha=1e-3, lr=1e-3, meta_lr=1e-3, warm_start=180, curve_every=50,
                        augment=_AUGMENT, budget={"share13": 260, "share100": None}, lr_scale=_LR_SCALE_CPU),
        "curve": {"max_frames": 24},  # notebook 02's learning curve: frames per video scored at each kept step
        # gamma selected on the kitti-like *train* videos with the L_f model (docs/decisions.md). Re-measured with
        # the competent model (docs/decisions.md, "Competent pre-trained models"): RMSE / MAE 2661 / 1062 mm without OA;
        # 2661 / 1062, 2661 / 1061, 2661 / 1059, 2662 / 1056, 2648 / 1045 at 1e-5 / 3e-5 / 1e-4 / 3e-4 / 1e-3 (OA now
        # refines, -0.5 % RMSE, as the paper's L_f+OA: -0.6 %). The first model: 6378 without OA, 3435 at 1e-3 (OA
        # repaired it).
        "online": {"lr": 1e-3, "steps_per_frame": 1, "max_frames": None},
        # Tables II-V at one seed; Table III / IV trimmed to 2 x 2 densities (train 1 and 5 %, test 1 and 5 %: a matched
        # and a mismatched test density both ways), to pay for Table I's three seeds within 45 minutes (before:
        # the 10 % training column cost ~5 min of 48); the full profile keeps the paper's grid
        "grid": {"train_densities": [0.01, 0.05], "test_densities": [0.01, 0.05], "seeds": [0]},
        # the noise-floor control beside Table I (every seed); the first-order variants run in the full profile: their
        # 2 x 3 runs and 12 cells paid for meta-training's larger share (docs/decisions.md, "Meta-learning's share")
        "supplementary": ["null"],
        # supplementary table S2 at seed 0 only (its cost: docs/decisions.md); the three-steps-per-frame rule k3 (533 of
        # S2's 1234 cell-seconds) runs in the full profile only, to pay for the 45 minutes
        "online_rules": {k: v for k, v in _online_rules().items() if k != "k3"},
        "table_s2": dict(_TABLE_S2),
        # Table II's second block: the same rows with DepthNet's linear output (Ma's), the block with a domain gap
        "table_2_variants": ["linear"],
    },
    "full": {
        "seeds": [0, 1, 2],
        "workers": 2,
        "threads": 1,
        "model": {**_MODEL_CPU, **_MODEL_CPU_WIDER, "pose_width": 0.25},
        "data": {
            "vkitti2": {"height": 64, "width": 224, "scenes": 15, "frames": 80, "conditions": list(CONDITIONS),
                        "geometry": "kitti"},
            "kitti": {"height": 64, "width": 224, "videos": {"train": [80] * 5, "val": [66, 40, 120, 200]}},
            "void": {"height": 96, "width": 128, "sequences": {"train": [100] * 4, "test": [60, 60]}},
            "kitti_real_downscale": 1,
            "vkitti2_source_pattern": "scan",  # as quick (docs/decisions.md, "The source's sensor pattern")
            "kitti_source_pattern": "mix",  # as quick
        },
        "train": _train(2100, 1400, 4, alpha=1e-3, lr=1e-3, meta_lr=1e-3, ckpt_every=200, warm_start=2100,
                        curve_every=500, augment=_AUGMENT, budget={"share13": 3045, "share100": None},
                        lr_scale=_LR_SCALE_CPU),
        "curve": {"max_frames": 40},
        "online": {"lr": 1e-3, "steps_per_frame": 1, "max_frames": None},
        "grid": {"train_densities": [0.01, 0.025, 0.05, 0.10], "test_densities": [0.01, 0.025, 0.05],
                 "seeds": [0, 1, 2]},
        "supplementary": ["fo", "paper", "null"],
        "online_rules": _online_rules(),
        "table_s2": {**_TABLE_S2, "n_seeds": 3},
        # Table II's second block: the same rows with DepthNet's linear output (Ma's), the block with a domain gap
        "table_2_variants": ["linear"],
    },
    "paper": {
        "seeds": [0, 1, 2],
        "workers": 1,  # one GPU per process; use torchrun for several (docs/distributed.md)
        "threads": None,
        "model": dict(_MODEL_PAPER),
        # Real dataset roots are given as parameters; the crop is KITTI-DC's 352x1216 bottom crop.
        "data": {"crop": [352, 1216], "kitti_real_downscale": 1},
        # the "adam" inner rule at the paper's online rate gamma = 1e-6; the literal SGD at 1e-7 is variant "paper"
        "train": _train(0, 0, 8, alpha=D.ONLINE_LR, lr=D.BASELINE_LR, meta_lr=D.META_BETA,
                        epochs_lf=D.BASELINE_EPOCHS, epochs_meta=D.META_EPOCHS, ckpt_every=2000, linear_variant=False),
        "curve": {"max_frames": 100},
        "online": {"lr": D.ONLINE_LR, "steps_per_frame": 1, "max_frames": None},
        "grid": {"train_densities": [0.01, 0.025, 0.05, 0.10], "test_densities": [0.01, 0.025, 0.05],
                 "seeds": [0, 1, 2]},
        "supplementary": ["fo", "paper", "null"],
        "online_rules": _online_rules(D.ONLINE_LR / 1e-3),
        "table_s2": {**_TABLE_S2, "n_seeds": 3},
    },
}


def profile_names() -> list[str]:
    """The names of the defined profiles."""
    return list(PROFILES)


def get_profile(name: str) -> dict[str, Any]:
    """A deep copy of profile ``name`` (``smoke``, ``quick``, ``full`` or ``paper``)."""
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; expected one of {profile_names()}")
    prof = copy.deepcopy(PROFILES[name])
    prof["name"] = name
    return prof


def resolve(name: str, **overrides: Any) -> dict[str, Any]:
    """Profile ``name`` with dotted-key overrides applied, e.g. ``resolve("quick", **{"train.lf.steps": 5})``."""
    prof = get_profile(name)
    for key, value in overrides.items():
        node = prof
        parts = key.split(".")
        for part in parts[:-1]:
            if part not in node or not isinstance(node[part], dict):
                raise KeyError(f"override {key!r}: {part!r} is not a section of profile {name!r}")
            node = node[part]
        node[parts[-1]] = value
    return prof
