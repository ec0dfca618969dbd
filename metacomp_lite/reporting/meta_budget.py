"""The meta-budget curve (notebook 10): what BML and DML gain over their control as meta-training's share grows.

Every point is one share of the same number of updates (the profile's ``budget`` variants and its own BML/DML): BML
and DML continue the L_f run's checkpoint at step N for the remaining steps (or, at 100 %, train from scratch for all
of them), so the L_f run itself, adapted online, is the control of every point. A point is the paired difference
``X+OA - L_f+OA`` in RMSE (mm) with the claims' interval over the seeds
(:func:`metacomp_lite.reporting.statistics.compare`) and, as for every comparison of two trained models, the noise
floor: the larger of the null row's (:func:`metacomp_lite.reporting.paper_tables.noise_floor`) and, given the
measurement of ``make rerun-check`` (``rerun_noise``), the rerun floor of the supplementary table's setting, as the
many-seeds study decides (:func:`metacomp_lite.reporting.paper_claims.floor_fn`); the verdict with the null floor alone
stands beside it.
The floor is drawn as a band around 0. Files: ``figure_meta_budget.{csv,png,pdf}``.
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
from . import statistics as C
from ..method.defaults import TRAIN_DENSITY
from ..study.run_specs import row_label
from ..study.result_store import index_store, select
from .paper_claims import floor_fn
from .paper_tables import CONTROL_ROW, noise_floor, table_supplementary

__all__ = ["FIGURE_NAME", "meta_budget_frame", "plot_meta_budget", "write_meta_budget"]

FIGURE_NAME = "figure_meta_budget"
_COLOURS = {"BML": "tab:green", "DML": "tab:red"}
#: the rerun measurement whose floors apply: the supplementary table's (Table I's setting with the null row)
RERUN_TABLE = "table_s1"


def meta_budget_frame(store: pd.DataFrame, shares: Mapping[str, float], *, column: str = "rmse",
                      rerun_noise: Mapping[str, Any] | None = None) -> pd.DataFrame:
    """One row per (method, share): ``method`` (BML / DML), ``variant`` ("" = the profile's share), ``share`` (a
    fraction of the updates), ``label``, ``diff``, ``lo``, ``hi`` (mm; the interval of
    :func:`metacomp_lite.reporting.statistics.compare`), ``rel`` (a fraction of the control), ``floor`` (mm, the noise
    floor that decides: the larger of the null row's and, with ``rerun_noise``, the rerun floor), ``floor_text``,
    ``null_floor`` (mm), ``seeds``, ``verdict`` (band rule with ``floor``), ``verdict_null_floor`` (with the null
    floor alone) and ``text``. ``shares``: ``{variant: share}`` (:func:`metacomp_lite.experiments.meta_share`);
    ``rerun_noise``: :func:`metacomp_lite.reporting.report_writer.read_rerun_noise` of ``make rerun-check``.
    Rows of cells not in the store have NaN values and verdict n/a."""
    st = index_store(store)
    where = dict(source="vkitti2", target="kitti", train_density=TRAIN_DENSITY, test_density=None, condition="")
    control = C.unit_values(select(st, CONTROL_ROW, **where), column)
    nf = noise_floor(table_supplementary(store))
    rel_floor = {"RMSE": nf["rel"]}
    floor_of, null_of = floor_fn(rel_floor, rerun_noise, RERUN_TABLE), floor_fn(rel_floor, None, RERUN_TABLE)
    recs = []
    for method in ("bml", "dml"):
        for variant, share in sorted(shares.items(), key=lambda kv: kv[1]):
            label = row_label(method, True, True, variant)
            units = C.unit_values(select(st, label, **where), column)
            rows = {label: units, CONTROL_ROW: control}
            floor, ftext = floor_of(label, CONTROL_ROW, column.upper(), rows, control)
            null_floor = null_of(label, CONTROL_ROW, column.upper(), rows, control)[0]
            cmp = C.compare(units, control, name_a=label, name_b=CONTROL_ROW, floor=floor, floor_text=ftext)
            by_null = C.compare(units, control, name_a=label, name_b=CONTROL_ROW, floor=null_floor)["verdict"]
            recs.append({"method": method.upper(), "variant": variant, "share": float(share), "label": label,
                         "diff": cmp["diff"], "lo": cmp["lo"], "hi": cmp["hi"], "rel": cmp["rel"],
                         "floor": math.nan if floor is None else floor, "floor_text": ftext,
                         "null_floor": math.nan if null_floor is None else null_floor, "seeds": cmp["seeds"],
                         "verdict": cmp["verdict"], "verdict_null_floor": by_null, "text": cmp["text"]})
    return pd.DataFrame(recs)


def plot_meta_budget(frame: pd.DataFrame) -> Figure:
    """The curve: ``X+OA - L_f+OA`` (mm) against meta-training's share of the updates (%), one line per method with
    its intervals as error bars, the noise floor as a grey band around 0 (the largest of the points' floors: they
    differ by the levels of their rows); below 0 = better than the control."""
    fig = Figure(figsize=(6.0, 3.6))
    ax = fig.add_subplot(1, 1, 1)
    ax.axhline(0.0, color="0.3", linewidth=0.8)
    floor = float(frame["floor"].max()) if len(frame) and frame["floor"].notna().any() else math.nan
    rerun = bool(len(frame)) and "floor_text" in frame and frame["floor_text"].astype(str).str.contains("rerun").any()
    if np.isfinite(floor):
        ax.axhspan(-floor, floor, color="0.85", zorder=0,
                   label=f"noise floor (±{floor:.1f} mm{': null and rerun, the larger' if rerun else ''})")
    for k, (method, part) in enumerate(frame.groupby("method", sort=True)):
        part = part.sort_values("share")
        x = part["share"].to_numpy(float) * 100 + (k - 0.5) * 1.5  # side by side
        y = part["diff"].to_numpy(float)
        err = np.vstack([y - part["lo"].to_numpy(float), part["hi"].to_numpy(float) - y])
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3, color=_COLOURS.get(method), label=f"{method}+OA - L_f+OA")
    ax.set_xlabel("meta-training's share of the updates (%)")
    ax.set_ylabel("RMSE difference to the control (mm)")
    ax.set_xticks(sorted({round(s * 100) for s in frame["share"]}) if len(frame) else [])
    ax.legend(fontsize=8, loc="best")
    ax.set_title("Meta-learning against its control, by meta-training budget", fontsize=9)
    return fig


def write_meta_budget(frame: pd.DataFrame, figures_dir: str | os.PathLike) -> dict[str, Any]:
    """Write ``figure_meta_budget.csv`` (the frame) and ``.png`` / ``.pdf`` (:func:`plot_meta_budget`) into
    ``figures_dir``; returns ``{"csv": path, "figure": [paths], "fig": Figure}``."""
    from .paper_figures import save_figure  # noqa: PLC0415

    out = Path(figures_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv = out / f"{FIGURE_NAME}.csv"
    atomic.write_text(csv, frame.to_csv(index=False))
    fig = plot_meta_budget(frame)
    return {"csv": csv, "figure": save_figure(fig, out / FIGURE_NAME), "fig": fig}
