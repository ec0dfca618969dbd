"""Online adaptation and the paper's evaluation tool (Sec. III-D and IV "Evaluation tool").

Protocol (exactly; tested in tests/test_online.py):

1. For every video: start from the pre-trained weights and a fresh Adam optimizer (reset per video).
2. For every frame t of the video, in order: **score first** — predict with the current weights and compute
   the metrics against the ground truth — **then adapt** on that frame, D_t = (I_{t-1}, I_t, S_t).
   Frame 0 has no previous frame: it is scored and not adapted on. So frames 0 and 1 are scored by the
   pre-trained model, frame 2 by the model after the one update made on frame 1, and so on.
3. Mean over the frames of a video, then mean over the videos (:func:`metacomp_lite.method.metrics.overall_means`).

Modes: ``none`` (inference only); ``lf`` (one Adam step on L_f over all parameters: rows "L_f+OA");
``bml`` (one Adam step on L_{f+c}: rows "BML+OA"; L_f for a model without CoarseNet); ``dml`` (Eq. 7:
PoseNet predicts the pose first, CoarseNet is updated with L_c, then DepthNet and PoseNet with L_f computed
with the updated CoarseNet).

The simpler online-adaptation rules of the field, applicable to any pre-trained model, adapt with L_f on a
subset of the parameters (:func:`rule_parameters`; docs/decisions.md, "Online adaptation rules"):
``norm`` (BN-Adapt's analogue: the affine parameters of the normalisation layers, GroupNorm here),
``decoder`` (DepthNet's decoder only, the fixed variant of MADNet's partial adaptation) and ``mad``
(MAD: one block of :func:`mad_blocks` per frame, sampled from a softmax over scores that decay by
``mad_decay`` and gain ``mad_rate`` times the loss gain of the block updated last; :class:`MadSampler`).
Two options apply to every mode: ``steps_per_frame`` (k Adam steps on each frame; the frame is scored before
the first) and ``reset_ratio`` (MADNet's reset: a frame whose adaptation loss exceeds ``reset_ratio`` times the
median loss of the first ``reset_window`` adapted frames since the last start restores the pre-trained weights,
a fresh Adam, fresh skip guards and a fresh MAD sampler, and its own update is discarded: status ``reset``).

Scoring reuses the adaptation's own forward pass where the weights are the same (``lf``/``bml``), as L2A
does, so a step costs one forward and one backward. The model stays in eval mode throughout (the same
function scores and adapts; with BatchNorm the running statistics are frozen).

A non-finite or exploding adaptation loss (greater than ``explode_ratio`` times the median of the video's
accepted losses so far), or a non-finite gradient, skips that update: the weights are untouched, the skip
is counted in the frame's ``skipped`` column (its ``status`` is ``update_skipped``) and in the summary.
That is not a dropped frame: a frame whose files cannot be read (``load_sequences(..., on_bad_frame="skip")``)
never reaches the model; it is listed in the sequence's ``skipped`` and written to ``frames.csv`` with status
``dropped``. A frame with no valid ground-truth pixel in the evaluated range is adapted on as any other, has
``gt_pixels`` 0 and empty metrics (left out of the means) and is counted in the summary's ``counters``.

Videos are independent under this protocol, so :func:`evaluate` with ``distributed=True`` (under torchrun)
splits them over the ranks and gathers the per-frame rows on every rank into exactly the single-process
tables (rows in the order of the input list); only rank 0 writes them.
"""

from __future__ import annotations

import copy
import math
import os
import statistics
import time
from typing import Any, Callable, Iterable

import numpy as np
import torch

from . import defaults as DEF
from . import distributed as dist_utils
from .correction_gate import HeldoutGate
# the evaluation's tables and files are re-exported: callers of online.write_evaluation etc. keep working
from .evaluation_io import (STATUSES, check_output_dir, evaluation_identity, frame_counters, frames_table,  # noqa: F401
                            rmse_curves, software_versions, tabulate, write_evaluation)
from .losses import loss_c, loss_f, loss_fc, split_loss_kwargs
from .metrics import count_valid_gt, depth_metrics
from .utils import resolve_device

MODES = ("none", "lf", "bml", "dml", "norm", "decoder", "mad")
#: The modes that adapt a subset of the parameters with L_f (the simpler rules; any pre-trained model).
RULE_MODES = ("norm", "decoder", "mad")
#: DepthNet's decoder (mode ``decoder``): the transposed convolutions and the final 1x1 layer.
DECODER_MODULES = ("convt5", "convt4", "convt3", "convt2", "convt1", "convtf")
#: DepthNet's blocks of mode ``mad``, one per resolution as MADNet's (an encoder stage with the decoder stage whose
#: output it is concatenated with); PoseNet and CoarseNet are a block each, so every parameter is in one block.
MAD_DEPTH_BLOCKS: dict[str, tuple[str, ...]] = {
    "depth_1": ("conv1_d", "conv1_img", "layer1", "convt2", "convt1", "convtf"),
    "depth_1/2": ("layer2", "convt3"),
    "depth_1/4": ("layer3", "convt4"),
    "depth_1/8": ("layer4", "convt5"),
    "depth_1/16": ("conv6",),
}
_NORM_TYPES = (torch.nn.GroupNorm, torch.nn.BatchNorm2d, torch.nn.LayerNorm, torch.nn.InstanceNorm2d)
#: What is scored: the final depth ``P_t`` (the paper's rows), CoarseNet's coarse map ``C_t`` (the "CoarseNet only"
#: reference rows) or the final depth under the held-out correction gate (``L_f (gated)``; the gate's running sums go
#: on through a reset of the weights); same frames, same order of scoring and adapting, same ranges and clamps.
OUTPUTS = ("depth", "coarse", "gated")

# Evaluation presets: which ground-truth pixels count and how predictions are clamped before scoring.
EVAL_PRESETS: dict[str, dict[str, Any]] = {
    # KITTI depth completion: valid gt in (0, 100] m as in KBNet's KITTI scripts (peer facts sec. 7); predictions
    # clamped to [0.9, 100] m: 0.9 m is Ma et al.'s Velodyne minimum range clamp (sec. 2.1).
    "kitti": {"min_depth": 0.0, "max_depth": 100.0, "pred_min": 0.9, "pred_max": 100.0},
    # Virtual KITTI 2: sky is already invalid; the usual 80 m cap of VKITTI2 evaluations (Depth-Anything-V2).
    "vkitti2": {"min_depth": 0.0, "max_depth": 80.0, "pred_min": 0.9, "pred_max": 100.0},
    # VOID: 0.2-5.0 m evaluation, predictions in [0.1, 8.0] m (KBNet's VOID scripts, peer facts sec. 7).
    "void": {"min_depth": 0.2, "max_depth": 5.0, "pred_min": 0.1, "pred_max": 8.0},
}


def _batch1(item: dict[str, Any], dev: torch.device) -> dict[str, Any]:
    return {k: (v.unsqueeze(0).to(dev) if torch.is_tensor(v) else v) for k, v in item.items()}


def score_frame(depth: torch.Tensor, gt: torch.Tensor, preset: dict[str, Any]) -> dict[str, float]:
    pred = depth.detach().clamp(preset["pred_min"], preset["pred_max"])
    return depth_metrics(pred, gt, min_depth=preset["min_depth"], max_depth=preset["max_depth"])


def gt_pixels(gt: torch.Tensor, preset: dict[str, Any]) -> int:
    """The number of ground-truth pixels :func:`score_frame` scores (0: the frame's metrics are NaN)."""
    return count_valid_gt(gt, min_depth=preset["min_depth"], max_depth=preset["max_depth"])


class StepGuard:
    """Decides whether an adaptation loss is acceptable (finite, not exploding) and remembers accepted ones."""

    def __init__(self, explode_ratio: float | None) -> None:
        self.ratio = explode_ratio
        self.history: list[float] = []

    def ok(self, loss: torch.Tensor, params: Iterable[torch.nn.Parameter]) -> bool:
        value = float(loss.detach())
        if not math.isfinite(value):
            return False
        if self.ratio is not None and len(self.history) >= 3 and value > self.ratio * statistics.median(self.history):
            return False
        for p in params:
            if p.grad is not None and not torch.isfinite(p.grad).all():
                return False
        self.history.append(value)
        return True


def guarded_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, params: list[torch.nn.Parameter],
                 guard: StepGuard, *, retain_graph: bool = False) -> bool:
    """Backward ``loss`` into ``params`` only and take an Adam step on them, unless the guard refuses."""
    optimizer.zero_grad(set_to_none=True)
    grads = torch.autograd.grad(loss, params, retain_graph=retain_graph, allow_unused=True)
    for p, g in zip(params, grads):
        p.grad = g
    if not guard.ok(loss, params):
        optimizer.zero_grad(set_to_none=True)
        return False
    optimizer.step()
    optimizer.zero_grad(set_to_none=True)
    return True


def _group_params(model: torch.nn.Module, *groups: str) -> list[torch.nn.Parameter]:
    return [p for n, p in model.named_parameters() if model.group_of(n) in groups]


def _module_params(model: torch.nn.Module, prefix: str, modules: Iterable[str]) -> list[str]:
    heads = tuple(f"{prefix}{m}." for m in modules)
    return [n for n, _ in model.named_parameters() if n.startswith(heads)]


def mad_blocks(model: torch.nn.Module) -> dict[str, list[str]]:
    """The blocks of mode ``mad``: {block: parameter names}; every parameter of ``model`` is in exactly one.

    DepthNet's five resolutions (:data:`MAD_DEPTH_BLOCKS`), then ``pose`` (PoseNet) and ``coarse`` (CoarseNet, when
    the model has one)."""
    blocks = {name: _module_params(model, "depth_net.", mods) for name, mods in MAD_DEPTH_BLOCKS.items()}
    blocks["pose"] = [n for n, _ in model.named_parameters() if n.startswith("pose_net.")]
    coarse = [n for n, _ in model.named_parameters() if n.startswith("coarse_net.")]
    if coarse:
        blocks["coarse"] = coarse
    covered = [n for names in blocks.values() for n in names]
    every = [n for n, _ in model.named_parameters()]
    if sorted(covered) != sorted(every):
        missing = sorted(set(every) - set(covered))[:5]
        raise ValueError(f"mad_blocks: the blocks do not partition the parameters (e.g. not covered: {missing})")
    return blocks


def rule_parameters(model: torch.nn.Module, mode: str) -> list[str]:
    """The names of the parameters a mode may change (in ``named_parameters`` order).

    ``lf`` / ``bml`` / ``mad``: all (``mad`` changes one of :func:`mad_blocks` per frame); ``dml``: all (CoarseNet
    in step 1, DepthNet and PoseNet in step 2); ``norm``: the affine weight and bias of every normalisation layer
    (GroupNorm here; BatchNorm with ``norm="batch"``), in DepthNet and PoseNet (CoarseNet has none); ``decoder``:
    DepthNet's :data:`DECODER_MODULES`; ``none``: nothing."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "none":
        return []
    if mode == "norm":
        heads = tuple(f"{m}." for m, mod in model.named_modules() if isinstance(mod, _NORM_TYPES) and m)
        names = [n for n, _ in model.named_parameters() if n.startswith(heads)]
        if not names:
            raise ValueError("mode 'norm' adapts the normalisation layers; this model has none (norm='none')")
        return names
    if mode == "decoder":
        return _module_params(model, "depth_net.", DECODER_MODULES)
    return [n for n, _ in model.named_parameters()]


class MadSampler:
    """MAD's block sampler (Tonioni et al., CVPR 2019, their online code): a score per block, a block drawn from
    softmax(scores) each adapted frame.

    :meth:`observe` takes the adaptation loss of the current frame *before* its update; that loss reflects the update
    of the block drawn on the frame before, which is credited with the gain ``(2 l_{t-1} - l_{t-2}) - l_t`` (the loss
    the last two frames extrapolate to, minus the loss seen): ``scores <- decay * scores``, then ``scores[last] +=
    rate * gain``. (MADNet credits the block it trains in the same step as the loss it fetches, i.e. before that block's
    update acts; here the gain goes to the block whose update it measures.) Draws come from a ``numpy`` generator
    seeded with ``seed`` (a fresh sampler per video: the same draws for every video and model)."""

    def __init__(self, blocks: list[str], *, decay: float = DEF.MAD_DECAY, rate: float = DEF.MAD_RATE,
                 seed: int = 0) -> None:
        self.blocks, self.decay, self.rate = list(blocks), float(decay), float(rate)
        self.scores = np.zeros(len(self.blocks))
        self.rng = np.random.default_rng(seed)
        self.last: int | None = None
        self.losses: list[float] = []  # l_{t-2}, l_{t-1}

    def probabilities(self):
        z = self.scores - self.scores.max()
        e = np.exp(z)
        return e / e.sum()

    def observe(self, loss: float) -> None:
        if not math.isfinite(loss):
            return
        l1 = self.losses[-1] if self.losses else loss
        l2 = self.losses[-2] if len(self.losses) > 1 else l1
        gain = (2.0 * l1 - l2) - loss
        self.scores *= self.decay
        if self.last is not None:
            self.scores[self.last] += self.rate * gain
        self.losses = [l1, loss]

    def sample(self) -> str:
        self.last = int(self.rng.choice(len(self.blocks), p=self.probabilities()))
        return self.blocks[self.last]

    def refused(self) -> None:
        """The drawn block's update was refused: nothing to credit on the next frame."""
        self.last = None


def adapt_online(model: torch.nn.Module, sequence: Any, mode: str, lr: float = DEF.ONLINE_LR, *,
                 steps_per_frame: int = 1, preset: str | dict[str, Any] = "kitti",
                 loss_kwargs: dict[str, Any] | None = None, explode_ratio: float | None = 10.0,
                 reset_ratio: float | None = None, reset_window: int = DEF.RESET_WINDOW,
                 mad_decay: float = DEF.MAD_DECAY, mad_rate: float = DEF.MAD_RATE, mad_seed: int = 0,
                 max_frames: int | None = None, keep_frames: Iterable[int] = (),
                 device: str | torch.device = "auto", output: str = "depth",
                 gate_options: dict[str, Any] | None = None,
                 on_frame: Callable[[int], Any] | None = None,
                 probe: Callable[[int, torch.nn.Module, dict[str, Any]], Any] | None = None,
                 ) -> tuple[list[dict[str, Any]], dict[int, torch.Tensor]]:
    """Run one video through the online protocol (score, then adapt) from a copy of ``model``.

    Args:
        model: the pre-trained model; it is deep-copied, never modified (the reset per video).
        sequence: a sequence of :func:`metacomp_lite.method.data.load_sequences` (``.name``, ``len``, items).
        mode: one of :data:`MODES` (module docstring): ``none``, ``lf``, ``bml``, ``dml``, or a simpler rule
            ``norm``, ``decoder``, ``mad`` (L_f on :func:`rule_parameters`).
        lr: Adam learning rate gamma (paper: 1e-6).
        steps_per_frame: adaptation steps k on each frame (paper: 1), every mode; the frame is scored before the
            first. ``mad`` draws one block per frame and makes its k steps on it.
        preset: a key of :data:`EVAL_PRESETS` or a dict with the same keys.
        loss_kwargs: loss weights overriding the paper's (w_sd, w_ph, w_sm, w_csd, w_cph, lam).
        explode_ratio: skip an update whose loss exceeds this multiple of the median accepted loss (None: off).
        reset_ratio: restore the pre-trained weights when a frame's adaptation loss (of its first step) exceeds this
            multiple of the median loss of the first ``reset_window`` adapted frames since the video's start or the
            last reset (None: never). The weights, Adam, the skip guards and the MAD sampler start again as at the
            video's start; the frame's own update is discarded (status ``reset``).
        reset_window: adapted frames (count) whose median loss is the reference of ``reset_ratio``.
        mad_decay, mad_rate: MAD's score decay and gain rate per adapted frame (MADNet: 0.99, 0.01).
        mad_seed: seed of MAD's block draws (the same for every video).
        max_frames: only the first ``max_frames`` frames.
        keep_frames: frame indices whose predicted depth (1,H,W, metres, CPU) is returned for figures.
        device: ``auto`` / ``cpu`` / ``cuda``.
        output: ``"depth"`` scores the final depth (metres); ``"coarse"`` scores CoarseNet's coarse map of the
            same weights at the same moment (metres; the "CoarseNet only" reference rows; needs a CoarseNet).
            ``"gated"`` scores the final depth with DepthNet's correction weighted by held-out sparse points
            (:class:`metacomp_lite.method.correction_gate.HeldoutGate`, one per video; needs a CoarseNet; not in the
            paper). The adaptation itself is the same for every output.
        gate_options: keyword arguments of :class:`~metacomp_lite.method.correction_gate.HeldoutGate` (``share``,
            ``alpha_max``, ``seed``) for ``output="gated"``; None: its defaults.
        on_frame: called with 1 after every frame (a progress bar's ``update``).
        probe: called as ``probe(index, net, D_t)`` at every frame with a previous frame, before its update, with
            the weights that score the frame (e.g. PoseNet's estimate, :mod:`metacomp_lite.study.pose_check`); it must
            not change ``net``.
    Returns:
        (rows, predictions): one dict per frame with video, frame, index, mae, rmse (mm), imae, irmse
        (1/km), loss (the adaptation loss of that frame; NaN when not adapted), skipped (updates refused),
        seconds, status (:data:`STATUSES`: adapted, update_skipped, reset or not_adapted) and gt_pixels (valid
        ground-truth pixels in the preset's range; 0: metrics NaN); ``block`` (the block adapted) in mode
        ``mad``; and {index: predicted depth} for ``keep_frames``.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "dml" and getattr(model, "coarse_net", None) is None:
        raise ValueError("mode 'dml' adapts CoarseNet first; this model has no CoarseNet (use_coarse=False)")
    if output not in OUTPUTS:
        raise ValueError(f"output must be one of {OUTPUTS}, got {output!r}")
    if output in ("coarse", "gated") and getattr(model, "coarse_net", None) is None:
        raise ValueError(f"output {output!r} scores CoarseNet's map or weighs DepthNet's correction of it; this model "
                         "has no CoarseNet (use_coarse=False)")
    if gate_options is not None and output != "gated":
        raise ValueError(f"gate_options are for output='gated', got output={output!r}")
    gate = HeldoutGate(**(gate_options or {})) if output == "gated" else None
    inner_output = "depth" if output == "gated" else output  # what the adaptation's own forward passes return
    if int(steps_per_frame) != steps_per_frame or steps_per_frame < 1:
        raise ValueError(f"steps_per_frame must be an integer >= 1, got {steps_per_frame!r}")
    if reset_ratio is not None and not (reset_ratio > 0 and math.isfinite(reset_ratio)):
        raise ValueError(f"reset_ratio must be a finite number > 0 or None, got {reset_ratio!r}")
    if int(reset_window) != reset_window or reset_window < 1:
        raise ValueError(f"reset_window must be an integer >= 1, got {reset_window!r}")
    dev = resolve_device(device)
    pre = EVAL_PRESETS[preset] if isinstance(preset, str) else dict(preset)
    f_kw, c_kw, lam = split_loss_kwargs(loss_kwargs)
    keep = set(keep_frames)

    net = copy.deepcopy(model).to(dev).eval()
    adapted = set(rule_parameters(net, mode))
    named = dict(net.named_parameters())
    # only the parameters a mode changes need gradients (norm, decoder: the backward skips the others' weights)
    params = [p for n, p in named.items() if n in adapted]
    for n, p in named.items():
        p.requires_grad_(n in adapted)
    blocks = {b: [named[n] for n in names] for b, names in mad_blocks(net).items()} if mode == "mad" else {}
    initial = {k: v.detach().clone() for k, v in net.state_dict().items()} if reset_ratio is not None else None

    def start():
        """Adam, the guards and the MAD sampler as at the start of a video (and after a reset)."""
        # foreach: one multi-tensor Adam step instead of one per tensor (~2x faster on CPU for ~160 tensors)
        opt = torch.optim.Adam(params, lr=lr, foreach=True) if params else None
        sampler = MadSampler(list(blocks), decay=mad_decay, rate=mad_rate, seed=mad_seed) if blocks else None
        # L_f / L_{f+c} losses (and DML's step 2); DML's step 1 (L_c has its own scale)
        return opt, StepGuard(explode_ratio), StepGuard(explode_ratio), sampler, []

    optimizer, guard, guard_c, sampler, reference = start()
    n = len(sequence) if max_frames is None else min(len(sequence), max_frames)
    rows: list[dict[str, Any]] = []
    kept: dict[int, torch.Tensor] = {}
    prev = None
    for i in range(n):
        t0 = time.perf_counter()
        item = sequence[i]
        cur = _batch1(item, dev)
        loss_value, skipped, reset, block = float("nan"), 0, False, None
        adapt = mode != "none" and prev is not None
        if probe is not None and prev is not None:
            probe(i, net, {"image_prev": prev["image"], "image": cur["image"], "sparse": cur["sparse"], "K": cur["K"]})
        gated = gate.predict(net, cur, i) if gate is not None else None  # the weights that score the frame
        if not adapt:
            with torch.no_grad():
                depth = gated if gated is not None else predict(net, cur, output)
            scores = score_frame(depth, cur["gt"], pre)
        else:
            D = {"image_prev": prev["image"], "image": cur["image"], "sparse": cur["sparse"], "K": cur["K"]}
            depth = None
            for k in range(steps_per_frame):
                if mode == "dml":
                    d, loss = dml_frame_step(net, optimizer, D, guard_c, guard, f_kw, c_kw, score=(k == 0),
                                             output=inner_output)
                    skipped += loss[1]
                    loss_value = loss[0]
                    if k == 0:
                        depth = d.detach()
                        reset = _spike(loss_value, reference, reset_ratio, reset_window)
                        if reset:  # the update just made is discarded with the rest
                            break
                    continue
                out = net(D)
                d = out["coarse"] if output == "coarse" else out["depth"]
                if mode == "bml" and out.get("coarse") is not None:
                    l = loss_fc(out, D, lam=lam, **f_kw, **c_kw)
                else:
                    l = loss_f(out, D, **f_kw)
                loss_value = float(l.detach())
                if k == 0:
                    depth = d.detach()
                    reset = _spike(loss_value, reference, reset_ratio, reset_window)
                    if reset:
                        break
                    if sampler is not None:  # one block per frame, drawn after crediting the last one
                        sampler.observe(loss_value)
                        block = sampler.sample()
                step_params = blocks[block] if block is not None else params
                ok = guarded_step(optimizer, l, step_params, guard)
                skipped += 0 if ok else 1
                if not ok and sampler is not None and k == 0:
                    sampler.refused()
            if reset:
                with torch.no_grad():
                    net.load_state_dict(initial)
                optimizer, guard, guard_c, sampler, reference = start()
                skipped = 0
            if gated is not None:  # the same pre-update weights as the depth of the adaptation's pass
                depth = gated
            scores = score_frame(depth, cur["gt"], pre)
        if i in keep:
            kept[i] = depth.detach().squeeze(0).cpu()
        if not adapt:
            status = "not_adapted"
        else:
            status = "reset" if reset else ("update_skipped" if skipped else "adapted")
        row = {"video": sequence.name, "frame": item.get("frame", i), "index": i, **scores,
               "loss": loss_value, "skipped": skipped, "seconds": round(time.perf_counter() - t0, 5),
               "status": status, "gt_pixels": gt_pixels(cur["gt"], pre)}
        if mode == "mad":
            row["block"] = block or ""
        if gate is not None:
            row["gate_alpha"] = gate.alpha
        rows.append(row)
        prev = cur
        if on_frame is not None:
            on_frame(1)
    return rows, kept


def _spike(loss: float, reference: list[float], ratio: float | None, window: int) -> bool:
    """Whether ``loss`` is a spike for the reset rule; otherwise the loss joins the reference window while it fills."""
    if ratio is None:
        return False
    if len(reference) >= window:
        return math.isfinite(loss) and loss > ratio * statistics.median(reference)
    if math.isfinite(loss):
        reference.append(loss)
    return False


def predict(net: torch.nn.Module, cur: dict[str, Any], output: str = "depth") -> torch.Tensor:
    """Final depth (or, with ``output="coarse"``, the coarse map) of the current weights without PoseNet."""
    if output == "coarse":
        return net.forward_coarse(cur["sparse"])[0]
    depth_in = cur["sparse"]
    if getattr(net, "coarse_net", None) is not None and getattr(net, "use_coarse", True):
        depth_in = net.forward_coarse(cur["sparse"])[0]
    return net.forward_depth(cur["image"], depth_in, cur["sparse"])


def dml_frame_step(net, optimizer, D, guard_c, guard_f, f_kw, c_kw, *, score: bool, output: str = "depth"):
    """Eq. (7) on one frame. Returns (pre-update depth or coarse map, (L_f value, refused updates))."""
    T, vec = net.forward_pose(D["image_prev"], D["image"])  # the pose first, shared by both steps
    coarse, conf = net.forward_coarse(D["sparse"])
    depth_before = None
    if score and output == "coarse":
        depth_before = coarse.detach()
    elif score:
        with torch.no_grad():
            depth_before = net.forward_depth(D["image"], coarse.detach(), D["sparse"])
    out_c = {"coarse": coarse, "confidence": conf, "T_t_to_s": T, "pose_vec": vec, "depth": None}
    l_c = loss_c(out_c, D, **c_kw)
    refused = 0 if guarded_step(optimizer, l_c, _group_params(net, "coarse"), guard_c, retain_graph=True) else 1
    with torch.no_grad():  # step 2 adapts DepthNet and PoseNet only: the adapted coarse map is an input
        coarse_new = net.forward_coarse(D["sparse"])[0]
    out_f = {"depth": net.forward_depth(D["image"], coarse_new, D["sparse"]), "coarse": coarse_new, "T_t_to_s": T,
             "pose_vec": vec}
    l_f = loss_f(out_f, D, **f_kw)
    refused += 0 if guarded_step(optimizer, l_f, _group_params(net, "depth", "pose"), guard_f) else 1
    return depth_before, (float(l_f.detach()), refused)


def evaluate(model: torch.nn.Module, sequences: list[Any], *, mode: str, lr: float = DEF.ONLINE_LR,
             out_dir: str | os.PathLike | None = None, progress: bool = False,
             distributed: bool | None = False, provenance: dict[str, Any] | None = None, overwrite: bool = False,
             **kwargs: Any) -> dict[str, Any]:
    """The evaluation tool: :func:`adapt_online` on every video, then frames -> video -> overall means.

    Args:
        model, mode, lr, kwargs: as :func:`adapt_online` (kwargs: steps_per_frame, preset, loss_kwargs,
            explode_ratio, max_frames, keep_frames, device, output).
        sequences: the videos (each starts again from ``model``).
        out_dir: when given, writes ``frames.csv`` (video, frame, index, mae, rmse, imae, irmse, loss, skipped,
            seconds, status, gt_pixels; plus a row with status ``dropped`` for each frame the reader dropped),
            ``videos.csv`` (per-video means), ``curves.csv`` (video, step, rmse, running mean RMSE) and
            ``summary.json`` (overall means, per-video means, skipped updates, :func:`frame_counters`, the
            dropped frames, settings, provenance), atomically.
            The folder is checked first (:func:`check_output_dir`): it must be writable, and an evaluation of
            another checkpoint, data or setting there is refused unless ``overwrite``.
        provenance: what was evaluated, recorded in ``summary.json`` and compared with an evaluation already in
            ``out_dir``: ``{"checkpoint": {"path", "config_hash", ...}, "data": {"kind", "root", "options"}, ...}``
            (``metacomp adapt`` fills it); the commit and the package versions are added.
        overwrite: replace an evaluation of something else in ``out_dir``.
        progress: a tqdm bar over the frames, with an ETA (rank 0's frames when distributed; ``max_frames``
            respected).
        distributed: split the videos over the ranks of the process group (joined from torchrun's environment
            when needed; :func:`metacomp_lite.method.distributed.assign_videos` balances their frames). Every rank
            returns the full result; only rank 0 writes ``out_dir``. ``None``: distributed when a process group
            with several ranks is active. Every rank must pass the same ``sequences`` and settings; with CUDA,
            ``device="auto"`` is each rank's own GPU.
    Returns:
        :func:`tabulate`'s {"frames": DataFrame (the frames read), "videos": DataFrame, "overall": dict,
        "skipped": int, "counters": dict, "dropped": DataFrame, "predictions": {video: {i: depth}}}
    """
    from tqdm.auto import tqdm

    if distributed is None:
        distributed = dist_utils.is_active()
    if distributed:
        distributed = dist_utils.init_from_env(kwargs.get("device", "auto"))
    settings = {"mode": mode, "lr": lr, **{k: v for k, v in kwargs.items() if k != "keep_frames"}}
    if out_dir is not None and dist_utils.is_main():  # before the work: a folder we cannot use fails now
        check_output_dir(out_dir, evaluation_identity(settings, provenance, [s.name for s in sequences]),
                         overwrite=overwrite)
    mine = range(len(sequences))
    n_max = kwargs.get("max_frames")
    lengths = [len(s) if n_max is None else min(len(s), n_max) for s in sequences]
    if distributed:
        mine = dist_utils.assign_videos(lengths, dist_utils.world_size())[dist_utils.rank()]
    done: list[tuple[int, list[dict[str, Any]], dict[int, torch.Tensor]]] = []
    show = progress and dist_utils.is_main()
    bar = tqdm(total=sum(lengths[j] for j in mine), desc=f"adapt {mode}", unit="frame", disable=not show,
               leave=False)
    try:
        for j in mine:
            bar.set_postfix_str(sequences[j].name, refresh=False)
            rows, kept = adapt_online(model, sequences[j], mode, lr, on_frame=bar.update, **kwargs)
            done.append((j, rows, kept))
    finally:
        bar.close()
    if distributed:  # every rank's videos, back in the order of the input list
        done = sorted((item for part in dist_utils.all_gather_object(done) for item in part), key=lambda t: t[0])
    all_rows: list[dict[str, Any]] = []
    predictions: dict[str, dict[int, torch.Tensor]] = {}
    for j, rows, kept in done:
        all_rows.extend(rows)
        if kept:
            predictions[sequences[j].name] = kept
    result = tabulate(all_rows, sequences, predictions)
    if out_dir is not None and dist_utils.is_main():
        write_evaluation(out_dir, result, settings=settings, provenance=provenance,
                         videos=[s.name for s in sequences])
    if distributed:
        dist_utils.barrier()  # no rank returns before rank 0 wrote the tables
    return result
