"""Training: the L_f baseline, BML and DML meta-training, with atomic checkpoints and exact resume.

``train(method=..., data=..., out_dir=..., ...)`` is a plain function with keyword arguments; notebooks call
it directly and ``metacomp train`` maps its flags onto it. A run folder is self-describing (see
:mod:`metacomp_lite.method.checkpoint`): ``config.json`` holds the resolved configuration, ``losses.csv`` the loss
curve, ``model.safetensors`` the final weights.

Determinism and resume: the order of the training triplets is a permutation drawn from
``(seed, epoch)`` alone, and no other randomness enters a step (no dropout; the optional augmentation is drawn
from ``(seed, step)``), so a run
resumed from its last checkpoint after ``kill -9`` ends, on CPU, with weights bit-identical to an
uninterrupted run.

Data parallel (docs/distributed.md): under ``torchrun`` (``WORLD_SIZE > 1``) or inside an initialised process
group, every rank takes a contiguous slice of each global batch (:func:`metacomp_lite.method.distributed.shard_bounds`),
gradients are summed over the ranks so that the update equals the single-process one (for BML/DML the inner
gradients too, differentiably), and only rank 0 writes the run folder and shows the progress bar.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import torch
from torch.utils.data import default_collate

from . import atomic, checkpoint
from . import defaults as DEF
from . import distributed
from .augment import augment_triplets
from .data import TripletDataset, load_sequences, pair_t
from .geometry import pose_vec_to_mat
from .losses import loss_f, split_loss_kwargs
from .meta import INNER_RULES, GradReduce, bml_step, dml_step, reduce_param_grads
from .model import GROUPS, build_model
# config_differences, load_trained and TrainingInterrupted are re-exported: notebooks and scripts import them from here
from .runs import (StopOnInterrupt, TrainingInterrupted, append_loss, check_same_run, config_differences,  # noqa: F401
                   load_trained, truncate_losses)
from .utils import resolve_device, seed_everything, to_device

METHODS = ("lf", "bml", "dml")
LR_SCHEDULES = ("constant", "cosine")


def _lr_scales(lr_scale: dict[str, float] | None) -> dict[str, float]:
    """``train``'s ``lr_scale`` checked and completed: a factor > 0 for each of ``coarse``, ``depth``, ``pose``."""
    given = dict(lr_scale or {})
    unknown = sorted(set(given) - set(GROUPS))
    if unknown:
        raise ValueError(f"lr_scale: unknown parts {unknown}; allowed {sorted(GROUPS)}")
    out = {g: float(given.get(g, 1.0)) for g in GROUPS}
    bad = {g: v for g, v in out.items() if not (v > 0 and math.isfinite(v))}
    if bad:
        raise ValueError(f"lr_scale: factors must be finite and > 0, got {bad}")
    return out


def lr_at(step: int, total: int, lr: float, schedule: str = "constant", final: float = 0.0) -> float:
    """The learning rate of the update that follows ``step`` completed steps of a run of ``total`` steps.

    ``"constant"``: ``lr``. ``"cosine"``: ``final * lr + (lr - final * lr) (1 + cos(pi step / total)) / 2``, i.e.
    ``lr`` at step 0 and ``final * lr`` at step ``total`` (``final``: the end as a fraction of ``lr``; 0 = to zero).
    """
    if schedule not in LR_SCHEDULES:
        raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {schedule!r}")
    if schedule == "constant":
        return float(lr)
    if total <= 0:
        raise ValueError(f"lr_at: total must be > 0 steps, got {total}")
    frac = min(max(step / total, 0.0), 1.0)
    low = float(final) * float(lr)
    return low + (float(lr) - low) * 0.5 * (1.0 + math.cos(math.pi * frac))


class FrameCache:
    """A sequence wrapper that keeps decoded frames in memory (frames recur in three triplets per epoch)."""

    def __init__(self, seq: Any) -> None:
        self.seq = seq
        self.name = seq.name
        self.frame_ids = getattr(seq, "frame_ids", list(range(len(seq))))
        self._cache: dict[int, dict[str, Any]] = {}

    def __len__(self) -> int:
        return len(self.seq)

    def __getitem__(self, i: int) -> dict[str, Any]:
        if i < 0:
            i += len(self)
        if i not in self._cache:
            self._cache[i] = self.seq[i]
        return self._cache[i]


def load_training_data(data: dict[str, Any]) -> TripletDataset:
    """``data`` = {"kind", "root", "options"} -> a TripletDataset over cached sequences."""
    seqs = load_sequences(data["kind"], data["root"], **dict(data.get("options") or {}))
    if not seqs:
        raise ValueError(f"{data['root']}: no {data['kind']} sequences found for options {data.get('options')}")
    ds = TripletDataset([FrameCache(s) for s in seqs])
    if len(ds) == 0:
        raise ValueError(f"{data['root']}: the {data['kind']} sequences hold no triplet of consecutive frames")
    return ds


def epoch_order(n: int, *, seed: int, epoch: int) -> list[int]:
    """The order of the ``n`` training items in ``epoch``: a permutation drawn from (seed, epoch) only."""
    gen = torch.Generator().manual_seed(int(seed) * 1_000_003 + int(epoch))
    return torch.randperm(n, generator=gen).tolist()


def baseline_step(model: torch.nn.Module, optimizer: torch.optim.Optimizer, batch: dict[str, Any], *,
                  grad_reduce: GradReduce | None = None, global_batch: int | None = None,
                  amp: torch.dtype | None = None, scaler: Any = None, **loss_kwargs: Any) -> dict[str, float]:
    """One step of the self-supervised baseline: Adam on L_f(theta; D_t) (batch mean).

    Data parallel (``grad_reduce``, e.g. :func:`metacomp_lite.method.distributed.sum_gradients`): ``batch`` is this
    rank's slice of a global batch of ``global_batch`` items; the rank's loss is the sum over its items divided
    by ``global_batch``, so the sum over the ranks of the losses, and of the gradients once ``grad_reduce``
    summed them, is the global batch mean. The returned values are this rank's share (sum them over ranks).
    Mixed precision (``amp``, a float dtype): see :func:`amp_forward`; ``scaler`` is a ``torch.amp.GradScaler``
    (fp16) or None.
    """
    optimizer.zero_grad(set_to_none=True)
    D = pair_t(batch)
    out = model(D) if amp is None else amp_forward(model, D, amp)
    if loss_kwargs.get("min_reprojection"):  # monodepth2's second source I_{t+1}, with its own pose
        D["image_next"] = batch["image_next"]
        out["T_t_to_next"] = model.forward_pose(batch["image_next"], batch["image"])[0]
    if grad_reduce is None:
        loss, terms = loss_f(out, D, return_terms=True, **loss_kwargs)
    else:
        n = int(global_batch or D["image"].shape[0])
        loss, terms = loss_f(out, D, reduction="sum", return_terms=True, **loss_kwargs)
        loss, terms = loss / n, {k: v / n for k, v in terms.items()}
    (scaler.scale(loss) if scaler is not None else loss).backward()
    reduce_param_grads([p for p in model.parameters() if p.requires_grad], grad_reduce)
    if scaler is not None:
        scaler.step(optimizer)
        scaler.update()
    else:
        optimizer.step()
    return {"loss": float(loss.detach()), **{k: float(v) for k, v in terms.items()}}


def amp_forward(model: torch.nn.Module, D: dict[str, Any], dtype: torch.dtype) -> dict[str, Any]:
    """``model(D)`` with DepthNet and PoseNet's CNN under autocast(``dtype``), everything fragile in fp32.

    CoarseNet (NConv divides by sums of confidences regularised by eps = 1e-8, below fp16's range) runs in
    fp32; the pose matrix is rebuilt in fp32 from the (fp32-cast) pose vector; the outputs are cast to fp32,
    so the losses (warp, SSIM, smoothness) are computed in fp32. See docs/decisions.md.
    """
    dev_type = D["image"].device.type
    coarse = conf = None
    depth_in = D["sparse"]
    if getattr(model, "use_coarse", False) and model.coarse_net is not None:
        coarse, conf = model.forward_coarse(D["sparse"])
        depth_in = coarse
    with torch.autocast(device_type=dev_type, dtype=dtype):
        depth = model.forward_depth(D["image"], depth_in, D["sparse"], conf)
        _, vec = model.forward_pose(D["image_prev"], D["image"])
    vec = vec.float()
    return {"depth": depth.float(), "coarse": coarse, "confidence": conf, "T_t_to_s": pose_vec_to_mat(vec),
            "pose_vec": vec}


def resolve_amp(amp: bool | str | None, device: torch.device) -> torch.dtype | None:
    """``False``/None/"off" -> None (fp32); True/"auto" -> bf16 (CPU, and CUDA GPUs that support it), else
    fp16 (older GPUs; with a GradScaler); "bf16" / "fp16" -> that dtype. Why bf16 first: the baseline's
    gradients reach ~5e4 at initialisation (the x100 output gain), near fp16's 65504, so fp16 overflows
    even unscaled (docs/decisions.md)."""
    if amp in (False, None, "off", "none", "fp32"):
        return None
    if amp is True or amp == "auto":
        if device.type == "cuda" and not torch.cuda.is_bf16_supported():
            return torch.float16
        return torch.bfloat16
    if amp in ("bf16", "bfloat16"):
        return torch.bfloat16
    if amp in ("fp16", "float16"):
        return torch.float16
    raise ValueError(f"amp must be False, True, 'auto', 'bf16' or 'fp16', got {amp!r}")


def _run_config(**kw: Any) -> dict[str, Any]:
    cfg = dict(kw)
    cfg["data"] = {"kind": kw["data"]["kind"], "root": str(kw["data"]["root"]),
                   "options": dict(kw["data"].get("options") or {})}
    return cfg


def jitter_weights(model: torch.nn.Module, scale: float, *, seed: int) -> None:
    """Add ``p * scale * z`` to every parameter ``p`` of ``model`` in place, z ~ N(0, 1) per element, drawn on the
    CPU from a generator seeded by ``seed`` alone (the same draws on every device and rank); zeros stay zero. In
    float32 a relative change of 1e-7 is about one unit in the last place: the smallest perturbation there is."""
    gen = torch.Generator().manual_seed(int(seed) + 7919)
    with torch.no_grad():
        for p in model.parameters():
            z = torch.randn(p.shape, generator=gen, dtype=torch.float32)
            p.add_(p * (float(scale) * z.to(device=p.device, dtype=p.dtype)))


def train(*, method: str, data: dict[str, Any], out_dir: str | os.PathLike, model_config: dict[str, Any],
          steps: int | None = None, epochs: int | None = None, batch_size: int = 4,
          lr: float = DEF.BASELINE_LR, alpha: float = DEF.META_ALPHA, first_order: bool = False,
          seed: int = 0, device: str = "auto", ckpt_every: int = 50, keep_steps: tuple[int, ...] = (),
          init_from: str | None = None,
          loss_kwargs: dict[str, Any] | None = None, progress: bool = True,
          stop_after: int | None = None, on_step: Callable[[int, dict[str, float]], None] | None = None,
          amp: bool | str = False, augment: dict[str, float] | None = None,
          inner_rule: str = "paper", inner_floor: float = DEF.INNER_FLOOR, init_continue: bool = False,
          init_jitter: float = 0.0, lr_schedule: str = "constant", lr_final: float = 0.0,
          lr_scale: dict[str, float] | None = None) -> Path:
    """Train one model and return its run folder.

    Args:
        method: ``"lf"`` (baseline, Adam on L_f), ``"bml"`` (Algorithm 1) or ``"dml"`` (Algorithm 2).
        data: ``{"kind": "vkitti2"|"kitti"|"void", "root": path, "options": {...load_sequences options}}``.
        out_dir: the run folder (created; a finished run with the same config is returned as it is, an
            unfinished one is resumed from its last checkpoint, a different run there is an error).
        model_config: :func:`metacomp_lite.method.model.build_model` keywords (``use_coarse`` among them).
        steps / epochs: length of training (steps wins when both are given; an epoch = all triplets once).
        batch_size: triplets per step.
        lr: Adam learning rate (baseline: the paper's 1e-4; meta: the outer rate beta).
        lr_schedule: ``"constant"`` (default, the paper's) or ``"cosine"`` (:func:`lr_at`: from ``lr`` at step 0 to
            ``lr_final * lr`` at the run's last step, counted over the whole run including a continued checkpoint's
            steps, so a continuation follows the schedule of the run it continues). In ``config.json`` only when
            not constant.
        lr_final: the cosine schedule's end, a fraction of ``lr``.
        lr_scale: ``{"coarse": a, "depth": b, "pose": c}`` (any of the three; the rest 1): each part of the model
            (:data:`metacomp_lite.method.model.GROUPS`) is stepped at ``lr`` times its factor (and its schedule at the
            same factor), Adam's parameter groups in that order. None or all 1: one group at ``lr`` (the paper's). In
            ``config.json`` only when some factor is not 1.
        alpha: inner rate of BML/DML (the paper's SGD: 1e-7; the adam rule: the online rate; ignored by ``lf``).
        first_order: FOMAML instead of second-order MAML (BML/DML).
        inner_rule: the form of BML/DML's inner step (:data:`metacomp_lite.method.meta.INNER_RULES`):
            ``"paper"`` (SGD at ``alpha``, Algorithms 1 and 2; this function's default), ``"matched"`` (per group,
            the displacement norm of Adam's first step at lr = ``alpha``) or ``"adam"`` (the profiles' rule: Adam's
            first step, linear below the ``inner_floor`` quantile of |g| per group); for the last two set ``alpha``
            to the online rate (docs/decisions.md, "Inner update rule"). In ``config.json`` only when not
            ``"paper"``.
        inner_floor: the ``"adam"`` rule's quantile of |g| per group below which its step is linear (0.5, the
            median; :func:`metacomp_lite.method.meta.sgd_update`). In ``config.json`` with the ``"adam"`` rule only.
        seed: seeds the initial weights and the data order.
        device: ``"auto"`` (CUDA when present), ``"cpu"`` or ``"cuda[:i]"``.
        ckpt_every: write a checkpoint every this many steps (and at the end).
        keep_steps: also write checkpoints at these steps and never prune them (``checkpoints/step-N/`` then
            serves as ``init_from`` of another run, e.g. meta-training warm-started from step N of L_f).
        init_from: a finished run folder whose final weights initialise this run (e.g. meta-training
            warm-started from the baseline), or a checkpoint folder ``checkpoints/step-N`` of one; its path is recorded.
        init_continue: continue ``init_from`` (a checkpoint folder) instead of starting from its weights only: its
            optimizer state (Adam's moments and step count; the learning rate is set to ``lr``) is loaded and the
            step counter starts at its N, so the data order and the augmentation draws are those of steps N + 1 ...
            of the run it came from, and the run ends at step N + ``steps``. Meta-training warm-started this way
            is compared with the L_f run itself on the same batches and optimiser state (docs/decisions.md, "Fair
            controls"). In ``config.json`` only when on.
        init_jitter: multiply every initial weight (after ``init_from`` / ``init_continue``, or the seeded
            initialisation) by ``1 + init_jitter * z``, z ~ N(0, 1) drawn from ``seed`` alone: the noise-floor
            control (docs/decisions.md, "Noise-floor control"; 1e-7, far below one step's change). 0: off, and not
            in ``config.json``.
        loss_kwargs: loss weights (w_sd, w_ph, w_sm, w_csd, w_cph, lam) overriding the paper's defaults.
        progress: show a tqdm bar with the loss and the ETA.
        stop_after: stop (without finishing) after this many steps of this call — for tests of resume.
        on_step: callback(step, info) after each step (on every rank; ``info`` is the global batch's).
        amp: mixed precision for the baseline (``lf``) only: True/"auto" (bf16; fp16 + GradScaler on GPUs
            without bf16), "bf16" or "fp16" (:func:`resolve_amp`); BML/DML refuse it (their second-order
            meta-gradients stay fp32, docs/decisions.md). In ``config.json`` only when on.
        augment: ``{"jitter": j, "flip": p}`` (:func:`metacomp_lite.method.augment.augment_triplets`; Ma's 0.1 / 0.5):
            colour jitter and horizontal flip of each triplet, drawn from (seed, step) so resume stays exact;
            every method sees the same augmentation of the same batch. None: off. In ``config.json`` only when on.

    Distributed: launched by torchrun with ``WORLD_SIZE > 1`` (or called inside an initialised process group),
    the ranks split each global batch of ``batch_size`` (which must be >= the world size) and produce the
    single-process update (module docstring); rank 0 alone writes the run folder; every rank resumes from the
    same checkpoint. ``device="auto"`` is ``cuda:LOCAL_RANK`` (nccl) or the CPU (gloo).
    Returns:
        ``Path(out_dir)``; ``out_dir/model.safetensors`` holds the final weights once ``final.json`` exists.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if inner_rule not in INNER_RULES:
        raise ValueError(f"inner_rule must be one of {INNER_RULES}, got {inner_rule!r}")
    if method == "dml" and not model_config.get("use_coarse", True):
        raise ValueError("DML adapts CoarseNet in its first inner step; it needs use_coarse=True")
    out = Path(out_dir)
    dist_on = distributed.init_from_env(device)
    world, rank = distributed.world_size(), distributed.rank()
    main = rank == 0
    dev = resolve_device(device)
    amp_dtype = resolve_amp(amp, dev)
    if amp_dtype is not None and method != "lf":
        raise ValueError(f"amp is for the baseline only: {method} back-propagates through its inner SGD step "
                         "(second-order meta-gradients), which stays fp32 (docs/decisions.md)")
    lo, hi = distributed.shard_bounds(batch_size, rank=rank, world=world) if dist_on else (0, batch_size)
    config = _run_config(method=method, data=data, model_config=dict(model_config), steps=steps, epochs=epochs,
                         batch_size=batch_size, lr=lr, alpha=alpha, first_order=first_order, seed=seed,
                         ckpt_every=ckpt_every, init_from=str(init_from) if init_from else None,
                         loss_kwargs=dict(loss_kwargs or {}))
    if amp_dtype is not None:  # only when on, so that the configs (and hashes) of fp32 runs are unchanged
        config["amp"] = amp
    if inner_rule != "paper":  # likewise only when not the default (old run hashes unchanged)
        config["inner_rule"] = inner_rule
    if inner_rule == "adam":
        config["inner_floor"] = float(inner_floor)
    if init_continue:
        if not init_from:
            raise ValueError("init_continue continues a checkpoint: give init_from=<run>/checkpoints/step-N")
        config["init_continue"] = True
    if init_jitter:  # likewise only when on
        config["init_jitter"] = float(init_jitter)
    if lr_schedule not in LR_SCHEDULES:
        raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {lr_schedule!r}")
    if lr_schedule != "constant":  # likewise only when on
        config["lr_schedule"] = {"name": lr_schedule, "final": float(lr_final)}
    if augment:  # likewise only when on
        config["augment"] = {k: float(v) for k, v in sorted(dict(augment).items())}
    if keep_steps:
        config["keep_steps"] = sorted(int(k) for k in keep_steps)
    scales = _lr_scales(lr_scale)
    if any(v != 1.0 for v in scales.values()):  # likewise only when on
        config["lr_scale"] = scales
    if (out / "config.json").exists():
        check_same_run(out, config)
        if (out / "final.json").exists():
            return out

    seed_everything(seed)
    # the data is read before anything is written: a wrong kind, root or option leaves no run folder behind
    ds = load_training_data(data)
    per_epoch = len(ds) // batch_size
    if per_epoch == 0:
        raise ValueError(f"{data['root']}: {len(ds)} triplets cannot fill one batch of {batch_size}")
    out.mkdir(parents=True, exist_ok=True)
    if main:
        atomic.write_json(out / "config.json", config)
    model = build_model(**model_config).to(dev)
    if "lr_scale" in config:  # one Adam group per part, each at lr times its factor
        named = dict(model.named_parameters())
        parts = model.param_groups()
        optimizer = torch.optim.Adam([{"params": [named[n] for n in parts[g]], "lr": lr * scales[g], "scale": scales[g]}
                                      for g in parts if parts[g]], lr=lr, foreach=True)
    else:
        optimizer = torch.optim.Adam(model.parameters(), lr=lr, foreach=True)  # multi-tensor step: faster on CPU
    offset = 0
    if init_from and init_continue:  # the checkpoint's weights, Adam state and step: the run goes on from there
        offset = int(checkpoint.load_checkpoint(init_from, model=model, optimizer=optimizer, map_location=dev)["step"])
        for group in optimizer.param_groups:
            group["lr"] = lr * group.get("scale", 1.0)
    elif init_from:
        model.load_state_dict(checkpoint.load_weights(Path(init_from) / "model.safetensors", map_location=dev))
    if init_jitter:
        jitter_weights(model, init_jitter, seed=seed)
    model.train()
    total = offset + (steps if steps is not None else (epochs or 1) * per_epoch)
    # fp16 only: a GradScaler starting at 1 (the unscaled gradients are already near fp16's range; it halves
    # on overflow and grows after 2000 clean steps)
    scaler = torch.amp.GradScaler(dev.type, init_scale=1.0) if amp_dtype == torch.float16 else None

    start = offset
    st = checkpoint.resume_checkpoint(out, model=model, optimizer=optimizer, map_location=dev)
    if st is not None:  # the newest intact checkpoint (a broken newer one is named in a warning)
        start = st["step"]
        if scaler is not None and "scaler" in st:
            scaler.load_state_dict(st["scaler"])
    if main:
        truncate_losses(out / "losses.csv", start)

    has_bn = any(isinstance(m, torch.nn.modules.batchnorm._BatchNorm) for m in model.modules())
    dp: dict[str, Any] = {}
    if dist_on:
        distributed.broadcast_module(model)  # identical replicas whatever happened before (seeded init, resume)
        dp = {"grad_reduce": distributed.sum_gradients, "global_batch": batch_size}
        if has_bn:
            warnings.warn("norm='batch' with several ranks: BatchNorm normalises over each rank's slice, so the "
                          "update is not the single-process one (rank 0's running statistics are broadcast "
                          "after every step); the equivalence holds for norm='group'/'none'", stacklevel=2)
    if amp_dtype is not None:
        dp.update(amp=amp_dtype, scaler=scaler)

    step_fn = {"lf": _lf, "bml": _bml, "dml": _dml}[method]
    kw = dict(loss_kwargs or {})
    bar = _progress(total, start, method, enabled=progress and main)
    t0 = time.perf_counter()
    step = start
    stop = StopOnInterrupt(enabled=not dist_on)  # Ctrl-C: finish the step, checkpoint it, then stop
    try:
        while step < total:
            epoch, pos = divmod(step, per_epoch)
            order = epoch_order(len(ds), seed=seed, epoch=epoch)
            idx = order[pos * batch_size:(pos + 1) * batch_size][lo:hi]  # this rank's slice (all of it alone)
            batch = to_device(default_collate([ds[i] for i in idx]), dev)
            if augment:  # drawn for the global batch; this rank applies the draws of its slice [lo, hi)
                batch = augment_triplets(batch, seed=seed, step=step, first=lo, total=batch_size, **augment)
            if lr_schedule != "constant":
                for group in optimizer.param_groups:
                    group["lr"] = lr_at(step, total, lr, lr_schedule, lr_final) * group.get("scale", 1.0)
            info = step_fn(model, optimizer, batch, alpha=alpha, first_order=first_order, kw=kw,
                           inner_rule=inner_rule, inner_floor=inner_floor, **dp)
            if dist_on:
                info = distributed.sum_floats(info, device=dev)  # the ranks' shares -> the global batch's values
                if has_bn:
                    distributed.broadcast_module(model, buffers_only=True)
            step += 1
            if not math.isfinite(info["loss"]):
                raise FloatingPointError(f"{out}: non-finite training loss at step {step}: {info}")
            if main:
                append_loss(out / "losses.csv", {"step": step, "epoch": epoch, **info,
                                                 "seconds": round(time.perf_counter() - t0, 4)})
            if on_step is not None:
                on_step(step, info)
            bar.update(1)
            bar.set_postfix(loss=f"{info['loss']:.4g}")
            interrupted = stop.requested and step < total
            if main and (step % ckpt_every == 0 or step == total or step in keep_steps or interrupted):
                state = {"epoch": epoch, **({"scaler": scaler.state_dict()} if scaler is not None else {})}
                checkpoint.save_checkpoint(out, step=step, model=model, optimizer=optimizer, state=state,
                                           keep_steps=tuple(keep_steps))
            if interrupted:
                raise TrainingInterrupted(out, step, total)
            if stop_after is not None and step - start >= stop_after and step < total:
                distributed.barrier()  # every rank returns once rank 0's checkpoint is on disk
                return out
    finally:
        stop.restore()
        bar.close()
    if dist_on:
        distributed.check_replicas(model)
    if main:
        checkpoint.save_weights(out / "model.safetensors", model.state_dict())
        atomic.write_json(out / "final.json", {"steps": total, "seconds": round(time.perf_counter() - t0, 3),
                                               "device": str(dev), "world_size": world})
    distributed.barrier()  # no rank returns before the final weights exist
    return out


def _lf(model, optimizer, batch, *, alpha, first_order, kw, inner_rule="paper",  # noqa: ARG001 - uniform
        inner_floor=DEF.INNER_FLOOR, **dp):
    return baseline_step(model, optimizer, batch, **dp, **split_loss_kwargs(kw)[0])


def _bml(model, optimizer, batch, *, alpha, first_order, kw, inner_rule="paper", inner_floor=DEF.INNER_FLOOR,
         grad_reduce=None, global_batch=None):  # noqa: ARG001
    return bml_step(model, optimizer, batch, alpha=alpha, first_order=first_order, grad_reduce=grad_reduce,
                    inner_rule=inner_rule, inner_floor=inner_floor,
                    lam=split_loss_kwargs(kw)[2], loss_kwargs={k: v for k, v in kw.items() if k != "lam"})


def _dml(model, optimizer, batch, *, alpha, first_order, kw, inner_rule="paper", inner_floor=DEF.INNER_FLOOR,
         grad_reduce=None, global_batch=None):  # noqa: ARG001
    return dml_step(model, optimizer, batch, alpha=alpha, first_order=first_order, grad_reduce=grad_reduce,
                    inner_rule=inner_rule, inner_floor=inner_floor,
                    loss_kwargs={k: v for k, v in kw.items() if k != "lam"})


def _progress(total: int, start: int, method: str, *, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=start, desc=f"train {method}", disable=not enabled, leave=False,
                dynamic_ncols=True)
