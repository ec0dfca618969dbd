"""Which sparse pattern DepthNet's corrections carry to: the factor runs of ``scripts/depthnet_factors.py`` (``base``:
the binomial source, ``scan``, ``mix``) scored on the real drive 0013's frames 40-119, which no table reports (quick
scores its first 39), with the real target's protocol (the LiDAR thinned at random to 5 % of the pixels) and with
the LiDAR as read (every second ring, ~30 % of the 64x224 pixels). Final depth and CoarseNet only, no adaptation.

    OMP_NUM_THREADS=1 .venv/bin/python scripts/diagnose_real_pattern.py results/factors
    OMP_NUM_THREADS=1 .venv/bin/python scripts/diagnose_real_pattern.py results/factors --runs NAME [NAME ...]
    OMP_NUM_THREADS=1 .venv/bin/python scripts/diagnose_real_pattern.py results/factors --oa RUN [RUN ...]

``--runs``: the factor runs to score by name (default ``base``, ``scan``, ``mix``; ``NAME@s1``: its seed-1 run).
``--bins``: instead, per ground-truth depth range, the RMSE and the mean error (bias) of the final depth, of CoarseNet's
map and of the final depth with a grey image, the mean log-correction log(final / coarse), and the pooled RMSE after a
per-frame median rescale of the final depth to the sparse points (is the loss a scale offset?), on the same 80 frames at
5 %; with ``--kitti-train`` on the factor script's kitti-like train videos instead (the first 24 frames of each). Prints
RMSE / MAE (mm); docs/decisions.md, "The source's sensor pattern" and "Why the real frames' DepthNet is worse than its
map", holds the measured output. ``--conf-bins``: instead, per band of CoarseNet's output confidence, the same RMSE of
the final depth and of the map, and the pooled RMSE of the final depth with its log-correction scaled by ``(1 -
confidence)`` or cut where the confidence exceeds a threshold, applied after training (would a correction bounded where
the map is reliable help?). ``--oa``: instead, score the given run folders on the same 80 frames (the protocol's 5 %)
without and with L_f's online adaptation (the profile's ``online.lr``), overall and per frame in the clip's first 40
frames and after (docs/decisions.md, "PoseNet's translation and the photometric term's headroom").
"""
import json
import os
import re
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

from depthnet_factors import score  # noqa: E402  (this folder: the factor runs' scorer)
from metacomp_lite.study import run_specs as specs  # noqa: E402
from metacomp_lite.method.data import load_sequences  # noqa: E402
from metacomp_lite.study.reference_fills import evaluate_reference  # noqa: E402


def _unreported_frames(spec: dict, dens: float | None) -> list:
    """Drive 0013's frames 40-119 (quick scores its first 39) at input density ``dens`` (None: the LiDAR as read)."""
    o = {**spec["options"], "resample_density": dens}
    o.pop("max_frames", None)
    o["sequences"] = [s for s in o["sequences"] if "0013" in s]
    seqs = load_sequences(spec["kind"], spec["root"], **o)
    for s in seqs:
        s.records = s.records[40:]
    return seqs


def online_check(ctx: specs.Context, spec: dict, preset: str, runs: list[str]) -> None:
    """L_f and L_f+OA of each run on the unreported frames at the protocol's 5 %; per-frame split at clip frame 40."""
    from metacomp_lite.method.online import adapt_online  # noqa: PLC0415
    from metacomp_lite.method.runs import load_trained  # noqa: PLC0415

    seqs = _unreported_frames(spec, 0.05)
    lr = float(ctx.profile["online"]["lr"])
    for run in runs:
        net = load_trained(Path(run), device="cpu").eval()
        per = {}
        for mode in ("none", "lf"):
            rows = [r for s in seqs for r in adapt_online(net, s, mode, lr=lr, preset=preset, device="cpu")[0]]
            per[mode] = torch.tensor([r["rmse"] for r in rows], dtype=torch.float64)
        rel = per["lf"] / per["none"] - 1
        print(f"{Path(run).name}: RMSE per frame mean, L_f {per['none'].mean():.1f}, L_f+OA {per['lf'].mean():.1f} mm "
              f"({100 * (per['lf'].mean() / per['none'].mean() - 1):+.2f} %); per-frame change frames 0-39 "
              f"{100 * rel[:40].mean():+.2f} %, 40-{len(rel) - 1} {100 * rel[40:].mean():+.2f} %", flush=True)


def _run_name(folder: str) -> str:
    """A factor run's name from its folder ``<name>-<hash>[-s<seed>]``: ``<name>``, or ``<name>@s<seed>`` for a run of
    another seed than 0 (``depthnet_factors.py --seed``). Names may hold dashes (``recipe+lr3e-3``)."""
    m = re.fullmatch(r"(.+)-[0-9a-f]{10}(?:-(s\d+))?", folder)
    if m is None:
        return folder
    return m.group(1) + (f"@{m.group(2)}" if m.group(2) else "")


def depth_bins(net, seqs: list, preset: dict) -> None:
    """Print, per ground-truth depth range (m), what DepthNet does to its CoarseNet map (``--bins``)."""
    import numpy as np  # noqa: PLC0415

    from diagnose_appearance import BINS, frame_arrays  # noqa: PLC0415

    acc: dict[str, list] = {k: [] for k in ("gt", "final", "coarse", "grey", "aligned")}
    with torch.no_grad():
        for s in seqs:
            for i in range(len(s)):
                item = s[i]
                gt, sp = item["gt"][0].numpy(), item["sparse"][0].numpy()
                m, v = (gt > preset["min_depth"]) & (gt <= preset["max_depth"]), sp > 0
                maps = frame_arrays(net, item)
                maps["aligned"] = maps["final"] * np.median(sp[v] / np.maximum(maps["final"][v], 1e-3))
                for k, x in maps.items():
                    acc[k].append(np.clip(x, preset["pred_min"], preset["pred_max"])[m])
                acc["gt"].append(gt[m])
    c = {k: np.concatenate(x) for k, x in acc.items()}
    logr = np.log(c["final"] / c["coarse"])
    rmse = lambda k, b: float(np.sqrt(((c[k][b] - c["gt"][b]) ** 2).mean())) * 1000  # noqa: E731
    bias = lambda k, b: float((c[k][b] - c["gt"][b]).mean()) * 1000  # noqa: E731
    every = np.ones_like(c["gt"], dtype=bool)
    print(f"  pooled RMSE (mm): final {rmse('final', every):.0f}, coarse {rmse('coarse', every):.0f}, grey image "
          f"{rmse('grey', every):.0f}, final rescaled to the sparse points per frame {rmse('aligned', every):.0f}; "
          f"mean log-correction {logr.mean():+.4f}")
    for lo, hi in BINS + ((BINS[-1][1], float("inf")),):
        b = (c["gt"] > lo) & (c["gt"] <= hi)
        if b.any():
            print(f"  {lo:g}-{hi:g} m ({b.mean():.1%} of the pixels): RMSE final {rmse('final', b):.0f}, coarse "
                  f"{rmse('coarse', b):.0f}, grey {rmse('grey', b):.0f}; bias final {bias('final', b):+.0f}, coarse "
                  f"{bias('coarse', b):+.0f} mm; log-correction mean {logr[b].mean():+.4f}, |.| "
                  f"{np.abs(logr[b]).mean():.4f}", flush=True)


CONF_BANDS = (0.0, 0.05, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0)


def confidence_bins(net, seqs: list, preset: dict) -> None:
    """Print, per band of CoarseNet's output confidence, what DepthNet does to its map, and what a post-hoc gate on
    the log-correction (``(1 - c) * log(final / coarse)``, or none where ``c`` > a threshold) would score
    (``--conf-bins``; RMSE in mm, the preset's valid pixels and prediction clip)."""
    import numpy as np  # noqa: PLC0415

    acc: dict[str, list] = {k: [] for k in ("gt", "final", "coarse", "conf")}
    with torch.no_grad():
        for s in seqs:
            for i in range(len(s)):
                item = s[i]
                gt = item["gt"][0].numpy()
                m = (gt > preset["min_depth"]) & (gt <= preset["max_depth"])
                coarse, conf = net.forward_coarse(item["sparse"][None])
                final = net.forward_depth(item["image"][None], coarse, item["sparse"][None], conf)
                acc["final"].append(final[0, 0].numpy()[m])
                acc["coarse"].append(coarse[0, 0].numpy()[m])
                acc["conf"].append(conf[0, 0].numpy()[m])
                acc["gt"].append(gt[m])
    c = {k: np.concatenate(x).astype(np.float64) for k, x in acc.items()}
    clip = lambda x: np.clip(x, preset["pred_min"], preset["pred_max"])  # noqa: E731
    rmse = lambda x, b: float(np.sqrt(((clip(x[b]) - c["gt"][b]) ** 2).mean())) * 1000  # noqa: E731
    logr = np.log(np.maximum(c["final"], 1e-6) / np.maximum(c["coarse"], 1e-6))
    every = np.ones_like(c["gt"], dtype=bool)
    q = np.quantile(c["conf"], [0.1, 0.5, 0.9])
    print(f"  pooled RMSE (mm): final {rmse(c['final'], every):.0f}, coarse {rmse(c['coarse'], every):.0f}; "
          f"confidence quantiles 10/50/90 % {q[0]:.3f} / {q[1]:.3f} / {q[2]:.3f}")
    for lo, hi in zip(CONF_BANDS[:-1], CONF_BANDS[1:]):
        b = (c["conf"] > lo) & (c["conf"] <= hi) if lo > 0 else c["conf"] <= hi
        if b.any():
            print(f"  confidence {lo:g}-{hi:g} ({b.mean():.1%} of the pixels, mean depth {c['gt'][b].mean():.1f} m): "
                  f"RMSE final {rmse(c['final'], b):.0f}, coarse {rmse(c['coarse'], b):.0f}; log-correction mean "
                  f"{logr[b].mean():+.4f}", flush=True)
    gated = c["coarse"] * np.exp((1 - c["conf"]) * logr)
    cuts = ", ".join(f"c > {t:g}: {rmse(np.where(c['conf'] > t, c['coarse'], c['final']), every):.0f}"
                     for t in (0.05, 0.1, 0.2, 0.4))
    print(f"  post-hoc gates, pooled RMSE (mm): (1 - c) x correction {rmse(gated, every):.0f}; no correction where "
          f"{cuts}", flush=True)


def main() -> None:
    torch.set_num_threads(1)
    factors = Path(sys.argv[1] if len(sys.argv) > 1 else "results/factors")
    ctx = specs.context("quick", factors, device="cpu", progress=False)
    spec, preset = specs.target_spec(ctx, "kitti_real")
    if "--oa" in sys.argv:
        online_check(ctx, spec, preset, sys.argv[sys.argv.index("--oa") + 1:])
        return
    runs = {_run_name(p.name): p for p in (factors / "runs").iterdir() if (p / "final.json").exists()}
    names = ([a for a in sys.argv[sys.argv.index("--runs") + 1:] if not a.startswith("--")] if "--runs" in sys.argv
             else ["base", "scan", "mix"])
    if "--bins" in sys.argv or "--conf-bins" in sys.argv:
        from metacomp_lite.method.online import EVAL_PRESETS  # noqa: PLC0415
        from metacomp_lite.method.runs import load_trained  # noqa: PLC0415

        if "--kitti-train" in sys.argv:
            spec, preset = specs.target_spec(ctx, "kitti")
            seqs = load_sequences(spec["kind"], spec["root"], **{**spec["options"], "split": "train", "max_frames": 24})
        else:
            seqs = _unreported_frames(spec, 0.05)
        for name in [n for n in names if n in runs]:
            print(name, "(kitti-like train videos)" if "--kitti-train" in sys.argv else "(real frames 40-119, 5 %)")
            show = confidence_bins if "--conf-bins" in sys.argv else depth_bins
            show(load_trained(runs[name], device="cpu").eval(), seqs, EVAL_PRESETS[preset])
        return
    for dens in (0.05, None):
        seqs = _unreported_frames(spec, dens)
        near = evaluate_reference(seqs, "nearest", preset)["overall"]
        n = sum(len(s.records) for s in seqs)
        print(f"density {dens}: {n} frames, nearest {near['rmse']:.1f} / {near['mae']:.1f}")
        for name in [n for n in names if n in runs]:
            cfg = json.loads((runs[name] / "config.json").read_text())["model_config"]
            r = score(runs[name] / "model.safetensors", cfg, seqs, None, preset=preset)
            print(f"  {name}: final {r['rmse_final']:.1f} / {r['mae_final']:.1f}  "
                  f"coarse {r['rmse_coarse']:.1f} / {r['mae_coarse']:.1f}  "
                  f"gain {100 * (1 - r['rmse_final'] / r['rmse_coarse']):.1f} %", flush=True)


if __name__ == "__main__":
    main()
