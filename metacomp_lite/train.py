"""Training: the L_f baseline, BML and DML meta-training, with atomic checkpoints and exact resume.

``train(method=..., data=..., out_dir=..., ...)`` is a plain function with keyword arguments; notebooks call
it directly and ``metacomp train`` maps its flags onto it. A run folder is self-describing (see
:mod:`metacomp_lite.checkpoint`): ``config.json`` holds the resolved configuration, ``losses.csv`` the loss
curve, ``model.safetensors`` the final weights.

Determinism and resume: the order of the training triplets is a permutation drawn from
``(seed, epoch)`` alone, and no other randomness enters a step (no dropout, no augmentation), so a run
resumed from its last checkpoint after ``kill -9`` ends, on CPU, with weights bit-identical to an
uninterrupted run.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from pathlib import Path
from typing import Any, Callable

import torch
from torch.utils.data import default_collate

from . import atomic, checkpoint
from . import defaults as DEF
from .data import TripletDataset, load_sequences, pair_t
from .losses import loss_f
from .meta import bml_step, dml_step
from .model import build_model
from .utils import resolve_device, seed_everything, to_device

METHODS = ("lf", "bml", "dml")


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


def baseline_step(model: torch.nn.Module, optimizer: torch.optim.Optimizer, batch: dict[str, Any],
                  **loss_kwargs: Any) -> dict[str, float]:
    """One step of the self-supervised baseline: Adam on L_f(theta; D_t) (batch mean)."""
    optimizer.zero_grad(set_to_none=True)
    D = pair_t(batch)
    loss, terms = loss_f(model(D), D, return_terms=True, **loss_kwargs)
    loss.backward()
    optimizer.step()
    return {"loss": float(loss.detach()), **{k: float(v) for k, v in terms.items()}}


def _run_config(**kw: Any) -> dict[str, Any]:
    cfg = dict(kw)
    cfg["data"] = {"kind": kw["data"]["kind"], "root": str(kw["data"]["root"]),
                   "options": dict(kw["data"].get("options") or {})}
    return cfg


def train(*, method: str, data: dict[str, Any], out_dir: str | os.PathLike, model_config: dict[str, Any],
          steps: int | None = None, epochs: int | None = None, batch_size: int = 4,
          lr: float = DEF.BASELINE_LR, alpha: float = DEF.META_ALPHA, first_order: bool = False,
          seed: int = 0, device: str = "auto", ckpt_every: int = 50, init_from: str | None = None,
          loss_kwargs: dict[str, Any] | None = None, progress: bool = True,
          stop_after: int | None = None, on_step: Callable[[int, dict[str, float]], None] | None = None
          ) -> Path:
    """Train one model and return its run folder.

    Args:
        method: ``"lf"`` (baseline, Adam on L_f), ``"bml"`` (Algorithm 1) or ``"dml"`` (Algorithm 2).
        data: ``{"kind": "vkitti2"|"kitti"|"void", "root": path, "options": {...load_sequences options}}``.
        out_dir: the run folder (created; a finished run with the same config is returned as it is, an
            unfinished one is resumed from its last checkpoint, a different run there is an error).
        model_config: :func:`metacomp_lite.model.build_model` keywords (``use_coarse`` among them).
        steps / epochs: length of training (steps wins when both are given; an epoch = all triplets once).
        batch_size: triplets per step.
        lr: Adam learning rate (baseline: the paper's 1e-4; meta: the outer rate beta).
        alpha: inner SGD rate of BML/DML (paper 1e-7; ignored by ``lf``).
        first_order: FOMAML instead of second-order MAML (BML/DML).
        seed: seeds the initial weights and the data order.
        device: ``"auto"`` (CUDA when present), ``"cpu"`` or ``"cuda[:i]"``.
        ckpt_every: write a checkpoint every this many steps (and at the end).
        init_from: a finished run folder whose final weights initialise this run (e.g. meta-training
            warm-started from the baseline); its path and config hash are recorded.
        loss_kwargs: loss weights (w_sd, w_ph, w_sm, w_csd, w_cph, lam) overriding the paper's defaults.
        progress: show a tqdm bar with the loss and the ETA.
        stop_after: stop (without finishing) after this many steps of this call — for tests of resume.
        on_step: callback(step, info) after each step.
    Returns:
        ``Path(out_dir)``; ``out_dir/model.safetensors`` holds the final weights once ``final.json`` exists.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method == "dml" and not model_config.get("use_coarse", True):
        raise ValueError("DML adapts CoarseNet in its first inner step; it needs use_coarse=True")
    out = Path(out_dir)
    dev = resolve_device(device)
    config = _run_config(method=method, data=data, model_config=dict(model_config), steps=steps, epochs=epochs,
                         batch_size=batch_size, lr=lr, alpha=alpha, first_order=first_order, seed=seed,
                         ckpt_every=ckpt_every, init_from=str(init_from) if init_from else None,
                         loss_kwargs=dict(loss_kwargs or {}))
    if (out / "config.json").exists():
        old = atomic.read_json(out / "config.json")
        if _comparable(old) != _comparable(config):
            raise ValueError(f"{out}: holds a different run (config.json differs); choose another out_dir")
        if (out / "final.json").exists():
            return out
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_json(out / "config.json", config)

    seed_everything(seed)
    ds = load_training_data(data)
    per_epoch = len(ds) // batch_size
    if per_epoch == 0:
        raise ValueError(f"{data['root']}: {len(ds)} triplets cannot fill one batch of {batch_size}")
    total = steps if steps is not None else (epochs or 1) * per_epoch
    model = build_model(**model_config).to(dev)
    if init_from:
        model.load_state_dict(checkpoint.load_weights(Path(init_from) / "model.safetensors", map_location=dev))
    model.train()
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)

    start = 0
    ckpt = checkpoint.latest_checkpoint(out)
    if ckpt is not None:
        start = checkpoint.load_checkpoint(ckpt, model=model, optimizer=optimizer, map_location=dev)["step"]
    _truncate_losses(out / "losses.csv", start)

    step_fn = {"lf": _lf, "bml": _bml, "dml": _dml}[method]
    kw = dict(loss_kwargs or {})
    bar = _progress(total, start, method, enabled=progress)
    t0 = time.perf_counter()
    step = start
    try:
        while step < total:
            epoch, pos = divmod(step, per_epoch)
            order = epoch_order(len(ds), seed=seed, epoch=epoch)
            idx = order[pos * batch_size:(pos + 1) * batch_size]
            batch = to_device(default_collate([ds[i] for i in idx]), dev)
            info = step_fn(model, optimizer, batch, alpha=alpha, first_order=first_order, kw=kw)
            step += 1
            if not math.isfinite(info["loss"]):
                raise FloatingPointError(f"{out}: non-finite training loss at step {step}: {info}")
            _append_loss(out / "losses.csv", {"step": step, "epoch": epoch, **info,
                                              "seconds": round(time.perf_counter() - t0, 4)})
            if on_step is not None:
                on_step(step, info)
            bar.update(1)
            bar.set_postfix(loss=f"{info['loss']:.4g}")
            if step % ckpt_every == 0 or step == total:
                checkpoint.save_checkpoint(out, step=step, model=model, optimizer=optimizer,
                                           state={"epoch": epoch})
            if stop_after is not None and step - start >= stop_after and step < total:
                return out
    finally:
        bar.close()
    checkpoint.save_weights(out / "model.safetensors", model.state_dict())
    atomic.write_json(out / "final.json", {"steps": total, "seconds": round(time.perf_counter() - t0, 3),
                                           "device": str(dev)})
    return out


def _lf(model, optimizer, batch, *, alpha, first_order, kw):  # noqa: ARG001 - uniform step signature
    return baseline_step(model, optimizer, batch, **{k: v for k, v in kw.items() if k in ("w_sd", "w_ph", "w_sm")})


def _bml(model, optimizer, batch, *, alpha, first_order, kw):
    return bml_step(model, optimizer, batch, alpha=alpha, first_order=first_order,
                    lam=kw.get("lam", DEF.LAMBDA_C), loss_kwargs={k: v for k, v in kw.items() if k != "lam"})


def _dml(model, optimizer, batch, *, alpha, first_order, kw):
    return dml_step(model, optimizer, batch, alpha=alpha, first_order=first_order,
                    loss_kwargs={k: v for k, v in kw.items() if k != "lam"})


def _comparable(cfg: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in cfg.items() if k not in ("ckpt_every",)}


def _progress(total: int, start: int, method: str, *, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=start, desc=f"train {method}", disable=not enabled, leave=False,
                dynamic_ncols=True)




def _append_loss(path: Path, row: dict[str, Any]) -> None:
    new = not path.exists()
    fields = list(row)
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerow(row)


def _truncate_losses(path: Path, step: int) -> None:
    """Drop loss rows beyond ``step`` (written after the checkpoint a resumed run restarts from)."""
    if not path.exists():
        return
    rows = list(csv.DictReader(open(path, newline="")))
    if not rows:
        return
    keep = [r for r in rows if int(r["step"]) <= step]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(keep)
    atomic.write_text(path, buf.getvalue())


def load_trained(run_dir: str | os.PathLike, *, device: str = "auto") -> torch.nn.Module:
    """The final model of a finished run folder, in eval mode on ``device`` (``map_location`` honoured)."""
    run = Path(run_dir)
    if not (run / "final.json").exists():
        raise FileNotFoundError(f"{run}: not a finished training run (no final.json); train it first")
    cfg = atomic.read_json(run / "config.json")
    dev = resolve_device(device)
    model = build_model(**cfg["model_config"]).to(dev)
    model.load_state_dict(checkpoint.load_weights(run / "model.safetensors", map_location=dev), strict=True)
    return model.eval()
