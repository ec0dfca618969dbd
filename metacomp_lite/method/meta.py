"""Meta-learning steps: BML (Algorithm 1) and DML (Algorithm 2), functional and second order.

The model is run with substituted ("fast") parameters through ``torch.func.functional_call``; inner SGD
steps are ``theta' = theta - alpha * grad`` with ``torch.autograd.grad(create_graph=True)``, so the outer
gradient flows through the inner step (second-order MAML). ``first_order=True`` detaches the inner gradient
(FOMAML): the outer gradient is then the gradient of L_out at the adapted parameters.

``inner_rule`` (:data:`INNER_RULES`, all in :func:`sgd_update`): ``"paper"`` (these functions' default) is the SGD
step above; ``"adam"`` (every profile's rule, at alpha = the online rate) is Adam's first step, alpha * sign(g), for
the weights whose gradient is above their group's median and linear below it, so that the inner step rehearses the
online update; ``"matched"`` rescales the gradient of each parameter group (coarse / depth / pose) so that the step
moves the group as far as the first Adam step of online adaptation at lr = ``alpha`` does (docs/decisions.md,
"Inner update rule").

No third-party meta-learning library is used (higher, learn2learn and torchopt are unmaintained); torch 2.15
supports double backward through ``grid_sample``, which the photometric warp needs.

BatchNorm (only with ``norm="batch"``; the default GroupNorm has no buffers): the inner forwards run on
*copies* of the running statistics, so only the outer forward updates them (the L2A policy, see
docs/decisions.md).

Batches are triplets (see docs/architecture.md): D_t = (I_{t-1}, I_t, S_t) is the meta-training pair and
D_{t+1} = (I_t, I_{t+1}, S_{t+1}) the meta-test pair. Losses are summed over the items of the batch, as in the
paper's algorithms (``reduction="sum"``).

Data parallel (``grad_reduce``, see :mod:`metacomp_lite.method.distributed`): when the items of a batch are split over
ranks, every inner gradient is summed over the ranks (differentiably) before the SGD step, so all ranks share
the single-process theta_{t+1}, and the outer gradients are summed before the Adam step. Because every loss
here is a sum over items, the distributed step equals the single-process one up to float rounding.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import torch
from torch.func import functional_call

from . import defaults as DEF
from .data import pair_t, pair_t1
from .losses import loss_c, loss_f, loss_fc, split_loss_kwargs

Params = dict[str, torch.Tensor]
#: ``grad_reduce(grads, params)``: the sum over the ranks of gradients (None = none) of ``params``,
#: differentiably; :func:`metacomp_lite.method.distributed.sum_gradients`.
GradReduce = Callable[[Sequence[torch.Tensor | None], Sequence[torch.Tensor]], list[torch.Tensor | None]]


def parameters_of(model: torch.nn.Module) -> Params:
    """The model's trainable parameters as a name -> tensor dict (the leaves the outer optimizer updates)."""
    return {n: p for n, p in model.named_parameters() if p.requires_grad}


def _state(model: torch.nn.Module, params: Params, *, copy_buffers: bool) -> dict[str, torch.Tensor]:
    buffers = {n: (b.clone() if copy_buffers else b) for n, b in model.named_buffers()}
    return {**buffers, **params}


def forward_with(model: torch.nn.Module, params: Params, D: dict[str, Any], *,
                 copy_buffers: bool = True) -> dict[str, Any]:
    """``model(D)`` with ``params`` substituted for the model's parameters (buffers copied unless told)."""
    return functional_call(model, _state(model, params, copy_buffers=copy_buffers), (D,))


def _sub(state: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}


def coarse_and_pose_with(model: torch.nn.Module, params: Params, D: dict[str, Any]) -> dict[str, Any]:
    """CoarseNet and PoseNet only (what L_c needs), with substituted parameters; DepthNet is not run."""
    state = _state(model, params, copy_buffers=True)
    coarse, conf = functional_call(model.coarse_net, _sub(state, "coarse_net."), (D["sparse"],))
    T, vec = functional_call(model.pose_net, _sub(state, "pose_net."), (D["image_prev"], D["image"]))
    return {"coarse": coarse, "confidence": conf, "T_t_to_s": T, "pose_vec": vec, "depth": None}


#: Inner update rules (:func:`sgd_update`, docs/decisions.md "Inner update rule"):
#: ``"paper"``: SGD, theta' = theta - alpha * g (Algorithms 1 and 2 literally);
#: ``"matched"``: per parameter group (coarse / depth / pose), theta' = theta - alpha * sqrt(n) * g / ||g||
#: with the scale sqrt(n) / ||g|| detached: the displacement norm of Adam's first step at lr = alpha, i.e. of
#: the first online step that meta-training prepares for (set alpha to the online rate gamma).
#: ``"adam"`` (the CPU and paper profiles' default): elementwise, theta' = theta - alpha * g / max(|g|, m_G), m_G the
#: median of |g| over the group (detached): Adam's first step from fresh moments, alpha * sign(g), for every weight
#: whose gradient is above its group's median, and linear (a smaller step) below it; differentiated exactly.
INNER_RULES = ("paper", "matched", "adam")
#: torch.optim.Adam's default eps: the matched rule counts an element with |g| ~ eps as Adam's first step does.
ADAM_EPS = 1e-8
#: ``inner_floor`` of the ``"adam"`` rule: the quantile of |g| per group below which the step is linear (0.5: median).
INNER_FLOOR = DEF.INNER_FLOOR


def _check_rule(rule: str) -> None:
    if rule not in INNER_RULES:
        raise ValueError(f"inner_rule must be one of {INNER_RULES}, got {rule!r}")


def sgd_update(params: Params, loss: torch.Tensor, names: list[str], *, alpha: float,
               first_order: bool, grad_reduce: GradReduce | None = None, rule: str = "paper",
               group_of: Callable[[str], str] | None = None, floor: float = INNER_FLOOR) -> Params:
    """One differentiable inner step on the parameters ``names`` (every inner step goes through it or, with its
    gradients already taken, through :func:`apply_inner_step`).

    ``rule="paper"``: SGD, theta' = theta - alpha * d loss / d theta.
    ``rule="matched"``: for every parameter group G (``group_of(name)``; one group when None),
    theta'_G = theta_G - s_G * g_G with s_G = alpha * sqrt(n_G) / ||g_G|| *detached*, where
    n_G = sum_i (|g_i| / (|g_i| + eps))^2 (the number of elements with a non-zero gradient, eps = Adam's 1e-8), so
    ||theta'_G - theta_G|| = alpha * sqrt(n_G) is exactly the norm of Adam's first step from fresh moments,
    lr * g / (|g| + eps) ~ lr * sign(g) elementwise, at lr = alpha. The step stays linear in g (direction -g, not
    -sign(g), whose derivative is 0), so the outer gradient keeps the second-order term s_G * H * v. Elements whose
    gradient is exactly zero (e.g. layers behind a zero-initialised output layer) do not move, as under Adam.

    ``rule="adam"``: theta'_i = theta_i - alpha * g_i / max(|g_i|, m_G) with m_G the ``floor``-quantile (0.5: the
    median) of |g| over the group of i, detached (plus eps = 1e-8). A weight whose gradient is above its group's
    median moves by alpha * sign(g_i): the value of Adam's first step from fresh moments, which is what online
    adaptation does on a video's first adapted frame (no weight moves by more than alpha); one below it moves by
    alpha * |g_i| / m_G < alpha. The step is differentiated exactly: its Jacobian is I - alpha * diag(1[|g| < m_G] /
    m_G) * H, bounded by alpha / m_G. Why the floor (docs/decisions.md, "Inner update rule"): Adam's first step
    itself, alpha * g / (|g| + eps), has the Jacobian I - alpha * eps / (|g| + eps)^2 * H, which explodes (1 / eps)
    for gradients near zero, and holding its denominator constant instead gives a second-order term
    alpha * H / (|g| + eps) that reverses the meta-gradient (measured: cosine -0.99 with the first-order one).

    Parameters not in ``names`` are passed through unchanged (the same tensor objects). With
    ``first_order`` the gradient is detached, so d theta' / d theta = I. ``grad_reduce`` (data parallel)
    replaces the gradients by their sum over the ranks before the step (differentiably unless first order);
    the matched scale is computed from the summed gradient, so every rank takes the same step.
    """
    _check_rule(rule)
    targets = [params[n] for n in names]
    grads = torch.autograd.grad(loss, targets, create_graph=not first_order, allow_unused=True)
    return apply_inner_step(params, names, grads, alpha=alpha, first_order=first_order, grad_reduce=grad_reduce,
                            rule=rule, group_of=group_of, floor=floor)


def apply_inner_step(params: Params, names: list[str], grads: Sequence[torch.Tensor | None], *, alpha: float,
                     first_order: bool, grad_reduce: GradReduce | None = None, rule: str = "paper",
                     group_of: Callable[[str], str] | None = None, floor: float = INNER_FLOOR) -> Params:
    """The step of :func:`sgd_update` from gradients already taken (``grads[i]`` of ``params[names[i]]``).

    :func:`dml_inner`'s step 2 takes its gradients itself (partial derivatives, see there) and steps here, so both
    inner steps share one rule."""
    _check_rule(rule)
    targets = [params[n] for n in names]
    if grad_reduce is not None:
        grads = grad_reduce([g.detach() if (first_order and g is not None) else g for g in grads], targets)
    grads = [None if g is None else (g.detach() if first_order else g) for g in grads]
    scale: dict[str, Any] = {}
    if rule == "adam":
        scale = _group_quantiles(names, grads, group_of, floor)
    if rule == "matched":
        sq: dict[str, torch.Tensor] = {}
        count: dict[str, torch.Tensor] = {}
        for n, g in zip(names, grads):
            if g is None:
                continue
            key = group_of(n) if group_of is not None else "all"
            a = g.detach().double().abs()
            sq[key] = sq.get(key, 0.0) + a.pow(2).sum()
            count[key] = count.get(key, 0.0) + (a / (a + ADAM_EPS)).pow(2).sum()
        for key, s2 in sq.items():
            norm = float(s2.sqrt())
            scale[key] = alpha * math.sqrt(float(count[key])) / norm if norm > 0.0 and math.isfinite(norm) else 0.0
    new = dict(params)
    for n, p, g in zip(names, targets, grads):
        if g is None:  # a parameter the loss does not reach keeps its value
            continue
        if rule == "paper":
            new[n] = p - alpha * g
        elif rule == "adam":
            m = scale[group_of(n) if group_of is not None else "all"]
            new[n] = p - alpha * g / torch.clamp(g.abs(), min=m)
        else:
            new[n] = p - scale[group_of(n) if group_of is not None else "all"] * g
    return new


def _group_quantiles(names: list[str], grads: Sequence[torch.Tensor | None],
                     group_of: Callable[[str], str] | None, q: float) -> dict[str, float]:
    """group -> the ``q``-quantile of |g| over the group's elements (detached; + ADAM_EPS, so never 0).

    ``torch.kthvalue`` (no size limit, unlike ``torch.quantile``) on the lower order statistic: deterministic."""
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"inner_floor must be a quantile in [0, 1], got {q}")
    parts: dict[str, list[torch.Tensor]] = {}
    for n, g in zip(names, grads):
        if g is not None:
            parts.setdefault(group_of(n) if group_of is not None else "all", []).append(g.detach().abs().flatten())
    out = {}
    for key, chunks in parts.items():
        flat = torch.cat(chunks)
        k = min(flat.numel(), max(1, int(math.floor(q * (flat.numel() - 1))) + 1))
        out[key] = float(flat.kthvalue(k).values) + ADAM_EPS
    return out


def group_names(model: torch.nn.Module, params: Params, *groups: str) -> list[str]:
    """Names in ``params`` that belong to the given parameter groups (``coarse``, ``depth``, ``pose``)."""
    wanted = set(groups)
    return [n for n in params if model.group_of(n) in wanted]


# ------------------------------------------------------------------------------------------------ BML

def bml_inner(model: torch.nn.Module, params: Params, D_t: dict[str, Any], *, alpha: float,
              first_order: bool = False, lam: float = DEF.LAMBDA_C, reduction: str = "sum",
              loss_kwargs: dict[str, Any] | None = None,
              grad_reduce: GradReduce | None = None, inner_rule: str = "paper",
              inner_floor: float = INNER_FLOOR) -> tuple[Params, torch.Tensor]:
    """Algorithm 1, inner loop: L_in = sum_i L_{f+c}(theta, D_t^i); theta_{t+1} = theta - alpha grad L_in.

    Without CoarseNet (the "(-)" models) L_c does not exist and the inner loss is L_f.
    ``inner_rule``: the form of the step (:data:`INNER_RULES`, :func:`sgd_update`; ``"matched"`` normalises
    each of the three groups separately). Returns (adapted parameters, L_in).
    """
    kw = dict(loss_kwargs or {})
    out = forward_with(model, params, D_t)
    if out.get("coarse") is not None:
        l_in = loss_fc(out, D_t, lam=lam, reduction=reduction, **kw)
    else:
        l_in = loss_f(out, D_t, reduction=reduction, **_only_f(kw))
    return sgd_update(params, l_in, list(params), alpha=alpha, first_order=first_order,
                      grad_reduce=grad_reduce, rule=inner_rule, group_of=model.group_of, floor=inner_floor), l_in


def bml_outer_loss(model: torch.nn.Module, params: Params, batch: dict[str, Any], *, alpha: float,
                   first_order: bool = False, lam: float = DEF.LAMBDA_C, reduction: str = "sum",
                   loss_kwargs: dict[str, Any] | None = None,
                   grad_reduce: GradReduce | None = None, inner_rule: str = "paper",
                   inner_floor: float = INNER_FLOOR) -> tuple[torch.Tensor, dict[str, float]]:
    """L_out(theta - alpha grad L_in(theta; D_t); D_{t+1}) as a differentiable function of ``params``.

    With ``grad_reduce`` the returned loss and the logged values are this rank's share (its items' sum)."""
    fast, l_in = bml_inner(model, params, pair_t(batch), alpha=alpha, first_order=first_order, lam=lam,
                           reduction=reduction, loss_kwargs=loss_kwargs, grad_reduce=grad_reduce,
                           inner_rule=inner_rule, inner_floor=inner_floor)
    D1 = pair_t1(batch)
    l_out = loss_f(forward_with(model, fast, D1, copy_buffers=False), D1, reduction=reduction,
                   **_only_f(loss_kwargs or {}))
    return l_out, {"loss_in": float(l_in.detach()), "loss_out": float(l_out.detach())}


def bml_step(model: torch.nn.Module, optimizer: torch.optim.Optimizer, batch: dict[str, Any], *,
             alpha: float, first_order: bool = False, grad_reduce: GradReduce | None = None,
             **kw: Any) -> dict[str, float]:
    """One BML optimisation (Algorithm 1 for one batch): inner step, outer Adam step on theta.

    ``inner_rule`` (passed on in ``kw``; default ``"paper"``, SGD): see :func:`sgd_update`.

    ``grad_reduce`` (data parallel): the inner and the outer gradients are summed over the ranks; the returned
    values are this rank's share (sum them over the ranks for the batch's)."""
    return _outer_step(bml_outer_loss, model, optimizer, batch, alpha=alpha, first_order=first_order,
                       grad_reduce=grad_reduce, **kw)


# ------------------------------------------------------------------------------------------------ DML

def dml_inner(model: torch.nn.Module, params: Params, D_t: dict[str, Any], *, alpha: float,
              first_order: bool = False, reduction: str = "sum",
              loss_kwargs: dict[str, Any] | None = None,
              grad_reduce: GradReduce | None = None, inner_rule: str = "paper",
              inner_floor: float = INNER_FLOOR) -> tuple[Params, Params, dict[str, torch.Tensor]]:
    """Algorithm 2, inner loop, two steps.

    Step 1: L_in1 = sum_i L_c(theta^c, theta^p; D_t^i); theta^c_{t+1} = theta^c - alpha grad_{theta^c} L_in1.
    Step 2: L_in2 = sum_i L_f(theta^c_{t+1}, theta^d, theta^p; D_t^i);
            theta^{d,p}_{t+1} = theta^{d,p} - alpha grad_{theta^{d,p}} L_in2.

    ``inner_rule``: the form of both steps (:func:`sgd_update`; ``"matched"``: step 1 moves CoarseNet by
    alpha * sqrt(n_coarse), step 2 DepthNet and PoseNet each by alpha * sqrt(n) of its own group, as the two Adam
    steps of Eq. 7 do on a fresh optimiser). Returns (parameters after step 1, parameters after step 2, {"loss_in1", "loss_in2"}).
    """
    if model.coarse_net is None:
        raise ValueError("DML needs CoarseNet: its first inner step adapts CoarseNet with L_c "
                         "(build the model with use_coarse=True)")
    kw = dict(loss_kwargs or {})
    out1 = coarse_and_pose_with(model, params, D_t)
    l_in1 = loss_c(out1, D_t, reduction=reduction, **_only_c(kw))
    after1 = sgd_update(params, l_in1, group_names(model, params, "coarse"), alpha=alpha, first_order=first_order,
                        grad_reduce=grad_reduce, rule=inner_rule, group_of=model.group_of, floor=inner_floor)
    # Step 2's forward: CoarseNet with its adapted weights, then DepthNet. PoseNet's weights and inputs are those
    # of step 1, so its output (still a function of theta^p in the graph) is reused instead of recomputed.
    state = _state(model, after1, copy_buffers=True)
    coarse2, conf2 = functional_call(model.coarse_net, _sub(state, "coarse_net."), (D_t["sparse"],))
    depth2 = functional_call(model.depth_net, _sub(state, "depth_net."), (D_t["image"], coarse2, D_t["sparse"]))
    T1 = out1["T_t_to_s"]
    # Step 2's pose enters L_in2 through this alias of PoseNet's output, so that its gradient can be taken at this
    # use alone (below); its value and its graph back to theta^p are T1's.
    T2 = T1 if first_order else T1.view_as(T1)
    out2 = {"depth": depth2, "coarse": coarse2, "confidence": conf2, "T_t_to_s": T2, "pose_vec": out1["pose_vec"]}
    l_in2 = loss_f(out2, D_t, reduction=reduction, **_only_f(kw))
    names2 = group_names(model, after1, "depth", "pose")
    if first_order:
        after2 = sgd_update(after1, l_in2, names2, alpha=alpha, first_order=True, grad_reduce=grad_reduce,
                            rule=inner_rule, group_of=model.group_of, floor=inner_floor)
    else:
        grads2 = _partial_grads_step2(model, after1, names2, l_in2, T1, T2)
        after2 = apply_inner_step(after1, names2, grads2, alpha=alpha, first_order=False, grad_reduce=grad_reduce,
                                  rule=inner_rule, group_of=model.group_of, floor=inner_floor)
    return after1, after2, {"loss_in1": l_in1, "loss_in2": l_in2}


def _partial_grads_step2(model: torch.nn.Module, after1: Params, names2: list[str], l_in2: torch.Tensor,
                         T1: torch.Tensor, T2: torch.Tensor) -> list[torch.Tensor | None]:
    """Step 2's gradients, d L_in2 / d theta^{d,p} with theta^c_{t+1} held (create_graph, for the outer gradient).

    Algorithm 2 writes L_in2 = L_f(theta^c_{t+1}, theta^d, theta^p) and steps on its gradient in theta^d and theta^p:
    a partial derivative, theta^c_{t+1} being an argument, as in the online step (Eq. 7), where step 1's result is a
    fixed tensor. In the second-order graph theta^c_{t+1} = theta^c - alpha grad L_c(theta^c, theta^p) is itself a
    function of theta^p (L_c's photometric term warps with the pose), so ``autograd.grad(L_in2, theta^p)`` would add
    the path through it: a different (total) derivative, and a double backward through L_c inside the inner step.
    Taking the gradient at the alias ``T2`` of PoseNet's output, then back through PoseNet alone (a vector-Jacobian
    product with ``grad_outputs``), counts only the direct path. theta^d does not enter step 1, so its gradient is
    the same either way. The outer gradient still flows through every path (docs/decisions.md, "DML step 2")."""
    pose = [n for n in names2 if model.group_of(n) == "pose"]
    others = [n for n in names2 if model.group_of(n) != "pose"]
    g = torch.autograd.grad(l_in2, [T2] + [after1[n] for n in others], create_graph=True, allow_unused=True)
    by_name = dict(zip(others, g[1:]))
    if pose and g[0] is not None:
        by_name.update(zip(pose, torch.autograd.grad(T1, [after1[n] for n in pose], grad_outputs=g[0],
                                                     create_graph=True, allow_unused=True)))
    return [by_name.get(n) for n in names2]


def dml_outer_loss(model: torch.nn.Module, params: Params, batch: dict[str, Any], *, alpha: float,
                   first_order: bool = False, reduction: str = "sum",
                   loss_kwargs: dict[str, Any] | None = None,
                   grad_reduce: GradReduce | None = None, inner_rule: str = "paper",
                   inner_floor: float = INNER_FLOOR) -> tuple[torch.Tensor, dict[str, float]]:
    """L_out = sum_i L_f(theta_{t+1}; D_{t+1}^i) with theta_{t+1} from :func:`dml_inner`."""
    _, fast, inner = dml_inner(model, params, pair_t(batch), alpha=alpha, first_order=first_order,
                               reduction=reduction, loss_kwargs=loss_kwargs, grad_reduce=grad_reduce,
                               inner_rule=inner_rule, inner_floor=inner_floor)
    D1 = pair_t1(batch)
    l_out = loss_f(forward_with(model, fast, D1, copy_buffers=False), D1, reduction=reduction,
                   **_only_f(loss_kwargs or {}))
    info = {k: float(v.detach()) for k, v in inner.items()}
    return l_out, {**info, "loss_out": float(l_out.detach())}


def dml_step(model: torch.nn.Module, optimizer: torch.optim.Optimizer, batch: dict[str, Any], *,
             alpha: float, first_order: bool = False, grad_reduce: GradReduce | None = None,
             **kw: Any) -> dict[str, float]:
    """One DML optimisation (Algorithm 2 for one batch): two inner steps, outer Adam step on theta.

    ``inner_rule`` (passed on in ``kw``; default ``"paper"``, SGD): see :func:`sgd_update`.

    ``grad_reduce``: as :func:`bml_step`."""
    return _outer_step(dml_outer_loss, model, optimizer, batch, alpha=alpha, first_order=first_order,
                       grad_reduce=grad_reduce, **kw)


def _outer_step(outer_loss: Callable[..., tuple[torch.Tensor, dict[str, float]]], model: torch.nn.Module,
                optimizer: torch.optim.Optimizer, batch: dict[str, Any], *, grad_reduce: GradReduce | None,
                **kw: Any) -> dict[str, float]:
    """The outer update shared by BML and DML: back-propagate ``outer_loss`` (through its inner steps) into theta,
    sum the gradients over the ranks (``grad_reduce``), take one optimizer step."""
    optimizer.zero_grad(set_to_none=True)
    params = parameters_of(model)
    l_out, info = outer_loss(model, params, batch, grad_reduce=grad_reduce, **kw)
    l_out.backward()
    reduce_param_grads(list(params.values()), grad_reduce)
    optimizer.step()
    return {"loss": info["loss_out"], **info}


def reduce_param_grads(params: list[torch.Tensor], grad_reduce: GradReduce | None) -> None:
    """Replace each parameter's ``.grad`` by ``grad_reduce``'s (the sum over the ranks); no-op without one."""
    if grad_reduce is None:
        return
    with torch.no_grad():
        summed = grad_reduce([p.grad for p in params], params)
    for p, g in zip(params, summed):
        p.grad = None if g is None else g.detach()


def _only_f(kw: dict[str, Any]) -> dict[str, Any]:
    return split_loss_kwargs(kw)[0]


def _only_c(kw: dict[str, Any]) -> dict[str, Any]:
    return split_loss_kwargs(kw)[1]
