"""The helpers that several benchmarks share: settings and command line, the profile's model and synthetic
inputs, timing side by side, and the result (its JSON file and the ratio/goal table).

Every benchmark measures a *ratio* of two costs in the same process, on the same inputs, with the two (or
more) contenders timed round-robin ("interleaved"): round r runs each contender once and the first
``warmup`` rounds are discarded. The reported ratio is the median over the remaining ``repeats`` rounds of
the ratio within a round (:func:`paired_ratio`); a slow phase of the machine (other processes) then hits
both parts of a ratio alike. The ratio of the minimum times (:func:`min_ratio`) is reported beside it as
a cross-check: on a loaded machine the two disagree, and the load average is recorded to say so.

Only what at least two benchmarks use lives here; each benchmark keeps its own goals (``GOALS``, passed to
:func:`result`) and its own helpers. The scripts import this file as ``common`` (they put ``benchmarks/`` on
``sys.path``); ``benchmarks/`` is not a package.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time
from pathlib import Path
from typing import Any, Callable

import torch
import torch.nn.functional as F

from metacomp_lite.method import atomic
from metacomp_lite.method.model import build_model
from metacomp_lite.method.utils import resolve_device, seed_everything
from metacomp_lite.study.profiles import get_profile

# ------------------------------------------------------------------------------------ settings and model

def add_common_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the options every benchmark script shares (``run_all.py`` passes them on to each benchmark).

    Options: ``--profile`` (sizes and hyper-parameters), ``--out`` (folder of the JSON results),
    ``--repeats`` / ``--warmup`` (timed and discarded rounds), ``--threads`` (torch intra-op threads),
    ``--device``, ``--seed``, and overrides of the profile's model width, training/online resolution and batch
    size (for a tiny smoke run; the JSON records the values used).
    """
    parser.add_argument("--profile", default="quick", help="profile of metacomp_lite.study.profiles (default quick)")
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"),
                        help="folder for <name>.json (default benchmarks/results)")
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds (median over them; default 3)")
    parser.add_argument("--warmup", type=int, default=1, help="rounds run first and discarded (default 1)")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default 2)")
    parser.add_argument("--device", default="cpu", help="cpu (default), cuda or auto")
    parser.add_argument("--seed", type=int, default=0, help="seed of the weights and the synthetic inputs")
    parser.add_argument("--height", type=int, default=None, help="override the training/online image height")
    parser.add_argument("--width", type=int, default=None, help="override the training/online image width")
    parser.add_argument("--batch", type=int, default=None, help="override the training batch size")
    parser.add_argument("--model-width", type=float, default=None,
                        help="override the profile's DepthNet and PoseNet channel multiplier")
    return parser


def settings_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The shared options of :func:`add_common_args` as a plain dict (the keywords of every ``run``)."""
    if args.repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {args.repeats}")
    if args.warmup < 0:
        raise ValueError(f"--warmup must be >= 0, got {args.warmup}")
    if args.threads < 1:
        raise ValueError(f"--threads must be >= 1, got {args.threads}")
    return {"profile": args.profile, "repeats": args.repeats, "warmup": args.warmup, "threads": args.threads,
            "device": args.device, "seed": args.seed, "height": args.height, "width": args.width,
            "batch": args.batch, "model_width": args.model_width}


def setup(*, threads: int = 2, seed: int = 0, device: str = "cpu") -> torch.device:
    """Fix the thread count and seed everything as :func:`metacomp_lite.method.train.train` does.

    ``seed_everything`` also turns on ``torch.use_deterministic_algorithms`` (what a training run uses), so
    the timed code runs in the same mode as in the real pipeline.

    Returns:
        the torch device of the benchmark.
    """
    torch.set_num_threads(int(threads))
    seed_everything(int(seed))
    return resolve_device(device)


def environment(device: torch.device) -> dict[str, Any]:
    """What a result depends on besides the code: torch version, thread count, device, CPU, Python, and the
    machine's 1-minute load average now (other processes inflate wall-clock times)."""
    return {"torch": torch.__version__, "threads": torch.get_num_threads(), "device": str(device),
            "cpu": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "loadavg_start": load_average()}


def sizes(profile: dict[str, Any], *, height: int | None = None, width: int | None = None,
          batch: int | None = None) -> dict[str, int]:
    """Training/online resolution and batch size of a profile (overrides win).

    The resolution is the kitti-like target's (the CPU profiles train the vkitti-like source at the same
    size); the batch size is the baseline's. The ``paper`` profile has no world sizes: its KITTI-DC crop is
    used.

    Returns:
        ``{"height", "width", "batch"}`` (pixels, pixels, triplets per step).
    """
    data = profile["data"]
    if "kitti" in data:
        h, w = int(data["kitti"]["height"]), int(data["kitti"]["width"])
    else:
        h, w = (int(v) for v in data["crop"])
    out = {"height": int(height or h), "width": int(width or w),
           "batch": int(batch or profile["train"]["lf"]["batch_size"])}
    if min(out.values()) < 1:
        raise ValueError(f"sizes must be positive, got {out}")
    return out


def model_config(profile: dict[str, Any], *, model_width: float | None = None) -> dict[str, Any]:
    """The profile's model config, with DepthNet's and PoseNet's width replaced by ``model_width`` if given."""
    cfg = dict(profile["model"])
    if model_width is not None:
        cfg["width"] = cfg["pose_width"] = float(model_width)
    return cfg


def bench_model(profile: dict[str, Any], *, seed: int = 0, model_width: float | None = None,
                device: torch.device | str = "cpu") -> torch.nn.Module:
    """The profile's MetaCompModel (with CoarseNet), weights drawn from ``seed``, in train mode on ``device``."""
    return build_model(seed=seed, **model_config(profile, model_width=model_width)).to(device)


def inner_rule_kwargs(hp: dict[str, Any]) -> dict[str, Any]:
    """The ``inner_rule`` / ``inner_floor`` keywords of ``bml_step`` / ``dml_step`` from a profile's BML/DML
    hyper-parameters (the rule the profile trains with)."""
    from metacomp_lite.method.defaults import INNER_FLOOR  # noqa: PLC0415

    return {"inner_rule": hp.get("inner_rule", "paper"), "inner_floor": float(hp.get("inner_floor", INNER_FLOOR))}


def load_profile(name: str) -> dict[str, Any]:
    """:func:`metacomp_lite.study.profiles.get_profile` (kept here so every script resolves profiles alike)."""
    return get_profile(name)


# ------------------------------------------------------------------------------------------ synthetic data

def _smooth(gen: torch.Generator, shape: tuple[int, ...], height: int, width: int) -> torch.Tensor:
    """A smooth random field (B,C,H,W) in [0, 1]: bilinear upsampling of a coarse 4x8 random grid."""
    coarse = torch.rand(*shape, 4, 8, generator=gen)
    return F.interpolate(coarse, size=(height, width), mode="bilinear", align_corners=False).clamp(0.0, 1.0)


def _intrinsics(height: int, width: int) -> torch.Tensor:
    """KITTI-like pinhole K (3,3): fx = fy = 0.58 W (KITTI: 721 px at 1242 px), principal point at the centre."""
    f = 0.58 * width
    return torch.tensor([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def synthetic_frame(height: int, width: int, *, seed: int = 0, density: float = 0.05,
                    gt_density: float = 0.3, near: float = 2.0, far: float = 80.0) -> dict[str, Any]:
    """One dataset item (unbatched) with plausible content, for timing only.

    Args:
        height, width: image size (pixels).
        seed: seed of the content.
        density: fraction of pixels with a sparse measurement.
        gt_density: fraction of pixels with ground truth.
        near, far: depth range (metres) of the smooth depth field.
    Returns:
        ``{"image": (3,H,W) in [0,1], "sparse": (1,H,W) m, "gt": (1,H,W) m, "K": (3,3) px, "frame": 0}``.
    """
    gen = torch.Generator().manual_seed(int(seed))
    image = _smooth(gen, (1, 3), height, width)[0]
    depth = near + (far - near) * _smooth(gen, (1, 1), height, width)[0]
    sparse = depth * (torch.rand(1, height, width, generator=gen) < density)
    gt = depth * (torch.rand(1, height, width, generator=gen) < gt_density)
    return {"image": image, "sparse": sparse, "gt": gt, "K": _intrinsics(height, width), "frame": 0}


def synthetic_batch(batch: int, height: int, width: int, *, seed: int = 0, density: float = 0.05,
                    device: torch.device | str = "cpu") -> dict[str, Any]:
    """A triplet batch (docs/architecture.md "Batches") of smooth random content, for timing only.

    Returns:
        ``image_prev``, ``image``, ``image_next`` (B,3,H,W) in [0,1]; ``sparse``, ``sparse_next``, ``gt``,
        ``gt_next`` (B,1,H,W) metres (0 = none); ``K`` (B,3,3) pixels.
    """
    frames = [[synthetic_frame(height, width, seed=seed * 1000 + 3 * b + k, density=density) for k in range(3)]
              for b in range(batch)]

    def stack(k: int, key: str) -> torch.Tensor:
        return torch.stack([f[k][key] for f in frames]).to(device)

    return {"image_prev": stack(0, "image"), "image": stack(1, "image"), "image_next": stack(2, "image"),
            "sparse": stack(1, "sparse"), "sparse_next": stack(2, "sparse"), "gt": stack(1, "gt"),
            "gt_next": stack(2, "gt"), "K": stack(1, "K")}


class FrameSequence:
    """An in-memory sequence (the interface of :func:`metacomp_lite.method.data.load_sequences`'s sequences):
    ``name``, ``len`` and items; here ``n`` copies of one frame (identical frames: same cost every frame)."""

    def __init__(self, frame: dict[str, Any], n: int, name: str = "synthetic") -> None:
        if n < 1:
            raise ValueError(f"FrameSequence needs at least one frame, got {n}")
        self.frame, self.n, self.name = frame, int(n), name
        self.frame_ids = list(range(self.n))

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not -self.n <= i < self.n:
            raise IndexError(f"frame {i} out of range for a sequence of {self.n}")
        return {**self.frame, "frame": i % self.n}


# ------------------------------------------------------------------------------------------------ timing

def synchronize(device: torch.device | str) -> None:
    """Wait for queued kernels on a CUDA device (no-op on CPU), so a wall-clock timer measures the work."""
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)


def time_call(fn: Callable[[], Any], device: torch.device | str = "cpu") -> float:
    """Wall-clock seconds of one call of ``fn`` (synchronised on CUDA)."""
    synchronize(device)
    t0 = time.perf_counter()
    fn()
    synchronize(device)
    return time.perf_counter() - t0


def interleaved(fns: dict[str, Callable[[], Any]], *, repeats: int, warmup: int = 1,
                device: torch.device | str = "cpu") -> dict[str, list[list[float]]]:
    """Time several contenders round-robin.

    Args:
        fns: name -> zero-argument callable. A callable may return a list of seconds (several samples it
            timed itself, e.g. per-frame times); otherwise its wall-clock time is the sample.
        repeats: rounds kept.
        warmup: rounds run first and discarded.
    Returns:
        name -> one list of samples (seconds) per kept round.
    """
    out: dict[str, list[list[float]]] = {k: [] for k in fns}
    for r in range(warmup + repeats):
        for name, fn in fns.items():
            holder: list[Any] = []
            seconds = time_call(lambda: holder.append(fn()), device)
            if r < warmup:
                continue
            got = holder[0]
            out[name].append([float(s) for s in got] if isinstance(got, list) else [seconds])
    return out


def median(xs: list[float]) -> float:
    """The median of a non-empty list of numbers."""
    if not xs:
        raise ValueError("median of no samples")
    return float(statistics.median(xs))


def flat(rounds: list[list[float]]) -> list[float]:
    """All samples of all rounds, in order."""
    return [x for r in rounds for x in r]


def timing(rounds: list[list[float]], unit: str, **extra: Any) -> dict[str, Any]:
    """A timing measurement: median and min over all samples, the samples and the per-round lists."""
    xs = flat(rounds)
    return quantity(median(xs), unit, min=min(xs), samples=xs, rounds=rounds, **extra)


def paired_ratio(num: list[list[float]], den: list[list[float]]) -> float:
    """Median over rounds of (median of the round's numerator samples / median of its denominator samples).

    Pairing within a round cancels load changes between rounds (both parts ran seconds apart).
    """
    if len(num) != len(den) or not num:
        raise ValueError(f"paired_ratio: need the same non-zero number of rounds, got {len(num)} and {len(den)}")
    return median([median(n) / median(d) for n, d in zip(num, den)])


def min_ratio(num: list[list[float]], den: list[list[float]]) -> float:
    """min(numerator samples) / min(denominator samples): the cross-check least sensitive to added load."""
    return min(flat(num)) / min(flat(den))


def load_average() -> float | None:
    """The 1-minute load average of the machine (None where the OS does not report one)."""
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return None


# ------------------------------------------------------------------------------------------------ results

def quantity(value: float, unit: str, **extra: Any) -> dict[str, Any]:
    """A measurement with its unit (and optional details such as the samples)."""
    return {"value": float(value), "unit": unit, **extra}


def result(name: str, *, env: dict[str, Any], profile: str, settings: dict[str, Any],
           measurements: dict[str, dict[str, Any]], ratios: dict[str, float],
           ratios_min: dict[str, float] | None = None, notes: list[str] | None = None,
           goals: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Assemble a benchmark's JSON: every key of ``ratios`` that has a goal in ``goals`` is checked.

    Args:
        env: :func:`environment` taken at the start (the load average is read again here, at the end).
        ratios: the reported values (timing ratios: :func:`paired_ratio`).
        ratios_min: the :func:`min_ratio` cross-check of the timing ratios. A goal counts as met only when
            both values meet it and they differ by at most 25 % (a larger difference marks the ratio, and
            the result, unreliable).
        goals: the benchmark's goals, ratio key -> ``{"max", "unit"}`` (every value must be <= max; None: none).
    Returns:
        ``{"name", "profile", "torch", "threads", "device", "environment", "settings", "measurements",
        "ratios", "ratios_min", "goals", "meets": {key: bool}, "reliable": bool, "meets_goal": all of
        them, "notes"}``.
    """
    env = {**env, "loadavg_end": load_average()}
    notes = list(notes or [])
    ratios_min = {k: float(v) for k, v in (ratios_min or {}).items()}
    loads = [v for v in (env.get("loadavg_start"), env["loadavg_end"]) if v is not None]
    if loads and max(loads) > env["threads"] + 1:
        notes.append(f"machine busy: 1-min load average up to {max(loads):.1f} with {env['threads']} benchmark "
                     f"thread(s) on {env.get('cpu_count')} CPUs; absolute times are inflated")
    disagree = [k for k, v in ratios_min.items() if k in ratios and not 0.8 <= ratios[k] / v <= 1.25]
    if disagree:
        notes.append(f"UNRELIABLE: the median-based and min-based ratios differ by more than 25 % for "
                     f"{', '.join(disagree)} (load changed between the timed parts); rerun on an idle machine")
    wanted = goals or {}
    goals = {k: wanted[k] for k in ratios if k in wanted}
    # a goal is met only when both estimators meet it and agree (a busy machine must not make a goal look met)
    meets = {k: bool(math.isfinite(ratios[k]) and ratios[k] <= g["max"] and k not in disagree
                     and ratios_min.get(k, ratios[k]) <= g["max"]) for k, g in goals.items()}
    return {"name": name, "profile": profile, "torch": env["torch"], "threads": env["threads"],
            "device": env["device"], "environment": env, "settings": settings, "measurements": measurements,
            "ratios": {k: float(v) for k, v in ratios.items()}, "ratios_min": ratios_min, "goals": goals,
            "meets": meets, "reliable": not disagree, "unreliable": disagree,
            "meets_goal": bool(meets) and all(meets.values()), "notes": notes}


def write_result(out_dir: str | os.PathLike, res: dict[str, Any]) -> Path:
    """Write ``res`` atomically to ``out_dir/<res["name"]>.json`` and return the path."""
    path = Path(out_dir) / f"{res['name']}.json"
    atomic.write_json(path, res)
    return path


def table_rows(res: dict[str, Any]) -> list[tuple[str, str, str, str, str]]:
    """(name, measured, ratio of mins, goal, meets) rows of one result, one per ratio."""
    rows = []
    for key, value in res["ratios"].items():
        goal = res["goals"].get(key)
        unit = goal["unit"] if goal else "ratio"

        def show(v: float | None) -> str:
            if v is None:
                return "-"
            text = f"{v:.3f}" if v == 0 or abs(v) >= 0.01 else f"{v:.2e}"  # small diagnostics stay readable
            return text + (" GiB" if unit == "GiB" else "x")

        unsure = key in res.get("unreliable", [])
        rows.append((f"{res['name']}: {key}", show(value), show(res.get("ratios_min", {}).get(key)),
                     f"<= {goal['max']:g}" if goal else "-",
                     ("unsure" if unsure else "yes" if res["meets"][key] else "NO") if goal else "-"))
    return rows


def format_table(results: list[dict[str, Any]]) -> str:
    """A plain-text table of the results: name, measured (median of paired per-round ratios), the ratio of
    the minimum times (cross-check), goal, meets (``NO``: missed; ``unsure``: the two estimators disagree)."""
    rows = [("name", "measured", "min-based", "goal", "meets")]
    for res in results:
        rows += table_rows(res)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------- command line

def cli_main(doc: str, run: Callable[..., dict[str, Any]], argv: list[str] | None = None, *,
             add_args: Callable[[argparse.ArgumentParser], argparse.ArgumentParser] | None = None,
             options_from_args: Callable[[argparse.Namespace], dict[str, Any]] | None = None) -> int:
    """The command line of one benchmark: parse the common (and its own) options, ``run``, write the JSON
    into ``--out``, print the table. ``doc``'s first line is the ``--help`` description."""
    parser = add_common_args(argparse.ArgumentParser(description=doc.splitlines()[0]))
    if add_args is not None:
        parser = add_args(parser)
    args = parser.parse_args(argv)
    own = options_from_args(args) if options_from_args is not None else {}
    res = run(**settings_from_args(args), **own)
    path = write_result(args.out, res)
    print(format_table([res]))
    print(f"wrote {path}")
    return 0

