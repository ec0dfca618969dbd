"""The process-pool scheduler of the grid: train the missing runs, evaluate the missing cells, store the rows.

Training runs are resumed or skipped by :func:`metacomp_lite.method.train.train`; an evaluation appends one row to the
result store (:mod:`metacomp_lite.study.result_store`) with its per-frame table in ``OUT/store/frames/<key>.csv``.
Re-running a notebook therefore skips every finished cell, and a killed run continues where it stopped. With
``profile["workers"] > 1`` the jobs go to a pool of spawned worker processes; the store is written by the calling
process only.

A cell whose test density thins nothing (every frame's sparse map already covers at most that fraction of its
pixels, so :func:`metacomp_lite.method.sparsify.resample_to_density` keeps every point) computes exactly what the same
cell at the native density computes; when that cell is in the batch or the store, its row is copied under the cell's
own key instead of being evaluated again (:func:`thinning_aliases`; docs/decisions.md, "Cells that thin nothing").
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import pandas as pd

from ..method import atomic
from ..method.data import load_sequences
from ..method.defaults import TRAIN_DENSITY
from ..method.evaluation_io import frames_per_second
from ..method.online import evaluate
from ..method.runs import load_trained
from ..method.sparsify import density_of
from .run_specs import Context, cell_spec, require_data, run_spec
from .result_store import (STORE_COLUMNS, check_store_profile, nan_if_none, profile_name, read_store,
                           save_predictions, store_lock, write_store)
from ..method.train import train


def _is_done(out_dir: str) -> bool:
    return (Path(out_dir) / "final.json").exists()


def _train_job(kwargs: dict[str, Any], threads: int | None) -> str:
    """One training run (in this process or a worker); returns its folder."""
    import torch  # noqa: PLC0415

    if threads:
        torch.set_num_threads(threads)
    return str(train(progress=False, **kwargs))


def _train_jobs(specs: list[dict[str, Any]], *, skip_done: bool = True) -> dict[str, tuple[dict[str, Any], str | None]]:
    """Unfinished runs of ``specs`` (and the unfinished L_f runs they start from): {out_dir: (kwargs, dependency)}.
    ``skip_done=False``: every run, finished or not (scripts/schedule_model.py replays a finished grid)."""
    def todo(out_dir: str) -> bool:
        return not (skip_done and _is_done(out_dir))

    jobs: dict[str, tuple[dict[str, Any], str | None]] = {}
    for spec in specs:
        init = spec["init"]
        if init is not None and todo(init["out_dir"]):
            jobs[init["out_dir"]] = (init["kwargs"], None)
        if todo(spec["out_dir"]):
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
                train_density: float | None = TRAIN_DENSITY, seed: int = 0) -> Path:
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


def close_pools() -> None:
    """Shut down the worker pools of this process (a later :func:`_pool` starts a new one)."""
    while _POOLS:
        _, pool = _POOLS.popitem()
        pool.shutdown(wait=True, cancel_futures=True)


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
        waiting = dispatch_order(train_jobs, eval_jobs)
        running: dict[Any, tuple[str, str]] = {}

        def pending(run: str | None) -> bool:
            return run is not None and (("train", run) in waiting or ("train", run) in running.values())

        def submit_ready() -> None:
            # at most one job per worker in flight, so that the next one is chosen when a worker frees (the
            # executor's own queue would run them first-in first-out)
            for job in list(waiting):
                if len(running) >= workers:
                    return
                kind, name = job
                if kind == "train":
                    kwargs, dep = train_jobs[name]
                    if not pending(dep):
                        running[pool.submit(_train_job, kwargs, threads)] = job
                        waiting.remove(job)
                else:
                    cell, run = eval_jobs[name]
                    if not pending(run):
                        running[pool.submit(_eval_job, cell, str(ctx.out), ctx.device, threads)] = job
                        waiting.remove(job)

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


def dispatch_order(train_jobs: dict[str, tuple[dict[str, Any], str | None]],
                   eval_jobs: dict[str, tuple[dict[str, Any], str | None]]) -> list[tuple[str, str]]:
    """The order in which a pool of workers starts the jobs of :func:`_schedule` (each once its dependency is done).

    Longest first, as far as the kind of job tells (docs/decisions.md, "The quick profile's time"): the training
    runs that other runs continue (they gate the long meta-runs), then the other training runs, then the
    evaluations that adapt (one forward and backward a frame), then those that only score. Ties keep the order
    given. Returns ``[("train", out_dir) | ("eval", key), ...]``; the order changes when a job runs, never what
    it computes (every job is deterministic on its own)."""
    gates = {dep for _, dep in train_jobs.values() if dep is not None}

    def rank(job: tuple[str, str]) -> int:
        kind, name = job
        if kind == "train":
            return 0 if name in gates else 1
        cell = eval_jobs[name][0]
        return 2 if cell.get("mode", "none") != "none" else 3

    jobs = [("train", name) for name in train_jobs] + [("eval", key) for key in eval_jobs]
    return sorted(jobs, key=rank)  # stable: ties keep their order


def _eval_job(cell: dict[str, Any], out: str, device: str, threads: int | None) -> dict[str, Any]:
    """Run the evaluation tool for one cell (in this process or a worker); writes its per-frame table."""
    import torch  # noqa: PLC0415

    if threads:
        torch.set_num_threads(threads)
    t0 = time.perf_counter()
    data, online = cell["data"], cell["online"]
    seqs = load_sequences(data["kind"], data["root"], **data["options"])
    if cell.get("reference"):  # a fill: no model, the same frames, scoring and averaging
        from .reference_fills import evaluate_reference  # noqa: PLC0415

        res = evaluate_reference(seqs, cell["reference"], preset=cell["preset"], max_frames=online.get("max_frames"),
                                 keep_frames=cell["keep_frames"])
    else:
        model = load_trained(cell["run"]["out_dir"], device=device)
        extra = {"reset_ratio": online["reset_ratio"]} if online.get("reset_ratio") is not None else {}
        if cell.get("gate_options") is not None:
            extra["gate_options"] = cell["gate_options"]
        res = evaluate(model, seqs, mode=cell["mode"], lr=online["lr"],
                       steps_per_frame=online.get("steps_per_frame", 1), preset=cell["preset"],
                       max_frames=online.get("max_frames"), device=device, keep_frames=cell["keep_frames"],
                       output=cell.get("output", "depth"), **extra)
    out_dir = Path(out)
    frames_csv = out_dir / "store" / "frames" / f"{cell['key']}.csv"
    frames_csv.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(frames_csv, res["frames"].to_csv(index=False))
    if cell["keep_frames"]:
        save_predictions(out_dir, cell["key"], res["predictions"])
    per_video = {str(r["video"]): {m: nan_if_none(r[m]) for m in ("mae", "rmse", "imae", "irmse")}
                 for r in res["videos"].to_dict("records")}
    return {**cell["row"], **{m: res["overall"][m] for m in ("mae", "rmse", "imae", "irmse")},
            "n_videos": len(seqs), "n_frames": int(len(res["frames"])), "skipped": res["skipped"],
            "per_video": json.dumps(per_video, sort_keys=True, allow_nan=True),
            "frames_csv": os.path.relpath(frames_csv, out_dir),
            "run_dir": os.path.relpath(cell["run"]["out_dir"], out_dir) if cell["run"] else "",
            "seconds": round(time.perf_counter() - t0, 3), "fps": frames_per_second(res["frames"])}


def _cached(ctx: Context, store: pd.DataFrame, cell: dict[str, Any]) -> dict[str, Any] | None:
    hit = store[store["key"] == cell["key"]]
    if not len(hit) or not (ctx.out / "store" / "frames" / f"{cell['key']}.csv").exists():
        return None
    if cell["keep_frames"] and not (ctx.out / "store" / "predictions" / f"{cell['key']}.safetensors").exists():
        return None
    return hit.iloc[-1].to_dict()


def _densest_frame(kind: str, root: str, options: dict[str, Any]) -> float:
    """The largest fraction of pixels with a sparse point over every frame of a data spec (its files as read, before
    any thinning), measured as :func:`metacomp_lite.method.sparsify.resample_to_density` measures it
    (:func:`~metacomp_lite.method.sparsify.density_of`). Read from the files at each call (:func:`thinning_aliases`
    asks once per spec and batch), so a world written again under the same root is measured again."""
    return max((float(density_of(seq.load(i, keys=("sparse",))["sparse"]).max())
                for seq in load_sequences(kind, root, **options) for i in range(len(seq))), default=0.0)


def _same_but_data(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two resolved cells differ in their data spec only (same run, preset, mode, online settings, output)."""
    def what(s: dict[str, Any]) -> tuple[Any, ...]:
        return (s["run"]["out_dir"] if s.get("run") else None, s.get("reference"), s["preset"], s.get("mode"),
                json.dumps(s["online"], sort_keys=True), s.get("output", "depth"),
                json.dumps(s.get("gate_options"), sort_keys=True))
    return what(a) == what(b)


def thinning_aliases(ctx: Context, cells: list[dict[str, Any]], specs: list[dict[str, Any]],
                     known: set[str]) -> dict[str, str]:
    """{key of a cell: key of the native-density cell whose row it may copy}, for the cells whose test density thins
    nothing.

    A cell qualifies when it asks for a test density (``test_density``) that its target applies by thinning the files'
    sparse maps (``resample_density``), keeps no predicted frames, and the same cell at the native density
    (``test_density=None``) reads the same data without any thinning, is in ``known`` (this batch or the store) and
    differs in nothing else; and every frame's map covers at most that fraction of its pixels
    (:func:`_densest_frame`). Then :func:`metacomp_lite.method.sparsify.resample_to_density` keeps each point with
    probability min(1, density / current) = 1, the model sees bit-identical inputs, and the two evaluations are the
    same computation. A target whose maps are denser (the real KITTI sample, VKITTI's ground truth) never qualifies.
    """
    out: dict[str, str] = {}
    densest: dict[str, float] = {}  # per data spec, within this call
    for cell, spec in zip(cells, specs):
        density = spec["data"]["options"].get("resample_density")
        if cell.get("test_density") is None or density is None or spec["keep_frames"]:
            continue
        native = cell_spec(ctx, **{**cell, "test_density": None})
        opts = dict(native["data"]["options"])
        if (native["key"] not in known or native["key"] == spec["key"] or "resample_density" in opts
                or native["data"]["kind"] != spec["data"]["kind"] or native["data"]["root"] != spec["data"]["root"]
                or {**opts, "resample_density": density} != spec["data"]["options"]
                or not _same_but_data(native, spec)):
            continue
        what = json.dumps(native["data"], sort_keys=True, default=str)
        if what not in densest:
            densest[what] = _densest_frame(native["data"]["kind"], str(native["data"]["root"]), opts)
        if densest[what] <= float(density):
            out[spec["key"]] = native["key"]
    return out


def _alias_row(ctx: Context, spec: dict[str, Any], source: dict[str, Any]) -> dict[str, Any]:
    """The store row of ``spec`` copied from the row ``source`` of the same computation (:func:`thinning_aliases`):
    its own key and labels, a copy of the per-frame table under its key, ``seconds`` 0 (it ran nothing)."""
    src = ctx.out / str(source["frames_csv"])
    dst = ctx.out / "store" / "frames" / f"{spec['key']}.csv"
    atomic.write_text(dst, src.read_text())
    row = {k: source[k] for k in STORE_COLUMNS if k in source}
    return {**row, **spec["row"], "frames_csv": os.path.relpath(dst, ctx.out), "seconds": 0.0}


def evaluate_cells(ctx: Context, cells: list[dict[str, Any]]) -> pd.DataFrame:
    """Evaluate many cells: train the missing models, run the missing evaluations, store the rows.

    Finished cells are read back from the store; an evaluation starts as soon as its model is trained; the store is
    written by this process only (workers return their rows), atomically once the batch is done. A cell that thins
    nothing copies the row of its native-density twin (:func:`thinning_aliases`).
    """
    specs = [cell_spec(ctx, **c) for c in cells]
    store = read_store(ctx)
    check_store_profile(ctx, store)  # before any training: a store of another profile is refused at once
    todo: dict[str, dict[str, Any]] = {}
    for s in specs:  # one job per key; two tables asking for one cell keep the union of their kept frames
        if _cached(ctx, store, s) is None:
            prev = todo.get(s["key"])
            keep = tuple(sorted(set(prev["keep_frames"]) | set(s["keep_frames"]))) if prev else s["keep_frames"]
            todo[s["key"]] = {**s, "keep_frames": keep}
    pending = [(c, s) for c, s in zip(cells, specs) if s["key"] in todo]
    stored = {k for k in store["key"].astype(str) if (ctx.out / "store" / "frames" / f"{k}.csv").exists()}
    aliases = thinning_aliases(ctx, [c for c, _ in pending], [s for _, s in pending], set(todo) | stored)
    rows = _schedule(ctx, _train_jobs([s["run"] for s in specs if s["run"] is not None]),
                     {key: (s, s["run"]["out_dir"] if s["run"] else None) for key, s in todo.items()
                      if key not in aliases})
    for alias, native in aliases.items():
        source = rows.get(native)
        if source is None:
            hit = store[store["key"] == native]
            source = hit.iloc[-1].to_dict()
        rows[alias] = _alias_row(ctx, todo[alias], source)
    if rows:
        rows = {key: {**row, "profile": profile_name(ctx)} for key, row in rows.items()}
        with store_lock(ctx):  # read, merge and write as one step: another process may be adding its rows
            store = read_store(ctx)
            store = pd.concat([store[~store["key"].isin(rows)], pd.DataFrame(list(rows.values()))],
                              ignore_index=True)
            write_store(ctx, store)
    return pd.DataFrame([_cached(ctx, store, s) for s in specs])


def evaluate_cell(ctx: Context, **cell: Any) -> dict[str, Any]:
    """One cell of a table (see :func:`cell_spec` for the keywords): train (cached), evaluate (cached), store."""
    return evaluate_cells(ctx, [cell]).iloc[0].to_dict()
