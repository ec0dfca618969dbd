"""Table I's question at many seeds (notebook 11): meta-learning against its control with as many trained models as
the question needs.

The main job trains three models per method (the profile's seeds), and its power analysis says that a 1 % RMSE
difference between meta-learning and its control needs 20-40 of them (docs/decisions.md, "Verdicts that survive a
rerun"). This study trains Table I's models with CoarseNet (L_f, BML, DML and the null row, each scored with and without
online adaptation on the kitti-like val videos) at seeds 0 ... n-1 and compares them as the claims do:

- a paired difference over the shared (video, seed) units, its 95 % interval a Student-t interval over the per-seed
  means (:func:`metacomp_lite.reporting.statistics.compare`, the trained model is the unit of replication);
- the noise floor of :func:`metacomp_lite.reporting.paper_claims.floor_fn`: the null row's (``L_f-NULL+OA - L_f+OA``
  at the same seeds, its interval's largest |value|) for two different trained models, and the rerun floor of the
  supplementary table's measurement (``rerun_noise.json`` of ``make rerun-check``, measured on the profile's own seeds
  and applied here at k seeds: held out, the extra seeds were not rerun), the larger of the two;
- the band rule: *holds* only when the interval lies below ``-floor``, *fails* only above ``+floor``.

Beside each comparison stands **the paper's effect** (its Table I, relative to its control row) and whether our
interval, widened by the floor, **excludes** it: a meta-learning gain of the paper's size that our models do not show
is a finding, whatever the verdict on 0. The running frame repeats every comparison on the first k seeds (k = 3, the
main job's, ... n): how the interval narrows as models are added. Files: ``table_many_seeds.{csv,md}`` and
``figure_many_seeds.{csv,png,pdf}``; with the study's L_f models, ``table_depthnet_gain_seeds.{csv,md}``: what DepthNet
adds over its own CoarseNet map per seed (:func:`metacomp_lite.reporting.depthnet_figures.depthnet_gain_seeds`).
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
from ..method.defaults import TRAIN_DENSITY
from ..study.result_store import index_store, select
from . import paper_numbers as P
from . import statistics as C
from .depthnet_figures import depthnet_gain_seeds  # noqa: F401 - notebook 11's namespace (X.seeds)
from .paper_claims import floor_fn
from .paper_tables import CONTROL_ROW, NULL_ROW

__all__ = ["COMPARISONS", "FIGURE_NAME", "TABLE_NAME", "GAIN_TABLE_NAME", "RERUN_TABLE", "depthnet_gain_seeds",
           "unit_rows", "compare_at", "many_seeds_frame",
           "running_frame", "seeds_needed", "design_needs", "table_head", "plot_many_seeds",
           "write_many_seeds"]

FIGURE_NAME = "figure_many_seeds"
TABLE_NAME = "table_many_seeds"
#: what DepthNet adds over its CoarseNet map per seed (:func:`depthnet_gain_seeds`), written beside the table
GAIN_TABLE_NAME = "table_depthnet_gain_seeds"
#: the rerun measurement whose floors apply (the supplementary table: Table I's setting, L_f, BML, DML and the null)
RERUN_TABLE = "table_s1"
#: (name, a, b): "a lower than b" in RMSE. A row name is a store label; ``drop X`` is X - X+OA per unit (the RMSE that
#: online adaptation removes from model X), so ``drop L_f`` against ``drop BML`` asks claim 2: does meta-learning gain
#: more from OA than L_f does ("holds": the meta row's drop is larger)
COMPARISONS: list[tuple[str, str, str]] = [
    ("BML+OA - L_f+OA", "BML+OA", "L_f+OA"),
    ("DML+OA - L_f+OA", "DML+OA", "L_f+OA"),
    ("DML+OA - BML+OA", "DML+OA", "BML+OA"),
    ("BML - L_f", "BML", "L_f"),
    ("DML - L_f", "DML", "L_f"),
    ("L_f+OA - L_f", "L_f+OA", "L_f"),
    ("drop L_f - drop BML", "drop L_f", "drop BML"),
    ("drop L_f - drop DML", "drop L_f", "drop DML"),
]
#: the comparisons the figure draws (the paper's central question: meta-learning + OA against its control)
FIGURE_COMPARISONS = ("BML+OA - L_f+OA", "DML+OA - L_f+OA")
_WHERE = dict(source="vkitti2", target="kitti", train_density=TRAIN_DENSITY, test_density=None, condition="")


def unit_rows(store: pd.DataFrame, seeds: list[int] | None = None, column: str = "rmse") -> dict[str, pd.Series]:
    """{label: per-(video, seed) values of ``column``} of the study's rows (L_f, BML, DML with and without OA, and
    the null row) in Table I's setting, at ``seeds`` (None: every seed in the store); ``drop X`` = X - X+OA."""
    st = index_store(store)
    out: dict[str, pd.Series] = {}
    for label in ("L_f", "L_f+OA", "BML", "BML+OA", "DML", "DML+OA", NULL_ROW):
        rows = select(st, label, **_WHERE)
        if seeds is not None:
            rows = rows[rows["seed"].astype(int).isin([int(s) for s in seeds])]
        out[label] = C.unit_values(rows, column)
    for m in ("L_f", "BML", "DML"):
        x, y = out[m], out[m + "+OA"]
        shared = x.index.intersection(y.index) if len(x) and len(y) else []
        out["drop " + m] = (x.loc[shared] - y.loc[shared]) if len(shared) else pd.Series(dtype=float)
    return out


def _paper_effect(a: str, b: str) -> float:
    """The paper's Table I effect of "a - b" relative to its control's RMSE (a fraction; ``drop X`` from its rows)."""
    t = {k: v["rmse"] for k, v in P.TABLE_1.items()}

    def value(row: str) -> float:
        if row.startswith("drop "):
            m = row[5:]
            return t[m] - t[m + "+OA"]
        return t[row]
    level = t[CONTROL_ROW] if a.startswith("drop ") else t[b]
    return (value(a) - value(b)) / level


def _rows_of(name: str) -> list[str]:
    return [name[5:], name[5:] + "+OA"] if name.startswith("drop ") else [name]


def compare_at(units: Mapping[str, pd.Series], *, rerun_noise: Mapping[str, Any] | None = None) -> pd.DataFrame:
    """Every comparison of :data:`COMPARISONS` on ``units`` (:func:`unit_rows`), one row each:

    - ``comparison``, ``a``, ``b``; ``diff``, ``lo``, ``hi`` (mm); ``rel`` (a fraction of b's mean; of L_f+OA's for
      the drops); ``seeds``;
    - ``floor`` (mm, NaN: none) and ``floor_text``; ``verdict`` (band rule with that floor) and ``verdict_null_floor``
      (the null row's floor alone, as the claims report it beside the rerun floor's); ``detectable`` (mm: the
      smallest |diff| the design detects, the floor included);
    - ``paper_rel`` (the paper's effect, a fraction); ``paper_excluded`` (True when the paper's effect, at our level,
      lies outside [lo - floor, hi + floor]); ``bound_rel`` (the largest |effect| that widened interval admits, a
      fraction of the level: effects beyond it are ruled out); ``text``.

    The null comparison (``L_f-NULL+OA - L_f+OA``) comes last, without a floor: it makes the floor."""
    control = units.get(CONTROL_ROW, pd.Series(dtype=float))
    null = C.compare(units.get(NULL_ROW, pd.Series(dtype=float)), control, name_a=NULL_ROW, name_b=CONTROL_ROW)
    nf = max(abs(null["lo"]), abs(null["hi"])) if np.isfinite(null["lo"]) and np.isfinite(null["hi"]) else math.nan
    level = float(control.mean()) if len(control) else math.nan
    rel_floor = {"RMSE": nf / level if np.isfinite(nf) and level else math.nan}
    floor = floor_fn(rel_floor, rerun_noise, RERUN_TABLE)
    null_floor = floor_fn(rel_floor, None, RERUN_TABLE)
    recs = []
    for name, a, b in COMPARISONS:
        ua, ub = units.get(a, pd.Series(dtype=float)), units.get(b, pd.Series(dtype=float))
        rows = _rows_of(a) + _rows_of(b)  # the rerun floor's pairs: (a's rows), (b's rows), or (a, b)
        lv = control if a.startswith("drop ") else ub
        ru = {r: units.get(r, pd.Series(dtype=float)) for r in rows}
        fl, ftext = floor(rows[0], rows[-1], "RMSE", ru, lv)
        base = float(lv.mean()) if len(lv) else math.nan
        cmp = C.compare(ua, ub, name_a=a, name_b=b, floor=fl, floor_text=ftext,
                        level=base if a.startswith("drop ") else None)
        rel = cmp["rel"]
        fl0 = null_floor(rows[0], rows[-1], "RMSE", ru, lv)[0]
        verdict_null = C.compare(ua, ub, name_a=a, name_b=b, floor=fl0)["verdict"]
        paper = _paper_effect(a, b)
        width = cmp["floor"] or 0.0
        excluded = (bool(paper * base < cmp["lo"] - width or paper * base > cmp["hi"] + width)
                    if np.isfinite(cmp["lo"]) and np.isfinite(base) else None)
        bound = (max(abs(cmp["lo"] - width), abs(cmp["hi"] + width)) / base
                 if np.isfinite(cmp["lo"]) and base and np.isfinite(base) else math.nan)
        recs.append({"comparison": name, "a": a, "b": b, "diff": cmp["diff"], "lo": cmp["lo"], "hi": cmp["hi"],
                     "rel": rel, "floor": math.nan if cmp["floor"] is None else cmp["floor"], "floor_text": ftext,
                     "seeds": cmp["seeds"], "verdict": cmp["verdict"], "verdict_null_floor": verdict_null,
                     "detectable": cmp["detectable"], "paper_rel": paper, "paper_excluded": excluded,
                     "bound_rel": bound, "text": cmp["text"]})
    recs.append({"comparison": f"{NULL_ROW} - {CONTROL_ROW}", "a": NULL_ROW, "b": CONTROL_ROW, "diff": null["diff"],
                 "lo": null["lo"], "hi": null["hi"], "rel": null["rel"], "floor": math.nan, "floor_text": "",
                 "seeds": null["seeds"], "verdict": null["verdict"], "verdict_null_floor": null["verdict"],
                 "detectable": null["detectable"], "paper_rel": math.nan, "paper_excluded": None, "bound_rel": math.nan,
                 "text": null["text"] + (f" -> null floor {nf:.1f} mm" if np.isfinite(nf) else "")})
    return pd.DataFrame(recs)


def many_seeds_frame(store: pd.DataFrame, seeds: list[int], *,
                     rerun_noise: Mapping[str, Any] | None = None) -> pd.DataFrame:
    """:func:`compare_at` on the study's rows at ``seeds``."""
    return compare_at(unit_rows(store, seeds), rerun_noise=rerun_noise)


def running_frame(store: pd.DataFrame, seeds: list[int], *, rerun_noise: Mapping[str, Any] | None = None,
                  start: int = 3) -> pd.DataFrame:
    """:func:`many_seeds_frame` on the first k of ``seeds`` for k = ``start`` (default 3, the main job's seeds; at least
    2, at most len(seeds)) ... len(seeds), stacked with a column ``k``: how each comparison's interval and floor narrow
    as trained models are added."""
    all_units = unit_rows(store, seeds)
    parts = []
    for k in range(max(2, min(start, len(seeds))), len(seeds) + 1):
        pick = {int(s) for s in seeds[:k]}
        units = {n: (u[u.index.get_level_values("seed").isin(pick)] if len(u) else u) for n, u in all_units.items()}
        parts.append(compare_at(units, rerun_noise=rerun_noise).assign(k=k))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def seeds_needed(units: Mapping[str, pd.Series], a: str, b: str, *, target_rel: float = 0.01, floor: float = 0.0,
                 seeds_now: int | None = None, max_seeds: int = 1000) -> dict[str, Any]:
    """The smallest number of seeds at which "a - b" resolves ``target_rel`` of b's mean RMSE at 95 % with power 0.8:
    the measured variance components (:func:`metacomp_lite.reporting.statistics.variance_components`) in
    :func:`~metacomp_lite.reporting.statistics.detectable_effect`, plus the floor, which shrinks as 1 / sqrt(seeds) from
    its value ``floor`` (mm) at ``seeds_now``. Returns ``{"seeds", "var_seed", "var_video", "videos", "target"}``
    (``seeds`` None when even ``max_seeds`` do not)."""
    ua, ub = units[a], units[b]
    shared = ua.index.intersection(ub.index) if len(ua) and len(ub) else []
    d = (ua.loc[shared] - ub.loc[shared]) if len(shared) else pd.Series(dtype=float)
    vc = C.variance_components(d)
    target = target_rel * float(ub.loc[shared].mean()) if len(shared) else math.nan
    k0 = seeds_now or vc["seeds"]
    out = {"seeds": None, "var_seed": vc["seed"], "var_video": vc["video"], "videos": vc["videos"], "target": target}
    if not (np.isfinite(vc["seed"]) and np.isfinite(vc["video"]) and np.isfinite(target) and vc["videos"]):
        return out
    videos = max(1, int(round(vc["videos"])))
    for n in range(2, max_seeds + 1):
        fl = floor * math.sqrt(k0 / n) if floor and k0 else 0.0
        if C.detectable_effect(vc["seed"], vc["video"], n_seeds=n, n_videos=videos) + fl <= target:
            out["seeds"] = n
            break
    return out


def design_needs(store: pd.DataFrame, seeds: list[int], frame: pd.DataFrame, *,
                 comparisons: tuple[str, ...] = FIGURE_COMPARISONS) -> dict[str, dict[str, Any]]:
    """{comparison: :func:`seeds_needed`} for ``comparisons``, from the study's rows at ``seeds`` and the floors of
    ``frame`` (:func:`many_seeds_frame` at the same seeds)."""
    units = unit_rows(store, seeds)
    pairs = {name: (a, b) for name, a, b in COMPARISONS}
    floors = frame.set_index("comparison")["floor"]
    return {name: seeds_needed(units, *pairs[name], floor=float(floors.loc[name]), seeds_now=len(seeds))
            for name in comparisons}


def table_head(profile: str, seeds: list[int], needed: Mapping[str, Mapping[str, Any]], *, held_out: bool) -> str:
    """The line above ``table_many_seeds.md``: the design, the rule and the seeds a 1 % resolution needs
    (:func:`design_needs`); ``held_out``: the rerun floor came from ``rerun_noise.json``."""
    return (f"Table I's question at {len(seeds)} seeds (profile {profile}, RMSE in mm on the kitti-like val videos; "
            f"interval: t over the seeds; floor: the larger of the null row's and the rerun floor"
            f"{' (held out, rerun_noise.json)' if held_out else ''}; band rule). Seeds for a 1 % resolution: "
            + ", ".join(f"{k}: {v['seeds']}" for k, v in needed.items()))


def plot_many_seeds(running: pd.DataFrame) -> Figure:
    """One panel per comparison of :data:`FIGURE_COMPARISONS`: the paired RMSE difference to the control in % of its
    RMSE against the number of seeds (trained models), with its 95 % interval, the noise floor as a grey band and the
    paper's effect as a dashed line; below 0 = better than the control."""
    names = [n for n in FIGURE_COMPARISONS if len(running) and n in set(running["comparison"])]
    fig = Figure(figsize=(3.4 * max(1, len(names)), 3.4))
    for j, name in enumerate(names):
        ax = fig.add_subplot(1, len(names), j + 1)
        part = running[running["comparison"] == name].sort_values("k")
        level = part["diff"].to_numpy(float) / part["rel"].to_numpy(float)  # b's mean at each k
        k = part["k"].to_numpy(int)
        y = part["rel"].to_numpy(float) * 100
        lo, hi = part["lo"].to_numpy(float) / level * 100, part["hi"].to_numpy(float) / level * 100
        fl = np.nan_to_num(part["floor"].to_numpy(float)) / level * 100
        ax.fill_between(k, -fl, fl, color="0.85", zorder=0, label="noise floor")
        ax.axhline(0.0, color="0.3", linewidth=0.8)
        ax.errorbar(k, y, yerr=np.vstack([y - lo, hi - y]), marker="o", capsize=3, color="tab:red" if "DML" in name
                    else "tab:green", label=name)
        paper = float(part["paper_rel"].iloc[0]) * 100
        ax.axhline(paper, color="k", linestyle="--", linewidth=0.9, label=f"the paper ({paper:+.2f} %)")
        ax.set_xlabel("seeds (trained models)")
        ax.set_ylabel("RMSE difference (% of L_f+OA)" if j == 0 else "")
        ax.set_xticks(k)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, loc="best")
        ax.set_title(name, fontsize=9)
    fig.tight_layout()
    return fig


def _markdown(frame: pd.DataFrame, head: str) -> str:
    cols = ["comparison", "diff", "lo", "hi", "rel", "floor", "verdict", "verdict_null_floor", "detectable",
            "bound_rel", "paper_rel", "paper_excluded"]
    lines = [head, "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in frame[cols].to_dict("records"):
        cells = []
        for c in cols:
            v = r[c]
            if c in ("rel", "paper_rel"):
                cells.append("" if not np.isfinite(v) else f"{v * 100:+.2f} %")
            elif c == "bound_rel":  # a magnitude: effects beyond it, either way, are ruled out
                cells.append("" if not np.isfinite(v) else f"{v * 100:.2f} %")
            elif isinstance(v, float):
                cells.append("" if not np.isfinite(v) else f"{v:+.1f}" if c in ("diff", "lo", "hi") else f"{v:.1f}")
            else:
                cells.append("" if v is None else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Evidence:", ""] + [f"- {t}" for t in frame["text"]]
    return "\n".join(lines) + "\n"


def _gain_markdown(gain: pd.DataFrame) -> str:
    lines = ["What DepthNet adds over its own CoarseNet map per trained model (L_f, no OA; gain = 100 (1 - final / "
             "coarse), a Student-t interval over the seeds; vs_bar / vs_zero: where the interval lies; output gated: "
             "the final depth under the held-out correction gate, not in the paper)", "",
             "| target | output | metric | seeds | final (mm) | coarse (mm) | gain of means | gain [95 %] | bar "
             "| vs bar | vs 0 | per seed (%) |", "|" + "---|" * 12]
    for r in gain.to_dict("records"):
        lines.append(f"| {r['target']} | {r.get('output', 'final')} | {r['metric']} | {r['seeds']} | "
                     f"{r['final']:.0f} | {r['coarse']:.0f} | "
                     f"{r['gain_of_means_pct']:+.2f} % | {r['gain_pct']:+.2f} [{r['lo']:+.2f}, {r['hi']:+.2f}] % | "
                     f"{r['bar_pct']:.0f} % | {r['vs_bar']} | {r['vs_zero']} | {r['per_seed']} |")
    return "\n".join(lines) + "\n"


def write_many_seeds(frame: pd.DataFrame, running: pd.DataFrame, figures_dir: str | os.PathLike, *,
                     head: str = "", gain: pd.DataFrame | None = None) -> dict[str, Any]:
    """Write ``table_many_seeds.{csv,md}`` (``frame``, ``head`` above the markdown table) and
    ``figure_many_seeds.{csv,png,pdf}`` (``running``, :func:`plot_many_seeds`) into ``figures_dir``, and with
    ``gain`` (:func:`depthnet_gain_seeds`) ``table_depthnet_gain_seeds.{csv,md}``; returns ``{"csv", "md",
    "running_csv", "figure": [paths], "fig"}`` (and ``"gain_csv"``, ``"gain_md"``)."""
    from .paper_figures import save_figure  # noqa: PLC0415

    out = Path(figures_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv, md, rcsv = out / f"{TABLE_NAME}.csv", out / f"{TABLE_NAME}.md", out / f"{FIGURE_NAME}.csv"
    atomic.write_text(csv, frame.to_csv(index=False))
    atomic.write_text(md, _markdown(frame, head or "Table I's question at many seeds (RMSE, mm)"))
    atomic.write_text(rcsv, running.to_csv(index=False))
    fig = plot_many_seeds(running)
    written = {"csv": csv, "md": md, "running_csv": rcsv, "figure": save_figure(fig, out / FIGURE_NAME), "fig": fig}
    if gain is not None:
        written["gain_csv"], written["gain_md"] = out / f"{GAIN_TABLE_NAME}.csv", out / f"{GAIN_TABLE_NAME}.md"
        atomic.write_text(written["gain_csv"], gain.to_csv(index=False))
        atomic.write_text(written["gain_md"], _gain_markdown(gain))
    return written
