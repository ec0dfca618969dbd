"""The claims of the paper's Sec. IV, checked on the built tables: decided on our numbers by paired intervals
(the statistics of :mod:`metacomp_lite.reporting.statistics`) and checked strictly on the paper's printed numbers.

Units as the tables: RMSE and MAE in mm, iRMSE and iMAE in 1/km.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd

from . import statistics as C
from . import paper_numbers as P
from .table_layout import (CONDITION_TITLES, MEAN_COL, METRIC_TITLES, MISSING, STD_COL, Table, UnitGetter, fmt,
                           unit_getter)
from .paper_tables import CONTROL_ROW, build_tables, noise_floor, rule_rows

__all__ = ["claims", "claims_from_tables", "claims_frame", "verdict_text", "noise_floors", "power_analysis",
           "NOT_ENOUGH_CELLS"]

#: The ``paper`` verdict of :func:`claims_frame` where a claim's cells are missing.
NOT_ENOUGH_CELLS = "n/a (not enough cells)"


Getter = Callable[[str, str, str], float]
#: (row a, row b, column, {row: its units} of every row the difference is made of, the units whose mean is the
#: null floor's level) -> (the noise floor of that comparison, absolute, or None; what it is made of, for the text)
FloorFn = Callable[[str, str, str, Mapping[str, pd.Series], pd.Series], "tuple[float | None, str]"]
#: the quantile of the rerun floor: a rerun moves a difference by less than this many of its standard deviations 95 %
#: of the time
RERUN_Z = 1.959963984540054


def _model(row: str) -> str:
    """The trained model of a row: the row without ``+OA`` and without an online rule of S2 (X, X+OA and
    ``X+OA norm`` are one model, adapted or not, by one rule or another)."""
    base = row.split(" ", 1)[0] if row.startswith(("L_f", "BML", "DML")) else row
    return base[:-3] if base.endswith("+OA") else base


def _no_floor(a: str, b: str, column: str, units: Mapping[str, pd.Series],  # noqa: ARG001
              level: pd.Series) -> tuple[None, str]:  # noqa: ARG001
    return None, ""


def _family(row: str) -> str:
    """The rerun noise's family of a row: ``no_coarse`` for the models without CoarseNet (the "(-)" rows, whose
    training a rerun moves by percent), ``model`` for every other trained model."""
    return "no_coarse" if "(-)" in row else "model"


def pair_family(a: str, b: str) -> str:
    """The rerun noise's family of a *difference* of rows ``a`` and ``b``: ``pair_same:`` (the rows of one trained
    model: X and X+OA, or two online rules of S2 applied to it) or ``pair_between:`` (two trained models), followed by
    ``no_coarse`` when either row is a "(-)" row, else ``model``."""
    kind = "pair_same" if _model(a) == _model(b) else "pair_between"
    fam = "no_coarse" if "no_coarse" in (_family(a), _family(b)) else "model"
    return f"{kind}:{fam}"


def is_pair_family(family: str) -> bool:
    """True for the families of :func:`pair_family` (a difference's move), False for a row's own (:func:`_family`)."""
    return family.startswith("pair_")


def rerun_floor(noise: Mapping[str, Mapping[str, float]] | None, column: str,
                units: Mapping[str, pd.Series]) -> float | None:
    """How far a rerun with other CPU kernels moves a difference made of the rows ``units`` (row -> its units), at
    95 %, from the table's measurement ``noise[metric][family]`` (RMS relative moves, :func:`metacomp_lite.reporting.
    rerun_verdicts.rerun_noise`; Table III's density and Table V's condition columns are RMSE).

    - **Paired** (the default whenever the measurement has the pair families of :func:`pair_family`): the rows are
      taken two by two, (rows[0], rows[1]) and, for a difference of two differences, (rows[2], rows[3]); each pair's
      difference moves by ``m_pair * level_pair``, with ``m_pair`` the measured RMS move of such differences (relative
      to the mean level of their two rows) and ``level_pair`` the mean of the pair's two rows; the floor is ``RERUN_Z *
      sqrt(sum_pairs (m_pair * level_pair)^2) / sqrt(k)``. Two rows of one model move together, and a difference's
      own move says so.
    - **Rows** (a measurement without pair families, e.g. an older ``rerun_noise.json``, or any other number of
      rows): ``RERUN_Z * sqrt(sum_rows (m_row * level_row)^2) / sqrt(k)``, ``m_row`` the RMS relative move of one
      model's value (``noise[metric][family of the row]``): the rows taken as moving independently, which overstates
      the move of a difference within one model (a conservative floor).

    ``k`` is the number of seeds the rows share. None without a measurement for this table, metric and every family
    needed."""
    if not noise or not units:
        return None
    metric = column if column in noise else "RMSE"
    per = noise.get(metric) or {}
    rows = list(units)
    if any(not len(u) for u in units.values()):
        return None
    k = max(1, min(u.index.get_level_values("seed").nunique() for u in units.values()))
    if any(is_pair_family(f) for f in per) and len(rows) in (2, 4):
        var = 0.0
        for a, b in zip(rows[0::2], rows[1::2]):
            m = per.get(pair_family(a, b))
            if m is None or not np.isfinite(m):
                break
            var += (m * (float(units[a].mean()) + float(units[b].mean())) / 2) ** 2
        else:
            return RERUN_Z * math.sqrt(var) / math.sqrt(k)
    var = 0.0
    for row, u in units.items():
        m = per.get(_family(row))
        if m is None or not np.isfinite(m):
            return None
        var += (m * float(u.mean())) ** 2
    return RERUN_Z * math.sqrt(var) / math.sqrt(k)


def floor_fn(rel: Mapping[str, float], rerun: Mapping[str, Mapping[str, Mapping[str, float]]] | None = None,
             table: str = "") -> FloorFn:
    """The noise floor of a comparison: the larger of

    - the null row's relative floor (per metric column; other columns, Table III's densities and Table V's
      conditions, are RMSE) times the mean of ``level``, for two **different trained models** only (comparisons
      within one model, X against X+OA, share its training noise);
    - the rerun floor (:func:`rerun_floor`) of every comparison, when ``rerun`` (table name -> metric -> family ->
      RMS relative move, measured by ``make rerun-check``) has a measurement for ``table``.

    Returns ``(floor or None, what it is made of)``."""
    noise = (rerun or {}).get(table)

    def floor(a: str, b: str, column: str, units: Mapping[str, pd.Series],
              level: pd.Series) -> tuple[float | None, str]:
        parts: dict[str, float] = {}
        if _model(a) != _model(b):
            r = rel.get(column, rel.get("RMSE", math.nan))
            lv = float(level.mean()) if len(level) else math.nan
            if np.isfinite(r) and np.isfinite(lv):
                parts["null"] = r * lv
        rf = rerun_floor(noise, column, units)
        if rf is not None:
            parts["rerun"] = rf
        if not parts:
            return None, ""
        # the null floor alone needs no words (it is the claims' default); a rerun floor, or both, are named
        described = "rerun" in parts or len(parts) > 1
        text = ", ".join(f"{k} {v:.1f}" for k, v in parts.items()) if described else ""
        return max(parts.values()), text
    return floor


def _lt(a: float, b: float) -> bool | None:
    return None if not (np.isfinite(a) and np.isfinite(b)) else bool(a < b)


def _all(results: list[bool | None]) -> bool | None:
    """Three-valued AND: False if any is False, None if any is unknown (or none given), else True."""
    if any(r is False for r in results):
        return False
    if not results or any(r is None for r in results):
        return None
    return True


def _f(x: float) -> str:
    return fmt(x)


def _getter(table: Table, which: str) -> Getter:
    def get(row: str, column: str, group: str = "") -> float:
        return table.value(row, column, group, which)
    return get


def _claim_oa_helps(get: Getter) -> tuple[bool | None, str]:
    pairs = [("L_f(-)", "L_f(-)+OA"), ("BML(-)", "BML(-)+OA"), ("L_f", "L_f+OA"), ("BML", "BML+OA"),
             ("DML", "DML+OA")]
    res, ev = [], []
    for a, b in pairs:
        va, vb = get(a, "RMSE"), get(b, "RMSE")
        res.append(_lt(vb, va))
        ev.append(f"{a} {_f(va)} -> {b} {_f(vb)}" + (f" ({vb - va:+.2f})" if res[-1] is not None else ""))
    return _all(res), "RMSE: " + "; ".join(ev)


def _claim_meta_gains_more(get: Getter) -> tuple[bool | None, str]:
    def drop(a: str) -> float:
        return get(a, "RMSE") - get(a + "+OA", "RMSE")
    d = {r: drop(r) for r in ("L_f(-)", "BML(-)", "L_f", "BML", "DML")}
    res = [None if not (np.isfinite(d["BML(-)"]) and np.isfinite(d["L_f(-)"])) else bool(d["BML(-)"] > d["L_f(-)"]),
           None if not (np.isfinite(d["BML"]) and np.isfinite(d["L_f"])) else bool(d["BML"] > d["L_f"])]
    ev = (f"RMSE drop from OA: (a)-(b) L_f(-) {_f(d['L_f(-)'])} vs (c)-(d) BML(-) {_f(d['BML(-)'])}; "
          f"(e)-(f) L_f {_f(d['L_f'])} vs (g)-(h) BML {_f(d['BML'])} (for reference (i)-(j) DML {_f(d['DML'])})")
    return _all(res), ev


def _claim_coarse_helps(get: Getter) -> tuple[bool | None, str]:
    res, ev = [], []
    for no_c, r in (("L_f(-)", "L_f"), ("L_f(-)+OA", "L_f+OA"), ("BML(-)", "BML"), ("BML(-)+OA", "BML+OA")):
        va, vb = get(no_c, "RMSE"), get(r, "RMSE")
        res.append(_lt(vb, va))
        ev.append(f"{no_c} {_f(va)} vs {r} {_f(vb)}")
    return _all(res), "RMSE without vs with CoarseNet: " + "; ".join(ev)


def _rank(get: Getter, rows: list[str], focus: str, column: str, group: str = "") -> tuple[bool | None, str]:
    """Is ``focus`` strictly the lowest of ``rows`` in a column? (three-valued) and a rank string."""
    vals = {r: get(r, column, group) for r in rows}
    v = vals[focus]
    present = {r: x for r, x in vals.items() if np.isfinite(x)}
    if not np.isfinite(v):
        return None, f"{column}: {focus} {MISSING}"
    others = {r: x for r, x in present.items() if r != focus}
    rank = 1 + sum(x < v for x in others.values())
    ties = [r for r, x in others.items() if x == v]
    text = f"{column} rank {rank}/{len(present)} ({_f(v)}"
    if others:
        best_other = min(others, key=others.get)
        text += f"; best other {best_other} {_f(others[best_other])}"
    text += ")"
    if rank > 1 or ties:
        return False, text
    return (None if len(present) < len(rows) else True), text


def _claim_best(get: Getter, rows: list[str], columns: list[str]) -> tuple[bool | None, str]:
    res, ev = [], []
    for c in columns:
        r, text = _rank(get, rows, "DML+OA", c)
        res.append(r)
        ev.append(text)
    return _all(res), "DML+OA " + "; ".join(ev)


def _claim_best_every_density(get: Getter, groups: list[str], columns: list[str]) -> tuple[bool | None, str]:
    res, fails, missing = [], [], []
    for g in groups:
        for c in columns:
            r, text = _rank(get, P.TABLE_3_ROWS, "DML+OA", c, g)
            res.append(r)
            if r is False:
                fails.append(f"train {g} / test {c}: {text}")
            elif r is None:
                missing.append(f"{g}/{c}")
    wins = sum(r is True for r in res)
    ev = f"DML+OA lowest RMSE in {wins} of {len(res)} (training, test) cells"
    if fails:
        ev += "; not lowest at " + "; ".join(fails)
    if missing:
        ev += f"; incomplete: {', '.join(missing)}"
    return _all(res), ev


def _claim_lowest_std(get: Getter) -> tuple[bool | None, str]:
    rows = ["L_f+OA", "BML+OA", "DML+OA"]
    r, text = _rank(get, rows, "DML+OA", STD_COL)
    return r, f"across-condition std of RMSE among OA rows: " + ", ".join(f"{x} {_f(get(x, STD_COL, ''))}"
                                                                         for x in rows) + f" ({text})"


def _claim_lowest_mean(get: Getter) -> tuple[bool | None, str]:
    r, text = _rank(get, P.TABLE_5_ROWS, "DML+OA", MEAN_COL)
    return r, "mean RMSE over conditions: " + ", ".join(f"{x} {_f(get(x, MEAN_COL, ''))}"
                                                          for x in P.TABLE_5_ROWS) + f" ({text})"


def _floor_kw(fl: tuple[float | None, str]) -> dict[str, Any]:
    return {"floor": fl[0], "floor_text": fl[1]}


def _ci_pairs(u: UnitGetter, pairs: list[tuple[str, str]], column: str = "RMSE",
              floor: FloorFn = _no_floor) -> tuple[str, str]:
    """Each pair (a, b): "b lower than a" (b = a+OA, or a with CoarseNet); verdict of all and the evidence."""
    res = [C.compare(u(b, column, ""), u(a, column, ""), name_a=b, name_b=a,
                     **_floor_kw(floor(b, a, column, {b: u(b, column, ""), a: u(a, column, "")}, u(a, column, ""))))
           for a, b in pairs]
    return C.combine(r["verdict"] for r in res), f"{column}: " + "; ".join(r["text"] for r in res)


def _ci_meta_gains_more(u: UnitGetter, floor: FloorFn = _no_floor) -> tuple[str, str]:
    def drop(a: str) -> pd.Series:
        x, y = u(a, "RMSE", ""), u(a + "+OA", "RMSE", "")
        shared = x.index.intersection(y.index) if len(x) and len(y) else []
        return (x.loc[shared] - y.loc[shared]) if len(shared) else pd.Series(dtype=float)
    # the floor of a difference of drops: the null's relative floor at the level of the control's adapted RMSE
    res = [C.compare(drop(lf), drop(meta), name_a=f"drop {lf}", name_b=f"drop {meta}",
                     **_floor_kw(floor(lf, meta, "RMSE", {r: u(r, "RMSE", "") for r in (lf, lf + "+OA", meta,
                                                                                         meta + "+OA")},
                                       u(lf + "+OA", "RMSE", ""))))
           for lf, meta in (("L_f(-)", "BML(-)"), ("L_f", "BML"))]
    return C.combine(r["verdict"] for r in res), ("RMSE drop from OA (X - X+OA; the claim: the meta row's drop is "
                                                   "larger): " + "; ".join(r["text"] for r in res))


def _ci_lowest(u: UnitGetter, rows: list[str], columns: list[str], focus: str = "DML+OA",
               groups: list[str] | None = None, floor: FloorFn = _no_floor) -> tuple[str, str]:
    """``focus`` lower than every other row, per column (and group): a rank decided by the paired CIs."""
    res, lines = [], []
    for g in groups or [""]:
        for c in columns:
            mine = u(focus, c, g)
            if groups is not None and not len(mine):
                continue  # a density cell this profile does not run
            part = [C.compare(mine, u(r, c, g), name_a=focus, name_b=r,
                              **_floor_kw(floor(focus, r, c, {focus: mine, r: u(r, c, g)}, u(r, c, g))))
                    for r in rows if r != focus]
            res += part
            where = f"{g + ' / ' if g else ''}{c}"
            wins = sum(p["verdict"] == C.HOLDS for p in part)
            losses = [p["b"] for p in part if p["verdict"] == C.FAILS]
            ties = [p["b"] for p in part if p["verdict"] == C.TIE]
            lines.append(f"{where}: lower than {wins}/{len(part)}" + (f"; higher than {', '.join(losses)}" if losses
                                                                       else "") + (f"; tie with {', '.join(ties)}"
                                                                                   if ties else ""))
            # the comparisons that decide: every tie or failure, else the closest competitor (all hold)
            shown = [p for p in part if p["verdict"] != C.HOLDS] or sorted(
                [p for p in part if np.isfinite(p["diff"])], key=lambda p: -p["diff"])[:1]
            if groups is None:
                lines += [p["text"] for p in shown]
    return C.combine(r["verdict"] for r in res), f"{focus} " + " | ".join(lines)


def _condition_columns(table: Table) -> list[str]:
    """Table V's condition columns that the table has cells for, in the paper's order."""
    return [c for c in CONDITION_TITLES.values() if any(k[2] == c for k in table.cells)]


def _ci_lowest_std(table: Table, u: UnitGetter, rows: list[str], focus: str = "DML+OA",
                   ddof: int = P.TABLE_5_STD_DDOF) -> tuple[str, str]:
    """Across-condition std of RMSE (mean over seeds), ``focus`` vs every other OA row, conditions resampled."""
    conds = _condition_columns(table)

    def grid(row: str) -> pd.DataFrame:
        s = pd.concat([u(row, c, "") for c in conds]) if conds else pd.Series(dtype=float)
        return s.unstack("seed") if len(s) else pd.DataFrame()

    def stat(v: np.ndarray) -> float:
        return float(np.mean(np.std(v, axis=0, ddof=ddof)))
    res = [C.compare_statistic(grid(focus), grid(r), stat, name_a=focus, name_b=r, what="across-condition std")
           for r in rows if r != focus]
    return C.combine(r["verdict"] for r in res), "; ".join(r["text"] for r in res)


def _ci_lowest_mean(table: Table, u: UnitGetter, rows: list[str], focus: str = "DML+OA",
                    floor: FloorFn = _no_floor) -> tuple[str, str]:
    conds = _condition_columns(table)

    def units(row: str) -> pd.Series:
        parts = [u(row, c, "") for c in conds]
        parts = [p for p in parts if len(p)]
        return pd.concat(parts) if parts else pd.Series(dtype=float)
    res = [C.compare(units(focus), units(r), name_a=focus, name_b=r, unit="condition",
                     **_floor_kw(floor(focus, r, "RMSE", {focus: units(focus), r: units(r)}, units(r))))
           for r in rows if r != focus]
    return C.combine(r["verdict"] for r in res), "RMSE over conditions: " + "; ".join(r["text"] for r in res)


_OA_PAIRS = [("L_f(-)", "L_f(-)+OA"), ("BML(-)", "BML(-)+OA"), ("L_f", "L_f+OA"), ("BML", "BML+OA"),
             ("DML", "DML+OA")]
_COARSE_PAIRS = [("L_f(-)", "L_f"), ("L_f(-)+OA", "L_f+OA"), ("BML(-)", "BML"), ("BML(-)+OA", "BML+OA")]


def noise_floors(tables: Mapping[str, Table]) -> dict[str, dict[str, Any]]:
    """The noise floor per metric column (:func:`metacomp_lite.reporting.paper_tables.noise_floor`) from the supplementary table's
    null row; empty without that table."""
    t = tables.get("table_s1")
    return {} if t is None else {METRIC_TITLES[m]: noise_floor(t, METRIC_TITLES[m]) for m in P.METRICS}


#: the RMSE difference (% of the control) the design should resolve: :func:`power_analysis` says how many
#: seeds would resolve it beyond the rerun floor
POWER_TARGET_PCT = 1.0
#: the designs (seeds x videos) for which :func:`power_analysis` states the smallest detectable effect
POWER_DESIGNS = ((3, 4), (5, 4), (8, 4), (3, 8), (5, 2), (8, 2))
#: the comparisons of the power analysis: each OA row of the supplementary table against the control
POWER_ROWS = ("L_f-NULL+OA", "BML+OA", "DML+OA", "BML-FO+OA", "DML-FO+OA")


def _beyond_rerun_floor(vc: Mapping[str, float], level: float, m_pair: float, n_seeds: int, n_videos: int) -> float:
    """The band rule's smallest detectable difference, % of ``level`` (the control's mean, mm): the seed-level
    interval's detectable effect (variance components ``vc``, mm^2) plus the rerun floor RERUN_Z x ``m_pair`` x
    ``level`` / sqrt(seeds) (``m_pair``: the relative move of a difference of two models)."""
    return (C.detectable_effect(vc["seed"], vc["video"], n_seeds=n_seeds, n_videos=n_videos) / level
            + RERUN_Z * m_pair / math.sqrt(n_seeds)) * 100


def power_analysis(tables: Mapping[str, Table], *, rows: tuple[str, ...] = POWER_ROWS,
                   designs: tuple[tuple[int, int], ...] = POWER_DESIGNS, column: str = "RMSE",
                   rerun_noise: Mapping[str, Any] | None = None, target_pct: float = POWER_TARGET_PCT,
                   max_seeds: int = 64) -> pd.DataFrame:
    """Variance components of the paired differences ``row - L_f+OA`` on the supplementary table (seed = trained
    model, video within seed; :func:`metacomp_lite.reporting.statistics.variance_components`) and, for each design (seeds x
    videos), the smallest mean difference the seed-level interval detects at 95 % with 80 % power
    (:func:`metacomp_lite.reporting.statistics.detectable_effect`), in mm and in % of the control. Frames enter through the video
    component (a video's value is the mean of its frames). One row per comparison; empty without the table.

    With ``rerun_noise`` (:func:`metacomp_lite.reporting.rerun_verdicts.read_rerun_noise`) holding the supplementary
    table's move of a difference of two models (family ``pair_between:model``, RMS relative move ``m``), the band rule's
    detectable effect is also given: ``detectable + RERUN_Z * m * level / sqrt(seeds)`` (``beyond rerun floor
    {seeds}x{videos} (%)``), and ``seeds for {target_pct} %``: the fewest seeds (at this store's videos, up to
    ``max_seeds``; NaN beyond) at which that effect is at most ``target_pct`` % of the control."""
    m_pair = ((rerun_noise or {}).get("table_s1", {}).get(column) or {}).get(pair_family("BML+OA", CONTROL_ROW))
    t = tables.get("table_s1")
    recs = []
    if t is None:
        return pd.DataFrame()
    u = unit_getter(t)
    control = u(CONTROL_ROW, column, "")
    for r in rows:
        a = u(r, column, "")
        shared = a.index.intersection(control.index) if len(a) and len(control) else []
        if not len(shared):
            continue
        d = a.loc[shared] - control.loc[shared]
        vc = C.variance_components(d)
        level = float(control.loc[shared].mean())
        rec = {"comparison": f"{r} - {CONTROL_ROW}", "diff": float(d.mean()), "seeds": vc["seeds"],
               "videos": vc["videos"], "sd_seed": math.sqrt(vc["seed"]) if np.isfinite(vc["seed"]) else math.nan,
               "sd_video": math.sqrt(vc["video"]) if np.isfinite(vc["video"]) else math.nan}
        for ns, nv in designs:
            eff = (C.detectable_effect(vc["seed"], vc["video"], n_seeds=ns, n_videos=nv)
                   if np.isfinite(vc["seed"]) and np.isfinite(vc["video"]) else math.nan)
            rec[f"detectable {ns}x{nv} (mm)"] = eff
            rec[f"detectable {ns}x{nv} (%)"] = eff / level * 100 if level else math.nan
        if m_pair is not None and np.isfinite(m_pair) and level and np.isfinite(vc["seed"]) \
                and np.isfinite(vc["video"]):
            for ns, nv in designs:
                rec[f"beyond rerun floor {ns}x{nv} (%)"] = _beyond_rerun_floor(vc, level, m_pair, ns, nv)
            nv_here = max(1, int(round(vc["videos"]))) if np.isfinite(vc["videos"]) else 1
            rec[f"seeds for {target_pct:g} %"] = next(
                (ns for ns in range(2, max_seeds + 1)
                 if _beyond_rerun_floor(vc, level, m_pair, ns, nv_here) <= target_pct), math.nan)
        recs.append(rec)
    return pd.DataFrame(recs)


#: Table II's claims are decided on the block whose void-pretrained L_f is the most above Table I's L_f (RMSE, no OA,
#: the same kitti-like videos), if that ratio reaches GAP_MIN: the paper's is 7.2x (9984 / 1382 mm); a block below it
#: has no domain gap for meta-learning and OA to repair (docs/decisions.md, "Table II's domain gap with Ma's linear
#: output").
GAP_MIN = 1.5


def domain_gaps(tables: Mapping[str, Table]) -> dict[str, float]:
    """``{Table II block name: its L_f RMSE / Table I's L_f RMSE}`` (means over seeds, no OA; NaN when missing)."""
    base = tables["table_1"].value("L_f", "RMSE") if "table_1" in tables else math.nan
    return {name: tables[name].value("L_f", "RMSE") / base if base and math.isfinite(base) else math.nan
            for name in ("table_2", "table_2_linear") if name in tables}


def table_2_block(tables: Mapping[str, Table]) -> tuple[str, str]:
    """The Table II block the claims are decided on (:data:`GAP_MIN`) and the sentence that says why."""
    gaps = domain_gaps(tables)
    finite = {n: g for n, g in gaps.items() if math.isfinite(g)}
    if len(finite) < 2 and "table_2_linear" not in tables:
        return "table_2", ""
    text = ", ".join(f"{tables[n].title} {g:.2f}x" for n, g in finite.items())
    best = max(finite, key=finite.get) if finite else "table_2"
    if finite and finite[best] >= GAP_MIN:
        return best, (f"decided on {tables[best].title}, the block with a domain gap (its L_f over Table I's L_f, "
                      f"RMSE: {text}; gap needed >= {GAP_MIN}x, the paper's 7.2x). ")
    return "table_2", (f"no block of Table II has a domain gap (its L_f over Table I's L_f, RMSE: {text}; < "
                       f"{GAP_MIN}x, the paper's 7.2x): decided on {tables['table_2'].title}. ")


def _noted(note: str, result: tuple[Any, str]) -> tuple[Any, str]:
    return result[0], note + result[1]


def claims_from_tables(tables: Mapping[str, Table], *, real: bool = True,
                       rerun_noise: Mapping[str, Any] | None = None,
                       unstable: Mapping[str, str] | None = None) -> list[dict[str, Any]]:
    """The claims of the paper's Sec. IV checked on built tables (see :func:`claims`)."""
    metric_cols = [METRIC_TITLES[m] for m in P.METRICS]
    t3 = tables["table_3"]
    groups = list(dict.fromkeys(t3.numeric["group"]))
    cols3 = list(dict.fromkeys(t3.numeric["column"]))
    rel = {c: nf["rel"] for c, nf in noise_floors(tables).items()}

    def fl(table: Table) -> FloorFn:
        return floor_fn(rel, rerun_noise, table.name)
    Spec = tuple[str, str, str, Callable[[Getter], tuple[bool | None, str]], Callable[[Table], tuple[str, str]]]
    specs: list[Spec] = []
    t1_names = ["table_1"] + (["table_1_real"] if real and "table_1_real" in tables else [])
    for tname in t1_names:
        suffix = "" if tname == "table_1" else "r"
        specs += [
            ("1" + suffix, "Online adaptation lowers RMSE for every method (X+OA < X, five pairs)", tname,
             _claim_oa_helps, lambda t: _ci_pairs(unit_getter(t), _OA_PAIRS, floor=fl(t))),
            ("2" + suffix, "Meta-learning gains more from OA than L_f: RMSE drop (c)-(d) > (a)-(b) and "
                           "(g)-(h) > (e)-(f)", tname, _claim_meta_gains_more,
             lambda t: _ci_meta_gains_more(unit_getter(t), floor=fl(t))),
            ("3" + suffix, "CoarseNet helps: (e)-(h) have lower RMSE than (a)-(d), pairwise", tname,
             _claim_coarse_helps, lambda t: _ci_pairs(unit_getter(t), _COARSE_PAIRS, floor=fl(t))),
            ("4" + suffix, "DML+OA has the lowest RMSE in Table I", tname,
             lambda g: _claim_best(g, P.TABLE_1_ROWS, ["RMSE"]),
             lambda t: _ci_lowest(unit_getter(t), P.TABLE_1_ROWS, ["RMSE"], floor=fl(t))),
            ("4b" + suffix, "DML+OA is lowest in Table I on all four metrics (RMSE, MAE, iRMSE, iMAE)", tname,
             lambda g: _claim_best(g, P.TABLE_1_ROWS, metric_cols),
             lambda t: _ci_lowest(unit_getter(t), P.TABLE_1_ROWS, metric_cols, floor=fl(t))),
        ]
    t2, gap_note = table_2_block(tables)
    specs += [
        ("5", "DML+OA has the lowest RMSE in Table II (VOID -> KITTI)", t2,
         lambda g: _claim_best(g, P.TABLE_2_ROWS, ["RMSE"]),
         lambda t: _noted(gap_note, _ci_lowest(unit_getter(t), P.TABLE_2_ROWS, ["RMSE"], floor=fl(t)))),
        ("5b", "DML+OA is lowest in Table II on all four metrics", t2,
         lambda g: _claim_best(g, P.TABLE_2_ROWS, metric_cols),
         lambda t: _noted(gap_note, _ci_lowest(unit_getter(t), P.TABLE_2_ROWS, metric_cols, floor=fl(t)))),
        ("6", "DML+OA has the lowest RMSE at every (training, test) density of Table III", "table_3",
         lambda g: _claim_best_every_density(g, groups, cols3),
         lambda t: _ci_lowest(unit_getter(t), P.TABLE_3_ROWS, cols3, groups=groups, floor=fl(t))),
        ("7", "DML+OA has the lowest across-condition standard deviation among the OA rows of Table V", "table_5",
         _claim_lowest_std, lambda t: _ci_lowest_std(t, unit_getter(t), ["L_f+OA", "BML+OA", "DML+OA"])),
        ("7b", "DML+OA has the lowest mean RMSE over the conditions of Table V", "table_5", _claim_lowest_mean,
         lambda t: _ci_lowest_mean(t, unit_getter(t), P.TABLE_5_ROWS, floor=fl(t))),
    ]
    for tname in ["table_s2"] + (["table_s2_real"] if real and "table_s2_real" in tables else []):
        if tname not in tables:
            continue
        suffix = "" if tname == "table_s2" else "r"
        simpler = ["L_f+OA"] + rule_rows(set(tables[tname].numeric["row"]), "L_f")
        specs.append(("8" + suffix, "DML+OA beats the best simpler online-adaptation rule: lower RMSE than L_f+OA "
                                    "and than every rule of S2 applied to the L_f model (not a claim of the paper)",
                      tname, lambda g, rows=simpler: _claim_best(g, rows + ["DML+OA"], ["RMSE"]),
                      lambda t, rows=simpler: _ci_lowest(unit_getter(t), rows + ["DML+OA"], ["RMSE"], floor=fl(t))))
    out = []
    for cid, text, tname, paper_fn, ours_fn in specs:
        table = tables[tname]
        verdict, evidence = ours_fn(table)
        if unstable and cid in unstable and verdict in (C.HOLDS, C.FAILS):
            evidence = (f"called a tie: its verdict changed between the rerun check's two runs ({unstable[cid]}), so it "
                        f"does not survive a rerun (this run alone: {verdict}) | " + evidence)
            verdict = C.TIE
        means = paper_fn(_getter(table, "mean"))[1]  # our means compared strictly (for reference only)
        paper_holds, paper_evidence = paper_fn(_getter(table, "paper"))
        out.append({"id": cid, "claim": text, "table": table.title, "verdict": verdict,
                    "holds": {C.HOLDS: True, C.FAILS: False}.get(verdict), "evidence": evidence,
                    "means": means, "paper_holds": paper_holds, "paper_evidence": paper_evidence})
    return out


def claims(store: pd.DataFrame, *, real: bool = True,
           rerun_noise: Mapping[str, Any] | None = None,
           unstable: Mapping[str, str] | None = None) -> list[dict[str, Any]]:
    """The paper's Sec. IV conclusions, each decided on our numbers by paired intervals over the seeds and the noise
    floor of the null row (:mod:`metacomp_lite.reporting.statistics`), and checked on the
    paper's own numbers.

    Claims (RMSE unless said): 1 OA helps every method (Table I, five pairs); 2 meta-learning gains more from
    OA than L_f; 3 CoarseNet helps (pairwise); 4 DML+OA lowest RMSE in Table I (4b: on all four metrics);
    5 / 5b the same for Table II; 6 DML+OA lowest at every density cell of Table III (the cells the profile runs);
    7 DML+OA lowest across-condition std among the OA rows of Table V (7b: lowest mean). With ``real``, claims 1-4b
    are also checked on the real-KITTI Table I (ids ``1r`` ...).

    Args:
        store: the result store DataFrame (with its ``per_video`` column: the units of the bootstrap).
        real: also check Table I on the real KITTI frames.
        rerun_noise: the rerun floor's measurement (:func:`metacomp_lite.reporting.rerun_verdicts.read_rerun_noise`:
            table -> metric -> family -> RMS relative move of a model under other CPU kernels); None: the null
            row's floor alone.
        unstable: claim id -> how its verdict changed between the rerun check's two runs (:func:`metacomp_lite.
            reporting.rerun_verdicts.read_unstable`); such a claim is called a tie whatever this run decides, and
            its evidence says so (issue: "if some still change, they are the ones to call ties").
    Returns:
        One dict per claim: ``id``, ``claim``, ``table``, ``verdict`` (ours: ``holds`` / ``fails`` / ``tie`` /
        ``n/a``, :mod:`metacomp_lite.reporting.statistics`: every paired comparison's 95 % CI over (video, seed) below 0, any
        above 0, else a tie), ``holds`` (True / False; None for a tie or n/a), ``evidence`` (the differences and
        CIs), ``means`` (the strict comparison of our means, for reference), ``paper_holds`` and ``paper_evidence``
        (the strict test on the paper's printed numbers, which carry no CI).
    """
    return claims_from_tables(build_tables(store, real=real), real=real, rerun_noise=rerun_noise, unstable=unstable)


def verdict_text(x: Any, missing: str = C.NA) -> str:
    """A strict test's verdict as text: ``holds`` (True), ``fails`` (False), ``missing`` (None or NaN: no cells)."""
    return missing if x is None or (isinstance(x, float) and math.isnan(x)) else ("holds" if x else "fails")


def claims_frame(claim_list: list[dict[str, Any]]) -> pd.DataFrame:
    """The claims as a DataFrame with readable verdict columns ``ours`` (holds / fails / tie / n/a) and ``paper``."""
    df = pd.DataFrame(claim_list, columns=["id", "claim", "table", "verdict", "holds", "evidence", "means",
                                           "paper_holds", "paper_evidence"])
    df.insert(3, "ours", df["verdict"].fillna(C.NA))
    df.insert(4, "paper", df["paper_holds"].map(lambda x: verdict_text(x, NOT_ENOUGH_CELLS)))
    return df.drop(columns=["verdict"])
