"""Benchmark "Training": BML and DML meta-step time over the baseline step, and the peak memory of DML training.

Speed: one baseline step (:func:`metacomp_lite.method.train.baseline_step`), one BML step and one DML step
(:func:`metacomp_lite.method.meta.bml_step` / :func:`~metacomp_lite.method.meta.dml_step`), each second order and first
order, on the same synthetic triplet batch at the profile's batch size and resolution, with the profile's
inner rule and rate alpha. Each contender has its own copy of the same initial model and its own Adam; the five are
timed round-robin, and a ratio is the median over rounds of the ratio within a round. Goals: meta step
<= 3.0 x baseline step (second order), <= 2.0 x (first order).

Memory: a fresh subprocess builds the model, the batch and Adam, runs a few DML steps (the profile's order)
and reports its peak resident memory (``VmHWM`` of /proc/self/status, else ``ru_maxrss``). A real training
run also keeps every decoded training frame in memory (:class:`metacomp_lite.method.train.FrameCache`); that cache is
measured on one decoded vkitti-like frame at the profile's size and multiplied by the profile's frame count.
Goal: peak RSS + full frame cache <= 4 GiB. The paper's size (ResNet-34 width 1, batch 8, 352x1216) is tried
only with ``--paper-memory`` (it does not finish a step in seconds on a CPU), under a time limit and an RSS cap.

Run: ``python benchmarks/bench_train.py --profile quick``.
"""

from __future__ import annotations

import argparse
import copy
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
from metacomp_lite.method.meta import bml_step, dml_step  # noqa: E402
from metacomp_lite.method.train import baseline_step  # noqa: E402

NAME = "bench_train"
CONTENDERS = ("lf", "bml_2nd", "bml_1st", "dml_2nd", "dml_1st")


# ------------------------------------------------------------------------------------------------ speed

def _steps(model: torch.nn.Module, prof: dict[str, Any], batch: dict[str, Any]) -> dict[str, Any]:
    """name -> zero-argument callable running one training step of that method on ``batch``."""
    fns = {}
    for name in CONTENDERS:
        net = copy.deepcopy(model)
        method = name.split("_")[0]
        hp = prof["train"][method]
        opt = torch.optim.Adam(net.parameters(), lr=hp["lr"])
        if method == "lf":
            fns[name] = (lambda n=net, o=opt: baseline_step(n, o, batch))
        else:
            step = bml_step if method == "bml" else dml_step
            rule = common.inner_rule_kwargs(hp)
            fns[name] = (lambda n=net, o=opt, s=step, a=float(hp["alpha"]), fo=name.endswith("1st"), r=rule:
                         s(n, o, batch, alpha=a, first_order=fo, **r))
    return fns


# ------------------------------------------------------------------------------------------------ memory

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
    before = common.peak_rss_bytes()
    t0 = time.perf_counter()
    for _ in range(int(spec["steps"])):
        dml_step(model, optimizer, batch, alpha=float(hp["alpha"]), first_order=bool(spec["first_order"]))
    common.synchronize(dev)
    seconds = (time.perf_counter() - t0) / max(1, int(spec["steps"]))
    cuda_peak = torch.cuda.max_memory_allocated(dev) if dev.type == "cuda" else None
    return {"peak_rss_bytes": common.peak_rss_bytes(), "rss_before_steps_bytes": before,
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
        got = common.rss_of(proc.pid)
        if got is not None:
            seen = max(seen, got[1])
        if time.perf_counter() - t0 > timeout:
            reason = f"did not finish within {timeout:g} s"
        elif rss_cap_gib is not None and got is not None and got[0] > rss_cap_gib * common.GIB:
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
    from data_prep.worlds import generate_vkitti2
    from metacomp_lite.method.data import load_sequences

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


# ------------------------------------------------------------------------------------------------ run

def run(*, profile: str = "quick", repeats: int = 3, warmup: int = 1, threads: int = 2, device: str = "cpu",
        seed: int = 0, height: int | None = None, width: int | None = None, batch: int | None = None,
        model_width: float | None = None, memory_steps: int = 2, paper_memory: bool = False,
        paper_timeout: float = 60.0, paper_rss_cap_gib: float = 8.0) -> dict[str, Any]:
    """Measure the meta-step / baseline-step ratios and the DML peak memory; return the result dict.

    Args:
        profile, repeats, warmup, threads, device, seed, height, width, batch, model_width: as
            :func:`bench_data.run`.
        memory_steps: DML steps of the memory subprocess (0: no memory measurement).
        paper_memory: also try the paper's size in a subprocess (for information).
        paper_timeout: seconds allowed to the paper-size subprocess.
        paper_rss_cap_gib: the paper-size subprocess is killed above this resident memory.
    Returns:
        the JSON-able result (:func:`common.result`): step times in seconds, memory in GiB.
    """
    dev = common.setup(threads=threads, seed=seed, device=device)
    env = common.environment(dev)
    prof = common.load_profile(profile)
    sz = common.sizes(prof, height=height, width=width, batch=batch)
    settings = {"repeats": repeats, "warmup": warmup, "seed": seed, **sz,
                "model": common.model_config(prof, model_width=model_width),
                "alpha": {m: prof["train"][m]["alpha"] for m in ("bml", "dml")},
                "profile_first_order": prof["train"]["dml"]["first_order"], "memory_steps": memory_steps}
    notes: list[str] = []

    model = common.bench_model(prof, seed=seed, model_width=model_width, device=dev)
    batch_t = common.synthetic_batch(sz["batch"], sz["height"], sz["width"], seed=seed, device=dev)
    samples = common.interleaved(_steps(model, prof, batch_t), repeats=repeats, warmup=warmup, device=dev)
    measurements = {f"{k}_step": common.timing(samples[k], "s/step") for k in CONTENDERS}
    ratios = {f"{k}_over_lf": common.paired_ratio(samples[k], samples["lf"]) for k in CONTENDERS if k != "lf"}
    ratios_min = {f"{k}_over_lf": common.min_ratio(samples[k], samples["lf"]) for k in CONTENDERS if k != "lf"}

    if memory_steps > 0:
        spec = {"profile": profile, "threads": threads, "seed": seed, "device": device, **sz,
                "model_width": model_width, "steps": memory_steps,
                "first_order": bool(prof["train"]["dml"]["first_order"])}
        mem = measure_memory(spec)
        cache = frame_cache_bytes(prof, seed=seed)
        cache_total = cache[0] if cache else 0
        measurements["dml_peak_rss"] = common.quantity(
            mem["peak_rss_bytes"] / common.GIB, "GiB",
            rss_before_steps_gib=mem["rss_before_steps_bytes"] / common.GIB,
            steps=mem["steps"], seconds_per_step=mem["seconds_per_step"],
            order="first" if spec["first_order"] else "second",
            cuda_peak_gib=None if mem["cuda_peak_bytes"] is None else mem["cuda_peak_bytes"] / common.GIB)
        measurements["frame_cache"] = common.quantity(
            cache_total / common.GIB, "GiB", bytes_per_frame=cache[1] if cache else None,
            frames=cache[2] if cache else 0)
        ratios["dml_training_peak_gib"] = (mem["peak_rss_bytes"] + cache_total) / common.GIB
        notes.append("dml_training_peak_gib = peak RSS of a subprocess running DML steps on a synthetic batch "
                     "+ the FrameCache of the whole vkitti-like training world")
    else:
        notes.append("memory not measured (--memory-steps 0)")

    paper = common.load_profile("paper")
    psz = common.sizes(paper)
    if paper_memory:
        pspec = {"profile": "paper", "threads": threads, "seed": seed, "device": device, **psz,
                 "model_width": None, "steps": 1, "first_order": bool(paper["train"]["dml"]["first_order"])}
        pm = measure_memory(pspec, timeout=paper_timeout, rss_cap_gib=paper_rss_cap_gib)
        if pm["finished"]:
            measurements["paper_dml_peak_rss"] = common.quantity(pm["peak_rss_bytes"] / common.GIB, "GiB",
                                                                 seconds_per_step=pm["seconds_per_step"], **psz)
        else:
            measurements["paper_dml_peak_rss_lower_bound"] = common.quantity(pm["peak_rss_bytes"] / common.GIB,
                                                                             "GiB", **psz)
            notes.append(f"paper size: the DML step {pm['reason']}; the value is the highest RSS seen (a lower "
                         "bound)")
    else:
        pix = (psz["batch"] * psz["height"] * psz["width"]) / (sz["batch"] * sz["height"] * sz["width"])
        wr = paper["model"]["width"] / common.model_config(prof, model_width=model_width)["width"]
        notes.append(f"paper size (ResNet-{paper['model']['layers']} width {paper['model']['width']:g}, batch "
                     f"{psz['batch']}, {psz['height']}x{psz['width']}) skipped: {pix:.0f}x the pixels per batch "
                     f"and {wr:g}x the channels (~{wr * wr:.0f}x the conv FLOPs per pixel) of this run, so one DML "
                     f"step would take hours on this CPU; --paper-memory tries it under a time limit")
    return common.result(NAME, env=env, profile=profile, settings=settings, measurements=measurements,
                         ratios=ratios, ratios_min=ratios_min, notes=notes)


def add_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of this benchmark (besides :func:`common.add_common_args`)."""
    parser.add_argument("--memory-steps", type=int, default=2, help="DML steps of the memory subprocess (0: off)")
    parser.add_argument("--paper-memory", action="store_true", help="also try the paper's size (for information)")
    parser.add_argument("--paper-timeout", type=float, default=60.0, help="seconds for the paper-size try")
    parser.add_argument("--paper-rss-cap-gib", type=float, default=8.0, help="RSS cap of the paper-size try")
    return parser


def options_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """This benchmark's own options as :func:`run` keywords."""
    if args.memory_steps < 0:
        raise ValueError(f"--memory-steps must be >= 0, got {args.memory_steps}")
    return {"memory_steps": args.memory_steps, "paper_memory": args.paper_memory,
            "paper_timeout": args.paper_timeout, "paper_rss_cap_gib": args.paper_rss_cap_gib}


def main(argv: list[str] | None = None) -> int:
    """CLI: run the benchmark, write ``<out>/bench_train.json``, print the table (or be the memory child)."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--memory-child"]:
        print(json.dumps(memory_child(json.loads(argv[1]))))
        return 0
    return common.cli_main(__doc__, run, argv, add_args=add_args, options_from_args=options_from_args)


if __name__ == "__main__":
    raise SystemExit(main())
