"""Benchmark "Throughput": what makes an L_f training step (:func:`metacomp_lite.method.train.baseline_step`) faster on
this machine's CPU cores, at the profile's sizes, on a synthetic triplet batch. No goals: it reports speed-ups.

Contenders (each from its own copy of the same initial model, with its own Adam(foreach=True) as ``train``
uses; "1t" = one torch thread, N = ``--threads``):

* ``eager_1t``: the reference, what one grid worker runs (contiguous tensors, eager, 1 thread, deterministic
  mode as :func:`metacomp_lite.method.utils.seed_everything` sets it);
* ``eager_Nt``: the same in this process with N threads;
* ``no_range_check_1t``: ``loss_f(check_image_range=False)``; the check alone is also timed per call
  (``image_range_check``), which gives its share of a step;
* ``no_nan_fill_1t``: ``torch.utils.deterministic.fill_uninitialized_memory = False`` during the step. In
  deterministic mode torch fills every new uninitialised tensor with NaN (a debugging aid: results never
  depend on it), ~1800 ``fill_`` calls per step here;
* ``workers_Nx1``, ``passive_Nt``, ``channels_last_1t``: in worker processes (``throughput_workers.py``: N processes
  x 1 thread at once, N threads with ``OMP_WAIT_POLICY=PASSIVE``, channels_last); a crash is recorded, not fatal;
* ``compile``: ``torch.compile(model)`` against eager in a subprocess with a time limit (``throughput_compile.py``).

Every contender's first step is its warm-up and is checked against the reference's first step: ``bit_identical``
(the parameters after it hash the same) and ``max_abs_diff``. The in-process contenders and the workers are
then timed round-robin (``--warmup`` discarded rounds, then ``--repeats`` rounds); a speed-up is the median
over rounds of (reference time / contender time) within a round, beside the ratio of the minimum times.

Run: ``python benchmarks/bench_throughput.py --profile quick`` (``--worker-steps``, ``--compile-timeout``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import common  # noqa: E402
import throughput_workers as workers  # noqa: E402
from metacomp_lite.method.losses import require_unit_range  # noqa: E402
from metacomp_lite.method.train import baseline_step  # noqa: E402
from throughput_compile import compile_contender  # noqa: E402
from throughput_workers import digest, max_abs_diff, new_run  # noqa: E402

NAME = "bench_throughput"
RANGE_CHECK_CALLS = 20  # calls of require_unit_range per timed sample (one call is ~0.1 ms)


@contextlib.contextmanager
def num_threads(n: int) -> Iterator[None]:
    """``torch.set_num_threads(n)`` inside the block, the previous count after it."""
    old = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(old)


@contextlib.contextmanager
def nan_fill(enabled: bool) -> Iterator[None]:
    """``torch.utils.deterministic.fill_uninitialized_memory = enabled`` inside the block."""
    old = torch.utils.deterministic.fill_uninitialized_memory
    torch.utils.deterministic.fill_uninitialized_memory = bool(enabled)
    try:
        yield
    finally:
        torch.utils.deterministic.fill_uninitialized_memory = old


def run(*, profile: str = "quick", repeats: int = 3, warmup: int = 1, threads: int = 2, device: str = "cpu",
        seed: int = 0, height: int | None = None, width: int | None = None, batch: int | None = None,
        model_width: float | None = None, worker_steps: int = 2, compile_timeout: float = 120.0) -> dict[str, Any]:
    """Measure the step time of every contender (module docstring); return the result dict.

    Args:
        profile, repeats, warmup, seed, height, width, batch, model_width: as :func:`bench_data.run`.
        threads: N, the thread count of the multi-threaded contenders and the number of 1-thread workers.
        device: CPU only (this benchmark is about the CPU cores).
        worker_steps: steps each worker process runs per sample.
        compile_timeout: seconds allowed to the torch.compile subprocess (0: skip torch.compile).
    Returns:
        the JSON-able result (:func:`common.result`): step times in s/step, speed-ups as ratios.
    """
    if torch.device(device).type != "cpu":
        raise ValueError(f"bench_throughput measures CPU cores; got device {device!r}")
    n = int(threads)
    dev = common.setup(threads=1, seed=seed)
    env = common.environment(dev)
    env["threads"] = n
    prof = common.load_profile(profile)
    sz = common.sizes(prof, height=height, width=width, batch=batch)
    lr = float(prof["train"]["lf"]["lr"])
    settings = {"repeats": repeats, "warmup": warmup, "seed": seed, **sz, "threads_compared": n,
                "model": common.model_config(prof, model_width=model_width), "lr": lr, "worker_steps": worker_steps,
                "compile_timeout": compile_timeout, "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
                "deterministic": torch.are_deterministic_algorithms_enabled()}
    notes: list[str] = []
    spec = {"profile": profile, "seed": seed, "model_width": model_width, "lr": lr, **sz}

    groups = workers.start(spec, n)  # first: a torch import each, and their warm-up step while this process builds
    failed: dict[str, str] = {}
    try:
        model = common.bench_model(prof, seed=seed, model_width=model_width)
        batch_t = common.synthetic_batch(sz["batch"], sz["height"], sz["width"], seed=seed)
        runs = {"eager_1t": new_run(model, lr), f"eager_{n}t": new_run(model, lr),
                "no_range_check_1t": new_run(model, lr), "no_nan_fill_1t": new_run(model, lr)}

        def step(name: str) -> Callable[[], Any]:
            net, opt = runs[name]
            if name == f"eager_{n}t":
                def fn():
                    with num_threads(n):
                        return baseline_step(net, opt, batch_t)
            elif name == "no_range_check_1t":
                def fn():
                    return baseline_step(net, opt, batch_t, check_image_range=False)
            elif name == "no_nan_fill_1t":
                def fn():
                    with nan_fill(False):
                        return baseline_step(net, opt, batch_t)
            else:
                def fn():
                    return baseline_step(net, opt, batch_t)
            return fn

        fns: dict[str, Callable[[], Any]] = {name: step(name) for name in runs}
        # first step = warm-up and identity check against the reference's first step
        identity: dict[str, dict[str, Any]] = {}
        first: dict[str, float] = {}
        losses: dict[str, float] = {}
        for name, fn in fns.items():
            t0 = time.perf_counter()
            losses[name] = fn()["loss"]
            first[name] = time.perf_counter() - t0
        ref_net = runs["eager_1t"][0]
        ref = digest(ref_net)
        for name in runs:
            identity[name] = {"bit_identical": digest(runs[name][0]) == ref,
                              "max_abs_diff": max_abs_diff(runs[name][0], ref_net),
                              "loss_identical": losses[name] == losses["eager_1t"]}
        worker_fns, worker_identity, worker_first = workers.contenders(
            groups, ref_digest=ref, ref_loss=losses["eager_1t"], steps=worker_steps, failed=failed)
        fns.update(worker_fns)
        identity.update(worker_identity)
        first.update(worker_first)
        D = {"image_prev": batch_t["image_prev"], "image": batch_t["image"]}

        def range_check() -> list[float]:
            t0 = time.perf_counter()
            for _ in range(RANGE_CHECK_CALLS):
                require_unit_range(D, "bench")
            return [(time.perf_counter() - t0) / RANGE_CHECK_CALLS]

        fns["image_range_check"] = range_check
        samples = common.interleaved(fns, repeats=repeats, warmup=warmup)
    finally:
        for w in [w for ws in groups.values() for w in ws]:
            w.close()

    measurements: dict[str, dict[str, Any]] = {}
    for name, err in failed.items():
        measurements[f"{name}_failure"], note = workers.failure(name, err)
        notes.append(note)
        del samples[name]
    for name, rounds in samples.items():
        unit = "s/call" if name == "image_range_check" else "s/step"
        extra = {} if name == "image_range_check" else {
            "steps_per_second": 1.0 / common.median(common.flat(rounds)), "first_step_s": first[name],
            **identity[name]}
        measurements[name] = common.timing(rounds, unit, **extra)
    base = samples["eager_1t"]
    ratios: dict[str, float] = {}
    ratios_min: dict[str, float] = {}

    def speedup(key: str, num: str, den: str) -> None:  # steps/s of den over steps/s of num = t(num) / t(den)
        if num not in samples or den not in samples:
            return
        ratios[key] = common.paired_ratio(samples[num], samples[den])
        ratios_min[key] = common.min_ratio(samples[num], samples[den])

    speedup(f"speedup_{n}t_over_1t", "eager_1t", f"eager_{n}t")
    speedup(f"speedup_workers_{n}x1_over_{n}t", f"eager_{n}t", f"workers_{n}x1")
    speedup(f"speedup_workers_{n}x1_over_1t", "eager_1t", f"workers_{n}x1")
    speedup(f"speedup_passive_{n}t_over_{n}t", f"eager_{n}t", f"passive_{n}t")
    speedup(f"speedup_workers_{n}x1_over_passive_{n}t", f"passive_{n}t", f"workers_{n}x1")
    speedup("speedup_channels_last", "eager_1t", "channels_last_1t")
    speedup("speedup_no_range_check", "eager_1t", "no_range_check_1t")
    speedup("speedup_no_nan_fill", "eager_1t", "no_nan_fill_1t")
    ratios["range_check_share"] = common.paired_ratio(samples["image_range_check"], base)
    ratios_min["range_check_share"] = common.min_ratio(samples["image_range_check"], base)

    if compile_timeout > 0:
        measurements["compile"], comp_ratios, comp_ratios_min, comp_notes = compile_contender(
            {**spec, "repeats": repeats, "warmup": warmup}, compile_timeout)
        ratios.update(comp_ratios)
        ratios_min.update(comp_ratios_min)
        notes += comp_notes
    else:
        notes.append("torch.compile not measured (--compile-timeout 0)")
    changed = [k for k, v in identity.items() if not v["bit_identical"]]
    if changed:
        notes.append(f"not bit-identical to eager_1t after one step: {', '.join(changed)}")
    notes.append(f"speedup_* = steps/s of the contender over steps/s of the other (median of per-round ratios); "
                 f"workers: aggregate steps/s of {n} processes x 1 thread running at once")
    res = common.result(NAME, env=env, profile=profile, settings=settings, measurements=measurements,
                        ratios=ratios, ratios_min=ratios_min, notes=notes)
    return res


def add_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of this benchmark (besides :func:`common.add_common_args`)."""
    parser.add_argument("--worker-steps", type=int, default=2, help="steps per sample of each worker process")
    parser.add_argument("--compile-timeout", type=float, default=120.0,
                        help="seconds for the torch.compile subprocess (0: skip it; default 120)")
    return parser


def options_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """This benchmark's own options as :func:`run` keywords."""
    if args.worker_steps < 1:
        raise ValueError(f"--worker-steps must be >= 1, got {args.worker_steps}")
    return {"worker_steps": args.worker_steps, "compile_timeout": args.compile_timeout}


def main(argv: list[str] | None = None) -> int:
    """CLI: run the benchmark, write ``<out>/bench_throughput.json``, print the table."""
    return common.cli_main(__doc__, run, argv, add_args=add_args, options_from_args=options_from_args)


if __name__ == "__main__":
    raise SystemExit(main())
