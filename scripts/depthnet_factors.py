"""What limits DepthNet: one factor at a time, measured on the kitti-like *train* videos (never the reported ones).

Every factor is a named set of overrides of the quick profile's L_f run (vkitti-like source, seed 0): profile
keys (``model.width``, ``train.lf.steps``, ...), options of the source data (``scenes``, ``conditions``,
``max_frames``), loss options (``w_sm``, ``auto_mask``, ``min_reprojection``) and extra keywords of
:func:`metacomp_lite.method.train.train` (``lr_schedule``). Each run is trained into its own folder
``OUT/runs/<factor>=<value>-<hash of its overrides>`` (a finished run is reused, an interrupted one resumes from
its checkpoint: the script is resumable) and scored without online adaptation on the first ``--max-frames`` frames
of every kitti-like train video: the final depth, the same model's CoarseNet map and the nearest fill of the input.

    OMP_NUM_THREADS=1 .venv/bin/python scripts/depthnet_factors.py results/factors [--only NAME ...] [--curve]

Writes ``OUT/factors.csv`` (one row per run: factor, value, steps, train CPU seconds, seconds per step, RMSE / MAE
of the final depth and of CoarseNet only (mm), nearest-fill RMSE / MAE, the overrides as JSON) and, with
``--curve``, ``OUT/curves.csv`` (every kept checkpoint of the width runs: step, train CPU seconds at that step,
RMSE / MAE final and CoarseNet only) for :func:`metacomp_lite.reporting.depthnet_figures.write_capacity_figure`. Logs to
``OUT/factors.log``.
Single-threaded (one core), CPU: bit-deterministic.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

from metacomp_lite.study import run_specs as specs  # noqa: E402
from metacomp_lite.method.checkpoint import load_weights  # noqa: E402
from metacomp_lite.method.data import load_sequences  # noqa: E402
from metacomp_lite.method.model import build_model  # noqa: E402
from metacomp_lite.method.online import evaluate  # noqa: E402
from metacomp_lite.study.profiles import resolve  # noqa: E402
from metacomp_lite.study.reference_fills import evaluate_reference  # noqa: E402
from metacomp_lite.method.train import train  # noqa: E402

SEED = 0


def _coarse_rate_recipe(*, width: float = 0.25, profile: dict[str, Any] | None = None,
                        loss: dict[str, Any] | None = None) -> dict[str, Any]:
    """The overrides of the quick recipe as the profiles train it since 2026-12-22 (scan source, pose scale 0.1,
    CoarseNet stepped at 3x) at DepthNet ``width``, with further ``profile`` keys and ``loss`` options."""
    ov: dict[str, Any] = {"data": {"sparse_pattern": "scan"},
                          "profile": {"model.pose_scale": 0.1, "model.width": width, **(profile or {})},
                          "train": {"lr_scale": {"coarse": 3.0}}}
    if loss:
        ov["loss"] = dict(loss)
    return ov


# name -> (factor, value, overrides); overrides: {"profile": {dotted: v}, "data": {...}, "loss": {...}, "train": {...},
# "source": "vkitti2" (default) | "void" | "kitti", "root": a data root relative to OUT}
# Order = priority: the cheap factors first (300 steps, width 1/8), the wide nets last.
FACTORS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "base": ("base", "quick", {}),
    "sm0.01": ("smoothness w_sm", "0.01", {"loss": {"w_sm": 0.01}}),
    "sm1": ("smoothness w_sm", "1.0", {"loss": {"w_sm": 1.0}}),
    "automask": ("photometric mask", "auto-mask", {"loss": {"auto_mask": True}}),
    "minreproj": ("photometric mask", "min reprojection", {"loss": {"min_reprojection": True}}),
    "automask+minreproj": ("photometric mask", "auto-mask + min reprojection",
                           {"loss": {"auto_mask": True, "min_reprojection": True}}),
    "cosine": ("lr schedule", "cosine to 0", {"train": {"lr_schedule": "cosine"}}),
    "lr3e-3cos": ("lr schedule", "3e-3 cosine", {"profile": {"train.lf.lr": 3e-3}, "train": {"lr_schedule": "cosine"}}),
    "in-conf": ("depth input", "coarse + confidence", {"profile": {"model.depth_input": "dense+confidence"}}),
    "in-sparse-conf": ("depth input", "coarse + sparse + confidence",
                       {"profile": {"model.depth_input": "dense+sparse+confidence"}}),
    "scenes3": ("source scenes", "3 of 9", {"data": {"scenes": ["Scene01", "Scene02", "Scene06"]}}),
    "clone-only": ("source conditions", "clone only (1 of 6)", {"data": {"conditions": ["clone"]}}),
    "frames12": ("source frames", "12 of 24 per video", {"data": {"max_frames": 12}}),
    # a larger vkitti-like world (OUT/data_big: 18 scenes x 48 frames, the same generator and seed): more frames per
    # video, or more scenes, for the same 300 steps (the quick run sees ~1 epoch of the 9 x 6 x 22 triplets)
    "frames48": ("source frames", "48 per video (9 scenes)", {"root": "data_big/vkitti2",
                                                             "data": {"scenes": list(range(1, 10))}}),
    "scenes18": ("source scenes", "18 (24 frames each)", {"root": "data_big/vkitti2", "data": {"max_frames": 24}}),
    "steps600": ("training steps", "600", {"profile": {"train.lf.steps": 600}}),
    "width0.25": ("width", "1/4", {"profile": {"model.width": 0.25}}),
    "width0.5": ("width", "1/2 (100 steps)", {"profile": {"model.width": 0.5, "train.lf.steps": 100}}),
    # the two that helped, together
    "width0.25+frames48": ("combination", "width 1/4 + 48 frames per video", {
        "profile": {"model.width": 0.25}, "root": "data_big/vkitti2", "data": {"scenes": list(range(1, 10))}}),
    # Table II's domain gap: the same L_f run pre-trained on the void-like world, residual (the CPU profiles) and
    # Ma's linear output (the paper profile's), and the linear output on the vkitti-like source for the ratio
    "void": ("source (Table II)", "void-like, residual", {"source": "void"}),
    "void-linear": ("source (Table II)", "void-like, linear output", {"source": "void",
                                                                      "profile": {"model.output": "linear"}}),
    "linear": ("output", "linear (Ma's)", {"profile": {"model.output": "linear"}}),
    # the source's sensor pattern: the vkitti-like ground truth scanned by the kitti-like world's LiDAR rings
    # (metacomp_lite.method.sparsify.scan_sparsify) instead of the paper's binomial 5 %
    "scan": ("source pattern", "LiDAR-like scan", {"data": {"sparse_pattern": "scan"}}),
    # half the source frames scanned, half binomial (a seeded coin per frame): corrections for neither pattern alone
    "mix": ("source pattern", "scan or binomial per frame", {"data": {"sparse_pattern": "mix"}}),
    "scan+width0.25": ("source pattern", "scan + width 1/4", {"data": {"sparse_pattern": "scan"},
                                                              "profile": {"model.width": 0.25}}),
    "scan+frames48": ("source pattern", "scan + 48 frames per video", {
        "data": {"sparse_pattern": "scan", "scenes": list(range(1, 10))}, "root": "data_big/vkitti2"}),
    "scan+steps600": ("source pattern", "scan + 600 steps", {"data": {"sparse_pattern": "scan"},
                                                             "profile": {"train.lf.steps": 600}}),
    # the depth input again, now that the source's sparse pattern is the kitti-like target's: the sparse map (and
    # CoarseNet's confidence) beside the coarse map hurt when they showed the binomial pattern the target lacks
    "scan+in-sparse": ("source pattern", "scan + coarse + sparse", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.depth_input": "dense+sparse"}}),
    "scan+in-sparse-conf": ("source pattern", "scan + coarse + sparse + confidence", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.depth_input": "dense+sparse+confidence"}}),
    # the residual output's log-depth gain (0.1: a unit of DepthNet's last layer is a 10 % correction): how fast
    # DepthNet can learn large corrections within 300 steps; and a higher rate for the whole run
    "scan+rgain0.3": ("source pattern", "scan + residual gain 0.3", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.residual_gain": 0.3}}),
    "scan+rgain0.03": ("source pattern", "scan + residual gain 0.03", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.residual_gain": 0.03}}),
    "scan+lr3e-3": ("source pattern", "scan + lr 3e-3", {
        "data": {"sparse_pattern": "scan"}, "profile": {"train.lf.lr": 3e-3}}),
    # the sparse-depth term is 83 % of L_f at the end of the quick run (1.78 of 2.14; L_sd is a mean in m^2, a scale
    # the paper leaves open): a smaller w_sd leaves more of each update to the photometric term
    "scan+wsd0.1": ("sparse-depth weight", "scan + w_sd 0.1", {
        "data": {"sparse_pattern": "scan"}, "loss": {"w_sd": 0.1}}),
    "scan+wsd0.01": ("sparse-depth weight", "scan + w_sd 0.01", {
        "data": {"sparse_pattern": "scan"}, "loss": {"w_sd": 0.01}}),
    "scan+scales3": ("photometric scales", "scan + 3 scales", {
        "data": {"sparse_pattern": "scan"}, "loss": {"num_scales": 3}}),
    "scan+automask+minreproj": ("photometric mask", "scan + auto-mask + min reprojection", {
        "data": {"sparse_pattern": "scan"}, "loss": {"auto_mask": True, "min_reprojection": True}}),
    "scan+width0.5": ("source pattern", "scan + width 1/2", {"data": {"sparse_pattern": "scan"},
                                                             "profile": {"model.width": 0.5}}),
    # Table V's source (kitti-like train split) with each frame either its LiDAR file or a binomial 5 % of its ground
    # truth, the pattern Table V evaluates on (docs/decisions.md, "Why the kitti-pretrained DepthNet is worse ...");
    # scored here on its own train videos, and on the unreported vkitti-like Scene02 by diagnose_appearance.py --run
    "kitti-mix": ("source pattern (Table V)", "kitti-like source, LiDAR or binomial 5 % per frame", {
        "source": "kitti", "data": {"sparse_pattern": "mix", "sparse_density": 0.05}}),
    "scan+width0.25+rgain0.03": ("combination", "scan + width 1/4 + residual gain 0.03", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.width": 0.25, "model.residual_gain": 0.03}}),
    # held-out sparse points (docs/decisions.md, "The training signal or the transfer"): the model sees a random
    # share of each training frame's points and L_sd scores all of them, so it is told what the coarse map gets
    # wrong between the points
    "scan+keep0.8": ("held-out sparse points", "scan + 80 % of the points shown", {
        "data": {"sparse_pattern": "scan"}, "train": {"augment": {"jitter": 0.1, "flip": 0.5, "sparse_keep": 0.8}}}),
    "scan+keep0.5": ("held-out sparse points", "scan + 50 % of the points shown", {
        "data": {"sparse_pattern": "scan"}, "train": {"augment": {"jitter": 0.1, "flip": 0.5, "sparse_keep": 0.5}}}),
    # a diagnostic, not a recipe: the same run with a supervised term (L_sd on the source's dense ground truth up to
    # 80 m) added, i.e. what DepthNet can learn at this width, resolution and step count when the training signal is
    # not the limit. (The first scan+gt run, before the 80 m cap, took every pixel up to the vkitti-like world's 286 m.)
    "scan+gt": ("training signal (diagnostic)", "scan + supervised term on the source's ground truth", {
        "data": {"sparse_pattern": "scan"}, "loss": {"w_gt": 1.0}}),
    "scan+gt+width0.25": ("training signal (diagnostic)", "scan + supervised term + width 1/4", {
        "data": {"sparse_pattern": "scan"}, "loss": {"w_gt": 1.0}, "profile": {"model.width": 0.25}}),
    # the same on the kitti-like train split itself, scored on its own frames: an in-sample ceiling
    "kitti+gt": ("training signal (diagnostic)", "kitti-like source (in-sample) + supervised term", {
        "source": "kitti", "loss": {"w_gt": 1.0}}),
    # PoseNet's translation: monodepth2 scales its 6-vector by 0.01, and the quick models' steps come out at 2-3 % of
    # the true ones (docs/decisions.md, "PoseNet check"); with a near-zero translation the warp hardly depends on
    # depth, so the photometric loss cannot supervise DepthNet. A larger output scale lets 300 steps reach metre-sized
    # steps.
    "scan+pose0.1": ("PoseNet output scale", "scan + pose_scale 0.1 (0.01)", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.pose_scale": 0.1}}),
    "scan+pose1": ("PoseNet output scale", "scan + pose_scale 1 (0.01)", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.pose_scale": 1.0}}),
    # with a PoseNet that moves, the photometric term carries depth; L_sd is ~8x its weight at the end of the run
    "scan+pose1+wsd0.1": ("PoseNet output scale", "scan + pose_scale 1 + w_sd 0.1", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.pose_scale": 1.0}, "loss": {"w_sd": 0.1}}),
    "scan+pose1+width0.25": ("PoseNet output scale", "scan + pose_scale 1 + width 1/4", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.pose_scale": 1.0, "model.width": 0.25}}),
    # the photometric factors measured before under a PoseNet that hardly moved, again with one that measures the motion
    "scan+pose1+automask+minreproj": ("PoseNet output scale", "scan + pose_scale 1 + auto-mask + min reprojection", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.pose_scale": 1.0},
        "loss": {"auto_mask": True, "min_reprojection": True}}),
    "scan+pose1+scales3": ("PoseNet output scale", "scan + pose_scale 1 + 3 scales", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.pose_scale": 1.0}, "loss": {"num_scales": 3}}),
    # the best output scale of the three (8.1 %) with the width that gained most (2026-12-21)
    "scan+pose0.1+width0.25": ("PoseNet output scale", "scan + pose_scale 0.1 + width 1/4", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.pose_scale": 0.1, "model.width": 0.25}}),
    "scan+pose0.3+width0.25": ("PoseNet output scale", "scan + pose_scale 0.3 + width 1/4", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.pose_scale": 0.3, "model.width": 0.25}}),
    "scan+pose0.1+width0.5": ("PoseNet output scale", "scan + pose_scale 0.1 + width 1/2", {
        "data": {"sparse_pattern": "scan"}, "profile": {"model.pose_scale": 0.1, "model.width": 0.5}}),
    # the real target's protocol thins its LiDAR (~29 % of the pixels as read) at random to 5 %, a pattern no source
    # trained on (docs/decisions.md, "The source's sensor pattern"): the quick recipe (scan + pose 0.1 + width 1/4)
    # with a source that shows it, alone or beside the kitti-like target's 5 % scan (2026-12-21, fifth session)
    "scanthin+pose0.1+width0.25": ("source pattern (real protocol)", "thinned scan + pose_scale 0.1 + width 1/4", {
        "data": {"sparse_pattern": "scan_thinned"}, "profile": {"model.pose_scale": 0.1, "model.width": 0.25}}),
    "scanmix+pose0.1+width0.25": ("source pattern (real protocol)",
                                  "scan or thinned scan per frame + pose_scale 0.1 + width 1/4", {
        "data": {"sparse_pattern": "scan_mix"}, "profile": {"model.pose_scale": 0.1, "model.width": 0.25}}),
    # the depth channels' encoding before DepthNet's first layer (Ma's linear d / 10 m), and a higher rate, on the quick
    # recipe (2026-12-22, ninth session)
    "recipe+log": ("depth encoding", "log(1 + d / 10 m), quick recipe", {
        "data": {"sparse_pattern": "scan"},
        "profile": {"model.pose_scale": 0.1, "model.width": 0.25, "model.depth_encoding": "log"}}),
    "recipe+inverse": ("depth encoding", "10 m / d, quick recipe", {
        "data": {"sparse_pattern": "scan"},
        "profile": {"model.pose_scale": 0.1, "model.width": 0.25, "model.depth_encoding": "inverse"}}),
    "recipe+lr3e-3": ("lr", "3e-3 (1e-3), quick recipe", {
        "data": {"sparse_pattern": "scan"},
        "profile": {"model.pose_scale": 0.1, "model.width": 0.25, "train.lf.lr": 3e-3}}),
    # 3e-3 moves CoarseNet's map as much as the final depth: the rate for DepthNet and PoseNet alone
    "recipe+lr3e-3+coarse1e-3": ("lr", "3e-3, CoarseNet's 1e-3, quick recipe", {
        "data": {"sparse_pattern": "scan"},
        "profile": {"model.pose_scale": 0.1, "model.width": 0.25, "train.lf.lr": 3e-3},
        "train": {"lr_scale": {"coarse": 1 / 3}}}),
    "recipe+coarse3e-3": ("lr", "1e-3, CoarseNet's 3e-3, quick recipe", _coarse_rate_recipe()),
    "recipe+coarse1e-2": ("lr", "1e-3, CoarseNet's 1e-2, quick recipe", {
        "data": {"sparse_pattern": "scan"},
        "profile": {"model.pose_scale": 0.1, "model.width": 0.25}, "train": {"lr_scale": {"coarse": 10.0}}}),
    # the quick recipe as the profiles train it since 2026-12-22 (scan, pose 0.1, CoarseNet at 3x) at the other
    # widths: the capacity curve of the recipe in use (2026-12-25, twelfth session; recipe+coarse3e-3 is width 1/4)
    "recipe+coarse3e-3+width0.125": ("width (quick recipe)", "1/8, quick recipe", _coarse_rate_recipe(width=0.125)),
    "recipe+coarse3e-3+width0.5": ("width (quick recipe)", "1/2, quick recipe", _coarse_rate_recipe(width=0.5)),
    # the recipe in use trained twice as long: does its CoarseNet map catch up with the final depth?
    "recipe+coarse3e-3+steps600": ("training steps (quick recipe)", "600, quick recipe",
                                   _coarse_rate_recipe(profile={"train.lf.steps": 600})),
    # the supervised ceiling (a diagnostic, as scan+gt) of the recipe in use: what a perfect training signal on the
    # source would let DepthNet add over a map trained at CoarseNet's own rate
    "recipe+coarse3e-3+gt": ("training signal (diagnostic)", "quick recipe + supervised term",
                             _coarse_rate_recipe(loss={"w_gt": 1.0})),
    "recipe+coarse3e-3+gt+width0.5": ("training signal (diagnostic)", "quick recipe + supervised term, width 1/2",
                                      _coarse_rate_recipe(width=0.5, loss={"w_gt": 1.0})),
    # Table II's source (void-like) with the quick recipe's model, and with CoarseNet's rate x3
    "void+recipe": ("source void (Table II)", "quick recipe", {
        "source": "void", "profile": {"model.pose_scale": 0.1, "model.width": 0.25}}),
    "void+recipe+coarse3e-3": ("source void (Table II)", "quick recipe, CoarseNet's 3e-3", {
        "source": "void", "profile": {"model.pose_scale": 0.1, "model.width": 0.25},
        "train": {"lr_scale": {"coarse": 3.0}}}),
}
#: the networks of the factors' base (the quick profile's until 2026-12-21: DepthNet width 1/8, monodepth2's PoseNet
#: output scale 0.01); a factor's own profile overrides win
BASE_MODEL = {"model.width": 0.125, "model.pose_scale": 0.01}
#: the runs whose kept checkpoints ``--curve`` scores by default: the first factor study's width runs (binomial source,
#: one rate); ``--curve-runs`` names others (the recipe in use: recipe+coarse3e-3+width0.125, recipe+coarse3e-3,
#: recipe+coarse3e-3+width0.5)
WIDTH_RUNS = ("base", "width0.25", "width0.5")

COLUMNS = ["name", "factor", "value", "steps", "train_cpu_s", "train_wall_s", "s_per_step", "rmse_final", "mae_final",
           "rmse_coarse", "mae_coarse", "rmse_nearest", "mae_nearest", "gain_vs_coarse_pct", "overrides"]

log = logging.getLogger("depthnet_factors")


def _key(overrides: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(overrides, sort_keys=True).encode()).hexdigest()[:10]


def run_arguments(ctx: specs.Context, name: str, out: Path) -> dict[str, Any]:
    """The keywords of :func:`train` for factor run ``name``: the quick L_f run with the factor's overrides."""
    _, _, ov = FACTORS[name]
    # ... and the networks they were measured with (quick has trained width 1/4 with PoseNet's output at 0.1 since
    # 2026-12-21; the factors measured after that name both), so that every row's name still trains its row's model
    prof = resolve("quick", **{**BASE_MODEL, **ov.get("profile", {})})
    # the factors' base keeps one rate for the whole model, the recipe they were measured against (quick steps
    # CoarseNet at 3x since 2026-12-22; the "coarse3e-3" factors name it)
    prof["train"]["lf"].pop("lr_scale", None)
    data = specs.source_spec(ctx, ov.get("source", "vkitti2"), None)
    data["options"].update(ov.get("data", {}))
    if "root" in ov:
        data["root"] = str(out / ov["root"])
        if ov["root"] == "data_big/vkitti2":
            _big_world(out)
    suffix = f"-s{SEED}" if SEED else ""  # seed 0: the folders of the runs measured before the option existed
    kw = specs.train_arguments(prof, method="lf", data=data, out_dir=out / "runs" / f"{name}-{_key(ov)}{suffix}",
                               seed=SEED, device="cpu")
    kw["keep_steps"] = tuple(range(50, kw["steps"] + 1, 50))
    if ov.get("loss"):
        kw["loss_kwargs"] = dict(ov["loss"])
    kw.update(ov.get("train", {}))
    kw["progress"] = False
    return kw


def _wall_seconds(run: Path, step: int | None = None) -> float:
    """Train wall seconds up to ``step`` (default: the end), summed over the run's sessions (losses.csv)."""
    with open(run / "losses.csv") as f:
        rows = list(csv.DictReader(f))
    total, prev = 0.0, 0.0
    for r in rows:  # "seconds" restarts at 0 on resume; single-threaded, wall = CPU time of one core
        s = float(r["seconds"])
        total += s - prev if s >= prev else s
        prev = s
        if step is not None and int(r["step"]) >= step:
            break
    return total


def _big_world(out: Path) -> None:
    """``OUT/data_big``: the quick vkitti-like world with 18 scenes of 48 frames (same generator and seed; ~35 s,
    87 MB); reused when its manifest matches."""
    from data_prep.worlds import generate_all  # noqa: PLC0415

    spec = {**resolve("quick")["data"]["vkitti2"], "scenes": 18, "frames": 48}
    generate_all(out / "data_big", {"vkitti2": spec}, seed=0)


def _cpu_from_log(done: dict[str, dict[str, Any]], log_path: Path) -> None:
    """Rows written by the first version of this script held wall seconds as ``train_cpu_s``: move them to
    ``train_wall_s`` and take the CPU seconds from the log line ``trained in X CPU s`` that followed the run."""
    lines = log_path.read_text().splitlines() if log_path.exists() else []
    for name, row in done.items():
        if row.get("train_wall_s"):
            continue
        cpu = None
        for i, line in enumerate(lines):
            if f" train {name} (" in line:
                nxt = next((ln for ln in lines[i + 1:] if "trained in" in ln), None)
                if nxt is not None:
                    cpu = float(nxt.split("trained in")[1].split()[0])
        if cpu is not None:
            row["train_wall_s"], row["train_cpu_s"] = row["train_cpu_s"], round(cpu, 1)
            row["s_per_step"] = round(cpu / float(row["steps"]), 3)


def _write_csv(path: Path, rows: list[dict[str, Any]], fieldnames: list[str] | None = None) -> None:
    """Write ``rows`` to ``path`` (rewritten; columns: ``fieldnames`` or the first row's keys)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fieldnames or list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _finished_run(ctx: specs.Context, out: Path, name: str) -> tuple[Path, dict[str, Any]] | None:
    """(folder, model config) of factor run ``name`` if it has finished, else None."""
    run = Path(run_arguments(ctx, name, out)["out_dir"])
    if not (run / "final.json").exists():
        return None
    return run, json.loads((run / "config.json").read_text())["model_config"]


def _eval_model(weights: Path, config: dict[str, Any]) -> torch.nn.Module:
    """The model of ``config`` with the saved ``weights``, in eval mode."""
    model = build_model(**config)
    model.load_state_dict(load_weights(weights), strict=True)
    return model.eval()


def score(weights: Path, config: dict[str, Any], seqs: list[Any], max_frames: int | None,
          preset: str = "kitti") -> dict[str, float]:
    """RMSE / MAE (mm) of a saved model's final depth and of its CoarseNet map alone, no adaptation, on the first
    ``max_frames`` frames of each sequence (None: all); also used by ``diagnose_real_pattern.py``."""
    model = _eval_model(weights, config)
    kw = dict(mode="none", preset=preset, max_frames=max_frames, device="cpu")
    fin = evaluate(model, seqs, **kw)["overall"]
    coarse = evaluate(model, seqs, output="coarse", **kw)["overall"]
    return {"rmse_final": fin["rmse"], "mae_final": fin["mae"], "rmse_coarse": coarse["rmse"],
            "mae_coarse": coarse["mae"]}


SOURCE_SCENES, SOURCE_CONDITIONS = ("Scene02", "Scene06"), ("clone", "fog", "sunset")


def _score_source_frames(ctx: specs.Context, out: Path, names: list[str]) -> None:
    """In-sample: each named run (a scan-source factor) scored on some of its own vkitti-like training videos, with
    the scanned input it was trained on, under the vkitti2 preset (to 80 m) and the kitti one (to 100 m).
    Writes ``OUT/source_frames.csv`` (rewritten: one row per run and preset)."""
    seqs = load_sequences("vkitti2", ctx.roots["vkitti2"], scenes=list(SOURCE_SCENES),
                          conditions=list(SOURCE_CONDITIONS), sparse_density=specs.TRAIN_DENSITY,
                          sparse_pattern="scan")
    rows = []
    for name in names:
        found = _finished_run(ctx, out, name)
        if FACTORS[name][2].get("data", {}).get("sparse_pattern") != "scan" or found is None:
            log.info("source frames: %s skipped (not a finished scan-source run)", name)
            continue
        run, cfg = found
        for preset in ("vkitti2", "kitti"):
            res = score(run / "model.safetensors", cfg, seqs, None, preset=preset)
            rows.append({"name": name, "preset": preset, "videos": len(seqs),
                         **{k: round(v, 1) for k, v in res.items()},
                         "gain_vs_coarse_pct": round(100 * (1 - res["rmse_final"] / res["rmse_coarse"]), 2)})
            log.info("source frames %s: %s", name, rows[-1])
    _write_csv(out / "source_frames.csv", rows)


def _score_oa(ctx: specs.Context, out: Path, names: list[str], seqs: list[Any], preset: str,
              max_frames: int | None) -> None:
    """Each named finished run scored without and with L_f's online adaptation (mode ``lf``, the profile's
    ``online.lr``) on the factor script's train videos. Writes ``OUT/oa.csv`` (rewritten)."""
    lr = float(ctx.profile["online"]["lr"])
    rows = []
    for name in names:
        found = _finished_run(ctx, out, name)
        if found is None:
            continue
        run, cfg = found
        model = _eval_model(run / "model.safetensors", cfg)
        kw = dict(preset=preset, max_frames=max_frames, device="cpu")
        r0 = evaluate(model, seqs, mode="none", **kw)["overall"]
        r1 = evaluate(model, seqs, mode="lf", lr=lr, **kw)["overall"]
        rows.append({"name": name, "online_lr": lr, "rmse_lf": round(r0["rmse"], 1), "mae_lf": round(r0["mae"], 1),
                     "rmse_lf_oa": round(r1["rmse"], 1), "mae_lf_oa": round(r1["mae"], 1),
                     "oa_change_pct": round(100 * (r1["rmse"] / r0["rmse"] - 1), 2)})
        log.info("OA %s: %s", name, rows[-1])
    _write_csv(out / "oa.csv", rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", help="results folder: its data/ (notebook 01 or `metacomp prepare`) and the runs")
    ap.add_argument("--only", nargs="*", help="factor run names (default: all, in priority order)")
    ap.add_argument("--max-frames", type=int, default=24, help="first frames of each kitti-like train video")
    ap.add_argument("--curve", action="store_true", help="also score every kept checkpoint of the --curve-runs")
    ap.add_argument("--curve-runs", nargs="*", default=list(WIDTH_RUNS),
                    help=f"the factor runs --curve scores (default: {' '.join(WIDTH_RUNS)})")
    ap.add_argument("--list", action="store_true", help="print the factor runs and exit")
    ap.add_argument("--oa", action="store_true",
                    help="also score the --only runs with L_f's online adaptation (the profile's rate) on the same "
                         "train videos, into oa.csv (L_f and L_f+OA RMSE / MAE)")
    ap.add_argument("--source-frames", action="store_true",
                    help="also score the --only runs (vkitti-like source) in-sample on 6 of their own source videos "
                         "(Scene02 and Scene06 under clone, fog, sunset; the scanned input), into source_frames.csv")
    ap.add_argument("--seed", type=int, default=0,
                    help="the runs' seed (initialisation, data order, augmentation); rows are named NAME@sSEED when "
                         "it is not 0 (a seed's spread of a factor's gain)")
    args = ap.parse_args()
    unknown = [n for n in (args.only or []) + args.curve_runs if n not in FACTORS]
    if unknown:
        ap.error(f"unknown factor runs {unknown} (--list prints them)")
    global SEED
    SEED = args.seed
    if args.list:
        for name, (factor, value, ov) in FACTORS.items():
            print(f"{name:22s} {factor:20s} {value:30s} {json.dumps(ov)}")
        return
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s",
                        handlers=[logging.FileHandler(out / "factors.log"), logging.StreamHandler(sys.stdout)])
    ctx = specs.context("quick", out, device="cpu", progress=False)
    # the factors' base is the recipe they were measured against: the source's binomial 5 % (quick has trained on the
    # LiDAR-like scan since; the "scan" factors name it)
    ctx.profile["data"]["vkitti2_source_pattern"] = "binomial"
    spec, preset = specs.target_spec(ctx, "kitti")
    seqs = load_sequences(spec["kind"], spec["root"], **{**spec["options"], "split": "train"})
    log.info("%d kitti-like train videos (%s), first %d frames each", len(seqs), [s.name for s in seqs],
             args.max_frames)
    near = evaluate_reference(seqs, "nearest", preset, max_frames=args.max_frames)["overall"]
    table_path = out / "factors.csv"
    done: dict[str, dict[str, Any]] = {}
    if table_path.exists():
        with open(table_path) as f:
            done = {r["name"]: r for r in csv.DictReader(f)}
        _cpu_from_log(done, out / "factors.log")
    for name in args.only or list(FACTORS):
        factor, value, ov = FACTORS[name]
        kw = run_arguments(ctx, name, out)
        run = Path(kw["out_dir"])
        row = f"{name}@s{SEED}" if SEED else name
        if row not in done or not (run / "final.json").exists():
            log.info("train %s (%s = %s): %s", name, factor, value, json.dumps(ov))
            resumed = (run / "losses.csv").exists()
            t0 = time.process_time()
            train(**kw)
            cpu = time.process_time() - t0  # one thread: the CPU seconds of the training (other load excluded)
            wall = _wall_seconds(run)
            if resumed:  # an earlier session trained part of it: its CPU time is estimated from its wall time
                cpu = wall
            log.info("  trained in %.1f CPU s, %.1f s wall", cpu, wall)
            cfg = json.loads((run / "config.json").read_text())["model_config"]
            res = score(run / "model.safetensors", cfg, seqs, args.max_frames)
            done[row] = {"name": row, "factor": factor, "value": value, "steps": kw["steps"],
                         "train_cpu_s": round(cpu, 1), "train_wall_s": round(wall, 1),
                         "s_per_step": round(cpu / kw["steps"], 3),
                         **{k: round(v, 1) for k, v in res.items()},
                         "rmse_nearest": round(near["rmse"], 1), "mae_nearest": round(near["mae"], 1),
                         "gain_vs_coarse_pct": round(100 * (1 - res["rmse_final"] / res["rmse_coarse"]), 2),
                         "overrides": json.dumps(ov, sort_keys=True)}
            log.info("  %s", {k: done[row][k] for k in COLUMNS[3:13]})
            _write_csv(table_path, list(done.values()), COLUMNS)  # rewritten after every run: resumable
    if args.source_frames:
        _score_source_frames(ctx, out, args.only or [])
    if args.oa:
        _score_oa(ctx, out, args.only or [], seqs, preset, args.max_frames)
    if args.curve:
        rows = []
        for name in args.curve_runs:
            kw = run_arguments(ctx, name, out)
            run = Path(kw["out_dir"])
            if not (run / "final.json").exists():
                continue
            cfg = json.loads((run / "config.json").read_text())["model_config"]
            row = done.get(name, {})
            ratio = float(row["train_cpu_s"]) / _wall_seconds(run) if row.get("train_cpu_s") else 1.0
            for step in kw["keep_steps"]:
                res = score(run / "checkpoints" / f"step-{step:07d}" / "model.safetensors", cfg, seqs, args.max_frames)
                rows.append({"name": name, "width": cfg["width"], "step": step,
                             # CPU seconds at a checkpoint: its wall seconds times the run's CPU / wall ratio
                             "train_cpu_s": round(ratio * _wall_seconds(run, step), 1), **{k: round(v, 1) for k, v in res.items()},
                             "rmse_nearest": round(near["rmse"], 1)})
                log.info("curve %s step %d: %s", name, step, rows[-1])
        _write_csv(out / "curves.csv", rows)


if __name__ == "__main__":
    main()
