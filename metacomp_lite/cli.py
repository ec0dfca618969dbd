"""The ``metacomp`` command: each subcommand maps its flags onto one package function.

    metacomp prepare synthetic --profile P --out DIR          data_prep.worlds.generate_all
    metacomp prepare kitti-raw --raw DIR --out DIR            data_prep.kitti_raw.convert_kitti_raw
    metacomp train --method {lf,bml,dml} [--no-coarse] --data KIND:ROOT --profile P --out RUN_DIR
                                                              metacomp_lite.method.train.train
    metacomp adapt --checkpoint RUN_DIR --data KIND:ROOT [--target T] --mode MODE --out DIR
          (MODE: none, lf, bml, dml; the simpler rules norm, decoder, mad)
                                                              metacomp_lite.method.online.evaluate
    metacomp reproduce --profile P --out DIR                  metacomp_lite.reproduce.reproduce

``--data KIND:ROOT`` takes ``vkitti2:``, ``kitti:`` or ``void:`` followed by the root of a tree in that
dataset's layout (a real dataset or one written by ``metacomp prepare``). ``prepare`` is the only command that
imports ``data_prep`` (the renderer and converter are not part of the model package).

One resolver, one protocol: ``train`` resolves (profile, method, data, seed) to the arguments of ``train()`` with
:func:`metacomp_lite.experiments.train_arguments` and reads the data as the grid does
(:func:`~metacomp_lite.experiments.source_spec`: the kitti and void *train* splits, vkitti2 at ``--density``), so
``metacomp train --method dml --profile quick`` is the notebooks' DML (warm-started from step 180 of an L_f run).
``adapt --target`` reads the target videos as the tables do (:func:`~metacomp_lite.experiments.target_spec`).

``train`` and ``adapt`` also run under torchrun (docs/distributed.md), e.g.
``torchrun --nproc_per_node 4 -m metacomp_lite.cli train ...``: the ranks split every batch (train) or the
videos (adapt), and only rank 0 prints and writes.

Errors are printed as ``error: <message>`` (exit status 1; ``--debug`` adds the traceback); Ctrl-C during
``train`` finishes and checkpoints the current step and says how to resume (exit status 130).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import sys
import traceback
import warnings
from pathlib import Path
from typing import Any

from .method.defaults import TRAIN_DENSITY
from .study.profiles import profile_names

KINDS = ("kitti", "vkitti2", "void")
#: ``adapt --target``: the target protocols of the tables (experiments.target_spec) and the data kind each reads.
#: online.MODES, spelled out so that parsing the flags imports no torch (tests/test_online_rules.py compares them)
ONLINE_MODES = ("none", "lf", "bml", "dml", "norm", "decoder", "mad")
TARGETS = {"kitti": "kitti", "kitti_real": "kitti", "vkitti2": "vkitti2"}


class CLIError(Exception):
    """A usage error found after parsing (printed as ``error: ...``)."""


def _data_arg(text: str) -> tuple[str, str]:
    kind, sep, root = text.partition(":")
    if not sep or kind not in KINDS or not root:
        raise argparse.ArgumentTypeError(f"--data expects KIND:ROOT with KIND in {KINDS}, got {text!r}")
    return kind, root


def _options(pairs: list[str] | None) -> dict[str, Any]:
    """``--option key=value`` pairs; values parsed as JSON when they parse (numbers, lists, true/false), else
    strings; ``True``/``False`` are accepted too."""
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise CLIError(f"--option expects key=value, got {pair!r}")
        if value in ("True", "False"):
            out[key] = value == "True"
            continue
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


# The library's messages speak Python (keyword arguments); the command line's hints speak flags.
_OPTION_KEYS = ("on_bad_frame", "check_max_255", "split", "sparse_density", "resample_density", "crop", "downscale",
                "max_frames", "conditions", "scenes", "sequences", "camera", "void_points", "sparse_seed")
_OPTION_RE = re.compile(r"\b(" + "|".join(_OPTION_KEYS) + r")=(['\"]?)([\w.%\-]+)\2")


def cli_spelling(message: str) -> str:
    """Rewrite the hints of a library message in command-line spelling (``on_bad_frame="skip"`` ->
    ``--option on_bad_frame=skip``, ``load_sequences('void', ...)`` -> ``--data void:ROOT``, ...)."""
    def option(m: re.Match) -> str:
        value = {"True": "true", "False": "false"}.get(m[3], m[3])
        return f"--option {m[1]}={value}"

    message = re.sub(r"load_sequences\((['\"])(\w+)\1, \.\.\.\)", r"--data \2:ROOT", message)
    message = _OPTION_RE.sub(option, message)
    for py, cli in (("another out_dir", "another --out"), ("overwrite=True", "--overwrite"),
                    ("lf_run=its folder", "--lf-run DIR"), ("init_from", "--init-from")):
        message = message.replace(py, cli)
    return message


# ------------------------------------------------------------------------------------------------ prepare

def cmd_prepare(args: argparse.Namespace) -> int:
    if args.what == "synthetic":
        from data_prep.worlds import generate_all

        from .study.profiles import get_profile

        spec = {k: v for k, v in get_profile(args.profile)["data"].items() if k in ("vkitti2", "kitti", "void")}
        if not spec:
            raise CLIError(f"profile {args.profile!r} has no synthetic worlds (it expects real dataset roots)")
        manifest = generate_all(args.out, spec, seed=args.seed)
        print(json.dumps({k: v for k, v in manifest.items() if k != "sequences"}, indent=2, default=str))
        return 0
    from data_prep.kitti_raw import convert_kitti_raw

    if not args.raw:
        raise CLIError("prepare kitti-raw needs --raw DIR (a KITTI raw tree: <date>/<drive>_sync, calib files)")
    convert_kitti_raw(args.raw, args.out, accumulate=args.accumulate, summary_name=args.summary_name)
    return 0


def _is_main() -> bool:
    from .method import distributed

    return distributed.is_main()


# ------------------------------------------------------------------------------------------------ train

def _context(profile: dict[str, Any], out: Path, roots: dict[str, str], device: str):
    """An experiments.Context for the resolvers (no side effects: no thread setting, no folder)."""
    from . import experiments as X

    return X.Context(profile=profile, out=Path(out), roots={k: Path(v) for k, v in roots.items()}, device=device)


def train_plan(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The ``train()`` keyword sets that ``metacomp train`` runs, in order: the L_f warm start (when the profile
    starts meta-training from an L_f run and neither ``--init-from`` nor ``--from-scratch`` is given), then the
    asked run. The flags that override the profile (``--steps``, ``--lr``, ...) apply to the asked run only."""
    from . import experiments as X
    from .study.profiles import get_profile

    prof = get_profile(args.profile)
    kind, root = args.data
    ctx = _context(prof, args.out, {kind: root}, args.device)
    data = X.source_spec(ctx, kind, args.density)  # the grid's reading: train splits, vkitti2 at the density
    data["options"].update(_options(args.option))
    use_coarse = not args.no_coarse
    warm = X.warm_start_step(prof, args.method) is not False and not args.init_from and not args.from_scratch
    common = dict(data=data, use_coarse=use_coarse, seed=args.seed, device=args.device)
    plan = []
    lf_run = None
    if warm:
        lf_run = Path(args.lf_run) if args.lf_run else Path(args.out) / "lf_warm_start"
        plan.append(X.train_arguments(prof, method="lf", out_dir=lf_run, **common))
    kw = X.train_arguments(prof, method=args.method, out_dir=args.out, lf_run=lf_run, warm_start=warm, **common)
    if args.init_from:  # the given weights only: a run folder's final weights carry no optimiser state to continue
        kw["init_from"] = str(args.init_from)
        kw.pop("init_continue", None)
    for flag, key in (("steps", "steps"), ("batch_size", "batch_size"), ("lr", "lr"), ("alpha", "alpha")):
        if getattr(args, flag) is not None:
            kw[key] = getattr(args, flag)
    if args.first_order:
        kw["first_order"] = True
    if getattr(args, "inner_rule", None) and args.method != "lf":
        kw["inner_rule"] = args.inner_rule
    if args.amp:
        kw["amp"] = args.amp
    plan.append(kw)
    return plan


def cmd_train(args: argparse.Namespace) -> int:
    from .method import distributed
    from .method.train import train

    plan = train_plan(args)
    if args.dry_run:
        print(json.dumps({"runs": plan}, indent=2, default=str))
        return 0
    distributed.init_from_env(args.device)
    show = not args.quiet and _is_main()
    for i, kw in enumerate(plan):
        if show and len(plan) > 1:
            role = "L_f warm start" if i < len(plan) - 1 else f"{kw['method']} from {kw['init_from']}"
            print(f"[{i + 1}/{len(plan)}] {role}: {kw['out_dir']}", file=sys.stderr, flush=True)
        run = train(progress=show, **kw)
    if _is_main():
        print(run)
    return 0


# ------------------------------------------------------------------------------------------------ adapt

def adapt_plan(args: argparse.Namespace) -> dict[str, Any]:
    """What ``metacomp adapt`` evaluates: {"data" (load_sequences spec), "preset", "lr", "steps_per_frame",
    "max_frames", "target"}. With ``--target`` the videos are read exactly as the tables read them."""
    from . import experiments as X
    from .study.profiles import get_profile

    prof = get_profile(args.profile)
    kind, root = args.data
    if args.target:
        if TARGETS[args.target] != kind:
            raise CLIError(f"--target {args.target} reads {TARGETS[args.target]} videos; got --data {kind}:...")
        ctx = _context(prof, args.out, {args.target: root}, args.device)
        data, preset = X.target_spec(ctx, args.target, test_density=args.test_density, condition=args.condition)
    else:
        if args.condition:
            raise CLIError("--condition needs --target vkitti2 (or --option conditions=[...])")
        opts: dict[str, Any] = {}
        if args.test_density is not None:
            opts["sparse_density" if kind == "vkitti2" else "resample_density"] = args.test_density
        data, preset = {"kind": kind, "root": root, "options": opts}, kind
    data["options"].update(_options(args.option))
    online = prof["online"]
    return {"data": data, "preset": args.preset or preset, "target": args.target,
            "lr": args.lr if args.lr is not None else online["lr"],
            "steps_per_frame": args.steps_per_frame or online.get("steps_per_frame", 1),
            "max_frames": args.max_frames if args.max_frames is not None else online.get("max_frames")}


def checkpoint_provenance(run_dir: str | Path) -> dict[str, Any]:
    """The checkpoint an evaluation used: its resolved path, the hash of its config.json, method and CoarseNet."""
    from .method import atomic
    from .method.utils import config_hash

    run = Path(run_dir)
    cfg = atomic.read_json(run / "config.json")
    return {"path": str(run.resolve()), "config_hash": config_hash(cfg), "method": cfg.get("method"),
            "use_coarse": cfg.get("model_config", {}).get("use_coarse"), "steps": cfg.get("steps"),
            "init_from": cfg.get("init_from")}


def cmd_adapt(args: argparse.Namespace) -> int:
    from .method import distributed
    from .method.data import load_sequences
    from .method.evaluation_io import check_output_dir, evaluation_identity
    from .method.online import evaluate
    from .method.runs import load_trained

    plan = adapt_plan(args)
    data = plan["data"]
    split = distributed.init_from_env(args.device)  # under torchrun: the videos are split over the ranks
    model = load_trained(args.checkpoint, device=args.device)
    provenance = {"checkpoint": checkpoint_provenance(args.checkpoint),
                  "data": {"kind": data["kind"], "root": str(Path(data["root"]).resolve()),
                           "options": data["options"]},
                  "target": plan["target"], "profile": args.profile}
    settings = {"mode": args.mode, "lr": plan["lr"], "steps_per_frame": plan["steps_per_frame"],
                "preset": plan["preset"], "max_frames": plan["max_frames"], "device": args.device}
    extra = {"reset_ratio": args.reset_ratio} if args.reset_ratio is not None else {}
    if args.output != "depth":  # the final depth's evaluations keep the settings (and folder identity) they had
        extra["output"] = args.output
    settings.update(extra)
    seqs = load_sequences(data["kind"], data["root"], **data["options"])
    if _is_main():  # the folder is usable, and holds no evaluation of something else, before any work
        check_output_dir(args.out, evaluation_identity(settings, provenance, [s.name for s in seqs]),
                         overwrite=args.overwrite)
    res = evaluate(model, seqs, mode=args.mode, lr=plan["lr"], steps_per_frame=plan["steps_per_frame"],
                   preset=plan["preset"], max_frames=plan["max_frames"], out_dir=args.out, device=args.device,
                   progress=not args.quiet and _is_main(), distributed=split, provenance=provenance,
                   overwrite=args.overwrite, **extra)
    if _is_main():
        c = res["counters"]
        if c["frames_no_gt"]:
            warnings.warn(f"{args.out / 'frames.csv'}: {c['frames_no_gt']} of {c['frames_read']} frame(s) have no "
                          f"ground truth in the evaluated range (gt_pixels 0): adapted on, not scored, left out of "
                          "the means", RuntimeWarning, stacklevel=1)
        if c["frames_dropped"]:
            warnings.warn(f"{args.out / 'frames.csv'}: {c['frames_dropped']} frame(s) dropped for unreadable files "
                          "(status dropped; the files are listed in summary.json's 'dropped')", RuntimeWarning,
                          stacklevel=1)
        print(json.dumps({"overall": res["overall"], "skipped": res["skipped"], "counters": c,
                          "out": str(args.out)}, indent=2))
    return 0


# ------------------------------------------------------------------------------------------------ reproduce

def _parameters(items: list[str] | None) -> dict[str, Any]:
    """``NAME=VALUE`` strings -> {NAME: value}; VALUE a Python literal (``15``, ``"x"``, ``[0, 1]``), else the
    string itself."""
    import ast  # noqa: PLC0415

    out: dict[str, Any] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name.strip().isidentifier():
            raise SystemExit(f"metacomp reproduce: --parameter expects NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[name.strip()] = value
    return out


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduce import NotebookFailed, reproduce

    roots = {"vkitti2": args.vkitti2_root, "kitti": args.kitti_root, "void": args.void_root}
    try:
        reproduce(profile=args.profile, out_dir=args.out or f"results/{args.profile}", figures_dir=args.figures,
                  device=args.device, notebooks=args.notebooks, roots=roots,
                  prefetch=False if args.no_prefetch else None, parallel=False if args.serial_notebooks else None,
                  parameters=_parameters(args.parameter))
    except NotebookFailed:
        return 1
    return 0


# ------------------------------------------------------------------------------------------------ parser

def _profile_arg(p: argparse.ArgumentParser, what: str) -> None:
    names = profile_names()
    p.add_argument("--profile", default="quick", choices=names, metavar="PROFILE",
                   help=f"{what}: one of {', '.join(names)} (default quick; metacomp_lite/study/profiles.py)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="metacomp", description=__doc__.split("\n\n")[0],
                                epilog="After `make setup`: .venv/bin/metacomp ..., or `source .venv/bin/activate` "
                                       "first. README.md, section 'The command line', maps every table onto commands.")
    p.add_argument("--debug", action="store_true", help="print the full traceback of an error (anywhere on the line)")
    sub = p.add_subparsers(dest="command", required=True)

    pr = sub.add_parser("prepare", help="write the procedural worlds, or convert a KITTI raw tree")
    pr.add_argument("what", choices=["synthetic", "kitti-raw"])
    _profile_arg(pr, "sizes of the worlds (synthetic)")
    pr.add_argument("--out", required=True, type=Path, help="output root")
    pr.add_argument("--raw", type=Path, help="KITTI raw root (kitti-raw)")
    pr.add_argument("--seed", type=int, default=0)
    pr.add_argument("--accumulate", type=int, default=None, metavar="K",
                    help="kitti-raw: ground truth from the scans of K neighbours on each side through the OXTS poses "
                         "(default: data_prep.kitti_raw.ACCUMULATE_DEFAULTS when the drive has OXTS, else 0)")
    pr.add_argument("--summary-name", default="conversion_summary.json",
                    help="kitti-raw: the JSON summary under --out (give each drive its own when several share a tree)")
    pr.set_defaults(func=cmd_prepare)

    tr = sub.add_parser(
        "train", help="train a model with L_f, BML or DML",
        description="Train one model as the notebooks and the grid do (experiments.train_arguments). Under a "
                    "profile whose meta-training starts from L_f (smoke, quick, full), --method bml/dml first trains "
                    "(or reuses) the L_f run it starts from, in RUN_DIR/lf_warm_start or --lf-run.")
    tr.add_argument("--method", required=True, choices=["lf", "bml", "dml"])
    tr.add_argument("--no-coarse", action="store_true", help="no CoarseNet: the (-) rows of Tables I and IV")
    tr.add_argument("--data", required=True, type=_data_arg, metavar="KIND:ROOT",
                    help="the training data, read as the tables' sources are: kitti and void use their *train* "
                         "split (--option split=... for another), vkitti2 every scene and condition with binomial "
                         "sparse input at --density")
    _profile_arg(tr, "hyper-parameters, schedule and model size")
    tr.add_argument("--out", required=True, type=Path, help="run folder (resumed if it holds the same run)")
    tr.add_argument("--density", type=float,
                    help=f"training density: vkitti2 binomial keep-probability (default {TRAIN_DENSITY:g}, Tables I, "
                         "III, IV); kitti/void: resample the sparse input to this fraction (default: native)")
    tr.add_argument("--option", action="append", metavar="KEY=VALUE",
                    help="extra load_sequences option, e.g. on_bad_frame=skip, check_max_255=false (repeatable)")
    tr.add_argument("--lf-run", type=Path,
                    help="bml/dml: the L_f run to warm-start from (trained there if missing; default "
                         "RUN_DIR/lf_warm_start); must be the L_f run of the same profile, data and seed")
    tr.add_argument("--from-scratch", action="store_true", help="bml/dml: no warm start (as the paper profile)")
    tr.add_argument("--init-from", help="a finished run folder (or checkpoints/step-N) to start from instead")
    tr.add_argument("--steps", type=int, help="override the profile's number of steps")
    tr.add_argument("--batch-size", type=int)
    tr.add_argument("--lr", type=float)
    tr.add_argument("--alpha", type=float)
    tr.add_argument("--first-order", action="store_true")
    tr.add_argument("--inner-rule", choices=["paper", "matched", "adam"],
                    help="bml/dml inner step (default: the profile's, adam): adam (Adam's first step at lr = alpha, "
                         "linear below the median |g| of each group; alpha = the online rate), paper (SGD at alpha, "
                         "Algorithms 1-2 literally: give --alpha 1e-7) or matched (the norm of Adam's first step)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--device", default="auto")
    tr.add_argument("--amp", choices=["auto", "bf16", "fp16"],
                    help="mixed precision for --method lf (auto: bf16, or fp16+GradScaler on GPUs without bf16)")
    tr.add_argument("--dry-run", action="store_true", help="print the resolved train() arguments and stop")
    tr.add_argument("--quiet", action="store_true")
    tr.set_defaults(func=cmd_train)

    ad = sub.add_parser(
        "adapt", help="online adaptation / evaluation of a trained run on videos",
        description="Score-then-adapt every frame of every video (online.evaluate). --target reads the videos as "
                    "the tables do: kitti = the kitti-like val videos (Tables I-IV), kitti_real = the real KITTI "
                    "frames thinned to 5 % (Table I), vkitti2 = Scene01 under --condition at 5 % (Table V).")
    ad.add_argument("--checkpoint", required=True, type=Path, help="a finished run folder")
    ad.add_argument("--data", required=True, type=_data_arg, metavar="KIND:ROOT", help="the target videos")
    ad.add_argument("--target", choices=sorted(TARGETS),
                    help="the table protocol of the videos (default: read KIND:ROOT as it is, kitti: val split)")
    ad.add_argument("--test-density", type=float,
                    help="sparse input density (Tables III, IV); with --target the table's default otherwise")
    ad.add_argument("--condition", help="--target vkitti2: clone, fog, morning, overcast, rain or sunset")
    ad.add_argument("--mode", required=True, choices=list(ONLINE_MODES),
                    help="none: no adaptation (the rows without +OA); lf / bml / dml: the +OA rows; the simpler "
                         "rules, L_f on a subset: norm (normalisation layers' affine parameters, BN-Adapt), decoder "
                         "(DepthNet's decoder), mad (one block per frame, MAD's sampler)")
    ad.add_argument("--out", required=True, type=Path)
    _profile_arg(ad, "online learning rate and frame limit")
    ad.add_argument("--lr", type=float, help="online rate gamma (default: the profile's)")
    ad.add_argument("--steps-per-frame", type=int, help="adaptation steps k on each frame (default: the profile's, 1)")
    ad.add_argument("--reset-ratio", type=float,
                    help="restore the pre-trained weights and a fresh Adam when a frame's loss exceeds this multiple "
                         "of the median loss of the first adapted frames (MADNet's reset; default: never)")
    ad.add_argument("--max-frames", type=int, help="first N frames of each video (default: the profile's)")
    ad.add_argument("--output", choices=["depth", "coarse", "gated"], default="depth",
                    help="what is scored: the final depth (default), CoarseNet's map, or the final depth under the "
                         "held-out correction gate (not in the paper)")
    ad.add_argument("--preset", choices=["kitti", "vkitti2", "void"], help="evaluation range (default: KIND)")
    ad.add_argument("--option", action="append", metavar="KEY=VALUE",
                    help="load_sequences option, e.g. split=val, on_bad_frame=skip (repeatable)")
    ad.add_argument("--overwrite", action="store_true",
                    help="replace an evaluation of another checkpoint, data or setting in --out")
    ad.add_argument("--device", default="auto")
    ad.add_argument("--quiet", action="store_true")
    ad.set_defaults(func=cmd_adapt)

    rp = sub.add_parser("reproduce", help="all notebooks in order (the main job)")
    _profile_arg(rp, "sizes, schedules and seeds of the whole grid")
    rp.add_argument("--out", help="results folder (default results/PROFILE)")
    rp.add_argument("--figures", default="paper_figures")
    rp.add_argument("--device", default="auto")
    rp.add_argument("--notebooks", nargs="*", help="a subset, e.g. 01_data_preparation 02_baseline_training")
    rp.add_argument("--no-prefetch", action="store_true",
                    help="let each notebook train and evaluate its own cells (default: all of 02-08's cells first, "
                         "in one pool, when all of them run and the profile has several workers; same results)")
    rp.add_argument("--serial-notebooks", action="store_true",
                    help="after the prefetch, run notebooks 02-08 one after another (default: as many at once as the "
                         "profile has workers; they then only read the store; same results)")
    rp.add_argument("--parameter", action="append", metavar="NAME=VALUE",
                    help="a value for the notebooks' parameters cell, e.g. N_SEEDS=15 (notebook 11); repeatable")
    rp.add_argument("--vkitti2-root", help="real VKITTI2 root (replaces the vkitti-like world)")
    rp.add_argument("--kitti-root", help="real KITTI root (replaces the kitti-like world)")
    rp.add_argument("--void-root", help="real VOID root (replaces the void-like world)")
    rp.set_defaults(func=cmd_reproduce)
    return p


@contextlib.contextmanager
def _cli_warnings():
    """Warnings as ``warning: <message>`` lines, in command-line spelling."""
    old = warnings.formatwarning
    warnings.formatwarning = lambda message, category, *a, **k: f"warning: {cli_spelling(str(message))}\n"
    try:
        yield
    finally:
        warnings.formatwarning = old


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv  # accepted anywhere on the line, before or after the subcommand
    args = build_parser().parse_args([a for a in argv if a != "--debug"])
    from .method import distributed

    joined_before = distributed.is_initialized()
    try:
        with _cli_warnings():
            return int(args.func(args) or 0)
    except KeyboardInterrupt as err:
        step = getattr(err, "step", None)
        if step is not None:
            print(f"interrupted at step {step}; run the same command to resume ({err.run}: step {step} of "
                  f"{err.total}, checkpoint step-{step:07d} written)", file=sys.stderr)
        elif args.command == "train":
            print("interrupted; run the same command to resume from the last checkpoint", file=sys.stderr)
        else:
            print(f"interrupted; nothing of this {args.command} was lost that a re-run would not redo: "
                  "run the same command again", file=sys.stderr)
        return 130
    except Exception as err:  # noqa: BLE001 - the command line prints every error as one line
        if debug:
            traceback.print_exc()
        print(f"error: {cli_spelling(str(err) or type(err).__name__)}", file=sys.stderr)
        if not debug:
            print("(run with --debug for the traceback)", file=sys.stderr)
        return 1
    finally:
        if not joined_before:  # a process group this command joined (torchrun) is left again
            distributed.cleanup()


if __name__ == "__main__":
    sys.exit(main())
