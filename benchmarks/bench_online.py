"""Benchmark "Online adaptation": one adapted frame (``dml`` and ``lf``) over plain inference on the same frame.

The adapted frame is timed as :func:`metacomp_lite.method.online.adapt_online` itself times it (its per-frame
``seconds`` column: batching, the pre-update prediction, the adaptation step(s), scoring) on an in-memory
video of identical synthetic frames at the profile's resolution, with the profile's online learning rate and
steps per frame; frame 0 of each video is not adapted and is left out. Inference is
``metacomp_lite.method.online.predict`` (CoarseNet then DepthNet, no PoseNet) under ``torch.no_grad`` in eval mode
on the same frame. ``none``-mode frames of ``adapt_online`` (inference plus scoring) are reported for
information. The contenders run round-robin, one video each per round; a ratio is the median over rounds
of the ratio of the round's median frame times. Goals: dml frame <= 3.5 x inference, lf frame <= 3.0 x
inference (a step is a forward plus a backward, so the floor is about 3x).

Run: ``python benchmarks/bench_online.py --profile quick``.
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import common  # noqa: E402
from metacomp_lite.method import online  # noqa: E402

NAME = "bench_online"
#: every value must be <= max (docs/decisions.md, Benchmarks: "Online adaptation"); none_frame_over_inference has none
GOALS = {"dml_step_over_inference": {"max": 3.5, "unit": "ratio"},
         "lf_step_over_inference": {"max": 3.0, "unit": "ratio"}}


def run(*, profile: str = "quick", repeats: int = 3, warmup: int = 1, threads: int = 2, device: str = "cpu",
        seed: int = 0, height: int | None = None, width: int | None = None, batch: int | None = None,
        model_width: float | None = None, frames: int = 4) -> dict[str, Any]:
    """Measure per-frame online adaptation against inference; return the result dict.

    Args:
        profile, repeats, warmup, threads, device, seed, height, width, model_width: as :func:`bench_data.run`
            (``batch`` is accepted and ignored: online adaptation works on one frame).
        frames: frames of each synthetic video (``frames - 1`` adapted frames per round).
    Returns:
        the JSON-able result (:func:`common.result`); times in seconds per frame.
    """
    del batch  # one frame at a time
    if frames < 2:
        raise ValueError(f"bench_online needs at least 2 frames per video (frame 0 is not adapted), got {frames}")
    dev = common.setup(threads=threads, seed=seed, device=device)
    env = common.environment(dev)
    prof = common.load_profile(profile)
    sz = common.sizes(prof, height=height, width=width)
    hp = dict(prof["online"])
    settings = {"repeats": repeats, "warmup": warmup, "seed": seed, "height": sz["height"], "width": sz["width"],
                "frames": frames, "lr": hp["lr"], "steps_per_frame": hp["steps_per_frame"], "preset": "kitti",
                "model": common.model_config(prof, model_width=model_width)}

    model = common.bench_model(prof, seed=seed, model_width=model_width, device=dev)
    frame = common.synthetic_frame(sz["height"], sz["width"], seed=seed)
    seq = common.FrameSequence(frame, frames)

    def adapted(mode: str, skip_first: bool):
        def fn() -> list[float]:
            rows, _ = online.adapt_online(model, seq, mode, hp["lr"], steps_per_frame=hp["steps_per_frame"],
                                          preset="kitti", device=dev)
            return [float(r["seconds"]) for r in (rows[1:] if skip_first else rows)]
        return fn

    net = copy.deepcopy(model).eval()
    cur = {k: (v.unsqueeze(0).to(dev) if torch.is_tensor(v) else v) for k, v in frame.items()}

    def inference() -> list[float]:
        out = []
        for _ in range(frames - 1):
            with torch.no_grad():
                common.synchronize(dev)
                t0 = time.perf_counter()
                online.predict(net, cur)
                common.synchronize(dev)
            out.append(time.perf_counter() - t0)
        return out

    fns = {"inference": inference, "dml": adapted("dml", True), "lf": adapted("lf", True),
           "none": adapted("none", False)}
    samples = common.interleaved(fns, repeats=repeats, warmup=warmup, device=dev)
    measurements = {
        "inference": common.timing(samples["inference"], "s/frame",
                                   what="online.predict under no_grad, eval mode"),
        "dml_frame": common.timing(samples["dml"], "s/frame", what="adapt_online mode dml, adapted frame"),
        "lf_frame": common.timing(samples["lf"], "s/frame", what="adapt_online mode lf, adapted frame"),
        "none_frame": common.timing(samples["none"], "s/frame",
                                    what="adapt_online mode none (inference + scoring)"),
    }
    keys = {"dml_step_over_inference": "dml", "lf_step_over_inference": "lf", "none_frame_over_inference": "none"}
    ratios = {k: common.paired_ratio(samples[m], samples["inference"]) for k, m in keys.items()}
    ratios_min = {k: common.min_ratio(samples[m], samples["inference"]) for k, m in keys.items()}
    notes = ["adapted frames include adapt_online's scoring of the frame; none_frame_over_inference shows "
             "that overhead"]
    return common.result(NAME, env=env, profile=profile, settings=settings, measurements=measurements,
                         ratios=ratios, ratios_min=ratios_min, notes=notes, goals=GOALS)


def add_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of this benchmark (besides :func:`common.add_common_args`)."""
    parser.add_argument("--online-frames", type=int, default=4,
                        help="frames per synthetic video (frames - 1 adapted per round; default 4)")
    return parser


def options_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """This benchmark's own options as :func:`run` keywords."""
    return {"frames": args.online_frames}


def main(argv: list[str] | None = None) -> int:
    """CLI: run the benchmark, write ``<out>/bench_online.json``, print the table."""
    return common.cli_main(__doc__, run, argv, add_args=add_args, options_from_args=options_from_args)


if __name__ == "__main__":
    raise SystemExit(main())
