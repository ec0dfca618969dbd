"""The statistics that decide the claims (metacomp_lite.reporting.statistics): each piece against a hand computation."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from metacomp_lite.reporting import statistics as C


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


def _synthetic_differences(rng, *, seeds: int, videos: int, sd_seed: float, sd_video: float, mean: float = 0.0):
    """Paired differences of a synthetic store: every seed (trained model) carries a shared offset, every video of
    it its own noise; indexed by (video, seed) as the claims' units."""
    off = rng.normal(0.0, sd_seed, seeds)
    vals = {(f"v{v}", s): mean + off[s] + rng.normal(0.0, sd_video) for s in range(seeds) for v in range(videos)}
    d = pd.Series(vals, dtype=float)
    d.index = pd.MultiIndex.from_tuples(list(d.index), names=["video", "seed"])
    return d


def test_the_seed_interval_covers_what_a_rerun_changes_and_the_unit_bootstrap_does_not():
    # Table I's design: 3 seeds x 4 videos; the training noise (shared by a seed's videos) dominates, as measured
    # by a rerun on another CPU. The true mean difference is 0: coverage = how often the interval contains it.
    rng = np.random.default_rng(11)
    reps = 400
    cover = {"units": 0, "seeds": 0, "cluster": 0}
    for _ in range(reps):
        d = _synthetic_differences(rng, seeds=3, videos=4, sd_seed=5.0, sd_video=2.0)
        for how in cover:
            iv = C.paired_interval(d, interval=how, n_boot=400)
            cover[how] += iv["lo"] <= 0.0 <= iv["hi"]
    rate = {k: v / reps for k, v in cover.items()}
    assert rate["units"] < 0.75, rate  # twelve "independent" units: far below 95 %
    assert 0.91 <= rate["seeds"] <= 0.99, rate  # the t interval over the three models: near 95 %
    assert rate["cluster"] < rate["seeds"], rate  # three clusters are too few for a percentile bootstrap


def test_the_seed_interval_is_the_t_interval_of_the_per_seed_means():
    d = _synthetic_differences(np.random.default_rng(3), seeds=4, videos=3, sd_seed=2.0, sd_video=1.0, mean=1.0)
    m = d.groupby(level="seed").mean().to_numpy()
    iv = C.paired_interval(d)
    half = 3.182446305284263 * m.std(ddof=1) / 2.0  # t_{0.975, 3} (tables), 4 seeds
    assert iv["est"] == pytest.approx(m.mean()) and iv["seeds"] == 4 and iv["how"] == "t over 4 seeds"
    assert (iv["lo"], iv["hi"]) == pytest.approx((m.mean() - half, m.mean() + half))
    one = d.xs(0, level="seed", drop_level=False)
    assert C.paired_interval(one)["how"] == "1 model: training noise not covered"
    with pytest.raises(ValueError, match="interval must be one of"):
        C.paired_interval(d, interval="videos")


def test_variance_components_recover_the_seed_and_video_variances():
    rng = np.random.default_rng(5)
    d = _synthetic_differences(rng, seeds=400, videos=6, sd_seed=3.0, sd_video=2.0)
    vc = C.variance_components(d)
    assert vc["seeds"] == 400 and vc["videos"] == 6
    assert vc["seed"] == pytest.approx(9.0, rel=0.15) and vc["video"] == pytest.approx(4.0, rel=0.1)
    # hand computation on a 2 x 2 design: seed means 1 and 3, within-seed deviations +-1
    hand = pd.Series({("a", 0): 0.0, ("b", 0): 2.0, ("a", 1): 2.0, ("b", 1): 4.0})
    hand.index = pd.MultiIndex.from_tuples(list(hand.index), names=["video", "seed"])
    vc = C.variance_components(hand)
    assert vc["video"] == pytest.approx(2.0)  # (1 + 1 + 1 + 1) / (4 - 2)
    assert vc["seed"] == pytest.approx(2.0 - 2.0 / 2)  # var of the seed means minus within / videos


def test_detectable_effect_prefers_seeds_when_training_noise_dominates():
    kw = dict(var_seed=25.0, var_video=4.0)
    base = C.detectable_effect(n_seeds=3, n_videos=4, **kw)
    assert C.detectable_effect(n_seeds=6, n_videos=4, **kw) < C.detectable_effect(n_seeds=3, n_videos=8, **kw) < base
    assert C.detectable_effect(n_seeds=1, n_videos=100, **kw) == math.inf
    # the formula by hand: (t_.975,2 + t_.8,2) * sqrt(25/3 + 4/12)
    assert base == pytest.approx((4.302652729911275 + 1.0606601717798212) * math.sqrt(25 / 3 + 4 / 12))


def test_the_noise_floor_turns_an_effect_it_contains_into_a_tie():
    idx = pd.MultiIndex.from_tuples([(f"v{v}", s) for s in range(3) for v in range(2)], names=["video", "seed"])
    b = pd.Series(100.0, index=idx)
    a = b - pd.Series([2.0, 2.1, 1.9, 2.0, 2.05, 1.95], index=idx)  # 2 mm lower on every unit, tightly
    assert C.compare(a, b, name_a="A", name_b="B")["verdict"] == "holds"
    res = C.compare(a, b, name_a="A", name_b="B", floor=3.0)
    assert res["verdict"] == "tie" and res["rule"] == "noise floor" and "noise band" in res["text"]
    assert res["detectable"] >= 3.0 and "detectable" in res["text"]
    old = C.compare(a, b, name_a="A", name_b="B", floor=3.0, floor_rule="effect")
    assert old["verdict"] == "tie" and "within the noise floor" in old["text"]
    assert C.compare(a, b, name_a="A", name_b="B", floor=1.0)["verdict"] == "holds"
    assert C.compare(b, a, name_a="B", name_b="A", floor=1.0)["verdict"] == "fails"
