"""Supplementary table S2 (the online-adaptation rules): its cells in the grid, its table, figure and claim, from a
hand-made result store."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from metacomp_lite import experiments as X
from metacomp_lite.reporting import paper_figures as figures
from metacomp_lite.reporting import report_writer as R
from metacomp_lite.study import result_store as ST

from test_report import COLUMNS, claim, row, table1_rows

RULES = {"norm": 1460.0, "decoder": 1480.0, "mad": 1500.0, "k3": 1395.0}


def rule_row(model: str, rule: str, rmse: float, *, fps: float = 5.0, target: str = "kitti") -> dict:
    r = row(f"{model}+OA", rmse, target=target)
    label = f"{model}+OA {rule}"
    return {**r, "label": label, "key": f"{label}-{target}", "fps": fps}


def s2_store(rules: dict[str, float], *, dml_oa: float = 1400.0, target: str = "kitti") -> pd.DataFrame:
    rows = [{**r, "fps": 8.0} for r in table1_rows({"DML+OA": dml_oa}, target=target)]
    rows += [rule_row("L_f", k, v, fps=4.0 + i, target=target) for i, (k, v) in enumerate(rules.items())]
    rows += [rule_row("DML", "norm", 1420.0, target=target)]
    return pd.DataFrame(rows, columns=COLUMNS + ["fps"])


# ------------------------------------------------------------------------------------------------ the grid

def test_a_rule_cell_resolves_the_rules_settings_and_its_own_key(tmp_path):
    ctx = X.context("smoke", tmp_path / "out")
    plain = X.cell_spec(ctx, method="lf", oa=True)
    for name, rule in ctx.profile["online_rules"].items():
        cell = X.cell_spec(ctx, method="dml", oa=True, rule=name)
        assert cell["mode"] == (rule["mode"] or "dml")
        assert cell["online"]["lr"] == rule["lr"]
        assert cell["online"]["steps_per_frame"] == rule.get("steps_per_frame", 1)
        assert cell["online"].get("reset_ratio") == rule.get("reset_ratio")
        assert cell["row"]["label"] == f"DML+OA {name}"
        assert cell["key"] != X.cell_spec(ctx, method="dml", oa=True)["key"]
        assert cell["run"] == X.cell_spec(ctx, method="dml", oa=True)["run"]  # the same model, adapted otherwise
    assert plain["row"]["label"] == "L_f+OA" and "reset_ratio" not in plain["online"]
    with pytest.raises(ValueError, match="oa=True"):
        X.cell_spec(ctx, method="lf", oa=False, rule="norm")
    with pytest.raises(ValueError, match="unknown online rule"):
        X.cell_spec(ctx, method="lf", oa=True, rule="nope")


def test_the_rule_cells_are_every_rule_on_both_models_beside_their_own_rows(tmp_path):
    ctx = X.context("quick", tmp_path / "out")
    cells = X.cells_rules(ctx)
    s2 = ctx.profile["table_s2"]
    n_rules = len(ctx.profile["online_rules"])
    assert len(cells) == s2["n_seeds"] * len(s2["targets"]) * len(s2["methods"]) * (2 + n_rules)
    assert {c["seed"] for c in cells} == set(ctx.seeds[: s2["n_seeds"]])
    labels = {X.cell_spec(ctx, **c)["row"]["label"] for c in cells}
    assert {"L_f", "L_f+OA", "DML", "DML+OA", "L_f+OA norm", "DML+OA mad"} <= labels
    # the rows without a rule are Table I's cells: the same keys, read back from the store
    t1 = {X.cell_spec(ctx, **c)["key"] for c in X.cells_table_1(ctx, references=False)}
    plain = {X.cell_spec(ctx, **c)["key"] for c in cells if not c["rule"]}
    assert plain <= t1


def test_a_store_without_the_fps_column_reads_and_writes(tmp_path):
    ctx = X.context("smoke", tmp_path / "out")
    ctx.store_path.parent.mkdir(parents=True)
    old = pd.DataFrame([row("L_f", 1500.0)], columns=COLUMNS).assign(profile="smoke")
    old.to_csv(ctx.store_path, index=False)
    back = ST.read_store(ctx)
    assert "fps" in back.columns and back["fps"].isna().all()
    ST.write_store(ctx, old)  # a frame without the column
    assert list(pd.read_csv(ctx.store_path).columns) == ST.STORE_COLUMNS


# ------------------------------------------------------------------------------------------------ the table

def test_table_s2_rows_speeds_and_paired_differences():
    t = R.table_rules(s2_store(RULES))
    rows = list(dict.fromkeys(t.numeric["row"]))
    assert rows == ["L_f", "L_f+OA", "L_f+OA norm", "L_f+OA decoder", "L_f+OA mad", "L_f+OA k3", "DML", "DML+OA",
                    "DML+OA norm"]
    assert t.value("L_f+OA norm", "RMSE") == RULES["norm"]
    assert t.value("L_f+OA decoder", "frames/s") == 5.0 and t.value("L_f+OA", "frames/s") == 8.0
    disp = t.display.set_index("Method")
    col = "RMSE - L_f+OA [95 % CI]"
    # the hand-made cells differ on every (video, seed) unit by the same amount: the CI is that amount, decided
    assert disp.loc["L_f+OA norm", col].startswith(f"{RULES['norm'] - 1490.0:+.1f}")
    assert disp.loc["L_f+OA norm", col].endswith("(holds)")
    assert disp.loc["L_f+OA mad", col].endswith("(fails)")
    assert disp.loc["L_f+OA", col] == "" and disp.loc["L_f", col] == ""
    assert "L_f+OA k3 - L_f+OA" in t.summary


def test_table_s2_is_built_for_both_targets_and_without_rule_cells():
    tables = R.build_tables(s2_store(RULES))
    assert tables["table_s2"].value("L_f+OA k3", "RMSE") == RULES["k3"]
    assert math.isnan(tables["table_s2_real"].value("L_f+OA k3", "RMSE"))  # no real-frame cells in this store
    empty = R.table_rules(pd.DataFrame([row("L_f", 1500.0)], columns=COLUMNS))  # an old store: no fps, no rules
    assert list(dict.fromkeys(empty.numeric["row"])) == ["L_f", "L_f+OA", "DML", "DML+OA"]
    assert math.isnan(empty.value("L_f", "frames/s"))


@pytest.mark.parametrize(("k3", "dml_oa", "verdict"), [(1395.0, 1400.0, "fails"), (1450.0, 1400.0, "holds"),
                                                       (1450.0, 1460.0, "fails")])
def test_claim_8_dml_oa_against_every_simpler_rule(k3, dml_oa, verdict):
    claims = R.claims(s2_store({**RULES, "k3": k3}, dml_oa=dml_oa), real=False)
    c = claim(claims, "8")
    assert c["verdict"] == verdict
    assert c["paper_holds"] is None  # not a claim of the paper: no paper numbers
    assert "L_f+OA k3" in c["evidence"]


def test_figure_s2_draws_one_point_per_rule_and_the_reference_lines():
    t = R.table_rules(s2_store(RULES))
    fig = figures.figure_rules(t)
    ax = fig.axes[0]
    assert len(ax.collections) == len(RULES) + 1  # the L_f rules and DML+OA norm
    assert len(ax.lines) == 4  # L_f, L_f+OA, DML, DML+OA as horizontal lines
    assert ax.get_xlabel().startswith("frames per second")
