"""Benchmark "Throughput": what makes an L_f training step (:func:`metacomp_lite.method.train.baseline_step`) faster on
this machine's CPU cores, at the profile's sizes, on a synthetic triplet batch.

Contenders (each from its own copy of the same initial model, with its own Adam(foreach=True) as ``train``
uses; "1t" = one torch thread):

* ``eager_1t``: the reference, what one grid worker runs (contiguous tensors, eager, 1 thread, deterministic
  mode as :func:`metacomp_lite.method.utils.seed_everything` sets it);
* ``eager_Nt``: the same in this process with ``--threads`` threads;
* ``workers_Nx1``: ``--threads`` worker processes of 1 thread each, each running independent steps at the
  same time (how the grid trains runs side by side, scheduler._schedule); the sample is the aggregate
  seconds per step (wall time of all workers / steps done by all of them);
* ``passive_Nt``: a worker process with ``--threads`` threads and ``OMP_WAIT_POLICY=PASSIVE`` (OpenMP threads
  sleep instead of spinning at barriers; it must be set before torch starts, hence a process);
* ``channels_last_1t``: DepthNet/PoseNet (the whole model) and the input images/sparse maps in channels_last, in
  a worker process of 1 thread running alone (torch 2.15 corrupted the heap in its backward at 64x224 here: a
  crash of that process is recorded, not fatal);
* ``no_range_check_1t``: ``loss_f(check_image_range=False)``; the check alone is also timed per call
  (``image_range_check``), which gives its share of a step;
* ``no_nan_fill_1t``: ``torch.utils.deterministic.fill_uninitialized_memory = False`` during the step. In
  deterministic mode torch fills every new uninitialised tensor with NaN (a debugging aid: results never
  depend on it), ~1800 ``fill_`` calls per step here;
* ``compile``: ``torch.compile(model)`` (mode default, CPU inductor) against eager, in a subprocess with a time
  limit (it can take minutes to compile on a loaded machine, and it can crash); its compile time (the first
  step) is reported separately, and a failure (error, crash, time-out) is recorded, not raised.

Every contender's first step is its warm-up and is checked against the reference's first step: ``bit_identical``
(the parameters after it hash the same) and ``max_abs_diff``. The in-process contenders and the workers are
then timed round-robin (``--warmup`` discarded rounds, then ``--repeats`` rounds); a speed-up is the median
over rounds of (reference time / contender time) within a round, beside the ratio of the minimum times.

Run: ``python benchmarks/bench_throughput.py --profile quick``.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterator

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import common  # noqa: E402
from metacomp_lite.method.losses import require_unit_range  # noqa: E402
from metacomp_lite.method.train import baseline_step  # noqa: E402

NAME = "bench_throughput"
RANGE_CHECK_CALLS = 20  # calls of require_unit_range per timed sample (one call is ~0.1 ms)


# ------------------------------------------------------------------------------------------------ helpers

def digest(model: torch.nn.Module) -> str:
    """SHA-256 of the parameters' values in logical order (the same for a contiguous and a channels_last copy)."""
    h = hashlib.sha256()
    for p in model.parameters():
        h.update(p.detach().contiguous().cpu().numpy().tobytes())
    return h.hexdigest()


def max_abs_diff(a: torch.nn.Module, b: torch.nn.Module) -> float:
    """The largest absolute difference between the parameters of two copies of one architecture."""
    return max(float((p.detach() - q.detach()).abs().max()) for p, q in zip(a.parameters(), b.parameters()))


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


def channels_last_batch(batch: dict[str, Any]) -> dict[str, Any]:
    """The 4-D tensors of ``batch`` in channels_last (same values)."""
    return {k: (v.contiguous(memory_format=torch.channels_last) if torch.is_tensor(v) and v.dim() == 4 else v)
            for k, v in batch.items()}


def _new_run(model: torch.nn.Module, lr: float, *, channels_last: bool = False):
    net = copy.deepcopy(model)
    if channels_last:
        net = net.to(memory_format=torch.channels_last)
    return net, torch.optim.Adam(net.parameters(), lr=lr, foreach=True)


# ------------------------------------------------------------------------------------------------ workers

def worker_main(spec: dict[str, Any]) -> int:
    """A worker process: build the model and batch as the parent does, take one step (the warm-up, reported
    with the parameters' digest), then answer ``run K`` lines on stdin with a JSON line of K step times."""
    common.setup(threads=spec["threads"], seed=spec["seed"])
    prof = common.load_profile(spec["profile"])
    model = common.bench_model(prof, seed=spec["seed"], model_width=spec.get("model_width"))
    batch = common.synthetic_batch(spec["batch"], spec["height"], spec["width"], seed=spec["seed"])
    if spec.get("channels_last"):
        model, batch = model.to(memory_format=torch.channels_last), channels_last_batch(batch)
    opt = torch.optim.Adam(model.parameters(), lr=spec["lr"], foreach=True)
    t0 = time.perf_counter()
    info = baseline_step(model, opt, batch)
    first = time.perf_counter() - t0
    print(json.dumps({"ready": True, "digest": digest(model), "loss": info["loss"], "first_step_s": first,
                      "threads": torch.get_num_threads(), "pid": os.getpid(),
                      "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY")}), flush=True)
    for line in sys.stdin:
        cmd = line.split()
        if not cmd or cmd[0] == "quit":
            break
        seconds = []
        for _ in range(int(cmd[1])):
            t0 = time.perf_counter()
            baseline_step(model, opt, batch)
            seconds.append(time.perf_counter() - t0)
        print(json.dumps({"seconds": seconds}), flush=True)
    return 0


class Worker:
    """A :func:`worker_main` subprocess (stdin/stdout JSON lines; stderr to a temporary file)."""

    def __init__(self, spec: dict[str, Any], env: dict[str, str] | None = None) -> None:
        self.err = tempfile.TemporaryFile(mode="w+")
        cmd = [sys.executable, "-X", "faulthandler", str(Path(__file__).resolve()), "--worker", json.dumps(spec)]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.err, text=True,
                                     env={**os.environ, **(env or {})})
        self.info: dict[str, Any] | None = None

    def _read(self) -> dict[str, Any]:
        line = self.proc.stdout.readline()
        if not line:
            self.proc.wait()
            self.err.seek(0)
            lines = [ln for ln in self.err.read().splitlines() if ln.strip() and "Extension modules" not in ln]
            raise RuntimeError(f"bench_throughput worker exited ({self.proc.returncode}):\n" + "\n".join(lines[-40:]))
        return json.loads(line)

    def ready(self) -> dict[str, Any]:
        if self.info is None:
            self.info = self._read()
        return self.info

    def send(self, steps: int) -> None:
        self.proc.stdin.write(f"run {int(steps)}\n")
        self.proc.stdin.flush()

    def receive(self) -> list[float]:
        return [float(s) for s in self._read()["seconds"]]

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.close()
                self.proc.wait(timeout=30)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        self.err.close()


def _concurrent(workers: list[Worker], steps: int, failed: dict[str, str], name: str) -> Callable[[], list[float]]:
    """A contender: every worker runs ``steps`` steps at once; the sample is wall time / all steps done.
    A worker that dies (a crash in torch) puts its error into ``failed[name]``; the samples are NaN from then."""
    def run() -> list[float]:
        if name in failed:
            return [float("nan")]
        t0 = time.perf_counter()
        try:
            for w in workers:
                w.send(steps)
            for w in workers:
                w.receive()
        except (RuntimeError, OSError, ValueError) as err:
            failed[name] = str(err)
            return [float("nan")]
        return [(time.perf_counter() - t0) / (steps * len(workers))]
    return run


# ------------------------------------------------------------------------------------------------ compile

def compile_child(spec: dict[str, Any]) -> int:
    """In a fresh process: eager vs ``torch.compile(model)`` at 1 thread. Prints one JSON line per phase
    (``compiled``: compile time and identity; ``rounds``: the interleaved step times), so that a parent that
    kills it on a time-out still knows how far it got."""
    common.setup(threads=1, seed=spec["seed"])
    prof = common.load_profile(spec["profile"])
    model = common.bench_model(prof, seed=spec["seed"], model_width=spec.get("model_width"))
    batch = common.synthetic_batch(spec["batch"], spec["height"], spec["width"], seed=spec["seed"])
    eager, eopt = _new_run(model, spec["lr"])
    net, copt = _new_run(model, spec["lr"])
    compiled = torch.compile(net)  # mode "default"; shares net's parameters
    baseline_step(eager, eopt, batch)
    print(json.dumps({"phase": "started"}), flush=True)
    t0 = time.perf_counter()
    baseline_step(compiled, copt, batch)
    first = time.perf_counter() - t0
    print(json.dumps({"phase": "compiled", "compile_seconds": first, "bit_identical": digest(net) == digest(eager),
                      "max_abs_diff": max_abs_diff(net, eager)}), flush=True)
    fns = {"eager": lambda: baseline_step(eager, eopt, batch), "compiled": lambda: baseline_step(compiled, copt, batch)}
    samples = common.interleaved(fns, repeats=spec["repeats"], warmup=spec["warmup"])
    print(json.dumps({"phase": "rounds", **samples}), flush=True)
    return 0


def measure_compile(spec: dict[str, Any], timeout: float) -> dict[str, Any]:
    """Run :func:`compile_child` under ``timeout`` seconds; return what it reported and how it ended."""
    cmd = [sys.executable, "-X", "faulthandler", str(Path(__file__).resolve()), "--compile-child", json.dumps(spec)]
    t0 = time.perf_counter()
    with tempfile.TemporaryFile(mode="w+") as out, tempfile.TemporaryFile(mode="w+") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
        try:
            rc = proc.wait(timeout=timeout)
            error = None if rc == 0 else (f"compile subprocess exited with status {rc}"
                                          + (f" (signal {-rc})" if rc < 0 else ""))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            rc, error = None, f"did not finish within {timeout:g} s (killed)"
        out.seek(0)
        err.seek(0)
        phases = {}
        for line in out.read().splitlines():
            with contextlib.suppress(ValueError):
                d = json.loads(line)
                phases[d.pop("phase")] = d
        stderr = err.read()
    res: dict[str, Any] = {"ok": error is None and "rounds" in phases, "error": error, "returncode": rc,
                           "seconds": time.perf_counter() - t0, "timeout": timeout, **phases.get("compiled", {})}
    if "started" in phases and "compiled" not in phases and error:
        res["error"] = error + " during the first compiled step (compilation + forward + backward)"
    if error:
        lines = [ln[:300] for ln in stderr.splitlines() if ln.strip() and "Extension modules" not in ln]
        res["stderr_fatal"] = [ln for ln in lines if "corrupt" in ln or "Fatal" in ln or "free" in ln][:3]
        res["stderr_tail"] = lines[-8:]
    if "rounds" in phases:
        res["rounds"] = {"eager": phases["rounds"]["eager"], "compiled": phases["rounds"]["compiled"]}
    return res


# ------------------------------------------------------------------------------------------------ run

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

    # the workers start first (a torch import each) and take their warm-up step while this process builds
    workers = [Worker({**spec, "threads": 1}) for _ in range(n)]
    passive = Worker({**spec, "threads": n}, env={"OMP_WAIT_POLICY": "PASSIVE"})
    chlast = Worker({**spec, "threads": 1, "channels_last": True})
    failed: dict[str, str] = {}
    try:
        model = common.bench_model(prof, seed=seed, model_width=model_width)
        batch_t = common.synthetic_batch(sz["batch"], sz["height"], sz["width"], seed=seed)
        runs = {"eager_1t": _new_run(model, lr), f"eager_{n}t": _new_run(model, lr),
                "no_range_check_1t": _new_run(model, lr), "no_nan_fill_1t": _new_run(model, lr)}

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
        groups = {f"workers_{n}x1": workers, f"passive_{n}t": [passive], "channels_last_1t": [chlast]}
        for label, ws in groups.items():
            try:
                infos = [w.ready() for w in ws]
            except RuntimeError as err:
                failed[label] = str(err)
                identity[label] = {"bit_identical": False, "max_abs_diff": None, "loss_identical": False}
                first[label] = float("nan")
                continue
            identity[label] = {"bit_identical": all(i["digest"] == ref for i in infos), "max_abs_diff": None,
                               "loss_identical": all(i["loss"] == losses["eager_1t"] for i in infos),
                               "threads": [i["threads"] for i in infos],
                               "omp_wait_policy": infos[0]["omp_wait_policy"]}
            first[label] = max(i["first_step_s"] for i in infos)
        for label, ws in groups.items():
            fns[label] = _concurrent(ws, worker_steps, failed, label)
        D = {"image_prev": batch_t["image_prev"], "image": batch_t["image"]}

        def range_check() -> list[float]:
            t0 = time.perf_counter()
            for _ in range(RANGE_CHECK_CALLS):
                require_unit_range(D, "bench")
            return [(time.perf_counter() - t0) / RANGE_CHECK_CALLS]

        fns["image_range_check"] = range_check
        samples = common.interleaved(fns, repeats=repeats, warmup=warmup)
    finally:
        for w in [*workers, passive, chlast]:
            w.close()

    measurements: dict[str, dict[str, Any]] = {}
    for name, err in failed.items():
        lines = [ln[:300] for ln in err.splitlines()]
        fatal = [ln for ln in lines if "corrupt" in ln or "Fatal" in ln or "free" in ln or "Segmentation" in ln]
        measurements[f"{name}_failure"] = common.quantity(0.0, "failed", error=lines[:1] + fatal[:3] + lines[-8:])
        notes.append(f"{name} failed ({lines[0] if lines else err[:200]}{': ' + fatal[0] if fatal else ''}); "
                     "not timed")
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
        comp = measure_compile({**spec, "repeats": repeats, "warmup": warmup}, compile_timeout)
        if comp.get("rounds"):
            r = comp["rounds"]
            comp["eager_step"] = common.timing(r["eager"], "s/step")
            comp["compiled_step"] = common.timing(r["compiled"], "s/step")
            ratios["speedup_compile"] = common.paired_ratio(r["eager"], r["compiled"])
            ratios_min["speedup_compile"] = common.min_ratio(r["eager"], r["compiled"])
        else:
            notes.append(f"torch.compile failed: {comp['error']}; eager kept")
        # value: wall time of the compile subprocess; compile_seconds: its first compiled step (None: not reached)
        comp.setdefault("compile_seconds", None)
        measurements["compile"] = common.quantity(comp.pop("seconds"), "s (compile subprocess)", **comp)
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
    """CLI: run the benchmark, write ``<out>/bench_throughput.json``, print the table (or be a child)."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        return worker_main(json.loads(argv[1]))
    if argv[:1] == ["--compile-child"]:
        return compile_child(json.loads(argv[1]))
    return common.cli_main(__doc__, run, argv, add_args=add_args, options_from_args=options_from_args)


if __name__ == "__main__":
    raise SystemExit(main())
