"""Part of benchmark "Training" (``bench_train.py``): the peak memory of DML training.

A fresh subprocess (this file run as ``--memory-child SPEC``) builds the model, the synthetic batch and Adam, runs
a few DML steps (the profile's order) and reports its peak resident memory (``VmHWM`` of /proc/self/status, else
``ru_maxrss``); the parent also watches the child's /proc status, so a child killed at a time limit or an RSS cap
still gives a lower bound. A real training run also keeps every decoded training frame in memory
(:class:`metacomp_lite.method.train.FrameCache`); that cache is measured on one decoded vkitti-like frame at the
profile's size and multiplied by the profile's frame count. Goal (``bench_train.GOALS``): peak RSS + full frame
cache <= 4 GiB (``dml_training_peak_gib``). The paper's size is tried only on request (:func:`paper_size`).

Run: through ``python benchmarks/bench_train.py --profile quick`` (``--memory-steps``, ``--paper-memory``).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import common  # noqa: E402
from metacomp_lite.method.meta import dml_step  # noqa: E402

GIB = float(1 << 30)


def peak_rss_bytes() -> int:
    """Peak resident memory of this process so far (bytes): ``VmHWM`` of /proc/self/status, else ru_maxrss."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(rss if sys.platform == "darwin" else rss * 1024)  # bytes on macOS, KiB on Linux


def rss_of(pid: int) -> tuple[int, int] | None:
    """(current, peak) resident bytes of process ``pid`` from /proc (None when unreadable)."""
    try:
        fields = {}
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                fields[key] = int(rest.split()[0]) * 1024
        return fields.get("VmRSS", 0), fields.get("VmHWM", 0)
    except (OSError, ValueError, IndexError):
        return None


def memory_child(spec: dict[str, Any]) -> dict[str, Any]:
    """Run in a fresh process: a few DML steps; return the peak resident memory (bytes) and timings.

    Args:
        spec: ``profile, threads, seed, device, height, width, batch, model_width, steps, first_order``.
    Returns:
        ``{"peak_rss_bytes", "rss_before_steps_bytes", "steps", "seconds_per_step", "cuda_peak_bytes"}``.
    """
    dev = common.setup(threads=spec["threads"], seed=spec["seed"], device=spec["device"])
    prof = common.load_profile(spec["profile"])
    model = common.bench_model(prof, seed=spec["seed"], model_width=spec.get("model_width"), device=dev)
    hp = prof["train"]["dml"]
    optimizer = torch.optim.Adam(model.parameters(), lr=hp["lr"])
    batch = common.synthetic_batch(spec["batch"], spec["height"], spec["width"], seed=spec["seed"], device=dev)
    before = peak_rss_bytes()
    t0 = time.perf_counter()
    for _ in range(int(spec["steps"])):
        dml_step(model, optimizer, batch, alpha=float(hp["alpha"]), first_order=bool(spec["first_order"]))
    common.synchronize(dev)
    seconds = (time.perf_counter() - t0) / max(1, int(spec["steps"]))
    cuda_peak = torch.cuda.max_memory_allocated(dev) if dev.type == "cuda" else None
    return {"peak_rss_bytes": peak_rss_bytes(), "rss_before_steps_bytes": before,
            "steps": int(spec["steps"]), "seconds_per_step": seconds, "cuda_peak_bytes": cuda_peak}


def measure_memory(spec: dict[str, Any], *, timeout: float = 600.0, rss_cap_gib: float | None = None,
                   poll: float = 0.1) -> dict[str, Any]:
    """Run :func:`memory_child` in a subprocess; watch its resident memory from /proc while it runs.

    Args:
        spec: the child's settings (:func:`memory_child`).
        timeout: seconds before the child is killed.
        rss_cap_gib: kill the child once its resident memory exceeds this (None: no cap).
        poll: seconds between two reads of the child's /proc status.
    Returns:
        the child's report plus ``"finished": True``, or ``{"finished": False, "reason", "peak_rss_bytes"
        (the highest value seen: a lower bound)}``.
    """
    cmd = [sys.executable, str(Path(__file__).resolve()), "--memory-child", json.dumps(spec)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0, seen, reason = time.perf_counter(), 0, None
    while proc.poll() is None:
        got = rss_of(proc.pid)
        if got is not None:
            seen = max(seen, got[1])
        if time.perf_counter() - t0 > timeout:
            reason = f"did not finish within {timeout:g} s"
        elif rss_cap_gib is not None and got is not None and got[0] > rss_cap_gib * GIB:
            reason = f"resident memory passed the cap of {rss_cap_gib:g} GiB"
        if reason:
            proc.kill()
            proc.communicate()
            return {"finished": False, "reason": reason, "peak_rss_bytes": seen,
                    "seconds": time.perf_counter() - t0}
        time.sleep(poll)
    stdout, stderr = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"bench_train memory subprocess failed (exit {proc.returncode}):\n{stderr[-4000:]}")
    report = json.loads(stdout.strip().splitlines()[-1])
    return {**report, "finished": True, "seconds": time.perf_counter() - t0}


def frame_cache_bytes(prof: dict[str, Any], *, seed: int = 0) -> tuple[int, int, int] | None:
    """Memory of :class:`metacomp_lite.method.train.FrameCache` once it holds the profile's whole vkitti-like world.

    One frame is generated at the profile's size, read back with ``load_sequences`` (as training reads it),
    and its tensors' bytes are multiplied by the number of frames of the world (scenes x frames x conditions).

    Returns:
        ``(total bytes, bytes per frame, frames)``, or None when the profile has no vkitti-like world.
    """
    from data_prep.worlds import generate_vkitti2  # noqa: PLC0415 - not in the memory child
    from metacomp_lite.method.data import load_sequences  # noqa: PLC0415

    spec = prof["data"].get("vkitti2")
    if not spec:
        return None
    scenes, frames = spec["scenes"], spec["frames"]
    n_scenes = scenes if isinstance(scenes, int) else len(list(scenes))
    per_scene = [frames] * n_scenes if isinstance(frames, int) else list(frames)
    total_frames = sum(int(f) for f in per_scene) * len(spec.get("conditions", ["clone"]))
    with tempfile.TemporaryDirectory(prefix="bench_cache-") as tmp:
        generate_vkitti2(tmp, height=spec["height"], width=spec["width"], scenes=1, frames=2, seed=seed,
                         conditions=["clone"])
        item = load_sequences("vkitti2", tmp, sparse_density=0.05)[0][0]
        per_frame = sum(v.numel() * v.element_size() for v in item.values() if torch.is_tensor(v))
    return per_frame * total_frames, per_frame, total_frames


def dml_training_peak(spec: dict[str, Any], prof: dict[str, Any], *, seed: int = 0
                      ) -> tuple[dict[str, dict[str, Any]], float]:
    """The memory goal: the peak RSS of :func:`memory_child` run with ``spec`` plus the profile's full frame cache.

    Returns:
        (the measurements ``dml_peak_rss`` and ``frame_cache`` (GiB), their sum in GiB: ``dml_training_peak_gib``).
    """
    mem = measure_memory(spec)
    cache = frame_cache_bytes(prof, seed=seed)
    cache_total = cache[0] if cache else 0
    measurements = {
        "dml_peak_rss": common.quantity(
            mem["peak_rss_bytes"] / GIB, "GiB",
            rss_before_steps_gib=mem["rss_before_steps_bytes"] / GIB,
            steps=mem["steps"], seconds_per_step=mem["seconds_per_step"],
            order="first" if spec["first_order"] else "second",
            cuda_peak_gib=None if mem["cuda_peak_bytes"] is None else mem["cuda_peak_bytes"] / GIB),
        "frame_cache": common.quantity(
            cache_total / GIB, "GiB", bytes_per_frame=cache[1] if cache else None,
            frames=cache[2] if cache else 0),
    }
    return measurements, (mem["peak_rss_bytes"] + cache_total) / GIB


def paper_size(prof: dict[str, Any], sz: dict[str, int], *, model_width: float | None, threads: int, seed: int,
               device: str, measure: bool, timeout: float, rss_cap_gib: float
               ) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """The paper's size (ResNet-34 width 1, batch 8, 352x1216), for information: one DML step in a subprocess under
    ``timeout`` and ``rss_cap_gib`` when ``measure``, else only a note on how much larger it is than this run
    (``prof`` at ``sz``, ``model_width``).

    Returns:
        (measurements: ``paper_dml_peak_rss`` or ``paper_dml_peak_rss_lower_bound``, or none; notes).
    """
    paper = common.load_profile("paper")
    psz = common.sizes(paper)
    if not measure:
        pix = (psz["batch"] * psz["height"] * psz["width"]) / (sz["batch"] * sz["height"] * sz["width"])
        wr = paper["model"]["width"] / common.model_config(prof, model_width=model_width)["width"]
        return {}, [f"paper size (ResNet-{paper['model']['layers']} width {paper['model']['width']:g}, batch "
                    f"{psz['batch']}, {psz['height']}x{psz['width']}) skipped: {pix:.0f}x the pixels per batch "
                    f"and {wr:g}x the channels (~{wr * wr:.0f}x the conv FLOPs per pixel) of this run, so one DML "
                    f"step would take hours on this CPU; --paper-memory tries it under a time limit"]
    pspec = {"profile": "paper", "threads": threads, "seed": seed, "device": device, **psz,
             "model_width": None, "steps": 1, "first_order": bool(paper["train"]["dml"]["first_order"])}
    pm = measure_memory(pspec, timeout=timeout, rss_cap_gib=rss_cap_gib)
    if pm["finished"]:
        return {"paper_dml_peak_rss": common.quantity(pm["peak_rss_bytes"] / GIB, "GiB",
                                                      seconds_per_step=pm["seconds_per_step"], **psz)}, []
    return ({"paper_dml_peak_rss_lower_bound": common.quantity(pm["peak_rss_bytes"] / GIB, "GiB", **psz)},
            [f"paper size: the DML step {pm['reason']}; the value is the highest RSS seen (a lower bound)"])


if __name__ == "__main__":
    if sys.argv[1:2] != ["--memory-child"]:
        raise SystemExit("usage: train_memory.py --memory-child SPEC (bench_train.py runs it)")
    print(json.dumps(memory_child(json.loads(sys.argv[2]))))
