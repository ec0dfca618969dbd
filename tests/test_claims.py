"""The statistics that decide the claims (metacomp_lite.claims): each piece against a hand computation."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from metacomp_lite import claims as C


def test_bootstrap_ci_is_the_percentile_interval_of_resampled_means():
    v = np.array([3.0, -1.0, 4.0, 1.0, -5.0, 9.0])
    est, lo, hi = C.bootstrap_ci(v, n_boot=500, seed=7)
    rng = np.random.default_rng(7)
    idx = rng.integers(0, len(v), (500, len(v)))
    draws = v[idx].mean(axis=1)
    assert est == pytest.approx(v.mean())
    assert (lo, hi) == pytest.approx(tuple(np.quantile(draws, [0.025, 0.975])))
    # a statistic given as a function: the same draws, through the function
    est2, lo2, hi2 = C.bootstrap_ci(v, lambda x: float(np.mean(x)), n_boot=500, seed=7)
    assert (est2, lo2, hi2) == pytest.approx((est, lo, hi))
    assert C.bootstrap_ci(np.array([2.5])) == (2.5, 2.5, 2.5)
    assert all(math.isnan(x) for x in C.bootstrap_ci(np.array([])))


def test_verdicts_and_their_combination():
    assert C.verdict_of(-3.0, -0.1) == "holds" and C.verdict_of(0.2, 4.0) == "fails"
    assert C.verdict_of(-1.0, 1.0) == "tie" and C.verdict_of(math.nan, 1.0) == "n/a"
    assert C.combine(["holds", "holds"]) == "holds"
    assert C.combine(["holds", "tie"]) == "tie"
    assert C.combine(["tie", "fails", "n/a"]) == "fails"
    assert C.combine(["holds", "n/a"]) == "n/a" and C.combine([]) == "n/a"
    assert C.counts([{"verdict": "holds"}, {"verdict": "tie"}, {"verdict": "tie"}]) == {
        "holds": 1, "fails": 0, "tie": 2, "n/a": 0}


def _rows(values: dict[int, dict[str, float]]) -> pd.DataFrame:
    return pd.DataFrame([{"seed": s, "rmse": float(np.mean(list(v.values()))), "condition": "",
                          "per_video": json.dumps({k: {"rmse": x} for k, x in v.items()})}
                         for s, v in values.items()])


def test_units_are_videos_by_seed_and_comparisons_are_paired():
    a = C.unit_values(_rows({0: {"v0": 10.0, "v1": 20.0}, 1: {"v0": 12.0, "v1": 22.0}}), "rmse")
    b = C.unit_values(_rows({0: {"v0": 11.0, "v1": 21.0}, 1: {"v0": 13.0, "v1": 23.0}, 2: {"v0": 1.0}}), "rmse")
    assert list(a.index) == [("v0", 0), ("v1", 0), ("v0", 1), ("v1", 1)]
    res = C.compare(a, b, name_a="A", name_b="B")
    # paired on the 4 shared units (seed 2 of b has no partner): a - b = -1 on each, a point CI below 0
    assert res["n"] == 4 and res["diff"] == pytest.approx(-1.0)
    assert (res["lo"], res["hi"]) == pytest.approx((-1.0, -1.0)) and res["verdict"] == "holds"
    assert res["rel"] == pytest.approx(-1.0 / 17.0)  # relative to the mean of b on the shared units
    # the same means, unpaired noise: the video effect (10 mm) dominates, pairing removes it
    c = C.unit_values(_rows({0: {"v0": 10.0, "v1": 22.0}, 1: {"v0": 12.0, "v1": 20.0}}), "rmse")
    tie = C.compare(c, b, name_a="C", name_b="B")
    assert tie["verdict"] == "tie" and tie["lo"] < 0 < tie["hi"]
    assert C.compare(a, pd.Series(dtype=float), name_a="A", name_b="none")["verdict"] == "n/a"
    # a row without per-video values counts as one unit per seed
    flat = C.unit_values(pd.DataFrame([{"seed": 0, "rmse": 5.0, "per_video": ""}]), "rmse")
    assert list(flat.items()) == [(("all", 0), 5.0)]


def test_compare_statistic_resamples_units_for_both_rows():
    A = pd.DataFrame({0: [1.0, 2.0, 3.0, 4.0]}, index=list("abcd"))
    B = pd.DataFrame({0: [1.0, 5.0, 9.0, 13.0]}, index=list("abcd"))
    res = C.compare_statistic(A, B, lambda v: float(np.mean(np.std(v, axis=0, ddof=1))), name_a="A", name_b="B",
                              what="std", n_boot=300)
    assert res["diff"] == pytest.approx(np.std([1, 2, 3, 4], ddof=1) - np.std([1, 5, 9, 13], ddof=1))
    # B is A stretched 4x: on every resample with >= 2 distinct units std(A) < std(B); all-equal draws give 0
    assert res["hi"] <= 0.0 and res["lo"] < 0.0
