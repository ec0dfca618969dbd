"""Tables, (*) marks and claims built from a hand-made result store; the paper's transcribed numbers."""

from __future__ import annotations

import json
import math
import re
import statistics
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from metacomp_lite.reporting import paper_numbers as P
from metacomp_lite.reporting import report_writer as R

# the store's columns (metacomp_lite.experiments.STORE_COLUMNS), written out so this test does not import the
# training stack
COLUMNS = ["key", "label", "method", "use_coarse", "oa", "source", "train_density", "target", "test_density",
           "condition", "seed", "mae", "rmse", "imae", "irmse", "n_videos", "n_frames", "skipped", "per_video",
           "frames_csv", "run_dir", "seconds"]
#: per-video offsets of every hand-made cell (mean 0, so the cell's value is the mean over its videos); the same for
#: every row, so paired differences are the differences of the cells' values on every (video, seed) unit
VIDEO_OFFSETS = {"v0": 30.0, "v1": -10.0, "v2": 5.0, "v3": -25.0}
PAPER_TEX = Path("/work/shared/reference/metacomp_paper.tex")


def _parse(label: str) -> tuple[str, bool, bool]:
    oa = label.endswith("+OA")
    base = label[:-3] if oa else label
    coarse = not base.endswith("(-)")
    name = base.replace("(-)", "")
    return {"L_f": "lf", "BML": "bml", "DML": "dml"}[name], coarse, oa


def row(label: str, rmse: float, *, seed: int = 0, source: str = "vkitti2", train_density: float = 0.05,
        target: str = "kitti", test_density: float = math.nan, condition: str = "", mae: float | None = None,
        irmse: float | None = None, imae: float | None = None, per_video: dict | None = None) -> dict:
    method, coarse, oa = _parse(label)
    vals = {"mae": rmse / 3 if mae is None else mae, "rmse": rmse,
            "imae": rmse / 600 if imae is None else imae, "irmse": rmse / 300 if irmse is None else irmse}
    if per_video is None:
        per_video = {v: {m: x * (1 + off / 1e4) for m, x in vals.items()} for v, off in VIDEO_OFFSETS.items()}
    return {"key": f"{label}-{seed}-{source}-{target}-{train_density}-{test_density}-{condition}", "label": label,
            "method": method, "use_coarse": coarse, "oa": oa, "source": source,
            "train_density": train_density if source == "vkitti2" else math.nan, "target": target,
            "test_density": test_density, "condition": condition, "seed": seed,
            "mae": rmse / 3 if mae is None else mae, "rmse": rmse,
            "imae": rmse / 600 if imae is None else imae, "irmse": rmse / 300 if irmse is None else irmse,
            "n_videos": len(per_video), "n_frames": 80, "skipped": 0, "per_video": json.dumps(per_video),
            "frames_csv": "store/frames/x.csv", "run_dir": "runs/x", "seconds": 1.0}


# Table I RMSE of a store where every Table I claim holds (drops: L_f(-) 100, BML(-) 250, L_f 10, BML 25)
T1 = {"L_f(-)": 3000.0, "L_f(-)+OA": 2900.0, "BML(-)": 3050.0, "BML(-)+OA": 2800.0, "L_f": 1500.0,
      "L_f+OA": 1490.0, "BML": 1505.0, "BML+OA": 1480.0, "DML": 1470.0}
DML_OA_SEEDS = (1390.0, 1410.0)


def table1_rows(overrides: dict[str, float] | None = None, target: str = "kitti") -> list[dict]:
    vals = {**T1, **(overrides or {})}
    rows = [row(lab, v, target=target) for lab, v in vals.items() if lab != "DML+OA"]
    if "DML+OA" in (overrides or {}):
        rows.append(row("DML+OA", overrides["DML+OA"], target=target))
    else:
        rows += [row("DML+OA", v, seed=s, target=target) for s, v in enumerate(DML_OA_SEEDS)]
    return rows


def store(rows: list[dict]) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=COLUMNS)


def claim(claim_list: list[dict], cid: str) -> dict:
    return next(c for c in claim_list if c["id"] == cid)


# ============================================================================ Table I

def test_table_1_numbers_land_in_their_cells_with_seed_statistics():
    t = R.table_1(store(table1_rows()))
    # a 1-seed cell: its value, no std; the 2-seed cell: mean and ddof=1 std by hand
    assert t.value("L_f+OA", "RMSE") == 1490.0
    assert t.value("L_f+OA", "RMSE", which="n_seeds") == 1 and math.isnan(t.value("L_f+OA", "RMSE", which="std"))
    assert t.value("DML+OA", "RMSE") == pytest.approx(statistics.mean(DML_OA_SEEDS))
    assert t.value("DML+OA", "RMSE", which="std") == pytest.approx(statistics.stdev(DML_OA_SEEDS))
    assert t.value("DML+OA", "MAE") == pytest.approx(statistics.mean(DML_OA_SEEDS) / 3)
    assert t.value("BML", "iRMSE") == pytest.approx(1505.0 / 300)
    # the paper's number sits beside ours
    assert t.value("BML(-)", "MAE", which="paper") == P.TABLE_1["BML(-)"]["mae"]
    disp = t.display.set_index("Method")
    assert disp.loc["(j) DML+OA", "RMSE ours"] == f"1400.00 ± {statistics.stdev(DML_OA_SEEDS):.2f}"
    assert disp.loc["(j) DML+OA", "RMSE paper"] == "1346.64"
    assert disp.loc["(e) L_f", "iMAE ours"] == f"{1500 / 600:.2f}"
    assert "1 seed" in t.caption or "1–2 seeds" in t.caption


def test_selection_ignores_other_cells_and_missing_cells_show_a_dash():
    rows = table1_rows()
    rows = [r for r in rows if r["label"] != "BML(-)"]
    # cells of other tables must not leak in: other train density, explicit test density, other target
    rows += [row("BML(-)", 1.0, train_density=0.01), row("BML(-)", 2.0, test_density=0.05),
             row("L_f", 9999.0, target="kitti_real")]
    t = R.table_1(store(rows))
    disp = t.display.set_index("Method")
    assert disp.loc["(c) BML(-)", "RMSE ours"] == R.MISSING
    assert math.isnan(t.value("BML(-)", "RMSE"))
    assert disp.loc["(c) BML(-)", "RMSE paper"] == "3501.03"  # the paper column never depends on the store
    assert t.value("L_f", "RMSE") == 1500.0
    real = R.table_1(store(rows), target="kitti_real")
    assert real.name == "table_1_real" and real.value("L_f", "RMSE") == 9999.0
    assert math.isnan(real.value("L_f+OA", "RMSE"))
    assert "full KITTI validation set" in real.caption


def test_csv_round_trip_of_the_store_gives_the_same_tables(tmp_path):
    df = store(table1_rows() + [row("L_f", 1234.0, source="kitti", target="vkitti2", condition="fog",
                                    test_density=0.05)])
    path = tmp_path / "results.csv"
    df.to_csv(path, index=False)
    back = pd.read_csv(path)  # condition "" -> NaN, booleans may come back as strings
    assert back["condition"].isna().any()
    for a, b in ((R.table_1(df), R.table_1(back)), (R.table_5(df), R.table_5(back))):
        pd.testing.assert_frame_equal(a.numeric, b.numeric)


def test_duplicate_cell_and_seed_keeps_the_last_row():
    rows = table1_rows() + [row("L_f", 1111.0)]  # the same cell and seed again: a redone evaluation
    t = R.table_1(store(rows))
    assert t.value("L_f", "RMSE") == 1111.0 and t.value("L_f", "RMSE", which="n_seeds") == 1


def test_store_without_a_required_column_is_a_clear_error():
    with pytest.raises(ValueError, match="rmse"):
        R.table_1(store(table1_rows()).drop(columns=["rmse"]))


# ============================================================================ (*) marks

def test_star_is_set_exactly_when_oa_is_not_better():
    rows = table1_rows({"L_f+OA": 1500.0})  # equal: "no improvement" -> (*)
    t = R.table_1(store(rows))
    num = t.numeric.set_index(["row", "column"])
    assert bool(num.loc[("L_f+OA", "RMSE"), "star"])
    assert not bool(num.loc[("BML+OA", "RMSE"), "star"])  # 1480 < 1505
    assert not bool(num.loc[("L_f", "RMSE"), "star"])  # never on a no-OA row
    assert t.display.set_index("Method").loc["(f) L_f+OA", "RMSE ours"] == "1500.00*"
    # every star of the table equals the rule recomputed from the numeric columns
    oa = t.numeric[t.numeric["row"].str.endswith("+OA")]
    for r in oa.itertuples(index=False):
        base = t.value(r.row[:-3], r.column)
        assert r.star == (not (r.mean < base))


def test_table_3_star_uses_no_oa_cells_the_table_does_not_show_and_native_fallback():
    rows = [
        row("L_f", 2000.0, train_density=0.01, test_density=0.01),
        row("L_f+OA", 2010.0, train_density=0.01, test_density=0.01),  # worse -> (*)
        row("BML", 1900.0, train_density=0.01, test_density=0.01),  # not a Table III row
        row("BML+OA", 1950.0, train_density=0.01, test_density=0.01),  # worse than BML -> (*)
        row("DML+OA", 1800.0, train_density=0.01, test_density=0.01),  # no DML in store -> no (*)
        # 5 % test column: only native-density rows for L_f (fallback), explicit and native rows for DML+OA
        row("L_f", 1500.0, train_density=0.05),
        row("DML+OA", 1300.0, train_density=0.05, test_density=0.05),
        row("DML+OA", 9999.0, train_density=0.05),
        # like with like: native-only BML vs explicit BML+OA is no comparison; native L_f+OA vs native L_f is
        row("BML", 1000.0, train_density=0.05),
        row("BML+OA", 1850.0, train_density=0.05, test_density=0.05),
        row("L_f+OA", 1600.0, train_density=0.05),
    ]
    t = R.table_3(store(rows))
    star = {(r.group, r.row, r.column): r.star for r in t.numeric.itertuples(index=False)}
    assert star[("1%", "L_f+OA", "1%")] and star[("1%", "BML+OA", "1%")]
    assert not star[("1%", "DML+OA", "1%")]
    assert not star[("5%", "BML+OA", "5%")] and star[("5%", "L_f+OA", "5%")]
    assert t.value("L_f", "5%", "5%") == 1500.0  # native rows stand in for a missing explicit 5 %
    assert t.value("DML+OA", "5%", "5%") == 1300.0  # the explicit 5 % rows win over native ones
    assert math.isnan(R.table_3(store(rows), native_as=None).value("L_f", "5%", "5%"))
    # the paper's own (*) is carried over as printed
    assert t.display.iloc[1]["1% paper"] == "1919.99*"
    assert t.value("DML+OA", "2.5%", "10%", which="paper") == P.TABLE_3[0.10]["DML+OA"][0.025]


def test_table_4_columns_are_training_densities():
    rows = [row("L_f(-)", 5000.0 + 100 * i, train_density=d, test_density=0.05)
            for i, d in enumerate(P.TRAIN_DENSITIES)]
    rows.append(row("L_f(-)+OA", 5200.0, train_density=0.025, test_density=0.05))  # 5100 -> 5200: (*)
    t = R.table_4(store(rows))
    assert [t.value("L_f(-)", f"{d * 100:g}%") for d in P.TRAIN_DENSITIES] == [5000.0, 5100.0, 5200.0, 5300.0]
    assert t.display.set_index("Method").loc["L_f(-)+OA", "2.5% ours"] == "5200.00*"
    assert t.display.set_index("Method").loc["BML(-)+OA", "1% paper"] == "14134.00*"


# ============================================================================ Table V

def _table5_rows() -> tuple[list[dict], dict[str, list[list[float]]]]:
    """Table V cells: DML+OA lowest and least spread across conditions (two seeds), the others one seed."""
    pattern = np.array([1.0, -1.0, 2.0, -2.0, 0.5, -0.5])
    level = {"L_f": (5300.0, 20.0), "L_f+OA": (5200.0, 30.0), "BML+OA": (5100.0, 40.0), "DML+OA": (5000.0, 3.0)}
    vals = {lab: {c: m + s * p for c, p in zip(P.CONDITIONS, pattern)} for lab, (m, s) in level.items()}
    rows = [row(lab, v, source="kitti", target="vkitti2", condition=c, test_density=0.05)
            for lab, d in vals.items() for c, v in d.items()]
    seed1 = {c: vals["DML+OA"][c] + 2.0 * (k % 3) for k, c in enumerate(P.CONDITIONS)}
    rows += [row("DML+OA", v, seed=1, source="kitti", target="vkitti2", condition=c, test_density=0.05)
             for c, v in seed1.items()]
    by_seed = {lab: [[d[c] for c in P.CONDITIONS]] for lab, d in vals.items()}
    by_seed["DML+OA"].append([seed1[c] for c in P.CONDITIONS])
    return rows, by_seed


def test_table_5_mean_and_std_match_hand_computation():
    rows, by_seed = _table5_rows()
    t = R.table_5(store(rows))
    # one seed: mean and sample std (ddof=1, the paper's convention) across the six conditions
    one = by_seed["L_f+OA"][0]
    assert t.value("L_f+OA", R.MEAN_COL) == pytest.approx(statistics.mean(one))
    assert t.value("L_f+OA", R.STD_COL) == pytest.approx(statistics.stdev(one))
    # two seeds: per-seed statistics, then their mean (and std over seeds)
    s0, s1 = by_seed["DML+OA"]
    stds = [statistics.stdev(s0), statistics.stdev(s1)]
    assert t.value("DML+OA", R.STD_COL) == pytest.approx(statistics.mean(stds))
    assert t.value("DML+OA", R.STD_COL, which="std") == pytest.approx(statistics.stdev(stds))
    assert t.value("DML+OA", R.MEAN_COL) == pytest.approx(statistics.mean([statistics.mean(s0),
                                                                          statistics.mean(s1)]))
    assert t.value("DML+OA", "Fog") == pytest.approx(statistics.mean([s0[1], s1[1]]))
    # a seed lacking a condition does not enter Mean / Std, and a row with no complete seed shows a dash
    rows2 = [r for r in rows if not (r["label"] == "BML+OA" and r["condition"] == "rain")]
    t2 = R.table_5(store(rows2))
    assert math.isnan(t2.value("BML+OA", R.MEAN_COL))
    assert t2.display.set_index("Method").loc["BML+OA", "Rain ours"] == R.MISSING
    assert t2.display.set_index("Method").loc["BML+OA", f"{R.MEAN_COL} ours"] == R.MISSING


# ============================================================================ claims

def _revideo(r: dict) -> dict:
    """``r`` with its per-video values rebuilt from its (changed) cell values and VIDEO_OFFSETS."""
    pv = {v: {m: r[m] * (1 + off / 1e4) for m in ("mae", "rmse", "imae", "irmse")} for v, off in VIDEO_OFFSETS.items()}
    return {**r, "per_video": json.dumps(pv)}


def _full_store_rows() -> list[dict]:
    rows = table1_rows() + table1_rows(target="kitti_real")
    void = {"L_f": 9000.0, "L_f+OA": 3000.0, "BML": 3500.0, "BML+OA": 1600.0, "DML": 1500.0, "DML+OA": 1400.0}
    rows += [row(lab, v, source="void") for lab, v in void.items()]
    for tr in P.TRAIN_DENSITIES:
        for te in P.TEST_DENSITIES:
            for k, lab in enumerate(P.TABLE_3_ROWS):
                rows.append(row(lab, 2000.0 - 50 * k - 1000 * te, train_density=tr, test_density=te))
    t5, _ = _table5_rows()
    return rows + t5


def test_claims_hold_on_a_consistent_store_and_flip_when_one_number_changes():
    base = _full_store_rows()
    ok = {c["id"]: c["holds"] for c in R.claims(store(base))}
    assert all(ok[k] is True for k in ("1", "2", "3", "4", "4b", "5", "5b", "6", "7", "7b", "1r", "4r"))

    def changed(pred, **new) -> pd.DataFrame:
        return store([(_revideo({**r, **new}) if pred(r) else r) for r in base])

    def t1(label):  # the Table I cell (kitti-like target) of a label
        return lambda r: (r["label"] == label and r["target"] == "kitti" and r["source"] == "vkitti2"
                          and math.isnan(r["test_density"]))

    # (1) one OA pair no longer improves (only on the kitti-like Table I, not on the real one)
    c = R.claims(changed(t1("BML+OA"), rmse=1506.0))
    assert claim(c, "1")["holds"] is False and claim(c, "1r")["holds"] is True
    assert claim(c, "1")["verdict"] == "fails"
    assert "BML+OA - BML = +1.0 [+1.0, +1.0]" in claim(c, "1")["evidence"]  # the same on every unit: a point CI
    # (2) BML gains less from OA than L_f: BML+OA 1500 (drop 5 < 10)
    c = R.claims(changed(t1("BML+OA"), rmse=1500.0))
    assert claim(c, "2")["holds"] is False and claim(c, "1")["holds"] is True
    # (3) CoarseNet does not help L_f(-) anymore
    c = R.claims(changed(t1("L_f(-)"), rmse=1400.0))
    assert claim(c, "3")["holds"] is False
    # (4)/(4b) a single metric of one row beats DML+OA: 4 keeps holding (RMSE), 4b fails
    c = R.claims(changed(t1("BML"), irmse=0.1))
    assert claim(c, "4")["holds"] is True and claim(c, "4b")["holds"] is False
    assert "iRMSE: lower than 8/9; higher than BML" in claim(c, "4b")["evidence"]
    # (5) Table II
    c = R.claims(changed(lambda r: r["label"] == "DML" and r["source"] == "void", rmse=1300.0))
    assert claim(c, "5")["holds"] is False and claim(c, "5b")["holds"] is False
    # (6) one density cell
    c = R.claims(changed(lambda r: r["label"] == "L_f" and r["train_density"] == 0.025
                         and r["test_density"] == 0.01, rmse=10.0))
    assert claim(c, "6")["holds"] is False and "2.5% / 1%: lower than 2/3; higher than L_f" in claim(c, "6")["evidence"]
    # (7) DML+OA varies a lot across conditions on the seed the other rows share -> its std exceeds the others'
    rows7 = [r for r in base if not (r["label"] == "DML+OA" and r["seed"] == 0 and r["source"] == "kitti")]
    rows7 += [row("DML+OA", 5000.0 + 400.0 * (k % 3), seed=0, source="kitti", target="vkitti2",
                  condition=cond, test_density=0.05) for k, cond in enumerate(P.CONDITIONS)]
    c = R.claims(store(rows7))
    assert claim(c, "7")["holds"] is False


def test_claims_are_unknown_without_cells_and_the_paper_verdicts_are_computed():
    c = R.claims(store([]))
    assert all(x["holds"] is None for x in c)
    paper = {x["id"]: x["paper_holds"] for x in c}
    # the paper's Table I: DML+OA best on RMSE, MAE, iMAE but not iRMSE (BML+OA 4.16, L_f+OA 4.37 < 4.47)
    assert paper["4"] is True and paper["4b"] is False
    assert "iRMSE rank 3/10" in claim(c, "4b")["paper_evidence"]
    for k in ("1", "2", "3", "5", "5b", "6", "7", "7b"):
        assert paper[k] is True, k
    # a partial store: a failing present pair is False even with other pairs missing, else unknown
    partial = store([row("L_f", 1500.0), row("L_f+OA", 1600.0)])
    assert claim(R.claims(partial), "1")["holds"] is False
    partial = store([row("L_f", 1500.0), row("L_f+OA", 1400.0)])
    assert claim(R.claims(partial), "1")["holds"] is None and claim(R.claims(partial), "1")["verdict"] == "n/a"


def test_a_lead_inside_the_noise_of_videos_and_seeds_is_a_tie():
    """DML+OA 12 mm below BML+OA on the shared seed (1400 vs 1402 over its two seeds), but above it on some videos: the CI contains 0, claim 4 is a tie (a
    strict rank of the means would call it a win)."""
    base = _full_store_rows()
    noisy = {"v0": 25.0, "v1": -20.0, "v2": 18.0, "v3": -23.0}

    def with_videos(r, offsets):
        pv = {v: {m: r[m] + off * (r[m] / r["rmse"]) for m in ("mae", "rmse", "imae", "irmse")}
              for v, off in offsets.items()}
        return {**r, "per_video": json.dumps(pv)}

    rows = []
    for r in base:
        if (r["target"] == "kitti" and r["source"] == "vkitti2" and math.isnan(r["test_density"])
                and r["seed"] == 0):
            if r["label"] == "DML+OA":
                r = with_videos(r, noisy)
            elif r["label"] == "BML+OA":
                r = with_videos({**r, "rmse": r["rmse"] - 1480.0 + 1402.0}, {v: 0.0 for v in noisy})
        rows.append(r)
    c = R.claims(store(rows))
    assert claim(c, "4")["verdict"] == "tie"
    assert claim(c, "4")["holds"] is None
    assert "lower than 8/9; tie with BML+OA" in claim(c, "4")["evidence"]
    assert claim(c, "4")["means"].startswith("DML+OA RMSE rank 1/10")  # the strict rank of the means: a "win"


def test_write_tables_writes_every_format(tmp_path):
    res = R.write_tables(store(_full_store_rows()), tmp_path)
    names = ["table_1", "table_1_real", "table_2", "table_3", "table_4", "table_5"]
    for n in names:
        for ext in ("csv", "md", "tex"):
            assert (tmp_path / f"{n}.{ext}").stat().st_size > 0
    assert {p.name for p in res["files"]} >= {"claims.csv", "claims.md"}
    tex = (tmp_path / "table_1.tex").read_text()
    assert r"\pm" in tex and r"L\_f" in tex and "±" not in tex
    back = pd.read_csv(tmp_path / "table_3.csv")
    assert len(back) == 4 * 4 * 3 and set(back["column"]) == {"1%", "2.5%", "5%"}
    md = (tmp_path / "table_2.md").read_text()
    assert "| DML+OA" in md and "1376.50" in md
    cl = pd.read_csv(tmp_path / "claims.csv")
    assert list(cl["id"].astype(str))[:2] == ["1", "2"] and set(cl["ours"]) <= {"holds", "fails",
                                                                                 "n/a (not enough cells)"}


# ============================================================================ the paper's numbers

def test_paper_table_5_mean_and_std_columns_follow_from_the_conditions_with_ddof_1():
    for r in P.TABLE_5_ROWS:
        v = [P.TABLE_5[r][c] for c in P.CONDITIONS]
        assert abs(statistics.mean(v) - P.TABLE_5_MEAN[r]) <= 0.0051
        assert abs(statistics.stdev(v) - P.TABLE_5_STD[r]) <= 0.0051  # sample std = ddof 1
    # the population std does not reproduce the printed column
    assert max(abs(statistics.pstdev([P.TABLE_5[r][c] for c in P.CONDITIONS]) - P.TABLE_5_STD[r])
               for r in P.TABLE_5_ROWS) > 0.4
    assert P.TABLE_5_STD_DDOF == 1


def test_paper_tables_repeat_each_other_where_the_text_says_so():
    # Table III's 5 %/5 % cells are Table I's (e), (f), (j); Table IV's 5 % column is Table I's (a)-(d)
    for lab in ("L_f", "L_f+OA", "DML+OA"):
        assert P.TABLE_3[0.05][lab][0.05] == P.TABLE_1[lab]["rmse"]
    for lab in P.TABLE_4_ROWS:
        assert P.TABLE_4[lab][0.05] == P.TABLE_1[lab]["rmse"]


def test_paper_stars_equal_the_rule_applied_to_the_paper_numbers():
    stars3 = {(tr, "L_f+OA", te) for tr in P.TRAIN_DENSITIES for te in P.TEST_DENSITIES
              if not P.TABLE_3[tr]["L_f+OA"][te] < P.TABLE_3[tr]["L_f"][te]}
    assert stars3 == P.TABLE_3_STARS
    stars4 = {(lab, tr) for lab in ("L_f(-)+OA", "BML(-)+OA") for tr in P.TRAIN_DENSITIES
              if not P.TABLE_4[lab][tr] < P.TABLE_4[lab[:-3]][tr]}
    assert stars4 == P.TABLE_4_STARS


@pytest.mark.skipif(not PAPER_TEX.exists(), reason="paper text not available")
def test_transcription_matches_the_paper_text():
    tex = PAPER_TEX.read_text()
    lines = tex[tex.index(r"\subsection{Adaptation performance}"):].splitlines()
    printed = [[float(x) for x in re.findall(r"(\d+\.\d+)(?!\d|\\%)", ln)] for ln in lines if "&" in ln]
    printed = [p for p in printed if p]
    ours = [[P.TABLE_1[r][m] for m in P.METRICS] for r in P.TABLE_1_ROWS]
    ours += [[P.TABLE_2[r][m] for m in P.METRICS] for r in P.TABLE_2_ROWS]
    ours += [[P.TABLE_3[tr][r][te] for te in P.TEST_DENSITIES] for tr in P.TRAIN_DENSITIES for r in P.TABLE_3_ROWS]
    ours += [[P.TABLE_4[r][tr] for tr in P.TRAIN_DENSITIES] for r in P.TABLE_4_ROWS]
    ours += [[P.TABLE_5[r][c] for c in P.CONDITIONS] + [P.TABLE_5_MEAN[r], P.TABLE_5_STD[r]] for r in P.TABLE_5_ROWS]
    assert printed == ours
    assert P.frame(3).shape == (16, 3) and P.frame(5).shape == (4, 8)


def test_a_lead_within_the_noise_floor_of_the_null_row_is_a_tie():
    """Three seeds; DML+OA 2 mm below BML+OA (and 6 below DML) on every unit, point intervals below 0: claim 4 holds.
    Add the noise-floor control (L_f-NULL+OA: L_f continued with a 1e-7 weight jitter) whose per-seed differences
    to L_f+OA are +3, -3, +1.5 mm: its t interval over the seeds admits 8.3 mm, and claim 4 becomes a tie decided by
    the noise floor. Comparisons within one model (X+OA against X) keep no floor."""
    from scipy import stats
    from metacomp_lite.reporting import paper_tables as TB
    from metacomp_lite.reporting.paper_claims import noise_floors

    rows = [row(lab, v, seed=s) for s in range(3) for lab, v in {**T1, "DML": 1484.0, "DML+OA": 1478.0}.items()]
    c = R.claims(store(rows), real=False)
    assert claim(c, "4")["verdict"] == "holds" and "noise floor" not in claim(c, "4")["evidence"]
    null = []
    for s, off in enumerate((3.0, -3.0, 1.5)):
        r = row("L_f+OA", 1490.0 + off, seed=s)
        null.append({**r, "label": TB.NULL_ROW, "key": r["key"] + "-null"})
    c = R.claims(store(rows + null), real=False)
    d = np.array([3.0, -3.0, 1.5])
    half = stats.t.ppf(0.975, 2) * d.std(ddof=1) / np.sqrt(3)
    floor = max(abs(d.mean() - half), abs(d.mean() + half))
    nf = noise_floors(TB.build_tables(store(rows + null), real=False))["RMSE"]
    assert nf["floor"] == pytest.approx(floor) and nf["rel"] == pytest.approx(floor / 1490.0)
    assert claim(c, "4")["verdict"] == "tie"
    assert "noise band" in claim(c, "4")["evidence"]
    assert f"noise floor {floor / 1490.0 * 1480.0:.1f}" in claim(c, "4")["evidence"]  # scaled to BML+OA's level
    # claim 1 pairs X with X+OA (one model): no floor, the OA gains of 10 mm and more still hold
    assert claim(c, "1")["verdict"] == "holds" and "noise floor" not in claim(c, "1")["evidence"]


def test_the_noise_floor_and_the_power_of_the_design_are_written_beside_the_claims(tmp_path):
    from metacomp_lite.reporting import paper_tables as TB

    rows = [row(lab, v, seed=s) for s in range(3) for lab, v in {**T1, "DML+OA": 1460.0}.items()]
    for s, off in enumerate((3.0, -3.0, 1.5)):
        r = row("L_f+OA", 1490.0 + off, seed=s)
        rows.append({**r, "label": TB.NULL_ROW, "key": r["key"] + "-null"})
        r = row("L_f+OA", 1480.0 - s, seed=s)  # BML+OA of the supplementary table: 10, 11, 12 mm below
        rows.append({**r, "label": "BML+OA", "method": "bml", "key": r["key"] + "-bml"})
    st = store(rows)
    R.write_tables(st, tmp_path)
    assert "Noise floors (the null row against the control)" in (tmp_path / "claims.md").read_text()
    power = pd.read_csv(tmp_path / "power.csv")
    null = power.set_index("comparison").loc[f"{TB.NULL_ROW} - L_f+OA"]
    # every video of a seed carries (almost: the videos' values differ by <= 0.3 %) the same offset here: the
    # variance is between the models
    assert null["sd_seed"] == pytest.approx(np.std([3.0, -3.0, 1.5], ddof=1), rel=1e-2)
    assert null["sd_video"] < 0.01
    assert null["detectable 8x4 (mm)"] < null["detectable 3x8 (mm)"]  # seeds buy resolution, videos do not
    readme = R.write_readme(tmp_path, TB.build_tables(st, real=False), R.claims(st, real=False), {}).read_text()
    assert "**Noise floor**" in readme and "**Power**" in readme and "detectable 3x4 (%)" in readme


def test_the_rerun_check_counts_changed_verdicts_and_cell_moves():
    from metacomp_lite.reporting.rerun_verdicts import _as_floor_noise, compare_runs

    base = _full_store_rows()
    same = compare_runs(store(base), store(base))
    assert same["summary"]["changed"] == 0 and (same["cells"]["rel"] == 0).all()
    assert same["summary"]["claims"] == len(R.claims(store(base)))
    moved = [(_revideo({**r, "rmse": 1506.0}) if (r["label"] == "BML+OA" and r["target"] == "kitti"
                                                  and r["source"] == "vkitti2" and math.isnan(r["test_density"]))
              else r) for r in base]
    res = compare_runs(store(base), store(moved))
    assert "1" in res["summary"]["changed_ids"]  # BML+OA no longer improves on BML: claim 1 fails
    cell = res["cells"].set_index(["table", "row", "column"]).loc[("table_1", "BML+OA", "RMSE")]
    assert cell["rel"] == pytest.approx(1506.0 / 1480.0 - 1)
    assert res["summary"]["rmse_moves"]["table_1"]["max"] == pytest.approx(1506.0 / 1480.0 - 1)
    # a partial rerun (no Table II rows in b): Table II's claims are not compared, not counted as changed
    partial = [r for r in base if r["source"] != "void"]
    part = compare_runs(store(base), store(partial))
    assert {"5", "5b"} <= set(part["summary"]["not_compared_ids"])
    assert not {"5", "5b"} & set(part["summary"]["changed_ids"])
    assert part["summary"]["compared"] == part["summary"]["claims"] - len(part["summary"]["not_compared_ids"])
    # a held-out floor: the pair's own measurement decides as the in-sample floor does; a floor of 50 % of every
    # model's value (another pair's, say) makes claim 1's moved comparison a tie in both runs: no change
    own = compare_runs(store(base), store(moved), holdout_noise=_as_floor_noise(res["noise"]))
    assert (own["verdicts"]["changed_holdout"] == own["verdicts"]["changed_rerun"]).all()
    assert own["summary"]["changed_ids_holdout"] == res["summary"]["changed_ids_rerun"]
    wide = {"table_1": {m: {"model": 0.5, "no_coarse": 0.5} for m in ("RMSE", "MAE", "iRMSE", "iMAE")}}
    held = compare_runs(store(base), store(moved), holdout_noise=wide)
    v = held["verdicts"].set_index("id")
    assert v.loc["1", "a_holdout"] == "tie" and v.loc["1", "b_holdout"] == "tie"
    assert "1" not in held["summary"]["changed_ids_holdout"] and "changed_holdout" not in res["summary"]


def test_a_verdict_that_changed_in_the_rerun_check_is_called_a_tie(tmp_path):
    """The rerun check's verdicts.csv names the claims that changed under the rerun floor; rendered beside it, a claim
    that holds (or fails) in this run is called a tie with the reason in its evidence, a tie stays a tie, the other
    claims keep their verdicts, and the claims' head lists them."""
    from metacomp_lite.reporting.rerun_verdicts import compare_runs, read_unstable

    base = _full_store_rows()
    moved = [(_revideo({**r, "rmse": 1506.0}) if (r["label"] == "BML+OA" and r["target"] == "kitti"
                                                  and r["source"] == "vkitti2" and math.isnan(r["test_density"]))
              else r) for r in base]
    res = compare_runs(store(base), store(moved))
    # this pair's own floor absorbs the move; take the verdicts of a check whose floor did not (the null floor's)
    v = res["verdicts"].copy()
    v["a_rerun"], v["b_rerun"], v["changed_rerun"] = v["a"], v["b"], v["changed"]
    assert "1" in set(v.loc[v["changed_rerun"], "id"])
    v.to_csv(tmp_path / "verdicts.csv", index=False)
    (tmp_path / "rerun_noise.json").write_text("{}")
    unstable = read_unstable(tmp_path)
    assert set(unstable) == set(v.loc[v["changed_rerun"], "id"]) and unstable["1"].startswith("run a: holds")
    assert read_unstable(tmp_path / "rerun_noise.json") == unstable  # the noise file's path finds its neighbour
    assert read_unstable(tmp_path / "absent") == {}
    plain = {c["id"]: c for c in R.claims(store(base))}
    called = {c["id"]: c for c in R.claims(store(base), unstable=unstable)}
    assert plain["1"]["verdict"] == "holds" and called["1"]["verdict"] == "tie"
    assert "changed between the rerun check's two runs" in called["1"]["evidence"]
    assert "this run alone: holds" in called["1"]["evidence"]
    assert all(called[i]["verdict"] == plain[i]["verdict"] for i in plain if i not in unstable)
    out = R.write_tables(store(base), tmp_path / "figs", unstable=unstable)
    assert "Called ties because their verdict changed" in (tmp_path / "figs" / "claims.md").read_text()
    assert {c["id"]: c["verdict"] for c in out["claims"]}["1"] == "tie"
    (tmp_path / "bad.csv").write_text("id,verdict\n1,holds\n")
    with pytest.raises(ValueError, match="bad.csv"):
        read_unstable(tmp_path / "bad.csv")


def test_two_rendered_figure_folders_compare_as_their_stores_do(tmp_path):
    """compare_figures reads only what notebook 09 commits (claims.csv, table_*.csv): its verdict changes and cell
    moves equal compare_runs' on the stores behind them (null floor), and a claim the rerun check called a tie is
    compared on what its run decided alone."""
    from metacomp_lite.reporting.rerun_verdicts import compare_figures, compare_runs

    base = _full_store_rows()
    moved = [(_revideo({**r, "rmse": 1506.0}) if (r["label"] == "BML+OA" and r["target"] == "kitti"
                                                  and r["source"] == "vkitti2" and math.isnan(r["test_density"]))
              else r) for r in base]
    R.write_tables(store(base), tmp_path / "a")
    R.write_tables(store(moved), tmp_path / "b")
    fig = compare_figures(tmp_path / "a", tmp_path / "b")
    runs = compare_runs(store(base), store(moved))
    assert fig["summary"]["changed_ids"] == runs["summary"]["changed_ids"] and "1" in fig["summary"]["changed_ids"]
    assert fig["summary"]["changed_ids_alone"] == fig["summary"]["changed_ids"]  # nothing was called a tie
    key = ["table", "group", "row", "column"]
    cells = fig["cells"].set_index(key)["rel"]
    want = runs["cells"].set_index(key)["rel"]
    assert cells.loc[("table_1", "", "BML+OA", "RMSE")] == pytest.approx(1506.0 / 1480.0 - 1)
    assert set(cells.index) == set(want.index)  # the CSVs hold exactly our cells (no reference rows, no frames/s)
    assert np.allclose(cells.loc[want.index].to_numpy(), want.to_numpy(), rtol=1e-9, atol=1e-12)
    fm, rm = fig["summary"]["rmse_moves"], runs["summary"]["rmse_moves"]
    assert set(fm) == set(rm) and all(fm[t] == pytest.approx(rm[t]) for t in rm)
    # run b rendered with claim 1 called a tie: as rendered a holds, b ties; alone a holds, b fails
    R.write_tables(store(moved), tmp_path / "c", unstable={"1": "run a: holds, run b: fails"})
    called = compare_figures(tmp_path / "a", tmp_path / "c")["verdicts"].set_index("id").loc["1"]
    assert (called["a"], called["b"], called["a_alone"], called["b_alone"]) == ("holds", "tie", "holds", "fails")
    assert bool(called["changed"]) and bool(called["changed_alone"])
    same = compare_figures(tmp_path / "b", tmp_path / "c")["verdicts"].set_index("id").loc["1"]
    assert bool(same["changed"]) and not bool(same["changed_alone"])  # the same numbers: only the call differs
    with pytest.raises(ValueError, match="claims.csv"):
        compare_figures(tmp_path / "a", tmp_path / "absent")
    # its verdicts, written as the script does, name the claims to call ties: those that changed alone
    from metacomp_lite.reporting.rerun_verdicts import read_unstable  # noqa: PLC0415

    res = compare_figures(tmp_path / "a", tmp_path / "c")
    res["verdicts"].to_csv(tmp_path / "verdicts.csv", index=False)
    unstable = read_unstable(tmp_path / "verdicts.csv")
    assert set(unstable) == set(res["summary"]["changed_ids_alone"]) and unstable["1"] == "run a: holds, run b: fails"
    # a folder: its own check and those of its subfolders, united, each reason named by its check
    (tmp_path / "checks" / "other_machine").mkdir(parents=True)
    res["verdicts"].to_csv(tmp_path / "checks" / "other_machine" / "verdicts.csv", index=False)
    own = res["verdicts"].assign(changed_alone=res["verdicts"]["id"] == "1")
    own.to_csv(tmp_path / "checks" / "verdicts.csv", index=False)
    both = read_unstable(tmp_path / "checks")
    assert set(both) == set(unstable)
    assert both["1"] == "run a: holds, run b: fails; other_machine: run a: holds, run b: fails"
    assert all(both[i] == f"other_machine: {unstable[i]}" for i in unstable if i != "1")


def test_the_rerun_check_script_takes_a_committed_store_file_and_figure_folders(tmp_path):
    """scripts/rerun_check.py accepts a store file (a gzipped copy of results.csv, as committed) in place of a results
    folder, and with --figures two paper_figures folders; both write their comparison."""
    import importlib.util  # noqa: PLC0415

    from metacomp_lite import experiments as X  # noqa: PLC0415

    spec = importlib.util.spec_from_file_location("rerun_check", X.REPO_ROOT / "scripts" / "rerun_check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    base = _full_store_rows()
    moved = [({**r, "rmse": r["rmse"] * 1.001} if r["label"] == "L_f" else r) for r in base]
    store(base).to_csv(tmp_path / "a.csv.gz", index=False)
    (tmp_path / "b" / "store").mkdir(parents=True)
    store(moved).to_csv(tmp_path / "b" / "store" / "results.csv", index=False)
    assert mod.main([str(tmp_path / "a.csv.gz"), str(tmp_path / "b"), "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["compared"] == summary["claims"] and (tmp_path / "out" / "rerun_noise.json").exists()
    assert mod.main([str(tmp_path / "absent.csv.gz"), str(tmp_path / "b")]) == 2
    R.write_tables(store(base), tmp_path / "fa")
    R.write_tables(store(moved), tmp_path / "fb")
    assert mod.main(["--figures", str(tmp_path / "fa"), str(tmp_path / "fb"), "--out", str(tmp_path / "fo")]) == 0
    cells = pd.read_csv(tmp_path / "fo" / "cells.csv")
    lf = cells[(cells["table"] == "table_1") & (cells["row"] == "L_f") & (cells["column"] == "RMSE")]
    assert lf["rel"].iloc[0] == pytest.approx(0.001)
    assert mod.main(["--figures", str(tmp_path / "fa"), str(tmp_path / "nothing")]) == 2


def test_the_rerun_noise_is_the_rms_of_each_models_relative_move_per_table_metric_and_family(tmp_path):
    """Three seeds of Table I; in the second run BML+OA moves by -1 / +2 / -3 % on its seeds (every video alike) and
    L_f(-) by +10 % on seed 0: the 'model' family's RMSE noise is the root mean square over every model cell and seed
    of Table I (the fills and CoarseNet maps are reference rows: left out), the '(-)' rows have their own."""
    from metacomp_lite.reporting.rerun_verdicts import read_rerun_noise, rerun_noise, write_rerun_noise
    from metacomp_lite.reporting import paper_tables as TB

    base = [row(lab, v, seed=s) for s in range(3) for lab, v in {**T1, "DML+OA": 1460.0}.items()]
    base.append({**row("L_f", 1600.0), "label": "nearest", "key": "nearest-fill"})
    move = {"BML+OA": {0: -0.01, 1: 0.02, 2: -0.03}, "L_f(-)": {0: 0.10}}
    moved = [_revideo({**r, **{m: r[m] * (1 + move[r["label"]][r["seed"]]) for m in ("rmse", "mae", "imae",
                                                                                       "irmse")}})
             if r["seed"] in move.get(r["label"], {}) else r for r in base]
    noise = rerun_noise(TB.build_tables(store(base), real=False), TB.build_tables(store(moved), real=False))
    t1 = noise["table_1"]["RMSE"]
    n_model = sum(1 for lab in {**T1, "DML+OA": 0} if "(-)" not in lab) * 3
    assert t1["model"]["n"] == n_model
    assert t1["model"]["rms"] == pytest.approx(math.sqrt((0.01 ** 2 + 0.02 ** 2 + 0.03 ** 2) / n_model))
    assert t1["no_coarse"]["rms"] == pytest.approx(math.sqrt(0.1 ** 2 / 12)) and t1["no_coarse"]["max"] == \
        pytest.approx(0.1)
    assert noise["table_1"]["MAE"]["model"]["rms"] == pytest.approx(t1["model"]["rms"])
    # written and read back in the shape the claims read; a folder finds its file; a foreign file is a clear error
    write_rerun_noise(tmp_path / "rerun_noise.json", noise, a="run a", b="run b")
    back = read_rerun_noise(tmp_path)
    assert back["table_1"]["RMSE"]["model"] == pytest.approx(t1["model"]["rms"])
    assert read_rerun_noise(tmp_path / "nothing_here") is None
    (tmp_path / "bad.json").write_text('{"tables": 1}')
    with pytest.raises(ValueError, match="bad.json.*not a rerun-noise measurement"):
        read_rerun_noise(tmp_path / "bad.json")


def test_the_rerun_floor_turns_a_lead_that_a_rerun_can_undo_into_a_tie():
    """DML+OA leads BML+OA by 20 mm on every unit of three seeds (claim 4 holds on the null floor alone). A measured
    rerun noise of 1 % of a model's value gives the floor 1.96 * sqrt((0.01 * 1460)^2 + (0.01 * 1480)^2) / sqrt(3)
    = 23.5 mm: a rerun may move the lead by more than itself, so claim 4 is a tie and its text names the rerun floor;
    at 0.1 % (2.35 mm) it holds again. Claim 1's OA gains (10 mm and more) within one model get the rerun floor too."""
    from metacomp_lite.reporting import paper_tables as TB
    from metacomp_lite.reporting.paper_claims import RERUN_Z, rerun_floor

    rows = [row(lab, v, seed=s) for s in range(3) for lab, v in {**T1, "DML": 1490.0, "DML+OA": 1460.0}.items()]
    st = store(rows)
    assert claim(R.claims(st, real=False), "4")["verdict"] == "holds"
    fam = {m: {"model": 0.01, "no_coarse": 0.05} for m in ("RMSE", "MAE", "iRMSE", "iMAE")}
    tables = TB.build_tables(st, real=False)
    from metacomp_lite.reporting.table_layout import unit_getter
    u = unit_getter(tables["table_1"])
    fl = rerun_floor(fam, "RMSE", {"DML+OA": u("DML+OA", "RMSE"), "BML+OA": u("BML+OA", "RMSE")})
    assert fl == pytest.approx(RERUN_Z * math.hypot(0.01 * 1460.0, 0.01 * 1480.0) / math.sqrt(3))
    c = R.claims(st, real=False, rerun_noise={"table_1": fam})
    assert claim(c, "4")["verdict"] == "tie"
    assert f"noise floor {fl:.1f} (rerun {fl:.1f})" in claim(c, "4")["evidence"]
    assert "noise band" in claim(c, "4")["evidence"]
    small = {m: {"model": 0.001, "no_coarse": 0.005} for m in fam}
    assert claim(R.claims(st, real=False, rerun_noise={"table_1": small}), "4")["verdict"] == "holds"
    # no measurement for this table: the null floor alone (here none), as without rerun_noise
    assert claim(R.claims(st, real=False, rerun_noise={"table_2": fam}), "4")["verdict"] == "holds"


def test_the_rerun_noise_of_a_paired_difference_is_pooled_per_pair_family():
    """BML+OA moves by -1 / +2 / -3 % on its three seeds in the second run, nothing else moves. The difference of
    BML and BML+OA (one model: ``pair_same:model``) then moves by 1480 * m / ((1505 + 1480) / 2) on seed s; the
    three same-model pairs of Table I x three seeds pool to its RMS. Every difference of BML+OA with another model
    moves too (``pair_between:model``), the (-) rows' pairs form their own families, and a measurement stripped of
    the pair families (rows_only) is the rows' own."""
    from metacomp_lite.reporting import paper_tables as TB
    from metacomp_lite.reporting.rerun_verdicts import rerun_noise, rows_only

    vals = {**T1, "DML+OA": 1460.0}
    base = [row(lab, v, seed=s) for s in range(3) for lab, v in vals.items()]
    move = {0: -0.01, 1: 0.02, 2: -0.03}
    moved = [_revideo({**r, **{m: r[m] * (1 + move[r["seed"]]) for m in ("rmse", "mae", "imae", "irmse")}})
             if r["label"] == "BML+OA" else r for r in base]
    noise = rerun_noise(TB.build_tables(store(base), real=False), TB.build_tables(store(moved), real=False))
    t1 = noise["table_1"]["RMSE"]
    same = [1480.0 * m / ((1505.0 + 1480.0) / 2) for m in move.values()]
    assert t1["pair_same:model"]["n"] == 3 * 3
    assert t1["pair_same:model"]["rms"] == pytest.approx(math.sqrt(sum(x * x for x in same) / 9))
    # of the between-models pairs among the rows with CoarseNet, those with BML+OA move (against L_f, L_f+OA, DML,
    # DML+OA); the rest are zeros of the pool
    models = [lab for lab in vals if "(-)" not in lab]
    between = [(a, b) for i, a in enumerate(models) for b in models[i + 1:] if a.split("+")[0] != b.split("+")[0]]
    assert t1["pair_between:model"]["n"] == len(between) * 3
    expect = [1480.0 * m / ((vals[o] + 1480.0) / 2) for o in models if o.split("+")[0] != "BML" for m in move.values()]
    assert t1["pair_between:model"]["rms"] == pytest.approx(math.sqrt(sum(x * x for x in expect)
                                                                       / (len(between) * 3)))
    assert t1["pair_between:no_coarse"]["max"] > 0 and t1["pair_same:no_coarse"]["max"] == 0
    assert set(rows_only(noise)["table_1"]["RMSE"]) == {"model", "no_coarse"}


def test_the_paired_rerun_floor_is_the_pairs_move_and_falls_back_to_the_rows():
    """A within-model difference (DML+OA - DML) gets 1.96 x the same-model pairs' move x their mean level / sqrt(3);
    a difference of two models the between-models move; a difference of two drops both pairs' in quadrature; without
    pair families the rows' formula (the rows taken as independent). A 30 mm OA gain of DML is a tie under the rows'
    floor (1 % per row: 47.7 mm) and holds under a measured same-model move of 0.1 % (3.3 mm)."""
    from metacomp_lite.reporting import paper_tables as TB
    from metacomp_lite.reporting.paper_claims import RERUN_Z, rerun_floor
    from metacomp_lite.reporting.table_layout import unit_getter

    vals = {**T1, "DML": 1490.0, "DML+OA": 1460.0}
    st = store([row(lab, v, seed=s) for s in range(3) for lab, v in vals.items()])
    u = unit_getter(TB.build_tables(st, real=False)["table_1"])
    rows_noise = {"RMSE": {"model": 0.01, "no_coarse": 0.05}}
    paired = {"RMSE": {**rows_noise["RMSE"], "pair_same:model": 0.001, "pair_between:model": 0.02,
                       "pair_same:no_coarse": 0.1, "pair_between:no_coarse": 0.2}}
    z3 = RERUN_Z / math.sqrt(3)

    def fl(noise, *labels):
        return rerun_floor(noise, "RMSE", {lab: u(lab, "RMSE", "") for lab in labels})
    assert fl(paired, "DML+OA", "DML") == pytest.approx(z3 * 0.001 * (1460.0 + 1490.0) / 2)
    assert fl(paired, "DML+OA", "BML+OA") == pytest.approx(z3 * 0.02 * (1460.0 + 1480.0) / 2)
    assert fl(paired, "L_f", "L_f(-)") == pytest.approx(z3 * 0.2 * (1500.0 + 3000.0) / 2)
    assert fl(paired, "L_f", "L_f+OA", "BML", "BML+OA") == pytest.approx(
        z3 * math.hypot(0.001 * (1500.0 + 1490.0) / 2, 0.001 * (1505.0 + 1480.0) / 2))
    assert fl(rows_noise, "DML+OA", "DML") == pytest.approx(z3 * math.hypot(0.01 * 1460.0, 0.01 * 1490.0))
    # a pair family that was not measured: the rows' formula
    assert fl({"RMSE": {**rows_noise["RMSE"], "pair_between:model": 0.02}}, "DML+OA", "DML") == \
        pytest.approx(fl(rows_noise, "DML+OA", "DML"))
    assert claim(R.claims(st, real=False, rerun_noise={"table_1": rows_noise}), "1")["verdict"] == "tie"
    assert claim(R.claims(st, real=False, rerun_noise={"table_1": {"RMSE": {
        "model": 0.01, "no_coarse": 0.0001, "pair_same:model": 0.001, "pair_same:no_coarse": 0.0001}}}),
        "1")["verdict"] == "holds"


def test_the_power_beyond_the_rerun_floor_adds_the_floor_and_counts_the_seeds_for_one_percent(tmp_path):
    """The supplementary table's BML+OA against the control: the band rule's detectable difference is the interval's
    plus 1.96 x the measured move of a difference of two models x the control's level / sqrt(seeds); the seeds for
    1 % are the fewest at which that is <= 1 % (brute force here); a larger move needs more seeds."""
    from metacomp_lite.reporting import paper_tables as TB
    from metacomp_lite.reporting import statistics as S
    from metacomp_lite.reporting.paper_claims import RERUN_Z, power_analysis

    rows = [row(lab, v, seed=s) for s in range(3) for lab, v in {**T1, "DML+OA": 1460.0}.items()]
    for s, off in enumerate((3.0, -3.0, 1.5)):
        r = row("L_f+OA", 1480.0 + off, seed=s)
        rows.append({**r, "label": "BML+OA", "method": "bml", "key": r["key"] + "-bml"})
    tables = TB.build_tables(store(rows), real=False)
    m = 0.005
    p = power_analysis(tables, rerun_noise={"table_s1": {"RMSE": {"pair_between:model": m}}}).set_index("comparison")
    r = p.loc["BML+OA - L_f+OA"]
    assert r["beyond rerun floor 3x4 (%)"] == pytest.approx(r["detectable 3x4 (%)"]
                                                            + RERUN_Z * m * 100 / math.sqrt(3), rel=1e-6)
    from metacomp_lite.reporting.table_layout import unit_getter
    u = unit_getter(tables["table_s1"])
    vc = S.variance_components(u("BML+OA", "RMSE", "") - u("L_f+OA", "RMSE", ""))
    level = float(u("L_f+OA", "RMSE", "").mean())  # the control's level, as power_analysis takes it

    def band(ns):
        return (S.detectable_effect(vc["seed"], vc["video"], n_seeds=ns, n_videos=4)
                + RERUN_Z * m * level / math.sqrt(ns)) / level * 100
    want = next(ns for ns in range(2, 65) if band(ns) <= 1.0)
    assert r["seeds for 1 %"] == want and band(want - 1) > 1.0
    more = power_analysis(tables, rerun_noise={"table_s1": {"RMSE": {"pair_between:model": 2 * m}}})
    assert more.set_index("comparison").loc["BML+OA - L_f+OA", "seeds for 1 %"] > want
    assert "beyond rerun floor 3x4 (%)" not in power_analysis(tables).columns  # no measurement: no such column
