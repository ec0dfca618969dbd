"""Run specs and their hashing: the context of a profile run and the resolved, keyed specs of its cells.

Every training run and every evaluation *cell* — (method, CoarseNet or not, online adaptation or not,
source, training density, target, test density, condition, seed) — is keyed by a hash of its resolved
configuration (:func:`run_spec`, :func:`cell_spec`). Training runs live in ``OUT/runs/<name>-<hash>/``; the
evaluations are stored under their key in the result store (:mod:`metacomp_lite.study.result_store`), so a changed
profile never reuses a stale run or row. Densities are fractions of pixels (None = native);
:data:`defaults.TRAIN_DENSITY` is the paper's 5 %.

Paper -> here: VKITTI -> the vkitti-like world (``vkitti2``), KITTI -> the kitti-like world (``kitti``) and the
real KITTI frames (``kitti_real``), VOID -> the void-like world (``void``). Passing a real dataset root in
``roots`` replaces its stand-in with unchanged code.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..method import defaults as DEF
from ..method.defaults import TEST_DENSITY, TRAIN_DENSITY
from .profiles import get_profile
from .result_store import FILL_REFERENCES, REFERENCE_SOURCE, nan_if_none, profile_name
from ..method.utils import config_hash

REPO_ROOT = Path(__file__).resolve().parents[2]
#: the notebooks' sources (jupytext .py twins and their .ipynb without outputs)
NOTEBOOK_DIR = REPO_ROOT / "notebooks"
REAL_KITTI_SAMPLE = REPO_ROOT / "data" / "kitti_snippet"
#: The real videos of the committed sample (two KITTI raw drives of 2011_09_26 in one KITTI-DC tree; see
#: data/kitti_snippet/README.md): the kitti_real target reads both, named so that a cell's key says which.
REAL_KITTI_DRIVES = ("2011_09_26_drive_0000_sync", "2011_09_26_drive_0013_sync")


#: Row-name suffixes of the supplementary variants (profile ``train.variants``): ``BML-FO``, ``DML-SGD+OA`` ...
VARIANT_TAGS = {"fo": "FO", "paper": "SGD", "null": "NULL", "share13": "13%", "share100": "100%", "linear": "LIN"}
#: the methods a variant applies to when the profile's variant does not say (``methods``)
VARIANT_METHODS = ("bml", "dml")


def row_label(method: str, use_coarse: bool, oa: bool, variant: str = "") -> str:
    """The paper's row name: ``L_f``, ``BML``, ``DML``, with ``(-)`` without CoarseNet and ``+OA``; a supplementary
    variant adds its tag (``DML-FO+OA``: first order; ``-SGD``: the paper's inner rule)."""
    name = {"lf": "L_f", "bml": "BML", "dml": "DML"}[method]
    tag = f"-{VARIANT_TAGS.get(variant, variant)}" if variant else ""
    return name + tag + ("" if use_coarse else "(-)") + ("+OA" if oa else "")


def reference_label(method: str, oa: bool = False) -> str:
    """The row name of a model's CoarseNet map scored alone: ``CoarseNet only (L_f)`` (``+OA`` after adaptation)."""
    return f"CoarseNet only ({row_label(method, True, False)})" + ("+OA" if oa else "")


def gated_label(method: str, oa: bool = False) -> str:
    """The row name of a model's final depth under the held-out correction gate (``output="gated"``,
    :mod:`metacomp_lite.method.correction_gate`): ``L_f (gated)`` (``+OA`` after adaptation)."""
    return f"{row_label(method, True, False)} (gated)" + ("+OA" if oa else "")


def gate_options() -> dict[str, Any]:
    """The gate's settings of a ``gated`` cell (``defaults.GATE_*``), part of its key."""
    return {"share": DEF.GATE_HOLDOUT_SHARE, "alpha_max": DEF.GATE_ALPHA_MAX, "seed": DEF.GATE_SEED}


@dataclass
class Context:
    """Where a profile's data, runs and results live, and the settings every cell shares."""

    profile: dict[str, Any]
    out: Path
    roots: dict[str, Path]
    device: str = "auto"
    progress: bool = True
    seeds: list[int] | None = None  # the seeds of Table I and the supplementary table; None: the profile's
    grid_seeds: list[int] | None = None  # the seeds of Tables II-V; None: the profile's grid.seeds (or seeds)
    store_path: Path = field(init=False)

    def __post_init__(self) -> None:
        self.store_path = self.out / "store" / "results.csv"
        if self.seeds is None:
            self.seeds = list(self.profile["seeds"])
        if self.grid_seeds is None:
            self.grid_seeds = list(self.profile.get("grid", {}).get("seeds", self.profile["seeds"]))


def context(profile: str | dict[str, Any], out_dir: str | os.PathLike | None = None, *, device: str = "auto",
            roots: dict[str, str | None] | None = None, progress: bool = True, seed: int | None = None) -> Context:
    """Build the shared context of a profile run.

    Args:
        profile: a profile name (``smoke``, ``quick``, ``full``, ``paper``) or a resolved profile dict.
        out_dir: the results folder (data in ``out_dir/data``, runs in ``out_dir/runs``, store in ``out_dir/store``).
            None: ``results/<profile name>`` (relative to the working directory), so that each profile keeps its
            own store (the notebooks' ``OUT_DIR = None``).
        device: ``auto`` / ``cpu`` / ``cuda``.
        roots: dataset roots overriding the stand-ins: keys ``vkitti2``, ``kitti``, ``void``, ``kitti_real``
            (a value of None keeps the default).
        seed: the first seed: the profile's seeds shifted so that they start there (``ctx.seeds``; the profile's
            ``[0, 1, 2]`` with ``seed=5`` gives ``[5, 6, 7]``; ``ctx.grid_seeds``, the seeds of Tables II-V, are
            shifted alike). None: the profile's seeds.
    """
    prof = get_profile(profile) if isinstance(profile, str) else profile
    if out_dir is None:
        if not prof.get("name"):
            raise ValueError("context: out_dir=None means results/<profile name>, but the profile has no 'name'; "
                             "pass out_dir")
        out_dir = Path("results") / str(prof["name"])
    out = Path(out_dir)
    default = {"vkitti2": out / "data" / "vkitti2", "kitti": out / "data" / "kitti", "void": out / "data" / "void",
               "kitti_real": REAL_KITTI_SAMPLE}
    for key, value in (roots or {}).items():
        if key not in default:
            raise ValueError(f"unknown dataset root {key!r}; expected one of {sorted(default)}")
        if value is not None:
            default[key] = Path(value)
    if prof.get("threads"):  # the notebook's own work (figures, statistics) follows the profile's thread count
        import torch  # noqa: PLC0415

        torch.set_num_threads(int(prof["threads"]))
    grid = list(prof.get("grid", {}).get("seeds", prof["seeds"]))
    shift = (lambda xs: [int(seed) + s - prof["seeds"][0] for s in xs]) if seed is not None else (lambda xs: None)
    return Context(profile=prof, out=out, roots=default, device=device, progress=progress, seeds=shift(prof["seeds"]),
                   grid_seeds=shift(grid))


# ------------------------------------------------------------------------------------------- data specs

def _common_options(ctx: Context, kind: str) -> dict[str, Any]:
    crop = ctx.profile["data"].get("crop")
    return {"crop": list(crop)} if crop and kind in ("kitti", "vkitti2") else {}


def source_spec(ctx: Context, source: str, train_density: float | None) -> dict[str, Any]:
    """The training data of a source domain: ``vkitti2`` (binomial density), ``void`` or ``kitti`` (train split)."""
    if source == "vkitti2":
        opts = {"sparse_density": train_density if train_density is not None else TRAIN_DENSITY}
        # the source's sensor pattern (docs/decisions.md, "The source's sensor pattern"): the paper's binomial draw
        # unless the profile asks for the LiDAR-like scan; named in the spec only then, so the binomial runs keep
        # their keys
        pattern = ctx.profile["data"].get("vkitti2_source_pattern", "binomial")
        if pattern != "binomial":
            opts["sparse_pattern"] = pattern
    elif source == "void":
        opts = {"split": "train"}
    elif source == "kitti":
        opts = {"split": "train"}
        # Table V's kitti-like source (docs/decisions.md, "Why the kitti-pretrained DepthNet is worse than its own
        # input"): its LiDAR files as read unless the profile asks for "mix", each frame its LiDAR or a binomial draw
        # of its ground truth at the vkitti-like target's density, by a seeded coin; named only then (keys kept)
        pattern = ctx.profile["data"].get("kitti_source_pattern", "binomial")
        if pattern != "binomial":
            opts.update(sparse_pattern=pattern, sparse_density=float(ctx.profile["data"].get(
                "kitti_source_density", TEST_DENSITY)))
    else:
        raise ValueError(f"unknown source {source!r}; expected vkitti2, void or kitti")
    if source != "vkitti2" and train_density is not None:
        opts["resample_density"] = train_density
    return {"kind": source, "root": str(ctx.roots[source]), "options": {**opts, **_common_options(ctx, source)}}


def target_spec(ctx: Context, target: str, *, test_density: float | None = None,
                condition: str | None = None) -> tuple[dict[str, Any], str]:
    """(data spec, evaluation preset) of a target: ``kitti``, ``kitti_real`` or ``vkitti2`` (Scene01, condition)."""
    if target == "kitti":
        kind, opts, preset = "kitti", {"split": "val"}, "kitti"
    elif target == "kitti_real":
        kind, preset = "kitti", "kitti"
        # The real sample's every-2nd-ring input covers ~30 % of its 64x224 pixels; it is thinned to the paper's
        # 5 % (KITTI's LiDAR density at full resolution) unless a test density is asked for (docs/decisions.md).
        opts = {"split": "val", "resample_density": ctx.profile["data"].get("kitti_real_density", TEST_DENSITY)}
        if Path(ctx.roots["kitti_real"]).resolve() == REAL_KITTI_SAMPLE.resolve():
            opts["sequences"] = list(REAL_KITTI_DRIVES)  # another root: every drive of its val split
        if ctx.profile["data"].get("kitti_real_max_frames"):
            opts["max_frames"] = int(ctx.profile["data"]["kitti_real_max_frames"])
        f = int(ctx.profile["data"].get("kitti_real_downscale", 1))
        if f > 1:
            opts["downscale"] = f
    elif target == "vkitti2":
        kind, preset = "vkitti2", "vkitti2"
        opts = {"scenes": [ctx.profile["data"].get("appearance_scene", "Scene01")],
                "conditions": [condition or "clone"], "sparse_density": TEST_DENSITY}
    else:
        raise ValueError(f"unknown target {target!r}; expected kitti, kitti_real or vkitti2")
    if test_density is not None:
        if target == "vkitti2":
            opts["sparse_density"] = test_density
        else:
            opts["resample_density"] = test_density
    opts.update(_common_options(ctx, kind))
    return {"kind": kind, "root": str(ctx.roots[target]), "options": opts}, preset


# ------------------------------------------------------------------------------------------- training

def run_spec(ctx: Context, *, method: str, use_coarse: bool = True, source: str = "vkitti2",
             train_density: float | None = TRAIN_DENSITY, seed: int = 0, variant: str = "") -> dict[str, Any]:
    """The resolved training run of one grid model: ``{"out_dir", "kwargs" (of train), "init": spec or None}``.

    Meta-training (BML/DML) starts from the L_f model of the same cell when the profile says ``init_from_lf``
    (the CPU profiles; see docs/decisions.md), else from scratch (``paper``). The folder name carries a hash of
    the whole configuration, so a changed profile never reuses a stale run. ``variant`` (BML/DML only): a name of
    the profile's ``train.variants`` (``fo``: first order, ``paper``: the paper's inner rule), whose overrides apply
    to the method's hyper-parameters (the supplementary table); the warm start is the same L_f run.
    """
    if source != "vkitti2":
        train_density = None
    hp = {**ctx.profile["train"][method], **variant_overrides(ctx.profile, method, variant)}
    warm = hp.pop("init_from_lf", False) and (method != "lf" or bool(variant))
    init_step = hp.pop("init_step", None)
    if hp.get("inner_rule", "paper") == "paper":  # the default stays out of the key: old run hashes unchanged
        hp.pop("inner_rule", None)
    model_over = hp.pop("model", {})
    data = source_spec(ctx, source, train_density)
    model_config = {**ctx.profile["model"], "use_coarse": use_coarse, **model_over}
    # a variant of the model (its "model" overrides) warm-starts from the L_f run of the same model variant
    init = (run_spec(ctx, method="lf", use_coarse=use_coarse, source=source, train_density=train_density, seed=seed,
                     variant=variant if model_over and method != "lf" else "")
            if warm else None)
    init_from = None
    if init is not None:  # the L_f run's checkpoint at init_step (kept by its keep_steps), or its final weights
        init_from = (str(Path(init["out_dir"]) / "checkpoints" / f"step-{int(init_step):07d}") if init_step
                     else init["out_dir"])
    key = config_hash({"method": method, "data": _portable(ctx, data), "model": model_config, "hp": hp,
                       "seed": seed, "init_from": Path(init_from).name if init_from else None,
                       "init_run": Path(init["out_dir"]).name if init else None})
    dens = "native" if train_density is None else f"{train_density:g}"
    tag = f"{method}{'-' + variant if variant else ''}{'' if use_coarse else '-nc'}"
    out_dir = str(ctx.out / "runs" / f"{tag}_{source}_d{dens}_s{seed}-{key}")
    kwargs = train_arguments(ctx.profile, method=method, data=data, out_dir=out_dir, use_coarse=use_coarse, seed=seed,
                             device=ctx.device, lf_run=init["out_dir"] if init else None, variant=variant)
    assert kwargs["init_from"] == init_from and kwargs["model_config"] == model_config
    return {"out_dir": out_dir, "kwargs": kwargs, "init": init}


def variant_methods(profile: dict[str, Any], variant: str) -> tuple[str, ...]:
    """The methods that supplementary variant ``variant`` applies to (its ``methods``; default BML and DML)."""
    return tuple(profile["train"].get("variants", {}).get(variant, {}).get("methods", VARIANT_METHODS))


def variant_overrides(profile: dict[str, Any], method: str, variant: str) -> dict[str, Any]:
    """The hyper-parameter overrides of supplementary variant ``variant`` ("" = none) of ``method``."""
    if not variant:
        return {}
    variants = profile["train"].get("variants", {})
    if variant not in variants or method not in variant_methods(profile, variant):
        raise ValueError(f"variant {variant!r} of {method!r}: the profile's train.variants are "
                         + ", ".join(f"{v} (for {' / '.join(variant_methods(profile, v))})" for v in sorted(variants)))
    return {k: v for k, v in variants[variant].items() if k != "methods"}


def warm_start_step(profile: dict[str, Any], method: str, variant: str = "") -> int | None | bool:
    """False when ``method`` (with supplementary ``variant``) trains from scratch under ``profile``; else the step
    of the L_f run it starts from (None: the L_f run's final weights)."""
    hp = {**profile["train"][method], **variant_overrides(profile, method, variant)}
    if not hp.get("init_from_lf", False) or (method == "lf" and not variant):
        return False
    return hp.get("init_step")


def train_arguments(profile: str | dict[str, Any], *, method: str, data: dict[str, Any], out_dir: str | os.PathLike,
                    use_coarse: bool = True, seed: int = 0, device: str = "auto",
                    lf_run: str | os.PathLike | None = None, warm_start: bool = True,
                    variant: str = "") -> dict[str, Any]:
    """The keywords of :func:`metacomp_lite.method.train.train` for one run: the one resolver from (profile, method,
    data, seed) to a training run, shared by the grid (:func:`run_spec`, hence the notebooks) and ``metacomp train``.

    ``lf_run``: the L_f run (same profile, data, CoarseNet and seed) that meta-training warm-starts from when the
    profile says ``init_from_lf`` (:func:`warm_start_step`; its ``checkpoints/step-N`` is kept by its
    ``keep_steps``; with ``init_continue`` the run continues that checkpoint's optimiser state and step count);
    required then, ignored otherwise. ``warm_start=False``: meta-training from scratch whatever the
    profile says (``metacomp train --from-scratch``). ``variant``: :func:`variant_overrides`.
    """
    prof = get_profile(profile) if isinstance(profile, str) else profile
    hp = {**prof["train"][method], **variant_overrides(prof, method, variant)}
    warm = warm_start_step(prof, method, variant) if warm_start else False
    init_from = None
    if warm is not False:
        if lf_run is None:
            raise ValueError(f"profile {prof.get('name', '?')!r}: {method} starts from the L_f run (init_from_lf); "
                             "pass lf_run=its folder")
        init_from = (str(Path(lf_run) / "checkpoints" / f"step-{int(warm):07d}") if warm else str(lf_run))
    return dict(method=method, data=data, out_dir=str(out_dir),
                model_config={**prof["model"], "use_coarse": use_coarse, **hp.get("model", {})},
                steps=hp.get("steps") or None, epochs=hp.get("epochs"), batch_size=hp["batch_size"], lr=hp["lr"],
                alpha=hp.get("alpha", 0.0), first_order=hp.get("first_order", False), seed=seed, device=device,
                ckpt_every=hp.get("ckpt_every", 50), keep_steps=tuple(hp.get("keep_steps", ())), init_from=init_from,
                **({"augment": dict(hp["augment"])} if hp.get("augment") else {}),
                **({"inner_rule": hp["inner_rule"]} if hp.get("inner_rule", "paper") != "paper" else {}),
                **({"inner_floor": float(hp["inner_floor"])} if hp.get("inner_rule") == "adam" and "inner_floor" in hp
                   else {}),
                **({"init_continue": True} if (warm not in (False, None) and hp.get("init_continue")) else {}),
                **({"init_jitter": float(hp["init_jitter"])} if hp.get("init_jitter") else {}),
                **({"lr_scale": dict(hp["lr_scale"])} if hp.get("lr_scale") else {}))


def _portable(ctx: Context, data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with its root relative to the results folder or the repository, for keys that survive a move."""
    root = Path(data["root"]).resolve()
    for base, tag in ((ctx.out.resolve(), "<out>"), (REPO_ROOT, "<repo>")):
        if root == base or base in root.parents:
            return {**data, "root": f"{tag}/{root.relative_to(base).as_posix()}"}
    return data


# ------------------------------------------------------------------------------------------- evaluation cells

def online_rule(ctx: Context, rule: str) -> dict[str, Any]:
    """The profile's online-adaptation rule ``rule`` (``online_rules``: mode, lr, steps_per_frame, reset_ratio)."""
    rules = ctx.profile.get("online_rules", {})
    if rule not in rules:
        raise ValueError(f"unknown online rule {rule!r}; the profile has {sorted(rules)}")
    return dict(rules[rule])


def rule_label(method: str, use_coarse: bool, rule: str) -> str:
    """The row name of a model adapted by an online rule of supplementary table S2: ``L_f+OA norm``, ``DML+OA k3``."""
    return f"{row_label(method, use_coarse, True)} {rule}"


def cell_spec(ctx: Context, *, method: str, use_coarse: bool = True, oa: bool, source: str = "vkitti2",
              train_density: float | None = TRAIN_DENSITY, target: str = "kitti", test_density: float | None = None,
              condition: str | None = None, seed: int = 0, keep_frames: tuple[int, ...] = (),
              output: str = "depth", variant: str = "", rule: str = "") -> dict[str, Any]:
    """The resolved evaluation of one table cell: its training run, target data, mode and store key.

    ``output="coarse"`` scores the CoarseNet map of the same run instead of the final depth (the ``CoarseNet only``
    reference rows, label :func:`reference_label`), ``output="gated"`` its final depth under the held-out correction
    gate (label :func:`gated_label`; settings :func:`gate_options`); ``method`` ``nearest`` / ``classical`` is a
    reference fill that needs no run (:func:`reference_spec`). ``rule`` (with ``oa``): a name of the profile's
    ``online_rules`` (supplementary table S2), whose mode (None: the method's own +OA mode), rate, steps per frame and
    reset ratio replace the profile's online settings; label :func:`rule_label`.
    """
    if method in FILL_REFERENCES:
        return reference_spec(ctx, method=method, target=target, test_density=test_density, condition=condition,
                              keep_frames=keep_frames)
    if output not in ("depth", "coarse", "gated"):
        raise ValueError(f"output must be 'depth', 'coarse' or 'gated', got {output!r}")
    if output in ("coarse", "gated") and not use_coarse:
        raise ValueError(f"output {output!r} scores CoarseNet's map or gates DepthNet's correction of it: the cell "
                         "needs use_coarse=True")
    if source != "vkitti2":
        train_density = None
    run = run_spec(ctx, method=method, use_coarse=use_coarse, source=source, train_density=train_density, seed=seed,
                   variant=variant)
    data, preset = target_spec(ctx, target, test_density=test_density, condition=condition)
    online = dict(ctx.profile["online"])
    mode = method if oa else "none"
    if rule:
        if not oa or output != "depth" or variant:
            raise ValueError("an online rule is an adaptation of a main model's final depth: oa=True, no variant")
        r = online_rule(ctx, rule)
        mode = r.get("mode") or method
        online.update(lr=r["lr"], steps_per_frame=int(r.get("steps_per_frame", 1)))
        if r.get("reset_ratio") is not None:
            online["reset_ratio"] = r["reset_ratio"]
    what = {"run": Path(run["out_dir"]).name, "data": _portable(ctx, data), "preset": preset, "mode": mode,
            "online": online}
    if output != "depth":  # the final-depth cells keep the keys they always had
        what["output"] = output
    if output == "gated":
        what["gate"] = gate_options()
    key = config_hash(what)
    label = (reference_label(method, oa) if output == "coarse" else gated_label(method, oa) if output == "gated"
             else row_label(method, use_coarse, oa, variant))
    if rule:
        label = rule_label(method, use_coarse, rule)
    meta = {"key": key, "label": label, "method": method, "use_coarse": use_coarse,
            "oa": oa, "source": source, "train_density": nan_if_none(train_density), "target": target,
            "test_density": nan_if_none(test_density), "condition": condition or "", "seed": seed}
    return {"key": key, "run": run, "data": data, "preset": preset, "mode": mode, "online": online,
            "keep_frames": tuple(keep_frames), "row": meta, "output": output,
            **({"gate_options": what["gate"]} if output == "gated" else {})}


def reference_spec(ctx: Context, *, method: str, target: str = "kitti", test_density: float | None = None,
                   condition: str | None = None, keep_frames: tuple[int, ...] = ()) -> dict[str, Any]:
    """A reference fill (``nearest`` / ``classical``, :mod:`metacomp_lite.study.reference_fills`) on a target: no run.

    The same data, preset and frames (the profile's ``online.max_frames``) as the model cells of that target; the
    store row has source ``"none"``, no training density, seed 0 (a fill is deterministic) and label ``method``.
    """
    if method not in FILL_REFERENCES:
        raise ValueError(f"unknown reference {method!r}; expected one of {FILL_REFERENCES}")
    data, preset = target_spec(ctx, target, test_density=test_density, condition=condition)
    max_frames = ctx.profile["online"].get("max_frames")
    key = config_hash({"reference": method, "data": _portable(ctx, data), "preset": preset, "max_frames": max_frames})
    meta = {"key": key, "label": method, "method": method, "use_coarse": False, "oa": False,
            "source": REFERENCE_SOURCE, "train_density": math.nan, "target": target,
            "test_density": nan_if_none(test_density), "condition": condition or "", "seed": 0}
    return {"key": key, "run": None, "reference": method, "data": data, "preset": preset,
            "online": {"max_frames": max_frames}, "keep_frames": tuple(keep_frames), "row": meta}


# ------------------------------------------------------------------------------------------- data

def require_data(ctx: Context, roots: list[str | os.PathLike], *, cause: BaseException | None = None) -> None:
    """Raise a ``FileNotFoundError`` that says how to make the data when one of ``roots`` is a generated world of
    this context (``OUT/data/<domain>``, not replaced by a real root) that does not exist yet.

    The worlds are written by notebook 01 (``01_data_preparation``, same ``PROFILE`` and ``OUT_DIR``), by
    :func:`data_prep.prepare.prepare_data`, by ``metacomp prepare synthetic --profile P --out OUT/data`` or by
    ``make reproduce``; a notebook 02-09 run alone on a fresh clone meets this error instead of a bare "dataset root
    not found".
    ``cause``: the error this one replaces (chained).
    """
    data_dir = ctx.out / "data"
    generated = {Path(ctx.roots[k]).resolve(): k for k in ("vkitti2", "kitti", "void")
                 if Path(ctx.roots[k]) == data_dir / k}
    for root in roots:
        domain = generated.get(Path(root).resolve())
        if domain is not None and not Path(root).exists():
            name = profile_name(ctx) or "<profile>"
            raise FileNotFoundError(
                f"{root}: dataset root not found: the generated {domain} world of profile {name!r} is not there yet. "
                f"Make the data first: run notebook 01_data_preparation (PROFILE={name!r}, OUT_DIR={str(ctx.out)!r}), "
                f"or `metacomp prepare synthetic --profile {name} --out {data_dir}`, or `make reproduce "
                f"PROFILE={name} OUT={ctx.out}` (all notebooks in order); or pass a real dataset root "
                f"(roots={{{domain!r}: ...}}).") from cause


