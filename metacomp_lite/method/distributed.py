"""Data-parallel training and evaluation with ``torchrun`` and ``torch.distributed`` (docs/distributed.md).

Nothing here launches processes: ``torchrun`` (or ``srun torchrun`` on SLURM) starts one process per device
and sets ``RANK``, ``LOCAL_RANK``, ``WORLD_SIZE``, ``MASTER_ADDR`` and ``MASTER_PORT``; :func:`init_from_env`
then joins the default process group (``nccl`` on CUDA, ``gloo`` on CPU). A process group the caller
initialised is used as it is.

The pieces the training loop and the evaluation tool use:

- :func:`shard_bounds`: which contiguous slice of a global batch a rank takes;
- :func:`sum_gradients` (on :func:`all_reduce_sum`): the sum over the ranks of a list of gradients in one
  collective, **differentiable** (its backward is again a sum over the ranks), so an inner SGD step on a split
  batch equals the one on the whole batch and the second-order outer gradient flows through it; it is the
  ``grad_reduce`` of :mod:`metacomp_lite.method.meta` and :func:`metacomp_lite.method.train.baseline_step`;
- :func:`sum_floats`: logged values of the ranks' shares -> the global batch's;
- :func:`broadcast_module`, :func:`check_replicas`: identical model replicas;
- :func:`assign_videos`: a deterministic split of the evaluation videos over the ranks.

Why the sums are exact (docs/decisions.md): every loss of a step is a sum over batch items
(the meta-losses) or a mean that is written as a sum divided by the *global* batch size (the baseline), so
the loss of the global batch is the sum over the ranks of the rank losses. The inner gradient is linear in
that sum, hence it is the all-reduced (summed) rank gradient; and the adjoint of "every rank receives the
sum" is "every rank receives the sum of the incoming gradients", so after the outer backward the sum over
the ranks of the parameter gradients is the single-process gradient.
"""

from __future__ import annotations

import datetime
import os
from typing import Any, Sequence

import torch
import torch.distributed as dist

from .utils import resolve_device

__all__ = ["is_initialized", "is_active", "world_size", "rank", "is_main", "local_rank", "env_world_size",
           "init_from_env", "cleanup", "barrier", "shard_bounds", "all_reduce_sum", "sum_gradients", "sum_floats",
           "broadcast_module", "check_replicas", "ReplicaMismatchWarning", "assign_videos", "all_gather_object"]

_OWNED = False  # whether this module initialised the default process group (then cleanup() destroys it)


def is_initialized() -> bool:
    """True when a default process group exists (of any size)."""
    return dist.is_available() and dist.is_initialized()


def is_active() -> bool:
    """True when a default process group with more than one rank is initialised."""
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def world_size() -> int:
    """Ranks of the default process group (1 without one)."""
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def rank() -> int:
    """This process's rank in the default process group (0 without one)."""
    return dist.get_rank() if dist.is_available() and dist.is_initialized() else 0


def is_main() -> bool:
    """Rank 0 (or a single process): the one that writes files and prints."""
    return rank() == 0


def local_rank() -> int:
    """``LOCAL_RANK`` set by torchrun (0 outside torchrun)."""
    return int(os.environ.get("LOCAL_RANK", "0"))


def env_world_size() -> int:
    """``WORLD_SIZE`` set by torchrun (1 outside torchrun)."""
    return int(os.environ.get("WORLD_SIZE", "1"))


def init_from_env(device: str | torch.device = "auto", *, timeout_s: float = 1800.0) -> bool:
    """Join the default process group when launched by torchrun with ``WORLD_SIZE > 1``.

    A group that is already initialised (by the caller) is used as it is. The backend is ``nccl`` when the
    resolved device is CUDA (the process's GPU is ``cuda:LOCAL_RANK``, made current) and ``gloo`` otherwise.

    Returns:
        True when this process is now part of a process group with more than one rank.
    """
    global _OWNED
    if dist.is_available() and dist.is_initialized():
        return dist.get_world_size() > 1
    if env_world_size() <= 1:
        return False
    if not dist.is_available():
        raise RuntimeError("WORLD_SIZE > 1 but this torch build has no torch.distributed")
    dev = resolve_device(device)
    kwargs: dict[str, Any] = {"timeout": datetime.timedelta(seconds=timeout_s)}
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
        kwargs["device_id"] = dev
        backend = "nccl"
    else:
        backend = "gloo"
    dist.init_process_group(backend=backend, **kwargs)
    _OWNED = True
    return dist.get_world_size() > 1


def cleanup() -> None:
    """Destroy the default process group if :func:`init_from_env` created it (a no-op otherwise)."""
    global _OWNED
    if _OWNED and dist.is_initialized():
        dist.destroy_process_group()
    _OWNED = False


def barrier() -> None:
    """Wait for every rank (a no-op without a process group)."""
    if is_active():
        dist.barrier()


def shard_bounds(n: int, *, rank: int, world: int) -> tuple[int, int]:
    """The contiguous slice ``[lo, hi)`` of a global batch of ``n`` items that ``rank`` takes.

    Rank r takes items ``r*n//world`` to ``(r+1)*n//world``: concatenating the slices of ranks 0..world-1
    gives the global batch in its order; the sizes differ by at most one.
    """
    if n < world:
        raise ValueError(f"a global batch of {n} items cannot be split over {world} ranks (batch_size >= world)")
    return rank * n // world, (rank + 1) * n // world


class _AllReduceSum(torch.autograd.Function):
    """y = sum over ranks of x, on every rank; backward: the same sum of the incoming gradients."""

    @staticmethod
    def forward(ctx, tensor: torch.Tensor) -> torch.Tensor:  # noqa: ARG004 - autograd signature
        out = tensor.detach().clone(memory_format=torch.contiguous_format)
        dist.all_reduce(out, op=dist.ReduceOp.SUM)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:  # noqa: ARG004
        return _AllReduceSum.apply(grad)


def all_reduce_sum(tensors: Sequence[torch.Tensor]) -> list[torch.Tensor]:
    """The sum over the ranks of each tensor, on every rank, in one collective, differentiable.

    The tensors are flattened into one buffer (one dtype and device); the backward of the result is again a
    sum over the ranks, so the outer gradient of a second-order meta-step flows through it. Without a process
    group the input is returned unchanged.
    """
    tensors = list(tensors)
    if not is_active() or not tensors:
        return tensors
    ref = tensors[0]
    for t in tensors:
        if t.dtype != ref.dtype or t.device != ref.device:
            raise ValueError(f"all_reduce_sum: mixed dtypes/devices ({t.dtype}/{t.device} vs {ref.dtype}/{ref.device})")
    total = _AllReduceSum.apply(torch.cat([t.reshape(-1) for t in tensors]))
    out, offset = [], 0
    for t in tensors:
        out.append(total[offset:offset + t.numel()].view(t.shape))
        offset += t.numel()
    return out


def sum_gradients(grads: Sequence[torch.Tensor | None], like: Sequence[torch.Tensor]) -> list[torch.Tensor | None]:
    """The sum over the ranks of gradients aligned with ``like`` (their parameters), differentiable.

    This is the ``grad_reduce`` of :mod:`metacomp_lite.method.meta` and of the baseline step. A ``None`` gradient
    counts as zero and comes back ``None`` only where no rank had one (a presence flag per entry travels in the
    same single collective), so the ranks always agree on which parameters an SGD or Adam step touches.
    Without a process group the gradients are returned unchanged.
    """
    grads = list(grads)
    if len(grads) != len(like):
        raise ValueError(f"sum_gradients: {len(grads)} gradients for {len(like)} parameters")
    if not is_active() or not grads:
        return grads
    ref = next((g for g in grads if g is not None), like[0])
    filled = [g if g is not None else torch.zeros(p.shape, dtype=ref.dtype, device=ref.device)
              for g, p in zip(grads, like)]
    present = torch.tensor([0.0 if g is None else 1.0 for g in grads], dtype=ref.dtype, device=ref.device)
    summed = all_reduce_sum([*filled, present])
    flags = summed[-1].detach().tolist()
    return [s if f > 0 else None for s, f in zip(summed[:-1], flags)]


class ReplicaMismatchWarning(RuntimeWarning):
    """The ranks' copies of a model differ (they should be bit-identical after every data-parallel step)."""


def check_replicas(module: torch.nn.Module) -> bool:
    """Compare a float64 digest (sum and sum of squares per tensor) of every rank's parameters and buffers.

    Returns True when all ranks agree; otherwise warns :class:`ReplicaMismatchWarning` and returns False.
    """
    if not is_active():
        return True
    with torch.no_grad():
        tensors = [*module.parameters(), *module.buffers()]
        digest = torch.stack([torch.stack([t.double().sum(), t.double().square().sum()]) for t in tensors]
                             ).reshape(-1) if tensors else torch.zeros(1, dtype=torch.float64)
    lo, hi = digest.clone(), digest.clone()
    dist.all_reduce(lo, op=dist.ReduceOp.MIN)
    dist.all_reduce(hi, op=dist.ReduceOp.MAX)
    if torch.equal(lo, hi):
        return True
    import warnings

    warnings.warn(f"rank {rank()}: the model replicas differ across ranks (max digest gap "
                  f"{float((hi - lo).abs().max()):.3g})", ReplicaMismatchWarning, stacklevel=2)
    return False


def broadcast_module(module: torch.nn.Module, *, buffers_only: bool = False, src: int = 0) -> None:
    """Copy rank ``src``'s parameters (unless ``buffers_only``) and buffers into every rank's ``module``."""
    if not is_active():
        return
    with torch.no_grad():
        tensors = [] if buffers_only else [p.data for p in module.parameters()]
        tensors += [b for b in module.buffers()]
        for t in tensors:
            dist.broadcast(t, src=src)


def assign_videos(lengths: Sequence[int], world: int) -> list[list[int]]:
    """Split videos over ``world`` ranks, balancing frames: longest first to the least loaded rank.

    Deterministic (ties: lower video index, lower rank). Returns, per rank, the video indices in input order.
    """
    load = [0] * world
    out: list[list[int]] = [[] for _ in range(world)]
    for i in sorted(range(len(lengths)), key=lambda j: (-int(lengths[j]), j)):
        r = min(range(world), key=lambda k: (load[k], k))
        out[r].append(i)
        load[r] += int(lengths[i])
    return [sorted(v) for v in out]


def all_gather_object(obj: Any) -> list[Any]:
    """Every rank's ``obj`` (picklable), in rank order; ``[obj]`` without a process group."""
    if not is_active():
        return [obj]
    gathered: list[Any] = [None] * dist.get_world_size()
    dist.all_gather_object(gathered, obj)
    return gathered


def sum_floats(values: dict[str, float], device: torch.device | str = "cpu") -> dict[str, float]:
    """Sum a dict of floats over the ranks (same keys on every rank; float64 on the wire)."""
    if not is_active() or not values:
        return dict(values)
    keys = list(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return {k: float(v) for k, v in zip(keys, t.tolist())}
