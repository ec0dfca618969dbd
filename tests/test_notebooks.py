"""The notebooks: paired text/ipynb in sync and stripped of outputs; all nine run in order at the smoke profile."""

from __future__ import annotations

import json
from pathlib import Path

import jupytext
import pytest

from metacomp_lite.pipeline import NOTEBOOK_DIR, NOTEBOOKS, NotebookFailed, run_notebook

PARAMETERS = {"PROFILE": "smoke", "DEVICE": "cpu", "SEED": 0}


@pytest.mark.parametrize("name", NOTEBOOKS)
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

    for name in NOTEBOOKS:
        cell = next(c for c in jupytext.read(NOTEBOOK_DIR / f"{name}.py").cells if c.cell_type == "code")
        for node in ast.parse(cell.source).body:
            assert isinstance(node, ast.Assign), f"{name}: parameters cell may only assign literals"
            ast.literal_eval(node.value)  # raises for anything that is not a literal


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    return {"out": tmp_path_factory.mktemp("reproduce"), "failed": None}


@pytest.mark.notebooks
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_runs_at_smoke_profile(smoke_run, name):
    if smoke_run["failed"]:
        pytest.skip(f"an earlier notebook failed: {smoke_run['failed']}")
    out: Path = smoke_run["out"]
    try:
        run_notebook(name, out_dir=out, parameters={**PARAMETERS, "FIGURES_DIR": str(out / "paper_figures")},
                     timeout=600)
    except NotebookFailed:
        smoke_run["failed"] = name
        raise
    executed = out / "notebooks" / f"{name}.ipynb"
    assert executed.exists()
    if name == "01_data_preparation":
        manifest = json.loads((out / "data" / "manifest.json").read_text())
        assert {"vkitti2", "kitti", "void", "kitti_real"} <= set(manifest)
    elif name == "09_paper_tables_and_figures":
        figs = out / "paper_figures"
        for stem in ("table_1", "table_2", "table_3", "table_4", "table_5"):
            for ext in ("csv", "md", "tex"):
                assert (figs / f"{stem}.{ext}").stat().st_size > 0, f"{stem}.{ext}"
        for stem in ("figure_4", "figure_5", "figure_6", "figure_network", "figure_dml", "figure_online"):
            assert (figs / f"{stem}.png").stat().st_size > 0 and (figs / f"{stem}.pdf").stat().st_size > 0
        assert "table_1" in (figs / "README.md").read_text()
    else:
        assert (out / "outputs" / name).is_dir()


def test_a_failing_notebook_names_itself_and_its_cell(tmp_path, monkeypatch):
    # A notebook pointed at a results folder without data fails in its first package call, and says where.
    with pytest.raises(NotebookFailed, match=r"02_baseline_training failed in cell \d+"):
        run_notebook("02_baseline_training", out_dir=tmp_path, parameters={**PARAMETERS}, timeout=300)
    assert (tmp_path / "notebooks" / "02_baseline_training.ipynb").exists()  # the executed copy, with the traceback
