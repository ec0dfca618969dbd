"""The experiment layer maps each of the paper's table rows to the right training method and adaptation mode.

"DML+OA" is a model trained with Algorithm 2 and adapted online with Eq. 7; "L_f(-)" is the baseline without
CoarseNet, scored without adaptation; an "X+OA" row adapts the very model of row "X". Checked on the resolved
cells and, end to end, on what evaluate_cells hands to train() and to the evaluation tool (both stubbed: nothing
is trained here).
"""

from __future__ import annotations

import math

import pandas as pd
import pytest
import torch

from metacomp_lite import experiments as X
from metacomp_lite.study import scheduler as S
from metacomp_lite.reporting import paper_numbers as P
from metacomp_lite.method.online import MODES
from metacomp_lite.study.profiles import resolve

#: row label -> (training method, CoarseNet, online adaptation mode)
EXPECTED = {
    "L_f(-)": ("lf", False, "none"), "L_f(-)+OA": ("lf", False, "lf"),
    "BML(-)": ("bml", False, "none"), "BML(-)+OA": ("bml", False, "bml"),
    "L_f": ("lf", True, "none"), "L_f+OA": ("lf", True, "lf"),
    "BML": ("bml", True, "none"), "BML+OA": ("bml", True, "bml"),
    "DML": ("dml", True, "none"), "DML+OA": ("dml", True, "dml"),
}


@pytest.fixture
def ctx(tmp_path):
    threads = torch.get_num_threads()  # context() applies the profile's thread count: keep the session's
    try:
        yield X.context("smoke", tmp_path / "out", progress=False)
    finally:
        torch.set_num_threads(threads)


def _model_cells(cells):
    return [c for c in cells if c.get("output", "depth") == "depth" and c["method"] in ("lf", "bml", "dml")]


def test_table_1_rows_resolve_to_their_method_coarse_net_and_mode(ctx):
    cells = _model_cells(X.cells_table_1(ctx, targets=("kitti",)))
    specs = [X.cell_spec(ctx, **c) for c in cells]
    assert [s["row"]["label"] for s in specs] == P.TABLE_1_ROWS  # the paper's rows (a)-(j), in order
    runs = {}
    for s in specs:
        method, coarse, mode = EXPECTED[s["row"]["label"]]
        kw = s["run"]["kwargs"]
        assert (kw["method"], kw["model_config"]["use_coarse"], s["mode"]) == (method, coarse, mode), s["row"]["label"]
        assert (s["row"]["method"], bool(s["row"]["use_coarse"]), bool(s["row"]["oa"])) == (method, coarse,
                                                                                             mode != "none")
        assert s["online"]["lr"] == ctx.profile["online"]["lr"]
        runs.setdefault((method, coarse), set()).add(s["run"]["out_dir"])
    # X and X+OA score the same pre-trained model; the five models are different runs
    assert all(len(v) == 1 for v in runs.values()) and len({next(iter(v)) for v in runs.values()}) == 5


def test_meta_runs_warm_start_from_the_lf_run_of_their_own_cell(ctx):
    assert ctx.profile["train"]["dml"].get("init_from_lf")  # the CPU profiles warm-start (docs/decisions.md)
    for coarse in (True, False):
        lf = X.run_spec(ctx, method="lf", use_coarse=coarse)
        for method in ("bml", "dml") if coarse else ("bml",):
            spec = X.run_spec(ctx, method=method, use_coarse=coarse)
            assert spec["init"]["out_dir"] == lf["out_dir"]
            assert spec["kwargs"]["init_from"].startswith(lf["out_dir"])
            assert spec["kwargs"]["alpha"] == ctx.profile["train"][method]["alpha"]


def test_the_other_tables_rows(ctx):
    def labels(cells):
        return [X.cell_spec(ctx, **c)["row"]["label"] for c in _model_cells(cells)]

    seeds = ctx.seeds
    assert labels(X.cells_table_2(ctx, variants=[])) == P.TABLE_2_ROWS * len(seeds)
    # the profile's model variants (linear output) add the same rows under their tag, after the paper's
    lin = [f"{r[:-3]}-LIN+OA" if r.endswith("+OA") else f"{r}-LIN" for r in P.TABLE_2_ROWS]
    assert labels(X.cells_table_2(ctx)) == P.TABLE_2_ROWS * len(seeds) + lin * len(seeds)
    assert set(P.TABLE_3_ROWS) <= set(labels(X.cells_table_3(ctx)))
    assert set(labels(X.cells_table_4(ctx))) == set(P.TABLE_4_ROWS)  # no CoarseNet anywhere in Table IV
    assert set(P.TABLE_5_ROWS) <= set(labels(X.cells_table_5(ctx)))
    for c in _model_cells(X.cells_table_2(ctx)):
        assert c["source"] == "void" and c["target"] == "kitti"
    for c in _model_cells(X.cells_table_5(ctx)):
        assert c["source"] == "kitti" and c["target"] == "vkitti2"


def test_evaluate_cells_trains_and_adapts_each_row_as_named(ctx, monkeypatch):
    """End to end through the scheduler: the method train() gets and the mode the evaluation tool gets, per row."""
    trained: dict[str, tuple[str, bool]] = {}
    evaluated: list[tuple[str, str]] = []

    def fake_train(*, progress=False, **kw):
        trained[kw["out_dir"]] = (kw["method"], kw["model_config"]["use_coarse"])
        return kw["out_dir"]

    def fake_evaluate(model, seqs, *, mode, lr, **kw):
        evaluated.append((model, mode))
        code = float(MODES.index(mode))  # the mode comes back as the cell's RMSE
        frames = pd.DataFrame([{"video": "v", "frame": 0, "index": 0, "mae": 1.0, "rmse": code, "imae": 3.0,
                                "irmse": 4.0, "loss": math.nan, "skipped": 0, "seconds": 0.0}])
        return {"frames": frames, "videos": frames, "overall": {"mae": 1.0, "rmse": code, "imae": 3.0, "irmse": 4.0},
                "skipped": 0, "predictions": {}}

    monkeypatch.setattr(S, "train", fake_train)
    monkeypatch.setattr(S, "load_trained", lambda out_dir, device="auto": str(out_dir))
    monkeypatch.setattr(S, "load_sequences", lambda kind, root, **options: [])
    monkeypatch.setattr(S, "evaluate", fake_evaluate)
    rows = X.evaluate_cells(ctx, _model_cells(X.cells_table_1(ctx, targets=("kitti",), keep_frames=())))
    assert list(rows["label"]) == P.TABLE_1_ROWS
    assert len(evaluated) == len(P.TABLE_1_ROWS)
    for _, row in rows.iterrows():
        method, coarse, mode = EXPECTED[row["label"]]
        assert trained[str(ctx.out / row["run_dir"])] == (method, coarse), row["label"]  # what train() was asked
        assert MODES[int(row["rmse"])] == mode, row["label"]  # what the evaluation tool was asked
    assert {run for run, _ in evaluated} == set(trained)  # every evaluation loaded a model this grid trained


def test_the_source_pattern_of_the_profile_reaches_the_training_data_and_the_run_key(tmp_path):
    """``data.vkitti2_source_pattern``: "scan" reaches the vkitti2 source's reader options (and so the run's key);
    "binomial" leaves the options, and the keys of the runs trained before the key existed, as they were; the other
    sources never carry it."""
    threads = torch.get_num_threads()
    try:
        runs = {}
        for pattern in ("binomial", "scan"):
            prof = resolve("smoke", **{"data.vkitti2_source_pattern": pattern})
            c = X.context(prof, tmp_path / "out", progress=False)
            spec = X.run_spec(c, method="lf")
            runs[pattern] = spec
            assert X.run_spec(c, method="lf", source="void")["kwargs"]["data"]["options"].get("sparse_pattern") is None
        prof = resolve("smoke")
        del prof["data"]["vkitti2_source_pattern"]  # a profile written before the key
        old = X.run_spec(X.context(prof, tmp_path / "out", progress=False), method="lf")
    finally:
        torch.set_num_threads(threads)
    assert "sparse_pattern" not in runs["binomial"]["kwargs"]["data"]["options"]
    assert runs["scan"]["kwargs"]["data"]["options"]["sparse_pattern"] == "scan"
    assert runs["binomial"]["out_dir"] == old["out_dir"] != runs["scan"]["out_dir"]


def test_table_5_source_pattern_reaches_its_runs_and_no_other_table(tmp_path):
    """``data.kitti_source_pattern``: "mix" reaches the kitti-like source's reader options (the seeded coin between
    its LiDAR and a binomial draw at ``kitti_source_density``, default the 5 % of Table V's target), so Table V's runs
    get new keys; every other run of the main job (Tables I-IV, S1, S2), and every run without the key, keeps its
    key."""
    threads = torch.get_num_threads()
    try:
        runs = {}
        for pattern in ("binomial", "mix", None):
            prof = resolve("quick", **({"data.kitti_source_pattern": pattern} if pattern else {}))
            if pattern is None:
                del prof["data"]["kitti_source_pattern"]  # a profile written before the key
            c = X.context(prof, tmp_path / "out", progress=False)
            specs = [X.cell_spec(c, **cell) for cell in X.cells_main_job(c)]
            runs[pattern] = {(s["row"]["label"], s["row"]["source"], s["row"]["seed"], s["row"]["train_density"]):
                             s["run"] for s in specs if s["run"] is not None}
    finally:
        torch.set_num_threads(threads)
    mix = {k: r for k, r in runs["mix"].items() if k[1] == "kitti"}
    assert mix and all(r["kwargs"]["data"]["options"]["sparse_pattern"] == "mix"
                       and r["kwargs"]["data"]["options"]["sparse_density"] == 0.05 for r in mix.values())
    for k, r in runs["mix"].items():
        same = r["out_dir"] == runs["binomial"][k]["out_dir"]
        assert same == (k[1] != "kitti"), k  # only Table V's kitti-like source moves
        assert runs["binomial"][k]["out_dir"] == runs[None][k]["out_dir"]
        assert "sparse_pattern" not in runs["binomial"][k]["kwargs"]["data"]["options"] or k[1] == "vkitti2"


def test_many_seeds_depthnet_gain_cells_are_table_1s_and_score_the_studys_l_f_models(ctx):
    def keys(cells):
        return {X.cell_spec(ctx, **c)["key"] for c in cells}

    main = keys(X.cells_table_1(ctx) + X.cells_supplementary(ctx, variants=["null"]))
    assert keys(X.cells_many_seeds(ctx, seeds=ctx.seeds)) <= main  # after a main job nothing is scored again
    without = X.cells_many_seeds(ctx, seeds=[7], depthnet_gain=False)
    gain = [X.cell_spec(ctx, **c) for c in X.cells_many_seeds(ctx, seeds=[7]) if c not in without]
    assert ctx.roots["kitti_real"].exists()  # the committed real sample: both targets
    assert sorted((s["row"]["label"], s["row"]["target"]) for s in gain) == [
        ("CoarseNet only (L_f)", "kitti"), ("CoarseNet only (L_f)", "kitti_real"), ("L_f", "kitti_real"),
        ("L_f (gated)", "kitti"), ("L_f (gated)", "kitti_real")]
    lf = X.cell_spec(ctx, method="lf", use_coarse=True, oa=False, seed=7)
    assert {s["run"]["out_dir"] for s in gain} == {lf["run"]["out_dir"]}  # scoring only: the study's L_f model
    assert all(s["mode"] == "none" for s in gain)


def test_tables_3_and_4_copy_table_1_exactly_where_their_test_density_thins_nothing(smoke_worlds, tmp_path):
    """Model cells of Tables III-IV whose test density is at least every kitti-like val frame's own density map to
    Table I's cell of the same model and mode (:func:`scheduler.thinning_aliases`); every other cell is evaluated.
    The smoke world's LiDAR covers ~5.2 % of its densest frame: a 6 % test density thins nothing, Table IV's 5 % does."""
    threads = torch.get_num_threads()
    try:
        prof = resolve("smoke", **{"grid.test_densities": [0.01, 0.06]})
        c = X.context(prof, tmp_path / "out", roots={k: smoke_worlds / k for k in ("vkitti2", "kitti", "void")},
                      progress=False)
        t1 = X.cells_table_1(c, targets=("kitti",), references=False)
        cells = t1 + X.cells_table_3(c) + X.cells_table_4(c)
        specs = [X.cell_spec(c, **cell) for cell in cells]
        data = X.target_spec(c, "kitti")[0]
        densest = S._densest_frame(data["kind"], str(data["root"]), data["options"])
        aliases = S.thinning_aliases(c, cells, specs, {s["key"] for s in specs})
        without_t1 = S.thinning_aliases(c, cells, specs, {s["key"] for s in specs[len(t1):]})
    finally:
        torch.set_num_threads(threads)
    assert 0.05 < densest <= 0.06  # the premise of the expectations below
    t1_keys = {(s["row"]["label"], s["row"]["seed"]): s["key"] for s in specs[: len(t1)]}
    expected = {s["key"]: t1_keys[(s["row"]["label"], s["row"]["seed"])] for s in specs[len(t1):]
                if s["row"]["train_density"] == 0.05 and s["row"]["test_density"] == 0.06}
    assert len(expected) == 6 and aliases == expected  # L_f, BML, DML with and without OA, trained at 5 %
    for alias, native in aliases.items():  # the same run and mode: only the (untouched) data differ
        a, n = (next(s for s in specs if s["key"] == k) for k in (alias, native))
        assert a["run"]["out_dir"] == n["run"]["out_dir"] and a["mode"] == n["mode"]
        assert a["data"]["options"] == {**n["data"]["options"], "resample_density": 0.06}
    assert without_t1 == {}  # no twin in the batch or the store: nothing to copy
