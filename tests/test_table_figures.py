"""The figures of Tables II, III and V (notebooks 06-08): what they draw equals the numbers they are drawn from."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from metacomp_lite.reporting import table_figures as TF
from metacomp_lite.reporting.table_layout import LONG_COLUMNS, MEAN_COL, STD_COL, Table


def _table(records: list[dict]) -> Table:
    base = {c: None for c in LONG_COLUMNS}
    base.update(metric="rmse", paper=math.nan, paper_star=False, std=math.nan, n_seeds=1, star=False,
                no_oa_mean=math.nan, paper_text="", ours="", reference=False, group="")
    numeric = pd.DataFrame([{**base, **r} for r in records], columns=LONG_COLUMNS)
    return Table(name="t", title="T", numeric=numeric, display=numeric, caption="")


def _table_3() -> Table:
    recs = []
    for tr in ("1%", "2.5%", "5%"):
        for te in ("1%", "2.5%", "5%"):
            run = tr != "2.5%" and te != "2.5%"  # the profile ran 1 and 5 % only
            recs.append({"group": tr, "row": "L_f", "column": te, "mean": 1000.0 if run else math.nan})
            recs.append({"group": tr, "row": "L_f+OA", "column": te, "mean": 950.0 if run else math.nan,
                         "no_oa_mean": 1000.0 if run else math.nan})
            recs.append({"group": tr, "row": "DML+OA", "column": te, "mean": 1010.0 if run else math.nan,
                         "no_oa_mean": (1000.0 if (tr, te) != ("5%", "5%") else math.nan) if run else math.nan})
    return _table(recs)


def test_sparsity_gain_is_the_hand_computed_percentage_and_drops_densities_not_run():
    gains = TF.sparsity_gain(_table_3())
    assert list(gains) == ["L_f+OA", "DML+OA"]
    lf, dml = gains["L_f+OA"], gains["DML+OA"]
    assert list(lf.index) == ["1%", "5%"] and list(lf.columns) == ["1%", "5%"]
    assert np.allclose(lf.to_numpy(), 5.0)  # (1000 - 950) / 1000
    assert dml.loc["1%", "1%"] == pytest.approx(-1.0)  # OA made it worse: negative
    assert math.isnan(dml.loc["5%", "5%"])  # its no-OA cell is not in the store: no gain
    fig = TF.figure_sparsity_gain(_table_3())
    assert sorted(t.get_text() for t in fig.axes[0].texts) == ["+5.0"] * 4
    assert sorted(t.get_text() for t in fig.axes[1].texts) == sorted(["-1.0", "-1.0", "-1.0", "—"])


def test_figure_conditions_bars_are_the_spread_column_and_lines_the_conditions():
    conds = ["Clone", "Fog"]
    recs = []
    for row, vals, sd, ref in (("L_f", (10.0, 14.0), 2.8, False), ("L_f+OA", (9.0, 9.5), 0.35, False),
                               ("nearest", (20.0, 20.0), 0.0, True)):
        recs += [{"row": row, "column": c, "mean": v, "reference": ref} for c, v in zip(conds, vals)]
        recs += [{"row": row, "column": MEAN_COL, "mean": sum(vals) / 2, "reference": ref},
                 {"row": row, "column": STD_COL, "mean": sd, "reference": ref}]
    fig = TF.figure_conditions(_table(recs))
    ax, ax_sd = fig.axes[0], fig.axes[1]
    assert [list(line.get_ydata()) for line in ax.lines] == [[10.0, 14.0], [9.0, 9.5], [20.0, 20.0]]
    assert [p.get_height() for p in ax_sd.patches] == pytest.approx([2.8, 0.35])  # the methods' spread, not the fill's


def _frames(video: str, rmse: list[float]) -> pd.DataFrame:
    return pd.DataFrame({"video": video, "index": range(len(rmse)), "rmse": rmse})


def test_figure_domain_gap_draws_running_means_of_the_frames_and_the_references():
    raw = [10.0, 20.0, 30.0, 40.0]
    frames = {"L_f": _frames("v", raw), "L_f+OA": _frames("v", [r - 5 for r in raw])}
    fig = TF.figure_domain_gap(frames, references={"nearest": 25.0}, methods=("L_f",), window=2)
    ax = fig.axes[0]
    ys = [list(line.get_ydata()) for line in ax.lines]
    assert [10.0, 15.0, 25.0, 35.0] in ys  # L_f, running mean of 2 (min_periods=1)
    assert [5.0, 10.0, 20.0, 30.0] in ys  # L_f+OA
    assert [25.0, 25.0] in ys  # the nearest fill's level
    with pytest.raises(ValueError, match="window must be >= 1"):
        TF.figure_domain_gap(frames, methods=("L_f",), window=0)
    with pytest.raises(ValueError, match="no per-frame table"):
        TF.figure_domain_gap({}, methods=("L_f",))
