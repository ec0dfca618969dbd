"""The rerun check: two runs of the same profile (e.g. with other CPU kernels) compared verdict by verdict and cell
by cell.

CPU runs are deterministic on one machine, not across machines (docs/decisions.md, "Determinism"): another CPU's
kernels round differently and training amplifies it. :func:`compare_runs` builds the tables and the claims of two
result stores with the same code and says which verdicts changed and how far every cell moved;
``scripts/rerun_check.py`` runs it on two results folders (``make rerun-check`` makes them).
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pandas as pd

import json
from pathlib import Path

from ..method import atomic
from . import statistics as C
from .paper_claims import _family, claims_from_tables, is_pair_family, pair_family
from .paper_tables import FPS_COL, build_tables
from .table_layout import METRIC_TITLES, unit_getter

__all__ = ["compare_runs", "compare_figures", "cell_moves", "verdict_changes", "rerun_noise", "read_rerun_noise",
           "write_rerun_noise", "read_unstable", "rows_only", "RERUN_NOISE_FILE", "RERUN_VERDICTS_FILE"]

#: the rerun floor's measurement, written by ``scripts/rerun_check.py`` into its output folder (which ``make
#: rerun-check`` copies to ``paper_figures/rerun_check/``); notebook 09 reads it from there
RERUN_NOISE_FILE = "rerun_noise.json"
#: the verdicts of both runs (``scripts/rerun_check.py``): the claims that changed under the rerun floor are called
#: ties when the tables are rendered beside it (:func:`read_unstable`)
RERUN_VERDICTS_FILE = "verdicts.csv"


def verdict_changes(claims_a: list[dict[str, Any]], claims_b: list[dict[str, Any]],
                    compared_tables: set[str] | None = None) -> pd.DataFrame:
    """One row per claim id of either list: ``id``, ``claim``, ``table``, ``a``, ``b`` (verdicts; ``n/a`` where
    missing), ``compared`` (the claim's table has our cells in both runs; None: every claim) and ``changed`` (bool:
    compared and different)."""
    va = {c["id"]: c for c in claims_a}
    vb = {c["id"]: c for c in claims_b}
    ids = list(dict.fromkeys([*va, *vb]))
    rows = [{"id": i, "claim": (va.get(i) or vb.get(i))["claim"], "table": (va.get(i) or vb.get(i)).get("table", ""),
             "a": va.get(i, {}).get("verdict") or "n/a", "b": vb.get(i, {}).get("verdict") or "n/a"} for i in ids]
    df = pd.DataFrame(rows, columns=["id", "claim", "table", "a", "b"])
    df["compared"] = True if compared_tables is None else df["table"].isin(compared_tables)
    df["changed"] = df["compared"] & (df["a"] != df["b"])
    return df


def _our_cells(table: Any) -> set[tuple[str, str, str]]:
    """The (group, row, column) of a table's cells that hold one of our numbers (reference rows and the measured
    frames per second left out)."""
    num = table.numeric
    ours = num[~num["reference"]] if "reference" in num else num
    ours = ours[np.isfinite(ours["mean"].astype(float)) & (ours["column"] != FPS_COL)]
    return set(zip(ours["group"], ours["row"], ours["column"]))


def cell_moves(tables_a: dict[str, Any], tables_b: dict[str, Any]) -> pd.DataFrame:
    """One row per table cell that both runs have: ``table``, ``group``, ``row``, ``column``, ``a``, ``b`` (the
    means over seeds) and ``rel`` = (b - a) / a (a fraction)."""
    recs = []
    for name, ta in tables_a.items():
        tb = tables_b.get(name)
        if tb is None:
            continue
        key = ["group", "row", "column"]
        left = ta.numeric[key + ["mean"]].rename(columns={"mean": "a"})
        right = tb.numeric[key + ["mean"]].rename(columns={"mean": "b"})
        both = left.merge(right, on=key, how="inner")
        both = both[np.isfinite(both["a"].astype(float)) & np.isfinite(both["b"].astype(float))]
        for r in both.to_dict("records"):
            a, b = float(r["a"]), float(r["b"])
            recs.append({"table": name, **{k: r[k] for k in key}, "a": a, "b": b,
                         "rel": (b - a) / a if a else math.nan})
    return pd.DataFrame(recs, columns=["table", "group", "row", "column", "a", "b", "rel"])


def rerun_noise(tables_a: dict[str, Any], tables_b: dict[str, Any]) -> dict[str, dict[str, dict[str, Any]]]:
    """What a rerun with other CPU kernels does to one trained model, and to a difference of two rows, per table,
    metric and family.

    For every cell of our rows (reference rows and the measured frames per second left out) that both runs have,
    each seed's value (the mean over the cell's videos; Table V: one condition) gives a relative move (b - a) / a.
    Per table, metric (``RMSE``, ``MAE``, ``iRMSE``, ``iMAE``; Table III's density and Table V's condition columns
    count as RMSE) and family (``model``, or ``no_coarse`` for the "(-)" rows; paper_claims._family) the root mean
    square of the moves is ``m``: one model's value moves by about ``m`` of itself between two runs (a move is the
    difference of two runs' round-off, so this already holds both runs' share).

    The same for the **paired differences**: for every two of our rows with the same cell (group and column) and a
    seed in both runs, the difference d = row2 - row1 of that seed moves by (d_b - d_a) / level, with level the mean of
    the two rows' values in run a; pooled per table, metric and pair family (paper_claims.pair_family:
    ``pair_same:*`` for two rows of one trained model, ``pair_between:*`` for two models). This is what moves a
    claim's comparison; rows of one model move together, so it is smaller than the rows' own moves.

    Returns ``{table: {metric: {family: {"rms", "n", "max"}}}}``; a table, metric or family without cells is
    absent."""
    metric_names = set(METRIC_TITLES.values())
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for name, ta in tables_a.items():
        tb = tables_b.get(name)
        if tb is None:
            continue
        num = ta.numeric
        refs = set(num.loc[num["reference"], "row"]) if "reference" in num else set()
        ua, ub = unit_getter(ta), unit_getter(tb)
        moves: dict[tuple[str, str], list[float]] = {}
        per_cell: dict[tuple[str, str], dict[str, tuple[pd.Series, pd.Series]]] = {}
        for g, row, col in ta.cells:
            if row in refs or col == FPS_COL or (g, row, col) not in tb.cells:
                continue
            sa, sb = C.seed_means(ua(row, col, g)), C.seed_means(ub(row, col, g))
            shared = sa.index.intersection(sb.index)
            if not len(shared):
                continue
            per_cell.setdefault((g, col), {})[row] = (sa.loc[shared], sb.loc[shared])
            rel = ((sb.loc[shared] - sa.loc[shared]) / sa.loc[shared]).to_numpy(float)
            rel = rel[np.isfinite(rel)]
            if len(rel):
                key = (col if col in metric_names else "RMSE", _family(row))
                moves.setdefault(key, []).extend(rel.tolist())
        for (g, col), rows in per_cell.items():
            metric = col if col in metric_names else "RMSE"
            names = list(rows)
            for i, r1 in enumerate(names):
                for r2 in names[i + 1:]:
                    (a1, b1), (a2, b2) = rows[r1], rows[r2]
                    shared = a1.index.intersection(a2.index)
                    if not len(shared):
                        continue
                    d_a = a2.loc[shared] - a1.loc[shared]
                    d_b = b2.loc[shared] - b1.loc[shared]
                    level = (a1.loc[shared] + a2.loc[shared]) / 2
                    rel = ((d_b - d_a) / level).to_numpy(float)
                    rel = rel[np.isfinite(rel)]
                    if len(rel):
                        moves.setdefault((metric, pair_family(r1, r2)), []).extend(rel.tolist())
        for (metric, fam), vals in moves.items():
            v = np.asarray(vals)
            out.setdefault(name, {}).setdefault(metric, {})[fam] = {
                "rms": float(np.sqrt(np.mean(v ** 2))), "n": int(len(v)), "max": float(np.abs(v).max())}
    return out


def rows_only(noise: dict[str, dict[str, dict[str, Any]]]) -> dict[str, dict[str, dict[str, Any]]]:
    """The measurement without its pair families: the rerun floor then takes a comparison's rows as moving
    independently (paper_claims.rerun_floor's "rows" unit), as before the paired differences were measured."""
    return {t: {m: {f: v for f, v in fams.items() if not is_pair_family(f)} for m, fams in metrics.items()}
            for t, metrics in noise.items()}


def _as_floor_noise(noise: dict[str, dict[str, dict[str, Any]]]) -> dict[str, dict[str, dict[str, float]]]:
    """{table: {metric: {family: rms}}}, the shape paper_claims.floor_fn reads."""
    return {t: {m: {f: float(v["rms"]) for f, v in fams.items()} for m, fams in metrics.items()}
            for t, metrics in noise.items()}


def write_rerun_noise(path: str | Path, noise: dict[str, Any], **about: Any) -> Path:
    """Write :func:`rerun_noise`'s measurement (and ``about``: the two runs, the kernels) as JSON, atomically."""
    path = Path(path)
    atomic.write_text(path, json.dumps({"noise": noise, **about}, indent=2, sort_keys=True))
    return path


def read_rerun_noise(path: str | Path) -> dict[str, dict[str, dict[str, float]]] | None:
    """The rerun floor's measurement for the claims (``rerun_noise`` of :func:`metacomp_lite.reporting.paper_claims.
    claims`): ``path`` is the JSON file or the folder holding :data:`RERUN_NOISE_FILE`. None when there is none (the
    claims then rest on the null row's floor alone). A file that is not such a measurement raises ValueError naming
    it."""
    path = Path(path)
    if path.is_dir():
        path = path / RERUN_NOISE_FILE
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
        noise = doc["noise"]
        return _as_floor_noise(noise)
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"{path}: not a rerun-noise measurement (expected JSON with 'noise': {{table: {{metric: "
                         f"{{family: {{'rms': float}}}}}}}}, as scripts/rerun_check.py writes): {e}") from e


def read_unstable(path: str | Path) -> dict[str, str]:
    """The claims whose verdict changed between the rerun check's two runs under the rerun floor: ``{id: "run a:
    holds, run b: tie"}``. ``path`` is the check's folder, its ``verdicts.csv`` or its ``rerun_noise.json`` (the file
    beside it is read); no file: ``{}``. The file is a store-level check's (``scripts/rerun_check.py``: the columns
    ``changed_rerun``, ``a_rerun``, ``b_rerun``) or a figures-level one's (``--figures``, :func:`compare_figures`:
    ``changed_alone``, ``a_alone``, ``b_alone``, each run's verdicts before any called tie); a file with neither set
    of columns (and ``id``) raises ValueError naming it. A folder also contributes the checks of its immediate
    subfolders that hold a ``verdicts.csv`` (further reruns: another kernel set, another machine): a claim that
    changed in any check is returned, its reasons joined by "; " and each but the folder's own named by its
    subfolder."""
    path = Path(path)
    if path.is_dir():
        out = dict(read_unstable(path / RERUN_VERDICTS_FILE))
        for sub in sorted(p for p in path.iterdir() if (p / RERUN_VERDICTS_FILE).is_file()):
            for cid, why in read_unstable(sub / RERUN_VERDICTS_FILE).items():
                out[cid] = (f"{out[cid]}; " if cid in out else "") + f"{sub.name}: {why}"
        return out
    if path.suffix == ".json":
        path = path.with_name(RERUN_VERDICTS_FILE)
    if not path.exists():
        return {}
    df = pd.read_csv(path, dtype={"id": str})
    for suffix in ("rerun", "alone"):
        need = {"id", f"changed_{suffix}", f"a_{suffix}", f"b_{suffix}"}
        if need <= set(df.columns):
            changed = df[df[f"changed_{suffix}"].astype(str).str.lower() == "true"]
            return {str(r["id"]): f"run a: {r[f'a_{suffix}']}, run b: {r[f'b_{suffix}']}"
                    for r in changed.to_dict("records")}
    raise ValueError(f"{path}: not the rerun check's verdicts (expected the columns id, changed_rerun, a_rerun, "
                     f"b_rerun, as scripts/rerun_check.py writes, or id, changed_alone, a_alone, b_alone, as its "
                     f"--figures mode writes; found {list(df.columns)})")


def _rmse_moves(cells: pd.DataFrame) -> dict[str, dict[str, Any]]:
    """Per table, the median and the largest |relative move| of its RMSE cells (the RMSE, density and condition
    columns of :func:`cell_moves`' frame): {table: {"median", "max", "cells"}}."""
    moves = {}
    rmse = cells[~cells["column"].isin(["MAE", "iRMSE", "iMAE", FPS_COL])]
    for name, part in rmse.groupby("table"):
        mag = part["rel"].abs()
        moves[name] = {"median": float(mag.median()), "max": float(mag.max()), "cells": int(len(part))}
    return moves


def compare_runs(store_a: pd.DataFrame, store_b: pd.DataFrame, *, real: bool = True,
                 holdout_noise: dict[str, dict[str, dict[str, float]]] | None = None) -> dict[str, Any]:
    """Tables and claims of both stores (the same code), their verdict changes and cell moves.

    The verdicts are decided three times: with the null row's floor alone (the claims of a single run, columns ``a``
    / ``b``), with the rerun floor measured from these two runs on the paired differences (:func:`rerun_noise`;
    columns ``a_rerun`` / ``b_rerun``, ``changed_rerun``: the floor the claims use) and with the same measurement's
    rows alone (:func:`rows_only`: the rows of a comparison taken as moving independently; columns ``a_rerun_rows`` /
    ``b_rerun_rows``, ``changed_rerun_rows``). With ``holdout_noise`` (:func:`read_rerun_noise` of a floor measured
    by *another* pair of runs) once more, with that floor (columns ``a_holdout`` / ``b_holdout``, ``changed_holdout``;
    summary ``changed_holdout`` / ``changed_ids_holdout``): the in-sample floor is measured by the very moves it then
    judges, a held-out one says whether a floor carries over to a run it did not see. Returns ``{"verdicts":
    DataFrame, "cells": DataFrame (cell_moves), "noise": rerun_noise(...), "summary": {...}}``; the summary holds
    ``changed`` / ``changed_rerun`` / ``changed_rerun_rows`` (how many verdicts changed under each floor),
    ``claims``, ``changed_ids`` / ``changed_ids_rerun`` / ``changed_ids_rerun_rows`` and per table the median and the
    largest |relative move| of its RMSE cells (``rmse_moves``: {table: {"median", "max", "cells"}})."""
    ta, tb = build_tables(store_a, real=real), build_tables(store_b, real=real)
    # a claim is compared only where both runs scored the same cells of its table (a partial rerun, e.g. notebooks
    # 01-05, leaves the tables of 06-08 out or holds a part of them: their claims are "not compared", not "changed")
    both = {t.title for name, t in ta.items()
            if name in tb and _our_cells(t) and _our_cells(t) == _our_cells(tb[name])}
    def decided(floor_noise: Any = None) -> pd.DataFrame:
        return verdict_changes(claims_from_tables(ta, real=real, rerun_noise=floor_noise),
                               claims_from_tables(tb, real=real, rerun_noise=floor_noise), both)

    verdicts = decided()
    noise = rerun_noise(ta, tb)
    floors = {"rerun": _as_floor_noise(noise), "rerun_rows": _as_floor_noise(rows_only(noise)),
              **({"holdout": holdout_noise} if holdout_noise is not None else {})}
    for name, floor_noise in floors.items():
        other = decided(floor_noise)
        verdicts[f"a_{name}"], verdicts[f"b_{name}"] = other["a"].to_numpy(), other["b"].to_numpy()
        verdicts[f"changed_{name}"] = other["changed"].to_numpy()
    cells = cell_moves(ta, tb)
    moves = _rmse_moves(cells)
    summary = {"claims": int(len(verdicts)), "compared": int(verdicts["compared"].sum()),
               "changed": int(verdicts["changed"].sum()),
               "changed_ids": verdicts.loc[verdicts["changed"], "id"].tolist(),
               "changed_rerun": int(verdicts["changed_rerun"].sum()),
               "changed_ids_rerun": verdicts.loc[verdicts["changed_rerun"], "id"].tolist(),
               "changed_rerun_rows": int(verdicts["changed_rerun_rows"].sum()),
               "changed_ids_rerun_rows": verdicts.loc[verdicts["changed_rerun_rows"], "id"].tolist(),
               "not_compared_ids": verdicts.loc[~verdicts["compared"], "id"].tolist(), "rmse_moves": moves}
    if holdout_noise is not None:
        summary["changed_holdout"] = int(verdicts["changed_holdout"].sum())
        summary["changed_ids_holdout"] = verdicts.loc[verdicts["changed_holdout"], "id"].tolist()
    return {"verdicts": verdicts, "cells": cells, "noise": noise, "summary": summary}


_ALONE = re.compile(r"\(this run alone: (holds|fails|tie|n/a)\)")


def _figure_verdicts(folder: Path) -> pd.DataFrame:
    """``claims.csv`` of a rendered paper_figures folder as ``id``, ``claim``, ``table``, ``verdict`` (as rendered)
    and ``alone`` (before a rerun check's call of a tie: the "(this run alone: ...)" of the evidence, else the
    verdict). A folder without ``claims.csv`` or a file without the columns raises ValueError naming it."""
    path = folder / "claims.csv"
    if not path.exists():
        raise ValueError(f"{path}: no claims (expected a paper_figures folder that notebook 09 rendered)")
    df = pd.read_csv(path, dtype={"id": str}, keep_default_na=False)
    need = {"id", "claim", "table", "ours", "evidence"}
    if not need <= set(df.columns):
        raise ValueError(f"{path}: not a claims table (expected the columns {sorted(need)}; found {list(df.columns)})")
    alone = [(m.group(1) if (m := _ALONE.search(str(e))) else str(v)) for v, e in zip(df["ours"], df["evidence"])]
    return pd.DataFrame({"id": df["id"], "claim": df["claim"], "table": df["table"], "verdict": df["ours"].astype(str),
                         "alone": alone})


class _CsvTable:
    """The one attribute of a :class:`metacomp_lite.reporting.paper_tables.Table` that :func:`cell_moves` reads:
    ``numeric``, the long frame a table's ``<name>.csv`` holds."""

    def __init__(self, numeric: pd.DataFrame):
        numeric = numeric.copy()
        for col in ("group", "row", "column"):
            numeric[col] = numeric[col].astype("string").fillna("").astype(str)
        numeric["mean"] = pd.to_numeric(numeric["mean"], errors="coerce")
        self.numeric = numeric


def _figure_tables(folder: Path) -> dict[str, _CsvTable]:
    """Every ``table_*.csv`` of a paper_figures folder, our cells only (reference rows and frames/s left out)."""
    out = {}
    for path in sorted(folder.glob("table_*.csv")):
        num = pd.read_csv(path)
        if not {"group", "row", "column", "mean"} <= set(num.columns):
            continue  # a study's own table (e.g. table_many_seeds.csv): not a cell table of the paper
        if "reference" in num:
            num = num[~num["reference"].astype(str).str.lower().eq("true")]
        out[path.stem] = _CsvTable(num[num["column"].astype(str) != FPS_COL])
    return out


def compare_figures(folder_a: str | Path, folder_b: str | Path) -> dict[str, Any]:
    """Two rendered paper_figures folders (the same code run twice, e.g. on two CPUs) compared verdict by verdict and
    cell by cell, when the result stores behind them are not both at hand (a store lives in the gitignored results/;
    the committed figures are all that is left of a run on another machine).

    What a store-level :func:`compare_runs` gives and this cannot: the rerun floor (it needs the paired per-video
    values). The verdicts are those each folder rendered (``a`` / ``b``, ``changed``: with the floor and the called
    ties the folders were rendered with) and those before the called ties (``a_alone`` / ``b_alone``,
    ``changed_alone``: a claim the rerun check called a tie is compared on what its run decided alone). The cells are
    the means over seeds of every ``table_*.csv`` both hold (``rel`` = (b - a) / a). Returns ``{"verdicts",
    "cells", "summary"}`` with the summary's ``changed`` / ``changed_ids``, ``changed_alone`` / ``changed_ids_alone``,
    ``claims``, ``compared`` (the ids in both) and ``rmse_moves`` as in :func:`compare_runs`."""
    fa, fb = Path(folder_a), Path(folder_b)
    va, vb = _figure_verdicts(fa), _figure_verdicts(fb)
    v = va.merge(vb[["id", "verdict", "alone"]], on="id", how="outer", suffixes=("_a", "_b"))
    v = v.rename(columns={"verdict_a": "a", "verdict_b": "b", "alone_a": "a_alone", "alone_b": "b_alone"})
    v = v[["id", "claim", "table", "a", "b", "a_alone", "b_alone"]].fillna({"a": "n/a", "b": "n/a",
                                                                            "a_alone": "n/a", "b_alone": "n/a"})
    v["compared"] = v["id"].isin(set(va["id"]) & set(vb["id"]))
    v["changed"] = v["compared"] & (v["a"] != v["b"])
    v["changed_alone"] = v["compared"] & (v["a_alone"] != v["b_alone"])
    cells = cell_moves(_figure_tables(fa), _figure_tables(fb))
    moves = _rmse_moves(cells)
    summary = {"claims": int(len(v)), "compared": int(v["compared"].sum()),
               "changed": int(v["changed"].sum()), "changed_ids": v.loc[v["changed"], "id"].tolist(),
               "changed_alone": int(v["changed_alone"].sum()),
               "changed_ids_alone": v.loc[v["changed_alone"], "id"].tolist(),
               "not_compared_ids": v.loc[~v["compared"], "id"].tolist(), "rmse_moves": moves}
    return {"verdicts": v, "cells": cells, "summary": summary}
