"""Notebook-facing views: sample frames, statistics, loss curves, predictions, and the outputs of a notebook.

Each function is one call of a notebook cell; the paper's own figures are in :mod:`metacomp_lite.reporting.paper_figures`
and its tables in :mod:`metacomp_lite.reporting.report_writer`. Figures are ``matplotlib.figure.Figure`` objects (no pyplot
state): :func:`save_outputs` writes them as PNG and, in a notebook, also shows them (as :func:`paper_figures` shows
the paper's), so that an executed notebook carries its figures (``make reproduce`` exports it for readers).
"""

from __future__ import annotations

import datetime as _dt
import os
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from matplotlib.figure import Figure

from ..method import atomic
from ..method.data import load_sequences
from .paper_claims import claims_frame  # noqa: F401 - the notebooks' viz.claims_frame
from .paper_numbers import FIG4_LABELS
from ..study.run_specs import Context, row_label, target_spec
from ..study.result_store import ANY, frames_of, load_predictions, main_job_store, read_store, select

DEPTH_CMAP = "turbo"
#: The resolution of the figures shown in a notebook (dots per inch; the saved PNGs have 120).
SHOW_DPI = 72


def show_figure(fig: Figure, *, dpi: int = SHOW_DPI) -> bool:
    """Show ``fig`` as a PNG output of the running notebook cell; nothing outside a Jupyter kernel.

    ``Figure`` objects without pyplot are not shown by Jupyter on their own (and a cell that assigns one shows
    nothing), so the notebooks' figures are shown explicitly. Returns whether it was shown.
    """
    try:
        from IPython import get_ipython  # noqa: PLC0415
        from IPython.display import Image, display  # noqa: PLC0415
    except ImportError:
        return False
    shell = get_ipython()
    if shell is None or not hasattr(shell, "kernel"):
        return False
    import io  # noqa: PLC0415

    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    display(Image(data=buf.getvalue(), format="png"))
    return True


def _np(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if torch.is_tensor(x) else np.asarray(x)


def _rgb(image: Any) -> np.ndarray:
    return np.clip(_np(image).transpose(1, 2, 0), 0.0, 1.0)


def _depth_panel(ax, depth: Any, vmax: float, *, sparse: bool = False) -> Any:
    d = _np(depth).squeeze()
    if sparse:  # dilate the points a little so that they are visible at notebook size
        ys, xs = np.nonzero(d > 0)
        ax.imshow(np.zeros_like(d), cmap="gray", vmin=0, vmax=1)
        im = ax.scatter(xs, ys, c=d[ys, xs], s=2, cmap=DEPTH_CMAP, vmin=0, vmax=vmax, linewidths=0)
    else:
        im = ax.imshow(np.ma.masked_where(d <= 0, d), cmap=DEPTH_CMAP, vmin=0, vmax=vmax, interpolation="nearest")
    ax.set_axis_off()
    return im


def manifest_table(manifest: dict[str, Any]) -> pd.DataFrame:
    """One row per domain and split: sequences, frames, resolution, and whether it was generated here."""
    rows = []
    for domain, info in manifest.items():
        if info.get("missing"):
            rows.append({"domain": domain, "root": info["root"], "missing": True})
            continue
        seqs = pd.DataFrame(info["sequences"])
        for split, grp in seqs.groupby(seqs["split"].fillna("-")):
            rows.append({"domain": domain, "split": split, "sequences": len(grp), "frames": int(grp["frames"].sum()),
                         "size": f"{grp['height'].iloc[0]}x{grp['width'].iloc[0]}", "generated": info["generated"],
                         "root": info["root"]})
    return pd.DataFrame(rows)


def _first_frames(ctx: Context) -> dict[str, dict[str, Any]]:
    picks = {"vkitti-like (source)": ("vkitti2", {"conditions": ["clone"]}),
             "kitti-like (target)": ("kitti", {"split": "val"}),
             "void-like (far source)": ("void", {"split": "train"}),
             "real KITTI frames": ("kitti_real", {"split": "val"})}
    out = {}
    for title, (domain, opts) in picks.items():
        root = ctx.roots[domain]
        if not root.exists():
            continue
        seqs = load_sequences("kitti" if domain == "kitti_real" else domain, root, **opts)
        if seqs:
            out[title] = seqs[0][min(1, len(seqs[0]) - 1)]
    return out


def show_domains(ctx: Context) -> Figure:
    """Image, sparse input and ground truth of one frame of every domain (depth coloured, metres)."""
    frames = _first_frames(ctx)
    fig = Figure(figsize=(12, 2.2 * len(frames)), layout="constrained")
    axes = fig.subplots(len(frames), 3, squeeze=False)
    for r, (title, item) in enumerate(frames.items()):
        vmax = float(item["gt"].max()) or 1.0
        axes[r, 0].imshow(_rgb(item["image"]))
        axes[r, 0].set_title(f"{title}: image", fontsize=9)
        axes[r, 0].set_axis_off()
        _depth_panel(axes[r, 1], item["sparse"], vmax, sparse=True)
        dens = float((item["sparse"] > 0).float().mean())
        axes[r, 1].set_title(f"sparse input ({100 * dens:.2f} % of pixels)", fontsize=9)
        im = _depth_panel(axes[r, 2], item["gt"], vmax)
        axes[r, 2].set_title("ground truth", fontsize=9)
        fig.colorbar(im, ax=axes[r, 2], label="depth (m)", shrink=0.8)
    return fig


def show_conditions(ctx: Context, *, scene: str = "Scene01", frame: int = 1) -> Figure:
    """One vkitti-like frame under the six conditions (same geometry), and its depth."""
    seqs = load_sequences("vkitti2", ctx.roots["vkitti2"], scenes=[scene])
    fig = Figure(figsize=(14, 3.6), layout="constrained")
    axes = fig.subplots(2, 4)
    for ax, seq in zip(axes.flat, seqs[:6]):
        ax.imshow(_rgb(seq[frame]["image"]))
        ax.set_title(seq.name, fontsize=8)
        ax.set_axis_off()
    if seqs:
        gt = seqs[0][frame]["gt"]
        im = _depth_panel(axes.flat[6], gt, float(gt.max()) or 1.0)
        axes.flat[6].set_title("depth (shared)", fontsize=8)
        fig.colorbar(im, ax=axes.flat[6], label="m")
    axes.flat[7].set_axis_off()
    return fig


def domain_statistics(ctx: Context, *, max_frames_per_sequence: int | None = None) -> pd.DataFrame:
    """Per frame: domain, video, frame, sparse and ground-truth density (fraction of pixels), gt depth range (m)."""
    rows = []
    for domain, kind, opts_list in (("vkitti2", "vkitti2", [{}]), ("kitti", "kitti", [{"split": "train"}, {"split": "val"}]),
                                    ("void", "void", [{"split": "train"}, {"split": "test"}]),
                                    ("kitti_real", "kitti", [{"split": "val"}])):
        root = ctx.roots[domain]
        if not root.exists():
            continue
        for opts in opts_list:
            try:
                seqs = load_sequences(kind, root, max_frames=max_frames_per_sequence, **opts)
            except (FileNotFoundError, ValueError):
                continue
            for seq in seqs:
                for i in range(len(seq)):
                    item = seq[i]
                    gt = item["gt"]
                    valid = gt[gt > 0]
                    rows.append({"domain": domain, "split": opts.get("split", ""), "video": seq.name, "index": i,
                                 "sparse_density": float((item["sparse"] > 0).float().mean()),
                                 "gt_density": float((gt > 0).float().mean()),
                                 "depth_min": float(valid.min()) if valid.numel() else np.nan,
                                 "depth_median": float(valid.median()) if valid.numel() else np.nan,
                                 "depth_max": float(valid.max()) if valid.numel() else np.nan})
    return pd.DataFrame(rows)


def density_histograms(stats: pd.DataFrame) -> Figure:
    """Histograms of sparse density, ground-truth density and median depth per domain."""
    fig = Figure(figsize=(13, 3.2), layout="constrained")
    axes = fig.subplots(1, 3)
    for domain, grp in stats.groupby("domain"):
        axes[0].hist(100 * grp["sparse_density"], bins=20, alpha=0.6, label=domain)
        axes[1].hist(100 * grp["gt_density"], bins=20, alpha=0.6, label=domain)
        axes[2].hist(grp["depth_median"].dropna(), bins=20, alpha=0.6, label=domain)
    for ax, title in zip(axes, ("sparse input (% of pixels)", "ground truth (% of pixels)", "median gt depth (m)")):
        ax.set_xlabel(title)
        ax.set_ylabel("frames")
    axes[0].legend(fontsize=8)
    return fig


def _losses(run: Path) -> pd.DataFrame:
    path = Path(run) / "losses.csv"
    return pd.read_csv(path) if path.exists() else pd.DataFrame()


def plot_loss_curves(runs: dict[str, Path], *, window: int = 10) -> Figure:
    """Training loss against the step for each run (running mean over ``window`` steps; meta: inner and outer)."""
    fig = Figure(figsize=(11, 3.4), layout="constrained")
    ax = fig.subplots()
    for label, run in runs.items():
        df = _losses(run)
        if df.empty:
            continue
        for col, style in (("loss_in", ":"), ("loss_in2", ":"), ("loss", "-")):
            if col in df:
                name = label if col == "loss" else f"{label} {col}"
                ax.plot(df["step"], df[col].rolling(window, min_periods=1).mean(), style, label=name)
    ax.set_xlabel("step")
    ax.set_ylabel("loss (running mean)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    return fig


def final_losses(runs: dict[str, Path], *, last: int = 20) -> dict[str, float]:
    """Mean of the last ``last`` training losses of each run."""
    return {k: float(_losses(v)["loss"].tail(last).mean()) for k, v in runs.items() if not _losses(v).empty}


@torch.no_grad()
def show_predictions(ctx: Context, runs: dict[str, Path], *, domain: str = "vkitti2", n: int = 3) -> Figure:
    """A few frames of ``domain``: image, ground truth and each run's prediction (one colour scale per row)."""
    from ..method.online import predict  # noqa: PLC0415 - the same prediction path the evaluation scores
    from ..method.runs import load_trained  # noqa: PLC0415

    opts = {"conditions": ["clone"]} if domain == "vkitti2" else {"split": "val" if domain == "kitti" else "test"}
    seq = load_sequences(domain, ctx.roots[domain], **opts)[0]
    models = {k: load_trained(v, device="cpu") for k, v in runs.items()}
    idx = np.linspace(1, len(seq) - 1, n).astype(int)
    fig = Figure(figsize=(3.2 * (2 + len(models)), 1.5 * n + 0.6), layout="constrained")
    axes = fig.subplots(n, 2 + len(models), squeeze=False)
    for r, i in enumerate(idx):
        item = {k: (v.unsqueeze(0) if torch.is_tensor(v) else v) for k, v in seq[int(i)].items()}
        vmax = float(item["gt"].max()) or 1.0
        axes[r, 0].imshow(_rgb(item["image"][0]))
        axes[r, 0].set_axis_off()
        _depth_panel(axes[r, 1], item["gt"], vmax)
        for c, (label, model) in enumerate(models.items(), 2):
            im = _depth_panel(axes[r, c], predict(model, item).clamp(min=0), vmax)
            if r == 0:
                axes[r, c].set_title(label, fontsize=9)
        if r == 0:
            axes[r, 0].set_title("image", fontsize=9)
            axes[r, 1].set_title("ground truth", fontsize=9)
        fig.colorbar(im, ax=axes[r, -1], label="m", shrink=0.8)
    return fig


def inner_step_diagnostic(ctx: Context, run: str | os.PathLike, *, rules: tuple[str, ...] = ("paper", "adam"),
                          device: str = "cpu") -> dict[str, Any]:
    """:func:`metacomp_lite.study.inner_step_diagnostic.inner_step_diagnostic` for a meta-training run: on the weights it started from
    (its ``init_from``, e.g. the L_f checkpoint it continues; else its final weights) and the batch of its first step,
    the paper's rule (SGD at the profile variant's alpha) beside the run's own rule at the run's alpha, with the
    profile's online rate. Returns the diagnostic dict (``frame``: the table to show)."""
    from ..method import checkpoint
    from ..study import inner_step_diagnostic as diagnostics  # noqa: PLC0415
    from ..method.model import build_model  # noqa: PLC0415

    run = Path(run)
    cfg = atomic.read_json(run / "config.json")
    model = build_model(**cfg["model_config"]).to(device)
    source = Path(cfg["init_from"]) if cfg.get("init_from") else run
    model.load_state_dict(checkpoint.load_weights(source / "model.safetensors", map_location=device))
    step = 0
    if cfg.get("init_continue") and (source / "state.json").exists():
        step = int(atomic.read_json(source / "state.json")["step"])
    batch = diagnostics.training_batch(cfg["data"], batch_size=int(cfg["batch_size"]), seed=int(cfg["seed"]),
                                       step=step, device=device)
    own = cfg.get("inner_rule", "paper")
    paper_alpha = float(ctx.profile["train"].get("variants", {}).get("paper", {}).get("alpha", 1e-7))
    rates = {r: (float(cfg["alpha"]) if r == own else paper_alpha if r == "paper" else float(ctx.profile["online"]["lr"]))
             for r in rules}
    return diagnostics.inner_step_diagnostic(model, batch, rates=rates, online_lr=float(ctx.profile["online"]["lr"]),
                                             inner_floor=float(cfg.get("inner_floor", diagnostics.INNER_FLOOR)))


def save_outputs(ctx: Context, notebook: str, *, figures: dict[str, Figure] | None = None,
                 tables: dict[str, pd.DataFrame] | None = None, data: dict[str, Any] | None = None,
                 show: bool = True) -> Path:
    """A notebook's last cell: its figures (PNG, 120 dpi), tables (CSV) and data (JSON) in
    ``OUT/outputs/<notebook>/``; with ``show``, the figures are also shown in the notebook (:func:`show_figure`)."""
    out = ctx.out / "outputs" / notebook
    out.mkdir(parents=True, exist_ok=True)
    for name, fig in (figures or {}).items():
        if fig is None:
            continue
        with atomic.atomic_path(out / f"{name}.png") as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        if show:
            show_figure(fig)
    for name, df in (tables or {}).items():
        atomic.write_text(out / f"{name}.csv", pd.DataFrame(df).to_csv(index=False))
    if data:
        atomic.write_json(out / "results.json", data)
    return out


# ------------------------------------------------------------------------------------ curves and paper figures

def curves_for(ctx: Context, *, target: str = "kitti", seed: int = 0) -> dict[str, pd.DataFrame]:
    """Per-frame tables of the Table I rows with CoarseNet on ``target`` for one seed: {label: frames}."""
    sel = select(read_store(ctx), source="vkitti2", target=target, train_density=ANY, test_density=None,
                 condition=ANY, use_coarse=True, seed=seed)
    return {row["label"]: frames_of(ctx, row) for _, row in sel.iterrows()}


def reference_curves_for(ctx: Context, *, target: str = "kitti", seed: int = 0) -> dict[str, pd.DataFrame]:
    """Per-frame tables of the reference rows (nearest, classical, CoarseNet only) beside :func:`curves_for`."""
    from .paper_figures import reference_frames_from_store  # noqa: PLC0415

    return reference_frames_from_store(read_store(ctx), ctx.out, target=target, seed=seed)


def figure_table_2(ctx: Context, *, seed: int = 0) -> Figure | None:
    """Notebook 06's figure: the void-pretrained models' RMSE under OA on the longest kitti-like video, with the
    reference rows (:func:`metacomp_lite.reporting.table_figures.figure_domain_gap`); None when nothing is stored."""
    from . import paper_figures as F  # noqa: PLC0415
    from .table_figures import DOMAIN_GAP_METHODS, figure_domain_gap  # noqa: PLC0415

    store = read_store(ctx)
    labels = [lab for m in DOMAIN_GAP_METHODS for lab in (m, m + "+OA")]
    frames = F.frames_from_store(store, ctx.out, labels=labels, source="void", train_density=ANY, target="kitti",
                                 seed=seed)
    if not frames:
        return None
    refs = F.reference_frames_from_store(store, ctx.out, source="void", train_density=ANY, target="kitti", seed=seed,
                                         labels=("nearest", "classical",
                                                 *(f"CoarseNet only ({m})" for m in DOMAIN_GAP_METHODS)))
    return figure_domain_gap(frames, references=refs)


def figure_table_3(table: Any) -> Figure:
    """Notebook 07's figure: Table III's OA gain as heat maps (:func:`~metacomp_lite.reporting.table_figures.
    figure_sparsity_gain`)."""
    from .table_figures import figure_sparsity_gain  # noqa: PLC0415

    return figure_sparsity_gain(table)


def figure_table_5(table: Any) -> Figure:
    """Notebook 08's figure: Table V per condition and its spread (:func:`~metacomp_lite.reporting.table_figures.
    figure_conditions`)."""
    from .table_figures import figure_conditions  # noqa: PLC0415

    return figure_conditions(table)


def save_paper_figure(fig: Figure | None, figures_dir: str | os.PathLike, name: str) -> str | None:
    """Write ``fig`` as ``figures_dir/name.{png,pdf}`` (the paper_figures README lists it); None writes nothing."""
    if fig is None:
        return None
    out = Path(figures_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic.save_figure(fig, out / name)
    return str(out / name)


def _video_by_length(frames: pd.DataFrame, which: str) -> str:
    lengths = frames.groupby("video").size().sort_values()
    return str(lengths.index[0] if which == "short" else lengths.index[-1])


def figure_5_from(curves: dict[str, pd.DataFrame], *, video: str = "short",
                  references: dict[str, pd.DataFrame] | None = None) -> Figure | None:
    """Fig. 5 on the shortest (``"short"``) or a named video of the kitti-like target; ``references``
    (:func:`reference_curves_for`) as horizontal lines."""
    from .paper_figures import figure_5  # noqa: PLC0415

    if not curves:
        return None
    any_frames = next(iter(curves.values()))
    name = _video_by_length(any_frames, video) if video in ("short", "long") else video
    return figure_5(curves, name, references=references)


def figure_6_from(curves: dict[str, pd.DataFrame], *, video: str = "long",
                  references: dict[str, pd.DataFrame] | None = None) -> Figure | None:
    """Fig. 6 on the longest (``"long"``) or a named video of the kitti-like target; ``references`` as lines."""
    from .paper_figures import figure_6  # noqa: PLC0415

    if not curves:
        return None
    any_frames = next(iter(curves.values()))
    name = _video_by_length(any_frames, video) if video in ("short", "long") else video
    return figure_6(curves, name, references=references)


def figure_4_inputs(ctx: Context, *, seed: int = 0) -> tuple[list[Any], dict[str, list[Any]], list[Any]] | None:
    """Images, kept predictions per label and ground truths of the frames kept for Fig. 4 (first kitti video)."""
    sel = select(read_store(ctx), source="vkitti2", target="kitti", train_density=ANY, test_density=None,
                 condition=ANY, seed=seed)
    sel = sel[sel["label"].isin(FIG4_LABELS)]
    preds: dict[str, dict[str, Any]] = {}
    for _, row in sel.iterrows():
        path = ctx.out / "store" / "predictions" / f"{row['key']}.safetensors"
        if path.exists():
            preds[row["label"]] = load_predictions(ctx, row["key"])
    if len(preds) < len(FIG4_LABELS):
        return None
    keys = sorted(next(iter(preds.values())), key=lambda k: (k.split("/")[0], int(k.split("/")[1])))
    video = keys[0].split("/")[0]
    keys = [k for k in keys if k.split("/")[0] == video]
    data, _ = target_spec(ctx, "kitti")
    seq = next(s for s in load_sequences(data["kind"], data["root"], **data["options"]) if s.name == video)
    idx = [int(k.split("/")[1]) for k in keys]
    images = [seq[i]["image"] for i in idx]
    gts = [seq[i]["gt"] for i in idx]
    return images, {label: [preds[label][k] for k in keys] for label in FIG4_LABELS}, gts


def depthnet_gain_figure(ctx: Context, figures_dir: str | os.PathLike, *,
                         save: bool = False) -> tuple[pd.DataFrame, Figure] | None:
    """What DepthNet adds over its CoarseNet map per target (L_f, no OA; :func:`metacomp_lite.reporting.
    depthnet_figures.depthnet_gain` of the main job's store): writes ``figure_depthnet_gain.csv`` in ``figures_dir``
    (with ``save``, the figure's PNG and PDF too) and returns ``(gain, figure)``, or None when the store has none of
    the cells (notebook 02 after :func:`metacomp_lite.experiments.cells_depthnet_gain`; notebook 09)."""
    from . import depthnet_figures as capacity  # noqa: PLC0415
    from .paper_figures import save_figure  # noqa: PLC0415

    gain = capacity.depthnet_gain(main_job_store(ctx))
    if not gain[["final", "coarse"]].notna().any(axis=None):
        return None
    out = Path(figures_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / "figure_depthnet_gain.csv", gain.to_csv(index=False))
    fig = capacity.figure_depthnet_gain(gain)
    if save:
        save_figure(fig, out / "figure_depthnet_gain")
    return gain, fig


def paper_figures(ctx: Context, figures_dir: str | os.PathLike, *, seed: int = 0, show: bool = True) -> dict[str, str]:
    """Figs. 4-6 and the three schematics, saved as PNG + PDF in ``figures_dir`` (and, with ``show``, shown in the
    notebook: :func:`show_figure`); {name: path stem}."""
    from . import paper_figures as F  # noqa: PLC0415

    out = Path(figures_dir)
    out.mkdir(parents=True, exist_ok=True)
    made: dict[str, Figure | None] = {"figure_network": F.figure_network(), "figure_dml": F.figure_dml(),
                                      "figure_online": F.figure_online()}
    fig4 = figure_4_inputs(ctx, seed=seed)
    if fig4 is not None:
        images, preds, gts = fig4
        made["figure_4"] = F.figure_4(images, preds, gts)
    curves = curves_for(ctx, target="kitti", seed=seed)
    refs = reference_curves_for(ctx, target="kitti", seed=seed)
    made["figure_5"] = figure_5_from(curves, video="short", references=refs)
    made["figure_6"] = figure_6_from(curves, video="long", references=refs)
    gain = depthnet_gain_figure(ctx, out)  # also notebook 02's, from the same store: the same files
    if gain is not None:
        made["figure_depthnet_gain"] = gain[1]
    paths = {}
    for name, fig in made.items():
        if fig is not None:
            F.save_figure(fig, out / name)
            paths[name] = str(out / name)
            if show:
                show_figure(fig)
    from .many_seeds import FIGURE_NAME as MANY_SEEDS  # noqa: PLC0415
    from .meta_budget import FIGURE_NAME  # noqa: PLC0415
    # written by notebooks 06-08, 10 and 11 / scripts/depthnet_factors.py, kept if there
    for kept in ("figure_table_2", "figure_table_3", "figure_table_5", FIGURE_NAME, MANY_SEEDS, "figure_capacity"):
        if (out / f"{kept}.png").exists():
            paths[kept] = str(out / kept)
    return paths


def provenance(ctx: Context) -> dict[str, Any]:
    """Profile, commit, date and the timings of the last ``make reproduce`` (if recorded) of this results folder."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).resolve().parents[2], check=False).stdout.strip() or "unknown"
    except OSError:
        commit = "unknown"
    rep = ctx.out / "reproduce.json"
    timing = atomic.read_json(rep) if rep.exists() else {}
    return {"profile": ctx.profile["name"], "commit": commit, "date": _dt.date.today().isoformat(),
            "seconds_of_notebooks_before_this_one": timing.get("total_seconds"), "notebook_seconds": timing.get("seconds"),
            "seeds": ctx.seeds}


def paper_readme(ctx: Context, figures_dir: str | os.PathLike, *, tables: Any, claims: list[dict[str, Any]],
                 figures: dict[str, str], rerun_noise: dict[str, Any] | None = None) -> str:
    """Write ``figures_dir/README.md`` (every table and figure, one paragraph each; with ``rerun_noise``, the power
    beyond the rerun floor) and return its text."""
    from .report_writer import write_readme  # noqa: PLC0415

    if isinstance(tables, dict) and "tables" in tables:  # the return value of report.write_tables
        tables = tables["tables"]
    path = write_readme(figures_dir, tables, claims, figures, provenance(ctx), rerun_noise=rerun_noise)
    return Path(path).read_text() if path else ""


__all__ = ["show_figure", "manifest_table", "show_domains", "show_conditions", "domain_statistics", "density_histograms",
           "plot_loss_curves", "final_losses", "show_predictions", "save_outputs", "curves_for",
           "reference_curves_for", "figure_5_from", "figure_table_2", "figure_table_3", "figure_table_5",
           "save_paper_figure",
           "figure_6_from", "figure_4_inputs", "paper_figures", "claims_frame", "provenance", "paper_readme",
           "row_label"]
