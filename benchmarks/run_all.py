"""Run the benchmarks (data, training, online, throughput, inner step, floor), write ``<out>/<name>.json``, print a table.

``make bench`` runs ``python benchmarks/run_all.py --profile quick --out benchmarks/results``. A missed goal
is printed (``NO`` in the table and a line below it), and so is a ratio whose two estimators disagree
(``unsure``: the machine was busy); the exit status is 0 unless ``--strict`` is given and a goal is missed
or unsure. A tiny smoke run (what tests/test_benchmarks.py does)::

    python benchmarks/run_all.py --profile smoke --repeats 1 --warmup 0 --height 16 --width 32 --batch 1 \\
        --model-width 0.0625 --memory-steps 1 --online-frames 2 --threads 1 --compile-timeout 1 --out /tmp/bench
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_data  # noqa: E402
import bench_floor  # noqa: E402
import bench_inner_step  # noqa: E402
import bench_online  # noqa: E402
import bench_throughput  # noqa: E402
import bench_train  # noqa: E402
import common  # noqa: E402

BENCHES = {"data": bench_data, "train": bench_train, "online": bench_online, "throughput": bench_throughput,
           "inner": bench_inner_step, "floor": bench_floor}


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    parser = common.add_common_args(argparse.ArgumentParser(description=__doc__.splitlines()[0]))
    bench_train.add_args(parser)
    bench_online.add_args(parser)
    bench_throughput.add_args(parser)
    bench_inner_step.add_args(parser)
    parser.add_argument("--only", default=",".join(BENCHES),
                        help=f"comma-separated subset of {','.join(BENCHES)} (default: all)")
    parser.add_argument("--strict", action="store_true", help="exit with status 1 when a goal is missed")
    args = parser.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = sorted(set(only) - set(BENCHES))
    if unknown:
        parser.error(f"--only: unknown benchmarks {unknown}; expected some of {list(BENCHES)}")
    shared = common.settings_from_args(args)
    extra = {"train": bench_train.options_from_args(args), "online": bench_online.options_from_args(args),
             "throughput": bench_throughput.options_from_args(args), "data": {},
             "inner": bench_inner_step.options_from_args(args),
             "floor": {"frames": args.online_frames}}  # bench_floor's --online-frames is bench_online's
    results = []
    for name in only:
        t0 = time.perf_counter()
        print(f"[bench] {name} ...", flush=True)
        res = BENCHES[name].run(**shared, **extra[name])
        res["wall_seconds"] = round(time.perf_counter() - t0, 2)
        path = common.write_result(args.out, res)
        print(f"[bench] {name}: {res['wall_seconds']:.1f} s -> {path}", flush=True)
        results.append(res)
    env = results[0]["environment"] if results else {}
    print()
    print(f"profile {args.profile}, torch {env.get('torch')}, {env.get('threads')} threads, {env.get('device')}, "
          f"median of {args.repeats} after {args.warmup} warm-up round(s)")
    print(common.format_table(results))
    missed = [f"{r['name']}: {k} = {r['ratios'][k]:.3f}"
              + (f" (min-based {r['ratios_min'][k]:.3f})" if k in r["ratios_min"] else "")
              + f", goal <= {r['goals'][k]['max']:g}"
              for r in results for k, ok in r["meets"].items() if not ok and k not in r.get("unreliable", [])]
    for r in results:
        for note in r["notes"]:
            print(f"note ({r['name']}): {note}")
    unsure = [f"{r['name']}: {k}" for r in results for k in r.get("unreliable", []) if k in r["goals"]]
    if unsure:
        print("UNSURE (machine busy; these count as not met): " + ", ".join(unsure))
    if missed:
        print("GOALS MISSED:")
        for line in missed:
            print(f"  {line}")
    elif not unsure:
        print("all goals met")
    return 1 if ((missed or unsure) and args.strict) else 0


if __name__ == "__main__":
    raise SystemExit(main())
