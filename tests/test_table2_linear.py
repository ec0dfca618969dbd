"""Table II's linear-output block: its runs (Ma's linear DepthNet output, BML/DML continuing the *linear* L_f run),
its cells, its table under the paper's row names, and the claims decided on the block that has a domain gap."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

from metacomp_lite import experiments as X
from metacomp_lite.reporting import paper_claims as PC
from metacomp_lite.reporting import paper_tables as T
from metacomp_lite.study.profiles import get_profile


def _ctx(tmp_path, profile="quick"):
    return X.Context(profile=get_profile(profile), out=tmp_path / "out",
                     roots={"vkitti2": tmp_path / "vk", "kitti": tmp_path / "k", "void": tmp_path / "v"},
                     progress=False)


def test_linear_runs_have_the_linear_output_and_continue_the_linear_lf_run(tmp_path):
    ctx = _ctx(tmp_path)
    lf, lf_lin = (X.run_spec(ctx, method="lf", source="void", variant=v) for v in ("", "linear"))
    assert lf["kwargs"]["model_config"]["output"] == "residual"
    assert lf_lin["kwargs"]["model_config"]["output"] == "linear" and lf_lin["init"] is None
    assert lf_lin["out_dir"] != lf["out_dir"] and Path(lf_lin["out_dir"]).name.startswith("lf-linear_void")
    for method in ("bml", "dml"):
        meta = X.run_spec(ctx, method=method, source="void", variant="linear")
        assert meta["kwargs"]["model_config"]["output"] == "linear"
        assert meta["init"]["out_dir"] == lf_lin["out_dir"]  # its own model's L_f, not the residual one
        step = ctx.profile["train"][method]["init_step"]
        assert meta["kwargs"]["init_from"] == str(Path(lf_lin["out_dir"]) / "checkpoints" / f"step-{step:07d}")
    # the residual rows' runs are untouched by the variant's existence
    assert X.run_spec(ctx, method="dml", source="void")["init"]["out_dir"] == lf["out_dir"]


def test_table_2_cells_carry_the_linear_block_and_label_it():
    ctx = X.context("quick", "/tmp/x")
    cells = X.cells_table_2(ctx, references=False)
    assert {c.get("variant", "") for c in cells} == {"", "linear"}
    labels = {X.cell_spec(ctx, **c)["row"]["label"] for c in cells if c.get("variant")}
    assert labels == {"L_f-LIN", "L_f-LIN+OA", "BML-LIN", "BML-LIN+OA", "DML-LIN", "DML-LIN+OA"}
    assert not get_profile("paper").get("table_2_variants")  # the paper profile's output is already linear


def _store(lf_lin: float) -> pd.DataFrame:
    base = dict(profile="quick", use_coarse=True, train_density=math.nan, test_density=math.nan, condition="",
                seed=0, mae=1.0, imae=1.0, irmse=1.0, n_videos=1, n_frames=1, skipped=0, per_video="")
    rows = [dict(base, label="L_f", method="lf", oa=False, source="vkitti2", train_density=0.05, target="kitti",
                 rmse=1000.0)]
    for lab, r, rl in (("L_f", 1060.0, lf_lin), ("L_f+OA", 1050.0, lf_lin * 0.5), ("BML", 1061.0, lf_lin),
                       ("BML+OA", 1049.0, lf_lin * 0.45), ("DML", 1059.0, lf_lin), ("DML+OA", 1048.0, lf_lin * 0.4)):
        method = lab.split("+")[0].lower().replace("l_f", "lf")
        oa = lab.endswith("+OA")
        rows.append(dict(base, label=lab, method=method, oa=oa, source="void", target="kitti", rmse=r))
        rows.append(dict(base, label=T._variant_label(lab, "linear"), method=method, oa=oa, source="void",
                         target="kitti", rmse=rl))
    return pd.DataFrame(rows)


def test_the_linear_block_shows_its_rows_under_the_paper_names():
    store = _store(4000.0)
    t = T.table_2(store, variant="linear")
    assert t.name == "table_2_linear" and t.title == "Table II (linear output)"
    assert t.value("L_f", "RMSE") == 4000.0 and t.value("DML+OA", "RMSE") == 1600.0
    assert t.value("L_f", "RMSE", which="paper") == T.table_2(store).value("L_f", "RMSE", which="paper")
    assert "CoarseNet only (L_f)" not in set(t.numeric["row"])  # the fills only
    assert T.table_2(store).value("L_f", "RMSE") == 1060.0
    with pytest.raises(ValueError, match="variant must be one of"):
        T.table_2(store, variant="wide")
    assert "table_2_linear" in T.build_tables(store, real=False)


def test_claims_of_table_2_are_decided_on_the_block_with_a_gap():
    tables = T.build_tables(_store(4000.0), real=False)
    assert PC.domain_gaps(tables) == pytest.approx({"table_2": 1.06, "table_2_linear": 4.0})
    block, note = PC.table_2_block(tables)
    assert block == "table_2_linear" and "block with a domain gap" in note
    # without a gap anywhere (1.2x < GAP_MIN), the profile's own block decides and the text says there is none
    block, note = PC.table_2_block(T.build_tables(_store(1200.0), real=False))
    assert block == "table_2" and note.startswith("no block of Table II has a domain gap")
