"""The paper's claims decided by statistics: paired differences with a 95 % interval over what a rerun changes.

A claim compares rows of a table (``A`` lower than ``B`` in RMSE, say). Each evaluation cell of the result store keeps
its per-video metrics (store column ``per_video``), so a row of a table has one value per unit (video, seed): the
video's mean over its frames, for the model trained with that seed. Rows are compared **paired**, on the units they
share (the same videos and the same seeds: the same initialisation and data order for every method).

**The unit of replication is the trained model.** All videos of a seed are scored by one model, so the noise of
training (what a rerun on another CPU changes) is shared by every video of that seed: twelve (video, seed) units of
three seeds are three replicates of it, not twelve. The interval (:data:`INTERVAL`, "seeds") is therefore a
Student-t interval over the per-seed paired means; ``"cluster"`` is the two-stage bootstrap (seeds, then videos
within each drawn seed) and ``"units"`` the former rule (every unit independent), kept for comparison: it
under-covers when seeds carry shared offsets (tests/test_claims.py measures both). With a single seed no interval
over reruns exists: the videos of the one model are resampled and the text says ``1 model: training noise not
covered``; such comparisons rest on the noise floor below.

**The noise floor.** A comparison between two *different trained models* may also be given ``floor``: the largest
difference that a run differing from the control by nothing meaningful produced (the null row, docs/decisions.md,
"Noise-floor control"). One comparison is

- **holds** when the whole interval is below ``-floor`` (it excludes the noise band [-floor, +floor], not only 0),
- **fails** when the whole interval is above ``+floor``,
- **tie** otherwise (the interval contains 0, or it excludes 0 but reaches into the band; the text says which rule
  decided, and gives the smallest effect the design could have detected); **n/a** without shared units.

That is :data:`FLOOR_RULE` ``"band"``. The former rule, ``"effect"``, asked only that the interval exclude 0 and the
estimate exceed the floor: an interval that ends a few mm beyond 0 then decides a verdict that a rerun on another CPU
moves back (docs/decisions.md, "Verdicts that survive a rerun"). The floor may combine the null row's (a comparison of
two different trained models) with the **rerun floor** (every comparison): how far a rerun with other CPU kernels
moves the difference, measured by ``make rerun-check`` (:mod:`metacomp_lite.reporting.rerun_verdicts`).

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
from scipy import stats as _stats

HOLDS, FAILS, TIE, NA = "holds", "fails", "tie", "n/a"
VERDICTS = (HOLDS, FAILS, TIE, NA)
#: bootstrap draws and the generator seed of every CI (fixed: a verdict is a function of the store)
N_BOOT = 2000
BOOT_SEED = 0
LEVEL = 0.95
#: the power at which :func:`detectable_effect` and the ties' "smallest detectable" effect are stated
POWER = 0.8
#: how a paired difference's interval is computed (module docstring); "seeds" is every claim's
INTERVALS = ("seeds", "cluster", "units")
INTERVAL = "seeds"
#: how the noise floor enters a verdict (module docstring): "band" (the interval must exclude [-floor, +floor]) or
#: "effect" (the former rule: the interval excludes 0 and |estimate| > floor)
FLOOR_RULES = ("band", "effect")
FLOOR_RULE = "band"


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


def seed_means(d: pd.Series) -> pd.Series:
    """The per-seed means of a Series indexed by (unit, seed): one value per trained model."""
    if not len(d):
        return pd.Series(dtype=float)
    return d.groupby(level="seed").mean()


def _t(q: float, df: int) -> float:
    return float(_stats.t.ppf(q, df))


def paired_interval(d: pd.Series, *, interval: str = INTERVAL, n_boot: int = N_BOOT, seed: int = BOOT_SEED,
                    level: float = LEVEL, power: float = POWER) -> dict[str, Any]:
    """The mean of paired differences ``d`` (indexed by (unit, seed)) and its interval at ``level``.

    ``interval``: ``"seeds"`` (a Student-t interval over the per-seed means, n_seeds - 1 degrees of freedom; with one
    seed, the ``"units"`` bootstrap of that model's videos), ``"cluster"`` (seeds resampled, then the videos within
    each drawn seed) or ``"units"`` (every unit resampled as independent). Returns ``{"est", "lo", "hi", "how",
    "seeds", "units", "detectable"}``: ``detectable`` is the smallest |effect| the design detects at ``level`` with
    probability ``power`` (the half-width scaled by (q_level + q_power) / q_level, with the interval's quantiles).
    """
    if interval not in INTERVALS:
        raise ValueError(f"interval must be one of {INTERVALS}, got {interval!r}")
    d = d[np.isfinite(d.to_numpy(float))] if len(d) else d
    n = len(d)
    nan = {"est": math.nan, "lo": math.nan, "hi": math.nan, "how": interval, "seeds": 0, "units": n,
           "detectable": math.nan}
    if n == 0:
        return nan
    seeds = seed_means(d)
    k = len(seeds)
    z_a, z_b = _stats.norm.ppf(0.5 + level / 2), _stats.norm.ppf(power)
    if interval == "seeds" and k >= 2:
        est = float(seeds.mean())
        se = float(seeds.std(ddof=1)) / math.sqrt(k)
        q_a, q_b = _t(0.5 + level / 2, k - 1), _t(power, k - 1)
        lo, hi = est - q_a * se, est + q_a * se
        return {"est": est, "lo": lo, "hi": hi, "how": f"t over {k} seeds", "seeds": k, "units": n,
                "detectable": (q_a + q_b) * se}
    if interval == "cluster" and k >= 2:
        groups = [d.xs(s, level="seed").to_numpy(float) for s in seeds.index]
        est = float(np.mean([g.mean() for g in groups]))
        rng = np.random.default_rng(seed)
        pick = rng.integers(0, k, (int(n_boot), k))  # the seeds of each draw
        means = np.empty(pick.shape, dtype=float)
        for j, g in enumerate(groups):  # the videos of every slot that drew seed j, resampled within it
            slots = pick == j
            m = int(slots.sum())
            if m:
                means[slots] = g[rng.integers(0, len(g), (m, len(g)))].mean(axis=1)
        draws = means.mean(axis=1)
        lo, hi = (float(x) for x in np.quantile(draws, [(1 - level) / 2, 1 - (1 - level) / 2]))
        return {"est": est, "lo": lo, "hi": hi, "how": f"cluster bootstrap over {k} seeds", "seeds": k, "units": n,
                "detectable": (hi - lo) / 2 * (z_a + z_b) / z_a}
    est, lo, hi = bootstrap_ci(d.to_numpy(float), n_boot=n_boot, seed=seed, level=level)
    how = "units bootstrap" if k >= 2 else "1 model: training noise not covered"
    return {"est": est, "lo": lo, "hi": hi, "how": how, "seeds": k, "units": n,
            "detectable": (hi - lo) / 2 * (z_a + z_b) / z_a if n >= 2 else math.nan}


def variance_components(d: pd.Series) -> dict[str, float]:
    """The variance of paired differences ``d`` (indexed by (video, seed)) split into a seed (trained model) and a
    video-within-seed component: one-way random-effects ANOVA with seeds as groups (method of moments, the seed
    component clipped at 0). Units of ``d`` squared. Frames enter through the video component (a video's value is
    the mean of its frames). Returns ``{"seed", "video", "seeds", "videos"}`` (videos: the mean count per seed)."""
    if not len(d):
        return {"seed": math.nan, "video": math.nan, "seeds": 0, "videos": 0.0}
    groups = [g.to_numpy(float) for _, g in d.groupby(level="seed")]
    k = len(groups)
    sizes = np.array([len(g) for g in groups], dtype=float)
    m = float(sizes.mean())
    within = float(sum(((g - g.mean()) ** 2).sum() for g in groups) / max(1.0, sizes.sum() - k)) \
        if sizes.sum() > k else math.nan
    if k < 2:
        return {"seed": math.nan, "video": within, "seeds": k, "videos": m}
    between = float(np.var([g.mean() for g in groups], ddof=1))  # the variance of the seed means
    seed_var = max(0.0, between - (within / m if np.isfinite(within) else 0.0))
    return {"seed": seed_var, "video": within, "seeds": k, "videos": m}


def detectable_effect(var_seed: float, var_video: float, *, n_seeds: int, n_videos: int, level: float = LEVEL,
                      power: float = POWER) -> float:
    """The smallest mean paired difference that the seed-level t interval detects at ``level`` with probability
    ``power``, for a design of ``n_seeds`` trained models x ``n_videos`` videos each, given the variance components
    of :func:`variance_components` (same units as the difference). More seeds shrink both terms; more videos only
    the video term, so when the seed component dominates, seeds buy resolution and videos do not."""
    if n_seeds < 2:
        return math.inf
    se = math.sqrt(var_seed / n_seeds + var_video / (n_seeds * n_videos))
    return (_t(0.5 + level / 2, n_seeds - 1) + _t(power, n_seeds - 1)) * se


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
            n_boot: int = N_BOOT, interval: str = INTERVAL, floor: float | None = None,
            floor_rule: str = FLOOR_RULE, floor_text: str = "", level: float | None = None) -> dict[str, Any]:
    """Paired comparison "a lower than b": the mean of a - b over the shared units, its interval and verdict.

    ``interval``: :func:`paired_interval` (default: over the seeds, the trained models). ``floor``: the noise floor
    (units of a - b; None: none). ``floor_rule`` ``"band"``: holds / fails only when the whole interval lies beyond
    ``-floor`` / ``+floor``; ``"effect"``: when the interval excludes 0 **and** |a - b| exceeds the floor.
    ``floor_text``: what the floor is made of, for the text (e.g. "null 12.3, rerun 21.0"). Returns ``{"a", "b",
    "diff", "lo", "hi", "rel", "n", "seeds", "how", "floor", "detectable", "rule", "verdict", "text"}``; ``rel`` =
    diff / mean(b) (a fraction), or diff / ``level`` when given (e.g. a difference of two drops relative to the
    control's RMSE); ``rule`` = which rule decided (``"interval"``, or ``"noise floor"`` when the interval
    excluded 0 and the floor made it a tie).
    """
    if floor_rule not in FLOOR_RULES:
        raise ValueError(f"floor_rule must be one of {FLOOR_RULES}, got {floor_rule!r}")
    shared = a.index.intersection(b.index) if len(a) and len(b) else []
    d = (a.loc[shared] - b.loc[shared]) if len(shared) else pd.Series(dtype=float)
    iv = paired_interval(d, interval=interval, n_boot=n_boot)
    est, lo, hi = iv["est"], iv["lo"], iv["hi"]
    base = float(b.loc[shared].mean()) if len(shared) else math.nan
    if level is not None:
        base = float(level)
    rel = est / base if base and np.isfinite(base) else math.nan
    verdict = verdict_of(lo, hi) if len(d) >= 2 else NA
    rule = "interval"
    fl = float(floor) if floor is not None and np.isfinite(floor) else None
    if fl is not None and verdict in (HOLDS, FAILS):
        inside = (hi >= -fl if verdict == HOLDS else lo <= fl) if floor_rule == "band" else abs(est) <= fl
        if inside:
            verdict, rule = TIE, "noise floor"
    detectable = iv["detectable"]
    if fl is not None and np.isfinite(detectable):
        # band: the interval must clear the floor, so the detectable effect grows by it; effect: at least the floor
        detectable = detectable + fl if floor_rule == "band" else max(detectable, fl)
    seeds = iv["seeds"]
    if len(d):
        text = (f"{name_a} - {name_b} = {est:+.1f} [{lo:+.1f}, {hi:+.1f}] ({rel * 100:+.2f} %; {len(d)} {unit}s x "
                f"seeds, {seeds} seed{'s' if seeds != 1 else ''}, {iv['how']}"
                + (f"; noise floor {fl:.1f}" + (f" ({floor_text})" if floor_text else "") if fl is not None else "")
                + f"): {verdict}")
        if rule == "noise floor":
            text += (" (the interval excludes 0 but reaches into the noise band)" if floor_rule == "band"
                     else " (the interval excludes 0, the effect is within the noise floor)")
        if verdict == TIE and np.isfinite(detectable):
            pct = f", {detectable / base * 100:.2f} %" if base and np.isfinite(base) else ""
            text += f" (detectable: |diff| >= {detectable:.1f}{pct})"
    else:
        text = f"{name_a} vs {name_b}: {NA}"
    return {"a": name_a, "b": name_b, "diff": est, "lo": lo, "hi": hi, "rel": rel, "n": int(len(d)), "seeds": seeds,
            "how": iv["how"], "floor": fl, "detectable": detectable, "rule": rule, "verdict": verdict, "text": text}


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
