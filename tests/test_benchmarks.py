"""benchmarks/run_all.py in a tiny smoke mode: the JSON files, their ratio keys, and that every ratio is
recomputed from the samples it reports (no timing assertions)."""

from __future__ import annotations

import json
import math
import statistics
import sys
from pathlib import Path

import torch

BENCH_DIR = Path(__file__).resolve().parents[1] / "benchmarks"

EXPECTED = {
    "bench_data": {"gen_vkitti2_over_lf_frame", "gen_kitti_over_lf_frame", "gen_void_over_lf_frame"},
    "bench_train": {"bml_2nd_over_lf", "bml_1st_over_lf", "dml_2nd_over_lf", "dml_1st_over_lf",
                    "dml_training_peak_gib"},
    "bench_online": {"dml_step_over_inference", "lf_step_over_inference"},
}


def _paired(res: dict, num: str, den: str) -> float:
    """Median over rounds of (median numerator sample / median denominator sample) of that round."""
    rn, rd = res["measurements"][num]["rounds"], res["measurements"][den]["rounds"]
    assert len(rn) == len(rd) == 1  # --repeats 1
    return statistics.median(statistics.median(a) / statistics.median(b) for a, b in zip(rn, rd))


def test_run_all_smoke_writes_finite_ratios(tmp_path):
    session_threads = torch.get_num_threads()
    sys.path.insert(0, str(BENCH_DIR))
    try:
        import run_all  # noqa: PLC0415 - benchmarks/ is not a package

        H, W = 16, 32
        status = run_all.main(["--profile", "smoke", "--repeats", "1", "--warmup", "0", "--threads", "1",
                               "--height", str(H), "--width", str(W), "--batch", "1", "--model-width", "0.0625",
                               "--memory-steps", "1", "--online-frames", "2", "--compile-timeout", "1",
                               "--out", str(tmp_path)])
    finally:
        sys.path.remove(str(BENCH_DIR))
        torch.set_num_threads(session_threads)  # run_all sets 1 thread (fast on a loaded machine); restore
    assert status == 0

    results = {name: json.loads((tmp_path / f"{name}.json").read_text()) for name in EXPECTED}
    for name, res in results.items():
        for key in ("profile", "torch", "threads", "device", "measurements", "ratios", "goals", "meets_goal"):
            assert key in res, (name, key)
        assert res["profile"] == "smoke" and res["threads"] == 1 and res["torch"] == torch.__version__
        assert set(res["ratios"]) >= EXPECTED[name], (name, sorted(res["ratios"]))
        for key, value in {**res["ratios"], **res["ratios_min"]}.items():
            assert math.isfinite(value) and value > 0, (name, key, value)
        for key, m in res["measurements"].items():
            assert m["unit"] and math.isfinite(m["value"]), (name, key)
        # a goal is met when both estimators meet it and agree within 25 %; meets_goal is the conjunction
        assert set(res["goals"]) == EXPECTED[name]
        for k, g in res["goals"].items():
            r, rmin = res["ratios"][k], res["ratios_min"].get(k, res["ratios"][k])
            agree = 0.8 <= r / rmin <= 1.25
            assert (k not in res["unreliable"]) is agree
            assert res["meets"][k] is (r <= g["max"] and rmin <= g["max"] and agree)
        assert res["meets_goal"] is all(res["meets"].values())
        assert res["reliable"] is (not res["unreliable"])

    # every timing ratio is recomputed from the samples its measurements report
    data, train, onl = results["bench_data"], results["bench_train"], results["bench_online"]
    assert data["settings"]["batch"] == 1 and train["settings"]["height"] == H and train["settings"]["width"] == W
    for world in ("vkitti2", "kitti", "void"):
        num, den = f"gen_{world}_per_frame", "lf_step_per_frame"
        assert math.isclose(data["ratios"][f"gen_{world}_over_lf_frame"], _paired(data, num, den), rel_tol=1e-9)
        want_min = min(data["measurements"][num]["samples"]) / min(data["measurements"][den]["samples"])
        assert math.isclose(data["ratios_min"][f"gen_{world}_over_lf_frame"], want_min, rel_tol=1e-9)
    vk = data["settings"]["worlds"]["vkitti2"]
    assert data["measurements"]["gen_vkitti2_per_frame"]["frames_per_run"] == (
        vk["scenes"] * vk["frames"] * len(vk["conditions"]))  # six conditions = six frames
    for k in ("bml_2nd", "bml_1st", "dml_2nd", "dml_1st"):
        assert math.isclose(train["ratios"][f"{k}_over_lf"], _paired(train, f"{k}_step", "lf_step"), rel_tol=1e-9)
    for mode in ("dml", "lf"):
        got = onl["ratios"][f"{mode}_step_over_inference"]
        assert math.isclose(got, _paired(onl, f"{mode}_frame", "inference"), rel_tol=1e-9)
    assert len(onl["measurements"]["dml_frame"]["samples"]) == 1  # 2 frames: frame 0 is not adapted

    # memory: a peak is at least the resident size before the steps; the training peak adds the frame cache,
    # which holds at least image + sparse + gt (float32) of every frame of the vkitti-like world
    peak = train["measurements"]["dml_peak_rss"]
    assert peak["value"] >= peak["rss_before_steps_gib"] > 0.01
    cache = train["measurements"]["frame_cache"]
    assert cache["frames"] == vk["scenes"] * vk["frames"] * len(vk["conditions"])
    assert cache["bytes_per_frame"] >= (3 + 1 + 1) * vk["height"] * vk["width"] * 4
    assert math.isclose(train["ratios"]["dml_training_peak_gib"], peak["value"] + cache["value"], rel_tol=1e-9)


    # throughput (no goals): every contender's step time and identity, speed-ups recomputed from the samples,
    # and torch.compile's time-out recorded as a failure instead of raised
    thr = json.loads((tmp_path / "bench_throughput.json").read_text())
    assert thr["profile"] == "smoke" and thr["threads"] == 1 and thr["goals"] == {}
    m = thr["measurements"]
    # channels_last runs in a worker whose crash (torch 2.15 corrupted the heap at 64x224) is recorded instead
    assert ("channels_last_1t" in m) != ("channels_last_1t_failure" in m)
    for name in ("eager_1t", "no_range_check_1t", "no_nan_fill_1t", "workers_1x1", "passive_1t"):
        assert m[name]["unit"] == "s/step" and m[name]["steps_per_second"] > 0, name
        assert isinstance(m[name]["bit_identical"], bool), name
    for name in ("eager_1t", "no_range_check_1t", "no_nan_fill_1t", "workers_1x1", "passive_1t"):
        assert m[name]["bit_identical"] and m[name]["loss_identical"], name  # same numbers, other speed
    assert m["workers_1x1"]["threads"] == [1] and m["passive_1t"]["omp_wait_policy"] == "PASSIVE"
    for key, (num, den) in {"speedup_no_nan_fill": ("eager_1t", "no_nan_fill_1t"),
                            "speedup_workers_1x1_over_1t": ("eager_1t", "workers_1x1"),
                            "range_check_share": ("image_range_check", "eager_1t")}.items():
        assert math.isclose(thr["ratios"][key], _paired(thr, num, den), rel_tol=1e-9), key
    for value in {**thr["ratios"], **thr["ratios_min"]}.values():
        assert math.isfinite(value) and value > 0
    comp = m["compile"]
    assert comp["ok"] is False and "within 1 s" in comp["error"] and "speedup_compile" not in thr["ratios"]
