"""The rerun check: two runs of the same profile (e.g. with other CPU kernels) compared verdict by verdict and cell
by cell.

CPU runs are deterministic on one machine, not across machines (docs/decisions.md, "Determinism"): another CPU's
kernels round differently and training amplifies it. :func:`compare_runs` builds the tables and the claims of two
result stores with the same code and says which verdicts changed and how far every cell moved;
``scripts/rerun_check.py`` runs it on two results folders (``make rerun-check`` makes them).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from .paper_claims import claims_from_tables
from .paper_tables import FPS_COL, build_tables

__all__ = ["compare_runs", "cell_moves", "verdict_changes"]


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


def compare_runs(store_a: pd.DataFrame, store_b: pd.DataFrame, *, real: bool = True) -> dict[str, Any]:
    """Tables and claims of both stores (the same code), their verdict changes and cell moves.

    Returns ``{"verdicts": DataFrame (verdict_changes), "cells": DataFrame (cell_moves), "summary": {...}}``; the
    summary holds ``changed`` (how many verdicts changed), ``claims``, ``changed_ids`` and per table the median and
    the largest |relative move| of its RMSE cells (``rmse_moves``: {table: {"median", "max", "cells"}})."""
    ta, tb = build_tables(store_a, real=real), build_tables(store_b, real=real)
    # a claim is compared only where both runs scored the same cells of its table (a partial rerun, e.g. notebooks
    # 01-05, leaves the tables of 06-08 out or holds a part of them: their claims are "not compared", not "changed")
    both = {t.title for name, t in ta.items()
            if name in tb and _our_cells(t) and _our_cells(t) == _our_cells(tb[name])}
    verdicts = verdict_changes(claims_from_tables(ta, real=real), claims_from_tables(tb, real=real), both)
    cells = cell_moves(ta, tb)
    moves = {}
    rmse = cells[~cells["column"].isin(["MAE", "iRMSE", "iMAE", FPS_COL])]  # RMSE, the density / condition columns
    for name, part in rmse.groupby("table"):
        mag = part["rel"].abs()
        moves[name] = {"median": float(mag.median()), "max": float(mag.max()), "cells": int(len(part))}
    summary = {"claims": int(len(verdicts)), "compared": int(verdicts["compared"].sum()),
               "changed": int(verdicts["changed"].sum()),
               "changed_ids": verdicts.loc[verdicts["changed"], "id"].tolist(),
               "not_compared_ids": verdicts.loc[~verdicts["compared"], "id"].tolist(), "rmse_moves": moves}
    return {"verdicts": verdicts, "cells": cells, "summary": summary}
