"""PoseNet against the real ego-motion: ``T_{t->t-1}`` of PoseNet vs the OXTS camera motion, before and after OA.

On a real KITTI drive converted with its OXTS packets (:mod:`metacomp_lite.method.data.oxts`), every frame has the
camera's pose, so the motion from frame t to frame t-1, ``T_{t->t-1} = inv(pose_{t-1}) . pose_t`` (maps points of
camera t into camera t-1, docs/architecture.md), is known in metres. PoseNet estimates the same transform from
``(I_{t-1}, I_t)``. Its translation is compared both **metric** (``t_err_m``: the depth is in the LiDAR's metres
and the photometric loss ties PoseNet's translation to that depth, so it should be metric) and **up to scale**
(``t_err_scaled_m``, the video's least-squares scale fitted): measured on the quick profile's L_f model, PoseNet's
steps are 3 % of the true ones before OA and 11 % after (docs/decisions.md, "Real KITTI: a second drive, OXTS
poses, multi-scan ground truth"), so it has no usable metric scale there and the scaled error is the one to read.

*Before* OA = the pre-trained weights (mode ``none``); *after* OA = the online protocol of the evaluation tool
(:func:`metacomp_lite.method.online.adapt_online`): at frame t, PoseNet with the weights adapted on frames < t, the same
weights that score frame t's depth, under the method's own scheme (``lf``, ``bml`` or ``dml``).

Per frame (t >= 1): ``t_err_m`` = ``|t_pred - t_gt|`` (metres), ``t_err_scaled_m`` = ``|s t_pred - t_gt|`` with
the one least-squares scale ``s = sum(t_pred . t_gt) / sum(|t_pred|^2)`` of the video and mode (metres; the error up
to scale, for a PoseNet whose metric scale is off), ``t_dir_deg`` = the angle between the two translations
(degrees), ``scale`` = ``|t_pred| / |t_gt|``, ``rot_err_deg`` = the angle of ``R_pred^T R_gt`` (degrees),
``gt_step_m`` = ``|t_gt|``.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd
import torch

from ..method import defaults as DEF

__all__ = ["motion_errors", "posenet_errors", "pose_check", "pose_table", "figure_pose", "POSE_METRICS"]

#: the per-frame columns, and how :func:`pose_table` summarises them over frames (mean, except the scale: median)
POSE_METRICS = {"t_err_m": "mean", "t_err_scaled_m": "mean", "t_dir_deg": "mean", "scale": "median",
                "rot_err_deg": "mean"}


def _angle_deg(R: np.ndarray) -> np.ndarray:
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def motion_errors(pred: np.ndarray, gt: np.ndarray) -> dict[str, np.ndarray]:
    """Errors of estimated rigid motions against true ones.

    Args:
        pred, gt: ``(N,4,4)`` transforms (metres), e.g. ``T_{t->t-1}``.

    Returns:
        ``{"t_err_m", "t_dir_deg", "scale", "rot_err_deg", "gt_step_m"}``, each ``(N,)`` (module docstring).
    """
    pred, gt = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    tp, tg = pred[:, :3, 3], gt[:, :3, 3]
    npred, ngt = np.linalg.norm(tp, axis=1), np.linalg.norm(tg, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(tp * tg, axis=1) / (npred * ngt)
        scale = npred / ngt
    return {"t_err_m": np.linalg.norm(tp - tg, axis=1), "t_dir_deg": np.degrees(np.arccos(np.clip(cos, -1, 1))),
            "scale": scale, "rot_err_deg": _angle_deg(np.transpose(pred[:, :3, :3], (0, 2, 1)) @ gt[:, :3, :3]),
            "gt_step_m": ngt}


def _poses(sequence: Any) -> list[np.ndarray | None]:
    recs = getattr(sequence, "records", None)
    if recs is not None:
        return [None if r.pose is None else np.asarray(r.pose, dtype=np.float64) for r in recs]
    return [None if "pose" not in sequence[i] else sequence[i]["pose"].double().numpy() for i in range(len(sequence))]


def posenet_errors(model: torch.nn.Module, sequence: Any, *, mode: str = "none", lr: float = DEF.ONLINE_LR,
                   steps_per_frame: int = 1, max_frames: int | None = None, loss_kwargs: dict[str, Any] | None = None,
                   device: str = "auto") -> pd.DataFrame:
    """PoseNet's ``T_{t->t-1}`` on one video with poses, against the true motion, along the online protocol.

    Args:
        model: a :class:`~metacomp_lite.method.model.MetaCompModel` (never modified).
        sequence: a sequence whose frames carry a ``pose`` (camera-to-world, metres): a KITTI drive with OXTS.
        mode: ``none`` (the pre-trained weights at every frame) or the OA scheme ``lf`` / ``bml`` / ``dml``.
        lr, steps_per_frame, max_frames, loss_kwargs, device: as :func:`metacomp_lite.method.online.adapt_online`.

    Returns:
        one row per frame t >= 1: ``video``, ``frame``, ``index``, ``mode`` and the columns of
        :func:`motion_errors`.
    """
    from ..method.online import adapt_online  # noqa: PLC0415

    poses = _poses(sequence)
    if any(p is None for p in poses[: (len(poses) if max_frames is None else max_frames)]):
        raise ValueError(f"{getattr(sequence, 'name', 'sequence')}: frames without a pose; the PoseNet check needs "
                         f"a drive converted with its OXTS packets (docs/data_layouts.md, kitti)")
    est: dict[int, np.ndarray] = {}

    def probe(i: int, net: torch.nn.Module, D: dict[str, Any]) -> None:
        with torch.no_grad():
            T, _ = net.forward_pose(D["image_prev"], D["image"])
        est[i] = T[0].double().cpu().numpy()

    if mode == "none":  # the pre-trained weights at every frame: PoseNet alone, the images alone (no depth work)
        from ..method.utils import resolve_device  # noqa: PLC0415

        dev = resolve_device(device)
        net = copy.deepcopy(model).to(dev).eval()  # the caller's model stays where it is
        n = len(sequence) if max_frames is None else min(len(sequence), max_frames)
        load = getattr(sequence, "load", None)
        images = [(load(i, keys=("image",)) if load else sequence[i])["image"][None].to(dev) for i in range(n)]
        for i in range(1, n):
            probe(i, net, {"image_prev": images[i - 1], "image": images[i]})
    else:
        adapt_online(model, sequence, mode, lr, steps_per_frame=steps_per_frame, max_frames=max_frames,
                     loss_kwargs=loss_kwargs, device=device, probe=probe)
    idx = sorted(est)
    if not idx:
        return pd.DataFrame(columns=["video", "frame", "index", "mode", *POSE_METRICS, "gt_step_m", "video_scale"])
    gt = np.stack([np.linalg.inv(poses[i - 1]) @ poses[i] for i in idx])
    pred = np.stack([est[i] for i in idx])
    err = motion_errors(pred, gt)
    tp, tg = pred[:, :3, 3], gt[:, :3, 3]
    denom = float(np.sum(tp * tp))
    s = float(np.sum(tp * tg)) / denom if denom > 0 else float("nan")
    err["t_err_scaled_m"] = np.linalg.norm(s * tp - tg, axis=1)
    frame_ids = getattr(sequence, "frame_ids", list(range(len(sequence))))
    return pd.DataFrame({"video": sequence.name, "frame": [frame_ids[i] for i in idx], "index": idx, "mode": mode,
                         **err, "video_scale": s})


def pose_check(ctx: Any, *, methods: Iterable[str] = ("lf", "bml", "dml"), seed: int | None = None,
               target: str = "kitti_real") -> pd.DataFrame:
    """The PoseNet check of Table I's models (with CoarseNet) on the real videos that have poses.

    For each method, the model of the grid (:func:`metacomp_lite.study.run_specs.run_spec`, seed ``seed``; default the
    first of ``ctx.seeds``; it must be trained already, e.g. by notebook 05's Table I) is run before OA (mode ``none``)
    and after OA (its own scheme) on every video of ``target`` with poses, at the profile's online settings.

    Returns:
        the per-frame rows of :func:`posenet_errors` with ``method``, ``label`` (``L_f``, ``BML``, ``DML``) and
        ``seed`` added; empty when no video has poses.
    """
    from ..method.data import load_sequences  # noqa: PLC0415
    from ..method.runs import load_trained  # noqa: PLC0415
    from .run_specs import row_label, run_spec, target_spec  # noqa: PLC0415

    seed = int(ctx.seeds[0] if seed is None else seed)
    data, _ = target_spec(ctx, target)
    seqs = [s for s in load_sequences(data["kind"], data["root"], **data["options"])
            if getattr(s, "has_pose", False)]
    online = ctx.profile["online"]
    frames = []
    for method in methods:
        run = run_spec(ctx, method=method, use_coarse=True, seed=seed)
        if not (Path(run["out_dir"]) / "final.json").exists():
            raise FileNotFoundError(f"{run['out_dir']}: the {row_label(method, True, False)} model (seed {seed}) is "
                                    f"not trained; evaluate Table I first (notebook 05)")
        model = load_trained(run["out_dir"], device=ctx.device)
        for seq in seqs:
            for mode in ("none", method):
                df = posenet_errors(model, seq, mode=mode, lr=online["lr"],
                                    steps_per_frame=online.get("steps_per_frame", 1),
                                    max_frames=online.get("max_frames"), device=ctx.device)
                frames.append(df.assign(method=method, label=row_label(method, True, mode != "none"), seed=seed))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def pose_table(frames: pd.DataFrame) -> pd.DataFrame:
    """One row per (video, method, before / after OA): the frames' mean translation error (m; metric and up to the
    video's scale), direction error (deg), median length ratio, mean rotation error (deg), the video's least-squares
    scale, mean true step (m) and the frame count."""
    if frames is None or not len(frames):
        return pd.DataFrame(columns=["video", "method", "label", "oa", *POSE_METRICS, "video_scale", "gt_step_m",
                                     "n_frames"])
    df = frames.assign(oa=frames["mode"] != "none")
    agg = {**POSE_METRICS, "video_scale": "first", "gt_step_m": "mean", "index": "count"}
    out = df.groupby(["video", "method", "label", "oa"], sort=False).agg(agg).reset_index()
    return out.rename(columns={"index": "n_frames"})


def figure_pose(frames: pd.DataFrame, *, metric: str = "t_err_m"):
    """Per-frame ``metric`` of each method before (dashed) and after (solid) OA, one panel per video with poses."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    videos = list(dict.fromkeys(frames["video"])) if len(frames) else []
    fig, axes = plt.subplots(1, max(1, len(videos)), figsize=(6 * max(1, len(videos)), 3.2), squeeze=False)
    units = {"t_err_m": "translation error (m)", "rot_err_deg": "rotation error (deg)",
             "t_dir_deg": "direction error (deg)", "scale": "|t_pred| / |t_gt|"}
    for ax, video in zip(axes[0], videos):
        sub = frames[frames["video"] == video]
        for k, (method, g) in enumerate(sub.groupby("method", sort=False)):
            colour = f"C{k}"
            for oa, style in ((False, "--"), (True, "-")):
                h = g[(g["mode"] != "none") == oa]
                if len(h):
                    ax.plot(h["index"], h[metric], style, color=colour, lw=1, label=h["label"].iloc[0])
        ax.set_title(video, fontsize=9)
        ax.set_xlabel("frame index")
        ax.set_ylabel(units.get(metric, metric))
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
