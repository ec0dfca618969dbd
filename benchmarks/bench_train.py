"""Benchmark "Training": BML and DML meta-step time over the baseline step, and the peak memory of DML training.

Speed: one baseline step (:func:`metacomp_lite.method.train.baseline_step`), one BML step and one DML step
(:func:`metacomp_lite.method.meta.bml_step` / :func:`~metacomp_lite.method.meta.dml_step`), each second order and first
order, on the same synthetic triplet batch at the profile's batch size and resolution, with the profile's
inner rule and rate alpha. Each contender has its own copy of the same initial model and its own Adam; the five are
timed round-robin, and a ratio is the median over rounds of the ratio within a round. Goals: meta step
<= 3.0 x baseline step (second order), <= 2.0 x (first order).

Memory (``train_memory.py``): a fresh subprocess builds the model, the batch and Adam, runs a few DML steps (the
profile's order) and reports its peak resident memory (``VmHWM`` of /proc/self/status, else ``ru_maxrss``). A real
training run also keeps every decoded training frame in memory (:class:`metacomp_lite.method.train.FrameCache`); that
cache is measured on one decoded vkitti-like frame at the profile's size and multiplied by the profile's frame count.
Goal: peak RSS + full frame cache <= 4 GiB. The paper's size (ResNet-34 width 1, batch 8, 352x1216) is tried
only with ``--paper-memory`` (it does not finish a step in seconds on a CPU), under a time limit and an RSS cap.

Run: ``python benchmarks/bench_train.py --profile quick``.
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import common  # noqa: E402
import train_memory  # noqa: E402
from metacomp_lite.method.meta import bml_step, dml_step  # noqa: E402
from metacomp_lite.method.train import baseline_step  # noqa: E402

NAME = "bench_train"
CONTENDERS = ("lf", "bml_2nd", "bml_1st", "dml_2nd", "dml_1st")
#: every value must be <= max (docs/decisions.md, Benchmarks: "Training")
GOALS = {"bml_2nd_over_lf": {"max": 3.0, "unit": "ratio"}, "dml_2nd_over_lf": {"max": 3.0, "unit": "ratio"},
         "bml_1st_over_lf": {"max": 2.0, "unit": "ratio"}, "dml_1st_over_lf": {"max": 2.0, "unit": "ratio"},
         "dml_training_peak_gib": {"max": 4.0, "unit": "GiB"}}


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
        memory, ratios["dml_training_peak_gib"] = train_memory.dml_training_peak(spec, prof, seed=seed)
        measurements.update(memory)
        notes.append("dml_training_peak_gib = peak RSS of a subprocess running DML steps on a synthetic batch "
                     "+ the FrameCache of the whole vkitti-like training world")
    else:
        notes.append("memory not measured (--memory-steps 0)")
    paper, paper_notes = train_memory.paper_size(prof, sz, model_width=model_width, threads=threads, seed=seed,
                                                 device=device, measure=paper_memory, timeout=paper_timeout,
                                                 rss_cap_gib=paper_rss_cap_gib)
    measurements.update(paper)
    notes += paper_notes
    return common.result(NAME, env=env, profile=profile, settings=settings, measurements=measurements,
                         ratios=ratios, ratios_min=ratios_min, notes=notes, goals=GOALS)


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
    """CLI: run the benchmark, write ``<out>/bench_train.json``, print the table."""
    return common.cli_main(__doc__, run, argv, add_args=add_args, options_from_args=options_from_args)


if __name__ == "__main__":
    raise SystemExit(main())
