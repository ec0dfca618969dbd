"""Properties of metacomp_lite.method.metrics: units, masks, and the per-video averaging of the paper."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

from metacomp_lite.method.metrics import depth_metrics, overall_means, video_means


def test_depth_metrics_hand_computation_with_masks():
    gt = np.array([[0.0, 2.0, 4.0], [10.0, 0.5, 50.0]])
    pred = np.array([[7.0, 2.5, 3.0], [10.0, 1.0, 40.0]])
    # all gt > 0: pixels (2.0, 2.5), (4.0, 3.0), (10, 10), (0.5, 1.0), (50, 40); gt = 0 pixel ignored
    err_mm = np.array([500.0, -1000.0, 0.0, 500.0, -10000.0])
    inv_km = np.array([1000 / 2.5 - 1000 / 2.0, 1000 / 3.0 - 1000 / 4.0, 0.0, 1000 / 1.0 - 1000 / 0.5, 1000 / 40 - 1000 / 50])
    m = depth_metrics(pred, gt)
    assert m["mae"] == pytest.approx(np.abs(err_mm).mean())
    assert m["rmse"] == pytest.approx(math.sqrt((err_mm**2).mean()))
    assert m["imae"] == pytest.approx(np.abs(inv_km).mean())
    assert m["irmse"] == pytest.approx(math.sqrt((inv_km**2).mean()))
    # range mask: 1 < gt < 20 keeps (2.0, 4.0, 10.0)
    m = depth_metrics(pred, gt, min_depth=1.0, max_depth=20.0)
    assert m["mae"] == pytest.approx((500 + 1000 + 0) / 3)
    assert m["imae"] == pytest.approx((100 + 1000 / 12) / 3)
    assert set(m) == {"mae", "rmse", "imae", "irmse"}


def test_units_one_metre_error_is_1000_mm():
    gt = np.full((4, 5), 10.0)
    m = depth_metrics(gt + 1.0, gt)
    assert m["mae"] == pytest.approx(1000.0) and m["rmse"] == pytest.approx(1000.0)
    # 1/11 m - 1/10 m = -1/110 1/m = -1000/110 1/km
    assert m["imae"] == pytest.approx(1000 / 110) and m["irmse"] == pytest.approx(1000 / 110)


def test_shapes_and_kinds_agree():
    rng = np.random.default_rng(0)
    gt = rng.uniform(1, 50, size=(6, 7)) * (rng.uniform(size=(6, 7)) > 0.3)
    pred = rng.uniform(1, 50, size=(6, 7))
    ref = depth_metrics(pred, gt)
    for p, g in (
        (pred[None], gt[None]),
        (pred[None, None], gt[None, None]),
        (torch.tensor(pred, dtype=torch.float32)[None, None], torch.tensor(gt, dtype=torch.float32)[None, None]),
    ):
        m = depth_metrics(p, g)
        for k in ref:
            assert m[k] == pytest.approx(ref[k], rel=1e-5)
    with pytest.raises(ValueError):
        depth_metrics(np.zeros((2, 1, 3, 3)), np.zeros((2, 1, 3, 3)))  # a batch, not one image
    with pytest.raises(ValueError):
        depth_metrics(np.zeros((3, 3)), np.zeros((3, 4)))


def test_no_valid_pixel_gives_nan():
    m = depth_metrics(np.ones((3, 3)), np.zeros((3, 3)))
    assert all(math.isnan(v) for v in m.values())
    m = depth_metrics(np.ones((3, 3)), np.full((3, 3), 5.0), max_depth=2.0)
    assert all(math.isnan(v) for v in m.values())


def test_non_positive_prediction_is_clamped_for_inverse_metrics():
    gt = np.array([[2.0, 4.0]])
    pred = np.array([[0.0, -1.0]])
    m = depth_metrics(pred, gt, min_pred=0.5)
    assert m["mae"] == pytest.approx((2000 + 5000) / 2)  # raw prediction for MAE/RMSE
    assert m["imae"] == pytest.approx(((2000 - 500) + (2000 - 250)) / 2)  # 1/0.5 m = 2000 1/km
    assert all(math.isfinite(v) for v in depth_metrics(pred, gt).values())


def _table():
    # video "a": 3 frames, video "b": 1 frame; an extra column is carried along and ignored
    return pd.DataFrame(
        {
            "video": ["a", "a", "b", "a"],
            "frame": [0, 1, 0, 2],
            "mae": [100.0, 200.0, 1000.0, 300.0],
            "rmse": [1.0, 2.0, 10.0, 3.0],
            "imae": [0.5, 0.5, 2.0, 0.5],
            "irmse": [4.0, 4.0, 8.0, 1.0],
            "condition": ["x", "x", "y", "x"],
        }
    )


def test_video_means_hand_computation():
    vm = video_means(_table())
    assert list(vm["video"]) == ["a", "b"]
    a = vm.set_index("video").loc["a"]
    assert a["mae"] == pytest.approx(200.0) and a["rmse"] == pytest.approx(2.0)
    assert a["imae"] == pytest.approx(0.5) and a["irmse"] == pytest.approx(3.0)
    assert a["n_frames"] == 3
    assert vm.set_index("video").loc["b", "n_frames"] == 1


def test_overall_means_is_mean_of_video_means_not_pooled():
    frames = _table()
    om = overall_means(frames)
    assert om["mae"] == pytest.approx((200.0 + 1000.0) / 2)
    assert om["rmse"] == pytest.approx((2.0 + 10.0) / 2)
    assert om["irmse"] == pytest.approx((3.0 + 8.0) / 2)
    assert om["n_videos"] == 2 and om["n_frames"] == 4
    assert frames["mae"].mean() == pytest.approx(400.0) != om["mae"]  # the pooled mean differs


def test_nan_frames_and_bad_tables():
    frames = _table()
    frames.loc[1, "mae"] = np.nan
    assert video_means(frames).set_index("video").loc["a", "mae"] == pytest.approx(200.0)
    assert math.isnan(video_means(frames, skipna=False).set_index("video").loc["a", "mae"])
    with pytest.raises(ValueError, match="rmse"):
        video_means(frames.drop(columns=["rmse"]))
    with pytest.raises(ValueError):
        overall_means(frames.iloc[:0])
