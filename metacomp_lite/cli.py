"""The ``metacomp`` command: each subcommand maps its flags onto one package function.

    metacomp prepare synthetic --profile P --out DIR          data_prep.worlds.generate_all
    metacomp prepare kitti-raw --raw DIR --out DIR            data_prep.kitti_raw.convert_kitti_raw
    metacomp train --method {lf,bml,dml} [--no-coarse] --data KIND:ROOT --profile P --out RUN_DIR
                                                              metacomp_lite.train.train
    metacomp adapt --checkpoint RUN_DIR --data KIND:ROOT --mode {none,lf,bml,dml} --out DIR
                                                              metacomp_lite.online.evaluate
    metacomp reproduce --profile P --out DIR                  metacomp_lite.pipeline.reproduce

``--data KIND:ROOT`` takes ``vkitti2:``, ``kitti:`` or ``void:`` followed by the root of a tree in that
dataset's layout (a real dataset or one written by ``metacomp prepare``). ``prepare`` is the only command that
imports ``data_prep`` (the renderer and converter are not part of the model package).

``train`` and ``adapt`` also run under torchrun (docs/distributed.md), e.g.
``torchrun --nproc_per_node 4 -m metacomp_lite.cli train ...``: the ranks split every batch (train) or the
videos (adapt), and only rank 0 prints and writes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

KINDS = ("kitti", "vkitti2", "void")


def _data_arg(text: str) -> tuple[str, str]:
    kind, sep, root = text.partition(":")
    if not sep or kind not in KINDS or not root:
        raise argparse.ArgumentTypeError(f"--data expects KIND:ROOT with KIND in {KINDS}, got {text!r}")
    return kind, root


def _options(pairs: list[str]) -> dict[str, Any]:
    """``--option key=value`` pairs; values parsed as JSON when they parse (numbers, lists), else strings."""
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"--option expects key=value, got {pair!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def cmd_prepare(args: argparse.Namespace) -> int:
    if args.what == "synthetic":
        from data_prep.worlds import generate_all

        from .profiles import get_profile

        spec = {k: v for k, v in get_profile(args.profile)["data"].items() if k in ("vkitti2", "kitti", "void")}
        if not spec:
            raise SystemExit(f"profile {args.profile!r} has no synthetic worlds (it expects real dataset roots)")
        manifest = generate_all(args.out, spec, seed=args.seed)
        print(json.dumps({k: v for k, v in manifest.items() if k != "sequences"}, indent=2, default=str))
        return 0
    from data_prep.kitti_raw import convert_kitti_raw

    if not args.raw:
        raise SystemExit("prepare kitti-raw needs --raw DIR (a KITTI raw tree: <date>/<drive>_sync, calib files)")
    convert_kitti_raw(args.raw, args.out)
    return 0


def _is_main() -> bool:
    from . import distributed

    return distributed.is_main()


def cmd_train(args: argparse.Namespace) -> int:
    from . import distributed
    from .profiles import get_profile
    from .train import train

    distributed.init_from_env(args.device)

    prof = get_profile(args.profile)
    hp = dict(prof["train"][args.method])
    kind, root = args.data
    options = _options(args.option)
    if kind == "vkitti2":
        options.setdefault("sparse_density", args.density)
    run = train(method=args.method, data={"kind": kind, "root": root, "options": options}, out_dir=args.out,
                model_config={**prof["model"], "use_coarse": not args.no_coarse},
                steps=args.steps if args.steps is not None else (hp.get("steps") or None),
                epochs=hp.get("epochs"), batch_size=args.batch_size or hp["batch_size"],
                lr=args.lr if args.lr is not None else hp["lr"],
                alpha=args.alpha if args.alpha is not None else hp.get("alpha", 0.0),
                first_order=args.first_order or hp.get("first_order", False), seed=args.seed, device=args.device,
                ckpt_every=hp.get("ckpt_every", 50), init_from=args.init_from,
                progress=not args.quiet and _is_main(), amp=args.amp or False)
    if _is_main():
        print(run)
    return 0


def cmd_adapt(args: argparse.Namespace) -> int:
    from . import distributed
    from .data import load_sequences
    from .online import evaluate
    from .profiles import get_profile
    from .train import load_trained

    kind, root = args.data
    prof = get_profile(args.profile)
    split = distributed.init_from_env(args.device)  # under torchrun: the videos are split over the ranks
    model = load_trained(args.checkpoint, device=args.device)
    seqs = load_sequences(kind, root, **_options(args.option))
    res = evaluate(model, seqs, mode=args.mode, lr=args.lr if args.lr is not None else prof["online"]["lr"],
                   steps_per_frame=args.steps_per_frame, preset=args.preset or kind, out_dir=args.out,
                   device=args.device, progress=not args.quiet and _is_main(), distributed=split)
    if _is_main():
        print(json.dumps({"overall": res["overall"], "skipped": res["skipped"], "out": str(args.out)}, indent=2))
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .pipeline import NotebookFailed, reproduce

    roots = {"vkitti2": args.vkitti2_root, "kitti": args.kitti_root, "void": args.void_root}
    try:
        reproduce(profile=args.profile, out_dir=args.out or f"results/{args.profile}", figures_dir=args.figures,
                  device=args.device, notebooks=args.notebooks, roots=roots)
    except NotebookFailed:
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="metacomp", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    pr = sub.add_parser("prepare", help="write the procedural worlds, or convert a KITTI raw tree")
    pr.add_argument("what", choices=["synthetic", "kitti-raw"])
    pr.add_argument("--profile", default="quick", help="sizes of the worlds (synthetic)")
    pr.add_argument("--out", required=True, type=Path, help="output root")
    pr.add_argument("--raw", type=Path, help="KITTI raw root (kitti-raw)")
    pr.add_argument("--seed", type=int, default=0)
    pr.set_defaults(func=cmd_prepare)

    tr = sub.add_parser("train", help="train a model with L_f, BML or DML")
    tr.add_argument("--method", required=True, choices=["lf", "bml", "dml"])
    tr.add_argument("--no-coarse", action="store_true", help="no CoarseNet: the (-) rows of Table I")
    tr.add_argument("--data", required=True, type=_data_arg, help="KIND:ROOT of the training data")
    tr.add_argument("--profile", default="quick", help="hyper-parameters and model size")
    tr.add_argument("--out", required=True, type=Path, help="run folder (resumed if it holds the same run)")
    tr.add_argument("--density", type=float, default=0.05, help="vkitti2 binomial training density")
    tr.add_argument("--option", action="append", help="extra load_sequences option key=value (repeatable)")
    tr.add_argument("--steps", type=int)
    tr.add_argument("--batch-size", type=int)
    tr.add_argument("--lr", type=float)
    tr.add_argument("--alpha", type=float)
    tr.add_argument("--first-order", action="store_true")
    tr.add_argument("--init-from", help="a finished run folder to start from")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--device", default="auto")
    tr.add_argument("--amp", choices=["auto", "bf16", "fp16"],
                    help="mixed precision for --method lf (auto: bf16, or fp16+GradScaler on GPUs without bf16)")
    tr.add_argument("--quiet", action="store_true")
    tr.set_defaults(func=cmd_train)

    ad = sub.add_parser("adapt", help="online adaptation / evaluation of a trained run on videos")
    ad.add_argument("--checkpoint", required=True, type=Path, help="a finished run folder")
    ad.add_argument("--data", required=True, type=_data_arg, help="KIND:ROOT of the target videos")
    ad.add_argument("--mode", required=True, choices=["none", "lf", "bml", "dml"])
    ad.add_argument("--out", required=True, type=Path)
    ad.add_argument("--profile", default="quick", help="online learning rate default")
    ad.add_argument("--lr", type=float)
    ad.add_argument("--steps-per-frame", type=int, default=1)
    ad.add_argument("--preset", choices=["kitti", "vkitti2", "void"], help="evaluation range (default: KIND)")
    ad.add_argument("--option", action="append", help="load_sequences option key=value (repeatable)")
    ad.add_argument("--device", default="auto")
    ad.add_argument("--quiet", action="store_true")
    ad.set_defaults(func=cmd_adapt)

    rp = sub.add_parser("reproduce", help="all notebooks in order (the main job)")
    rp.add_argument("--profile", default="quick")
    rp.add_argument("--out", help="results folder (default results/PROFILE)")
    rp.add_argument("--figures", default="paper_figures")
    rp.add_argument("--device", default="auto")
    rp.add_argument("--notebooks", nargs="*", help="a subset, e.g. 01_data_preparation 02_baseline_training")
    rp.add_argument("--vkitti2-root", help="real VKITTI2 root (replaces the vkitti-like world)")
    rp.add_argument("--kitti-root", help="real KITTI root (replaces the kitti-like world)")
    rp.add_argument("--void-root", help="real VOID root (replaces the void-like world)")
    rp.set_defaults(func=cmd_reproduce)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from . import distributed

    joined_before = distributed.is_initialized()
    try:
        return int(args.func(args) or 0)
    finally:
        if not joined_before:  # a process group this command joined (torchrun) is left again
            distributed.cleanup()


if __name__ == "__main__":
    sys.exit(main())
