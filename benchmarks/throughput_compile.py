"""Part of benchmark "Throughput" (``bench_throughput.py``): the contender ``compile``, ``torch.compile(model)``
(mode default, CPU inductor) against eager, one L_f step at 1 thread.

It runs in a subprocess (this file run as ``--compile-child SPEC``) under a time limit: compiling can take minutes on
a loaded machine, and it can crash (torch 2.15 corrupted the heap in the backward of the first or second compiled
step here). Its compile time (the first compiled step) is reported separately, the speed-up (``speedup_compile``) is
the median over round-robin rounds of eager time / compiled time, and a failure (error, crash, time-out) is recorded
in the measurement ``compile``, not raised.

Run: through ``python benchmarks/bench_throughput.py --profile quick`` (``--compile-timeout``; 0 skips it).
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import common  # noqa: E402
from metacomp_lite.method.train import baseline_step  # noqa: E402
from throughput_workers import digest, max_abs_diff, new_run  # noqa: E402


def compile_child(spec: dict[str, Any]) -> int:
    """In a fresh process: eager vs ``torch.compile(model)`` at 1 thread. Prints one JSON line per phase
    (``compiled``: compile time and identity; ``rounds``: the interleaved step times), so that a parent that
    kills it on a time-out still knows how far it got."""
    common.setup(threads=1, seed=spec["seed"])
    prof = common.load_profile(spec["profile"])
    model = common.bench_model(prof, seed=spec["seed"], model_width=spec.get("model_width"))
    batch = common.synthetic_batch(spec["batch"], spec["height"], spec["width"], seed=spec["seed"])
    eager, eopt = new_run(model, spec["lr"])
    net, copt = new_run(model, spec["lr"])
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


def compile_contender(spec: dict[str, Any], timeout: float) -> tuple[dict[str, Any], dict[str, float],
                                                                   dict[str, float], list[str]]:
    """Measure ``compile`` (:func:`measure_compile`).

    Returns:
        (the measurement ``compile``: value = wall time of the subprocess, ``compile_seconds`` = its first compiled
        step, None when not reached; ``{"speedup_compile"}`` and its min-based twin, both empty on a failure; notes).
    """
    comp = measure_compile(spec, timeout)
    ratios, ratios_min, notes = {}, {}, []
    if comp.get("rounds"):
        r = comp["rounds"]
        comp["eager_step"] = common.timing(r["eager"], "s/step")
        comp["compiled_step"] = common.timing(r["compiled"], "s/step")
        ratios["speedup_compile"] = common.paired_ratio(r["eager"], r["compiled"])
        ratios_min["speedup_compile"] = common.min_ratio(r["eager"], r["compiled"])
    else:
        notes.append(f"torch.compile failed: {comp['error']}; eager kept")
    comp.setdefault("compile_seconds", None)
    return common.quantity(comp.pop("seconds"), "s (compile subprocess)", **comp), ratios, ratios_min, notes


if __name__ == "__main__":
    if sys.argv[1:2] != ["--compile-child"]:
        raise SystemExit("usage: throughput_compile.py --compile-child SPEC (bench_throughput.py runs it)")
    raise SystemExit(compile_child(json.loads(sys.argv[2])))
