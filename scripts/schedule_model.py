"""How long the grid of ``make reproduce`` takes under two schedules, modelled from a finished run's job times.

The jobs are the training runs and the evaluated cells of notebooks 02-08 (their seconds: ``final.json`` of each run,
the store's ``seconds`` of each cell, both measured by the finished run itself). Two schedules of the same jobs on
``--workers`` workers (the profile's), with the dependencies the scheduler keeps (a meta-run after the L_f run it
continues, a cell after its run):

- ``per_notebook``: the flow before the prefetch. Each notebook hands its batch to the pool and waits for all of it
  (02: the L_f and L_f(-) runs of the first seed; 03: BML, BML(-); 04: DML; 05: Table I with S1, then S2; 06: Table II;
  07: Tables III and IV; 08: Table V); inside a batch the pool runs the jobs first in, first out, in the order
  they become ready.
- ``prefetch``: one batch of every job, started in :func:`metacomp_lite.study.scheduler.dispatch_order`.

Only the grid is modelled: not the notebooks' own work (imports, learning curves, figures), which is the same under
both. A model, not a measurement: job times of a run under load are longer than at idle, and the same times feed both
schedules. Writes ``--out`` (JSON) and prints the two makespans and their ratio.

Run: ``python scripts/schedule_model.py RESULTS/quick --out /tmp/schedule_model.json``; ``--seeds 0 1`` models the same
grid with Table I's and S1's seeds 0 and 1 only (the finished run's own jobs, fewer of them); ``--set KEY=VALUE``
(a dotted profile key and a JSON value, e.g. ``--set 'grid.train_densities=[0.05]'``) models the grid of a profile
that asks for fewer jobs (every job it keeps must be in the finished run).
"""

from __future__ import annotations

import argparse
import heapq
import json
import sys
from pathlib import Path
from typing import Any

import pandas as pd

from metacomp_lite import experiments as X
from metacomp_lite.study import scheduler as S
from metacomp_lite.study.profiles import resolve


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["a.b=[1, 2]", ...]`` -> ``{"a.b": [1, 2]}``: a dotted profile key and its value as JSON (a bare word that
    is not JSON stays a string)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def _batches(ctx: X.Context) -> list[list[dict[str, Any]]]:
    """Each notebook's batch, as cells (notebooks 02-04 only train: Table I's models of the first seed)."""
    seed = ctx.seeds[0]
    nb02 = [dict(method="lf", use_coarse=c, oa=False, seed=seed) for c in (False, True)]
    nb03 = [dict(method="bml", use_coarse=c, oa=False, seed=seed) for c in (False, True)]
    nb04 = [dict(method="dml", oa=False, seed=seed)]
    return [nb02, nb03, nb04, X.cells_table_1(ctx) + X.cells_supplementary(ctx), X.cells_rules(ctx),
            X.cells_table_2(ctx), X.cells_table_3(ctx) + X.cells_table_4(ctx), X.cells_table_5(ctx)]


def simulate(order: list[tuple[str, str]], deps: dict[tuple[str, str], str | None], seconds: dict[tuple[str, str], float],
             workers: int, *, fifo: bool) -> float:
    """Makespan of ``order`` on ``workers`` workers; ``fifo``: jobs queue in the order they become ready (the
    executor's queue), else a free worker takes the first ready job of ``order``."""
    finished: dict[str, float] = {}
    waiting = list(order)
    queue: list[tuple[str, str]] = []  # fifo: ready jobs, in the order they became ready
    running: list[tuple[float, tuple[str, str]]] = []
    now = 0.0

    def ready(job):
        dep = deps[job]
        return dep is None or dep in finished

    while waiting or queue or running:
        if fifo:
            for job in [j for j in waiting if ready(j)]:
                queue.append(job)
                waiting.remove(job)
            while queue and len(running) < workers:
                job = queue.pop(0)
                heapq.heappush(running, (now + seconds[job], job))
        else:
            for job in list(waiting):
                if len(running) >= workers:
                    break
                if ready(job):
                    waiting.remove(job)
                    heapq.heappush(running, (now + seconds[job], job))
        if not running:
            raise RuntimeError(f"deadlock: {waiting[:3]}")
        now, job = heapq.heappop(running)
        if job[0] == "train":
            finished[job[1]] = now
    return now


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", help="a finished quick results folder (runs/, store/)")
    p.add_argument("--profile", default="quick")
    p.add_argument("--workers", type=int, default=None, help="default: the profile's")
    p.add_argument("--out", default=None, help="JSON file to write")
    p.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="model the grid with these seeds of Table I and S1 instead of the profile's (e.g. 0 1: what "
                        "two seeds would cost; every job must be in the finished run)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a dotted profile override with a JSON value (repeatable), e.g. 'grid.train_densities=[0.05]'")
    args = p.parse_args(argv)
    ctx = X.context(resolve(args.profile, **parse_overrides(args.set)), args.results, progress=False)
    if args.seeds:
        ctx.seeds = list(args.seeds)
    workers = args.workers or int(ctx.profile.get("workers", 1))
    store = pd.read_csv(ctx.store_path, dtype={"key": str}).drop_duplicates("key", keep="last").set_index("key")

    def run_seconds(out_dir: str) -> float:
        return float(json.loads((Path(out_dir) / "final.json").read_text())["seconds"])

    seconds: dict[tuple[str, str], float] = {}
    deps: dict[tuple[str, str], str | None] = {}
    done: set[str] = set()
    evaluated: set[str] = set()
    per_notebook = 0.0
    all_train: dict[str, tuple[dict[str, Any], str | None]] = {}
    all_eval: dict[str, tuple[dict[str, Any], str | None]] = {}
    for i, cells in enumerate(_batches(ctx)):
        specs = [X.cell_spec(ctx, **c) for c in cells]
        train = S._train_jobs([s["run"] for s in specs if s["run"] is not None], skip_done=False)
        train = {k: v for k, v in train.items() if k not in done}
        train = {k: (kw, dep if dep in train else None) for k, (kw, dep) in train.items()}
        evals = {} if i < 3 else {s["key"]: (s, s["run"]["out_dir"] if s["run"] else None) for s in specs
                                  if s["key"] not in evaluated}
        for k, (_, dep) in train.items():
            seconds[("train", k)], deps[("train", k)] = run_seconds(k), dep
        for k, (_, run) in evals.items():
            seconds[("eval", k)], deps[("eval", k)] = float(store.at[k, "seconds"]), (run if run in train else None)
        order = [("train", k) for k in train] + [("eval", k) for k in evals]
        per_notebook += simulate(order, deps, seconds, workers, fifo=True)
        done |= set(train)
        evaluated |= set(evals)
        all_train.update(train)
        all_eval.update(evals)
    # the prefetch: one batch, every dependency kept
    deps_all = {("train", k): dep for k, (_, dep) in all_train.items()}
    deps_all.update({("eval", k): (run if run in all_train else None) for k, (_, run) in all_eval.items()})
    main_runs = [s["run"] for s in map(lambda c: X.cell_spec(ctx, **c), X.cells_main_job(ctx)) if s["run"] is not None]
    for k, (_, dep) in S._train_jobs(main_runs, skip_done=False).items():
        deps_all[("train", k)] = dep  # a meta-run waits for its L_f run also when an earlier batch trained it
    order = S.dispatch_order({k: (kw, deps_all[("train", k)]) for k, (kw, _) in all_train.items()}, all_eval)
    prefetch = simulate(order, deps_all, seconds, workers, fifo=False)
    work = sum(seconds.values())
    res = {"results": str(Path(args.results).resolve()), "workers": workers, "seeds": list(ctx.seeds),
           "overrides": parse_overrides(args.set),
           "jobs": len(seconds),
           "job_seconds": round(work, 1), "ideal_seconds": round(work / workers, 1),
           "per_notebook_seconds": round(per_notebook, 1), "prefetch_seconds": round(prefetch, 1),
           "ratio_per_notebook_over_prefetch": round(per_notebook / prefetch, 3),
           "note": "a model from the run's own job times; the notebooks' own work is not included"}
    print(json.dumps(res, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
