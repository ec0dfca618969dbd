"""Compare two runs of the same profile verdict by verdict and cell by cell
(metacomp_lite.reporting.rerun_verdicts.compare_runs).

    .venv/bin/python scripts/rerun_check.py results/quick-default results/quick-avx2 --out results/rerun_check

Each argument is a results folder (its ``store/results.csv``). Prints the verdicts that changed and, per table, the
median and largest relative move of its RMSE cells; with ``--out``, writes ``verdicts.csv``, ``cells.csv``,
``summary.json`` and ``rerun_noise.json`` there. The verdicts are decided three times: with the null row's floor alone
(what one run decides), with the rerun floor these two runs measure on the paired differences (``rerun_noise.json``:
how far other kernels move a difference of two rows, and one trained model, per table, metric and family), which
notebook 09 reads from ``paper_figures/rerun_check/``, and with the same measurement's rows alone (a comparison's rows
taken as moving independently, the floor before the paired one).
With ``--holdout FILE`` once more, with a floor another pair of runs measured (an out-of-sample test of the
floor). A run's argument may also be its store file itself (``results.csv``, or a copy of it such as
``paper_figures/rerun_check/<run>/results.csv.gz``): a committed store stands in for a run that another machine made.
With ``--figures``, the arguments are two rendered paper_figures folders (``compare_figures``: the verdicts as
rendered and before the called ties, and the cells of every table; no rerun floor, which needs both stores): what is
left to compare when one run's store is gone. ``make rerun-check`` makes the two folders: the quick profile under the machine's default
kernels and under ``ATEN_CPU_CAPABILITY=default`` (ATen's scalar kernels: another machine's round-off), and runs
the fast test suite under the second setting too.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from metacomp_lite.method import atomic
from metacomp_lite.reporting.rerun_verdicts import (RERUN_NOISE_FILE, compare_figures, compare_runs,
                                                     read_rerun_noise, write_rerun_noise)
from metacomp_lite.study.result_store import main_job_store, read_store
from metacomp_lite.study.run_specs import context


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", help="results folder of the first run")
    ap.add_argument("b", help="results folder of the second run")
    ap.add_argument("--out", help="folder for verdicts.csv, cells.csv, summary.json, rerun_noise.json")
    ap.add_argument("--profile", default="quick",
                    help="the runs' profile: only its seeds are compared (a store may also hold notebook 11's seeds)")
    ap.add_argument("--env-b", default="", help="the second run's kernel setting, recorded in rerun_noise.json")
    ap.add_argument("--holdout", help="a rerun_noise.json measured by another pair of runs: decide the verdicts a "
                                      "third time with that floor (does a floor carry over to runs it did not see?)")
    ap.add_argument("--figures", action="store_true",
                    help="a and b are rendered paper_figures folders: compare their claims and tables (no floor)")
    args = ap.parse_args(argv)
    if args.figures:
        return _figures(args)
    holdout = None
    if args.holdout:
        holdout = read_rerun_noise(args.holdout)
        if holdout is None:
            print(f"error: {args.holdout}: no rerun-noise file there", file=sys.stderr)
            return 2
    stores = []
    for folder in (args.a, args.b):
        path = Path(folder) if Path(folder).is_file() else Path(folder) / "store" / "results.csv"
        if not path.exists():
            print(f"error: {path}: no result store (expected a results folder of `make reproduce`, or its "
                  f"store/results.csv)", file=sys.stderr)
            return 2
        stores.append(main_job_store(context(args.profile, path.parent.parent, progress=False), read_store(path)))
    res = compare_runs(*stores, holdout_noise=holdout)
    s = res["summary"]
    print(f"null floor alone: {s['changed']} of {s['compared']} verdicts compared changed"
          + (f": {', '.join(s['changed_ids'])}" if s["changed"] else "")
          + (f" (not compared, their tables are not in both runs: {', '.join(s['not_compared_ids'])})"
             if s["not_compared_ids"] else ""))
    print(f"with the rerun floor of the paired differences (the claims' floor): {s['changed_rerun']} of "
          f"{s['compared']} changed" + (f": {', '.join(s['changed_ids_rerun'])}" if s["changed_rerun"] else ""))
    print(f"with the rerun floor of the rows (taken as moving independently): {s['changed_rerun_rows']} of "
          f"{s['compared']} changed" + (f": {', '.join(s['changed_ids_rerun_rows'])}" if s["changed_rerun_rows"]
                                          else ""))
    if holdout is not None:
        print(f"with the held-out floor ({args.holdout}): {s['changed_holdout']} of {s['compared']} changed"
              + (f": {', '.join(s['changed_ids_holdout'])}" if s["changed_holdout"] else ""))
    v = res["verdicts"]
    flags = [c for c in ("changed", "changed_rerun", "changed_rerun_rows", "changed_holdout") if c in v]
    changed = v[v[flags].any(axis=1)]
    if len(changed):
        cols = (["id", "a", "b", "a_rerun", "b_rerun", "a_rerun_rows", "b_rerun_rows"]
                + (["a_holdout", "b_holdout"] if holdout is not None else []))
        print(changed[cols + ["claim"]].to_string(index=False))
    _report(args, res, {"a": args.a, "b": args.b})
    if args.out:
        write_rerun_noise(Path(args.out) / RERUN_NOISE_FILE, res["noise"], a=args.a, b=args.b, env_b=args.env_b)
    return 0


def _report(args: argparse.Namespace, res: dict, about: dict) -> None:
    """Print each table's RMSE moves; with ``--out``, write the verdicts, the cells and the summary (plus ``about``)."""
    s = res["summary"]
    for name, m in s["rmse_moves"].items():
        print(f"{name}: RMSE cells moved by a median {m['median'] * 100:.3f} %, at most {m['max'] * 100:.3f} % "
              f"({m['cells']} cells)")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        atomic.write_text(out / "verdicts.csv", res["verdicts"].to_csv(index=False))
        atomic.write_text(out / "cells.csv", res["cells"].to_csv(index=False))
        atomic.write_text(out / "summary.json", json.dumps({**s, **about}, indent=2))


def _figures(args: argparse.Namespace) -> int:
    """The ``--figures`` mode: two paper_figures folders, verdicts and cells (``compare_figures``)."""
    try:
        res = compare_figures(args.a, args.b)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    s = res["summary"]
    print(f"as rendered: {s['changed']} of {s['compared']} verdicts changed"
          + (f": {', '.join(s['changed_ids'])}" if s["changed"] else ""))
    print(f"before the called ties (each run alone): {s['changed_alone']} of {s['compared']} changed"
          + (f": {', '.join(s['changed_ids_alone'])}" if s["changed_alone"] else ""))
    v = res["verdicts"]
    changed = v[v["changed"] | v["changed_alone"]]
    if len(changed):
        print(changed[["id", "a", "b", "a_alone", "b_alone", "claim"]].to_string(index=False))
    _report(args, res, {"a": args.a, "b": args.b, "env_b": args.env_b})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
