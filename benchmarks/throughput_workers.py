"""Part of benchmark "Throughput" (``bench_throughput.py``): its contenders that run in worker processes, and the
model copies and identity check that all its contenders use.

Contenders (N = ``--threads``; each worker builds the same initial model and batch as the parent):

* ``workers_Nx1``: N worker processes of 1 thread each, each running independent steps at the same time (how the
  grid trains runs side by side, :func:`metacomp_lite.study.scheduler._schedule`);
* ``passive_Nt``: one worker with N threads and ``OMP_WAIT_POLICY=PASSIVE`` (OpenMP threads sleep instead of
  spinning at barriers; it must be set before torch starts, hence a process);
* ``channels_last_1t``: DepthNet/PoseNet (the whole model) and the input images/sparse maps in channels_last, in a
  worker of 1 thread running alone (torch 2.15 corrupted the heap in its backward at 64x224 here).

A worker (this file run as ``--worker SPEC``) takes one step first (its warm-up, reported with the parameters'
digest), then answers ``run K`` lines on stdin with a JSON line of K step times. A contender's sample is the
aggregate seconds per step (wall time of all its workers / steps done by all of them); a worker that dies is
recorded as its contender's failure, not raised.

Run: through ``python benchmarks/bench_throughput.py --profile quick`` (``--threads``, ``--worker-steps``).
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import common  # noqa: E402
from metacomp_lite.method.train import baseline_step  # noqa: E402


# ------------------------------------------------------------------------------------------- copies, identity

def digest(model: torch.nn.Module) -> str:
    """SHA-256 of the parameters' values in logical order (the same for a contiguous and a channels_last copy)."""
    h = hashlib.sha256()
    for p in model.parameters():
        h.update(p.detach().contiguous().cpu().numpy().tobytes())
    return h.hexdigest()


def max_abs_diff(a: torch.nn.Module, b: torch.nn.Module) -> float:
    """The largest absolute difference between the parameters of two copies of one architecture."""
    return max(float((p.detach() - q.detach()).abs().max()) for p, q in zip(a.parameters(), b.parameters()))


def channels_last_batch(batch: dict[str, Any]) -> dict[str, Any]:
    """The 4-D tensors of ``batch`` in channels_last (same values)."""
    return {k: (v.contiguous(memory_format=torch.channels_last) if torch.is_tensor(v) and v.dim() == 4 else v)
            for k, v in batch.items()}


def new_run(model: torch.nn.Module, lr: float, *, channels_last: bool = False):
    """A contender's own copy of ``model`` and its own Adam(foreach=True), as ``train`` uses."""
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


def concurrent(workers: list[Worker], steps: int, failed: dict[str, str], name: str) -> Callable[[], list[float]]:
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


def start(spec: dict[str, Any], n: int) -> dict[str, list[Worker]]:
    """Start the worker contenders; their torch import and warm-up step run while the parent builds its own."""
    return {f"workers_{n}x1": [Worker({**spec, "threads": 1}) for _ in range(n)],
            f"passive_{n}t": [Worker({**spec, "threads": n}, env={"OMP_WAIT_POLICY": "PASSIVE"})],
            "channels_last_1t": [Worker({**spec, "threads": 1, "channels_last": True})]}


def contenders(groups: dict[str, list[Worker]], *, ref_digest: str, ref_loss: float, steps: int,
               failed: dict[str, str]) -> tuple[dict[str, Callable[[], list[float]]], dict[str, dict[str, Any]],
                                                dict[str, float]]:
    """Wait for every group's warm-up step and compare it with the reference's first step.

    Returns:
        (label -> the :func:`concurrent` contender, label -> its identity, label -> its first step's seconds);
        a group whose worker died is put into ``failed`` (its identity false, its first step NaN).
    """
    identity: dict[str, dict[str, Any]] = {}
    first: dict[str, float] = {}
    for label, ws in groups.items():
        try:
            infos = [w.ready() for w in ws]
        except RuntimeError as err:
            failed[label] = str(err)
            identity[label] = {"bit_identical": False, "max_abs_diff": None, "loss_identical": False}
            first[label] = float("nan")
            continue
        identity[label] = {"bit_identical": all(i["digest"] == ref_digest for i in infos), "max_abs_diff": None,
                           "loss_identical": all(i["loss"] == ref_loss for i in infos),
                           "threads": [i["threads"] for i in infos],
                           "omp_wait_policy": infos[0]["omp_wait_policy"]}
        first[label] = max(i["first_step_s"] for i in infos)
    fns = {label: concurrent(ws, steps, failed, label) for label, ws in groups.items()}
    return fns, identity, first


def failure(name: str, err: str) -> tuple[dict[str, Any], str]:
    """The measurement ``<name>_failure`` and the note of a contender whose process died (a crash in torch)."""
    lines = [ln[:300] for ln in err.splitlines()]
    fatal = [ln for ln in lines if "corrupt" in ln or "Fatal" in ln or "free" in ln or "Segmentation" in ln]
    return (common.quantity(0.0, "failed", error=lines[:1] + fatal[:3] + lines[-8:]),
            f"{name} failed ({lines[0] if lines else err[:200]}{': ' + fatal[0] if fatal else ''}); not timed")


if __name__ == "__main__":
    if sys.argv[1:2] != ["--worker"]:
        raise SystemExit("usage: throughput_workers.py --worker SPEC (bench_throughput.py runs it)")
    raise SystemExit(worker_main(json.loads(sys.argv[2])))
