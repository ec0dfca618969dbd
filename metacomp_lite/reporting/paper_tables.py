"""The paper's Tables I-V and the supplementary table S1, built from the tidy result store.

Every builder is a pure function of the store DataFrame (:func:`metacomp_lite.study.result_store.read_store`): it
selects the evaluations of its cells (:func:`metacomp_lite.study.result_store.select`), averages them over seeds, puts
the paper's number beside ours and returns a :class:`~metacomp_lite.reporting.table_layout.Table` (conventions, units
and marks: :mod:`metacomp_lite.reporting.table_layout`). Nothing is written by the builders;
:func:`metacomp_lite.reporting.report_writer.write_tables` writes the files.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np
import pandas as pd

from . import statistics as C
from . import paper_numbers as P
from ..method.defaults import TEST_DENSITY, TRAIN_DENSITY
from ..study.result_store import ANY, StoreIndex, index_store, select
from ..study.run_specs import VARIANT_TAGS
from .table_layout import (CONDITION_TITLES, FILL_REFERENCE_ROWS, MARKS, MEAN_COL, METRIC_TITLES, MISSING,
                           REFERENCE_NAMES, REFERENCE_ROWS, STD_COL, Table, cell_record, cells_of, display_frame,
                           long_frame, no_oa_label, pct, record, reference_records, reference_where, seed_note, stats,
                           summary_text, unit_getter)

__all__ = ["table_1", "table_2", "table_3", "table_4", "table_5", "table_supplementary", "table_rules", "build_tables",
           "SUPPLEMENTARY_BASE", "SUPPLEMENTARY_VARIANTS", "CONTROL_ROW", "NULL_ROW", "noise_floor", "RULE_MODELS",
           "RULE_ORDER", "rule_rows", "TABLE_2_BLOCKS"]


def _metric_table(store: pd.DataFrame, *, rows: list[str], paper: dict[str, dict[str, float]],
                  where: dict[str, Any], row_names: dict[str, str], digits: int, variant: str = "",
                  reference_rows: list[str] | None = None
                  ) -> tuple[pd.DataFrame, pd.DataFrame, dict, list[pd.DataFrame]]:
    """Tables I and II: ``rows`` (then the reference rows) x RMSE, MAE, iRMSE, iMAE of one selection ``where``.
    ``variant``: the rows are that model variant's (store labels ``L_f-LIN`` ... shown as the paper's ``L_f``).

    Returns (the long frame, the display frame, the cells of :attr:`Table.cells`, the store rows of the methods)."""
    df = index_store(store)
    recs, used = [], []
    for row in rows:
        label = _variant_label(row, variant)
        for m in P.METRICS:
            rec, sel = cell_record(df, group="", row=row, column=METRIC_TITLES[m], metric=m, where=where,
                                   paper=paper[row][m], paper_star=False, digits=digits, label=label)
            recs.append(rec)
            used.append(sel)
    refs = REFERENCE_ROWS if reference_rows is None else list(reference_rows)
    ref_recs, _ = reference_records(df, columns=[(METRIC_TITLES[m], m) for m in P.METRICS], where=where,
                                    digits=digits, rows=refs)
    long = long_frame(recs + ref_recs)
    display = display_frame(long, rows=rows + refs, columns=[METRIC_TITLES[m] for m in P.METRICS],
                            row_names=row_names)
    return long, display, cells_of(recs + ref_recs), used


def table_1(store: pd.DataFrame, target: str = "kitti", *, source: str = "vkitti2",
            train_density: float = TRAIN_DENSITY, test_density: float | None = None, digits: int = 2) -> Table:
    """Table I: rows (a)-(j) × RMSE, MAE, iRMSE, iMAE; pre-trained on VKITTI (5 %), tested on KITTI.

    Args:
        store: the result store DataFrame (:func:`metacomp_lite.study.result_store.read_store`).
        target: ``kitti`` (the kitti-like world; file ``table_1``) or ``kitti_real`` (the real KITTI frames;
            file ``table_1_real``; the paper column is still the paper's full-KITTI-val Table I).
        source: training domain of the selection.
        train_density: training density (fraction).
        test_density: test density (fraction; None = native, as the paper).
        digits: decimals shown.
    Returns:
        :class:`Table`; ``numeric`` columns are the metric titles (``RMSE``...), rows the paper's row names.
    """
    where = dict(source=source, target=target, train_density=train_density, test_density=test_density,
                 condition="")
    names = {**{r: f"({P.TABLE_1_LETTERS[r]}) {r}" for r in P.TABLE_1_ROWS}, **REFERENCE_NAMES}
    long, display, cells, used = _metric_table(store, rows=P.TABLE_1_ROWS, paper=P.TABLE_1, where=where,
                                               row_names=names, digits=digits)
    real = target == "kitti_real"
    where_txt = ("the real KITTI videos (data/kitti_snippet: two drives, 78 and 120 frames; mean per video, then over "
                 "the videos)" if real else f"target `{target}` (KITTI stand-in)")
    caption = (f"Table I{' (real KITTI frames)' if real else ''} — quantitative results on {where_txt}, pre-trained "
               f"on `{source}` (VKITTI stand-in) at {pct(train_density)} training density, "
               f"{'native' if test_density is None else pct(test_density)} test density. RMSE, MAE in mm; "
               f"iRMSE, iMAE in 1/km. (-) = no CoarseNet, +OA = online adaptation. ")
    if real:
        caption += ("The paper column is the paper's Table I, measured on the full KITTI validation set (26 videos, "
                    "about 7k frames), not on these frames. ")
    caption += seed_note(long, used) + " " + MARKS
    return Table(name="table_1_real" if real else "table_1", title="Table I" + (" (real KITTI)" if real else ""),
                 cells=cells, numeric=long, display=display, caption=caption,
                 summary=summary_text(long, what="lowest error (per metric column)"))


def _variant_label(row: str, variant: str) -> str:
    """The store label of a paper row of model variant ``variant`` (``L_f+OA``, linear -> ``L_f-LIN+OA``)."""
    if not variant:
        return row
    base, oa = (row[:-3], "+OA") if row.endswith("+OA") else (row, "")
    return f"{base}-{VARIANT_TAGS.get(variant, variant)}{oa}"


#: Table II's blocks: "" the profile's model (residual output on the CPU profiles), ``linear`` DepthNet's linear
#: output (Ma's); file stems and titles.
TABLE_2_BLOCKS = {"": ("table_2", "Table II"), "linear": ("table_2_linear", "Table II (linear output)")}


def table_2(store: pd.DataFrame, *, source: str = "void", target: str = "kitti", test_density: float | None = None,
            digits: int = 2, variant: str = "") -> Table:
    """Table II: pre-trained on VOID, tested on KITTI; rows L_f ... DML+OA × RMSE, MAE, iRMSE, iMAE.

    Args:
        store: the result store DataFrame.
        source, target: the selection (VOID stand-in -> KITTI stand-in).
        test_density: None = native (the paper).
        digits: decimals shown.
        variant: "" the profile's model; ``linear``: the block of the models with DepthNet's linear output
            (store rows ``L_f-LIN`` ..., shown under the paper's row names beside the paper's numbers; reference
            rows: the fills only, the CoarseNet maps of that block's models are not scored).
    Returns:
        :class:`Table` (``numeric`` columns: metric titles); name ``table_2`` / ``table_2_linear``.
    """
    if variant not in TABLE_2_BLOCKS:
        raise ValueError(f"table_2: variant must be one of {sorted(TABLE_2_BLOCKS)}, got {variant!r}")
    name, title = TABLE_2_BLOCKS[variant]
    where = dict(source=source, target=target, train_density=ANY, test_density=test_density, condition="")
    long, display, cells, used = _metric_table(store, rows=P.TABLE_2_ROWS, paper=P.TABLE_2, where=where,
                                               row_names=REFERENCE_NAMES, digits=digits, variant=variant,
                                               reference_rows=FILL_REFERENCE_ROWS if variant else None)
    block = (" Models with DepthNet's **linear output** (Ma's; the residual output of the CPU profiles inherits "
             "CoarseNet's metric scale, so it has little domain gap to repair; docs/decisions.md, \"Table II's "
             "domain gap with Ma's linear output\")." if variant == "linear" else "")
    caption = (f"{title} — quantitative results on `{target}` (KITTI stand-in) pre-trained on `{source}` (VOID "
               f"stand-in, native density), native test density.{block} RMSE, MAE in mm; iRMSE, iMAE in 1/km. "
               + seed_note(long, used) + " " + MARKS)
    return Table(name=name, title=title, cells=cells, numeric=long, display=display, caption=caption,
                 summary=summary_text(long, what="lowest error (per metric column)"))


def table_3(store: pd.DataFrame, *, source: str = "vkitti2", target: str = "kitti",
            train_densities: Iterable[float] = P.TRAIN_DENSITIES, test_densities: Iterable[float] = P.TEST_DENSITIES,
            native_as: float | None = TEST_DENSITY, digits: int = 2) -> Table:
    """Table III: RMSE on KITTI by training density (groups) × row × test density (columns).

    Args:
        store: the result store DataFrame.
        source, target: the selection (VKITTI stand-in -> KITTI stand-in).
        train_densities: training densities (fractions), one group each.
        test_densities: test densities (fractions), one column each.
        native_as: a cell with no row at this explicit test density uses its native-density rows instead (the
            paper's 5 % column repeats Table I's native-density numbers); None = never.
        digits: decimals shown.
    Returns:
        :class:`Table`; ``group`` = training density title (``1%``), ``column`` = test density title.
    """
    df = index_store(store)
    trs, tes = list(train_densities), list(test_densities)
    recs, used = [], []
    for tr in trs:
        for row in P.TABLE_3_ROWS:
            for te in tes:
                paper = P.TABLE_3.get(tr, {}).get(row, {}).get(te, math.nan)
                where = dict(source=source, target=target, train_density=tr, test_density=te, condition="",
                             native_as=native_as)
                rec, sel = cell_record(df, group=pct(tr), row=row, column=pct(te), metric="rmse", where=where,
                                       paper=paper, paper_star=(tr, row, te) in P.TABLE_3_STARS, digits=digits)
                recs.append(rec)
                used.append(sel)
    long = long_frame(recs)
    display = display_frame(long, rows=P.TABLE_3_ROWS, columns=[pct(t) for t in tes], groups=[pct(t) for t in trs],
                            group_title="Training density")
    caption = (f"Table III — RMSE (mm) on `{target}` (KITTI stand-in) for the sensitivity to sparsity: trained on "
               f"`{source}` (VKITTI stand-in) at each training density (rows), tested at each test density "
               f"(columns: fraction of pixels kept from the sparse input). "
               + (f"A {pct(native_as)} cell with no explicitly resampled evaluation uses the native-density one. "
                  if native_as is not None else "")
               + "Our (*) for BML+OA and DML+OA compares with BML and DML when those are in the store. "
               + seed_note(long, used) + " " + MARKS)
    return Table(name="table_3", title="Table III", cells=cells_of(recs), numeric=long, display=display, caption=caption,
                 summary=summary_text(long, what="lowest RMSE"))


def table_4(store: pd.DataFrame, *, source: str = "vkitti2", target: str = "kitti",
            train_densities: Iterable[float] = P.TRAIN_DENSITIES, test_density: float = TEST_DENSITY,
            native_as: float | None = TEST_DENSITY, digits: int = 2) -> Table:
    """Table IV: RMSE on KITTI without CoarseNet; rows L_f(-), L_f(-)+OA, BML(-), BML(-)+OA × training density.

    Args:
        store: the result store DataFrame.
        source, target: the selection.
        train_densities: one column each (fractions).
        test_density: fixed test density (paper: 5 %).
        native_as: as in :func:`table_3`.
        digits: decimals shown.
    Returns:
        :class:`Table`; ``column`` = training density title.
    """
    df = index_store(store)
    trs = list(train_densities)
    recs, used = [], []
    for row in P.TABLE_4_ROWS:
        for tr in trs:
            where = dict(source=source, target=target, train_density=tr, test_density=test_density, condition="",
                         native_as=native_as)
            rec, sel = cell_record(df, group="", row=row, column=pct(tr), metric="rmse", where=where,
                                   paper=P.TABLE_4.get(row, {}).get(tr, math.nan),
                                   paper_star=(row, tr) in P.TABLE_4_STARS, digits=digits)
            recs.append(rec)
            used.append(sel)
    long = long_frame(recs)
    display = display_frame(long, rows=P.TABLE_4_ROWS, columns=[pct(t) for t in trs])
    caption = (f"Table IV — RMSE (mm) on `{target}` (KITTI stand-in) without CoarseNet ((-)): trained on `{source}` "
               f"(VKITTI stand-in) at each training density (columns), tested at {pct(test_density)}. "
               + (f"A cell with no explicitly resampled {pct(test_density)} evaluation uses the native-density one. "
                  if native_as is not None else "")
               + seed_note(long, used) + " " + MARKS)
    return Table(name="table_4", title="Table IV", cells=cells_of(recs), numeric=long, display=display, caption=caption,
                 summary=summary_text(long, focus="BML(-)+OA", what="lowest RMSE"))


def _condition_stats(df: StoreIndex, label: str, where: dict[str, Any], conditions: list[str],
                     ddof: int) -> tuple[tuple[float, float, int], tuple[float, float, int]]:
    """((mean, std, n) over seeds of the across-condition mean, same of the across-condition std).

    Only seeds with all conditions count; the across-condition std uses ``ddof`` (the paper's: 1).
    """
    per_seed: dict[int, dict[str, float]] = {}
    for c in conditions:
        for r in select(df, label, **where, condition=c).itertuples(index=False):
            if np.isfinite(r.rmse):
                per_seed.setdefault(int(r.seed), {})[c] = float(r.rmse)
    complete = [np.array([v[c] for c in conditions]) for v in per_seed.values() if len(v) == len(conditions)]
    means = [float(v.mean()) for v in complete]
    stds = [float(v.std(ddof=ddof)) for v in complete] if len(conditions) > ddof else []
    return stats(means), stats(stds)


def table_5(store: pd.DataFrame, *, source: str = "kitti", target: str = "vkitti2",
            conditions: Iterable[str] = P.CONDITIONS, test_density: float | None = TEST_DENSITY, digits: int = 2,
            ddof: int = P.TABLE_5_STD_DDOF) -> Table:
    """Table V: RMSE on VKITTI Scene01 by condition, pre-trained on KITTI; plus Mean and Standard deviation.

    Mean and Standard deviation are taken across the conditions for each seed (std with ``ddof``, the paper's
    convention: 1), then averaged over the seeds that have every condition (± their std over seeds).

    Args:
        store: the result store DataFrame.
        source, target: the selection (KITTI stand-in -> VKITTI stand-in).
        conditions: condition names (columns).
        test_density: the test density (paper: 5 %); native-density rows (NaN) count as this density.
        digits: decimals shown.
        ddof: delta degrees of freedom of the across-condition std.
    Returns:
        :class:`Table`; ``column`` = condition title, ``Mean``, ``Standard deviation``.
    """
    df = index_store(store)
    conds = list(conditions)
    where = dict(source=source, target=target, train_density=ANY, test_density=test_density,
                 native_as=test_density)
    recs, used = [], []
    for row in P.TABLE_5_ROWS + REFERENCE_ROWS:
        ref = row in REFERENCE_ROWS
        w = reference_where(row, where) if ref else where
        paper_row = {} if ref else P.TABLE_5.get(row, {})
        for c in conds:
            rec, sel = cell_record(df, group="", row=row, column=CONDITION_TITLES.get(c, c), metric="rmse",
                                   where={**w, "condition": c}, paper=paper_row.get(c, math.nan),
                                   paper_star=False, digits=digits)
            rec["reference"] = ref
            recs.append(rec)
            if not ref:
                used.append(sel)
        (m, ms, mn), (s, ss, sn) = _condition_stats(df, row, w, conds, ddof)
        star, base_mean = False, math.nan
        base = no_oa_label(row)
        if base is not None and mn:
            (base_mean, _, bn), _ = _condition_stats(df, base, w, conds, ddof)
            star = bool(bn) and not (m < base_mean)
        same = tuple(conds) == tuple(P.CONDITIONS) and not ref
        pm = P.TABLE_5_MEAN.get(row, math.nan) if same else math.nan
        ps = P.TABLE_5_STD.get(row, math.nan) if same else math.nan
        recs.append({**record(group="", row=row, column=MEAN_COL, metric="rmse", paper=pm, paper_star=False,
                              digits=digits, mean=m, std=ms, n=mn, star=star, no_oa_mean=base_mean), "reference": ref})
        recs.append({**record(group="", row=row, column=STD_COL, metric="rmse_std", paper=ps, paper_star=False,
                              digits=digits, mean=s, std=ss, n=sn), "reference": ref})
    long = long_frame(recs)
    display = display_frame(long, rows=P.TABLE_5_ROWS + REFERENCE_ROWS,
                            columns=[CONDITION_TITLES.get(c, c) for c in conds] + [MEAN_COL, STD_COL],
                            row_names=REFERENCE_NAMES)
    caption = (f"Table V — RMSE (mm) on `{target}` Scene01 (VKITTI stand-in) under each condition, pre-trained on "
               f"`{source}` (KITTI stand-in), {pct(test_density) if test_density else 'native'} test density. "
               f"Mean and Standard deviation are across the {len(conds)} conditions (std with ddof={ddof}, "
               f"which reproduces the paper's column), per seed, then averaged over seeds with every condition. "
               + seed_note(long, used) + " " + MARKS)
    return Table(name="table_5", title="Table V", cells=cells_of(recs), numeric=long, display=display, caption=caption,
                 summary=summary_text(long, skip_columns=[STD_COL], what="lowest RMSE"))


#: Rows of the supplementary table: Table I's methods, then the variants (experiments.VARIANT_TAGS: -FO first order,
#: -SGD the paper's inner rule); a variant row is shown when the store has it.
SUPPLEMENTARY_BASE = ["L_f", "L_f+OA", "BML", "BML+OA", "DML", "DML+OA"]
SUPPLEMENTARY_VARIANTS = ["L_f-NULL", "L_f-NULL+OA", "BML-FO", "BML-FO+OA", "DML-FO", "DML-FO+OA", "BML-SGD", "BML-SGD+OA", "DML-SGD",
                          "DML-SGD+OA"]
CONTROL_ROW = "L_f+OA"
#: the noise-floor control adapted as every row: L_f continued with a 1e-7 weight jitter (docs/decisions.md,
#: "Noise-floor control")
NULL_ROW = "L_f-NULL+OA"


def noise_floor(table: Table, column: str = "RMSE") -> dict[str, Any]:
    """The noise floor of a table with the null row (the supplementary table): the paired comparison
    ``L_f-NULL+OA - L_f+OA`` (:func:`metacomp_lite.reporting.statistics.compare`) and the floor it gives, the largest
    |difference| its interval admits, ``max(|lo|, |hi|)``, absolute (units of ``column``) and relative to the control's
    mean
    (``rel``, a fraction). Empty values (NaN) when the table has no null row."""
    u = unit_getter(table)
    null, control = u(NULL_ROW, column, ""), u(CONTROL_ROW, column, "")
    cmp = C.compare(null, control, name_a=NULL_ROW, name_b=CONTROL_ROW)
    floor = max(abs(cmp["lo"]), abs(cmp["hi"])) if np.isfinite(cmp["lo"]) and np.isfinite(cmp["hi"]) else math.nan
    shared = null.index.intersection(control.index) if len(null) and len(control) else []
    level = float(control.loc[shared].mean()) if len(shared) else math.nan
    rel = floor / level if np.isfinite(floor) and level else math.nan
    return {"floor": floor, "rel": rel, "column": column, "comparison": cmp,
            "text": (f"noise floor ({column}): {cmp['text']} -> floor {floor:.1f} ({rel * 100:.2f} % of the control)"
                     if np.isfinite(floor) else f"noise floor ({column}): {C.NA} (no {NULL_ROW} row)")}


def table_supplementary(store: pd.DataFrame, *, source: str = "vkitti2", target: str = "kitti",
                        train_density: float = TRAIN_DENSITY, digits: int = 2) -> Table:
    """Supplementary table S1 (docs/decisions.md, "Fair controls"): the meta-learning variants beside Table I's rows, on
    Table I's cells.

    Rows: L_f ... DML+OA (Table I's) and the variants in the store (``-FO``: first-order BML/DML; ``-SGD``: the
    paper's inner rule, SGD at 1e-7). The summary gives, for every OA row, the paired difference to the control
    ``L_f+OA`` (L_f continued on the same batches from the same checkpoint and optimiser state, then adapted the
    same way) with its 95 % interval over the seeds, and the noise-floor control ``L_f-NULL`` (:func:`noise_floor`).
    """
    df = index_store(store)
    where = dict(source=source, target=target, train_density=train_density, test_density=None, condition="")
    present = set(df.df["label"]) if len(df.df) else set()
    rows = SUPPLEMENTARY_BASE + [r for r in SUPPLEMENTARY_VARIANTS if r in present]
    recs, used = [], []
    for row in rows:
        for m in P.METRICS:
            rec, sel = cell_record(df, group="", row=row, column=METRIC_TITLES[m], metric=m, where=where,
                                   paper=math.nan, paper_star=False, digits=digits)
            recs.append(rec)
            used.append(sel)
    long = long_frame(recs)
    display = display_frame(long, rows=rows, columns=[METRIC_TITLES[m] for m in P.METRICS])
    display = display[[c for c in display.columns if not c.endswith(" paper")]]
    table = Table(name="table_s1", title="Supplementary table S1", cells=cells_of(recs), numeric=long, display=display,
                  caption="")
    u = unit_getter(table)
    nf = noise_floor(table)
    floor = nf["floor"] if np.isfinite(nf["floor"]) else None
    lines = [C.compare(u(r, "RMSE", ""), u(CONTROL_ROW, "RMSE", ""), name_a=r, name_b=CONTROL_ROW,
                       floor=None if r == NULL_ROW else floor)["text"]
             for r in rows if r.endswith("+OA") and r != CONTROL_ROW]
    table.caption = (f"Supplementary table S1 — the meta-learning variants on Table I's setting (`{source}` at "
                     f"{pct(train_density)} -> `{target}`, native test density): -FO = first-order BML / DML (the "
                     "outer gradient at the adapted weights, no second-order term), -SGD = the paper's inner rule "
                     "(SGD at alpha = 1e-7; the main rows use the adam rule, docs/decisions.md), -NULL = the noise-floor "
                     "control (L_f continued from the same checkpoint with its weights jittered by 1e-7, relative: "
                     "a difference to L_f made of training noise alone). On the CPU profiles L_f is the control: "
                     "meta-training continues its checkpoint (weights, Adam state, batches), so every row made the "
                     "same number of updates from the same start. RMSE, MAE in mm; iRMSE, iMAE in 1/km. "
                     + seed_note(long, used))
    table.summary = ("RMSE of each OA row against the control L_f+OA, paired over (video, seed), 95 % interval over "
                     "the seeds (the trained models; holds = lower than the control by more than the noise floor, the "
                     "largest difference the null row's interval admits): " + "; ".join(lines) + ".") if lines else ""
    return table


#: Supplementary table S2: the models the online rules adapt, and the rules' order (profiles' ``online_rules``; a
#: rule of the store not listed here follows, sorted). A rule row is ``<model>+OA <rule>`` (specs.rule_label).
RULE_MODELS = ["L_f", "DML"]
RULE_ORDER = ["norm", "decoder", "mad", "reset", "k3", "gamma"]
FPS_COL = "frames/s"


def rule_rows(labels: Iterable[str], model: str) -> list[str]:
    """The rule rows of ``model`` among ``labels``, in :data:`RULE_ORDER` (then the others, sorted)."""
    head = f"{model}+OA "
    rules = {lab[len(head):] for lab in labels if isinstance(lab, str) and lab.startswith(head)}
    order = [r for r in RULE_ORDER if r in rules] + sorted(rules - set(RULE_ORDER))
    return [head + r for r in order]


def table_rules(store: pd.DataFrame, target: str = "kitti", *, source: str = "vkitti2",
                train_density: float = TRAIN_DENSITY, digits: int = 2) -> Table:
    """Supplementary table S2: the simpler online-adaptation rules against MetaComp's, on Table I's setting.

    Rows, for the L_f model and the DML model: no adaptation, the model's own +OA (L_f+OA: Adam on L_f, all
    parameters; DML+OA: Eq. 7), then every rule of the store (``norm``, ``decoder``, ``mad``, ``reset``, ``k3`` ...,
    docs/decisions.md "Online adaptation rules"). Columns: RMSE, MAE (mm) and frames per second (``fps`` of the
    store: frames over their wall time, measured in the run that evaluated the cell). The summary gives every OA
    row's paired RMSE difference to ``L_f+OA`` with its 95 % interval over the seeds (one seed: over the videos of
    that one model; :func:`metacomp_lite.reporting.statistics.compare`); claim 8 adds the noise floor.

    Args:
        store: the result store DataFrame.
        target: ``kitti`` (file ``table_s2``) or ``kitti_real`` (file ``table_s2_real``).
        source, train_density: the selection (Table I's).
        digits: decimals shown.
    """
    df = index_store(store)
    where = dict(source=source, target=target, train_density=train_density, test_density=None, condition="")
    labels = set(df.df["label"]) if len(df.df) else set()
    rows = [r for m in RULE_MODELS for r in [m, f"{m}+OA"] + rule_rows(labels, m)]
    has_fps = "fps" in df.df.columns
    recs, used = [], []
    for row in rows:
        for m, col in (("rmse", "RMSE"), ("mae", "MAE"), ("fps", FPS_COL)):
            if m == "fps" and not has_fps:
                sel = select(df, row, **where)
                recs.append({**record(group="", row=row, column=col, metric=m, paper=math.nan, paper_star=False,
                                      digits=1, mean=math.nan, std=math.nan, n=0), "_sel": sel})
                continue
            rec, sel = cell_record(df, group="", row=row, column=col, metric=m, where=where, paper=math.nan,
                                   paper_star=False, digits=1 if m == "fps" else digits)
            recs.append(rec)
            if m == "rmse":
                used.append(sel)
    long = long_frame(recs)
    display = display_frame(long, rows=rows, columns=["RMSE", "MAE", FPS_COL])
    display = display[[c for c in display.columns if not c.endswith(" paper")]]
    real = target == "kitti_real"
    name = "table_s2_real" if real else "table_s2"
    table = Table(name=name, title="Supplementary table S2" + (" (real KITTI)" if real else ""),
                  cells=cells_of(recs), numeric=long, display=display, caption="")
    u = unit_getter(table)
    diffs = {r: C.compare(u(r, "RMSE", ""), u(CONTROL_ROW, "RMSE", ""), name_a=r, name_b=CONTROL_ROW)
             for r in rows if "+OA" in r and r != CONTROL_ROW}
    table.display = display.assign(**{f"RMSE - {CONTROL_ROW} [95 % CI]": [
        _diff_text(diffs.get(r)) for r in rows]})
    where_txt = "the real KITTI frames (data/kitti_snippet)" if real else f"`{target}` (KITTI stand-in)"
    table.caption = (f"Supplementary table S2 — the online-adaptation rules a user would pick instead of "
                     f"meta-learning, on Table I's setting (`{source}` at {pct(train_density)} -> {where_txt}, "
                     "native test density), each applied to the L_f and the DML model under the same protocol "
                     "(score first, then adapt; reset per video): norm = the normalisation layers' affine "
                     "parameters (BN-Adapt), decoder = DepthNet's decoder, mad = one block per frame (MAD), reset = "
                     "the model's own +OA restored to the pre-trained weights on a loss spike (MADNet), k3 = three "
                     "steps per frame, gamma = the model's own +OA at full adaptation's rate re-selected on the "
                     "train videos; rates selected on the kitti-like train videos with the L_f model "
                     "(docs/decisions.md, \"Online adaptation rules\"). RMSE, MAE in mm; frames/s of the adaptation "
                     "(reading excluded) measured in the run that evaluated the cell; the last column: the paired "
                     f"RMSE difference to {CONTROL_ROW} over (video, seed). " + seed_note(long, used))
    lines = [d["text"] for d in diffs.values()]
    table.summary = ("RMSE of each OA row against L_f+OA, paired over (video, seed), 95 % interval over the seeds "
                     "(one seed: over the videos of that one model; holds = lower than L_f+OA; claim 8 decides "
                     "against the noise floor too): " + "; ".join(lines) + ".") if lines else ""
    return table


def _diff_text(d: dict[str, Any] | None) -> str:
    if d is None or not np.isfinite(d.get("diff", math.nan)):
        return "" if d is None else MISSING
    return f"{d['diff']:+.1f} [{d['lo']:+.1f}, {d['hi']:+.1f}] ({d['verdict']})"


def build_tables(store: pd.DataFrame, *, real: bool = True) -> dict[str, Table]:
    """All tables: ``table_1``, ``table_1_real`` (with ``real``), ``table_2``, ``table_3``, ``table_4``, ``table_5``,
    ``table_s1`` (the supplementary table of the meta-learning variants), ``table_s2`` (``table_s2_real``: the
    online-adaptation rules)."""
    tables = {"table_1": table_1(store, "kitti")}
    if real:
        tables["table_1_real"] = table_1(store, "kitti_real")
    tables.update(table_2=table_2(store))
    labels = set(store["label"]) if "label" in store else set()
    for variant, (name, _) in TABLE_2_BLOCKS.items():  # a model variant's block, when the store has its rows
        if variant and _variant_label("L_f", variant) in labels:
            tables[name] = table_2(store, variant=variant)
    tables.update(table_3=table_3(store), table_4=table_4(store), table_5=table_5(store),
                  table_s1=table_supplementary(store), table_s2=table_rules(store, "kitti"))
    if real:
        tables["table_s2_real"] = table_rules(store, "kitti_real")
    return tables
