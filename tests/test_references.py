"""Reference rows: the fills against hand computations, their evaluation against a hand-scored fixture,
CoarseNet only against scoring forward_coarse directly, and their place in the store, the tables and Figs. 5-6."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch

from metacomp_lite.method import online
from metacomp_lite.study import reference_fills as REF
from metacomp_lite.reporting import report_writer as R
from metacomp_lite.method.metrics import depth_metrics

from fixtures import ListSequence
from conftest import TINY_MODEL




def _item(sparse, gt, frame, image=None):
    sparse = torch.tensor(sparse, dtype=torch.float32)[None]
    gt = torch.tensor(gt, dtype=torch.float32)[None]
    out = {"sparse": sparse, "gt": gt, "frame": frame}
    if image is not None:
        out["image"] = image
        out["K"] = torch.tensor([[40.0, 0, 31.5], [0, 40.0, 15.5], [0, 0, 1]])
    return out


# ============================================================================ nearest

def test_nearest_fill_on_a_hand_computable_grid():
    # two points, (row 0, col 0) = 2 m and (row 2, col 3) = 7 m; squared distances decide every pixel (no ties)
    sparse = np.zeros((3, 4), np.float32)
    sparse[0, 0], sparse[2, 3] = 2.0, 7.0
    want = np.array([[2, 2, 2, 7],
                     [2, 2, 7, 7],
                     [2, 7, 7, 7]], np.float32)
    before = sparse.copy()
    assert np.array_equal(REF.nearest_fill(sparse), want)
    assert np.array_equal(sparse, before)  # the input is not modified
    # torch (1,1,H,W) in, the same answer; a row: [5, 0, 0, 0, 0, 9] -> 5 5 5 9 9 9
    assert np.array_equal(REF.nearest_fill(torch.from_numpy(sparse)[None, None]), want)
    row = np.array([[5, 0, 0, 0, 0, 9]], np.float32)
    assert REF.nearest_fill(row).tolist() == [[5, 5, 5, 9, 9, 9]]
    # non-finite and negative values are no measurement; no point at all gives zeros
    bad = sparse.copy()
    bad[1, 1], bad[1, 2] = np.nan, -3.0
    assert np.array_equal(REF.nearest_fill(bad), want)
    assert not REF.nearest_fill(np.zeros((2, 3))).any()


# ============================================================================ classical

def _sparse_sample(dense, density=0.05, seed=0):
    rng = np.random.default_rng(seed)
    return np.where(rng.random(dense.shape) < density, dense, 0.0).astype(np.float32)


@pytest.mark.parametrize("blur", ["gaussian", "bilateral", "none"])
def test_classical_fill_of_a_constant_is_that_constant_everywhere(blur):
    sparse = _sparse_sample(np.full((32, 112), 12.5))
    out = REF.classical_fill(sparse, blur=blur)
    assert out.shape == (32, 112) and out.dtype == np.float32
    assert np.allclose(out, 12.5, rtol=0, atol=1e-4)


def test_classical_fill_of_a_step_is_the_step_away_from_the_boundary():
    h, w, edge = 64, 224, 112
    dense = np.where(np.arange(w)[None, :] < edge, 10.0, 20.0) * np.ones((h, 1))
    out = REF.classical_fill(_sparse_sample(dense, seed=1))
    margin = 16  # > the reach of the 5x5 dilation, closing, 7x7 fill, median and blur together
    assert np.allclose(out[:, :edge - margin], 10.0, atol=1e-4)
    assert np.allclose(out[:, edge + margin:], 20.0, atol=1e-4)
    assert np.all((out >= 10.0 - 1e-4) & (out <= 20.0 + 1e-4))
    # the inverted dilation lets the nearer surface win where two points reach the same pixel
    pair = np.zeros((9, 9), np.float32)
    pair[4, 2], pair[4, 6] = 10.0, 20.0  # (4, 4) is 2 pixels from both
    raw = REF.classical_fill(pair, blur="none", median_size=1)
    assert raw[4, 4] == pytest.approx(10.0) and raw[4, 7] == pytest.approx(20.0)


def test_classical_fill_extends_the_top_values_upwards_and_is_positive_everywhere():
    h, w = 32, 112
    cols = 10.0 + 0.05 * np.arange(w)
    sparse = np.zeros((h, w), np.float32)
    sparse[20::3, ::2] = cols[None, ::2]  # LiDAR-like rows in the lower part only; nothing above row 20
    out = REF.classical_fill(sparse)
    assert np.isfinite(out).all() and (out > 0).all()
    # the rows above the top-most points (row 20) take their column's top value: its column's depth, or a
    # neighbour's within the 2-pixel dilation (the nearer surface wins), smoothed by the blurs
    err = out[:15, 8:-8] - cols[None, 8:-8]
    assert np.all((err <= 1e-4) & (err >= -3 * 0.05))
    # the depths of a fill stay within those of its points
    assert out.min() >= cols.min() - 1e-4 and out.max() <= cols.max() + 1e-4


def test_classical_fill_is_finite_and_positive_on_a_realistic_sparse_map():
    rng = np.random.default_rng(3)
    dense = rng.uniform(2.0, 80.0, size=(8, 28)).repeat(4, 0).repeat(4, 1)
    sparse = _sparse_sample(dense, seed=4)
    sparse[0, 0] = 150.0  # beyond max_depth: clipped, still valid
    for kw in ({}, {"blur": "bilateral"}, {"median_size": 7, "large_fill_size": 15}, {"extrapolate_top": False}):
        out = REF.classical_fill(sparse, **kw)
        assert np.isfinite(out).all() and (out > 0).all() and out.max() <= 100.0
    assert not REF.classical_fill(np.zeros((4, 5))).any()  # no point: zeros
    with pytest.raises(ValueError, match="diamond"):
        REF.classical_fill(sparse, diamond_size=4)
    with pytest.raises(ValueError, match="blur"):
        REF.classical_fill(sparse, blur="box")


# ============================================================================ evaluate_reference

def _hand_videos():
    """Two 1x4 videos whose nearest fills and scores are computed by hand below."""
    a = ListSequence("a", [_item([[5, 0, 0, 0]], [[4, 0, 6, 150]], 10),      # fill 5 5 5 5; gt 150 > 100 m out
                           _item([[0, 0, 0, 0.5]], [[1, 0, 0, 0]], 11)])     # fill 0.5 -> clamp 0.9 m
    b = ListSequence("b", [_item([[10, 0, 0, 20]], [[10, 12, 18, 0]], 3)])   # fill 10 10 20 20
    return [a, b]


def test_evaluate_reference_nearest_equals_a_hand_computation():
    res = REF.evaluate_reference(_hand_videos(), "nearest", preset="kitti")
    f = res["frames"]
    assert list(f.columns) == ["video", "frame", "index", "mae", "rmse", "imae", "irmse", "loss", "skipped",
                               "seconds", "status", "gt_pixels"]
    # the gt pixels in KITTI's (0, 100) m: a0 has 4 and 6 (150 m is out), a1 has 1, b has 10, 12 and 18
    assert f["gt_pixels"].tolist() == [2, 1, 3] and (f["status"] == "not_adapted").all()
    assert f["video"].tolist() == ["a", "a", "b"] and f["frame"].tolist() == [10, 11, 3]
    assert f["index"].tolist() == [0, 1, 0] and f["loss"].isna().all() and (f["skipped"] == 0).all()
    # frame a0: errors 1 m and 1 m; inverse (1/km): |200 - 250| = 50, |200 - 166.67| = 33.33
    inv = [1e3 / 5 - 1e3 / 4, 1e3 / 5 - 1e3 / 6]
    a0 = {"mae": 1000.0, "rmse": 1000.0, "imae": np.mean(np.abs(inv)), "irmse": math.sqrt(np.mean(np.square(inv)))}
    # frame a1: prediction 0.5 m clamped to 0.9 m against 1 m
    inv1 = 1e3 / 0.9 - 1e3 / 1.0
    a1 = {"mae": 100.0, "rmse": 100.0, "imae": inv1, "irmse": inv1}
    # frame b0: errors 0, 2, 2 m
    invb = [0.0, 1e3 / 10 - 1e3 / 12, 1e3 / 20 - 1e3 / 18]
    b0 = {"mae": 4000.0 / 3, "rmse": 1000.0 * math.sqrt(8 / 3), "imae": np.mean(np.abs(invb)),
          "irmse": math.sqrt(np.mean(np.square(invb)))}
    for m in ("mae", "rmse", "imae", "irmse"):
        assert f[m].tolist() == pytest.approx([a0[m], a1[m], b0[m]], rel=1e-5)
        # frames -> video -> mean over videos (not the pooled mean of the three frames)
        assert res["overall"][m] == pytest.approx(((a0[m] + a1[m]) / 2 + b0[m]) / 2, rel=1e-5)
    assert res["overall"]["n_videos"] == 2 and res["overall"]["n_frames"] == 3
    assert res["videos"]["n_frames"].tolist() == [2, 1] and res["skipped"] == 0


def test_evaluate_reference_frames_options_and_files(tmp_path):
    res = REF.evaluate_reference(_hand_videos(), "nearest", max_frames=1, keep_frames=(0,), out_dir=tmp_path)
    assert res["frames"]["video"].tolist() == ["a", "b"]  # the first frame of each video, as the model rows
    assert res["predictions"]["b"][0].tolist() == [[[10, 10, 20, 20]]]
    for name in ("frames.csv", "videos.csv", "curves.csv", "summary.json"):
        assert (tmp_path / name).stat().st_size > 0
    # the classical fill goes through the same scoring: its frame rows equal direct scoring of classical_fill
    vids = _hand_videos()
    cl = REF.evaluate_reference(vids, "classical", preset="kitti")["frames"]
    p = online.EVAL_PRESETS["kitti"]
    for r in cl.itertuples():
        item = next(v for v in vids if v.name == r.video)[r.index]
        pred = np.clip(REF.classical_fill(item["sparse"], max_depth=p["pred_max"]), p["pred_min"], p["pred_max"])
        assert r.rmse == pytest.approx(depth_metrics(pred, item["gt"], max_depth=p["max_depth"])["rmse"], rel=1e-6)
    with pytest.raises(ValueError, match="unknown reference"):
        REF.evaluate_reference(vids, "bicubic")
    with pytest.raises(ValueError, match="needs the model"):
        REF.evaluate_reference(vids, "coarse")


# ============================================================================ CoarseNet only

@pytest.fixture(scope="module")
def tiny_model():
    from metacomp_lite.method.model import build_model

    torch.manual_seed(0)
    return build_model(**TINY_MODEL, use_coarse=True).eval()


def _model_videos(n=3, h=32, w=64):
    g = torch.Generator().manual_seed(5)
    items = []
    for i in range(n):
        dense = 5.0 + 30.0 * torch.rand(1, h, w, generator=g)
        keep = torch.rand(1, h, w, generator=g) < 0.08
        gt = torch.where(torch.rand(1, h, w, generator=g) < 0.5, dense, torch.zeros(()))
        items.append({"image": torch.rand(3, h, w, generator=g), "sparse": dense * keep, "gt": gt,
                      "K": torch.tensor([[40.0, 0, 31.5], [0, 40.0, 15.5], [0, 0, 1]]), "frame": i})
    return [ListSequence("v", items)]


def _direct_coarse_rmse(model, item):
    p = online.EVAL_PRESETS["kitti"]
    with torch.no_grad():
        coarse = model.forward_coarse(item["sparse"][None])[0]
    return depth_metrics(coarse.clamp(p["pred_min"], p["pred_max"]), item["gt"], min_depth=p["min_depth"],
                         max_depth=p["max_depth"])


def test_coarsenet_only_equals_scoring_forward_coarse_directly(tiny_model):
    vids = _model_videos()
    res = REF.evaluate_reference(vids, "coarse", model=tiny_model, device="cpu")
    for r in res["frames"].itertuples():
        want = _direct_coarse_rmse(tiny_model, vids[0][r.index])
        for m in ("mae", "rmse", "imae", "irmse"):
            assert getattr(r, m) == pytest.approx(want[m], rel=1e-6)
    final = online.evaluate(tiny_model, vids, mode="none", device="cpu")["frames"]
    assert not np.allclose(final["rmse"], res["frames"]["rmse"])  # the final depth is another map


@pytest.mark.parametrize("mode", ["lf", "dml"])
def test_coarsenet_only_under_oa_scores_the_coarse_map_before_each_update(tiny_model, mode):
    vids = _model_videos()
    rows, _ = online.adapt_online(tiny_model, vids[0], mode, 1e-3, output="coarse", device="cpu")
    # frames 0 and 1 are scored by the pre-trained weights (score first, then adapt; frame 0 is not adapted)
    for i in (0, 1):
        assert rows[i]["rmse"] == pytest.approx(_direct_coarse_rmse(tiny_model, vids[0][i])["rmse"], rel=1e-6)
    with pytest.raises(ValueError, match="no CoarseNet"):
        from metacomp_lite.method.model import build_model

        online.adapt_online(build_model(**TINY_MODEL, use_coarse=False), vids[0], "none", output="coarse")


# ============================================================================ the store, the tables, the figures

def test_experiment_cells_keys_and_labels(tmp_path):
    from metacomp_lite import experiments as X

    ctx = X.context("smoke", tmp_path, progress=False)
    depth = X.cell_spec(ctx, method="lf", oa=False, target="kitti")
    assert X.cell_spec(ctx, method="lf", oa=False, target="kitti", output="depth")["key"] == depth["key"]
    coarse = X.cell_spec(ctx, method="lf", oa=False, target="kitti", output="coarse")
    assert coarse["key"] != depth["key"] and coarse["run"]["out_dir"] == depth["run"]["out_dir"]
    assert coarse["row"]["label"] == "CoarseNet only (L_f)" and coarse["output"] == "coarse"
    near = X.cell_spec(ctx, method="nearest", oa=False, target="kitti")
    assert near["run"] is None and near["row"]["source"] == R.REFERENCE_SOURCE and near["row"]["label"] == "nearest"
    # the same fill on the same frames is one cell, whichever table asks for it
    cells1 = X.cells_table_1(ctx, targets=("kitti",))
    cells2 = X.cells_table_2(ctx)
    keys = lambda cs: {X.cell_spec(ctx, **c)["key"] for c in cs if c["method"] in X.FILL_REFERENCES}  # noqa: E731
    assert keys(cells1) == keys(cells2) and len(keys(cells1)) == 2
    labels = {X.cell_spec(ctx, **c)["row"]["label"] for c in cells1 + X.cells_table_5(ctx)}
    assert set(R.REFERENCE_ROWS) <= labels  # the report reads exactly the labels the grid writes
    assert len(X.cells_table_1(ctx, targets=("kitti",), references=False)) == 10


def test_evaluate_cells_stores_a_fill_as_the_tool_scores_it(tmp_path):
    from fixtures import write_kitti_tree

    from metacomp_lite import experiments as X
    from metacomp_lite.method.data import load_sequences

    write_kitti_tree(tmp_path / "kitti", drives={"2011_09_26_drive_0001_sync": range(5, 9)}, size=(24, 40))
    ctx = X.context("smoke", tmp_path / "out", roots={"kitti": tmp_path / "kitti"}, progress=False)
    got = X.evaluate_cells(ctx, [dict(method="nearest", oa=False, target="kitti")]).iloc[0]
    data, preset = X.target_spec(ctx, "kitti")
    direct = REF.evaluate_reference(load_sequences(data["kind"], data["root"], **data["options"]), "nearest",
                                    preset=preset, max_frames=ctx.profile["online"]["max_frames"])
    assert got["rmse"] == pytest.approx(direct["overall"]["rmse"], rel=1e-9)
    assert got["label"] == "nearest" and got["n_frames"] == 4
    t1 = R.table_1(X.read_store(ctx), target="kitti")
    assert t1.value("nearest", "RMSE") == pytest.approx(direct["overall"]["rmse"], rel=1e-9)
    assert t1.value("classical", "RMSE", which="n_seeds") == 0  # not run: a dash, never filled in


def _row(label, rmse, *, source="vkitti2", target="kitti", train_density=0.05, test_density=math.nan,
         condition="", seed=0):
    base = label.replace("+OA", "")  # the tables select by label; ``method`` is not read
    return {"key": f"{label}-{source}-{target}-{condition}-{seed}", "label": label, "method": label,
            "use_coarse": "(-)" not in base, "oa": label.endswith("+OA"), "source": source,
            "train_density": train_density, "target": target, "test_density": test_density, "condition": condition,
            "seed": seed, "mae": rmse / 3, "rmse": rmse, "imae": rmse / 600, "irmse": rmse / 300, "n_videos": 2,
            "n_frames": 10, "skipped": 0, "frames_csv": f"store/frames/{label}.csv", "run_dir": "", "seconds": 1.0}


def _table_1_store(extra=()):
    from metacomp_lite.reporting import paper_numbers as P

    rows = [_row(lab, 3000.0 - 100 * i) for i, lab in enumerate(P.TABLE_1_ROWS)]  # DML+OA lowest
    rows += [_row("nearest", 500.0, source="none", train_density=math.nan),
             _row("classical", 450.0, source="none", train_density=math.nan),
             _row("CoarseNet only (L_f)", 800.0), _row("CoarseNet only (DML)", 700.0, seed=0),
             _row("CoarseNet only (DML)", 760.0, seed=1)]
    return pd.DataFrame(rows + list(extra))


def test_tables_show_reference_rows_below_the_paper_rows_without_ranking_them():
    store = _table_1_store()
    t = R.table_1(store)
    disp = t.display
    methods = disp["Method"].tolist()
    assert methods[-5:] == [f"[ref] {r}" for r in R.REFERENCE_ROWS] and methods[9] == "(j) DML+OA"
    ref = disp.set_index("Method").loc["[ref] nearest"]
    assert ref["RMSE ours"] == "500.00" and ref["RMSE paper"] == R.MISSING
    assert t.value("CoarseNet only (DML)", "RMSE") == pytest.approx(730.0)
    assert t.value("CoarseNet only (DML)", "RMSE", which="n_seeds") == 2
    assert disp.set_index("Method").loc["[ref] CoarseNet only (BML)", "RMSE ours"] == R.MISSING
    assert t.numeric["reference"].sum() == 5 * 4 and not t.numeric.loc[t.numeric["reference"], "star"].any()
    # the fills beat every method here, yet DML+OA is still "lowest" in the summary and claim 4
    assert "DML+OA has the lowest error (per metric column) in 4" in t.summary
    c4 = next(c for c in R.claims_from_tables({"table_1": t, "table_2": R.table_2(store), "table_3": R.table_3(store),
                                               "table_5": R.table_5(store)}, real=False) if c["id"] == "4")
    # one unit per cell here (no per-video values, one seed): the CI claim cannot be decided, the strict rank of the
    # means puts DML+OA first; neither compares with a reference row
    assert c4["verdict"] == "n/a" and c4["means"].startswith("DML+OA RMSE rank 1/10")
    assert "nearest" not in c4["evidence"] + c4["means"] and "CoarseNet only" not in c4["evidence"] + c4["means"]
    assert "nearest" in t.caption and "Reference cells in the store: 16/20" in t.caption
    # the same fills appear in Table II (same target frames); its CoarseNet rows are the void models'
    store2 = _table_1_store([_row("CoarseNet only (L_f)", 900.0, source="void", train_density=math.nan)])
    t2 = R.table_2(store2)
    assert t2.value("nearest", "RMSE") == 500.0 and t2.value("CoarseNet only (L_f)", "RMSE") == 900.0


def test_table_5_reference_rows_mean_and_std_over_conditions():
    from metacomp_lite.reporting import paper_numbers as P

    conds = list(P.CONDITIONS)
    vals = {c: 1000.0 + 10 * i for i, c in enumerate(conds)}
    rows = [_row("nearest", vals[c], source="none", target="vkitti2", train_density=math.nan, test_density=0.05,
                 condition=c) for c in conds]
    rows += [_row("CoarseNet only (L_f)", 2000.0, source="kitti", target="vkitti2", train_density=math.nan,
                  test_density=0.05, condition=c) for c in conds]
    t = R.table_5(pd.DataFrame(rows))
    assert t.value("nearest", "Fog") == vals["fog"]
    assert t.value("nearest", R.MEAN_COL) == pytest.approx(np.mean(list(vals.values())))
    assert t.value("nearest", R.STD_COL) == pytest.approx(np.std(list(vals.values()), ddof=1))
    assert t.value("CoarseNet only (L_f)", R.STD_COL) == pytest.approx(0.0)
    assert math.isnan(t.value("nearest", R.MEAN_COL, which="paper"))
    assert t.display["Method"].tolist()[-5:] == [f"[ref] {r}" for r in R.REFERENCE_ROWS]


def test_figures_5_and_6_draw_the_references_as_horizontal_lines(tmp_path):
    from metacomp_lite.reporting import paper_figures as F

    def frames(values):
        return pd.DataFrame({"video": ["s"] * len(values), "index": range(len(values)), "rmse": values})

    curves = {lab: frames([1000.0 + i, 1100.0, 1200.0]) for i, lab in enumerate(F.CURVE_LABELS)}
    refs = {"nearest": frames([500.0, 700.0, 600.0]), "classical": 450.0, "CoarseNet only (L_f)": frames([800.0] * 3),
            "CoarseNet only (DML)": frames([900.0] * 3)}
    fig5 = F.figure_5(curves, "s", references=refs)

    def flat(ax):
        return sorted(float(l.get_ydata()[0]) for l in ax.get_lines() if len(set(l.get_ydata())) == 1)

    assert flat(fig5.axes[0]) == [450.0, 600.0, 800.0]  # panel (a): L_f: the fills and L_f's CoarseNet map
    assert flat(fig5.axes[1]) == [450.0, 600.0, 900.0]  # panel (b): DML
    assert flat(fig5.axes[2]) == [450.0, 600.0, 800.0, 900.0]
    fig6 = F.figure_6(curves, "s", references=refs)
    assert len(fig6.axes[0].get_lines()) == 2 * len(F.CURVE_LABELS) + 4
    assert len(F.figure_5(curves, "s").axes[0].get_lines()) == 2  # no references: the paper's figure
    # the store reader: fills from their source-free rows, CoarseNet maps from the table's cell
    (tmp_path / "store" / "frames").mkdir(parents=True)
    store = _table_1_store()
    for lab in ("nearest", "classical", "CoarseNet only (L_f)", "CoarseNet only (DML)"):
        frames([1.0, 2.0]).to_csv(tmp_path / "store" / "frames" / f"{lab}.csv", index=False)
    got = F.reference_frames_from_store(store, tmp_path)
    assert list(got) == list(F.REFERENCE_LINES)
    assert F.reference_level(got["nearest"], "s") == 1.5


def test_a_test_density_that_thins_nothing_copies_its_native_twin_and_one_that_thins_is_evaluated(tmp_path):
    from fixtures import write_kitti_tree

    from metacomp_lite import experiments as X
    from metacomp_lite.study import scheduler as S

    write_kitti_tree(tmp_path / "kitti", drives={"2011_09_26_drive_0001_sync": range(5, 9)}, size=(24, 40))
    roots = {"kitti": tmp_path / "kitti"}
    native = dict(method="nearest", oa=False, target="kitti")
    loose, tight = dict(native, test_density=0.9), dict(native, test_density=0.1)  # the maps cover ~30 %

    # the loose density evaluated on its own, in a store without its native twin: the real computation
    alone_ctx = X.context("smoke", tmp_path / "alone", roots=roots, progress=False)
    alone = X.evaluate_cells(alone_ctx, [loose]).iloc[0]
    assert alone["seconds"] > 0

    ctx = X.context("smoke", tmp_path / "out", roots=roots, progress=False)
    got = X.evaluate_cells(ctx, [native, loose, tight])
    keys = [X.cell_spec(ctx, **c)["key"] for c in (native, loose, tight)]
    assert list(got["key"]) == keys and len(set(keys)) == 3  # every cell keeps its own key
    nat, cop, thin = (got.iloc[i] for i in range(3))
    assert cop["seconds"] == 0.0 and thin["seconds"] > 0  # the loose cell ran nothing, the tight one was evaluated
    for m in ("mae", "rmse", "imae", "irmse"):  # the copy is the computation itself, bit for bit
        assert cop[m] == nat[m] == alone[m]
    assert thin["rmse"] != nat["rmse"]  # thinning to 10 % changes the input, hence the fill
    assert cop["test_density"] == 0.9 and cop["label"] == "nearest"
    frames = (ctx.out / cop["frames_csv"]).read_text()
    assert cop["frames_csv"].endswith(f"{keys[1]}.csv") and frames == (ctx.out / nat["frames_csv"]).read_text()
    own = pd.read_csv(alone_ctx.out / alone["frames_csv"]).drop(columns="seconds")  # its wall times differ
    pd.testing.assert_frame_equal(pd.read_csv(ctx.out / cop["frames_csv"]).drop(columns="seconds"), own)

    # a later batch that asks for the loose cell alone finds its twin in the store and copies it
    again = X.context("smoke", tmp_path / "again", roots=roots, progress=False)
    X.evaluate_cells(again, [native])
    later = X.evaluate_cells(again, [loose]).iloc[0]
    assert later["seconds"] == 0.0 and later["rmse"] == nat["rmse"]
    cells = [native, loose, tight]
    specs = [X.cell_spec(ctx, **c) for c in cells]
    assert S.thinning_aliases(ctx, cells, specs, {keys[0]}) == {keys[1]: keys[0]}
    assert S.thinning_aliases(ctx, cells, specs, set()) == {}  # no twin to copy: evaluated
