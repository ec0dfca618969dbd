"""Diagnostic "Inner step" (docs/decisions.md, "Inner update rule"): how far one inner step of BML / DML moves each
parameter group, beside one online step, and how much the BML and DML meta-gradients differ, under each inner update
rule.

The measurement is :func:`metacomp_lite.study.inner_step_diagnostic.inner_step_diagnostic` (notebook 04 shows it on the
trained models); this script runs it on one synthetic triplet batch at the profile's sizes (quick: 64x224, batch 4,
width 0.125, with CoarseNet) and the profile's model, first trained for ``--warm-steps`` L_f Adam steps on that batch (0
keeps the initial weights; ``--weights`` starts from a checkpoint instead), for each rule of ``--rules``: ``paper`` (SGD
at the paper's 1e-7, the profile's variant "paper"), ``matched`` and ``adam`` (the profiles' rule, at the profile's
inner rate = its online rate gamma), and writes the JSON. Targets: inner / online displacement within 3x per group; BML
and DML meta-gradients differing by >= 1 %. Nothing is timed.

Run: ``python benchmarks/bench_inner_step.py --profile quick`` (about a minute on one core)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import common  # noqa: E402
from metacomp_lite.study import inner_step_diagnostic as D  # noqa: E402
from metacomp_lite.method.meta import INNER_RULES, parameters_of  # noqa: E402
from metacomp_lite.method.train import baseline_step  # noqa: E402

NAME = "inner_step"
GROUPS = D.GROUPS
TARGET_RATIO = D.TARGET_RATIO
TARGET_METAGRAD = D.TARGET_METAGRAD


def run(*, profile: str = "quick", repeats: int = 3, warmup: int = 1, threads: int = 2, device: str = "cpu",
        seed: int = 0, height: int | None = None, width: int | None = None, batch: int | None = None,
        model_width: float | None = None, rules: tuple[str, ...] = INNER_RULES,
        warm_steps: int = 20, weights: str | None = None) -> dict[str, Any]:
    """Measure the displacements and meta-gradient differences; return the result dict (:func:`common.result`).

    Args:
        profile, threads, device, seed, height, width, batch, model_width: as the other benchmarks (``repeats`` and
            ``warmup`` are accepted and ignored: nothing is timed).
        rules: the inner rules to measure.
        warm_steps: L_f Adam steps (the profile's lr) on the batch before measuring.
        weights: a ``model.safetensors`` (or a run / checkpoint folder holding one) of the profile's model to start
            from instead of the seeded initialisation, e.g. the L_f checkpoint that BML/DML warm-start from.
    """
    del repeats, warmup
    unknown = sorted(set(rules) - set(INNER_RULES))
    if unknown:
        raise ValueError(f"unknown inner rules {unknown}; expected some of {INNER_RULES}")
    dev = common.setup(threads=threads, seed=seed, device=device)
    env = common.environment(dev)
    prof = common.load_profile(profile)
    sz = common.sizes(prof, height=height, width=width, batch=batch)
    gamma = float(prof["online"]["lr"])
    alpha_paper = float(prof["train"].get("variants", {}).get("paper", {}).get("alpha", 1e-7))
    rate = {"paper": alpha_paper, "matched": gamma, "adam": float(prof["train"]["bml"]["alpha"])}
    model = common.bench_model(prof, seed=seed, model_width=model_width, device=dev)
    if weights:
        from metacomp_lite.method import checkpoint  # noqa: PLC0415

        wpath = Path(weights)
        model.load_state_dict(checkpoint.load_weights(wpath / "model.safetensors" if wpath.is_dir() else wpath,
                                                      map_location=dev))
    data = common.synthetic_batch(sz["batch"], sz["height"], sz["width"], seed=seed, device=dev)
    opt = torch.optim.Adam(model.parameters(), lr=float(prof["train"]["lf"]["lr"]), foreach=True)
    warm_losses = [baseline_step(model, opt, data)["loss"] for _ in range(int(warm_steps))]
    settings = {"seed": seed, **sz, "model": common.model_config(prof, model_width=model_width),
                "rules": list(rules), "rates": {r: rate[r] for r in rules}, "online_lr": gamma,
                "warm_steps": int(warm_steps), "weights": str(weights) if weights else None, "warm_lf_first_last": warm_losses[:1] + warm_losses[-1:],
                "reduction": "sum (Algorithms 1 and 2)"}

    sizes_of = {g: sum(v.numel() for k, v in parameters_of(model).items() if model.group_of(k) == g) for g in GROUPS}
    floor = float(prof["train"]["bml"].get("inner_floor", D.INNER_FLOOR))
    diag = D.inner_step_diagnostic(model, data, rates={r: rate[r] for r in rules}, online_lr=gamma, inner_floor=floor)
    settings["inner_floor"] = floor
    measurements: dict[str, dict[str, Any]] = {}
    ratios: dict[str, float] = {}
    for m, disp in diag["online"].items():
        for g in GROUPS:
            measurements[f"online_{m}_{g}"] = common.quantity(disp[g], "relative", what=f"one online {m} step")
    table = []
    for rule in rules:
        rows = {r["method"].lower(): r for r in diag["rows"] if r["rule"] == rule}
        for m, r in rows.items():
            for g in GROUPS:
                measurements[f"inner_{rule}_{m}_{g}"] = common.quantity(r[f"{g} inner"], "relative",
                                                                        what=f"one {m} inner step, {rule}")
                ratios[f"{m}_{rule}_{g}_inner_over_online"] = r[f"{g} inner/online"]
            measurements[f"loss_out_{rule}_{m}_over_no_step"] = common.quantity(
                r["L_out / no step"], "ratio", what="L_out(theta') / L_f(theta; D_{t+1}), losses summed over the batch")
            measurements[f"online_{m}_loss_next_over_no_step"] = common.quantity(
                r["online L_f next / no step"], "ratio", what="L_f(theta'; next pair of item 0) / L_f(theta; same)")
        ratios[f"metagrad_{rule}_bml_vs_dml"] = rows["bml"]["meta-grad BML vs DML"]
        table.append({"rule": rule, "rate": rate[rule],
                      "inner": {m: {g: rows[m][f"{g} inner"] for g in GROUPS} for m in rows},
                      "online": {m: {g: rows[m][f"{g} online"] for g in GROUPS} for m in rows},
                      "online_loss_next_over_no_step": {m: rows[m]["online L_f next / no step"] for m in rows},
                      "metagrad_rel_diff": ratios[f"metagrad_{rule}_bml_vs_dml"],
                      "loss_out_over_no_step": {m: rows[m]["L_out / no step"] for m in rows}})
    targets = diag["targets"]
    notes = [f"group sizes {sizes_of}; targets: inner/online displacement in [1/{TARGET_RATIO:g}, {TARGET_RATIO:g}] "
             f"per group, BML vs DML meta-gradients >= {TARGET_METAGRAD:g}; met: {targets}"]
    res = common.result(NAME, env=env, profile=profile, settings=settings, measurements=measurements,
                        ratios=ratios, notes=notes)
    res["targets"] = targets
    res["table"] = table
    res["group_sizes"] = sizes_of
    print(format_table(table), flush=True)
    return res


def format_table(table: list[dict[str, Any]]) -> str:
    """Per rule: inner vs online displacement per group (BML, DML), and the meta-gradient difference."""
    lines = [f"{'rule':8} {'method':6} " + " ".join(f"{g + ' inner/online':>24}" for g in GROUPS)
             + f" {'metagrad BML vs DML':>20} {'L_out / no step':>16} {'online L_next':>14}"]
    for row in table:
        for m in ("bml", "dml"):
            cells = " ".join(f"{row['inner'][m][g]:>10.2e} / {row['online'][m][g]:<10.2e}"[:24].rjust(24)
                             for g in GROUPS)
            diff = f"{row['metagrad_rel_diff']:.2e}" if m == "bml" else ""
            lines.append(f"{row['rule']:8} {m:6} {cells} {diff:>20} {row['loss_out_over_no_step'][m]:>16.4f}"
                         f" {row['online_loss_next_over_no_step'][m]:>14.4f}")
    return "\n".join(lines)


def add_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of this benchmark (besides :func:`common.add_common_args`)."""
    parser.add_argument("--rules", default=",".join(INNER_RULES),
                        help=f"comma-separated inner rules (default {','.join(INNER_RULES)})")
    parser.add_argument("--weights", default=None,
                        help="model.safetensors (or a folder with one) to start from, e.g. the L_f checkpoint at the "
                             "warm-start step (default: the seeded initialisation)")
    parser.add_argument("--warm-steps", type=int, default=20,
                        help="L_f Adam steps on the batch before measuring (default 20; 0: initial weights)")
    return parser


def options_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """This benchmark's own options as :func:`run` keywords."""
    return {"rules": tuple(r.strip() for r in args.rules.split(",") if r.strip()), "warm_steps": args.warm_steps,
            "weights": args.weights}


def main(argv: list[str] | None = None) -> int:
    """CLI: run the diagnostic, write ``<out>/inner_step.json``, print the table."""
    return common.cli_main(__doc__, run, argv, add_args=add_args, options_from_args=options_from_args)


if __name__ == "__main__":
    raise SystemExit(main())
