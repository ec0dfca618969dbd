"""The inner-step diagnostic (docs/decisions.md, "Inner update rule"): does BML/DML's inner step rehearse the online
step, and are BML and DML two algorithms?

On one training batch and one model (e.g. the L_f checkpoint that meta-training continues), per parameter group
(coarse / depth / pose), the relative displacement ||theta' - theta|| / ||theta||

- of one inner step: BML (Algorithm 1, L_{f+c}, all groups) and DML (Algorithm 2, both steps; step 1 moves CoarseNet
  only), for each inner rule (:func:`metacomp_lite.method.meta.sgd_update`) at its rate;
- of one online step on item 0 of the batch (batch 1, eval mode, a fresh Adam at the online rate gamma), as
  :func:`metacomp_lite.method.online.adapt_online` takes it: mode ``bml`` (L_{f+c}) and ``dml`` (Eq. 7, two steps);

and the relative difference ||g_BML - g_DML|| / ||g_BML|| of the two meta-gradients (d L_out / d theta). Targets
(docs/decisions.md, "Inner update rule"): inner / online displacement within 3x per group; the meta-gradients >= 1 %
apart. Nothing is timed: ``benchmarks/bench_inner_step.py`` writes this as JSON, notebook 04 shows it on the trained
models.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import pandas as pd
import torch

from ..method import online
from ..method.data import pair_t, pair_t1
from ..method.losses import loss_f, loss_fc
from ..method.meta import INNER_FLOOR, bml_inner, bml_outer_loss, dml_inner, dml_outer_loss, parameters_of

GROUPS = ("coarse", "depth", "pose")
TARGET_RATIO = 3.0  # inner / online displacement within [1/3, 3]
TARGET_METAGRAD = 0.01  # ||g_BML - g_DML|| / ||g_BML|| >= 1 %


def _norms(model: torch.nn.Module, params: dict[str, torch.Tensor]) -> dict[str, float]:
    return {g: math.sqrt(sum(float(v.detach().double().pow(2).sum()) for k, v in params.items()
                             if model.group_of(k) == g)) for g in GROUPS}


def relative_displacement(model: torch.nn.Module, before: dict[str, torch.Tensor],
                          after: dict[str, torch.Tensor]) -> dict[str, float]:
    """group -> ||after - before|| / ||before|| over the group's parameters (NaN for an empty group)."""
    base = _norms(model, before)
    out = {}
    for g in GROUPS:
        d = math.sqrt(sum(float((after[k].detach() - before[k].detach()).double().pow(2).sum())
                          for k in before if model.group_of(k) == g))
        out[g] = d / base[g] if base[g] > 0 else float("nan")
    return out


def online_displacement(model: torch.nn.Module, D: dict[str, Any], mode: str, lr: float,
                        D_next: dict[str, Any] | None = None) -> dict[str, float]:
    """One online step (fresh Adam at ``lr``, eval mode, as :func:`metacomp_lite.method.online.adapt_online`) on a copy
    of
    ``model``: the relative displacement per group and, with ``D_next``, ``"loss_next"``: L_f(theta'; D_next) /
    L_f(theta; D_next) (< 1: the step helps the next frame)."""
    net = copy.deepcopy(model).eval()
    params = list(net.parameters())
    for p in params:
        p.requires_grad_(True)
    before = {k: v.detach().clone() for k, v in net.named_parameters()}
    opt = torch.optim.Adam(params, lr=lr, foreach=True)
    guard, guard_c = online.StepGuard(None), online.StepGuard(None)
    if mode == "dml":
        online.dml_frame_step(net, opt, D, guard_c, guard, {}, {}, score=False)
    else:
        out = net(D)
        loss = loss_fc(out, D) if mode == "bml" else loss_f(out, D)
        if not online.guarded_step(opt, loss, params, guard):
            raise FloatingPointError(f"online {mode} step refused: non-finite loss {float(loss)}")
    res = relative_displacement(model, before, dict(net.named_parameters()))
    if D_next is not None:
        was_training = model.training
        with torch.no_grad():
            res["loss_next"] = float(loss_f(net(D_next), D_next)) / float(loss_f(model.eval()(D_next), D_next))
        model.train(was_training)
    return res


def _metagrad(outer, model, params, batch, **kw) -> tuple[list[torch.Tensor], dict[str, float]]:
    l_out, info = outer(model, params, batch, **kw)
    return [g.detach() for g in torch.autograd.grad(l_out, list(params.values()), allow_unused=False)], info


def relative_difference(a: list[torch.Tensor], b: list[torch.Tensor]) -> float:
    """||a - b|| / ||a|| over lists of tensors."""
    num = math.sqrt(sum(float((x - y).double().pow(2).sum()) for x, y in zip(a, b)))
    den = math.sqrt(sum(float(x.double().pow(2).sum()) for x in a))
    return num / den if den > 0 else float("nan")


def inner_step_diagnostic(model: torch.nn.Module, batch: dict[str, Any], *, rates: dict[str, float],
                          online_lr: float, inner_floor: float = INNER_FLOOR) -> dict[str, Any]:
    """Measure the diagnostic on one triplet batch (see the module docstring).

    Args:
        model: the model (its parameters are not changed).
        batch: a triplet batch (:func:`metacomp_lite.method.data.pair_t` / ``pair_t1`` split it), on the model's device.
        rates: inner rule -> its inner rate alpha (e.g. ``{"paper": 1e-7, "adam": 1e-3}``).
        online_lr: gamma, the online Adam rate.
        inner_floor: the adam rule's quantile (:func:`metacomp_lite.method.meta.sgd_update`).
    Returns:
        ``{"rows": [...], "frame": DataFrame, "targets": {rule: {...}}, "online": {mode: {group: float}}}``; each row
        (one per rule and method) holds the inner and online displacement per group, their ratio, the
        meta-gradient difference of the rule, and L_out after the inner step over L_f(theta; D_{t+1}) without it.
    """
    was_training = model.training
    model.train()
    params = {k: v.detach().clone().requires_grad_(True) for k, v in parameters_of(model).items()}
    D_t, D1 = pair_t(batch), pair_t1(batch)
    item0 = {k: v[:1] for k, v in D_t.items()}
    next0 = {k: v[:1] for k, v in D1.items()}
    onl = {m: online_displacement(model, item0, m, online_lr, next0) for m in ("bml", "dml")}
    with torch.no_grad():
        l_out0 = float(loss_f(model(D1), D1, reduction="sum"))
    rows, targets = [], {}
    for rule, a in rates.items():
        kw = {"alpha": a, "inner_rule": rule, "inner_floor": inner_floor}
        fast, _ = bml_inner(model, params, D_t, **kw)
        _, after2, _ = dml_inner(model, params, D_t, **kw)
        inner = {"bml": relative_displacement(model, params, fast), "dml": relative_displacement(model, params, after2)}
        gb, info_b = _metagrad(bml_outer_loss, model, params, batch, **kw)
        gd, info_d = _metagrad(dml_outer_loss, model, params, batch, **kw)
        diff = relative_difference(gb, gd)
        info = {"bml": info_b, "dml": info_d}
        ok = True
        for m in ("bml", "dml"):
            row = {"rule": rule, "alpha": a, "method": m.upper()}
            for g in GROUPS:
                ratio = inner[m][g] / onl[m][g] if onl[m][g] > 0 else float("nan")
                row.update({f"{g} inner": inner[m][g], f"{g} online": onl[m][g], f"{g} inner/online": ratio})
                ok = ok and (1 / TARGET_RATIO <= ratio <= TARGET_RATIO)
            row["meta-grad BML vs DML"] = diff
            row["L_out / no step"] = info[m]["loss_out"] / l_out0
            row["online L_f next / no step"] = onl[m]["loss_next"]
            rows.append(row)
        targets[rule] = {"displacement_within_3x": bool(ok), "metagrad_diff_at_least_1pct": bool(diff >= TARGET_METAGRAD)}
    model.train(was_training)
    return {"rows": rows, "frame": pd.DataFrame(rows), "targets": targets,
            "online": {m: {g: onl[m][g] for g in GROUPS} for m in onl}}


def training_batch(data: dict[str, Any], *, batch_size: int, seed: int = 0, step: int = 0,
                   device: str | torch.device = "cpu") -> dict[str, Any]:
    """The triplet batch of ``step`` of a training run over ``data`` with ``seed`` (:func:`metacomp_lite.method.train.
    epoch_order`), collated and on ``device``: the batch a diagnostic measures on."""
    from torch.utils.data import default_collate  # noqa: PLC0415

    from ..method.train import epoch_order, load_training_data  # noqa: PLC0415
    from ..method.utils import to_device  # noqa: PLC0415

    ds = load_training_data(data)
    per_epoch = len(ds) // batch_size
    if per_epoch == 0:
        raise ValueError(f"{data['root']}: {len(ds)} triplets cannot fill one batch of {batch_size}")
    epoch, pos = divmod(int(step), per_epoch)
    idx = epoch_order(len(ds), seed=seed, epoch=epoch)[pos * batch_size:(pos + 1) * batch_size]
    return to_device(default_collate([ds[i] for i in idx]), torch.device(device))
