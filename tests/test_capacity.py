"""Properties of metacomp_lite.reporting.depthnet_figures: DepthNet's gain per target from the store, the capacity figure."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from metacomp_lite.reporting.depthnet_figures import (depthnet_gain, depthnet_gain_seeds, figure_capacity,
                                                      figure_depthnet_gain, write_capacity_figure)

CONDS = ("clone", "fog", "morning", "overcast", "rain", "sunset")


def _row(label, rmse, *, source, target, train_density=0.05, test_density=math.nan, condition="", seed=0):
    return {"key": f"{label}-{source}-{target}-{condition}-{seed}", "label": label, "method": label,
            "use_coarse": True, "oa": False, "source": source, "train_density": train_density, "target": target,
            "test_density": test_density, "condition": condition, "seed": seed, "mae": rmse / 3, "rmse": rmse,
            "imae": 1.0, "irmse": 1.0, "n_videos": 1, "n_frames": 10, "skipped": 0, "frames_csv": "", "run_dir": "",
            "seconds": 1.0}


def _store():
    rows = []
    for seed, final in ((0, 900.0), (1, 700.0)):  # Table I at two seeds: mean final 800, coarse 1000
        rows += [_row("L_f", final, source="vkitti2", target="kitti", seed=seed),
                 _row("CoarseNet only (L_f)", 1000.0, source="vkitti2", target="kitti", seed=seed)]
    rows += [_row("nearest", 1200.0, source="none", target="kitti", train_density=math.nan),
             _row("classical", 1100.0, source="none", target="kitti", train_density=math.nan)]
    for i, c in enumerate(CONDS):  # Table V: final worse than coarse by 10 % on average
        rows += [_row("L_f", 1100.0 + 10 * i, source="kitti", target="vkitti2", train_density=math.nan,
                      test_density=0.05, condition=c),
                 _row("CoarseNet only (L_f)", 1000.0 + 10 * i, source="kitti", target="vkitti2",
                      train_density=math.nan, test_density=0.05, condition=c),
                 _row("nearest", 1050.0, source="none", target="vkitti2", train_density=math.nan, test_density=0.05,
                      condition=c)]
    return pd.DataFrame(rows)


def test_gain_is_one_minus_final_over_coarse_per_target_averaged_over_seeds_and_conditions():
    g = depthnet_gain(_store()).set_index(["target", "metric"])
    t1 = g.loc[("Table I: kitti-like val", "rmse")]
    assert t1["final"] == pytest.approx(800.0) and t1["coarse"] == pytest.approx(1000.0)
    assert t1["gain_pct"] == pytest.approx(20.0) and t1["final_over_nearest"] == pytest.approx(800 / 1200)
    assert t1["classical"] == pytest.approx(1100.0)
    assert g.loc[("Table I: kitti-like val", "mae"), "final"] == pytest.approx(800.0 / 3)
    t5 = g.loc[("Table V: kitti -> vkitti-like Scene01", "rmse")]
    assert t5["final"] == pytest.approx(1125.0) and t5["coarse"] == pytest.approx(1025.0)
    assert t5["gain_pct"] < 0  # DepthNet worse than its input map there
    assert math.isnan(g.loc[("Table I: real KITTI", "rmse"), "final"])  # not in the store: NaN, no invented number
    assert math.isnan(t1["gated"]) and math.isnan(t1["gain_gated_pct"])
    fig = figure_depthnet_gain(depthnet_gain(_store()))
    assert len(fig.axes) == 2 and len(fig.axes[0].patches) == 2 * 4  # coarse and final bars of 4 targets
    gated = pd.concat([_store(), pd.DataFrame([_row("L_f (gated)", 950.0, source="vkitti2", target="kitti", seed=s)
                                               for s in (0, 1)])], ignore_index=True)
    t1g = depthnet_gain(gated).set_index(["target", "metric"]).loc[("Table I: kitti-like val", "rmse")]
    assert t1g["gated"] == pytest.approx(950.0) and t1g["gain_gated_pct"] == pytest.approx(5.0)
    assert t1g["gated_over_nearest"] == pytest.approx(950 / 1200)
    assert len(figure_depthnet_gain(depthnet_gain(gated)).axes[0].patches) == 3 * 4  # a gated bar beside them


def test_gain_per_seed_has_a_t_interval_over_the_trained_models_and_is_judged_against_each_targets_bar(tmp_path):
    from scipy import stats

    from metacomp_lite.reporting.many_seeds import GAIN_TABLE_NAME, _gain_markdown

    rows = []
    for seed, final, coarse in ((0, 900.0, 1000.0), (1, 880.0, 1000.0), (2, 850.0, 1000.0), (3, 700.0, 1000.0)):
        rows += [_row("L_f", final, source="vkitti2", target="kitti", seed=seed),
                 _row("CoarseNet only (L_f)", coarse, source="vkitti2", target="kitti", seed=seed)]
    for seed, final in ((0, 1050.0), (1, 1040.0), (2, 1045.0)):  # real frames: worse than the map at every seed
        rows += [_row("L_f", final, source="vkitti2", target="kitti_real", seed=seed),
                 _row("CoarseNet only (L_f)", 1000.0, source="vkitti2", target="kitti_real", seed=seed)]
    rows.append(_row("L_f", 500.0, source="vkitti2", target="kitti_real", seed=3))  # no map at seed 3: left out
    g = depthnet_gain_seeds(pd.DataFrame(rows), [0, 1, 2, 3, 4]).set_index("target")
    k = g.loc["Table I: kitti-like val"]
    per = [10.0, 12.0, 15.0, 30.0]  # 100 (1 - final / coarse) by hand
    half = stats.t.ppf(0.975, 3) * pd.Series(per).std(ddof=1) / 2
    assert k["seeds"] == 4 and k["gain_pct"] == pytest.approx(16.75)
    assert (k["lo"], k["hi"]) == (pytest.approx(16.75 - half), pytest.approx(16.75 + half))
    assert k["gain_of_means_pct"] == pytest.approx(100 * (1 - 832.5 / 1000))
    assert k["bar_pct"] == 10.0 and k["vs_zero"] == "above" and k["per_seed"] == "+10.00 +12.00 +15.00 +30.00"
    assert k["vs_bar"] == "undecided"  # 16.75 +- 14.4: above 0, not above 10
    r = g.loc["Table I: real KITTI"]  # -5, -4, -4.5 %: -4.5 +- t(2) 0.5 / sqrt(3) = [-5.74, -3.26]
    assert r["seeds"] == 3 and r["gain_pct"] == pytest.approx(-4.5) and r["bar_pct"] == 0.0
    assert r["hi"] == pytest.approx(-4.5 + stats.t.ppf(0.975, 2) * 0.5 / 3 ** 0.5)
    assert r["vs_bar"] == r["vs_zero"] == "below"
    three = depthnet_gain_seeds(pd.DataFrame(rows), [0, 1, 2], bars={"Table I: kitti-like val": 5.0})
    assert three.set_index("target").loc["Table I: kitti-like val", "vs_bar"] == "above"  # 12.33 +- 6.25 > 5
    assert "| Table I: real KITTI | final | rmse | 3 |" in _gain_markdown(g.reset_index())
    assert set(g["output"]) == {"final"}  # no gated cell in the store: no gated row
    for seed, gated in ((0, 1000.0), (1, 995.0), (2, 1010.0)):  # the gate on the real frames: 0, +0.5, -1 %
        rows.append(_row("L_f (gated)", gated, source="vkitti2", target="kitti_real", seed=seed))
    both = depthnet_gain_seeds(pd.DataFrame(rows), [0, 1, 2, 3, 4]).set_index(["target", "output"])
    gr = both.loc[("Table I: real KITTI", "gated")]
    assert gr["seeds"] == 3 and gr["gain_pct"] == pytest.approx(-0.5 / 3) and gr["final"] == pytest.approx(3005.0 / 3)
    assert gr["vs_zero"] == "undecided" and gr["per_seed"] == "+0.00 +0.50 -1.00"
    assert both.loc[("Table I: real KITTI", "final"), "gain_pct"] == pytest.approx(-4.5)  # the ungated row unchanged
    assert ("Table I: kitti-like val", "gated") not in both.index
    assert "| Table I: real KITTI | gated | rmse | 3 |" in _gain_markdown(both.reset_index())
    assert GAIN_TABLE_NAME == "table_depthnet_gain_seeds"
    with pytest.raises(ValueError, match="one-condition target"):
        depthnet_gain_seeds(pd.DataFrame(rows), [0], targets=("Table V: kitti -> vkitti-like Scene01",))


def test_capacity_figure_writes_png_pdf_and_the_curve_with_its_provenance(tmp_path):
    curves = pd.DataFrame([{"name": n, "width": w, "step": s, "train_cpu_s": c * s, "rmse_final": 3000 - s,
                            "mae_final": 1000.0, "rmse_coarse": 3000.0, "mae_coarse": 1100.0, "rmse_nearest": 3300.0}
                           for n, w, c in (("base", 0.125, 0.3), ("width0.25", 0.25, 0.9)) for s in (50, 100)])
    assert len(figure_capacity(curves).axes[0].get_lines()) == 5  # 2 widths x (final, coarse) + nearest
    src = tmp_path / "curves.csv"
    curves.to_csv(src, index=False)
    paths = write_capacity_figure(src, tmp_path / "figs")
    assert sorted(p.suffix for p in paths) == [".csv", ".pdf", ".png"]
    text = (tmp_path / "figs" / "figure_capacity.csv").read_text()
    assert text.startswith("# ") and "depthnet_factors.py" in text.splitlines()[0]
    back = pd.read_csv(tmp_path / "figs" / "figure_capacity.csv", comment="#")
    pd.testing.assert_frame_equal(back, curves)
    write_capacity_figure(src, tmp_path / "figs", recipe="scan source, CoarseNet at 3x")
    first = (tmp_path / "figs" / "figure_capacity.csv").read_text().splitlines()[0]
    assert "depthnet_factors.py" in first and first.endswith("Recipe: scan source, CoarseNet at 3x")
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "figs" / "figure_capacity.csv", comment="#"), curves)


def test_the_factor_scripts_seed_option_keeps_seed_zeros_folders_and_names_the_others(tmp_path, monkeypatch):
    import importlib.util

    from metacomp_lite import experiments as X

    spec = importlib.util.spec_from_file_location("depthnet_factors", X.REPO_ROOT / "scripts" / "depthnet_factors.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ctx = X.context("quick", tmp_path, device="cpu", progress=False)
    base = mod.run_arguments(ctx, "scan", tmp_path)
    assert base["seed"] == 0 and not str(base["out_dir"]).endswith("-s0")  # the folders measured before the option
    monkeypatch.setattr(mod, "SEED", 2)
    other = mod.run_arguments(ctx, "scan", tmp_path)
    assert other["seed"] == 2 and str(other["out_dir"]) == str(base["out_dir"]) + "-s2"
    assert {k: v for k, v in other.items() if k not in ("seed", "out_dir")} == \
        {k: v for k, v in base.items() if k not in ("seed", "out_dir")}  # nothing else changes with the seed


def test_the_factor_scripts_recipe_run_is_the_quick_profiles_l_f_run_and_its_variants_change_one_thing(tmp_path):
    """``recipe+coarse3e-3`` (the capacity curve's width 1/4) must train what the main job's L_f run trains; the width
    and supervised variants differ from it only in the width or the loss."""
    import importlib.util

    from metacomp_lite import experiments as X
    from metacomp_lite.study import run_specs as specs

    spec = importlib.util.spec_from_file_location("depthnet_factors", X.REPO_ROOT / "scripts" / "depthnet_factors.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    job = X.context("quick", tmp_path, device="cpu", progress=False)
    main_job = specs.train_arguments(job.profile, method="lf", data=specs.source_spec(job, "vkitti2", None),
                                     out_dir=tmp_path / "main", seed=0, device="cpu")
    assert main_job["lr_scale"] == {"coarse": 3.0} and main_job["data"]["options"]["sparse_pattern"] == "scan"
    ctx = X.context("quick", tmp_path, device="cpu", progress=False)
    ctx.profile["data"]["vkitti2_source_pattern"] = "binomial"  # as the script's main() sets its base
    own = ("out_dir", "keep_steps", "progress")
    recipe = mod.run_arguments(ctx, "recipe+coarse3e-3", tmp_path)
    assert {k: v for k, v in recipe.items() if k not in own} == {k: v for k, v in main_job.items() if k not in own}
    scan = mod.run_arguments(ctx, "scan", tmp_path)  # the factors' one-rate base: the comparison can fail
    assert "lr_scale" not in scan and {k: v for k, v in scan.items() if k not in own} != \
        {k: v for k, v in main_job.items() if k not in own}
    # the rows measured before the profile widened still train their own networks: width 1/8, pose scale 0.01
    assert {k: scan["model_config"][k] for k in ("width", "pose_scale")} == {"width": 0.125, "pose_scale": 0.01}
    widths = {n: mod.run_arguments(ctx, n, tmp_path)["model_config"]["width"] for n in mod.WIDTH_RUNS}
    assert widths == {"base": 0.125, "width0.25": 0.25, "width0.5": 0.5}
    for name, changed in (("recipe+coarse3e-3+width0.125", {"model_config"}), ("recipe+coarse3e-3+width0.5",
                          {"model_config"}), ("recipe+coarse3e-3+gt", {"loss_kwargs"}),
                          ("recipe+coarse3e-3+steps600", {"steps"})):
        other = mod.run_arguments(ctx, name, tmp_path)
        differ = {k for k in set(other) | set(recipe) if k not in own and other.get(k) != recipe.get(k)}
        assert differ == changed, name
    assert mod.run_arguments(ctx, "recipe+coarse3e-3+width0.5", tmp_path)["model_config"]["width"] == 0.5
