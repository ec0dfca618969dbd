"""The notebooks: paired text/ipynb in sync and stripped of outputs; all nine run in order at the smoke profile."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jupytext
import numpy as np
import pandas as pd
import pytest

from metacomp_lite.reporting import paper_numbers as P
from metacomp_lite.reproduce import ALL_NOTEBOOKS, NotebookFailed, run_notebook
from metacomp_lite.study.run_specs import NOTEBOOK_DIR
from metacomp_lite.study.profiles import get_profile

PARAMETERS = {"PROFILE": "smoke", "DEVICE": "cpu", "SEED": 0}
#: further parameters of single notebooks at the smoke run (notebook 11: two seeds, the profile's one and one more)
EXTRA_PARAMETERS = {"11_many_seeds": {"N_SEEDS": 2}}
MISSING = "—"  # what the tables print for a cell that is not in the store
METRICS = ("mae", "rmse", "imae", "irmse")


@pytest.mark.parametrize("name", ALL_NOTEBOOKS)
def test_ipynb_matches_its_py_twin_and_has_no_outputs(name):
    text = jupytext.read(NOTEBOOK_DIR / f"{name}.py")
    nb = json.loads((NOTEBOOK_DIR / f"{name}.ipynb").read_text())
    assert [c["cell_type"] for c in nb["cells"]] == [c.cell_type for c in text.cells], "run `make notebooks`"
    for mine, theirs in zip(nb["cells"], text.cells):
        src = "".join(mine["source"]) if isinstance(mine["source"], list) else mine["source"]
        assert src == theirs.source, f"{name}.ipynb is out of date with {name}.py: run `make notebooks`"
        assert not mine.get("outputs"), f"{name}.ipynb is committed with outputs"
    code = [c for c in text.cells if c.cell_type == "code"]
    assert code[0].metadata.get("tags") == ["parameters"], "the first code cell must be tagged `parameters`"
    assert nb["metadata"]["kernelspec"]["name"] == "python3"


def test_parameters_cells_hold_literals_only():
    import ast

    for name in ALL_NOTEBOOKS:
        cell = next(c for c in jupytext.read(NOTEBOOK_DIR / f"{name}.py").cells if c.cell_type == "code")
        for node in ast.parse(cell.source).body:
            assert isinstance(node, ast.Assign), f"{name}: parameters cell may only assign literals"
            ast.literal_eval(node.value)  # raises for anything that is not a literal


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    return {"out": tmp_path_factory.mktemp("reproduce"), "failed": None}


@pytest.mark.notebooks
@pytest.mark.parametrize("name", ALL_NOTEBOOKS)
def test_notebook_runs_at_smoke_profile(smoke_run, name):
    if smoke_run["failed"]:
        pytest.skip(f"an earlier notebook failed: {smoke_run['failed']}")
    out: Path = smoke_run["out"]
    try:
        run_notebook(name, out_dir=out, parameters={**PARAMETERS, "FIGURES_DIR": str(out / "paper_figures"),
                                                    **EXTRA_PARAMETERS.get(name, {})}, timeout=600)
    except NotebookFailed:
        smoke_run["failed"] = name
        raise
    executed = out / "notebooks" / f"{name}.ipynb"
    assert executed.exists()
    if name == "01_data_preparation":
        manifest = json.loads((out / "data" / "manifest.json").read_text())
        assert {"vkitti2", "kitti", "void", "kitti_real"} <= set(manifest)
        for domain in ("vkitti2", "kitti", "void", "kitti_real"):
            seqs = manifest[domain].get("sequences", [])
            assert seqs and all(q["frames"] > 0 and q["height"] > 0 and q["width"] > 0 for q in seqs), domain
        stats = pd.read_csv(out / "outputs" / name / "frame_statistics.csv")
        assert set(stats["domain"]) >= {"vkitti2", "kitti", "void"}
        assert np.isfinite(stats.select_dtypes("number").drop(columns="index", errors="ignore").to_numpy()).all()
    elif name in TRAINED:
        _check_training(out, name)
        if name == "02_baseline_training":  # what DepthNet adds on every target, the gated depth beside it
            gain = pd.read_csv(out / "paper_figures" / "figure_depthnet_gain.csv")
            assert len(gain) == 8 and gain["target"].nunique() == 4
            assert _finite(gain[["final", "coarse", "gated", "nearest", "classical", "gain_pct"]])
            assert (out / "paper_figures" / "figure_depthnet_gain.png").stat().st_size > 0
    elif name in TABLES:
        _check_cells(out, name)
        for table in TABLES[name]:
            _check_table(pd.read_csv(out / "outputs" / name / f"{table}.csv", keep_default_na=False), table)
    elif name == "09_paper_tables_and_figures":
        figs = out / "paper_figures"
        for stem in ("table_1", "table_2", "table_3", "table_4", "table_5"):
            for ext in ("csv", "md", "tex"):
                assert (figs / f"{stem}.{ext}").stat().st_size > 0, f"{stem}.{ext}"
        for stem in ("figure_4", "figure_5", "figure_6", "figure_network", "figure_dml", "figure_online",
                     "figure_depthnet_gain"):
            assert (figs / f"{stem}.png").stat().st_size > 0 and (figs / f"{stem}.pdf").stat().st_size > 0
        readme = (figs / "README.md").read_text()
        assert "table_1" in readme
        for table in ("table_1", "table_1_real", "table_2", "table_3", "table_4", "table_5"):
            _check_table(pd.read_csv(figs / f"{table}.csv", keep_default_na=False), table)
        _check_claims(pd.read_csv(figs / "claims.csv", keep_default_na=False))
    elif name == "10_meta_budget":
        figs = out / "paper_figures"
        curve = pd.read_csv(figs / "figure_meta_budget.csv")
        # BML and DML at each share, from 25 % (smoke: step 3 of 4) over the profile's 50 % to 100 %, all scored
        assert sorted(curve["share"].unique()) == [0.25, 0.5, 1.0]
        assert set(curve["method"]) == {"BML", "DML"} and _finite(curve["diff"])
        assert (figs / "figure_meta_budget.png").stat().st_size > 0
    elif name == "11_many_seeds":
        figs = out / "paper_figures"
        table = pd.read_csv(figs / "table_many_seeds.csv")
        # every comparison at both seeds, scored, with the paper's effect beside it; the null row last
        assert (table["seeds"] == 2).all() and _finite(table["diff"]) and _finite(table["lo"])
        assert table["comparison"].iloc[-1] == "L_f-NULL+OA - L_f+OA"
        assert _finite(table["paper_rel"].iloc[:-1])
        running = pd.read_csv(figs / "figure_many_seeds.csv")
        assert sorted(running["k"].unique()) == [2]
        assert (figs / "figure_many_seeds.png").stat().st_size > 0
        # what DepthNet adds per seed, on both of Table I's targets, at both seeds (the study's gain cells scored)
        gain = pd.read_csv(figs / "table_depthnet_gain_seeds.csv")
        assert list(zip(gain["target"], gain["output"])) == [  # and the same models under the correction gate
            ("Table I: kitti-like val", "final"), ("Table I: kitti-like val", "gated"),
            ("Table I: real KITTI", "final"), ("Table I: real KITTI", "gated")]
        assert (gain["seeds"] == 2).all() and _finite(gain["gain_pct"]) and _finite(gain["lo"])
        # the study's extra seed is in the store (tests/test_many_seeds.py: the main job's tables leave it out)
        assert sorted(pd.read_csv(out / "store" / "results.csv")["seed"].unique()) == [0, 1]
    else:
        assert (out / "outputs" / name).is_dir()


# ------------------------------------------------------------------------------------------------ value checks
#: the models each training notebook trains (its results.json "final_losses" / "runs" keys)
TRAINED = {"02_baseline_training": {"L_f", "L_f(-)"}, "03_bml_meta_training": {"BML", "BML(-)"},
           "04_dml_meta_training": {"DML"}}
#: the tables each evaluation notebook writes to OUT/outputs/<notebook>/
TABLES = {"05_online_adaptation": ("table_1", "table_1_real"), "06_domain_gap_void": ("table_2",),
          "07_sparsity": ("table_3", "table_4"), "08_appearance": ("table_5",)}
#: the paper's rows each evaluation notebook must have scored (its cells.csv labels)
PAPER_ROWS = {"05_online_adaptation": P.TABLE_1_ROWS, "06_domain_gap_void": P.TABLE_2_ROWS,
              "07_sparsity": P.TABLE_3_ROWS + P.TABLE_4_ROWS, "08_appearance": P.TABLE_5_ROWS}


def _finite(values) -> bool:
    arr = np.asarray(values, dtype=float)
    return arr.size > 0 and bool(np.isfinite(arr).all())


def _check_training(out: Path, name: str) -> None:
    res = json.loads((out / "outputs" / name / "results.json").read_text())
    assert set(res["final_losses"]) == TRAINED[name] == set(res["runs"])
    for label, loss in res["final_losses"].items():
        assert math.isfinite(loss) and loss > 0, (label, loss)
    for label, run in res["runs"].items():
        run = Path(run)
        assert (run / "final.json").exists() and (run / "model.safetensors").exists(), label
        losses = pd.read_csv(run / "losses.csv")
        final = json.loads((run / "final.json").read_text())["steps"]
        steps = json.loads((run / "config.json").read_text())["steps"]
        # a run that continues a checkpoint (init_continue) numbers its steps on from it: N + 1 ... N + steps
        assert len(losses) == steps and list(losses["step"]) == list(range(final - steps + 1, final + 1)), label
        cols = [c for c in ("loss", "loss_in", "loss_in1", "loss_in2", "loss_out") if c in losses]
        assert "loss" in cols and _finite(losses[cols]), (label, cols)


def _check_cells(out: Path, name: str) -> None:
    """Every cell the notebook evaluated (its cells.csv) has finite metrics over real frames, and its per-frame
    table shows finite adaptation losses on the adapted frames (every frame after the first) of the +OA cells and
    none (inference only) elsewhere."""
    cells = pd.read_csv(out / "outputs" / name / "cells.csv")
    assert len(cells) and set(PAPER_ROWS[name]) <= set(cells["label"])
    assert _finite(cells[list(METRICS)]) and (cells[list(METRICS)] > 0).all().all()
    assert (cells["n_frames"] > 0).all() and (cells["n_videos"] > 0).all()
    store = pd.read_csv(out / "store" / "results.csv")
    assert set(cells["key"]) <= set(store["key"])
    if name == "05_online_adaptation":
        for target in ("kitti", "kitti_real"):
            assert set(P.TABLE_1_ROWS) <= set(cells.loc[cells["target"] == target, "label"]), target
    for _, cell in cells.iterrows():
        frames = pd.read_csv(out / cell["frames_csv"])
        assert len(frames) == cell["n_frames"] and _finite(frames[list(METRICS)]), cell["label"]
        oa = str(cell["oa"]) == "True"
        adapted = frames["index"] > 0
        if oa:
            assert _finite(frames.loc[adapted, "loss"]), (cell["label"], list(frames["loss"]))
        assert frames.loc[~adapted if oa else slice(None), "loss"].isna().all(), cell["label"]


def _pct(d: float) -> str:
    return f"{d * 100:g}%"


def _required(table: str, row: pd.Series) -> bool:
    """Whether the smoke profile fills this display cell: all of Tables I, II and V; Tables III and IV only on the
    profile's grid of densities (the paper's other densities are not run at this profile)."""
    grid = get_profile(PARAMETERS["PROFILE"])["grid"]
    if table == "table_3":
        return row["group"] in {_pct(d) for d in grid["train_densities"]} and \
            row["column"] in {_pct(d) for d in grid["test_densities"]}
    if table == "table_4":
        return row["column"] in {_pct(d) for d in grid["train_densities"]}
    return True


def _check_table(df: pd.DataFrame, table: str) -> None:
    rows = {"table_1": P.TABLE_1_ROWS, "table_1_real": P.TABLE_1_ROWS, "table_2": P.TABLE_2_ROWS,
            "table_3": P.TABLE_3_ROWS, "table_4": P.TABLE_4_ROWS, "table_5": P.TABLE_5_ROWS}[table]
    assert set(rows) <= set(df["row"]), table
    need = df[df.apply(lambda r: _required(table, r), axis=1)]
    assert len(need), table
    empty = need[(need["ours"] == MISSING) | (need["ours"] == "")]
    assert empty.empty, f"{table}: cells without a value: {empty[['group', 'row', 'column']].values.tolist()}"
    assert _finite(pd.to_numeric(need["mean"])), table


def _check_claims(claims: pd.DataFrame) -> None:
    """A verdict per claim, on our numbers (holds / fails / tie, by the paired intervals) and on the paper's. Only
    claim 6 (every density of Table III) may lack cells at the smoke profile, whose grid is smaller than the
    paper's, and the real-frame claims may lack units (one seed, few videos)."""
    ids = list(claims["id"])
    assert len(ids) == len(set(ids))
    assert {"1", "2", "3", "4", "4b", "1r", "2r", "3r", "4r", "4br", "5", "5b", "6", "7", "7b"} <= set(ids)
    for _, c in claims.iterrows():
        allowed = {"holds", "fails", "tie"} | ({"n/a"} if c["id"] == "6" or c["id"].endswith("r") else set())
        assert c["ours"] in allowed, (c["id"], c["ours"], c["evidence"])
        # claim 8 (DML+OA against the simpler online rules of S2) is ours, not the paper's: the paper has no verdict
        paper_allowed = {"holds", "fails"} | ({"n/a (not enough cells)"} if c["id"].startswith("8") else set())
        assert c["paper"] in paper_allowed, (c["id"], c["paper"])
        assert c["evidence"], c["id"]


def test_a_failing_notebook_names_itself_and_its_cell(tmp_path, monkeypatch):
    # A notebook pointed at a results folder without data fails in its first package call, and says where.
    with pytest.raises(NotebookFailed, match=r"02_baseline_training failed in cell \d+"):
        run_notebook("02_baseline_training", out_dir=tmp_path, parameters={**PARAMETERS}, timeout=300)
    assert (tmp_path / "notebooks" / "02_baseline_training.ipynb").exists()  # the executed copy, with the traceback
