"""An evaluation's tables and files: per-frame rows to frames / videos / overall means, ``frames.csv``,
``videos.csv``, ``curves.csv`` and ``summary.json`` (with the counters, the identity and the provenance), and the
check that an output folder can take an evaluation before it runs.

:func:`metacomp_lite.method.online.evaluate` and :func:`metacomp_lite.study.reference_fills.evaluate_reference` both end
here, so a learned model and a reference fill are tabulated and written by the same code. Units: depth metrics as
:func:`metacomp_lite.method.metrics.depth_metrics` (RMSE, MAE in mm; iRMSE, iMAE in 1/km).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pandas as pd
import torch

from . import atomic
from .metrics import overall_means, video_means
from .runs import config_differences

__all__ = ["STATUSES", "tabulate", "frame_counters", "frames_table", "rmse_curves", "evaluation_identity",
           "check_output_dir", "software_versions", "write_evaluation"]

#: The ``status`` column of ``frames.csv``: adapted on (every update made), adapted on with an update refused
#: (``skipped`` > 0, weights untouched by it), not adapted on (frame 0 of a video, mode ``none``, a reference
#: fill), dropped (its files could not be read; no metrics, never given to the model).
STATUSES = ("adapted", "update_skipped", "not_adapted", "dropped")


def tabulate(rows: list[dict[str, Any]], sequences: list[Any],
             predictions: dict[str, dict[int, torch.Tensor]]) -> dict[str, Any]:
    """An evaluation's result from its per-frame rows (also
    :func:`metacomp_lite.study.reference_fills.evaluate_reference`'s).

    Returns:
        {"frames": the rows as a DataFrame (the frames read, in order), "videos": :func:`video_means`, "overall":
        :func:`overall_means`, "skipped": refused updates, "counters": :func:`frame_counters`, "dropped":
        DataFrame (video, frame, error) of the frames the reader dropped (each sequence's ``skipped``),
        "predictions"}.
    """
    frames = pd.DataFrame(rows)
    dropped = pd.DataFrame([{"video": s.name, "frame": int(f), "error": str(msg)}
                            for s in sequences for f, msg in getattr(s, "skipped", None) or []],
                           columns=["video", "frame", "error"])
    return {"frames": frames, "videos": video_means(frames), "overall": overall_means(frames),
            "skipped": int(frames["skipped"].sum()) if len(frames) else 0,
            "counters": frame_counters(frames, dropped), "dropped": dropped, "predictions": predictions}


def frame_counters(frames: pd.DataFrame, dropped: pd.DataFrame | None = None) -> dict[str, int]:
    """What happened to the frames of an evaluation, counted (``summary.json``'s ``counters``).

    Returns:
        ``frames_read`` (rows of ``frames``), ``frames_scored`` (with at least one valid ground-truth pixel),
        ``frames_no_gt`` (none: metrics NaN, left out of the means), ``frames_adapted``, ``frames_update_skipped``,
        ``frames_reset`` and ``frames_not_adapted`` (the ``status`` column), ``updates_skipped`` (sum of ``skipped``: refused
        updates; DML makes two per frame) and ``frames_dropped`` (unreadable files, never read: ``dropped``).
    """
    n = len(frames)
    gt = frames["gt_pixels"] if "gt_pixels" in frames else pd.Series(dtype=float)
    status = frames["status"] if "status" in frames else pd.Series(dtype=object)
    counters = {"frames_read": n, "frames_scored": int((gt > 0).sum()), "frames_no_gt": int((gt == 0).sum())}
    counters.update({f"frames_{s}": int((status == s).sum()) for s in STATUSES if s != "dropped"})
    counters["updates_skipped"] = int(frames["skipped"].sum()) if n else 0
    counters["frames_dropped"] = 0 if dropped is None else int(len(dropped))
    return counters


def frames_per_second(frames: pd.DataFrame) -> float:
    """Frames per second of an evaluation: the frames read over the sum of their wall times (``seconds``: reading
    excluded, scoring and adapting included); NaN without frames or times."""
    if not len(frames) or "seconds" not in frames:
        return float("nan")
    total = float(pd.to_numeric(frames["seconds"], errors="coerce").sum())
    return float(len(frames) / total) if total > 0 else float("nan")


def frames_table(result: dict[str, Any]) -> pd.DataFrame:
    """The rows of ``frames.csv``: the frames read, and a ``dropped`` row (no metrics) for each dropped frame.

    Each video keeps its place; inside a video the rows are in frame order. Without dropped frames this is
    ``result["frames"]`` itself.
    """
    frames, dropped = result["frames"], result.get("dropped")
    if dropped is None or not len(dropped):
        return frames
    extra = dropped[["video", "frame"]].assign(skipped=0, status="dropped")
    table = pd.concat([frames, extra], ignore_index=True)
    order = {v: k for k, v in enumerate(dict.fromkeys(table["video"]))}
    table = table.assign(_v=table["video"].map(order)).sort_values(["_v", "frame"], kind="stable")
    ints = {c: "Int64" for c in ("frame", "index", "skipped", "gt_pixels") if c in table}
    return table.drop(columns="_v").astype(ints).reset_index(drop=True)


def rmse_curves(frames: pd.DataFrame) -> pd.DataFrame:
    """RMSE against the adaptation step for every video (Figs. 5, 6): step = frame index in the video."""
    cur = frames[["video", "index", "rmse"]].rename(columns={"index": "step"}).copy()
    cur["running_mean_rmse"] = cur.groupby("video")["rmse"].transform(lambda s: s.expanding().mean())
    return cur


#: Settings that do not change an evaluation's numbers (not part of its identity).
_NOT_IDENTITY = ("device",)


def evaluation_identity(settings: dict[str, Any], provenance: dict[str, Any] | None = None,
                        videos: list[str] | None = None) -> dict[str, Any]:
    """What makes two evaluations the same one: the checkpoint, the data, the videos, the mode, the rate and the
    other settings (not the device). JSON-normalised (tuples as lists)."""
    import json  # noqa: PLC0415

    prov = provenance or {}
    ident = {"checkpoint": prov.get("checkpoint"), "data": prov.get("data"), "videos": list(videos or []) or None,
             "settings": {k: v for k, v in settings.items() if k not in _NOT_IDENTITY}}
    return json.loads(json.dumps(ident, default=str))


def check_output_dir(out_dir: str | os.PathLike, identity: dict[str, Any] | None = None, *,
                     overwrite: bool = False) -> Path:
    """Make sure ``out_dir`` can take an evaluation before it runs; returns it (created).

    Raises:
        PermissionError: the folder cannot be created or written (read-only, no permission, a file there).
        ValueError: ``out_dir/summary.json`` holds an evaluation with another identity (another checkpoint, data,
            mode or setting; :func:`evaluation_identity`) and ``overwrite`` is False; the message names the keys.
    """
    import tempfile  # noqa: PLC0415

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".summary.json.tmp-", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise PermissionError(f"{out}: the output folder is not writable ({err.strerror or err}); "
                              "choose another out_dir") from None
    summary = out / "summary.json"
    if identity is None or overwrite or not summary.exists():
        return out
    try:
        old = atomic.read_json(summary)
    except ValueError:
        old = {}
    old_id = old.get("identity") if isinstance(old, dict) else None
    if old_id is None:
        raise ValueError(f"{summary}: holds an evaluation that does not record what it evaluated (another tool or "
                         "an older version); choose another out_dir, or pass overwrite=True to replace it")
    diffs = [d.replace(" in config.json,", " there,") for d in config_differences(old_id, identity)]
    if diffs:
        raise ValueError(f"{summary}: holds the evaluation of another checkpoint, data or setting ({len(diffs)} "
                         f"key(s) differ: {'; '.join(diffs)}); choose another out_dir, or pass overwrite=True to "
                         "replace it")
    return out


def software_versions() -> dict[str, Any]:
    """The commit of this checkout (``+dirty`` with uncommitted changes; None outside git) and the versions of
    Python and the packages that produce the numbers."""
    import platform  # noqa: PLC0415
    import subprocess  # noqa: PLC0415
    from importlib import metadata  # noqa: PLC0415

    repo = Path(__file__).resolve().parents[2]
    commit = None
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, timeout=10)
        if head.returncode == 0 and head.stdout.strip():
            commit = head.stdout.strip()
            dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                                   capture_output=True, text=True, timeout=10)
            if dirty.returncode == 0 and dirty.stdout.strip():
                commit += "+dirty"
    except (OSError, subprocess.SubprocessError):
        commit = None
    versions = {"python": platform.python_version()}
    for pkg in ("metacomp-lite", "torch", "numpy", "pandas", "safetensors", "opencv-python-headless", "opencv-python"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            continue
    return {"commit": commit, "versions": versions}


def write_evaluation(out_dir: str | os.PathLike, result: dict[str, Any], *, settings: dict[str, Any],
                     provenance: dict[str, Any] | None = None, videos: list[str] | None = None) -> None:
    """Write an evaluation's tables atomically (see :func:`evaluate`; ``frames.csv``: :func:`frames_table`);
    ``summary.json`` last, with the evaluation's :func:`frame_counters`, its identity (:func:`evaluation_identity`)
    and its provenance (``provenance`` + commit + versions)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / "frames.csv", frames_table(result).to_csv(index=False))
    atomic.write_text(out / "videos.csv", result["videos"].to_csv(index=False))
    atomic.write_text(out / "curves.csv", rmse_curves(result["frames"]).to_csv(index=False))
    dropped = result.get("dropped")
    counters = result.get("counters") or frame_counters(result["frames"], dropped)
    atomic.write_json(out / "summary.json", {"overall": result["overall"], "skipped": result["skipped"],
                                             "counters": counters,
                                             "dropped": [] if dropped is None else dropped.to_dict(orient="records"),
                                             "videos": result["videos"].to_dict(orient="records"),
                                             "settings": settings,
                                             "provenance": {**(provenance or {}), **software_versions()},
                                             "identity": evaluation_identity(settings, provenance, videos)})
