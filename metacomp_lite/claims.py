"""The paper's claims decided by statistics: paired differences with a 95 % bootstrap CI over (video, seed) units.

A claim compares rows of a table (``A`` lower than ``B`` in RMSE, say). Each evaluation cell of the result store keeps
its per-video metrics (store column ``per_video``), so a row of a table has one value per unit (video, seed): the
video's mean over its frames, for the model trained with that seed. Rows are compared **paired**, on the units they
share (the same videos and the same seeds: the same initialisation and data order for every method), by the mean
paired difference and its percentile bootstrap CI (units resampled with replacement, ``n_boot`` draws from a fixed
generator, so the verdicts are reproducible). One comparison is

- **holds** when the whole CI is below 0 (A is lower than B beyond the noise of videos and seeds),
- **fails** when the whole CI is above 0 (B is lower),
- **tie** when the CI contains 0 (a 0.1 % lead is a tie, not a win); **n/a** without shared units.

A claim made of several comparisons (five OA pairs, "lowest of six rows") holds when every comparison holds,
fails when any fails, and is a tie otherwise; a "lowest" claim is therefore a rank decided by the same rule.
Table V's across-condition standard deviation is a statistic of the conditions, not a mean: its units are the
(condition, seed) cells and the bootstrap resamples conditions, the same for both rows (docs/decisions.md,
"Claims decided by statistics").
"""

from __future__ import annotations

import json
import math
from typing import Any, Callable, Iterable

import numpy as np
import pandas as pd

HOLDS, FAILS, TIE, NA = "holds", "fails", "tie", "n/a"
VERDICTS = (HOLDS, FAILS, TIE, NA)
#: bootstrap draws and the generator seed of every CI (fixed: a verdict is a function of the store)
N_BOOT = 2000
BOOT_SEED = 0
LEVEL = 0.95


def unit_values(rows: pd.DataFrame, metric: str, *, unit: str = "video") -> pd.Series:
    """One value per unit of a table cell: its store rows (one per seed) -> Series indexed by (unit, seed).

    ``unit="video"``: the per-video means of ``metric`` (store column ``per_video``; a row without it counts as one
    video named ``"all"`` with the cell's value). ``unit="condition"``: the cell's value, unit = its condition.
    Non-finite values are dropped.
    """
    out: dict[tuple[str, int], float] = {}
    for r in rows.to_dict("records"):
        seed = int(r["seed"])
        if unit == "condition":
            out[(str(r.get("condition", "")), seed)] = float(r[metric])
            continue
        raw = r.get("per_video")
        videos = json.loads(raw) if isinstance(raw, str) and raw.strip() else None
        if not videos:
            out[("all", seed)] = float(r[metric])
            continue
        for video, vals in videos.items():
            v = vals.get(metric)
            out[(str(video), seed)] = math.nan if v is None else float(v)
    s = pd.Series(out, dtype=float)
    if len(s):
        s.index = pd.MultiIndex.from_tuples(list(s.index), names=[unit, "seed"])
    return s[np.isfinite(s.to_numpy())] if len(s) else s


def bootstrap_ci(values: np.ndarray, statistic: Callable[[np.ndarray], float] | None = None, *,
                 n_boot: int = N_BOOT, seed: int = BOOT_SEED, level: float = LEVEL) -> tuple[float, float, float]:
    """(estimate, low, high): ``statistic`` (default: the mean over axis 0) of ``values`` (units along axis 0) and
    its percentile bootstrap CI at ``level``, resampling the units with replacement (``n_boot`` draws)."""
    values = np.asarray(values, dtype=float)
    stat = statistic or (lambda v: float(np.mean(v, axis=0)))
    n = len(values)
    if n == 0:
        return math.nan, math.nan, math.nan
    est = float(stat(values))
    if n == 1:
        return est, est, est
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, (int(n_boot), n))  # every draw resamples the n units with replacement
    if statistic is None:  # the mean: all draws at once
        draws = values[idx].mean(axis=1)
    else:
        draws = np.array([stat(values[i]) for i in idx], dtype=float)
    lo, hi = np.quantile(draws, [(1 - level) / 2, 1 - (1 - level) / 2])
    return est, float(lo), float(hi)


def verdict_of(lo: float, hi: float) -> str:
    """holds (CI below 0), fails (CI above 0), tie (CI contains 0), n/a (no CI)."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return NA
    if hi < 0:
        return HOLDS
    if lo > 0:
        return FAILS
    return TIE


def combine(verdicts: Iterable[str]) -> str:
    """Every comparison holds -> holds; any fails -> fails; none given or any n/a (and none fails) -> n/a; else tie."""
    vs = list(verdicts)
    if any(v == FAILS for v in vs):
        return FAILS
    if not vs or any(v == NA for v in vs):
        return NA
    return HOLDS if all(v == HOLDS for v in vs) else TIE


def compare(a: pd.Series, b: pd.Series, *, name_a: str, name_b: str, unit: str = "video",
            n_boot: int = N_BOOT) -> dict[str, Any]:
    """Paired comparison "a lower than b": the mean of a - b over the shared units, its CI and verdict.

    Returns ``{"a", "b", "diff", "lo", "hi", "rel", "n", "verdict", "text"}``; ``rel`` = diff / mean(b) (a fraction).
    """
    shared = a.index.intersection(b.index) if len(a) and len(b) else []
    d = (a.loc[shared] - b.loc[shared]).to_numpy(float) if len(shared) else np.array([])
    est, lo, hi = bootstrap_ci(d, n_boot=n_boot)
    base = float(b.loc[shared].mean()) if len(shared) else math.nan
    rel = est / base if base and np.isfinite(base) else math.nan
    verdict = verdict_of(lo, hi) if len(d) >= 2 else NA
    seeds = len({s for _, s in shared}) if len(shared) else 0
    text = (f"{name_a} - {name_b} = {est:+.1f} [{lo:+.1f}, {hi:+.1f}] ({rel * 100:+.2f} %; {len(d)} {unit}s x seeds, "
            f"{seeds} seed{'s' if seeds != 1 else ''}): {verdict}") if len(d) else f"{name_a} vs {name_b}: {NA}"
    return {"a": name_a, "b": name_b, "diff": est, "lo": lo, "hi": hi, "rel": rel, "n": int(len(d)),
            "verdict": verdict, "text": text}


def compare_statistic(a: pd.DataFrame, b: pd.DataFrame, statistic: Callable[[np.ndarray], float], *, name_a: str,
                      name_b: str, what: str, n_boot: int = N_BOOT) -> dict[str, Any]:
    """Paired comparison of a statistic over units (rows: units; columns: seeds; the same units for a and b):
    ``statistic`` maps a (units x seeds) array to a number (e.g. the mean over seeds of the across-unit std); the
    units are resampled together for both rows; "a lower than b" when the CI of stat(a) - stat(b) is below 0."""
    shared_rows = a.index.intersection(b.index)
    shared_cols = a.columns.intersection(b.columns)
    A = a.loc[shared_rows, shared_cols].to_numpy(float)
    B = b.loc[shared_rows, shared_cols].to_numpy(float)
    ok = np.isfinite(A).all(axis=1) & np.isfinite(B).all(axis=1)
    A, B = A[ok], B[ok]
    if len(A) < 2 or A.shape[1] == 0:
        return {"a": name_a, "b": name_b, "diff": math.nan, "lo": math.nan, "hi": math.nan, "rel": math.nan,
                "n": int(len(A)), "verdict": NA, "text": f"{name_a} vs {name_b} ({what}): {NA}"}
    stacked = np.stack([A, B], axis=-1)  # units x seeds x 2
    est, lo, hi = bootstrap_ci(stacked, lambda v: statistic(v[..., 0]) - statistic(v[..., 1]), n_boot=n_boot)
    base = statistic(B)
    rel = est / base if base else math.nan
    verdict = verdict_of(lo, hi)
    text = (f"{name_a} - {name_b} ({what}) = {est:+.1f} [{lo:+.1f}, {hi:+.1f}] ({rel * 100:+.2f} %; {len(A)} units x "
            f"{A.shape[1]} seed{'s' if A.shape[1] != 1 else ''}): {verdict}")
    return {"a": name_a, "b": name_b, "diff": est, "lo": lo, "hi": hi, "rel": rel, "n": int(len(A)),
            "verdict": verdict, "text": text}


def counts(claim_list: list[dict[str, Any]], key: str = "verdict") -> dict[str, int]:
    """How many claims hold, fail, tie or are n/a (the README's headline)."""
    return {v: sum(c.get(key) == v for c in claim_list) for v in VERDICTS}
