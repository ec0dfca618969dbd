"""Depth-completion error metrics (KITTI units) and the paper's per-video averaging.

* :func:`depth_metrics` — MAE and RMSE in millimetres, iMAE and iRMSE in 1/km, for one image.
* :func:`video_means` — one row per video: the mean over its frames.
* :func:`overall_means` — the mean over videos of the per-video means (paper Sec. IV-C: "the average
  score on all the frames as our evaluation indicator for a video and ... the average score of all
  videos as our final result"), which differs from a pooled mean over all frames when videos differ in
  length.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import torch

__all__ = ["METRIC_NAMES", "depth_metrics", "count_valid_gt", "video_means", "overall_means"]

METRIC_NAMES = ("mae", "rmse", "imae", "irmse")


def as_depth_map(x, what: str, *, dtype=np.float64) -> np.ndarray:
    """One ``(H,W)`` numpy copy of a depth map given as ``(H,W)``, ``(1,H,W)`` or ``(1,1,H,W)``, torch or numpy.

    Args:
        x: the map (any unit; the values are only cast).
        what: names the map in the error, e.g. ``"depth_metrics: pred"``.
        dtype: the numpy dtype of the copy.
    Raises:
        ValueError: for any other shape.
    """
    if torch.is_tensor(x):
        x = x.detach().to("cpu", torch.float64).numpy()  # via float64: bf16 / fp16 tensors have no numpy twin
    arr = np.array(x, dtype=dtype)  # a copy: the caller's map is never modified
    shape = arr.shape
    while arr.ndim > 2 and arr.shape[0] == 1:
        arr = arr[0]
    if arr.ndim != 2:
        raise ValueError(f"{what}: expected one depth map of shape (H,W), (1,H,W) or (1,1,H,W), got {shape}")
    return arr


def _valid_mask(g: np.ndarray, min_depth: float, max_depth: float | None) -> np.ndarray:
    """The pixels that are scored: ``g > 0`` and ``g > min_depth`` and (when given) ``g < max_depth`` (metres)."""
    mask = (g > 0) & (g > min_depth)
    if max_depth is not None:
        mask &= g < max_depth
    return mask


def count_valid_gt(gt, min_depth: float = 0.0, max_depth: float | None = None) -> int:
    """How many ground-truth pixels :func:`depth_metrics` scores (the same rule); 0: the frame is unscored.

    Args:
        gt: ground-truth depth in metres (0 = none), shape ``(H,W)``, ``(1,H,W)`` or ``(1,1,H,W)``.
        min_depth, max_depth: the evaluated range in metres (exclusive), as for :func:`depth_metrics`.
    Returns:
        The number of valid pixels (an int).
    """
    return int(_valid_mask(as_depth_map(gt, "count_valid_gt: gt"), min_depth, max_depth).sum())


def depth_metrics(pred, gt, min_depth: float = 0.0, max_depth: float | None = None, *, min_pred: float = 1e-3) -> dict:
    """Errors of one predicted depth map against ground truth.

    Valid pixels: ``gt > 0`` and ``gt > min_depth`` and (when given) ``gt < max_depth``.

    * ``mae = mean|p - g|``, ``rmse = sqrt(mean (p - g)^2)`` in **millimetres** (p, g in mm);
    * ``imae = mean|1/p - 1/g|``, ``irmse = sqrt(mean (1/p - 1/g)^2)`` in **1/km** (p, g in km).

    A prediction below ``min_pred`` (including 0 and negative values) at a valid pixel enters the inverse
    metrics as ``min_pred`` (1/1e-3 m = 1e6 1/km: a large but finite penalty); MAE and RMSE use it as is.

    Args:
        pred: predicted depth in metres, torch or numpy, shape ``(H,W)``, ``(1,H,W)`` or ``(1,1,H,W)``.
        gt: ground-truth depth in metres, same shape (0 = no ground truth).
        min_depth: lower bound of the evaluated range (metres, exclusive).
        max_depth: upper bound (metres, exclusive); None = no upper bound.
        min_pred: clamp of the prediction for the inverse metrics (metres, > 0).

    Returns:
        ``{"mae", "rmse", "imae", "irmse"}`` as Python floats; all NaN when no pixel is valid.
    """
    p = as_depth_map(pred, "depth_metrics: pred")
    g = as_depth_map(gt, "depth_metrics: gt")
    if p.shape != g.shape:
        raise ValueError(f"depth_metrics: pred {p.shape} and gt {g.shape} must have the same shape")
    if not min_pred > 0:
        raise ValueError(f"depth_metrics: min_pred must be > 0, got {min_pred}")
    mask = _valid_mask(g, min_depth, max_depth)
    if not mask.any():
        return {k: math.nan for k in METRIC_NAMES}
    p, g = p[mask], g[mask]
    err_mm = (p - g) * 1000.0
    inv_err_km = 1.0 / (np.maximum(p, min_pred) / 1000.0) - 1.0 / (g / 1000.0)
    return {
        "mae": float(np.mean(np.abs(err_mm))),
        "rmse": float(np.sqrt(np.mean(err_mm**2))),
        "imae": float(np.mean(np.abs(inv_err_km))),
        "irmse": float(np.sqrt(np.mean(inv_err_km**2))),
    }


def _check_frames(frames, metrics, fn: str) -> None:
    if not isinstance(frames, pd.DataFrame):
        raise ValueError(f"{fn}: expected a pandas DataFrame, got {type(frames).__name__}")
    missing = [c for c in ("video", *metrics) if c not in frames.columns]
    if missing:
        raise ValueError(f"{fn}: frame table lacks columns {missing} (has {list(frames.columns)})")
    if len(frames) == 0:
        raise ValueError(f"{fn}: frame table is empty")


def video_means(frames: pd.DataFrame, *, metrics=METRIC_NAMES, skipna: bool = True) -> pd.DataFrame:
    """Per-video mean of the per-frame metrics.

    Args:
        frames: one row per evaluated frame with columns ``video``, ``frame`` and the metric columns (extra
            columns are allowed and ignored).
        metrics: the metric columns to average.
        skipna: ignore NaN metric values (frames without valid ground truth) inside a video's mean.

    Returns:
        DataFrame with one row per video (in order of first appearance): ``video``, the metric means and
        ``n_frames`` (number of rows of that video).
    """
    metrics = list(metrics)
    _check_frames(frames, metrics, "video_means")
    g = frames.groupby("video", sort=False)
    means = g[metrics].mean(numeric_only=False) if skipna else g[metrics].agg(lambda s: s.mean(skipna=False))
    means["n_frames"] = g.size()
    return means.reset_index()


def overall_means(frames: pd.DataFrame, *, metrics=METRIC_NAMES, skipna: bool = True) -> dict:
    """The paper's final score: the mean over videos of each video's mean over its frames.

    Args:
        frames: per-frame table as for :func:`video_means`.
        metrics: the metric columns to average.
        skipna: as for :func:`video_means` (and across videos).

    Returns:
        ``{metric: float, ..., "n_videos": int, "n_frames": int}``.
    """
    vm = video_means(frames, metrics=metrics, skipna=skipna)
    result = {m: float(vm[m].mean(skipna=skipna)) for m in metrics}
    result["n_videos"] = int(len(vm))
    result["n_frames"] = int(vm["n_frames"].sum())
    return result
