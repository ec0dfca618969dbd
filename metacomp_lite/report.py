"""The paper's Tables I-V and the claims of its Sec. IV, built from the tidy result store.

Every builder is a pure function of the store DataFrame (:func:`metacomp_lite.experiments.read_store`):
it selects the evaluations of its cells, averages them over seeds, puts the paper's number beside ours and
returns a :class:`Table`. Nothing is written by the builders; :func:`write_tables` writes the files.

Conventions (docs/decisions.md):

- **ours** = mean over seeds; the std over seeds uses ``ddof=1`` and is shown as ``mean ± std`` only when a
  cell has >= 2 seeds (a value without ``±`` comes from 1 seed; captions give the seed counts).
- **(*)** marks an ``X+OA`` cell whose value is not lower than the same method's no-OA cell in the same column
  (same selection), whenever that no-OA cell is in the store, shown in the table or not.
- **—** marks a cell that is not in the store; nothing is ever filled in.
- Units: RMSE and MAE in mm, iRMSE and iMAE in 1/km (as the store).
- **Reference rows** (Tables I, II, V; issue 12) follow the paper's methods: ``nearest`` (nearest sparse point),
  ``classical`` (morphological fill after Ku et al. 2018) and ``CoarseNet only (X)`` (the coarse map of method
  X's model, no OA), scored by the same tool on the same frames. They have no paper number (—), no (*), and
  take no part in the summaries, ranks and claims about the paper's methods (``reference`` column = True).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import pandas as pd

from . import atomic
from . import claims as C
from . import paper_numbers as P

__all__ = ["MISSING", "REFERENCE_ROWS", "FILL_REFERENCE_ROWS", "COARSE_REFERENCE_ROWS", "Table", "normalise_store", "table_1", "table_2", "table_3", "table_4", "table_5",
           "build_tables", "claims", "claims_from_tables", "claims_frame", "write_tables"]

MISSING = "—"
METRIC_TITLES = {"rmse": "RMSE", "mae": "MAE", "irmse": "iRMSE", "imae": "iMAE"}
CONDITION_TITLES = {c: c.capitalize() for c in P.CONDITIONS}
MEAN_COL, STD_COL = "Mean", "Standard deviation"
_ANY = object()  # "do not filter on this field"
_REQUIRED = ["label", "method", "use_coarse", "oa", "source", "train_density", "target", "test_density",
             "condition", "seed", "mae", "rmse", "imae", "irmse"]
_CELL_KEYS = ["label", "method", "use_coarse", "oa", "source", "train_density", "target", "test_density",
              "condition"]
_LONG_COLUMNS = ["group", "row", "column", "metric", "paper", "paper_star", "mean", "std", "n_seeds", "star",
                 "no_oa_mean", "paper_text", "ours", "reference"]

#: Reference rows (store labels; metacomp_lite.experiments.FILL_REFERENCES and reference_label write them).
FILL_REFERENCE_ROWS = ["nearest", "classical"]
COARSE_REFERENCE_ROWS = ["CoarseNet only (L_f)", "CoarseNet only (BML)", "CoarseNet only (DML)"]
REFERENCE_ROWS = FILL_REFERENCE_ROWS + COARSE_REFERENCE_ROWS
REFERENCE_SOURCE = "none"  # the store's source of the fills (they use no training data)
REFERENCE_NAMES = {r: f"[ref] {r}" for r in REFERENCE_ROWS}
_REFERENCE_NOTE = ("Reference rows ([ref], below the paper's methods; not ranked, no paper number): nearest = every "
                   "pixel takes the depth of the nearest sparse point; classical = the morphological fill of Ku et "
                   "al. 2018 (IP-Basic; invert, 5x5 diamond dilation, closing, hole fills, top extension, median "
                   "and Gaussian blur); CoarseNet only (X) = the coarse map of method X's model without OA. All "
                   "are scored by the same tool on the same frames, ranges and clamps as the rows above.")


def _pct(d: float) -> str:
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
    #: behind a cell, for the claims' paired bootstrap (:mod:`metacomp_lite.claims`). Not written to the files.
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


# ============================================================================ store access

def _as_bool(x: Any) -> bool:
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, str):
        s = x.strip().lower()
        if s in ("true", "1", "yes"):
            return True
        if s in ("false", "0", "no", ""):
            return False
        raise ValueError(f"result store: cannot read {x!r} as a boolean (use_coarse / oa)")
    if isinstance(x, (int, float, np.integer, np.floating)) and not (isinstance(x, float) and math.isnan(x)):
        return bool(x)
    raise ValueError(f"result store: cannot read {x!r} as a boolean (use_coarse / oa)")


def normalise_store(store: pd.DataFrame) -> pd.DataFrame:
    """The store with clean dtypes: booleans, float densities (NaN = native), ``condition`` "" not NaN.

    A CSV round trip turns ``condition ""`` into NaN and may read booleans as strings; this undoes both.
    When the same cell and seed appear more than once (an evaluation redone under a changed configuration),
    the **last** row wins.

    Args:
        store: DataFrame with at least the columns label, method, use_coarse, oa, source, train_density,
            target, test_density, condition, seed, mae, rmse, imae, irmse.
    Returns:
        A new DataFrame (the input is not modified).
    Raises:
        ValueError: a required column is missing or a value cannot be read, or the ``profile`` column (optional:
            older stores lack it) holds more than one profile (every table builder refuses such a store).
    """
    if not isinstance(store, pd.DataFrame):
        raise ValueError(f"result store must be a pandas DataFrame, got {type(store).__name__}")
    missing = [c for c in _REQUIRED if c not in store.columns]
    if missing:
        raise ValueError(f"result store lacks the columns {missing}; expected metacomp_lite.experiments."
                         f"STORE_COLUMNS (got {list(store.columns)})")
    if "profile" in store.columns:  # a store written before the column existed has none: one profile assumed
        profiles = sorted({str(p).strip() for p in store["profile"].dropna()} - {"", "nan"})
        if len(profiles) > 1:
            raise ValueError(f"result store mixes profiles {profiles}: a table is built from the rows of one profile "
                             f"(select them, e.g. store[store['profile'] == {profiles[0]!r}])")
    df = store.copy()
    cond = df["condition"].astype(object)
    df["condition"] = cond.where(cond.notna(), "").astype(str).str.strip()
    for c in ("label", "method", "source", "target"):
        df[c] = df[c].astype(str)
    for c in ("use_coarse", "oa"):
        df[c] = df[c].map(_as_bool).astype(bool)
    for c in ("train_density", "test_density", "mae", "rmse", "imae", "irmse"):
        df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    df["seed"] = pd.to_numeric(df["seed"], errors="raise").astype(int)
    return df.drop_duplicates(subset=_CELL_KEYS + ["seed"], keep="last").reset_index(drop=True)


def _density_mask(values: np.ndarray, d: Any) -> np.ndarray:
    if d is _ANY:
        return np.ones(len(values), dtype=bool)
    if d is None or (isinstance(d, float) and math.isnan(d)):
        return np.isnan(values)
    return np.isclose(values, float(d), rtol=0.0, atol=1e-9)


class _Indexed:
    """A normalised store grouped by (label, source, target, condition) for fast cell look-ups."""

    def __init__(self, df: pd.DataFrame) -> None:
        self.df = df
        self.empty = df.iloc[0:0]
        self.groups = {k: (g, g["train_density"].to_numpy(float), g["test_density"].to_numpy(float))
                       for k, g in df.groupby(["label", "source", "target", "condition"], sort=False)}


def _index(store: pd.DataFrame) -> _Indexed:
    return _Indexed(normalise_store(store))


def _pick(st: _Indexed, label: str, *, source: str, target: str, train_density: Any = _ANY,
          test_density: Any = None, condition: str = "", native_as: float | None = None) -> pd.DataFrame:
    """The store rows (one per seed) of one cell.

    ``test_density=None`` selects native-density rows (NaN). With ``native_as`` equal to ``test_density``, a
    cell that has no row at that explicit density takes its native-density rows instead.
    """
    hit = st.groups.get((label, source, target, condition))
    if hit is None:
        return st.empty
    g, tr, te = hit
    base = _density_mask(tr, train_density)
    mask = base & _density_mask(te, test_density)
    if (not mask.any() and native_as is not None and test_density is not None and test_density is not _ANY
            and math.isclose(float(test_density), float(native_as), abs_tol=1e-9)):
        mask = base & np.isnan(te)
    return g[mask]


def _stats(values: Iterable[float]) -> tuple[float, float, int]:
    """(mean, std with ddof=1 or NaN below 2 values, count) of the finite values."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return math.nan, math.nan, 0
    return float(v.mean()), (float(v.std(ddof=1)) if v.size >= 2 else math.nan), int(v.size)


def _fmt(x: float, digits: int = 2) -> str:
    return MISSING if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _ours_text(mean: float, std: float, n: int, star: bool, digits: int) -> str:
    if n == 0:
        return MISSING
    text = _fmt(mean, digits)
    if n >= 2 and np.isfinite(std):
        text += f" ± {_fmt(std, digits)}"
    return text + ("*" if star else "")


def _paper_text(value: float, star: bool, digits: int) -> str:
    return MISSING if not np.isfinite(value) else _fmt(value, digits) + ("*" if star else "")


def _no_oa(label: str) -> str | None:
    return label[:-3] if label.endswith("+OA") else None


def _cell_record(df: _Indexed, *, group: str, row: str, column: str, metric: str, where: dict[str, Any],
                 paper: float, paper_star: bool, digits: int) -> tuple[dict[str, Any], pd.DataFrame]:
    sel = _pick(df, row, **where)
    mean, std, n = _stats(sel[metric])
    star, base_mean = False, math.nan
    base_label = _no_oa(row)
    if base_label is not None and n:
        # compare like with like: an OA cell read from native-density rows (the ``native_as`` stand-in) is
        # compared with the no-OA native rows, an explicitly resampled one with explicitly resampled rows
        base_where = {**where, "native_as": None}
        td = where.get("test_density")
        if td is not None and td is not _ANY and sel["test_density"].isna().all():
            base_where["test_density"] = None
        base_mean, _, bn = _stats(_pick(df, base_label, **base_where)[metric])
        star = bool(bn) and not (mean < base_mean)
    rec = {"group": group, "row": row, "column": column, "metric": metric, "paper": float(paper),
           "paper_star": bool(paper_star), "mean": mean, "std": std, "n_seeds": n, "star": star,
           "no_oa_mean": base_mean, "paper_text": _paper_text(float(paper), paper_star, digits),
           "ours": _ours_text(mean, std, n, star, digits), "_sel": sel}
    return rec, sel


def _cells(recs: list[dict[str, Any]]) -> dict[tuple[str, str, str], tuple[pd.DataFrame, str]]:
    """(group, row, column) -> (selected store rows, metric) of every record built by :func:`_cell_record`."""
    return {(r["group"], r["row"], r["column"]): (r["_sel"], r["metric"]) for r in recs if "_sel" in r}


def _long(recs: list[dict[str, Any]]) -> pd.DataFrame:
    """The long frame of a table's records (``reference`` False unless a record says otherwise)."""
    frame = pd.DataFrame(recs, columns=_LONG_COLUMNS)
    frame["reference"] = frame["reference"].map(lambda x: x is True).astype(bool)
    return frame


def _reference_where(row: str, where: dict[str, Any]) -> dict[str, Any]:
    """The selection of a reference row: a fill has source ``none`` and no training density; the CoarseNet map
    is the table's own cell (same source, densities, target, condition)."""
    if row in FILL_REFERENCE_ROWS:
        return {**where, "source": REFERENCE_SOURCE, "train_density": _ANY}
    return dict(where)


def _reference_records(df: _Indexed, *, columns: list[tuple[str, str]], where: dict[str, Any], digits: int,
                       group: str = "") -> tuple[list[dict[str, Any]], list[pd.DataFrame]]:
    """Records of the reference rows (one per (row, column title, metric)): paper NaN, no (*)."""
    recs, used = [], []
    for row in REFERENCE_ROWS:
        for title, metric in columns:
            rec, sel = _cell_record(df, group=group, row=row, column=title, metric=metric,
                                    where=_reference_where(row, where), paper=math.nan, paper_star=False,
                                    digits=digits)
            rec["reference"] = True
            recs.append(rec)
            used.append(sel)
    return recs, used


def _display(long: pd.DataFrame, *, rows: list[str], columns: list[str], groups: list[str] | None = None,
             group_title: str | None = None, row_title: str = "Method",
             row_names: Mapping[str, str] | None = None) -> pd.DataFrame:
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


def _seed_note(long: pd.DataFrame, used: list[pd.DataFrame]) -> str:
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


_MARKS = (f"(*) marks an OA cell not better than the same method without OA (ours: computed from the store, "
          f"also against no-OA cells the table does not show; paper: as printed). {MISSING} = not in the store "
          f"(never filled in).")


def _summary(long: pd.DataFrame, *, skip_columns: Iterable[str] = (), focus: str = "DML+OA",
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


# ============================================================================ Tables I-V

def table_1(store: pd.DataFrame, target: str = "kitti", *, source: str = "vkitti2", train_density: float = 0.05,
            test_density: float | None = None, digits: int = 2) -> Table:
    """Table I: rows (a)-(j) × RMSE, MAE, iRMSE, iMAE; pre-trained on VKITTI (5 %), tested on KITTI.

    Args:
        store: the result store DataFrame (:func:`metacomp_lite.experiments.read_store`).
        target: ``kitti`` (the kitti-like world; file ``table_1``) or ``kitti_real`` (the real KITTI frames;
            file ``table_1_real``; the paper column is still the paper's full-KITTI-val Table I).
        source: training domain of the selection.
        train_density: training density (fraction).
        test_density: test density (fraction; None = native, as the paper).
        digits: decimals shown.
    Returns:
        :class:`Table`; ``numeric`` columns are the metric titles (``RMSE``...), rows the paper's row names.
    """
    df = _index(store)
    where = dict(source=source, target=target, train_density=train_density, test_density=test_density,
                 condition="")
    recs, used = [], []
    for row in P.TABLE_1_ROWS:
        for m in P.METRICS:
            rec, sel = _cell_record(df, group="", row=row, column=METRIC_TITLES[m], metric=m, where=where,
                                    paper=P.TABLE_1[row][m], paper_star=False, digits=digits)
            recs.append(rec)
            used.append(sel)
    ref_recs, _ = _reference_records(df, columns=[(METRIC_TITLES[m], m) for m in P.METRICS], where=where,
                                     digits=digits)
    long = _long(recs + ref_recs)
    names = {**{r: f"({P.TABLE_1_LETTERS[r]}) {r}" for r in P.TABLE_1_ROWS}, **REFERENCE_NAMES}
    display = _display(long, rows=P.TABLE_1_ROWS + REFERENCE_ROWS, columns=[METRIC_TITLES[m] for m in P.METRICS],
                       row_names=names)
    real = target == "kitti_real"
    where_txt = "the real KITTI frames (data/kitti_snippet)" if real else f"target `{target}` (KITTI stand-in)"
    caption = (f"Table I{' (real KITTI frames)' if real else ''} — quantitative results on {where_txt}, pre-trained "
               f"on `{source}` (VKITTI stand-in) at {_pct(train_density)} training density, "
               f"{'native' if test_density is None else _pct(test_density)} test density. RMSE, MAE in mm; "
               f"iRMSE, iMAE in 1/km. (-) = no CoarseNet, +OA = online adaptation. ")
    if real:
        caption += ("The paper column is the paper's Table I, measured on the full KITTI validation set (26 videos, "
                    "about 7k frames), not on these frames. ")
    caption += _seed_note(long, used) + " " + _MARKS
    return Table(name="table_1_real" if real else "table_1", title="Table I" + (" (real KITTI)" if real else ""),
                 cells=_cells(recs + ref_recs), numeric=long, display=display, caption=caption,
                 summary=_summary(long, what="lowest error (per metric column)"))


def table_2(store: pd.DataFrame, *, source: str = "void", target: str = "kitti", test_density: float | None = None,
            digits: int = 2) -> Table:
    """Table II: pre-trained on VOID, tested on KITTI; rows L_f ... DML+OA × RMSE, MAE, iRMSE, iMAE.

    Args:
        store: the result store DataFrame.
        source, target: the selection (VOID stand-in -> KITTI stand-in).
        test_density: None = native (the paper).
        digits: decimals shown.
    Returns:
        :class:`Table` (``numeric`` columns: metric titles).
    """
    df = _index(store)
    where = dict(source=source, target=target, train_density=_ANY, test_density=test_density, condition="")
    recs, used = [], []
    for row in P.TABLE_2_ROWS:
        for m in P.METRICS:
            rec, sel = _cell_record(df, group="", row=row, column=METRIC_TITLES[m], metric=m, where=where,
                                    paper=P.TABLE_2[row][m], paper_star=False, digits=digits)
            recs.append(rec)
            used.append(sel)
    ref_recs, _ = _reference_records(df, columns=[(METRIC_TITLES[m], m) for m in P.METRICS], where=where,
                                     digits=digits)
    long = _long(recs + ref_recs)
    display = _display(long, rows=P.TABLE_2_ROWS + REFERENCE_ROWS, columns=[METRIC_TITLES[m] for m in P.METRICS],
                       row_names=REFERENCE_NAMES)
    caption = (f"Table II — quantitative results on `{target}` (KITTI stand-in) pre-trained on `{source}` (VOID "
               f"stand-in, native density), native test density. RMSE, MAE in mm; iRMSE, iMAE in 1/km. "
               + _seed_note(long, used) + " " + _MARKS)
    return Table(name="table_2", title="Table II", cells=_cells(recs + ref_recs), numeric=long, display=display, caption=caption,
                 summary=_summary(long, what="lowest error (per metric column)"))


def table_3(store: pd.DataFrame, *, source: str = "vkitti2", target: str = "kitti",
            train_densities: Iterable[float] = P.TRAIN_DENSITIES, test_densities: Iterable[float] = P.TEST_DENSITIES,
            native_as: float | None = 0.05, digits: int = 2) -> Table:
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
    df = _index(store)
    trs, tes = list(train_densities), list(test_densities)
    recs, used = [], []
    for tr in trs:
        for row in P.TABLE_3_ROWS:
            for te in tes:
                paper = P.TABLE_3.get(tr, {}).get(row, {}).get(te, math.nan)
                where = dict(source=source, target=target, train_density=tr, test_density=te, condition="",
                             native_as=native_as)
                rec, sel = _cell_record(df, group=_pct(tr), row=row, column=_pct(te), metric="rmse", where=where,
                                        paper=paper, paper_star=(tr, row, te) in P.TABLE_3_STARS, digits=digits)
                recs.append(rec)
                used.append(sel)
    long = _long(recs)
    display = _display(long, rows=P.TABLE_3_ROWS, columns=[_pct(t) for t in tes], groups=[_pct(t) for t in trs],
                       group_title="Training density")
    caption = (f"Table III — RMSE (mm) on `{target}` (KITTI stand-in) for the sensitivity to sparsity: trained on "
               f"`{source}` (VKITTI stand-in) at each training density (rows), tested at each test density "
               f"(columns: fraction of pixels kept from the sparse input). "
               + (f"A {_pct(native_as)} cell with no explicitly resampled evaluation uses the native-density one. "
                  if native_as is not None else "")
               + "Our (*) for BML+OA and DML+OA compares with BML and DML when those are in the store. "
               + _seed_note(long, used) + " " + _MARKS)
    return Table(name="table_3", title="Table III", cells=_cells(recs), numeric=long, display=display, caption=caption,
                 summary=_summary(long, what="lowest RMSE"))


def table_4(store: pd.DataFrame, *, source: str = "vkitti2", target: str = "kitti",
            train_densities: Iterable[float] = P.TRAIN_DENSITIES, test_density: float = 0.05,
            native_as: float | None = 0.05, digits: int = 2) -> Table:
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
    df = _index(store)
    trs = list(train_densities)
    recs, used = [], []
    for row in P.TABLE_4_ROWS:
        for tr in trs:
            where = dict(source=source, target=target, train_density=tr, test_density=test_density, condition="",
                         native_as=native_as)
            rec, sel = _cell_record(df, group="", row=row, column=_pct(tr), metric="rmse", where=where,
                                    paper=P.TABLE_4.get(row, {}).get(tr, math.nan),
                                    paper_star=(row, tr) in P.TABLE_4_STARS, digits=digits)
            recs.append(rec)
            used.append(sel)
    long = _long(recs)
    display = _display(long, rows=P.TABLE_4_ROWS, columns=[_pct(t) for t in trs])
    caption = (f"Table IV — RMSE (mm) on `{target}` (KITTI stand-in) without CoarseNet ((-)): trained on `{source}` "
               f"(VKITTI stand-in) at each training density (columns), tested at {_pct(test_density)}. "
               + (f"A cell with no explicitly resampled {_pct(test_density)} evaluation uses the native-density one. "
                  if native_as is not None else "")
               + _seed_note(long, used) + " " + _MARKS)
    return Table(name="table_4", title="Table IV", cells=_cells(recs), numeric=long, display=display, caption=caption,
                 summary=_summary(long, focus="BML(-)+OA", what="lowest RMSE"))


def _condition_stats(df: _Indexed, label: str, where: dict[str, Any], conditions: list[str],
                     ddof: int) -> tuple[tuple[float, float, int], tuple[float, float, int]]:
    """((mean, std, n) over seeds of the across-condition mean, same of the across-condition std).

    Only seeds with all conditions count; the across-condition std uses ``ddof`` (the paper's: 1).
    """
    per_seed: dict[int, dict[str, float]] = {}
    for c in conditions:
        for r in _pick(df, label, **where, condition=c).itertuples(index=False):
            if np.isfinite(r.rmse):
                per_seed.setdefault(int(r.seed), {})[c] = float(r.rmse)
    complete = [np.array([v[c] for c in conditions]) for v in per_seed.values() if len(v) == len(conditions)]
    means = [float(v.mean()) for v in complete]
    stds = [float(v.std(ddof=ddof)) for v in complete] if len(conditions) > ddof else []
    return _stats(means), _stats(stds)


def table_5(store: pd.DataFrame, *, source: str = "kitti", target: str = "vkitti2",
            conditions: Iterable[str] = P.CONDITIONS, test_density: float | None = 0.05, digits: int = 2,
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
    df = _index(store)
    conds = list(conditions)
    where = dict(source=source, target=target, train_density=_ANY, test_density=test_density,
                 native_as=test_density)
    recs, used = [], []
    for row in P.TABLE_5_ROWS + REFERENCE_ROWS:
        ref = row in REFERENCE_ROWS
        w = _reference_where(row, where) if ref else where
        paper_row = {} if ref else P.TABLE_5.get(row, {})
        for c in conds:
            rec, sel = _cell_record(df, group="", row=row, column=CONDITION_TITLES.get(c, c), metric="rmse",
                                    where={**w, "condition": c}, paper=paper_row.get(c, math.nan),
                                    paper_star=False, digits=digits)
            rec["reference"] = ref
            recs.append(rec)
            if not ref:
                used.append(sel)
        (m, ms, mn), (s, ss, sn) = _condition_stats(df, row, w, conds, ddof)
        star, base_mean = False, math.nan
        base = _no_oa(row)
        if base is not None and mn:
            (base_mean, _, bn), _ = _condition_stats(df, base, w, conds, ddof)
            star = bool(bn) and not (m < base_mean)
        same = tuple(conds) == tuple(P.CONDITIONS) and not ref
        pm = P.TABLE_5_MEAN.get(row, math.nan) if same else math.nan
        ps = P.TABLE_5_STD.get(row, math.nan) if same else math.nan
        recs.append({"group": "", "row": row, "column": MEAN_COL, "metric": "rmse", "paper": pm, "paper_star": False,
                     "mean": m, "std": ms, "n_seeds": mn, "star": star, "no_oa_mean": base_mean,
                     "paper_text": _paper_text(pm, False, digits), "ours": _ours_text(m, ms, mn, star, digits),
                     "reference": ref})
        recs.append({"group": "", "row": row, "column": STD_COL, "metric": "rmse_std", "paper": ps,
                     "paper_star": False, "mean": s, "std": ss, "n_seeds": sn, "star": False,
                     "no_oa_mean": math.nan, "paper_text": _paper_text(ps, False, digits),
                     "ours": _ours_text(s, ss, sn, False, digits), "reference": ref})
    long = _long(recs)
    display = _display(long, rows=P.TABLE_5_ROWS + REFERENCE_ROWS,
                       columns=[CONDITION_TITLES.get(c, c) for c in conds] + [MEAN_COL, STD_COL],
                       row_names=REFERENCE_NAMES)
    caption = (f"Table V — RMSE (mm) on `{target}` Scene01 (VKITTI stand-in) under each condition, pre-trained on "
               f"`{source}` (KITTI stand-in), {_pct(test_density) if test_density else 'native'} test density. "
               f"Mean and Standard deviation are across the {len(conds)} conditions (std with ddof={ddof}, "
               f"which reproduces the paper's column), per seed, then averaged over seeds with every condition. "
               + _seed_note(long, used) + " " + _MARKS)
    return Table(name="table_5", title="Table V", cells=_cells(recs), numeric=long, display=display, caption=caption,
                 summary=_summary(long, skip_columns=[STD_COL], what="lowest RMSE"))


#: Rows of the supplementary table: Table I's methods, then the variants (experiments.VARIANT_TAGS: -FO first order,
#: -SGD the paper's inner rule); a variant row is shown when the store has it.
SUPPLEMENTARY_BASE = ["L_f", "L_f+OA", "BML", "BML+OA", "DML", "DML+OA"]
SUPPLEMENTARY_VARIANTS = ["BML-FO", "BML-FO+OA", "DML-FO", "DML-FO+OA", "BML-SGD", "BML-SGD+OA", "DML-SGD",
                          "DML-SGD+OA"]
CONTROL_ROW = "L_f+OA"


def table_supplementary(store: pd.DataFrame, *, source: str = "vkitti2", target: str = "kitti",
                        train_density: float = 0.05, digits: int = 2) -> Table:
    """Supplementary table S1 (issue 13): the meta-learning variants beside Table I's rows, on Table I's cells.

    Rows: L_f ... DML+OA (Table I's) and the variants in the store (``-FO``: first-order BML/DML; ``-SGD``: the
    paper's inner rule, SGD at 1e-7). The summary gives, for every OA row, the paired difference to the control
    ``L_f+OA`` (L_f continued on the same batches from the same checkpoint and optimiser state, then adapted the
    same way) with its 95 % bootstrap CI over (video, seed) (:mod:`metacomp_lite.claims`).
    """
    df = _index(store)
    where = dict(source=source, target=target, train_density=train_density, test_density=None, condition="")
    present = set(df.df["label"]) if len(df.df) else set()
    rows = SUPPLEMENTARY_BASE + [r for r in SUPPLEMENTARY_VARIANTS if r in present]
    recs, used = [], []
    for row in rows:
        for m in P.METRICS:
            rec, sel = _cell_record(df, group="", row=row, column=METRIC_TITLES[m], metric=m, where=where,
                                    paper=math.nan, paper_star=False, digits=digits)
            recs.append(rec)
            used.append(sel)
    long = _long(recs)
    display = _display(long, rows=rows, columns=[METRIC_TITLES[m] for m in P.METRICS])
    display = display[[c for c in display.columns if not c.endswith(" paper")]]
    table = Table(name="table_s1", title="Supplementary table S1", cells=_cells(recs), numeric=long, display=display,
                  caption="")
    u = _units(table)
    lines = [C.compare(u(r, "RMSE", ""), u(CONTROL_ROW, "RMSE", ""), name_a=r, name_b=CONTROL_ROW)["text"]
             for r in rows if r.endswith("+OA") and r != CONTROL_ROW]
    table.caption = (f"Supplementary table S1 — the meta-learning variants on Table I's setting (`{source}` at "
                     f"{_pct(train_density)} -> `{target}`, native test density): -FO = first-order BML / DML (the "
                     "outer gradient at the adapted weights, no second-order term), -SGD = the paper's inner rule "
                     "(SGD at alpha = 1e-7; the main rows use the adam rule, docs/decisions.md). On the CPU profiles L_f is the "
                     "control: "
                     "meta-training continues its checkpoint (weights, Adam state, batches), so every row made the "
                     "same number of updates from the same start. RMSE, MAE in mm; iRMSE, iMAE in 1/km. "
                     + _seed_note(long, used))
    table.summary = ("RMSE of each OA row against the control L_f+OA, paired over (video, seed), 95 % bootstrap CI "
                     "(holds = lower than the control): " + "; ".join(lines) + ".") if lines else ""
    return table


def build_tables(store: pd.DataFrame, *, real: bool = True) -> dict[str, Table]:
    """All tables: ``table_1``, ``table_1_real`` (with ``real``), ``table_2``, ``table_3``, ``table_4``, ``table_5``,
    ``table_s1`` (the supplementary table of the meta-learning variants)."""
    tables = {"table_1": table_1(store, "kitti")}
    if real:
        tables["table_1_real"] = table_1(store, "kitti_real")
    tables.update(table_2=table_2(store), table_3=table_3(store), table_4=table_4(store), table_5=table_5(store),
                  table_s1=table_supplementary(store))
    return tables


# ============================================================================ claims

Getter = Callable[[str, str, str], float]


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
    return _fmt(x)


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


UnitGetter = Callable[[str, str, str], pd.Series]


def _units(table: Table) -> UnitGetter:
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


def _ci_pairs(u: UnitGetter, pairs: list[tuple[str, str]], column: str = "RMSE") -> tuple[str, str]:
    """Each pair (a, b): "b lower than a" (b = a+OA, or a with CoarseNet); verdict of all and the evidence."""
    res = [C.compare(u(b, column, ""), u(a, column, ""), name_a=b, name_b=a) for a, b in pairs]
    return C.combine(r["verdict"] for r in res), f"{column}: " + "; ".join(r["text"] for r in res)


def _ci_meta_gains_more(u: UnitGetter) -> tuple[str, str]:
    def drop(a: str) -> pd.Series:
        x, y = u(a, "RMSE", ""), u(a + "+OA", "RMSE", "")
        shared = x.index.intersection(y.index) if len(x) and len(y) else []
        return (x.loc[shared] - y.loc[shared]) if len(shared) else pd.Series(dtype=float)
    res = [C.compare(drop(lf), drop(meta), name_a=f"drop {lf}", name_b=f"drop {meta}")
           for lf, meta in (("L_f(-)", "BML(-)"), ("L_f", "BML"))]
    return C.combine(r["verdict"] for r in res), ("RMSE drop from OA (X - X+OA; the claim: the meta row's drop is "
                                                   "larger): " + "; ".join(r["text"] for r in res))


def _ci_lowest(u: UnitGetter, rows: list[str], columns: list[str], focus: str = "DML+OA",
               groups: list[str] | None = None) -> tuple[str, str]:
    """``focus`` lower than every other row, per column (and group): a rank decided by the paired CIs."""
    res, lines = [], []
    for g in groups or [""]:
        for c in columns:
            mine = u(focus, c, g)
            if groups is not None and not len(mine):
                continue  # a density cell this profile does not run
            part = [C.compare(mine, u(r, c, g), name_a=focus, name_b=r) for r in rows if r != focus]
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


def _ci_lowest_mean(table: Table, u: UnitGetter, rows: list[str], focus: str = "DML+OA") -> tuple[str, str]:
    conds = _condition_columns(table)

    def units(row: str) -> pd.Series:
        parts = [u(row, c, "") for c in conds]
        parts = [p for p in parts if len(p)]
        return pd.concat(parts) if parts else pd.Series(dtype=float)
    res = [C.compare(units(focus), units(r), name_a=focus, name_b=r, unit="condition") for r in rows if r != focus]
    return C.combine(r["verdict"] for r in res), "RMSE over conditions: " + "; ".join(r["text"] for r in res)


_OA_PAIRS = [("L_f(-)", "L_f(-)+OA"), ("BML(-)", "BML(-)+OA"), ("L_f", "L_f+OA"), ("BML", "BML+OA"),
             ("DML", "DML+OA")]
_COARSE_PAIRS = [("L_f(-)", "L_f"), ("L_f(-)+OA", "L_f+OA"), ("BML(-)", "BML"), ("BML(-)+OA", "BML+OA")]


def claims_from_tables(tables: Mapping[str, Table], *, real: bool = True) -> list[dict[str, Any]]:
    """The claims of the paper's Sec. IV checked on built tables (see :func:`claims`)."""
    metric_cols = [METRIC_TITLES[m] for m in P.METRICS]
    t3 = tables["table_3"]
    groups = list(dict.fromkeys(t3.numeric["group"]))
    cols3 = list(dict.fromkeys(t3.numeric["column"]))
    Spec = tuple[str, str, str, Callable[[Getter], tuple[bool | None, str]], Callable[[Table], tuple[str, str]]]
    specs: list[Spec] = []
    t1_names = ["table_1"] + (["table_1_real"] if real and "table_1_real" in tables else [])
    for tname in t1_names:
        suffix = "" if tname == "table_1" else "r"
        specs += [
            ("1" + suffix, "Online adaptation lowers RMSE for every method (X+OA < X, five pairs)", tname,
             _claim_oa_helps, lambda t: _ci_pairs(_units(t), _OA_PAIRS)),
            ("2" + suffix, "Meta-learning gains more from OA than L_f: RMSE drop (c)-(d) > (a)-(b) and "
                           "(g)-(h) > (e)-(f)", tname, _claim_meta_gains_more, lambda t: _ci_meta_gains_more(_units(t))),
            ("3" + suffix, "CoarseNet helps: (e)-(h) have lower RMSE than (a)-(d), pairwise", tname,
             _claim_coarse_helps, lambda t: _ci_pairs(_units(t), _COARSE_PAIRS)),
            ("4" + suffix, "DML+OA has the lowest RMSE in Table I", tname,
             lambda g: _claim_best(g, P.TABLE_1_ROWS, ["RMSE"]), lambda t: _ci_lowest(_units(t), P.TABLE_1_ROWS, ["RMSE"])),
            ("4b" + suffix, "DML+OA is lowest in Table I on all four metrics (RMSE, MAE, iRMSE, iMAE)", tname,
             lambda g: _claim_best(g, P.TABLE_1_ROWS, metric_cols),
             lambda t: _ci_lowest(_units(t), P.TABLE_1_ROWS, metric_cols)),
        ]
    specs += [
        ("5", "DML+OA has the lowest RMSE in Table II (VOID -> KITTI)", "table_2",
         lambda g: _claim_best(g, P.TABLE_2_ROWS, ["RMSE"]), lambda t: _ci_lowest(_units(t), P.TABLE_2_ROWS, ["RMSE"])),
        ("5b", "DML+OA is lowest in Table II on all four metrics", "table_2",
         lambda g: _claim_best(g, P.TABLE_2_ROWS, metric_cols),
         lambda t: _ci_lowest(_units(t), P.TABLE_2_ROWS, metric_cols)),
        ("6", "DML+OA has the lowest RMSE at every (training, test) density of Table III", "table_3",
         lambda g: _claim_best_every_density(g, groups, cols3),
         lambda t: _ci_lowest(_units(t), P.TABLE_3_ROWS, cols3, groups=groups)),
        ("7", "DML+OA has the lowest across-condition standard deviation among the OA rows of Table V", "table_5",
         _claim_lowest_std, lambda t: _ci_lowest_std(t, _units(t), ["L_f+OA", "BML+OA", "DML+OA"])),
        ("7b", "DML+OA has the lowest mean RMSE over the conditions of Table V", "table_5", _claim_lowest_mean,
         lambda t: _ci_lowest_mean(t, _units(t), P.TABLE_5_ROWS)),
    ]
    out = []
    for cid, text, tname, paper_fn, ours_fn in specs:
        table = tables[tname]
        verdict, evidence = ours_fn(table)
        means = paper_fn(_getter(table, "mean"))[1]  # our means compared strictly (for reference only)
        paper_holds, paper_evidence = paper_fn(_getter(table, "paper"))
        out.append({"id": cid, "claim": text, "table": table.title, "verdict": verdict,
                    "holds": {C.HOLDS: True, C.FAILS: False}.get(verdict), "evidence": evidence,
                    "means": means, "paper_holds": paper_holds, "paper_evidence": paper_evidence})
    return out


def claims(store: pd.DataFrame, *, real: bool = True) -> list[dict[str, Any]]:
    """The paper's Sec. IV conclusions, each decided on our numbers by paired bootstrap CIs, and checked on the
    paper's own numbers.

    Claims (RMSE unless said): 1 OA helps every method (Table I, five pairs); 2 meta-learning gains more from
    OA than L_f; 3 CoarseNet helps (pairwise); 4 DML+OA lowest RMSE in Table I (4b: on all four metrics);
    5 / 5b the same for Table II; 6 DML+OA lowest at every density cell of Table III (the cells the profile runs);
    7 DML+OA lowest across-condition std among the OA rows of Table V (7b: lowest mean). With ``real``, claims 1-4b
    are also checked on the real-KITTI Table I (ids ``1r`` ...).

    Args:
        store: the result store DataFrame (with its ``per_video`` column: the units of the bootstrap).
        real: also check Table I on the real KITTI frames.
    Returns:
        One dict per claim: ``id``, ``claim``, ``table``, ``verdict`` (ours: ``holds`` / ``fails`` / ``tie`` /
        ``n/a``, :mod:`metacomp_lite.claims`: every paired comparison's 95 % CI over (video, seed) below 0, any
        above 0, else a tie), ``holds`` (True / False; None for a tie or n/a), ``evidence`` (the differences and
        CIs), ``means`` (the strict comparison of our means, for reference), ``paper_holds`` and ``paper_evidence``
        (the strict test on the paper's printed numbers, which carry no CI).
    """
    return claims_from_tables(build_tables(store, real=real), real=real)


def _verdict(x: bool | None) -> str:
    return "n/a (not enough cells)" if x is None else ("holds" if x else "fails")


def claims_frame(claim_list: list[dict[str, Any]]) -> pd.DataFrame:
    """The claims as a DataFrame with readable verdict columns ``ours`` (holds / fails / tie / n/a) and ``paper``."""
    df = pd.DataFrame(claim_list, columns=["id", "claim", "table", "verdict", "holds", "evidence", "means",
                                           "paper_holds", "paper_evidence"])
    df.insert(3, "ours", df["verdict"].fillna(C.NA))
    df.insert(4, "paper", df["paper_holds"].map(_verdict))
    return df.drop(columns=["verdict"])


# ============================================================================ files

def write_tables(store: pd.DataFrame, out_dir: str | os.PathLike) -> dict[str, Any]:
    """Write every table (``<name>.csv`` numeric long frame, ``.md`` and ``.tex`` display) and the claims.

    Files: ``table_1``, ``table_1_real``, ``table_2`` ... ``table_5`` (each ``.csv/.md/.tex``),
    ``claims.csv`` and ``claims.md``; each is written atomically.

    Args:
        store: the result store DataFrame.
        out_dir: the destination folder (created).
    Returns:
        ``{"tables": {name: Table}, "claims": [dict], "files": [Path]}``.
    """
    out = Path(out_dir)
    tables = build_tables(store)
    claim_list = claims_from_tables(tables)
    files: list[Path] = []
    for name, t in tables.items():
        for ext, text in (("csv", t.to_csv()), ("md", f"**{t.title}.** {t.caption}\n\n{t.to_markdown()}\n"),
                          ("tex", t.to_latex())):
            path = out / f"{name}.{ext}"
            atomic.write_text(path, text)
            files.append(path)
    cf = claims_frame(claim_list)
    atomic.write_text(out / "claims.csv", cf.to_csv(index=False))
    md = cf[["id", "claim", "table", "ours", "evidence", "paper", "paper_evidence"]].to_markdown(
        index=False, disable_numparse=True)
    n = C.counts(claim_list)
    head = ("**Claims of Sec. IV**, decided on our numbers by paired differences with 95 % bootstrap CIs over "
            "(video, seed) (holds: the CI is below 0; fails: above 0; tie: it contains 0; "
            f"metacomp_lite/claims.py), and checked strictly on the paper's printed numbers. Ours: {n['holds']} hold, "
            f"{n['fails']} fail, {n['tie']} tie, {n['n/a']} n/a of {len(claim_list)}.\n\n")
    atomic.write_text(out / "claims.md", head + md + "\n")
    files += [out / "claims.csv", out / "claims.md"]
    return {"tables": tables, "claims": claim_list, "files": files}
