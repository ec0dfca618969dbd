"""The experiment grid: cached training runs, cached evaluations and the tidy result store.

Every training run and every evaluation *cell* — (method, CoarseNet or not, online adaptation or not,
source, training density, target, test density, condition, seed) — is keyed by a hash of its resolved
configuration. Training runs live in ``OUT/runs/<name>-<hash>/`` and are resumed or skipped by
:func:`metacomp_lite.train.train`; evaluations append one row each to the result store
``OUT/store/results.csv`` with their per-frame table in ``OUT/store/frames/<key>.csv``. Re-running a
notebook therefore skips every finished cell, and a killed run continues where it stopped.

Paper -> here: VKITTI -> the vkitti-like world (``vkitti2``), KITTI -> the kitti-like world (``kitti``) and the
real KITTI frames (``kitti_real``), VOID -> the void-like world (``void``). Passing a real dataset root in
``roots`` replaces its stand-in with unchanged code.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from . import atomic
from .data import load_sequences
from .online import evaluate
from .profiles import get_profile
from .train import load_trained, train
from .utils import config_hash

REPO_ROOT = Path(__file__).resolve().parents[1]
REAL_KITTI_SAMPLE = REPO_ROOT / "data" / "kitti_snippet"

STORE_COLUMNS = ["key", "profile", "label", "method", "use_coarse", "oa", "source", "train_density", "target",
                 "test_density", "condition", "seed", "mae", "rmse", "imae", "irmse", "n_videos", "n_frames",
                 "skipped", "per_video", "frames_csv", "run_dir", "seconds"]
#: ``per_video``: JSON {video: {mae, rmse, imae, irmse}} of the cell (the units of the claims' paired bootstrap,
#: :mod:`metacomp_lite.claims`).


#: Row-name suffixes of the supplementary variants (profile ``train.variants``): ``BML-FO``, ``DML-SGD+OA`` ...
VARIANT_TAGS = {"fo": "FO", "paper": "SGD"}


def row_label(method: str, use_coarse: bool, oa: bool, variant: str = "") -> str:
    """The paper's row name: ``L_f``, ``BML``, ``DML``, with ``(-)`` without CoarseNet and ``+OA``; a supplementary
    variant adds its tag (``DML-FO+OA``: first order; ``-SGD``: the paper's inner rule)."""
    name = {"lf": "L_f", "bml": "BML", "dml": "DML"}[method]
    tag = f"-{VARIANT_TAGS.get(variant, variant)}" if variant else ""
    return name + tag + ("" if use_coarse else "(-)") + ("+OA" if oa else "")


#: Reference rows that need no model (metacomp_lite.references): their store rows have source ``"none"``.
FILL_REFERENCES = ("nearest", "classical")
REFERENCE_SOURCE = "none"


def reference_label(method: str, oa: bool = False) -> str:
    """The row name of a model's CoarseNet map scored alone: ``CoarseNet only (L_f)`` (``+OA`` after adaptation)."""
    return f"CoarseNet only ({row_label(method, True, False)})" + ("+OA" if oa else "")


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
        opts = {"sparse_density": train_density if train_density is not None else 0.05}
    elif source == "void":
        opts = {"split": "train"}
    elif source == "kitti":
        opts = {"split": "train"}
    else:
        raise ValueError(f"unknown source {source!r}; expected vkitti2, void or kitti")
    if source != "vkitti2" and train_density is not None:
        opts["resample_density"] = train_density
    return {"kind": source, "root": str(ctx.roots[source]), "options": {**opts, **_common_options(ctx, source)}}


def curve_sets(ctx: Context, *, max_frames: int | None = None) -> dict[str, tuple[list[Any], str]]:
    """The evaluation sets of the learning curve (notebook 02): *training* data only, never the reported videos.

    ``source``: the first vkitti-like scene under ``clone`` at the training density (5 %), a scene the models
    train on; ``target (train videos)``: the kitti-like train split (its LiDAR input), which no table reports.
    Returns ``{name: (sequences, preset)}`` for :func:`metacomp_lite.curves.learning_curve`.
    """
    src = source_spec(ctx, "vkitti2", 0.05)
    require_data(ctx, [src["root"], ctx.roots["kitti"]])
    src_seqs = load_sequences(src["kind"], src["root"], **{**src["options"], "conditions": ["clone"]})[:1]
    tgt_opts = {**target_spec(ctx, "kitti")[0]["options"], "split": "train"}
    tgt_seqs = load_sequences("kitti", ctx.roots["kitti"], **tgt_opts)
    return {"source": (src_seqs, "vkitti2"), "target (train videos)": (tgt_seqs, "kitti")}


def target_spec(ctx: Context, target: str, *, test_density: float | None = None,
                condition: str | None = None) -> tuple[dict[str, Any], str]:
    """(data spec, evaluation preset) of a target: ``kitti``, ``kitti_real`` or ``vkitti2`` (Scene01, condition)."""
    if target == "kitti":
        kind, opts, preset = "kitti", {"split": "val"}, "kitti"
    elif target == "kitti_real":
        kind, preset = "kitti", "kitti"
        # The real sample's every-2nd-ring input covers ~30 % of its 64x224 pixels; it is thinned to the paper's
        # 5 % (KITTI's LiDAR density at full resolution) unless a test density is asked for (docs/decisions.md).
        opts = {"split": "val", "resample_density": ctx.profile["data"].get("kitti_real_density", 0.05)}
        f = int(ctx.profile["data"].get("kitti_real_downscale", 1))
        if f > 1:
            opts["downscale"] = f
    elif target == "vkitti2":
        kind, preset = "vkitti2", "vkitti2"
        opts = {"scenes": [ctx.profile["data"].get("appearance_scene", "Scene01")],
                "conditions": [condition or "clone"], "sparse_density": 0.05}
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
             train_density: float | None = 0.05, seed: int = 0, variant: str = "") -> dict[str, Any]:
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
    warm = hp.pop("init_from_lf", False) and method != "lf"
    init_step = hp.pop("init_step", None)
    if hp.get("inner_rule", "paper") == "paper":  # the default stays out of the key: old run hashes unchanged
        hp.pop("inner_rule", None)
    data = source_spec(ctx, source, train_density)
    model_config = {**ctx.profile["model"], "use_coarse": use_coarse}
    init = (run_spec(ctx, method="lf", use_coarse=use_coarse, source=source, train_density=train_density, seed=seed)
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


def variant_overrides(profile: dict[str, Any], method: str, variant: str) -> dict[str, Any]:
    """The hyper-parameter overrides of supplementary variant ``variant`` ("" = none) of BML/DML."""
    if not variant:
        return {}
    variants = profile["train"].get("variants", {})
    if method == "lf" or variant not in variants:
        raise ValueError(f"variant {variant!r} of {method!r}: the profile's train.variants are {sorted(variants)} "
                         "(for bml / dml)")
    return dict(variants[variant])


def warm_start_step(profile: dict[str, Any], method: str) -> int | None | bool:
    """False when ``method`` trains from scratch under ``profile``; else the step of the L_f run it starts from
    (None: the L_f run's final weights)."""
    hp = profile["train"][method]
    if method == "lf" or not hp.get("init_from_lf", False):
        return False
    return hp.get("init_step")


def train_arguments(profile: str | dict[str, Any], *, method: str, data: dict[str, Any], out_dir: str | os.PathLike,
                    use_coarse: bool = True, seed: int = 0, device: str = "auto",
                    lf_run: str | os.PathLike | None = None, warm_start: bool = True,
                    variant: str = "") -> dict[str, Any]:
    """The keywords of :func:`metacomp_lite.train.train` for one run: the one resolver from (profile, method, data,
    seed) to a training run, shared by the grid (:func:`run_spec`, hence the notebooks) and ``metacomp train``.

    ``lf_run``: the L_f run (same profile, data, CoarseNet and seed) that meta-training warm-starts from when the
    profile says ``init_from_lf`` (:func:`warm_start_step`; its ``checkpoints/step-N`` is kept by its
    ``keep_steps``; with ``init_continue`` the run continues that checkpoint's optimiser state and step count);
    required then, ignored otherwise. ``warm_start=False``: meta-training from scratch whatever the
    profile says (``metacomp train --from-scratch``). ``variant``: :func:`variant_overrides`.
    """
    prof = get_profile(profile) if isinstance(profile, str) else profile
    hp = {**prof["train"][method], **variant_overrides(prof, method, variant)}
    warm = warm_start_step(prof, method) if warm_start else False
    init_from = None
    if warm is not False:
        if lf_run is None:
            raise ValueError(f"profile {prof.get('name', '?')!r}: {method} starts from the L_f run (init_from_lf); "
                             "pass lf_run=its folder")
        init_from = (str(Path(lf_run) / "checkpoints" / f"step-{int(warm):07d}") if warm else str(lf_run))
    return dict(method=method, data=data, out_dir=str(out_dir),
                model_config={**prof["model"], "use_coarse": use_coarse},
                steps=hp.get("steps") or None, epochs=hp.get("epochs"), batch_size=hp["batch_size"], lr=hp["lr"],
                alpha=hp.get("alpha", 0.0), first_order=hp.get("first_order", False), seed=seed, device=device,
                ckpt_every=hp.get("ckpt_every", 50), keep_steps=tuple(hp.get("keep_steps", ())), init_from=init_from,
                **({"augment": dict(hp["augment"])} if hp.get("augment") else {}),
                **({"inner_rule": hp["inner_rule"]} if hp.get("inner_rule", "paper") != "paper" else {}),
                **({"inner_floor": float(hp["inner_floor"])} if hp.get("inner_rule") == "adam" and "inner_floor" in hp
                   else {}),
                **({"init_continue": True} if (warm not in (False, None) and hp.get("init_continue")) else {}))


def _portable(ctx: Context, data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with its root relative to the results folder or the repository, for keys that survive a move."""
    root = Path(data["root"]).resolve()
    for base, tag in ((ctx.out.resolve(), "<out>"), (REPO_ROOT, "<repo>")):
        if root == base or base in root.parents:
            return {**data, "root": f"{tag}/{root.relative_to(base).as_posix()}"}
    return data


def _is_done(out_dir: str) -> bool:
    return (Path(out_dir) / "final.json").exists()


def _train_job(kwargs: dict[str, Any], threads: int | None) -> str:
    """One training run (in this process or a worker); returns its folder."""
    import torch  # noqa: PLC0415

    if threads:
        torch.set_num_threads(threads)
    return str(train(progress=False, **kwargs))


def _train_jobs(specs: list[dict[str, Any]]) -> dict[str, tuple[dict[str, Any], str | None]]:
    """Unfinished runs of ``specs`` (and the unfinished L_f runs they start from): {out_dir: (kwargs, dependency)}."""
    jobs: dict[str, tuple[dict[str, Any], str | None]] = {}
    for spec in specs:
        init = spec["init"]
        if init is not None and not _is_done(init["out_dir"]):
            jobs[init["out_dir"]] = (init["kwargs"], None)
        if not _is_done(spec["out_dir"]):
            dep = init["out_dir"] if init is not None and init["out_dir"] in jobs else None
            jobs[spec["out_dir"]] = (spec["kwargs"], dep)
    return jobs


def train_models(ctx: Context, specs: list[dict[str, Any]]) -> list[Path]:
    """Train every run of ``specs`` that is not finished (and the L_f runs they start from).

    With ``profile["workers"] > 1`` the runs go to a pool of worker processes with ``profile["threads"]`` torch
    threads each (small CPU convolutions scale badly with threads: two single-threaded runs side by side beat one
    two-threaded run); a meta-run starts as soon as the L_f run it warm-starts from is done. Runs are
    independent and deterministic, so the result does not depend on the number of workers.
    """
    _schedule(ctx, _train_jobs(specs), {})
    return [Path(s["out_dir"]) for s in specs]


def train_named(ctx: Context, named: dict[str, dict[str, Any]]) -> dict[str, Path]:
    """Train several grid models side by side: {label: run_spec keywords} -> {label: run folder}."""
    specs = {label: run_spec(ctx, **kw) for label, kw in named.items()}
    train_models(ctx, list(specs.values()))
    return {label: Path(spec["out_dir"]) for label, spec in specs.items()}


def train_model(ctx: Context, *, method: str, use_coarse: bool = True, source: str = "vkitti2",
                train_density: float | None = 0.05, seed: int = 0) -> Path:
    """Train (or find finished, or resume) one model of the grid; returns its run folder."""
    spec = run_spec(ctx, method=method, use_coarse=use_coarse, source=source, train_density=train_density, seed=seed)
    return train_models(ctx, [spec])[0]


_POOLS: dict[int, Any] = {}


def _pool(workers: int) -> Any:
    """A pool of ``workers`` spawned processes, kept for the life of this process (one torch import each)."""
    if workers not in _POOLS:
        import atexit  # noqa: PLC0415
        import multiprocessing as mp  # noqa: PLC0415
        from concurrent.futures import ProcessPoolExecutor  # noqa: PLC0415

        _POOLS[workers] = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))
        atexit.register(_POOLS[workers].shutdown, wait=False, cancel_futures=True)
    return _POOLS[workers]


def _schedule(ctx: Context, train_jobs: dict[str, tuple[dict[str, Any], str | None]],
              eval_jobs: dict[str, tuple[dict[str, Any], str]]) -> dict[str, dict[str, Any]]:
    """Run training jobs {out_dir: (kwargs, dependency)} and evaluation jobs {key: (cell, run out_dir)}.

    A job starts once the training run it depends on is finished. Returns {key: store row} of the evaluations.
    With one worker everything runs in this process, in dependency order.
    """
    threads = ctx.profile.get("threads")
    total = len(train_jobs) + len(eval_jobs)
    if total == 0:
        return {}
    try:
        return _run_jobs(ctx, train_jobs, eval_jobs, threads, total)
    except FileNotFoundError as err:  # a generated world that is not there yet: say how to make it
        require_data(ctx, [kw["data"]["root"] for kw, _ in train_jobs.values() if isinstance(kw.get("data"), dict)]
                     + [cell["data"]["root"] for cell, _ in eval_jobs.values()], cause=err)
        raise


def _run_jobs(ctx: Context, train_jobs: dict[str, tuple[dict[str, Any], str | None]],
              eval_jobs: dict[str, tuple[dict[str, Any], str]], threads: int | None, total: int
              ) -> dict[str, dict[str, Any]]:
    from tqdm.auto import tqdm  # noqa: PLC0415

    bar = tqdm(total=total, desc=f"{len(train_jobs)} training run(s), {len(eval_jobs)} evaluation(s)",
               disable=not ctx.progress, leave=False)
    rows: dict[str, dict[str, Any]] = {}
    workers = min(int(ctx.profile.get("workers", 1)), total)
    try:
        if workers <= 1:
            order = sorted(train_jobs, key=lambda k: train_jobs[k][1] is not None)  # L_f runs before meta-runs
            for out_dir in order:
                _train_job(train_jobs[out_dir][0], threads)
                bar.update(1)
            for key, (cell, _) in eval_jobs.items():
                rows[key] = _eval_job(cell, str(ctx.out), ctx.device, threads)
                bar.update(1)
            return rows
        from concurrent.futures import FIRST_COMPLETED, wait  # noqa: PLC0415

        pool = _pool(workers)
        waiting_train, waiting_eval = dict(train_jobs), dict(eval_jobs)
        running: dict[Any, tuple[str, str]] = {}

        def pending(run: str | None) -> bool:
            return run is not None and (run in waiting_train or ("train", run) in running.values())

        def submit_ready() -> None:
            for out_dir, (kwargs, dep) in list(waiting_train.items()):
                if not pending(dep):
                    running[pool.submit(_train_job, kwargs, threads)] = ("train", out_dir)
                    del waiting_train[out_dir]
            for key, (cell, run) in list(waiting_eval.items()):
                if not pending(run):
                    running[pool.submit(_eval_job, cell, str(ctx.out), ctx.device, threads)] = ("eval", key)
                    del waiting_eval[key]

        submit_ready()
        while running:
            done, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for fut in done:
                kind, name = running.pop(fut)
                result = fut.result()  # re-raises a worker's error; finished runs and cells stay cached
                if kind == "eval":
                    rows[name] = result
                bar.update(1)
            submit_ready()
        return rows
    finally:
        bar.close()


# ------------------------------------------------------------------------------------------- store

def profile_name(ctx: Context) -> str:
    """The name of the context's profile (``""`` for a resolved profile dict without one)."""
    return str(ctx.profile.get("name") or "")


def read_store(ctx_or_path: Context | str | os.PathLike) -> pd.DataFrame:
    """The result store as a DataFrame (empty, with the store's columns, when nothing ran yet).

    Every row carries the ``profile`` it was evaluated under. A store written before that column existed (or a row
    with it empty) is read as belonging to the reading context's profile (``ctx.profile["name"]``) when a
    :class:`Context` is given, and with ``profile`` ``""`` (unknown, compatible with any profile) when only a path
    is given.
    """
    path = ctx_or_path.store_path if isinstance(ctx_or_path, Context) else Path(ctx_or_path)
    if not path.exists():
        return pd.DataFrame(columns=STORE_COLUMNS)
    df = pd.read_csv(path, keep_default_na=True)
    if "per_video" not in df.columns:  # a store written before the column existed: no per-video units
        df["per_video"] = ""
    fill = profile_name(ctx_or_path) if isinstance(ctx_or_path, Context) else ""
    if "profile" not in df.columns:
        df.insert(1 if "key" in df.columns else 0, "profile", fill)
    else:
        prof = df["profile"].astype(object)
        df["profile"] = prof.where(prof.notna() & (prof.astype(str).str.strip() != ""), fill).astype(str)
    return df


def _check_store_profile(ctx: Context, df: pd.DataFrame) -> None:
    """Refuse to put rows of the context's profile into a store that holds rows of another profile."""
    mine = profile_name(ctx)
    if "profile" not in df.columns or not mine:
        return
    others = sorted({str(p) for p in df["profile"].dropna() if str(p).strip() and str(p) != mine})
    if others:
        raise ValueError(f"result store {ctx.store_path} holds rows of profile(s) {others}; refusing to write rows "
                         f"of profile {mine!r} into it (a store belongs to one profile: use out_dir=None, i.e. "
                         f"results/{mine}, or another out_dir)")


def _write_store(ctx: Context, df: pd.DataFrame) -> None:
    _check_store_profile(ctx, df)
    ctx.store_path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(ctx.store_path, df[STORE_COLUMNS].to_csv(index=False))


def cell_spec(ctx: Context, *, method: str, use_coarse: bool = True, oa: bool, source: str = "vkitti2",
              train_density: float | None = 0.05, target: str = "kitti", test_density: float | None = None,
              condition: str | None = None, seed: int = 0, keep_frames: tuple[int, ...] = (),
              output: str = "depth", variant: str = "") -> dict[str, Any]:
    """The resolved evaluation of one table cell: its training run, target data, mode and store key.

    ``output="coarse"`` scores the CoarseNet map of the same run instead of the final depth (the ``CoarseNet only``
    reference rows, label :func:`reference_label`); ``method`` ``nearest`` / ``classical`` is a reference fill
    that needs no run (:func:`reference_spec`).
    """
    if method in FILL_REFERENCES:
        return reference_spec(ctx, method=method, target=target, test_density=test_density, condition=condition,
                              keep_frames=keep_frames)
    if output not in ("depth", "coarse"):
        raise ValueError(f"output must be 'depth' or 'coarse', got {output!r}")
    if output == "coarse" and not use_coarse:
        raise ValueError("output 'coarse' scores CoarseNet's map: the cell needs use_coarse=True")
    if source != "vkitti2":
        train_density = None
    run = run_spec(ctx, method=method, use_coarse=use_coarse, source=source, train_density=train_density, seed=seed,
                   variant=variant)
    data, preset = target_spec(ctx, target, test_density=test_density, condition=condition)
    online = dict(ctx.profile["online"])
    mode = method if oa else "none"
    what = {"run": Path(run["out_dir"]).name, "data": _portable(ctx, data), "preset": preset, "mode": mode,
            "online": online}
    if output != "depth":  # the final-depth cells keep the keys they always had
        what["output"] = output
    key = config_hash(what)
    label = reference_label(method, oa) if output == "coarse" else row_label(method, use_coarse, oa, variant)
    meta = {"key": key, "label": label, "method": method, "use_coarse": use_coarse,
            "oa": oa, "source": source, "train_density": _nan(train_density), "target": target,
            "test_density": _nan(test_density), "condition": condition or "", "seed": seed}
    return {"key": key, "run": run, "data": data, "preset": preset, "mode": mode, "online": online,
            "keep_frames": tuple(keep_frames), "row": meta, "output": output}


def reference_spec(ctx: Context, *, method: str, target: str = "kitti", test_density: float | None = None,
                   condition: str | None = None, keep_frames: tuple[int, ...] = ()) -> dict[str, Any]:
    """A reference fill (``nearest`` / ``classical``, :mod:`metacomp_lite.references`) on a target: no run.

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
            "test_density": _nan(test_density), "condition": condition or "", "seed": 0}
    return {"key": key, "run": None, "reference": method, "data": data, "preset": preset,
            "online": {"max_frames": max_frames}, "keep_frames": tuple(keep_frames), "row": meta}


def _eval_job(cell: dict[str, Any], out: str, device: str, threads: int | None) -> dict[str, Any]:
    """Run the evaluation tool for one cell (in this process or a worker); writes its per-frame table."""
    import torch  # noqa: PLC0415

    if threads:
        torch.set_num_threads(threads)
    t0 = time.perf_counter()
    data, online = cell["data"], cell["online"]
    seqs = load_sequences(data["kind"], data["root"], **data["options"])
    if cell.get("reference"):  # a fill: no model, the same frames, scoring and averaging
        from .references import evaluate_reference  # noqa: PLC0415

        res = evaluate_reference(seqs, cell["reference"], preset=cell["preset"], max_frames=online.get("max_frames"),
                                 keep_frames=cell["keep_frames"])
    else:
        model = load_trained(cell["run"]["out_dir"], device=device)
        res = evaluate(model, seqs, mode=cell["mode"], lr=online["lr"],
                       steps_per_frame=online.get("steps_per_frame", 1), preset=cell["preset"],
                       max_frames=online.get("max_frames"), device=device, keep_frames=cell["keep_frames"],
                       output=cell.get("output", "depth"))
    out_dir = Path(out)
    frames_csv = out_dir / "store" / "frames" / f"{cell['key']}.csv"
    frames_csv.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(frames_csv, res["frames"].to_csv(index=False))
    if cell["keep_frames"]:
        _save_predictions(out_dir, cell["key"], res["predictions"])
    per_video = {str(r["video"]): {m: _nan(r[m]) for m in ("mae", "rmse", "imae", "irmse")}
                 for r in res["videos"].to_dict("records")}
    return {**cell["row"], **{m: res["overall"][m] for m in ("mae", "rmse", "imae", "irmse")},
            "n_videos": len(seqs), "n_frames": int(len(res["frames"])), "skipped": res["skipped"],
            "per_video": json.dumps(per_video, sort_keys=True, allow_nan=True),
            "frames_csv": os.path.relpath(frames_csv, out_dir),
            "run_dir": os.path.relpath(cell["run"]["out_dir"], out_dir) if cell["run"] else "",
            "seconds": round(time.perf_counter() - t0, 3)}


def _cached(ctx: Context, store: pd.DataFrame, cell: dict[str, Any]) -> dict[str, Any] | None:
    hit = store[store["key"] == cell["key"]]
    if not len(hit) or not (ctx.out / "store" / "frames" / f"{cell['key']}.csv").exists():
        return None
    if cell["keep_frames"] and not (ctx.out / "store" / "predictions" / f"{cell['key']}.safetensors").exists():
        return None
    return hit.iloc[-1].to_dict()


def evaluate_cells(ctx: Context, cells: list[dict[str, Any]]) -> pd.DataFrame:
    """Evaluate many cells: train the missing models, run the missing evaluations, store the rows.

    Finished cells are read back from the store; an evaluation starts as soon as its model is trained; the store is
    written by this process only (workers return their rows), atomically once the batch is done.
    """
    specs = [cell_spec(ctx, **c) for c in cells]
    store = read_store(ctx)
    _check_store_profile(ctx, store)  # before any training: a store of another profile is refused at once
    todo = {s["key"]: s for s in specs if _cached(ctx, store, s) is None}
    rows = _schedule(ctx, _train_jobs([s["run"] for s in specs if s["run"] is not None]),
                     {key: (s, s["run"]["out_dir"] if s["run"] else None) for key, s in todo.items()})
    if rows:
        rows = {key: {**row, "profile": profile_name(ctx)} for key, row in rows.items()}
        store = read_store(ctx)
        store = pd.concat([store[~store["key"].isin(rows)], pd.DataFrame(list(rows.values()))], ignore_index=True)
        _write_store(ctx, store)
    return pd.DataFrame([_cached(ctx, store, s) for s in specs])


def evaluate_cell(ctx: Context, **cell: Any) -> dict[str, Any]:
    """One cell of a table (see :func:`cell_spec` for the keywords): train (cached), evaluate (cached), store."""
    return evaluate_cells(ctx, [cell]).iloc[0].to_dict()


def _nan(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _save_predictions(out_dir: Path, key: str, predictions: dict[str, dict[int, Any]]) -> None:
    """Kept predicted depth maps (for Fig. 4) as safetensors: name '<video>/<index>'."""
    from .checkpoint import save_weights

    flat = {f"{video}/{i}": depth for video, frames in predictions.items() for i, depth in frames.items()}
    if flat:
        save_weights(out_dir / "store" / "predictions" / f"{key}.safetensors", flat, kind="predictions")


def load_predictions(ctx: Context, key: str) -> dict[str, Any]:
    """The depth maps kept by :func:`evaluate_cell` (``keep_frames``) for store row ``key``."""
    from .checkpoint import load_weights

    return load_weights(ctx.out / "store" / "predictions" / f"{key}.safetensors", kind="predictions")


def frames_of(ctx: Context, row: dict[str, Any] | pd.Series) -> pd.DataFrame:
    """The per-frame table of one store row."""
    return pd.read_csv(ctx.out / row["frames_csv"])


# ------------------------------------------------------------------------------------------- data

def require_data(ctx: Context, roots: list[str | os.PathLike], *, cause: BaseException | None = None) -> None:
    """Raise a ``FileNotFoundError`` that says how to make the data when one of ``roots`` is a generated world of
    this context (``OUT/data/<domain>``, not replaced by a real root) that does not exist yet.

    The worlds are written by notebook 01 (``01_data_preparation``, same ``PROFILE`` and ``OUT_DIR``), by
    :func:`prepare_data`, by ``metacomp prepare synthetic --profile P --out OUT/data`` or by ``make reproduce``;
    a notebook 02-09 run alone on a fresh clone meets this error instead of a bare "dataset root not found".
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


def prepare_data(ctx: Context, *, seed: int = 0) -> dict[str, Any]:
    """Generate the procedural worlds that no real root replaces, and check every root reads.

    A world already generated for the same spec and seed (its ``manifest.json`` matches) is not rendered again.
    Returns the manifest {domain: {"root", "generated", "sequences": [{name, frames, height, width}]}} and writes
    it to ``OUT/data/manifest.json``.
    """
    from data_prep.worlds import generate_all  # noqa: PLC0415 - the renderer is only needed here

    data_dir = ctx.out / "data"
    synth = {k: v for k, v in ctx.profile["data"].items() if k in ("vkitti2", "kitti", "void")
             and ctx.roots[k] == data_dir / k}
    if synth:
        stamp = data_dir / "spec.json"
        want = {"spec": synth, "seed": seed}
        if not stamp.exists() or atomic.read_json(stamp) != want or not all((data_dir / k).exists() for k in synth):
            generate_all(data_dir, synth, seed=seed)
            atomic.write_json(stamp, want)
    manifest: dict[str, Any] = {}
    for domain in ("vkitti2", "kitti", "void", "kitti_real"):
        kind = "kitti" if domain == "kitti_real" else domain
        root = ctx.roots[domain]
        if not root.exists():
            manifest[domain] = {"root": str(root), "missing": True}
            continue
        splits = {"kitti": ["train", "val"], "void": ["train", "test"], "vkitti2": [None]}[kind]
        seqs_info = []
        for split in splits:
            opts = {"split": split} if split else {}
            try:
                seqs = load_sequences(kind, root, **opts)
            except (FileNotFoundError, ValueError):
                if domain == "kitti_real" or split == "train":
                    continue
                raise
            for s in seqs:
                first = s[0]
                seqs_info.append({"name": s.name, "split": split, "frames": len(s),
                                  "height": int(first["image"].shape[-2]), "width": int(first["image"].shape[-1])})
        manifest[domain] = {"root": str(root), "generated": domain in synth, "sequences": seqs_info}
    atomic.write_json(data_dir / "manifest.json", manifest)
    return manifest


# ------------------------------------------------------------------------------------------- tables

TABLE1_ROWS = [("lf", False, False), ("lf", False, True), ("bml", False, False), ("bml", False, True),
               ("lf", True, False), ("lf", True, True), ("bml", True, False), ("bml", True, True),
               ("dml", True, False), ("dml", True, True)]
METHOD_ROWS = [("lf", True, False), ("lf", True, True), ("bml", True, False), ("bml", True, True),
               ("dml", True, False), ("dml", True, True)]
FIG4_LABELS = ("L_f", "L_f+OA", "BML+OA", "DML+OA")


def _seeds(ctx: Context, seeds: list[int] | None) -> list[int]:
    """The seeds of Table I and the supplementary table: the profile's ``seeds`` unless given."""
    return list(seeds if seeds is not None else ctx.seeds)


def _grid_seeds(ctx: Context, seeds: list[int] | None) -> list[int]:
    """The seeds of Tables II-V: the profile's ``grid.seeds`` (default: its ``seeds``) unless given."""
    return list(seeds if seeds is not None else ctx.grid_seeds)


def reference_cells(*, seeds: list[int], targets: tuple[str, ...] = ("kitti",), source: str = "vkitti2",
                    train_density: float | None = 0.05, test_density: float | None = None,
                    conditions: tuple[str | None, ...] = (None,)) -> list[dict[str, Any]]:
    """The reference rows of a table (issue 12): ``nearest`` and ``classical`` on each target (and condition), and
    ``CoarseNet only`` of the L_f, BML and DML models of the table's cells (every seed), without OA."""
    cells: list[dict[str, Any]] = []
    for target in targets:
        for cond in conditions:
            cells += [dict(method=m, oa=False, target=target, test_density=test_density, condition=cond)
                      for m in FILL_REFERENCES]
            cells += [dict(method=m, use_coarse=True, oa=False, source=source, train_density=train_density,
                           target=target, test_density=test_density, condition=cond, seed=seed, output="coarse")
                      for seed in seeds for m in ("lf", "bml", "dml")]
    return cells


def cells_table_1(ctx: Context, *, seeds: list[int] | None = None,
                  targets: tuple[str, ...] = ("kitti", "kitti_real"), keep_frames: tuple[int, ...] = (1, 5, 9),
                  references: bool = True) -> list[dict[str, Any]]:
    """Table I: ten rows (a)-(j), source vkitti2 at 5 %, on the kitti-like videos and the real KITTI frames.

    The first seed keeps the predicted depth of ``keep_frames`` for Fig. 4's four rows. With ``references``, the
    reference rows of :func:`reference_cells` follow.
    """
    seeds = _seeds(ctx, seeds)
    cells = []
    for seed in seeds:
        for target in targets:
            if target == "kitti_real" and not ctx.roots["kitti_real"].exists():
                continue
            for method, use_coarse, oa in TABLE1_ROWS:
                keep = keep_frames if (seed == seeds[0] and target == "kitti"
                                       and row_label(method, use_coarse, oa) in FIG4_LABELS) else ()
                cells.append(dict(method=method, use_coarse=use_coarse, oa=oa, source="vkitti2", train_density=0.05,
                                  target=target, seed=seed, keep_frames=keep))
    if references:
        present = tuple(t for t in targets if t != "kitti_real" or ctx.roots["kitti_real"].exists())
        cells += reference_cells(seeds=seeds, targets=present)
    return cells


def cells_table_2(ctx: Context, *, seeds: list[int] | None = None, references: bool = True) -> list[dict[str, Any]]:
    """Table II: models pre-trained on the void-like world, adapted on the kitti-like videos (and, with
    ``references``, the reference rows of :func:`reference_cells`)."""
    cells = [dict(method=m, use_coarse=c, oa=oa, source="void", train_density=None, target="kitti", seed=seed)
             for seed in _grid_seeds(ctx, seeds) for m, c, oa in METHOD_ROWS]
    if references:
        cells += reference_cells(seeds=_grid_seeds(ctx, seeds), source="void", train_density=None)
    return cells


def cells_table_3(ctx: Context, *, seeds: list[int] | None = None) -> list[dict[str, Any]]:
    """Table III: training density x test density x {L_f, L_f+OA, BML(+OA), DML(+OA)} (no-OA cells for the (*))."""
    g = ctx.profile["grid"]
    return [dict(method=m, use_coarse=True, oa=oa, source="vkitti2", train_density=tr, target="kitti",
                 test_density=te, seed=seed)
            for seed in _grid_seeds(ctx, seeds) for tr in g["train_densities"] for te in g["test_densities"]
            for m, _, oa in METHOD_ROWS]


def cells_table_4(ctx: Context, *, seeds: list[int] | None = None) -> list[dict[str, Any]]:
    """Table IV: no CoarseNet, training density varies, test density 5 %."""
    g = ctx.profile["grid"]
    return [dict(method=m, use_coarse=False, oa=oa, source="vkitti2", train_density=tr, target="kitti",
                 test_density=0.05, seed=seed)
            for seed in _grid_seeds(ctx, seeds) for tr in g["train_densities"]
            for m, oa in (("lf", False), ("lf", True), ("bml", False), ("bml", True))]


def cells_table_5(ctx: Context, *, seeds: list[int] | None = None,
                  conditions: tuple[str, ...] = ("clone", "fog", "morning", "overcast", "rain", "sunset"),
                  references: bool = True) -> list[dict[str, Any]]:
    """Table V: models pre-trained on the kitti-like train split, adapted on vkitti-like Scene01 per condition (and,
    with ``references``, the reference rows of :func:`reference_cells` per condition)."""
    cells = [dict(method=m, use_coarse=True, oa=oa, source="kitti", train_density=None, target="vkitti2",
                  test_density=0.05, condition=cond, seed=seed)
             for seed in _grid_seeds(ctx, seeds) for cond in conditions for m, _, oa in METHOD_ROWS]
    if references:
        cells += reference_cells(seeds=_grid_seeds(ctx, seeds), targets=("vkitti2",), source="kitti", train_density=None,
                                 test_density=0.05, conditions=tuple(conditions))
    return cells


def cells_supplementary(ctx: Context, *, seeds: list[int] | None = None,
                        variants: list[str] | None = None) -> list[dict[str, Any]]:
    """The supplementary table (issue 13 item 3): the profile's ``supplementary`` variants of BML and DML (``fo``:
    first order; ``paper``: the paper's SGD inner step at 1e-7), with and without OA, in Table I's setting (source
    vkitti2 at 5 %, the kitti-like videos), every seed of Table I; the L_f, BML and DML rows are Table I's cells."""
    names = list(variants if variants is not None else ctx.profile.get("supplementary", []))
    return [dict(method=m, use_coarse=True, oa=oa, source="vkitti2", train_density=0.05, target="kitti", seed=seed,
                 variant=v)
            for seed in _seeds(ctx, seeds) for v in names for m in ("bml", "dml") for oa in (False, True)]


def run_supplementary(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate every cell of the supplementary table; see :func:`cells_supplementary`."""
    return evaluate_cells(ctx, cells_supplementary(ctx, **kw))


def run_table_1(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate (training what is missing) every cell of Table I; see :func:`cells_table_1`."""
    return evaluate_cells(ctx, cells_table_1(ctx, **kw))


def run_table_2(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate every cell of Table II; see :func:`cells_table_2`."""
    return evaluate_cells(ctx, cells_table_2(ctx, **kw))


def run_table_3(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate every cell of Table III; see :func:`cells_table_3`."""
    return evaluate_cells(ctx, cells_table_3(ctx, **kw))


def run_table_4(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate every cell of Table IV; see :func:`cells_table_4`."""
    return evaluate_cells(ctx, cells_table_4(ctx, **kw))


def run_table_5(ctx: Context, **kw: Any) -> pd.DataFrame:
    """Evaluate every cell of Table V; see :func:`cells_table_5`."""
    return evaluate_cells(ctx, cells_table_5(ctx, **kw))
