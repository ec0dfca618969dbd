"""What DepthNet adds to its CoarseNet map, per target, and what DepthNet's width buys (notebook 02).

- :func:`depthnet_gain` / :func:`figure_depthnet_gain`: from the result store, per target of Tables I, II and V,
  the RMSE / MAE (mm) of the L_f model's final depth without online adaptation beside the same model's
  ``CoarseNet only (L_f)`` map, with the ``nearest`` and ``classical`` fills of the same frames as horizontal
  marks; the gain is ``1 - final / coarse`` (positive: DepthNet improves its input map); beside them the same
  model's final depth under the held-out correction gate (:mod:`metacomp_lite.method.correction_gate`, not in the
  paper), where the store has it.
- :func:`depthnet_gain_seeds`: the same gain for Table I's two targets per trained model (seed), with a Student-t
  interval over the seeds and its verdict against a bar (the DepthNet issue's 10 %) and against 0 (notebook 11, at as
  many seeds as the many-seeds study trains).
- :func:`figure_capacity` / :func:`write_capacity_figure`: RMSE on the kitti-like *train* videos against the CPU
  seconds of training, one line per DepthNet width, from ``curves.csv`` of ``scripts/depthnet_factors.py
  --curve`` (every kept checkpoint of each width run; the final depth solid, its CoarseNet map dotted, the
  nearest fill dashed).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from ..method import atomic
from ..method.defaults import TEST_DENSITY, TRAIN_DENSITY
from ..study.result_store import ANY, REFERENCE_SOURCE, index_store, select
from . import statistics as C

__all__ = ["GAIN_TARGETS", "GAIN_BAR_PCT", "depthnet_gain", "depthnet_gain_seeds", "figure_depthnet_gain",
           "figure_capacity", "write_capacity_figure",
           "CAPACITY_CAPTION"]

#: The targets of :func:`depthnet_gain`: (title, selection of the model cells, conditions averaged over).
GAIN_TARGETS: tuple[tuple[str, dict[str, Any], tuple[str, ...]], ...] = (
    ("Table I: kitti-like val", dict(source="vkitti2", target="kitti", train_density=TRAIN_DENSITY,
                                     test_density=None), ("",)),
    ("Table I: real KITTI", dict(source="vkitti2", target="kitti_real", train_density=TRAIN_DENSITY,
                                 test_density=None), ("",)),
    ("Table II: void -> kitti-like", dict(source="void", target="kitti", train_density=ANY, test_density=None),
     ("",)),
    ("Table V: kitti -> vkitti-like Scene01", dict(source="kitti", target="vkitti2", train_density=ANY,
                                                   test_density=TEST_DENSITY, native_as=TEST_DENSITY),
     ("clone", "fog", "morning", "overcast", "rain", "sunset")),
)

#: the DepthNet issue's bar on the kitti-like val videos: the final depth >= 10 % lower RMSE than its CoarseNet map
GAIN_BAR_PCT = 10.0

CAPACITY_CAPTION = ("RMSE (mm) on the kitti-like train videos (never the reported ones) against the CPU seconds of "
                    "training (one core), quick L_f run of each DepthNet width (solid: final depth; dotted: its "
                    "CoarseNet map; dashed: nearest fill). Source: scripts/depthnet_factors.py --curve.")


def _mean_over(store: Any, label: str, where: dict[str, Any], conditions: tuple[str, ...],
               metric: str) -> float:
    """Mean over seeds of the mean over ``conditions`` (a seed counts only with every condition)."""
    per_seed: dict[int, list[float]] = {}
    for c in conditions:
        for r in select(store, label, **where, condition=c).itertuples(index=False):
            v = float(getattr(r, metric))
            if math.isfinite(v):
                per_seed.setdefault(int(r.seed), []).append(v)
    full = [float(np.mean(v)) for v in per_seed.values() if len(v) == len(conditions)]
    return float(np.mean(full)) if full else math.nan


def depthnet_gain(store: pd.DataFrame, *, method: str = "L_f") -> pd.DataFrame:
    """Per target of :data:`GAIN_TARGETS`: final depth of ``method`` (no OA) vs its CoarseNet map and the fills, and the
    same model's final depth under the held-out correction gate (``method (gated)``, :mod:`metacomp_lite.method.
    correction_gate`).

    Returns:
        one row per (target, metric in rmse / mae): ``final``, ``coarse``, ``gated``, ``nearest``, ``classical`` (mm;
        NaN when not in the store), ``gain_pct`` = 100 (1 - final / coarse), ``gain_gated_pct`` = 100 (1 - gated /
        coarse), ``final_over_nearest`` and ``gated_over_nearest``.
    """
    st = index_store(store)
    rows = []
    for title, where, conds in GAIN_TARGETS:
        fill_where = {**where, "source": REFERENCE_SOURCE, "train_density": ANY}
        for metric in ("rmse", "mae"):
            v = {"final": _mean_over(st, method, where, conds, metric),
                 "coarse": _mean_over(st, f"CoarseNet only ({method})", where, conds, metric),
                 "gated": _mean_over(st, f"{method} (gated)", where, conds, metric),
                 "nearest": _mean_over(st, "nearest", fill_where, conds, metric),
                 "classical": _mean_over(st, "classical", fill_where, conds, metric)}
            rows.append({"target": title, "metric": metric, **v,
                         "gain_pct": 100 * (1 - v["final"] / v["coarse"]) if v["coarse"] else math.nan,
                         "gain_gated_pct": 100 * (1 - v["gated"] / v["coarse"]) if v["coarse"] else math.nan,
                         "final_over_nearest": v["final"] / v["nearest"] if v["nearest"] else math.nan,
                         "gated_over_nearest": v["gated"] / v["nearest"] if v["nearest"] else math.nan})
    return pd.DataFrame(rows)


def _vs(lo: float, hi: float, level: float) -> str:
    """Where the interval ``[lo, hi]`` lies against ``level``: ``"above"``, ``"below"`` or ``"undecided"``."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "undecided"
    return "above" if lo > level else "below" if hi < level else "undecided"


def depthnet_gain_seeds(store: pd.DataFrame, seeds: list[int], *, method: str = "L_f", metric: str = "rmse",
                        bars: Mapping[str, float] | None = None,
                        targets: tuple[str, ...] = ("Table I: kitti-like val", "Table I: real KITTI"),
                        level: float = C.LEVEL) -> pd.DataFrame:
    """What DepthNet adds over its own CoarseNet map per trained model: ``100 (1 - final / coarse)`` of ``metric``
    (``method`` without OA against ``CoarseNet only (method)``, the same frames) at every seed of ``seeds`` that the
    store holds both cells for, on each of ``targets`` (titles of :data:`GAIN_TARGETS` with one condition); and the
    same for the model's final depth under the held-out correction gate (``method (gated)``) where the store has it.

    Returns one row per target and output (``output``: ``"final"``, then ``"gated"`` when any seed has it): ``seeds``
    (how many), ``final`` / ``coarse`` (mm, means over those seeds),
    ``gain_of_means_pct`` (the figure's number: 1 - mean final / mean coarse), ``gain_pct`` (the mean of the per-seed
    gains) and its Student-t interval ``lo`` / ``hi`` at ``level`` over the seeds (the trained model is the unit:
    :func:`metacomp_lite.reporting.statistics.paired_interval`, ``interval="seeds"``), ``per_seed`` (the gains, %),
    ``bar_pct`` (the target's bar: ``bars[target]``, default :data:`GAIN_BAR_PCT` on the kitti-like val videos and 0,
    "not worse than its map", on every other target), ``vs_bar`` / ``vs_zero`` (``"above"``, ``"below"`` or
    ``"undecided"``: the interval against the bar and against 0).
    """
    bars = {"Table I: kitti-like val": GAIN_BAR_PCT} if bars is None else dict(bars)
    st = index_store(store)
    wanted = {t: (w, c) for t, w, c in GAIN_TARGETS}
    rows = []
    for title in targets:
        if title not in wanted or len(wanted[title][1]) != 1:
            raise ValueError(f"depthnet_gain_seeds: {title!r} is not a one-condition target of GAIN_TARGETS "
                             f"({[t for t, _, c in GAIN_TARGETS if len(c) == 1]})")
        where, (cond,) = wanted[title]
        final, coarse, gated = ({int(r.seed): float(getattr(r, metric))
                                 for r in select(st, label, **where, condition=cond).itertuples(index=False)}
                                for label in (method, f"CoarseNet only ({method})", f"{method} (gated)"))
        for output, scored in (("final", final), ("gated", gated)):
            both = [s for s in seeds if s in scored and s in coarse
                    and math.isfinite(scored[s]) and math.isfinite(coarse[s]) and coarse[s] > 0]
            if output == "gated" and not both:
                continue
            gains = pd.Series([100 * (1 - scored[s] / coarse[s]) for s in both],
                              index=pd.MultiIndex.from_tuples([("all", s) for s in both], names=["video", "seed"]),
                              dtype=float)
            ci = C.paired_interval(gains, interval="seeds", level=level)
            f_mean = float(np.mean([scored[s] for s in both])) if both else math.nan
            c_mean = float(np.mean([coarse[s] for s in both])) if both else math.nan
            rows.append({"target": title, "output": output, "metric": metric, "seeds": len(both), "final": f_mean,
                         "coarse": c_mean, "gain_of_means_pct": 100 * (1 - f_mean / c_mean) if both else math.nan,
                         "gain_pct": ci["est"], "lo": ci["lo"], "hi": ci["hi"], "bar_pct": bars.get(title, 0.0),
                         "vs_bar": _vs(ci["lo"], ci["hi"], bars.get(title, 0.0)),
                         "vs_zero": _vs(ci["lo"], ci["hi"], 0.0),
                         "per_seed": " ".join(f"{g:+.2f}" for g in gains.to_numpy())})
    return pd.DataFrame(rows)


def figure_depthnet_gain(gain: pd.DataFrame, *, metrics: tuple[str, ...] = ("rmse", "mae")) -> Figure:
    """Bars per target: the final depth beside its CoarseNet map; the fills as short horizontal marks."""
    targets = list(dict.fromkeys(gain["target"]))
    fig = Figure(figsize=(2.1 * len(targets) + 1.5, 3.2 * len(metrics)), constrained_layout=True)
    axes = fig.subplots(len(metrics), 1, squeeze=False)[:, 0]
    x = np.arange(len(targets))
    for ax, metric in zip(axes, metrics):
        g = gain[gain["metric"] == metric].set_index("target").reindex(targets)
        gated = "gated" in g and bool(np.isfinite(g["gated"].to_numpy(dtype=float)).any())
        w = 0.27 if gated else 0.4
        at = {"coarse": x - w if gated else x - 0.2, "final": x if gated else x + 0.2, "gated": x + w}
        ax.bar(at["coarse"], g["coarse"], w, color="tab:orange", label="CoarseNet only (L_f)")
        ax.bar(at["final"], g["final"], w, color="tab:blue", label="final depth (L_f)")
        if gated:
            ax.bar(at["gated"], g["gated"], w, color="tab:green", label="final depth, gated (L_f)")
        for ref, style in (("nearest", dict(color="0.15", linestyle=":")),
                           ("classical", dict(color="0.45", linestyle="-."))):
            for i, v in enumerate(g[ref]):
                if math.isfinite(v):
                    ax.hlines(v, i - 0.45, i + 0.45, linewidth=2, label=ref if i == 0 else None, **style)
        for col, pct in (("final", "gain_pct"),) + ((("gated", "gain_gated_pct"),) if gated else ()):
            for i, (f, p) in enumerate(zip(g[col], g[pct])):
                if math.isfinite(f) and math.isfinite(p):
                    ax.annotate(f"{p:+.1f} %", (at[col][i], f), ha="center", va="bottom", fontsize=7)
        ax.set_xticks(x, [t.replace(": ", ":\n") for t in targets], fontsize=8)
        ax.set_ylabel(f"{metric.upper()} (mm)")
        ax.set_title(f"What DepthNet adds to its CoarseNet map, no OA ({metric.upper()}; label: gain vs coarse)")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    return fig


def figure_capacity(curves: pd.DataFrame, *, metric: str = "rmse") -> Figure:
    """``metric`` (mm) against the train CPU seconds, one colour per width (``curves``: the script's curves.csv)."""
    fig = Figure(figsize=(6.0, 3.8), constrained_layout=True)
    ax = fig.subplots()
    for k, (width, grp) in enumerate(curves.sort_values(["width", "step"]).groupby("width", sort=True)):
        frac = f"1/{round(1 / width)}" if width < 1 else f"{width:g}"
        ax.plot(grp["train_cpu_s"], grp[f"{metric}_final"], color=f"C{k}", marker="o", label=f"width {frac}: final")
        ax.plot(grp["train_cpu_s"], grp[f"{metric}_coarse"], color=f"C{k}", linestyle=":", marker=".",
                label=f"width {frac}: CoarseNet only")
    near = curves.get(f"{metric}_nearest")
    if near is not None and len(near):
        ax.axhline(float(near.iloc[0]), color="0.15", linestyle="--", label="nearest fill")
    ax.set_xlim(left=0)
    ax.set_xlabel("training CPU seconds (one core)")
    ax.set_ylabel(f"{metric.upper()} (mm), kitti-like train videos")
    ax.set_title("DepthNet capacity: error against training compute")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def write_capacity_figure(curves_csv: str | os.PathLike, figures_dir: str | os.PathLike,
                          name: str = "figure_capacity", *, recipe: str | None = None) -> list[Path]:
    """Write ``name.png`` / ``.pdf`` (:func:`figure_capacity`) and ``name.csv`` (the curve, with its provenance
    as a first comment line: :data:`CAPACITY_CAPTION`, then ``recipe``, the runs' recipe in words, if given) into
    ``figures_dir``."""
    from .paper_figures import save_figure  # noqa: PLC0415

    curves = pd.read_csv(curves_csv, comment="#")
    out = Path(figures_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = save_figure(figure_capacity(curves), out / name, dpi=130)
    path = out / f"{name}.csv"
    caption = CAPACITY_CAPTION if recipe is None else f"{CAPACITY_CAPTION} Recipe: {recipe}"
    atomic.write_text(path, f"# {caption}\n" + curves.to_csv(index=False))
    return [*paths, path]
