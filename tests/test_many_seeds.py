"""Notebook 11's study (Table I's question at many seeds) and the main job's store without its extra seeds."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from metacomp_lite.reporting import many_seeds as M
from metacomp_lite.reporting import paper_numbers as P
from metacomp_lite.reporting import paper_tables as T
from metacomp_lite.reporting import statistics as C
from metacomp_lite.study.result_store import main_job_store

LABELS = {"L_f": ("lf", False, ""), "L_f+OA": ("lf", True, ""), "BML": ("bml", False, ""), "BML+OA": ("bml", True, ""),
          "DML": ("dml", False, ""), "DML+OA": ("dml", True, ""), "L_f-NULL": ("lf", False, "null"),
          "L_f-NULL+OA": ("lf", True, "null")}
VIDEOS = ("v0", "v1", "v2", "v3")


def _row(label: str, seed: int, per_video: dict[str, float]) -> dict:
    method, oa, _ = LABELS[label]
    rmse = float(np.mean(list(per_video.values())))
    return {"key": f"{label}-{seed}", "profile": "quick", "label": label, "method": method, "use_coarse": True,
            "oa": oa, "source": "vkitti2", "train_density": 0.05, "target": "kitti", "test_density": math.nan,
            "condition": "", "seed": seed, "mae": rmse / 3, "rmse": rmse, "imae": rmse / 600, "irmse": rmse / 300,
            "n_videos": len(per_video), "n_frames": 80, "skipped": 0,
            "per_video": json.dumps({v: {"rmse": x, "mae": x / 3, "imae": x / 600, "irmse": x / 300}
                                     for v, x in per_video.items()}),
            "frames_csv": "store/frames/x.csv", "run_dir": "runs/x", "seconds": 1.0, "fps": math.nan}


def _store(effects: dict[str, float], *, seeds: int, sd_seed: float = 20.0, sd_video: float = 5.0,
           level: float = 2800.0, seed: int = 0) -> pd.DataFrame:
    """Every label at ``seeds`` seeds: level + a per-seed model offset (shared by a model's X and X+OA) + the label's
    effect (mm) + video noise; the null row is L_f's model plus noise far below the seed's."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(seeds):
        model = {m: rng.normal(0, sd_seed) for m in ("lf", "bml", "dml")}
        model["null"] = model["lf"] + rng.normal(0, 0.5)
        for label, (method, _, variant) in LABELS.items():
            off = model["null" if variant else method]
            rows.append(_row(label, s, {v: level + off + effects.get(label, 0.0) + rng.normal(0, sd_video)
                                        for v in VIDEOS}))
    return pd.DataFrame(rows)


def test_the_difference_and_its_interval_are_the_t_interval_of_the_per_seed_paired_means():
    store = _store({"DML+OA": -30.0, "L_f+OA": -10.0}, seeds=6)
    frame = M.many_seeds_frame(store, list(range(6))).set_index("comparison")
    per_video = {lab: {(r.seed, v): x["rmse"] for r in store[store.label == lab].itertuples()
                       for v, x in json.loads(r.per_video).items()} for lab in ("DML+OA", "L_f+OA")}
    d = pd.Series({k: per_video["DML+OA"][k] - per_video["L_f+OA"][k] for k in per_video["DML+OA"]})
    seed_means = d.groupby(level=0).mean()
    se = seed_means.std(ddof=1) / math.sqrt(6)
    half = stats.t.ppf(0.975, 5) * se
    got = frame.loc["DML+OA - L_f+OA"]
    assert got["diff"] == pytest.approx(seed_means.mean())
    assert (got["lo"], got["hi"]) == (pytest.approx(seed_means.mean() - half), pytest.approx(seed_means.mean() + half))
    assert got["seeds"] == 6
    # the null row's interval makes the floor of a comparison of two models (no rerun measurement given)
    null = frame.loc["L_f-NULL+OA - L_f+OA"]
    assert got["floor"] == pytest.approx(max(abs(null["lo"]), abs(null["hi"])))
    # within one model (L_f against L_f+OA) the null floor does not apply, and no rerun floor was given
    assert math.isnan(frame.loc["L_f+OA - L_f", "floor"])


def test_the_drops_compare_what_oa_removes_from_each_model():
    store = _store({"L_f+OA": -10.0, "BML+OA": -40.0}, seeds=5, sd_video=0.1)
    frame = M.many_seeds_frame(store, list(range(5))).set_index("comparison")
    # drop L_f - drop BML = 10 - 40 = -30 mm: BML gains more from OA, as claim 2 asks
    assert frame.loc["drop L_f - drop BML", "diff"] == pytest.approx(-30.0, abs=0.5)
    assert frame.loc["drop L_f - drop BML", "verdict"] == C.HOLDS
    paper = P.TABLE_1
    expect = ((paper["L_f"]["rmse"] - paper["L_f+OA"]["rmse"]) - (paper["BML"]["rmse"] - paper["BML+OA"]["rmse"])) \
        / paper["L_f+OA"]["rmse"]
    assert frame.loc["drop L_f - drop BML", "paper_rel"] == pytest.approx(expect)


def test_the_paper_effect_is_excluded_only_when_the_widened_interval_misses_it():
    paper_rel = (P.TABLE_1["DML+OA"]["rmse"] - P.TABLE_1["L_f+OA"]["rmse"]) / P.TABLE_1["L_f+OA"]["rmse"]
    none = M.many_seeds_frame(_store({}, seeds=12, sd_seed=5.0), list(range(12))).set_index("comparison")
    assert none.loc["DML+OA - L_f+OA", "paper_rel"] == pytest.approx(paper_rel)
    assert none.loc["DML+OA - L_f+OA", "paper_excluded"] is True  # no effect, a tight interval: -3.9 % is ruled out
    row = none.loc["DML+OA - L_f+OA"]
    fl = row["floor"]
    level = row["diff"] / row["rel"]
    assert row["bound_rel"] == pytest.approx(max(abs(row["lo"] - fl), abs(row["hi"] + fl)) / level)
    assert row["bound_rel"] < abs(paper_rel)  # what is ruled out includes the paper's effect
    same = M.many_seeds_frame(_store({"DML+OA": paper_rel * 2800.0}, seeds=12, sd_seed=5.0),
                              list(range(12))).set_index("comparison")
    assert same.loc["DML+OA - L_f+OA", "paper_excluded"] is False  # the paper's effect itself
    assert same.loc["DML+OA - L_f+OA", "verdict"] == C.HOLDS


def test_the_running_frame_repeats_each_comparison_on_the_first_k_seeds():
    store = _store({"BML+OA": -5.0}, seeds=8)
    running = M.running_frame(store, list(range(8)))
    assert sorted(running["k"].unique()) == list(range(3, 9))  # from the main job's 3 seeds on
    assert sorted(M.running_frame(store, [0, 1])["k"].unique()) == [2]  # never fewer than 2, never more than given
    at5 = running[(running["k"] == 5)].set_index("comparison")
    direct = M.many_seeds_frame(store, list(range(5))).set_index("comparison")
    pd.testing.assert_series_equal(at5["diff"], direct["diff"])
    assert (running.groupby("k")["seeds"].max() == running.groupby("k")["k"].first()).all()


def test_seeds_needed_is_the_first_design_whose_detectable_effect_reaches_the_target():
    store = _store({}, seeds=10, sd_seed=30.0, sd_video=10.0)
    units = M.unit_rows(store, list(range(10)))
    out = M.seeds_needed(units, "DML+OA", "L_f+OA", target_rel=0.01, floor=4.0, seeds_now=10)
    n = out["seeds"]
    assert n is not None and n > 2

    def detectable(k):
        return C.detectable_effect(out["var_seed"], out["var_video"], n_seeds=k, n_videos=4) + 4.0 * math.sqrt(10 / k)
    assert detectable(n) <= out["target"] < detectable(n - 1)


def test_the_main_job_store_drops_the_studys_extra_seeds_and_table_one_ignores_them():
    store = _store({"DML+OA": -30.0}, seeds=6)
    ctx = SimpleNamespace(seeds=[0, 1, 2], grid_seeds=[0])
    main = main_job_store(ctx, store)
    assert sorted(main["seed"].unique()) == [0, 1, 2]
    only = store[store["seed"] < 3]
    a = T.table_supplementary(main).numeric
    b = T.table_supplementary(only).numeric
    pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True))
    assert not T.table_supplementary(store).numeric.reset_index(drop=True).equals(b.reset_index(drop=True))


def test_the_rerun_floor_widens_the_band_and_the_null_floor_verdict_is_kept_beside_it():
    store = _store({"DML+OA": -12.0}, seeds=10, sd_seed=3.0, sd_video=1.0)
    seeds = list(range(10))
    plain = M.many_seeds_frame(store, seeds).set_index("comparison").loc["DML+OA - L_f+OA"]
    assert plain["verdict"] == C.HOLDS and plain["verdict_null_floor"] == C.HOLDS
    # a rerun measurement in which two models move by 2 % of their RMSE per seed: floor 1.96 x 2 % x 2800 / sqrt(10)
    noise = {"table_s1": {"RMSE": {"pair_between:model": 0.02, "pair_same:model": 0.01, "model": 0.015}}}
    wide = M.many_seeds_frame(store, seeds, rerun_noise=noise).set_index("comparison").loc["DML+OA - L_f+OA"]
    level = (store[store.label == "DML+OA"]["rmse"].mean() + store[store.label == "L_f+OA"]["rmse"].mean()) / 2
    assert wide["floor"] == pytest.approx(1.959964 * 0.02 * level / math.sqrt(10), rel=1e-4)
    assert wide["verdict"] == C.TIE and wide["verdict_null_floor"] == C.HOLDS


def test_the_meta_budget_decides_with_the_larger_of_the_null_and_the_rerun_floor_and_reports_both():
    from metacomp_lite.reporting import meta_budget as B
    from metacomp_lite.reporting.paper_claims import RERUN_Z

    store = _store({"BML+OA": 8.0, "DML+OA": 60.0}, seeds=3, sd_seed=0.0, sd_video=1.0)
    # the 100 % points are the same models' cells under the variant's label, 8 and 60 mm above the control
    extra = store[store.label.isin(["BML+OA", "DML+OA"])].copy()
    extra["label"] = extra["label"].str.replace("+OA", "-100%+OA", regex=False)
    extra["key"] = extra["key"] + "-100"
    store = pd.concat([store, extra], ignore_index=True)
    shares = {"": 0.4, "share100": 1.0}
    plain = B.meta_budget_frame(store, shares).set_index("label")
    null = M.many_seeds_frame(store, [0, 1, 2]).set_index("comparison").loc["L_f-NULL+OA - L_f+OA"]
    null_floor = max(abs(null["lo"]), abs(null["hi"]))
    assert plain["floor"].to_numpy() == pytest.approx([null_floor] * 4)  # no measurement: the null floor alone
    assert (plain["verdict"] == plain["verdict_null_floor"]).all() and (plain["verdict"] == "fails").all()
    rn = {"table_s1": {"RMSE": {"pair_between:model": 0.004, "pair_same:model": 0.002, "model": 0.003}}}
    got = B.meta_budget_frame(store, shares, rerun_noise=rn).set_index("label")
    for label in ("BML+OA", "DML-100%+OA"):
        level = (store[store.label == label].rmse.mean() + store[store.label == "L_f+OA"].rmse.mean()) / 2
        rerun = RERUN_Z * 0.004 * level / math.sqrt(3)  # one pair of two trained models, at 3 seeds
        assert rerun > null_floor and got.loc[label, "floor"] == pytest.approx(rerun)
        assert got.loc[label, "null_floor"] == pytest.approx(null_floor) and "rerun" in got.loc[label, "floor_text"]
    # 8 mm clears the null floor (~2 mm), not the ~13 mm rerun floor; 60 mm clears both
    assert got.loc["BML+OA", "verdict"] == "tie" and got.loc["BML+OA", "verdict_null_floor"] == "fails"
    assert got.loc["DML-100%+OA", "verdict"] == got.loc["DML-100%+OA", "verdict_null_floor"] == "fails"
    fig = B.plot_meta_budget(got.reset_index())
    assert "null and rerun" in fig.axes[0].get_legend_handles_labels()[1][0]


def test_the_store_file_script_decides_as_the_in_memory_store_and_names_missing_seeds(tmp_path):
    """scripts/many_seeds_from_store.py reads a committed store file (a gzipped results.csv) and writes the table that
    notebook 11's calls give on the same rows in memory: the file's round trip (keys, per-video JSON, NaN densities)
    changes no difference, interval or verdict. Asking for seeds the file does not hold is refused, naming it."""
    import importlib.util  # noqa: PLC0415

    from metacomp_lite import experiments as X  # noqa: PLC0415

    spec = importlib.util.spec_from_file_location("many_seeds_from_store",
                                                  X.REPO_ROOT / "scripts" / "many_seeds_from_store.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    store = _store({"DML+OA": -30.0, "BML": 25.0}, seeds=6, sd_seed=3.0, sd_video=1.0)
    store.to_csv(tmp_path / "store.csv.gz", index=False)
    assert mod.main([str(tmp_path / "store.csv.gz"), "--seeds", "6", "--rerun-noise", "none",
                     "--figures", str(tmp_path / "out")]) == 0
    written = pd.read_csv(tmp_path / "out" / "table_many_seeds.csv")
    direct = M.many_seeds_frame(store, list(range(6)))
    assert list(written["comparison"]) == list(direct["comparison"])
    assert list(written["verdict"]) == list(direct["verdict"])
    for col in ("diff", "lo", "hi", "detectable"):
        np.testing.assert_allclose(written[col].to_numpy(float), direct[col].to_numpy(float), rtol=1e-12)
    assert written.set_index("comparison").loc["DML+OA - L_f+OA", "verdict"] == "holds"
    with pytest.raises(SystemExit, match=r"store\.csv\.gz: no rows of seed\(s\) \[6, 7\]"):
        mod.main([str(tmp_path / "store.csv.gz"), "--seeds", "8", "--rerun-noise", "none",
                  "--figures", str(tmp_path / "out8")])
