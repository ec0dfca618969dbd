"""Figures of Tables II, III and V (not in the paper, which prints these as tables only), for notebooks 06-08.

- :func:`figure_domain_gap` — Table II as Fig. 5 draws Table I: RMSE (mm) against the adaptation step on one
  kitti-like video, for the void-pretrained models, one panel per method (L_f, BML, DML), without OA (thin) and with
  OA (thick; each the running mean over ``window`` frames, the raw frames faint), with the reference rows (nearest,
  classical, the method's CoarseNet map) as horizontal lines at their mean RMSE on the same video.
- :func:`figure_sparsity_gain` — Table III as heat maps of the online-adaptation gain ``(X - X+OA) / X`` (% of X's
  RMSE; positive: OA lowers the error) over training density (rows) x test density (columns), one panel per adapted
  method; a cell whose no-OA row is not in the store is left blank.
- :func:`figure_conditions` — Table V per condition: RMSE (mm) of every row across the six vkitti-like conditions
  (references dashed), and beside it the across-condition spread (the table's ``Standard deviation`` column, mm)
  per row, ours as bars and the paper's as marks on its own axis (its scale is the paper's, not ours).

Each takes what its notebook already has (per-frame tables from the store, or the :class:`Table` of the builder) and
returns a :class:`matplotlib.figure.Figure`; nothing is written here (:func:`metacomp_lite.method.atomic.save_figure`
writes it; the README texts are in :data:`metacomp_lite.reporting.paper_figures.FIGURE_TEXT`).
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from . import paper_numbers as P
from .paper_figures import (_METHOD_COLOURS, _REFERENCE_STYLE, _check_frames, _curve, _draw_references, _no_data,
                            _pick_video, _tex)
from .table_layout import MEAN_COL, STD_COL

__all__ = ["DOMAIN_GAP_METHODS", "figure_domain_gap", "sparsity_gain", "figure_sparsity_gain", "figure_conditions"]

#: The methods of Table II drawn by :func:`figure_domain_gap`, each with and without OA.
DOMAIN_GAP_METHODS = ("L_f", "BML", "DML")


def _running(c: pd.DataFrame, window: int) -> pd.Series:
    return c["rmse"].rolling(window, min_periods=1).mean()


def figure_domain_gap(frames_by_label: Mapping[str, pd.DataFrame], video: Any = None, *,
                      references: Mapping[str, pd.DataFrame | float] | None = None,
                      methods: Sequence[str] = DOMAIN_GAP_METHODS, window: int = 10,
                      panel_width: float = 3.6) -> Figure:
    """RMSE (mm) against the adaptation step of the void-pretrained models on one video (Table II's setting).

    Args:
        frames_by_label: ``{label: per-frame DataFrame}`` (columns ``video``, ``index``, ``rmse``), labels
            ``L_f``, ``L_f+OA``, ``BML``, ... (a missing one leaves its curve out).
        video: the video; None = the longest video present for every label.
        references: ``{label: per-frame DataFrame or RMSE in mm}``: ``nearest``, ``classical`` in every panel,
            ``CoarseNet only (X)`` in X's panel.
        methods: one panel each.
        window: frames of the trailing running mean (``min_periods=1``).
        panel_width: inches per panel.
    Raises:
        ValueError: ``window < 1``, or no curve of ``video`` at all.
    """
    if window < 1:
        raise ValueError(f"figure_domain_gap: window must be >= 1 frame, got {window}")
    labels = [lab for m in methods for lab in (m, m + "+OA")]
    video = _pick_video(frames_by_label, labels, longest=True) if video is None else video
    fig = Figure(figsize=(panel_width * len(methods), 3.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(methods), sharey=True))
    n_drawn = 0
    for ax, method in zip(axes, methods):
        colour = _METHOD_COLOURS.get(method, "tab:grey")
        drawn = 0
        for lab, lw in ((method, 1.0), (method + "+OA", 1.9)):
            if lab not in frames_by_label:
                continue
            c = _curve(_check_frames(frames_by_label[lab], lab), video)
            if not len(c):
                continue
            ax.plot(c["index"], c["rmse"], lw=0.5, alpha=0.25, color=colour)
            ax.plot(c["index"], _running(c, window), lw=lw, color=colour,
                    linestyle="-" if lab.endswith("+OA") else "--",
                    label=f"{_tex(lab)} ({c['rmse'].mean():.0f})")
            drawn += 1
        if drawn:
            _draw_references(ax, references, video, ["nearest", "classical", f"CoarseNet only ({method})"])
            ax.legend(fontsize=7)
        else:
            _no_data(ax)
        n_drawn += drawn
        ax.set_title(f"{_tex(method)} pre-trained on void-like", fontsize=9)
        ax.set_xlabel("adaptation step")
        ax.grid(alpha=0.3)
    if not n_drawn:
        raise ValueError(f"figure_domain_gap: video {video!r} is in none of the per-frame tables of {labels}")
    axes[0].set_ylabel(f"RMSE (mm), running mean of {window}")
    fig.suptitle(f"Table II's models under online adaptation on video {video}", fontsize=10)
    return fig


def _density_order(titles: Sequence[str]) -> list[str]:
    def value(t: str) -> float:
        try:
            return float(str(t).rstrip("%"))
        except ValueError:
            return math.inf
    return sorted(dict.fromkeys(titles), key=value)


def sparsity_gain(table: Any, *, rows: Sequence[str] | None = None) -> dict[str, pd.DataFrame]:
    """Table III's online-adaptation gain, ``100 * (X - X+OA) / X`` (% of X's RMSE; positive: OA lowers the error).

    Args:
        table: :func:`metacomp_lite.reporting.paper_tables.table_3`'s Table (its long frame's ``mean`` and
            ``no_oa_mean``: the same method's no-OA cell in the same selection, NaN when not in the store).
        rows: the ``X+OA`` rows; None = every ``+OA`` row of the table.
    Returns:
        ``{row: DataFrame}``, index the training densities, columns the test densities (their titles, ascending),
        NaN where a cell or its no-OA cell is missing; densities with no finite gain in any row are left out.
    """
    long = table.numeric
    long = long[long["metric"] == "rmse"] if "metric" in long else long
    rows = [r for r in dict.fromkeys(long["row"]) if r.endswith("+OA")] if rows is None else list(rows)
    trains, tests = _density_order(long["group"]), _density_order(long["column"])
    gains = {}
    for row in rows:
        g = pd.DataFrame(np.nan, index=trains, columns=tests)
        for rec in long[long["row"] == row].to_dict("records"):
            base, oa = float(rec["no_oa_mean"]), float(rec["mean"])
            if np.isfinite(base) and np.isfinite(oa) and base > 0:
                g.loc[rec["group"], rec["column"]] = 100.0 * (base - oa) / base
        gains[row] = g
    if any(g.notna().any(axis=None) for g in gains.values()):  # densities the profile did not run: left out
        keep_r = [i for i in trains if any(g.loc[i].notna().any() for g in gains.values())]
        keep_c = [j for j in tests if any(g[j].notna().any() for g in gains.values())]
        gains = {r: g.loc[keep_r, keep_c] for r, g in gains.items()}
    return gains


def figure_sparsity_gain(table: Any, *, rows: Sequence[str] | None = None, panel_width: float = 3.2) -> Figure:
    """Table III's online-adaptation gain (:func:`sparsity_gain`) as heat maps, one panel per ``X+OA`` row, the
    value written in every cell ("—": missing)."""
    gains = sparsity_gain(table, rows=rows)
    fig = Figure(figsize=(panel_width * max(len(gains), 1) + 0.8, 2.9), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, max(len(gains), 1), sharey=True))
    finite = [abs(v) for g in gains.values() for v in g.to_numpy().ravel() if np.isfinite(v)]
    vmax = max(max(finite, default=1.0), 1e-3)
    image = None
    for ax, (row, frame) in zip(axes, gains.items()):
        g = frame.to_numpy(dtype=float)
        image = ax.imshow(np.ma.masked_invalid(g), cmap="RdBu", vmin=-vmax, vmax=vmax, aspect="auto")
        for i in range(g.shape[0]):
            for j in range(g.shape[1]):
                text = f"{g[i, j]:+.1f}" if np.isfinite(g[i, j]) else "—"
                ax.text(j, i, text, ha="center", va="center", fontsize=8,
                        color="white" if np.isfinite(g[i, j]) and abs(g[i, j]) > 0.6 * vmax else "black")
        ax.set_xticks(range(g.shape[1]), list(frame.columns))
        ax.set_yticks(range(g.shape[0]), list(frame.index))
        ax.set_xlabel("test density")
        ax.set_title(f"{_tex(row)}: OA gain (%)", fontsize=9)
    if not gains:
        _no_data(axes[0], "no +OA row in the table")
    axes[0].set_ylabel("training density")
    if image is not None:
        fig.colorbar(image, ax=list(axes), shrink=0.9, label="(X - X+OA) / X, % of RMSE")
    return fig


def figure_conditions(table: Any, *, size: tuple[float, float] = (10.0, 3.6)) -> Figure:
    """Table V per condition (RMSE, mm) and the across-condition spread per row.

    Args:
        table: :func:`metacomp_lite.reporting.paper_tables.table_5`'s Table (columns: the condition titles, then
            ``Mean`` and ``Standard deviation``; ``reference`` marks the reference rows).
        size: figure size in inches.
    """
    long = table.numeric
    conds = [c for c in dict.fromkeys(long["column"]) if c not in (MEAN_COL, STD_COL)]
    rows = list(dict.fromkeys(long["row"]))
    fig = Figure(figsize=size, layout="constrained")
    ax, ax_sd = fig.subplots(1, 2, width_ratios=[2.2, 1.0])
    x = np.arange(len(conds))
    drawn = []
    for row in rows:
        sel = long[long["row"] == row]
        ref = bool(sel["reference"].any())
        ys = [table.value(row, c) for c in conds]
        if not np.isfinite(ys).any():
            continue
        if ref:
            style = _REFERENCE_STYLE.get(row, {"color": "0.6", "linestyle": ":"})
            ax.plot(x, ys, lw=1.0, label=_tex(row), **style)
        else:
            ax.plot(x, ys, marker="o", ms=3, lw=1.6, color=_METHOD_COLOURS.get(row.split("+")[0], "tab:grey"),
                    linestyle="-" if row.endswith("+OA") else "--", label=_tex(row))
        drawn.append(row)
    ax.set_xticks(x, conds, fontsize=8)
    ax.set_ylabel("RMSE (mm)")
    ax.set_title("RMSE per condition (ours)", fontsize=9)
    ax.grid(alpha=0.3)
    if drawn:
        ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.1))
    else:
        _no_data(ax)
    methods = [r for r in drawn if not bool(long[long["row"] == r]["reference"].any())]  # the spread of the methods
    sds = [table.value(r, STD_COL) for r in methods]
    err = [table.value(r, STD_COL, which="std") for r in methods]
    err = [e if np.isfinite(e) else 0.0 for e in err]
    ax_sd.bar(range(len(methods)), sds, yerr=err, capsize=2,
              color=[_METHOD_COLOURS.get(r.split("+")[0], "0.6") for r in methods],
              hatch=[None if r.endswith("+OA") else "//" for r in methods], edgecolor="white")
    ax_sd.set_xticks(range(len(methods)), [_tex(r) for r in methods], rotation=30, ha="right", fontsize=8)
    ax_sd.set_ylabel("std across conditions, ours (mm)")
    ax_sd.set_title("Spread across conditions", fontsize=9)
    paper = [P.TABLE_5_STD.get(r, math.nan) for r in methods]
    if np.isfinite(paper).any():
        twin = ax_sd.twinx()
        twin.plot(range(len(methods)), paper, "kD", ms=4, label="paper")
        twin.set_ylabel("paper's std (mm)", fontsize=8)
        twin.set_ylim(bottom=0)
        twin.legend(fontsize=7, loc="upper right")
    return fig
