"""Learning curves: the error of a training run's checkpoints, without online adaptation, beside references.

``learning_curve(run_dir, sets)`` scores every kept checkpoint of a run (``checkpoints/step-N/``, written by
``train(keep_steps=...)``) on each evaluation set with the evaluation tool
(:func:`metacomp_lite.method.online.evaluate`, ``mode="none"``): the final depth, and for a model with CoarseNet its
coarse map (``output="coarse"``). ``reference_levels(sets)`` scores the references that need no learning
(:mod:`metacomp_lite.study.reference_fills`) on the same frames, and ``plot_learning_curve`` draws both (the
learning-curve figure of notebook 02).

Evaluation sets are ``{name: (sequences, preset)}``; choose them among *training* data (source scenes, the
target's train videos), never the reported videos, so that a setting read off the curve is not chosen on them.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import pandas as pd
from matplotlib.figure import Figure

from ..method import atomic, checkpoint
from ..method.model import build_model
from ..method.online import evaluate
from .reference_fills import evaluate_reference

__all__ = ["NO_COARSE_ROW", "kept_steps", "learning_curve", "reference_levels", "plot_learning_curve", "save_figure"]

_STEP = re.compile(r"^step-(\d+)$")
_METRICS = ("rmse", "mae", "irmse", "imae")


def kept_steps(run_dir: str | os.PathLike) -> list[int]:
    """The steps of the complete checkpoints in ``run_dir/checkpoints`` (ascending)."""
    ck = Path(run_dir) / "checkpoints"
    if not ck.is_dir():
        return []
    return sorted(int(m.group(1)) for p in ck.iterdir() if p.is_dir() and (m := _STEP.match(p.name)))


def _rows(result: dict[str, Any], **tags: Any) -> dict[str, Any]:
    return {**tags, **{m: result["overall"][m] for m in _METRICS}, "frames": result["overall"].get("n_frames")}


#: the row label of a run without CoarseNet (the "(-)" models) when its curve is drawn beside the L_f run's
NO_COARSE_ROW = "final, no CoarseNet (-)"


def learning_curve(run_dir: str | os.PathLike, sets: dict[str, tuple[list[Any], str | dict[str, Any]]], *,
                   steps: list[int] | None = None, max_frames: int | None = None,
                   device: str = "cpu", label: str = "final") -> pd.DataFrame:
    """Score the kept checkpoints of a run on each evaluation set, without adaptation.

    Args:
        run_dir: a training run folder (``config.json``, ``checkpoints/step-N/model.safetensors``).
        sets: ``{name: (sequences, preset)}``: the videos and the evaluation preset (ranges, clamps).
        steps: which kept steps (default: all of :func:`kept_steps`).
        max_frames: only the first frames of each video.
        device: ``cpu`` / ``cuda`` / ``auto``.
        label: the ``row`` of the final depth (:data:`NO_COARSE_ROW` for the "(-)" run drawn beside the L_f run).

    Returns:
        one row per (step, set, output): ``step``, ``set``, ``row`` (``label`` or ``"CoarseNet only"``),
        ``rmse``, ``mae`` (mm), ``irmse``, ``imae`` (1/km), ``frames``.
    """
    run = Path(run_dir)
    cfg = atomic.read_json(run / "config.json")["model_config"]
    rows = []
    for step in steps if steps is not None else kept_steps(run):
        weights = run / "checkpoints" / f"step-{int(step):07d}" / "model.safetensors"
        if not weights.exists():
            raise FileNotFoundError(f"{weights}: no kept checkpoint at step {step} (kept: {kept_steps(run)})")
        model = build_model(**cfg)
        model.load_state_dict(checkpoint.load_weights(weights), strict=True)
        model.eval()
        for name, (seqs, preset) in sets.items():
            kw = dict(mode="none", preset=preset, max_frames=max_frames, device=device)
            rows.append(_rows(evaluate(model, seqs, **kw), step=int(step), set=name, row=label))
            if getattr(model, "coarse_net", None) is not None:
                rows.append(_rows(evaluate(model, seqs, output="coarse", **kw), step=int(step), set=name,
                                  row="CoarseNet only"))
    return pd.DataFrame(rows)


def reference_levels(sets: dict[str, tuple[list[Any], str | dict[str, Any]]], *,
                     methods: tuple[str, ...] = ("nearest",), max_frames: int | None = None) -> pd.DataFrame:
    """The references of :mod:`metacomp_lite.study.reference_fills` on the same sets: one row per (set, method)."""
    return pd.DataFrame([_rows(evaluate_reference(seqs, m, preset, max_frames=max_frames), set=name, row=m)
                         for name, (seqs, preset) in sets.items() for m in methods])


def plot_learning_curve(curve: pd.DataFrame, levels: pd.DataFrame | None = None, *,
                        metrics: tuple[str, ...] = ("rmse", "mae")) -> Figure:
    """RMSE and MAE (mm) against training step, one column per set; references as horizontal lines."""
    sets = list(dict.fromkeys(curve["set"]))
    fig = Figure(figsize=(4.2 * len(sets), 3.0 * len(metrics)), constrained_layout=True)
    axes = fig.subplots(len(metrics), len(sets), squeeze=False)
    styles = {"final": dict(color="C0", marker="o"), "CoarseNet only": dict(color="C1", marker="s"),
              NO_COARSE_ROW: dict(color="C4", marker="^")}
    for j, name in enumerate(sets):
        for i, metric in enumerate(metrics):
            ax = axes[i, j]
            for row, grp in curve[curve["set"] == name].groupby("row", sort=False):
                ax.plot(grp["step"], grp[metric], label=f"{row}", **styles.get(row, {}))
            if levels is not None:
                for k, (_, ref) in enumerate(levels[levels["set"] == name].iterrows()):
                    ax.axhline(ref[metric], color=f"C{k + 2}", linestyle="--", label=ref["row"])
            shown = [v for line in ax.get_lines() for v in line.get_ydata() if v > 0]
            if shown and max(shown) > 3 * min(shown):  # e.g. a "(-)" run 4x above the rest: keep both readable
                ax.set_yscale("log")
            ax.set_title(f"{name}: {metric.upper()} (mm)")
            ax.set_xlabel("training step")
            ax.grid(alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=8)
    return fig


def save_figure(fig: Figure, figures_dir: str | os.PathLike, name: str, *, data: pd.DataFrame | None = None,
                references: pd.DataFrame | None = None) -> list[Path]:
    """Write ``fig`` as ``name.png`` and ``name.pdf`` (:func:`metacomp_lite.method.atomic.save_figure`) and the curve
    with
    its reference levels as ``name.csv`` into ``figures_dir``."""
    out = Path(figures_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = atomic.save_figure(fig, out / name, dpi=130)
    if data is not None:
        table = data if references is None else pd.concat([data, references.assign(step=None)], ignore_index=True)
        path = out / f"{name}.csv"
        atomic.write_text(path, table.to_csv(index=False))
        paths.append(path)
    return paths
