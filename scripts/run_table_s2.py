"""Supplementary table S2 alone: the online rules on the L_f and DML models of Table I's setting, in one process.

Notebook 05 evaluates the same cells (``experiments.run_rules``) in the profile's grid; this script runs only them
(training the seed-0 L_f and DML models first when the results folder lacks them), one job at a time (workers 1,
so that the frames per second are not shared with a second job), and writes ``table_s2[_real].{md,csv}``,
``figure_s2.png`` and ``claims_s2.csv`` into ``OUT`` (not into paper_figures: ``make reproduce`` writes those).

    OMP_NUM_THREADS=1 .venv/bin/python scripts/run_table_s2.py --out results/s2q \
        --vkitti2-root work_data/vkitti2 --kitti-root work_data/kitti
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from metacomp_lite.method import atomic
from metacomp_lite.reporting import paper_figures as figures
from metacomp_lite import experiments as X
from metacomp_lite.reporting import report_writer as report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="a results folder (runs, store)")
    ap.add_argument("--profile", default="quick")
    ap.add_argument("--vkitti2-root")
    ap.add_argument("--kitti-root")
    ap.add_argument("--targets", nargs="*", help="default: the profile's table_s2.targets")
    args = ap.parse_args(argv)
    ctx = X.context(args.profile, args.out, roots={"vkitti2": args.vkitti2_root, "kitti": args.kitti_root},
                    progress=False)
    ctx.profile["workers"] = 1
    t0 = time.perf_counter()
    cells = X.run_rules(ctx, targets=args.targets)
    seconds = time.perf_counter() - t0
    store = X.read_store(ctx)
    out = {"seconds": round(seconds, 1), "cells": len(cells), "evaluation_seconds": round(float(cells["seconds"].sum()), 1)}
    tables = {}
    for target in args.targets or ctx.profile["table_s2"]["targets"]:
        t = report.table_rules(store, target)
        tables[t.name] = t
        atomic.write_text(args.out / f"{t.name}.md", t.caption + "\n\n" + t.to_markdown() + "\n\n" + t.summary + "\n")
        atomic.write_text(args.out / f"{t.name}.csv", t.to_csv())
        print(t.to_markdown(), "\n", t.summary, "\n", sep="")
    if "table_s2" in tables:
        figures.save_figure(figures.figure_rules(tables["table_s2"]), args.out / "figure_s2")
    claims = [c for c in report.claims_from_tables({**report.build_tables(store)}) if c["id"].startswith("8")]
    atomic.write_text(args.out / "claims_s2.csv", report.claims_frame(claims).to_csv(index=False))
    for c in claims:
        print(c["id"], c["verdict"], c["evidence"])
    atomic.write_json(args.out / "table_s2_run.json", out)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
