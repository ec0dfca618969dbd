"""Benchmark "Data": procedural world generation time per frame against one baseline training step per frame.

For each world (vkitti-like: every condition is a frame, so a scene of N frames under six conditions is 6N
frames; kitti-like; void-like) the profile's whole world spec is generated into a temporary folder (rendering
and writing the files, as ``data_prep.worlds.generate_all`` does) and its wall time is divided by the number
of frames written. The reference is one L_f baseline step (:func:`metacomp_lite.method.train.baseline_step`) on a
synthetic batch at the profile's batch size and resolution, divided by the batch size. All four are timed
round-robin; a ratio is the median over rounds of the ratio within a round. Goal: generation per frame
<= 0.1 x training step per frame.

Run: ``python benchmarks/bench_data.py --profile quick``.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import common  # noqa: E402
from data_prep.worlds import generate_kitti, generate_vkitti2, generate_void  # noqa: E402
from metacomp_lite.method.train import baseline_step  # noqa: E402

NAME = "bench_data"
WORLDS: dict[str, Callable[..., dict[str, Any]]] = {"vkitti2": generate_vkitti2, "kitti": generate_kitti,
                                                    "void": generate_void}
#: every value must be <= max (docs/decisions.md, Benchmarks: "Data")
GOALS = {f"gen_{k}_over_lf_frame": {"max": 0.1, "unit": "ratio"} for k in WORLDS}


def _generation(kind: str, spec: dict[str, Any], seed: int, scratch: Path, frames_seen: dict[str, int]):
    """A callable that generates one world into a fresh folder and returns [seconds per frame]."""

    def run() -> list[float]:
        root = Path(tempfile.mkdtemp(prefix=f"{kind}-", dir=scratch))
        try:
            t0 = time.perf_counter()
            summary = WORLDS[kind](root, seed=seed, **spec)
            seconds = time.perf_counter() - t0
        finally:
            shutil.rmtree(root, ignore_errors=True)
        frames = int(summary["frames"])
        if frames < 1:
            raise ValueError(f"bench_data: the {kind} spec {spec} generated no frames")
        frames_seen[kind] = frames
        return [seconds / frames]

    return run


def run(*, profile: str = "quick", repeats: int = 3, warmup: int = 1, threads: int = 2, device: str = "cpu",
        seed: int = 0, height: int | None = None, width: int | None = None, batch: int | None = None,
        model_width: float | None = None) -> dict[str, Any]:
    """Measure world generation per frame and the baseline step per frame; return the result dict.

    Args:
        profile: profile name; its ``data`` section gives the worlds' sizes (a profile without worlds, such as
            ``paper``, gives a result with no ratios and a note).
        repeats, warmup: timed and discarded rounds.
        threads, device, seed: see :func:`common.setup`.
        height, width, batch, model_width: overrides of the training step's resolution, batch size and model
            width (the worlds keep the profile's sizes).
    Returns:
        the JSON-able result (:func:`common.result`); times in seconds per frame.
    """
    dev = common.setup(threads=threads, seed=seed, device=device)
    env = common.environment(dev)
    prof = common.load_profile(profile)
    sz = common.sizes(prof, height=height, width=width, batch=batch)
    specs = {k: dict(prof["data"][k]) for k in WORLDS if k in prof["data"]}
    settings = {"repeats": repeats, "warmup": warmup, "seed": seed, **sz, "model": common.model_config(
        prof, model_width=model_width), "worlds": specs}
    notes: list[str] = []
    if not specs:
        notes.append(f"profile {profile!r} has no procedural worlds; nothing to measure")
        return common.result(NAME, env=env, profile=profile, settings=settings, measurements={}, ratios={},
                             notes=notes, goals=GOALS)

    model = common.bench_model(prof, seed=seed, model_width=model_width, device=dev)
    optimizer = torch.optim.Adam(model.parameters(), lr=prof["train"]["lf"]["lr"])
    batch_t = common.synthetic_batch(sz["batch"], sz["height"], sz["width"], seed=seed, device=dev)

    def lf_step() -> list[float]:
        seconds = common.time_call(lambda: baseline_step(model, optimizer, batch_t), dev)
        return [seconds / sz["batch"]]

    frames_seen: dict[str, int] = {}
    with tempfile.TemporaryDirectory(prefix="bench_data-") as scratch:
        fns: dict[str, Callable[[], Any]] = {f"gen_{k}": _generation(k, s, seed, Path(scratch), frames_seen)
                                              for k, s in specs.items()}
        fns["lf_step"] = lf_step
        samples = common.interleaved(fns, repeats=repeats, warmup=warmup, device=dev)

    measurements = {"lf_step_per_frame": common.timing(samples["lf_step"], "s/frame", batch=sz["batch"])}
    ratios, ratios_min = {}, {}
    for k in specs:
        measurements[f"gen_{k}_per_frame"] = common.timing(samples[f"gen_{k}"], "s/frame",
                                                           frames_per_run=frames_seen.get(k))
        ratios[f"gen_{k}_over_lf_frame"] = common.paired_ratio(samples[f"gen_{k}"], samples["lf_step"])
        ratios_min[f"gen_{k}_over_lf_frame"] = common.min_ratio(samples[f"gen_{k}"], samples["lf_step"])
    if "vkitti2" in specs:
        notes.append("vkitti2 frames count every condition as a frame (frames x conditions images)")
    return common.result(NAME, env=env, profile=profile, settings=settings, measurements=measurements,
                         ratios=ratios, ratios_min=ratios_min, notes=notes, goals=GOALS)


def main(argv: list[str] | None = None) -> int:
    """CLI: run the benchmark, write ``<out>/bench_data.json``, print the table."""
    return common.cli_main(__doc__, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
