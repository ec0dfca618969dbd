"""Diagnostic "Inner step" (issue 13 item 2): how far one inner step of BML / DML moves each parameter group, beside
one online step, and how much the BML and DML meta-gradients differ, under each inner update rule.

On one synthetic triplet batch at the profile's sizes (quick: 64x224, batch 4, width 0.125, with CoarseNet) and the
profile's model, first trained for ``--warm-steps`` L_f Adam steps on that batch (a model past its initialisation;
0 keeps the initial weights), this measures per group (coarse / depth / pose) the relative displacement
||theta' - theta|| / ||theta||

- of one inner step: BML (Algorithm 1, L_{f+c}, all groups) and DML (Algorithm 2, both steps; step 1 moves CoarseNet
  only), for each rule of ``--rules``: ``paper`` (SGD at the profile's alpha) and ``matched`` (Adam's first-step
  displacement at the profile's online rate gamma, :func:`metacomp_lite.meta.sgd_update`);
- of one online step on item 0 of the batch (batch 1, eval mode, a fresh Adam at the profile's online lr), as
  :mod:`metacomp_lite.online` takes it: ``lf`` (L_f), ``bml`` (L_{f+c}) and ``dml`` (Eq. 7: the two steps of
  ``online._dml_frame``);

and the relative difference ||g_BML - g_DML|| / ||g_BML|| of the meta-gradients (d L_out / d theta, second order)
per rule. Targets (issue 13): inner / online displacement within 3x per group (BML inner vs online ``bml``, DML inner
vs online ``dml``); BML and DML meta-gradients differing by >= 1 %. Nothing is timed.

Run: ``python benchmarks/bench_inner_step.py --profile quick`` (about a minute on one core).
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import common  # noqa: E402
from metacomp_lite import online  # noqa: E402
from metacomp_lite.data import pair_t, pair_t1  # noqa: E402
from metacomp_lite.losses import loss_f, loss_fc  # noqa: E402
from metacomp_lite.meta import INNER_RULES, bml_inner, bml_outer_loss, dml_inner, dml_outer_loss, parameters_of  # noqa: E402
from metacomp_lite.train import baseline_step  # noqa: E402

NAME = "inner_step"
GROUPS = ("coarse", "depth", "pose")
TARGET_RATIO = 3.0  # inner / online displacement within [1/3, 3]
TARGET_METAGRAD = 0.01  # ||g_BML - g_DML|| / ||g_BML|| >= 1 %


def _norms(model: torch.nn.Module, params: dict[str, torch.Tensor]) -> dict[str, float]:
    return {g: math.sqrt(sum(float(v.detach().double().pow(2).sum()) for k, v in params.items()
                             if model.group_of(k) == g)) for g in GROUPS}


def relative_displacement(model: torch.nn.Module, before: dict[str, torch.Tensor],
                          after: dict[str, torch.Tensor]) -> dict[str, float]:
    """group -> ||after - before|| / ||before|| over the group's parameters."""
    base = _norms(model, before)
    out = {}
    for g in GROUPS:
        d = math.sqrt(sum(float((after[k].detach() - before[k].detach()).double().pow(2).sum())
                          for k in before if model.group_of(k) == g))
        out[g] = d / base[g] if base[g] > 0 else float("nan")
    return out


def online_displacement(model: torch.nn.Module, D: dict[str, Any], mode: str, lr: float,
                        D_next: dict[str, Any] | None = None) -> dict[str, float]:
    """One online step (fresh Adam at ``lr``, eval mode, as :func:`metacomp_lite.online.adapt_online`): the relative
    displacement per group and, with ``D_next``, ``"loss_next"``: L_f(theta'; D_next) / L_f(theta; D_next)."""
    net = copy.deepcopy(model).eval()
    params = list(net.parameters())
    for p in params:
        p.requires_grad_(True)
    before = {k: v.detach().clone() for k, v in net.named_parameters()}
    opt = torch.optim.Adam(params, lr=lr, foreach=True)
    guard, guard_c = online._Guard(None), online._Guard(None)
    if mode == "dml":
        online._dml_frame(net, opt, D, guard_c, guard, {}, {}, score=False)
    else:
        out = net(D)
        loss = loss_fc(out, D) if mode == "bml" else loss_f(out, D)
        assert online._step(opt, loss, params, guard)
    out = relative_displacement(model, before, dict(net.named_parameters()))
    if D_next is not None:
        with torch.no_grad():
            out["loss_next"] = float(loss_f(net(D_next), D_next)) / float(loss_f(model.eval()(D_next), D_next))
        model.train()
    return out


def _metagrad(outer, model, params, batch, **kw) -> tuple[list[torch.Tensor], dict[str, float]]:
    l_out, info = outer(model, params, batch, **kw)
    return [g.detach() for g in torch.autograd.grad(l_out, list(params.values()), allow_unused=False)], info


def _rel_diff(a: list[torch.Tensor], b: list[torch.Tensor]) -> float:
    num = math.sqrt(sum(float((x - y).double().pow(2).sum()) for x, y in zip(a, b)))
    den = math.sqrt(sum(float(x.double().pow(2).sum()) for x in a))
    return num / den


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
    alpha_paper = float(prof["train"]["bml"]["alpha"])
    rate = {"paper": alpha_paper, "matched": gamma, "adam": gamma}
    model = common.bench_model(prof, seed=seed, model_width=model_width, device=dev)
    if weights:
        from metacomp_lite import checkpoint  # noqa: PLC0415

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

    params = {k: v.detach().clone().requires_grad_(True) for k, v in parameters_of(model).items()}
    sizes_of = {g: sum(v.numel() for k, v in params.items() if model.group_of(k) == g) for g in GROUPS}
    D_t = pair_t(data)
    item0 = {k: v[:1] for k, v in D_t.items()}
    measurements: dict[str, dict[str, Any]] = {}
    ratios: dict[str, float] = {}
    next0 = {k: v[:1] for k, v in pair_t1(data).items()}
    onl = {m: online_displacement(model, item0, m, gamma, next0) for m in ("lf", "bml", "dml")}
    for m, disp in onl.items():
        measurements[f"online_{m}_loss_next_over_no_step"] = common.quantity(
            disp.pop("loss_next"), "ratio", what="L_f(theta'; next pair of item 0) / L_f(theta; same)")
        for g in GROUPS:
            measurements[f"online_{m}_{g}"] = common.quantity(disp[g], "relative", what=f"one online {m} step")
    D1 = pair_t1(data)
    with torch.no_grad():
        l_out0 = float(loss_f(model(D1), D1, reduction="sum"))
    table = []
    for rule in rules:
        a = rate[rule]
        fast, _ = bml_inner(model, params, D_t, alpha=a, inner_rule=rule)
        after1, after2, _ = dml_inner(model, params, D_t, alpha=a, inner_rule=rule)
        inner = {"bml": relative_displacement(model, params, fast),
                 "dml": relative_displacement(model, params, after2),
                 "dml_step1": relative_displacement(model, params, after1)}
        for key, disp in inner.items():
            for g in GROUPS:
                measurements[f"inner_{rule}_{key}_{g}"] = common.quantity(disp[g], "relative",
                                                                          what=f"one {key} inner step, {rule}")
        for m in ("bml", "dml"):
            for g in GROUPS:
                ratios[f"{m}_{rule}_{g}_inner_over_online"] = inner[m][g] / onl[m][g]
        gb, info_b = _metagrad(bml_outer_loss, model, params, data, alpha=a, inner_rule=rule)
        gd, info_d = _metagrad(dml_outer_loss, model, params, data, alpha=a, inner_rule=rule)
        ratios[f"metagrad_{rule}_bml_vs_dml"] = _rel_diff(gb, gd)
        # L_out after the inner step over L_f(theta; D_{t+1}) without it: < 1 when the inner step helps the next pair
        l_out = {"bml": info_b["loss_out"] / l_out0, "dml": info_d["loss_out"] / l_out0}
        for m, v in l_out.items():
            measurements[f"loss_out_{rule}_{m}_over_no_step"] = common.quantity(
                v, "ratio", what="L_out(theta') / L_f(theta; D_{t+1}), losses summed over the batch")
        table.append({"rule": rule, "rate": a, "inner": inner, "online": {m: onl[m] for m in ("bml", "dml")},
                      "online_loss_next_over_no_step": {m: measurements[f"online_{m}_loss_next_over_no_step"]["value"]
                                                        for m in ("bml", "dml")},
                      "metagrad_rel_diff": ratios[f"metagrad_{rule}_bml_vs_dml"], "loss_out_over_no_step": l_out})
    targets = {}
    for rule in rules:
        ok_disp = all(1 / TARGET_RATIO <= ratios[f"{m}_{rule}_{g}_inner_over_online"] <= TARGET_RATIO
                      for m in ("bml", "dml") for g in GROUPS)
        targets[rule] = {"displacement_within_3x": bool(ok_disp),
                         "metagrad_diff_at_least_1pct": bool(ratios[f"metagrad_{rule}_bml_vs_dml"] >= TARGET_METAGRAD)}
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
