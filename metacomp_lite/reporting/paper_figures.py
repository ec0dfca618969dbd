"""The paper's figures as matplotlib :class:`~matplotlib.figure.Figure` objects.

- :func:`figure_4` — qualitative depth maps (Image, L_f, L_f+OA, BML+OA, DML+OA), one colour scale per row.
- :func:`figure_5` — RMSE (mm) vs adaptation step on a short video, four panels (a)-(d) as the paper.
- :func:`figure_6` — RMSE vs step on a long video (raw and running mean).
  Both draw the reference rows (nearest sparse point, classical fill, CoarseNet only; docs/decisions.md, "Reference
  rows") as horizontal lines at their mean RMSE over the frames of the plotted video
  (:func:`reference_frames_from_store`).
- :func:`figure_network`, :func:`figure_dml`, :func:`figure_online` — the schematics of Figs. 1-3, drawn with
  patches (no image files; :mod:`metacomp_lite.reporting.schematics`, re-exported here).
- :func:`save_figure` — PNG + PDF, atomically (the ``paper_figures/README.md`` is written by
  :func:`metacomp_lite.reporting.report_writer.write_readme`).

Figures are built with ``matplotlib.figure.Figure`` directly: no pyplot, no global backend state, nothing
left open. Per-frame tables come from the result store (:func:`frames_from_store`,
:func:`metacomp_lite.study.result_store.select`).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from ..method.atomic import save_figure  # noqa: F401 - re-exported: the figures' writer
from .schematics import figure_dml, figure_network, figure_online  # noqa: F401 - Figs. 1-3
from ..method.defaults import TRAIN_DENSITY
from .paper_numbers import FIG4_LABELS
from ..study.result_store import ANY, REFERENCE_SOURCE, index_store, select
from .table_layout import FILL_REFERENCE_ROWS
from .paper_tables import FPS_COL, RULE_MODELS

__all__ = ["FIG4_LABELS", "CURVE_LABELS", "REFERENCE_LINES", "FIGURE_TEXT", "figure_4", "figure_5", "figure_6",
           "figure_network", "figure_dml", "figure_online", "save_figure", "frames_from_store",
           "reference_frames_from_store", "reference_level", "figure_rules"]

CURVE_LABELS = ("L_f", "L_f+OA", "DML", "DML+OA")
_METHOD_COLOURS = {"L_f": "tab:blue", "BML": "tab:green", "DML": "tab:red"}
#: The reference rows drawn as horizontal lines in Figs. 5 and 6 (store labels, metacomp_lite.reporting.report_writer).
REFERENCE_LINES = ("nearest", "classical", "CoarseNet only (L_f)", "CoarseNet only (DML)")
_REFERENCE_STYLE = {"nearest": {"color": "0.15", "linestyle": ":"}, "classical": {"color": "0.45", "linestyle": "-."},
                    "CoarseNet only (L_f)": {"color": _METHOD_COLOURS["L_f"], "linestyle": ":"},
                    "CoarseNet only (BML)": {"color": _METHOD_COLOURS["BML"], "linestyle": ":"},
                    "CoarseNet only (DML)": {"color": _METHOD_COLOURS["DML"], "linestyle": ":"}}

FIGURE_TEXT = {
    "figure_network": "The self-supervised framework (paper Fig. 1): CoarseNet turns the sparse depth S_t into a "
                      "coarse dense map C_t, DepthNet predicts the final depth P_t from I_t and C_t, PoseNet "
                      "estimates T_{t->t-1} from I_{t-1}, I_t; I_{t-1} warped by P_t and T gives the reconstructed "
                      "image for the photometric loss. L_f = w_sd L_sd + w_ph L_ph + w_sm L_sm, L_c on C_t.",
    "figure_dml": "Disentangled meta-learning (paper Fig. 2, Alg. 2): the inner loop adapts CoarseNet with L_c on "
                  "D_t, then DepthNet and PoseNet with L_f computed through the adapted CoarseNet (SGD, alpha); "
                  "the outer loop scores the adapted weights with L_f on D_{t+1} and updates the original weights "
                  "(Adam, beta).",
    "figure_online": "Online adaptation on a target video (paper Fig. 3, Eq. 7): each frame is scored first, then "
                     "PoseNet gives T_t, CoarseNet is updated by L_c and DepthNet and PoseNet by L_f (gamma); the "
                     "model is reset to the pre-trained weights at the start of every video.",
    "figure_depthnet_gain": "What DepthNet adds (not in the paper): the final depth of the L_f model beside its own "
                            "CoarseNet map, without OA, per target (Table I kitti-like and real, Table II, Table V's "
                            "mean over conditions), RMSE and MAE in mm; the nearest and classical fills as marks; in "
                            "green the same model's final depth under the held-out correction gate (not in the paper) "
                            "([figure_depthnet_gain.csv](figure_depthnet_gain.csv); docs/decisions.md, \"Competent "
                            "pre-trained models\", \"A gate on DepthNet's correction\").",
    "figure_capacity": "Capacity (not in the paper): RMSE (mm) on the kitti-like train videos against the CPU seconds "
                       "of training, for DepthNet widths 1/8, 1/4, 1/2 (scripts/depthnet_factors.py; "
                       "[figure_capacity.csv](figure_capacity.csv) states its provenance).",
    "figure_meta_budget": "Meta-learning's budget (notebook 10, not in the paper): BML+OA - L_f+OA and DML+OA - L_f+OA "
                          "in RMSE (mm) at three shares of the same updates made by meta-training (13 %, the "
                          "profile's, 100 %), with the interval over the seeds; the grey band is the noise floor "
                          "(the null row's and the rerun floor, the larger). Below 0: better than the control "
                          "([figure_meta_budget.csv](figure_meta_budget.csv)).",
    "figure_many_seeds": "Table I's question at many seeds (notebook 11, not in the paper): BML+OA - L_f+OA and DML+OA - "
                         "L_f+OA in % of the control's RMSE on the first k seeds (trained models), with the interval "
                         "over the seeds; the grey band is the noise floor (null row and rerun floor), the dashed line "
                         "the paper's effect ([table_many_seeds.md](table_many_seeds.md), "
                         "[figure_many_seeds.csv](figure_many_seeds.csv)). What DepthNet adds over its CoarseNet map "
                         "per seed of the same study: [table_depthnet_gain_seeds.md](table_depthnet_gain_seeds.md).",
    "figure_table_2": "Table II as a curve (not in the paper): RMSE (mm) against the adaptation step on the longest "
                      "kitti-like video, for the void-pretrained L_f, BML and DML, each without OA (thin) and with OA "
                      "(thick), running means over 10 frames with the raw frames faint; horizontal lines: the nearest "
                      "and classical fills and the method's CoarseNet map on the same frames (one seed).",
    "figure_table_3": "Table III as heat maps (not in the paper): the gain of online adaptation, (X - X+OA) / X in % "
                      "of X's RMSE (positive: OA lowers the error), for each adapted method over training density "
                      "(rows) x test density (columns); blank: the no-OA cell is not in the store.",
    "figure_table_5": "Table V per condition (not in the paper): left, RMSE (mm) of each row across the six "
                      "vkitti-like conditions (reference rows dashed); right, the across-condition standard deviation "
                      "per row, ours as bars (mm) and the paper's as marks on its own axis.",
    "figure_4": "Qualitative comparison (paper Fig. 4): RGB image and the depth predicted by L_f, L_f+OA, BML+OA "
                "and DML+OA on the same frames; one colour scale per row (metres).",
    "figure_5": "RMSE (mm) against the adaptation step on a short target video (paper Fig. 5): (a) L_f with and "
                "without OA, (b) DML with and without OA, (c) L_f and DML without OA, (d) both with OA. Horizontal "
                "lines: the reference rows' mean RMSE on the same video (nearest sparse point, classical fill, "
                "and the CoarseNet map alone of the panel's methods).",
    "figure_6": "RMSE (mm) against the adaptation step on a long target video (paper Fig. 6): L_f, L_f+OA, DML and "
                "DML+OA, thin lines per frame and thick lines the running mean. Horizontal lines: the reference "
                "rows' mean RMSE on the same video (nearest sparse point, classical fill, CoarseNet only).",
}


# ============================================================================ helpers

def _np(x: Any) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().to("cpu").numpy()
    return np.asarray(x, dtype=np.float64)


def _image_hwc(img: Any, i: int) -> np.ndarray:
    a = _np(img)
    while a.ndim > 3 and a.shape[0] == 1:
        a = a[0]
    if a.ndim == 3 and a.shape[0] == 3:
        a = np.transpose(a, (1, 2, 0))
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"figure_4: image {i} must be (3,H,W) or (H,W,3) RGB in [0,1], got shape {_np(img).shape}")
    return np.clip(a, 0.0, 1.0)


def _depth_hw(d: Any, what: str) -> np.ndarray:
    a = _np(d)
    while a.ndim > 2 and a.shape[0] == 1:
        a = a[0]
    if a.ndim != 2:
        raise ValueError(f"figure_4: {what} must be a depth map (H,W), (1,H,W) or (1,1,H,W), got {_np(d).shape}")
    return a


def _style(label: str) -> dict[str, Any]:
    method = label.replace("(-)", "").replace("+OA", "")
    return {"color": _METHOD_COLOURS.get(method, "tab:gray"), "linestyle": "-" if label.endswith("+OA") else "--"}


def _tex(label: str) -> str:
    """``L_f+OA`` -> ``$\\mathcal{L}_f$+OA`` (mathtext, as the paper writes it)."""
    return label.replace("L_f", r"$\mathcal{L}_f$")


def _check_frames(frames: Any, label: str) -> pd.DataFrame:
    if not isinstance(frames, pd.DataFrame):
        raise ValueError(f"frames of {label!r} must be a DataFrame with columns video, index, rmse, "
                         f"got {type(frames).__name__}")
    missing = {"video", "index", "rmse"} - set(frames.columns)
    if missing:
        raise ValueError(f"frames of {label!r} lack the columns {sorted(missing)} (expected video, index, rmse)")
    return frames


def _curve(frames: pd.DataFrame, video: Any) -> pd.DataFrame:
    sel = frames[frames["video"].astype(str) == str(video)].sort_values("index")
    return sel


def _pick_video(frames_by_label: Mapping[str, pd.DataFrame], labels: Sequence[str], longest: bool) -> str:
    """The shortest (figure 5) or longest (figure 6) video present for every given label."""
    present = [lab for lab in labels if lab in frames_by_label]
    if not present:
        raise ValueError(f"no per-frame table for any of {list(labels)}; got {sorted(frames_by_label)}")
    common: set[str] | None = None
    for lab in present:
        vids = set(_check_frames(frames_by_label[lab], lab)["video"].astype(str))
        common = vids if common is None else common & vids
    if not common:
        raise ValueError(f"no video is shared by the per-frame tables of {present}")
    lengths = frames_by_label[present[0]].assign(video=lambda d: d["video"].astype(str)).groupby("video").size()
    lengths = lengths[sorted(common)]
    order = lengths.sort_values(kind="stable")
    return str(order.index[-1] if longest else order.index[0])


def reference_level(reference: pd.DataFrame | float, video: Any, label: str = "reference") -> float:
    """The height (RMSE, mm) of a reference line on ``video``: a number as is, or the mean RMSE of a per-frame
    table's frames of that video (NaN when it has none)."""
    if isinstance(reference, pd.DataFrame):
        c = _curve(_check_frames(reference, label), video)
        return float(c["rmse"].mean()) if len(c) else math.nan
    return float(reference)


def _draw_references(ax: Any, references: Mapping[str, pd.DataFrame | float] | None, video: Any,
                     labels: Iterable[str]) -> int:
    """Horizontal lines of the ``references`` among ``labels`` on ``video``; returns how many were drawn."""
    drawn = 0
    for lab in labels:
        if not references or lab not in references:
            continue
        y = reference_level(references[lab], video, lab)
        if not np.isfinite(y):
            continue
        ax.axhline(y, lw=1.0, label=f"{_tex(lab)} ({y:.0f})",
                   **_REFERENCE_STYLE.get(lab, {"color": "0.6", "linestyle": ":"}))
        drawn += 1
    return drawn


def _no_data(ax: Any, text: str = "not in the store") -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")


# ============================================================================ Fig. 4

def figure_4(images: Any, predictions: Mapping[str, Sequence[Any]], gts: Sequence[Any] | None = None, *,
             labels: Sequence[str] = FIG4_LABELS, cmap: str = "magma_r", percentiles: tuple[float, float] = (1, 99),
             panel_width: float = 2.6, show_gt: bool = False) -> Figure:
    """Qualitative comparison: one row per frame, columns Image, then one depth map per label.

    Args:
        images: ``(N,3,H,W)`` array/tensor or a list of ``(3,H,W)`` / ``(H,W,3)`` RGB images in [0, 1].
        predictions: ``{label: list of N depth maps}``, each ``(H,W)`` or ``(1,H,W)``, metres. A label missing
            here is drawn as an empty panel ("not in the store").
        gts: optional list of N ground-truth maps (metres, 0 = none): the row's colour range is
            [min, max] of its valid ground truth; without it, the ``percentiles`` of the row's predictions.
        labels: the depth columns, in order (paper: L_f, L_f+OA, BML+OA, DML+OA).
        cmap: matplotlib colour map (near = bright with ``magma_r``).
        percentiles: colour range from predictions when ``gts`` is None.
        panel_width: inches per panel.
        show_gt: add a ground-truth column after the image (needs ``gts``).
    Returns:
        A Figure with ``N * (1 + show_gt + len(labels))`` image axes and N colour bars (metres).
    Raises:
        ValueError: shapes disagree, a label has not N maps, or ``show_gt`` without ``gts``.
    """
    imgs = [images[i] for i in range(len(images))]
    n = len(imgs)
    if n == 0:
        raise ValueError("figure_4: no images given")
    if show_gt and gts is None:
        raise ValueError("figure_4: show_gt=True needs gts")
    if gts is not None and len(gts) != n:
        raise ValueError(f"figure_4: {n} images but {len(gts)} ground-truth maps")
    for lab in labels:
        if lab in predictions and len(predictions[lab]) != n:
            raise ValueError(f"figure_4: {n} images but {len(predictions[lab])} predictions for {lab!r}")
    rgb = [_image_hwc(im, i) for i, im in enumerate(imgs)]
    h, w = rgb[0].shape[:2]
    cols = 1 + int(show_gt) + len(labels)
    fig = Figure(figsize=(panel_width * cols + 0.8, panel_width * h / w * n + 0.5), layout="constrained")
    axes = fig.subplots(n, cols, squeeze=False)
    titles = ["Image"] + (["Ground truth"] if show_gt else []) + [_tex(lab) for lab in labels]
    for i in range(n):
        row_maps = {lab: _depth_hw(predictions[lab][i], f"prediction {i} of {lab!r}") for lab in labels
                    if lab in predictions}
        for lab, d in row_maps.items():
            if d.shape != (h, w):
                raise ValueError(f"figure_4: prediction {i} of {lab!r} is {d.shape}, image is {(h, w)}")
        gt = _depth_hw(gts[i], f"ground truth {i}") if gts is not None else None
        if gt is not None and np.any(gt > 0):
            vmin, vmax = float(gt[gt > 0].min()), float(gt[gt > 0].max())
        else:
            vals = np.concatenate([d[np.isfinite(d)].ravel() for d in row_maps.values()]) if row_maps else np.ones(1)
            vmin, vmax = (float(v) for v in np.percentile(vals, percentiles))
        if not vmax > vmin:
            vmax = vmin + 1e-3
        axes[i, 0].imshow(rgb[i])
        j0 = 1
        im = None
        if show_gt:
            masked = np.ma.masked_where(gt <= 0, gt)
            im = axes[i, 1].imshow(masked, cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
            j0 = 2
        for j, lab in enumerate(labels, start=j0):
            if lab in row_maps:
                im = axes[i, j].imshow(row_maps[lab], cmap=cmap, vmin=vmin, vmax=vmax)
            else:
                _no_data(axes[i, j])
        for ax in axes[i]:
            ax.set_xticks([])
            ax.set_yticks([])
        if im is None:  # no depth panel drawn in this row: a bar of the range still documents the scale
            from matplotlib.cm import ScalarMappable
            from matplotlib.colors import Normalize
            im = ScalarMappable(norm=Normalize(vmin, vmax), cmap=cmap)
        fig.colorbar(im, ax=list(axes[i, 1:]) if cols > 1 else axes[i, 0], label="depth (m)", shrink=0.95,
                     aspect=8, pad=0.01)
    for j, t in enumerate(titles):
        axes[0, j].set_title(t, fontsize=9)
    return fig


# ============================================================================ Figs. 5 and 6

def figure_5(frames_by_label: Mapping[str, pd.DataFrame], video: Any = None, *, sharey: bool = True,
             panel_width: float = 3.4, references: Mapping[str, pd.DataFrame | float] | None = None) -> Figure:
    """RMSE (mm) vs adaptation step on one short video, four panels as the paper's Fig. 5.

    (a) L_f with and without OA, (b) DML with and without OA, (c) L_f and DML (no OA), (d) L_f+OA and DML+OA.

    Args:
        frames_by_label: ``{label: per-frame DataFrame}`` with columns ``video``, ``index`` (step), ``rmse``
            (mm); labels used: ``L_f``, ``L_f+OA``, ``DML``, ``DML+OA`` (a missing one leaves its curve out).
        video: the video name; None = the shortest video present for every label.
        sharey: one RMSE axis range for the four panels.
        panel_width: inches per panel.
        references: ``{label: per-frame DataFrame or RMSE in mm}`` of the reference rows
            (:data:`REFERENCE_LINES`): horizontal lines at their mean RMSE on ``video``
            (:func:`reference_level`). ``nearest`` and ``classical`` appear in every panel, ``CoarseNet only
            (L_f)`` / ``(DML)`` in the panels of that method. None: no lines.
    Returns:
        A Figure with 4 axes.
    Raises:
        ValueError: no usable table, or ``video`` not in any of them.
    """
    video = _pick_video(frames_by_label, CURVE_LABELS, longest=False) if video is None else video
    panels = [("(a) $\\mathcal{L}_f$ with and without OA", ["L_f", "L_f+OA"]),
              ("(b) DML with and without OA", ["DML", "DML+OA"]),
              ("(c) $\\mathcal{L}_f$ and DML", ["L_f", "DML"]),
              ("(d) $\\mathcal{L}_f$ and DML with OA", ["L_f+OA", "DML+OA"])]
    fig = Figure(figsize=(panel_width * 4, 3.0), layout="constrained")
    axes = fig.subplots(1, 4, sharey=sharey)
    n_drawn = 0
    for ax, (title, labs) in zip(axes, panels):
        drawn = 0
        for lab in labs:
            if lab not in frames_by_label:
                continue
            c = _curve(_check_frames(frames_by_label[lab], lab), video)
            if len(c):
                ax.plot(c["index"], c["rmse"], label=_tex(lab), lw=1.4, **_style(lab))
                drawn += 1
        methods = {lab.replace("+OA", "") for lab in labs}
        ref_labels = ["nearest", "classical"] + [f"CoarseNet only ({m})" for m in ("L_f", "DML") if m in methods]
        if drawn:
            n_refs = _draw_references(ax, references, video, ref_labels)
            ax.legend(fontsize=7 if n_refs else 8)
        else:
            _no_data(ax)
        n_drawn += drawn
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("adaptation step")
        ax.grid(alpha=0.3)
    if n_drawn == 0:
        raise ValueError(f"figure_5: video {video!r} is in none of the per-frame tables")
    axes[0].set_ylabel("RMSE (mm)")
    fig.suptitle(f"RMSE w.r.t. adaptation steps on video {video}", fontsize=10)
    return fig


def figure_6(frames_by_label: Mapping[str, pd.DataFrame], video: Any = None, *,
             labels: Sequence[str] = CURVE_LABELS, window: int = 20, size: tuple[float, float] = (9.0, 3.4),
             references: Mapping[str, pd.DataFrame | float] | None = None) -> Figure:
    """RMSE (mm) vs adaptation step on one long video: each label raw (thin) and running mean (thick).

    Args:
        frames_by_label: ``{label: per-frame DataFrame}`` (columns ``video``, ``index``, ``rmse``).
        video: the video; None = the longest video present for every label.
        labels: curves drawn (paper: L_f, L_f+OA, DML, DML+OA).
        window: frames of the trailing running mean (``min_periods=1``, so it starts at step 0).
        size: figure size in inches.
        references: ``{label: per-frame DataFrame or RMSE in mm}`` of the reference rows: horizontal lines at
            their mean RMSE on ``video`` (every label of :data:`REFERENCE_LINES` given). None: no lines.
    Returns:
        A Figure with 1 axis.
    """
    if window < 1:
        raise ValueError(f"figure_6: window must be >= 1 frame, got {window}")
    video = _pick_video(frames_by_label, labels, longest=True) if video is None else video
    fig = Figure(figsize=size, layout="constrained")
    ax = fig.subplots()
    drawn = 0
    for lab in labels:
        if lab not in frames_by_label:
            continue
        c = _curve(_check_frames(frames_by_label[lab], lab), video)
        if not len(c):
            continue
        st = _style(lab)
        ax.plot(c["index"], c["rmse"], lw=0.6, alpha=0.35, color=st["color"], linestyle=st["linestyle"])
        ax.plot(c["index"], c["rmse"].rolling(window, min_periods=1).mean(), lw=1.8,
                label=f"{_tex(lab)} (mean of {window})", **st)
        drawn += 1
    if not drawn:
        raise ValueError(f"figure_6: video {video!r} is in none of the per-frame tables of {list(labels)}")
    _draw_references(ax, references, video, REFERENCE_LINES)
    ax.set_xlabel("adaptation step")
    ax.set_ylabel("RMSE (mm)")
    ax.set_title(f"RMSE w.r.t. adaptation steps on video {video}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    return fig


# ============================================================================ files

def figure_rules(table: Any, *, references: Sequence[str] = ("L_f", "L_f+OA", "DML", "DML+OA")) -> Figure:
    """Supplementary table S2 as a figure: RMSE (mm) against frames per second, one point per online rule (marker by
    the adapted model, L_f or DML), the ``references`` rows as horizontal lines at their RMSE.

    Args:
        table: :func:`metacomp_lite.reporting.paper_tables.table_rules`'s Table (its ``RMSE`` and ``frames/s`` means).
        references: rows drawn as lines (absent ones are skipped).
    """
    fig = Figure(figsize=(6.4, 4.2))
    ax = fig.add_subplot(1, 1, 1)
    rows = list(dict.fromkeys(table.numeric["row"]))
    markers = {"L_f": "o", "DML": "s"}
    drawn = 0
    for row in rows:
        if row in references:
            continue
        rmse, fps = table.value(row, "RMSE"), table.value(row, FPS_COL)
        if not (np.isfinite(rmse) and np.isfinite(fps)):
            continue
        model = next((m for m in RULE_MODELS if row.startswith(m + "+OA")), None)
        ax.scatter([fps], [rmse], marker=markers.get(model, "^"),
                   color=_METHOD_COLOURS.get(model, "tab:grey"), zorder=3)
        ax.annotate(row.replace("+OA ", " "), (fps, rmse), textcoords="offset points", xytext=(4, 4), fontsize=7)
        drawn += 1
    for i, row in enumerate(r for r in references if r in rows):
        rmse, fps = table.value(row, "RMSE"), table.value(row, FPS_COL)
        if not np.isfinite(rmse):
            continue
        style = {"color": _METHOD_COLOURS.get(row.split("+")[0], "black"), "linestyle": "-" if "+OA" in row else ":"}
        ax.axhline(rmse, lw=1.0, **style, label=f"{row} ({rmse:.0f} mm" + (f", {fps:.1f} frames/s)"
                                                                         if np.isfinite(fps) else ")"))
    if not drawn:
        _no_data(ax)
    ax.set_xlabel("frames per second (adaptation, this machine)")
    ax.set_ylabel("RMSE (mm)")
    ax.set_title(table.title + ": RMSE against speed", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def frames_from_store(store: pd.DataFrame, results_dir: str | os.PathLike, *,
                      labels: Sequence[str] = CURVE_LABELS, source: str = "vkitti2",
                      train_density: float = TRAIN_DENSITY,
                      target: str = "kitti", test_density: float | None = None, condition: str = "",
                      seed: int | None = None) -> dict[str, pd.DataFrame]:
    """The per-frame tables of one store cell per label (the inputs of :func:`figure_5` / :func:`figure_6`).

    Args:
        store: the result store DataFrame.
        results_dir: the results folder the store's ``frames_csv`` paths are relative to.
        labels: row labels wanted; a label not in the store is left out of the result.
        source, train_density, target, test_density, condition: the cell (defaults: Table I's;
            ``train_density=store.ANY`` matches any, as the source-free reference fills need).
        seed: which seed; None = the smallest seed of each cell.
    Returns:
        ``{label: DataFrame}`` with columns video, frame, index, mae, rmse, imae, irmse, loss, skipped, seconds.
    Raises:
        FileNotFoundError: a per-frame table named by the store is missing.
    """
    df = index_store(store)
    out: dict[str, pd.DataFrame] = {}
    for lab in labels:
        rows = select(df, lab, source=source, target=target, train_density=train_density, test_density=test_density,
                      condition=condition, seed=ANY if seed is None else seed)
        if rows.empty:
            continue
        row = rows.sort_values("seed").iloc[0]
        path = Path(results_dir) / str(row["frames_csv"])
        if not path.exists():
            raise FileNotFoundError(f"{path}: per-frame table of store row {lab!r} (seed {row['seed']}) is missing")
        out[lab] = pd.read_csv(path)
    return out


def reference_frames_from_store(store: pd.DataFrame, results_dir: str | os.PathLike, *,
                                labels: Sequence[str] = REFERENCE_LINES, source: str = "vkitti2",
                                train_density: float | None = TRAIN_DENSITY, target: str = "kitti",
                                test_density: float | None = None, condition: str = "",
                                seed: int | None = None) -> dict[str, pd.DataFrame]:
    """The per-frame tables of the reference rows of one table's selection (the ``references`` of Figs. 5, 6).

    ``nearest`` / ``classical`` are read from their source-free store rows on the same target, density and
    condition; ``CoarseNet only (X)`` from the cell of the same source, training density and ``seed`` (None: the
    smallest seed). A label not in the store is left out.

    Returns:
        ``{label: DataFrame}`` (columns as :func:`frames_from_store`).
    """
    out: dict[str, pd.DataFrame] = {}
    fills = [lab for lab in labels if lab in FILL_REFERENCE_ROWS]
    others = [lab for lab in labels if lab not in FILL_REFERENCE_ROWS]
    if fills:
        out.update(frames_from_store(store, results_dir, labels=fills, source=REFERENCE_SOURCE, train_density=ANY,
                                     target=target, test_density=test_density, condition=condition))
    if others:
        out.update(frames_from_store(store, results_dir, labels=others, source=source, train_density=train_density,
                                     target=target, test_density=test_density, condition=condition, seed=seed))
    return {lab: out[lab] for lab in labels if lab in out}
