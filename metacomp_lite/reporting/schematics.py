"""The schematics of the paper's Figs. 1-3 as matplotlib :class:`~matplotlib.figure.Figure` objects, drawn with
patches (no image files): :func:`figure_network` (the self-supervised framework), :func:`figure_dml` (disentangled
meta-learning, Alg. 2) and :func:`figure_online` (online adaptation, Eq. 7). Their captions are
:data:`metacomp_lite.reporting.paper_figures.FIGURE_TEXT`.
"""

from __future__ import annotations

from typing import Any

from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

__all__ = ["figure_network", "figure_dml", "figure_online"]


def _canvas(size: tuple[float, float], xlim: tuple[float, float], ylim: tuple[float, float]) -> tuple[Figure, Any]:
    fig = Figure(figsize=size)
    ax = fig.add_axes((0.01, 0.01, 0.98, 0.98))
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.axis("off")
    return fig, ax


def _box(ax: Any, x: float, y: float, w: float, h: float, text: str, colour: str = "#dbe8f6",
         fontsize: float = 9) -> dict[str, tuple[float, float]]:
    """A rounded box with centred text; returns its anchor points (l, r, t, b, c)."""
    ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.02,rounding_size=0.12", fc=colour, ec="0.25",
                                lw=1.0))
    ax.text(x + w / 2, y + h / 2, text, ha="center", va="center", fontsize=fontsize)
    return {"l": (x, y + h / 2), "r": (x + w, y + h / 2), "t": (x + w / 2, y + h), "b": (x + w / 2, y),
            "c": (x + w / 2, y + h / 2)}


def _arrow(ax: Any, p0: tuple[float, float], p1: tuple[float, float], text: str | None = None, *,
           colour: str = "0.2", rad: float = 0.0, ls: str = "-", fontsize: float = 8,
           offset: tuple[float, float] = (0.0, 0.12)) -> None:
    ax.add_patch(FancyArrowPatch(p0, p1, arrowstyle="-|>", mutation_scale=11, color=colour, lw=1.1, linestyle=ls,
                                 connectionstyle=f"arc3,rad={rad}", shrinkA=2, shrinkB=2))
    if text:
        ax.text((p0[0] + p1[0]) / 2 + offset[0], (p0[1] + p1[1]) / 2 + offset[1], text, ha="center", va="bottom",
                fontsize=fontsize, color=colour)


def figure_network() -> Figure:
    """The self-supervised framework of the paper's Fig. 1 (CoarseNet, DepthNet, PoseNet, warp, losses).

    Returns:
        A Figure with 1 axis (a drawing; no data).
    """
    fig, ax = _canvas((10.0, 5.0), (0, 13), (0, 6.8))
    s = _box(ax, 0.2, 4.4, 1.8, 0.9, "sparse depth\n$S_t$", "#f3f3f3")
    it = _box(ax, 0.2, 2.7, 1.8, 0.9, "image $I_t$", "#f3f3f3")
    ip = _box(ax, 0.2, 0.6, 1.8, 0.9, "image $I_{t-1}$", "#f3f3f3")
    cn = _box(ax, 3.0, 4.4, 2.0, 0.9, "CoarseNet\n(normalized conv.)", "#fde2c8")
    dn = _box(ax, 6.0, 3.3, 2.0, 0.9, "DepthNet", "#d8ecd2")
    pn = _box(ax, 3.0, 0.6, 2.0, 0.9, "PoseNet", "#e5daf1")
    wp = _box(ax, 8.6, 0.6, 1.7, 0.9, "warp\n$\\hat I_t(P_t, I_{t-1}, T)$", "#f3f3f3", fontsize=8)
    pt = _box(ax, 8.6, 3.3, 1.7, 0.9, "final depth\n$P_t$", "#f3f3f3")
    lf = _box(ax, 11.0, 2.0, 1.9, 2.2, "$\\mathcal{L}_f$:\n$w_{sd}\\mathcal{L}_{sd}(P_t,S_t)$\n"
              "$w_{ph}\\mathcal{L}_{ph}(\\hat I_t, I_t)$\n$w_{sm}\\mathcal{L}_{sm}(P_t)$", "#fbe3e3", fontsize=7.5)
    lc = _box(ax, 11.0, 4.6, 1.9, 1.2, "$\\mathcal{L}_c$:\n$\\mathcal{L}_{sd}(C_t,S_t)$,\n"
              "$\\mathcal{L}_{ph}(\\hat I_t(C_t), I_t)$", "#fbe3e3", fontsize=7.5)
    _arrow(ax, s["r"], cn["l"])
    _arrow(ax, cn["r"], dn["t"], "coarse $C_t$", rad=-0.25, offset=(1.0, 0.05))
    _arrow(ax, it["r"], dn["l"])
    _arrow(ax, it["r"], pn["t"], rad=0.2)
    _arrow(ax, ip["r"], pn["l"])
    _arrow(ax, dn["r"], pt["l"])
    _arrow(ax, pn["r"], wp["l"], "$T_{t\\rightarrow t-1}$")
    _arrow(ax, pt["b"], wp["t"])
    _arrow(ax, ip["b"], (wp["b"][0], wp["b"][1]), rad=0.12, ls="--")
    _arrow(ax, pt["r"], lf["l"])
    _arrow(ax, wp["r"], lf["l"])
    _arrow(ax, cn["t"], lc["l"], rad=-0.15, ls="--")
    ax.text(6.5, 6.45, "Self-supervised framework (paper Fig. 1)", ha="center", fontsize=10, weight="bold")
    return fig


def figure_dml() -> Figure:
    """Disentangled meta-learning, the paper's Fig. 2 / Alg. 2: two inner steps, one outer step.

    Returns:
        A Figure with 1 axis.
    """
    fig, ax = _canvas((10.0, 3.6), (0, 13), (0, 4.7))
    th = _box(ax, 0.2, 2.0, 1.6, 1.0, "$\\theta = \\{\\theta^c, \\theta^d, \\theta^p\\}$", "#f3f3f3")
    s1 = _box(ax, 2.6, 2.0, 2.6, 1.0, "inner step 1: $\\mathcal{L}_c$ on $\\mathcal{D}_t$\n"
              "$\\theta^c_{t+1} = \\theta^c_t - \\alpha\\nabla\\mathcal{L}_c$", "#fde2c8", fontsize=8)
    s2 = _box(ax, 6.0, 2.0, 2.9, 1.0, "inner step 2: $\\mathcal{L}_f(\\theta^c_{t+1})$ on $\\mathcal{D}_t$\n"
              "$\\theta^{d,p}_{t+1} = \\theta^{d,p}_t - \\alpha\\nabla\\mathcal{L}_f$", "#d8ecd2", fontsize=8)
    out = _box(ax, 9.8, 2.0, 3.0, 1.0, "outer: $\\mathcal{L}_f(\\theta_{t+1})$ on $\\mathcal{D}_{t+1}$",
               "#fbe3e3", fontsize=8)
    _arrow(ax, th["r"], s1["l"], "$\\theta_t$")
    _arrow(ax, s1["r"], s2["l"], "$\\theta^c_{t+1}$")
    _arrow(ax, s2["r"], out["l"], "$\\theta_{t+1}$")
    _arrow(ax, out["b"], th["b"], "$\\theta \\leftarrow \\theta - \\beta\\nabla_\\theta\\mathcal{L}_{out}$ (Adam)",
           rad=-0.35, colour="tab:red", offset=(0.0, -1.55))
    ax.text(5.75, 3.45, "inner loop (SGD, $\\alpha$): meta-training on $\\mathcal{D}_t=\\{I_{t-1}, I_t, S_t\\}$",
            ha="center", fontsize=9)
    ax.text(11.3, 3.45, "outer loop (meta-testing)", ha="center", fontsize=9)
    ax.text(6.5, 4.2, "Disentangled meta-learning, DML (paper Fig. 2)", ha="center", fontsize=10, weight="bold")
    return fig


def figure_online(n_frames: int = 3) -> Figure:
    """Online adaptation on a target video, the paper's Fig. 3 / Eq. 7 (score, then adapt, frame by frame).

    Args:
        n_frames: frames drawn (>= 2).
    Returns:
        A Figure with 1 axis.
    """
    if n_frames < 2:
        raise ValueError(f"figure_online: n_frames must be >= 2, got {n_frames}")
    width = 4.2 * n_frames - 0.6
    fig, ax = _canvas((min(2.9 * n_frames + 1.5, 14.0), 4.0), (0, width), (0, 5.6))
    prev = None
    for k in range(n_frames):
        x = 0.4 + 4.2 * k
        t = "t" if k == 0 else f"t+{k}"
        fr = _box(ax, x, 3.8, 2.8, 0.8, f"frame ${t}$: $I_{{{t}}}, S_{{{t}}}$", "#f3f3f3", fontsize=8)
        st = _box(ax, x, 0.4, 2.8, 2.6, f"1. score $P_{{{t}}}$ (then adapt)\n2. PoseNet: $T_{{{t}}}$\n"
                  f"3. $\\theta^c \\leftarrow \\theta^c - \\gamma\\nabla\\mathcal{{L}}_c$\n"
                  f"4. $\\theta^{{d,p}} \\leftarrow \\theta^{{d,p}} - \\gamma\\nabla\\mathcal{{L}}_f$",
                  "#d8ecd2", fontsize=8)
        _arrow(ax, fr["b"], st["t"])
        if prev is not None:
            _arrow(ax, prev["r"], st["l"], f"$\\theta_{{{k}}}$")
        prev = st
    ax.text(width / 2, 5.1, "Online adaptation on a target video (paper Fig. 3); the model is reset to the "
            "pre-trained $\\theta_0$ for every video", ha="center", fontsize=9, weight="bold")
    return fig
