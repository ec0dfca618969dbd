"""One paper table, ours beside the paper's: the :class:`Table` object and the records, display, notes and
summary that every table builder (:mod:`metacomp_lite.reporting.paper_tables`) shares.

Conventions (docs/decisions.md):

- **ours** = mean over seeds; the std over seeds uses ``ddof=1`` and is shown as ``mean ± std`` only when a
  cell has >= 2 seeds (a value without ``±`` comes from 1 seed; captions give the seed counts).
- **(*)** marks an ``X+OA`` cell whose value is not lower than the same method's no-OA cell in the same column
  (same selection), whenever that no-OA cell is in the store, shown in the table or not.
- **—** marks a cell that is not in the store; nothing is ever filled in.
- Units: RMSE and MAE in mm, iRMSE and iMAE in 1/km (as the store).
- **Reference rows** (Tables I, II, V; docs/decisions.md, "Reference rows") follow the paper's methods: ``nearest``
  (nearest sparse point), ``classical`` (morphological fill after Ku et al. 2018) and ``CoarseNet only (X)`` (the coarse
  map of method X's model, no OA), scored by the same tool on the same frames. They have no paper number (—), no (*),
  and take no part in the summaries, ranks and claims about the paper's methods (``reference`` column = True).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import pandas as pd

from . import statistics as C
from . import paper_numbers as P
from ..study.result_store import ANY, FILL_REFERENCES, REFERENCE_SOURCE, StoreIndex, select

MISSING = "—"
METRIC_TITLES = {"rmse": "RMSE", "mae": "MAE", "irmse": "iRMSE", "imae": "iMAE"}
CONDITION_TITLES = {c: c.capitalize() for c in P.CONDITIONS}
MEAN_COL, STD_COL = "Mean", "Standard deviation"
LONG_COLUMNS = ["group", "row", "column", "metric", "paper", "paper_star", "mean", "std", "n_seeds", "star",
                 "no_oa_mean", "paper_text", "ours", "reference"]

#: Reference rows (store labels; metacomp_lite.study.result_store.FILL_REFERENCES and specs.reference_label write them).
FILL_REFERENCE_ROWS = list(FILL_REFERENCES)
COARSE_REFERENCE_ROWS = ["CoarseNet only (L_f)", "CoarseNet only (BML)", "CoarseNet only (DML)"]
REFERENCE_ROWS = FILL_REFERENCE_ROWS + COARSE_REFERENCE_ROWS
REFERENCE_NAMES = {r: f"[ref] {r}" for r in REFERENCE_ROWS}
_REFERENCE_NOTE = ("Reference rows ([ref], below the paper's methods; not ranked, no paper number): nearest = every "
                   "pixel takes the depth of the nearest sparse point; classical = the morphological fill of Ku et "
                   "al. 2018 (IP-Basic; invert, 5x5 diamond dilation, closing, hole fills, top extension, median "
                   "and Gaussian blur); CoarseNet only (X) = the coarse map of method X's model without OA. All "
                   "are scored by the same tool on the same frames, ranges and clamps as the rows above.")


def pct(d: float) -> str:
    """A density (fraction of pixels) as a column title: ``0.05`` -> ``5%``."""
    return f"{d * 100:g}%"

# ============================================================================ the Table object

@dataclass
class Table:
    """One paper table, ours beside the paper's.

    Attributes:
        name: file stem (``table_1``, ``table_1_real``, ``table_2`` ... ``table_5``).
        title: ``Table I`` ...
        numeric: the long (tidy) frame, one row per cell: ``group`` (Table III: training density, else ""),
            ``row`` (paper row name), ``column`` (column title), ``metric``, ``paper`` (float, NaN where the
            paper has no number), ``paper_star`` (the paper's own (*)), ``mean``, ``std`` (over seeds, ddof=1;
            NaN with < 2 seeds), ``n_seeds``, ``star`` (ours: OA not better), ``no_oa_mean`` (the compared
            no-OA value), ``paper_text`` and ``ours`` (display strings).
        display: the wide frame for reading: row-name columns, then ``<column> paper`` / ``<column> ours``.
        caption: what the table shows, the selection, units, seeds and marks.
        summary: one paragraph computed from the numbers (used by the README).
    """

    name: str
    title: str
    numeric: pd.DataFrame
    display: pd.DataFrame
    caption: str
    summary: str = ""
    #: (group, row, column) -> (the store rows of the cell, one per seed, and its metric): the per-video values
    #: behind a cell, for the claims' paired bootstrap (:mod:`metacomp_lite.reporting.statistics`). Not written to the
    #: files.
    cells: dict = field(default_factory=dict, repr=False)

    def value(self, row: str, column: str, group: str = "", which: str = "mean") -> float:
        """One number of the table: ``which`` = ``mean`` (ours), ``std``, ``n_seeds`` or ``paper``; NaN if absent."""
        if which not in ("mean", "std", "n_seeds", "paper", "no_oa_mean"):
            raise ValueError(f"which must be mean, std, n_seeds, paper or no_oa_mean, got {which!r}")
        key = (id(self.numeric), len(self.numeric))
        if getattr(self, "_index_key", None) != key:
            self._index = {(r["group"], r["row"], r["column"]): r for r in self.numeric.to_dict("records")}
            self._index_key = key
        hit = self._index.get((group, row, column))
        return math.nan if hit is None else float(hit[which])

    def to_markdown(self) -> str:
        """The display frame as a GitHub Markdown table (pandas/tabulate)."""
        return self.display.to_markdown(index=False, disable_numparse=True)

    def to_latex(self) -> str:
        """The display frame as a LaTeX ``table`` (booktabs rules), caption and ``\\label{tab:<name>}``."""
        body = self.display.to_latex(index=False, escape=True, caption=_latex_escape(self.caption),
                                     label=f"tab:{self.name}")
        for a, b in (("±", r"$\pm$"), ("≥", r"$\geq$"), ("–", "--"), ("`", ""), (MISSING, "---")):
            body = body.replace(a, b)
        return body

    def to_csv(self) -> str:
        """The numeric (long) frame as CSV: numbers in their own columns, ready for other tools."""
        return self.numeric.to_csv(index=False)


def _latex_escape(text: str) -> str:
    out = text.replace("\\", r"\textbackslash{}")
    for ch in "&%$#_{}":
        out = out.replace(ch, "\\" + ch)
    return out.replace("~", r"\textasciitilde{}").replace("^", r"\textasciicircum{}")

# ============================================================================ cell records

def stats(values: Iterable[float]) -> tuple[float, float, int]:
    """(mean, std with ddof=1 or NaN below 2 values, count) of the finite values."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return math.nan, math.nan, 0
    return float(v.mean()), (float(v.std(ddof=1)) if v.size >= 2 else math.nan), int(v.size)


def fmt(x: float, digits: int = 2) -> str:
    """A number with ``digits`` decimals; :data:`MISSING` for None, NaN or inf."""
    return MISSING if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def ours_text(mean: float, std: float, n: int, star: bool, digits: int) -> str:
    """Our cell as shown: ``mean ± std`` (the std from >= 2 seeds), ``*`` when OA is not better."""
    if n == 0:
        return MISSING
    text = fmt(mean, digits)
    if n >= 2 and np.isfinite(std):
        text += f" ± {fmt(std, digits)}"
    return text + ("*" if star else "")


def paper_text(value: float, star: bool, digits: int) -> str:
    """The paper's cell as shown, with its own (*)."""
    return MISSING if not np.isfinite(value) else fmt(value, digits) + ("*" if star else "")


def no_oa_label(label: str) -> str | None:
    """The no-OA row of an ``X+OA`` row (``DML+OA`` -> ``DML``); None for a row without OA."""
    return label[:-3] if label.endswith("+OA") else None


def cell_record(df: StoreIndex, *, group: str, row: str, column: str, metric: str, where: dict[str, Any],
                paper: float, paper_star: bool, digits: int, label: str | None = None
                ) -> tuple[dict[str, Any], pd.DataFrame]:
    """The record of one cell (:func:`record`) from its store rows (``where``: the keywords of
    :func:`metacomp_lite.study.result_store.select`), and those rows (one per seed). ``label``: the store label of
    the row (None: ``row`` itself; a model variant's block names its rows as the paper, ``L_f``, over the store's
    ``L_f-LIN``)."""
    label = row if label is None else label
    sel = select(df, label, **where)
    mean, std, n = stats(sel[metric])
    star, base_mean = False, math.nan
    base_label = no_oa_label(label)
    if base_label is not None and n:
        # compare like with like: an OA cell read from native-density rows (the ``native_as`` stand-in) is
        # compared with the no-OA native rows, an explicitly resampled one with explicitly resampled rows
        base_where = {**where, "native_as": None}
        td = where.get("test_density")
        if td is not None and td is not ANY and sel["test_density"].isna().all():
            base_where["test_density"] = None
        base_mean, _, bn = stats(select(df, base_label, **base_where)[metric])
        star = bool(bn) and not (mean < base_mean)
    rec = {**record(group=group, row=row, column=column, metric=metric, paper=paper, paper_star=paper_star,
                    digits=digits, mean=mean, std=std, n=n, star=star, no_oa_mean=base_mean), "_sel": sel}
    return rec, sel


def record(*, group: str, row: str, column: str, metric: str, paper: float, paper_star: bool, digits: int,
           mean: float, std: float, n: int, star: bool = False, no_oa_mean: float = math.nan) -> dict[str, Any]:
    """One record of a table's long frame (the :data:`LONG_COLUMNS` but ``reference``) from its numbers: ``mean``
    and ``std`` over ``n`` seeds (the metric's unit), ``star`` (ours: OA not better than ``no_oa_mean``)."""
    return {"group": group, "row": row, "column": column, "metric": metric, "paper": float(paper),
            "paper_star": bool(paper_star), "mean": mean, "std": std, "n_seeds": n, "star": star,
            "no_oa_mean": no_oa_mean, "paper_text": paper_text(float(paper), paper_star, digits),
            "ours": ours_text(mean, std, n, star, digits)}


def cells_of(recs: list[dict[str, Any]]) -> dict[tuple[str, str, str], tuple[pd.DataFrame, str]]:
    """(group, row, column) -> (selected store rows, metric) of every record built by :func:`cell_record`."""
    return {(r["group"], r["row"], r["column"]): (r["_sel"], r["metric"]) for r in recs if "_sel" in r}


def long_frame(recs: list[dict[str, Any]]) -> pd.DataFrame:
    """The long frame of a table's records (``reference`` False unless a record says otherwise)."""
    frame = pd.DataFrame(recs, columns=LONG_COLUMNS)
    frame["reference"] = frame["reference"].map(lambda x: x is True).astype(bool)
    return frame


def reference_where(row: str, where: dict[str, Any]) -> dict[str, Any]:
    """The selection of a reference row: a fill has source ``none`` and no training density; the CoarseNet map
    is the table's own cell (same source, densities, target, condition)."""
    if row in FILL_REFERENCE_ROWS:
        return {**where, "source": REFERENCE_SOURCE, "train_density": ANY}
    return dict(where)


def reference_records(df: StoreIndex, *, columns: list[tuple[str, str]], where: dict[str, Any], digits: int,
                      group: str = "", rows: list[str] | None = None) -> tuple[list[dict[str, Any]], list[pd.DataFrame]]:
    """Records of the reference rows (``rows``, default :data:`REFERENCE_ROWS`; one per (row, column title,
    metric)): paper NaN, no (*)."""
    recs, used = [], []
    for row in REFERENCE_ROWS if rows is None else rows:
        for title, metric in columns:
            rec, sel = cell_record(df, group=group, row=row, column=title, metric=metric,
                                   where=reference_where(row, where), paper=math.nan, paper_star=False,
                                   digits=digits)
            rec["reference"] = True
            recs.append(rec)
            used.append(sel)
    return recs, used


def display_frame(long: pd.DataFrame, *, rows: list[str], columns: list[str], groups: list[str] | None = None,
                  group_title: str | None = None, row_title: str = "Method",
                  row_names: Mapping[str, str] | None = None) -> pd.DataFrame:
    """The wide frame for reading: row-name columns, then ``<column> paper`` / ``<column> ours`` per column."""
    idx = {(r.group, r.row, r.column): r for r in long.itertuples(index=False)}
    recs = []
    for g in groups or [""]:
        for r in rows:
            rec: dict[str, str] = {}
            if group_title is not None:
                rec[group_title] = g
            rec[row_title] = (row_names or {}).get(r, r)
            for c in columns:
                cell = idx.get((g, r, c))
                rec[f"{c} paper"] = cell.paper_text if cell is not None else MISSING
                rec[f"{c} ours"] = cell.ours if cell is not None else MISSING
            recs.append(rec)
    return pd.DataFrame(recs)


def seed_note(long: pd.DataFrame, used: list[pd.DataFrame]) -> str:
    """The caption's note on seeds, cells in the store, videos and frames (and the reference rows' note)."""
    refs = long[long["reference"]] if "reference" in long.columns else long.iloc[0:0]
    long = long[~long["reference"]] if "reference" in long.columns else long
    note = _seed_note_methods(long, used)
    if len(refs):
        have = int((refs["n_seeds"] > 0).sum())
        note += f" {_REFERENCE_NOTE} Reference cells in the store: {have}/{len(refs)}."
    return note


def _seed_note_methods(long: pd.DataFrame, used: list[pd.DataFrame]) -> str:
    filled = long[long["n_seeds"] > 0]
    total = len(long)
    if filled.empty:
        return f"No cell of this table is in the result store yet (0/{total} cells; every cell shows {MISSING})."
    lo, hi = int(filled["n_seeds"].min()), int(filled["n_seeds"].max())
    seeds = f"{lo} seed" + ("s" if lo != 1 else "") if lo == hi else f"{lo}–{hi} seeds"
    note = (f"Ours: mean over seeds, ± the std over seeds (ddof=1) where a cell has ≥ 2 seeds; a value without ± "
            f"comes from 1 seed. Seeds per cell: {seeds}. Cells in the store: {len(filled)}/{total}.")
    rows = pd.concat(used) if used else pd.DataFrame()
    if not rows.empty and {"n_videos", "n_frames"} <= set(rows.columns):
        nv = pd.to_numeric(rows["n_videos"], errors="coerce").dropna()
        nf = pd.to_numeric(rows["n_frames"], errors="coerce").dropna()
        if len(nv) and len(nf):
            note += f" Each evaluation: {_span(nv)} videos, {_span(nf)} frames."
    return note


def _span(s: pd.Series) -> str:
    lo, hi = int(s.min()), int(s.max())
    return f"{lo}" if lo == hi else f"{lo}–{hi}"


MARKS = (f"(*) marks an OA cell not better than the same method without OA (ours: computed from the store, "
         f"also against no-OA cells the table does not show; paper: as printed). {MISSING} = not in the store "
          f"(never filled in).")


def summary_text(long: pd.DataFrame, *, skip_columns: Iterable[str] = (), focus: str = "DML+OA",
                 what: str = "lowest value") -> str:
    """A paragraph computed from a table: which row is lowest per column, ours and paper, and (*) counts.

    Reference rows are left out: the summary is about the paper's methods."""
    if "reference" in long.columns:
        long = long[~long["reference"]]
    skip = set(skip_columns)
    agree = n_cols = ours_focus = paper_focus = paper_cols = 0
    for (_, col), cell in long.groupby(["group", "column"], sort=False):
        if col in skip:
            continue
        ours = cell[cell["n_seeds"] > 0]
        paper = cell[np.isfinite(cell["paper"])]
        if len(paper):
            paper_cols += 1
            pbest = paper.loc[paper["paper"].idxmin(), "row"]
            paper_focus += int(pbest == focus)
        if len(ours) == len(cell) and len(cell):
            n_cols += 1
            obest = ours.loc[ours["mean"].idxmin(), "row"]
            ours_focus += int(obest == focus)
            agree += int(len(paper) and obest == pbest)
    filled = int((long["n_seeds"] > 0).sum())
    if filled == 0:
        return f"No cell of this table is in the result store yet; the table shows the paper's numbers only."
    text = f"{filled} of {len(long)} cells are in the store. "
    if n_cols:
        text += (f"In the {n_cols} column(s) where every row is filled, {focus} has the {what} in {ours_focus} "
                 f"(paper: {paper_focus} of {paper_cols} columns), and our best row equals the paper's in {agree}.")
    else:
        text += (f"No column has every row filled yet (paper: {focus} has the {what} in {paper_focus} of "
                 f"{paper_cols} columns).")
    stars = long[(long["n_seeds"] > 0) & long["star"]]
    pstars = long[long["paper_star"]]
    text += f" (*) cells: ours {len(stars)}"
    if len(stars):
        text += " (" + ", ".join(_cell_name(r) for r in stars.itertuples(index=False)) + ")"
    text += f"; paper {len(pstars)}"
    if len(pstars):
        text += " (" + ", ".join(_cell_name(r) for r in pstars.itertuples(index=False)) + ")"
    return text + "."


def _cell_name(r: Any) -> str:
    return f"{r.row} @ {r.group + ' / ' if r.group else ''}{r.column}"


UnitGetter = Callable[[str, str, str], pd.Series]


def unit_getter(table: Table) -> UnitGetter:
    """(row, column, group) -> the cell's values per (video, seed) (Table V's condition columns: per (condition,
    seed)); empty when the cell is not in the store."""
    condition_titles = set(CONDITION_TITLES.values())

    def get(row: str, column: str, group: str = "") -> pd.Series:
        hit = table.cells.get((group, row, column))
        if hit is None or hit[0] is None or not len(hit[0]):
            return pd.Series(dtype=float)
        sel, metric = hit
        unit = "condition" if (table.name == "table_5" and column in condition_titles) else "video"
        return C.unit_values(sel, metric, unit=unit)
    return get
