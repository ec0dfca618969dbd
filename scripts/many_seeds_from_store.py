"""Write notebook 11's tables and figure again from a committed result store, under another rerun floor.

    .venv/bin/python scripts/many_seeds_from_store.py paper_figures/rerun_check/store_coarse_rate.csv.gz \
        --seeds 7 --rerun-noise paper_figures/rerun_check --figures paper_figures

Notebook 11 (``make many-seeds``) trains and scores Table I's models at seeds 0 ... n-1 and then decides its
comparisons from the result store's rows alone (their per-video means), with the rerun floor of ``rerun_noise.json``.
When a later ``make rerun-check`` measures a new floor, the store's rows are all those decisions need: this script
makes the same package calls as the notebook's last cells (``many_seeds_frame``, ``running_frame``, ``design_needs``,
``depthnet_gain_seeds``, ``write_many_seeds``) on a store file (``results.csv`` or its gzip copy), so no model is trained
or scored again. It writes ``table_many_seeds.{csv,md}``, ``figure_many_seeds.{csv,png,pdf}`` and
``table_depthnet_gain_seeds.{csv,md}`` into ``--figures``. ``--rerun-noise``: a folder with ``rerun_noise.json`` or
the file itself; ``none``: the null floor alone.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from metacomp_lite.reporting import many_seeds as M
from metacomp_lite.reporting.rerun_verdicts import read_rerun_noise
from metacomp_lite.study.result_store import read_store


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("store", help="a result store file (results.csv, or a .csv.gz copy of it)")
    ap.add_argument("--seeds", type=int, required=True, help="seeds 0 ... N-1, as notebook 11's N_SEEDS")
    ap.add_argument("--seed", type=int, default=0, help="the first seed (notebook 11's SEED)")
    ap.add_argument("--profile", default="quick", help="the store's profile (named in the table's head)")
    ap.add_argument("--rerun-noise", default="paper_figures/rerun_check",
                    help="rerun_noise.json or its folder; 'none' for the null floor alone")
    ap.add_argument("--figures", required=True, help="folder the tables and the figure are written to")
    args = ap.parse_args(argv)

    path = Path(args.store)
    if not path.is_file():
        raise SystemExit(f"{path}: no such result store file (expected results.csv or a .csv.gz copy of it)")
    store = read_store(path)
    seeds = list(range(args.seed, args.seed + args.seeds))
    have = {int(s) for s in store["seed"].dropna().unique()}
    missing = [s for s in seeds if s not in have]
    if missing:
        raise SystemExit(f"{path}: no rows of seed(s) {missing}; it holds seeds {sorted(have)}")
    noise = None if args.rerun_noise == "none" else read_rerun_noise(args.rerun_noise)
    frame = M.many_seeds_frame(store, seeds, rerun_noise=noise)
    running = M.running_frame(store, seeds, rerun_noise=noise)
    needed = M.design_needs(store, seeds, frame)
    gain = M.depthnet_gain_seeds(store, seeds)
    head = M.table_head(args.profile, seeds, needed, held_out=bool(noise))
    written = M.write_many_seeds(frame, running, args.figures, head=head, gain=gain)
    print(frame[["comparison", "diff", "lo", "hi", "floor", "verdict"]].to_string(index=False))
    print("wrote", ", ".join(str(p) for k, v in written.items() if k != "fig" for p in (v if isinstance(v, list) else [v])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
