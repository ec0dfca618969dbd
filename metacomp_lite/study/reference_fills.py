"""Reference rows that need no learning: the nearest sparse point and a classical morphological fill.

The tables put these beside the paper's methods (docs/decisions.md, "Reference rows") so that a learned completion can
be read against what interpolation alone achieves on the same frames:

* :func:`nearest_fill` — every pixel takes the depth of its nearest sparse point (Euclidean, in pixels).
* :func:`classical_fill` — a morphological fill in the spirit of Ku et al. 2018, "In Defense of Classical Image
  Processing: Fast Depth Completion on the CPU" (IP-Basic's ``fill_in_fast`` with extrapolation): invert,
  dilate with a diamond, close, fill holes with larger dilations, extend the top values upwards, median blur,
  Gaussian (or bilateral) blur, invert back.
* :func:`evaluate_reference` — the evaluation tool for a reference: the same frames, the same per-frame scoring
  (:func:`metacomp_lite.method.online.score_frame`: the preset's ground-truth range and prediction clamp) and the same
  frame -> video -> overall averaging (:func:`metacomp_lite.method.metrics.video_means` / ``overall_means``) as
  :func:`metacomp_lite.method.online.evaluate`, with the same output. ``method="coarse"`` scores a model's CoarseNet
  map through :func:`metacomp_lite.method.online.evaluate` itself (``output="coarse"``).

Units: depth maps are **metres** in and **metres** out (0 = no measurement in the input); kernel sizes are
**pixels**. The choice of kernels for our small images is explained in docs/decisions.md ("Reference rows").
"""

from __future__ import annotations

import os
import time
from typing import Any, Iterable

import cv2
import numpy as np
import torch
from scipy import ndimage

from ..method.metrics import as_depth_map

__all__ = ["REFERENCE_METHODS", "DIAMOND_KERNEL_5", "nearest_fill", "classical_fill", "fill",
           "evaluate_reference"]

#: The reference methods :func:`evaluate_reference` knows; ``coarse`` needs a model.
REFERENCE_METHODS = ("nearest", "classical", "coarse")

#: IP-Basic's 5x5 diamond (the paper's best first dilation kernel).
DIAMOND_KERNEL_5 = np.array([[0, 0, 1, 0, 0],
                             [0, 1, 1, 1, 0],
                             [1, 1, 1, 1, 1],
                             [0, 1, 1, 1, 0],
                             [0, 0, 1, 0, 0]], dtype=np.uint8)

_EMPTY = 0.1  # IP-Basic's threshold in the inverted map: a value below it (metres) counts as empty


def _as_map(sparse: Any, fn: str) -> np.ndarray:
    """A float32 (H,W) copy of a depth map given as (H,W), (1,H,W) or (1,1,H,W), torch or numpy."""
    return as_depth_map(sparse, fn, dtype=np.float32)


def _valid(d: np.ndarray) -> np.ndarray:
    return np.isfinite(d) & (d > 0)


def nearest_fill(sparse: Any) -> np.ndarray:
    """Each pixel takes the depth of the nearest valid sparse point (Euclidean distance in pixels).

    Uses :func:`scipy.ndimage.distance_transform_edt` with ``return_indices``; a tie between equidistant points
    is broken by SciPy's fixed scan order (deterministic).

    Args:
        sparse: sparse depth in **metres** (0, negative or non-finite = no measurement), shape ``(H,W)``,
            ``(1,H,W)`` or ``(1,1,H,W)``, numpy or torch.
    Returns:
        ``(H,W)`` float32 dense depth in **metres**; every pixel holds the value of a sparse point, so the
        output is as finite and positive as the input points. A map without any valid point gives all zeros.
    """
    d = _as_map(sparse, "nearest_fill")
    valid = _valid(d)
    if not valid.any():
        return np.zeros_like(d)
    # the distance transform measures the distance to the nearest *zero* element: zeros where a point is
    _, (rows, cols) = ndimage.distance_transform_edt(~valid, return_distances=True, return_indices=True)
    return d[rows, cols].astype(np.float32)


def _full(k: int) -> np.ndarray:
    if k < 1:
        raise ValueError(f"classical_fill: kernel sizes must be >= 1 pixel, got {k}")
    return np.ones((k, k), dtype=np.uint8)


def _diamond(k: int) -> np.ndarray:
    """A diamond (L1 ball) of odd size ``k`` pixels; k = 5 is :data:`DIAMOND_KERNEL_5`."""
    if k < 1 or k % 2 == 0:
        raise ValueError(f"classical_fill: the diamond kernel needs an odd size >= 1 pixel, got {k}")
    r = k // 2
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    return (np.abs(x) + np.abs(y) <= r).astype(np.uint8)


def _median(d: np.ndarray, k: int) -> np.ndarray:
    if k <= 1:
        return d
    if k in (3, 5):  # OpenCV's float median supports these sizes only
        return cv2.medianBlur(d, k)
    return ndimage.median_filter(d, size=k, mode="nearest").astype(np.float32)


def classical_fill(sparse: Any, *, max_depth: float = 100.0, diamond_size: int = 5, close_size: int = 5,
                   fill_size: int = 7, large_fill_size: int = 31, extrapolate_top: bool = True,
                   median_size: int = 5, blur: str = "gaussian", blur_size: int = 5,
                   bilateral_sigma_depth: float = 1.5, bilateral_sigma_space: float = 2.0) -> np.ndarray:
    """Classical morphological depth completion after Ku et al. 2018 (IP-Basic ``fill_in_fast``, extrapolating).

    Steps, on the inverted map ``max_depth - d`` (so that a dilation, which keeps the largest value, lets the
    *nearer* surface win where points of two depths compete, as in IP-Basic):

    1. invert the valid points (depths at or beyond ``max_depth`` are first clipped to ``max_depth - 0.1`` m so
       that they stay valid);
    2. dilate with a ``diamond_size`` diamond;
    3. morphological closing with a full ``close_size`` square;
    4. holes (< 0.1 in the inverted map) take the value of a full ``fill_size`` dilation;
    5. with ``extrapolate_top``: above the top-most filled pixel of each column, the column takes that pixel's
       value; then the remaining holes take the value of a full ``large_fill_size`` dilation;
    6. median blur ``median_size``;
    7. ``blur="gaussian"``: a ``blur_size`` Gaussian (sigma from the size, OpenCV's rule) replaces the filled
       pixels only (holes stay holes); ``"bilateral"``: ``cv2.bilateralFilter(d, blur_size,
       bilateral_sigma_depth, bilateral_sigma_space)``; ``"none"``: no blur;
    8. invert back. Any pixel still empty (possible only when a region is farther than the large dilation
       from every point) takes the depth of the nearest filled pixel (:func:`nearest_fill`), so the output is
       positive everywhere whenever the input has a point.

    Args:
        sparse: sparse depth in **metres** (0, negative or non-finite = no measurement), ``(H,W)``,
            ``(1,H,W)`` or ``(1,1,H,W)``, numpy or torch.
        max_depth: the inversion constant in **metres** (IP-Basic: 100 m; the KITTI evaluation range's end).
        diamond_size, close_size, fill_size, large_fill_size, median_size, blur_size: kernel sizes in
            **pixels** (IP-Basic's defaults: 5, 5, 7, 31, 5, 5; see docs/decisions.md for why they suit our
            64x224 images at 5 % density).
        extrapolate_top: extend the top-most value of each column upwards, then the large fill (IP-Basic's
            ``extrapolate=True``).
        blur: ``"gaussian"`` (default), ``"bilateral"`` or ``"none"``.
        bilateral_sigma_depth: bilateral range sigma in **metres** (IP-Basic: 1.5).
        bilateral_sigma_space: bilateral spatial sigma in **pixels** (IP-Basic: 2.0).
    Returns:
        ``(H,W)`` float32 dense depth in **metres**, in ``(0, max_depth]`` wherever the input has a point
        (all zeros for a map without any point).
    """
    if blur not in ("gaussian", "bilateral", "none"):
        raise ValueError(f"classical_fill: blur must be 'gaussian', 'bilateral' or 'none', got {blur!r}")
    if not max_depth > 2 * _EMPTY:
        raise ValueError(f"classical_fill: max_depth must be > {2 * _EMPTY} m, got {max_depth}")
    d = _as_map(sparse, "classical_fill")
    valid = _valid(d)
    if not valid.any():
        return np.zeros_like(d)
    inv = np.zeros_like(d)
    inv[valid] = max_depth - np.minimum(d[valid], max_depth - _EMPTY)  # >= 0.1 wherever a point is
    # 2-3. diamond dilation, closing
    inv = cv2.dilate(inv, _diamond(diamond_size))
    inv = cv2.morphologyEx(inv, cv2.MORPH_CLOSE, _full(close_size))
    # 4. small holes
    empty = inv < _EMPTY
    dilated = cv2.dilate(inv, _full(fill_size))
    inv[empty] = dilated[empty]
    # 5. extend the top-most value of each column upwards, then the large fill
    if extrapolate_top:
        filled = inv >= _EMPTY
        top = np.argmax(filled, axis=0)  # first filled row per column (0 when the column is empty)
        cols = np.arange(inv.shape[1])
        top_values = inv[top, cols]
        rows = np.arange(inv.shape[0])[:, None]
        above = (rows < top[None, :]) & filled.any(axis=0)[None, :]
        inv = np.where(above, top_values[None, :], inv).astype(np.float32)
        empty = inv < _EMPTY
        dilated = cv2.dilate(inv, _full(large_fill_size))
        inv[empty] = dilated[empty]
    # 6. median blur
    inv = _median(inv, median_size)
    # 7. blur
    if blur == "gaussian" and blur_size > 1:
        filled = inv >= _EMPTY
        blurred = cv2.GaussianBlur(inv, (blur_size, blur_size), 0)
        inv[filled] = blurred[filled]
    elif blur == "bilateral" and blur_size > 1:
        inv = cv2.bilateralFilter(inv, blur_size, bilateral_sigma_depth, bilateral_sigma_space)
    # 8. invert back; anything still empty takes the nearest filled depth
    filled = inv >= _EMPTY
    out = np.zeros_like(inv)
    out[filled] = max_depth - inv[filled]  # medians and blurs stay within the inverted points' range: > 0
    if not filled.all():
        out = nearest_fill(out)
    return out


def fill(method: str, sparse: Any, **kwargs: Any) -> np.ndarray:
    """Dense depth (metres) from sparse depth (metres) by ``method`` ``"nearest"`` or ``"classical"`` (kwargs:
    those of :func:`classical_fill`)."""
    if method == "nearest":
        if kwargs:
            raise ValueError(f"nearest_fill takes no options, got {sorted(kwargs)}")
        return nearest_fill(sparse)
    if method == "classical":
        return classical_fill(sparse, **kwargs)
    raise ValueError(f"unknown fill {method!r}; expected 'nearest' or 'classical'")


def evaluate_reference(sequences: list[Any], method: str, preset: str | dict[str, Any] = "kitti", *,
                       max_frames: int | None = None, keep_frames: Iterable[int] = (), model: Any = None,
                       device: str | torch.device = "auto", out_dir: str | os.PathLike | None = None,
                       progress: bool = False, **fill_kwargs: Any) -> dict[str, Any]:
    """The evaluation tool for a reference row; the same frames, scoring and output as :func:`online.evaluate`.

    Every frame of every video (the first ``max_frames`` of each, as the model rows) is filled from its own
    sparse input (metres) and scored by :func:`metacomp_lite.method.online.score_frame` with the preset's range and
    clamp; frames -> per-video means -> mean over videos as :func:`metacomp_lite.method.metrics.overall_means`. A fill
    sees
    one frame at a time: there is nothing to adapt, so ``loss`` is NaN and ``skipped`` 0.

    Args:
        sequences: the videos (:func:`metacomp_lite.method.data.load_sequences`): items with ``sparse`` and ``gt``
            ``(1,H,W)`` in metres.
        method: ``"nearest"``, ``"classical"`` (:func:`nearest_fill`, :func:`classical_fill`) or ``"coarse"``
            (the CoarseNet map of ``model``, scored by :func:`metacomp_lite.method.online.evaluate` with
            ``mode="none", output="coarse"``).
        preset: a key of :data:`metacomp_lite.method.online.EVAL_PRESETS` or a dict with the same keys.
        max_frames: only the first ``max_frames`` frames of each video.
        keep_frames: frame indices whose filled depth ``(1,H,W)`` (metres, CPU) is returned in ``predictions``.
        model: the model for ``"coarse"`` (ignored otherwise).
        device: for ``"coarse"``: ``auto`` / ``cpu`` / ``cuda``.
        out_dir: when given, writes frames.csv, videos.csv, curves.csv and summary.json as
            :func:`metacomp_lite.method.online.evaluate` does.
        progress: a tqdm bar over the videos.
        fill_kwargs: options of :func:`classical_fill` (kernel sizes in pixels, ``max_depth`` in metres).
    Returns:
        ``{"frames", "videos", "overall", "skipped", "predictions"}`` exactly as :func:`online.evaluate`:
        per-frame rows (video, frame, index, mae, rmse in mm, imae, irmse in 1/km, loss, skipped, seconds,
        status ``not_adapted``, gt_pixels), counters and dropped frames.
    """
    from tqdm.auto import tqdm

    from ..method import evaluation_io, online

    if method not in REFERENCE_METHODS:
        raise ValueError(f"unknown reference {method!r}; expected one of {REFERENCE_METHODS}")
    if method == "coarse":
        if model is None:
            raise ValueError("evaluate_reference: method 'coarse' needs the model whose CoarseNet is scored")
        if fill_kwargs:
            raise ValueError(f"evaluate_reference: method 'coarse' takes no fill options, got {sorted(fill_kwargs)}")
        return online.evaluate(model, sequences, mode="none", preset=preset, max_frames=max_frames,
                               keep_frames=keep_frames, device=device, out_dir=out_dir, progress=progress,
                               output="coarse")
    pre = online.EVAL_PRESETS[preset] if isinstance(preset, str) else dict(preset)
    if method == "classical" and "max_depth" not in fill_kwargs:
        fill_kwargs = {**fill_kwargs, "max_depth": float(pre["pred_max"])}
    keep = set(keep_frames)
    rows: list[dict[str, Any]] = []
    predictions: dict[str, dict[int, torch.Tensor]] = {}
    for seq in tqdm(sequences, desc=f"reference {method}", disable=not progress, leave=False):
        n = len(seq) if max_frames is None else min(len(seq), max_frames)
        for i in range(n):
            t0 = time.perf_counter()
            item = seq[i]
            dense = torch.from_numpy(fill(method, item["sparse"], **fill_kwargs))[None]  # (1,H,W) metres
            scores = online.score_frame(dense[None], item["gt"][None], pre)
            if i in keep:
                predictions.setdefault(seq.name, {})[i] = dense
            rows.append({"video": seq.name, "frame": item.get("frame", i), "index": i, **scores,
                         "loss": float("nan"), "skipped": 0, "seconds": round(time.perf_counter() - t0, 5),
                         "status": "not_adapted", "gt_pixels": online.gt_pixels(item["gt"], pre)})
    result = evaluation_io.tabulate(rows, sequences, predictions)
    if out_dir is not None:
        evaluation_io.write_evaluation(out_dir, result, settings={"reference": method, "preset": preset,
                                                                  "max_frames": max_frames, **fill_kwargs})
    return result
