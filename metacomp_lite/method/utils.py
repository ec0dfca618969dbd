"""Small shared helpers: device choice, seeding, config hashing."""

from __future__ import annotations

import hashlib
import json
import os
import random
from typing import Any

import numpy as np
import torch


def resolve_device(device: str | torch.device = "auto") -> torch.device:
    """``"auto"`` -> CUDA when available, else CPU; any other value is passed to ``torch.device``.

    Under torchrun (``LOCAL_RANK`` set), ``"auto"`` and ``"cuda"`` without an index mean this process's GPU,
    ``cuda:LOCAL_RANK``.

    Raises ``ValueError`` when CUDA is asked for explicitly but is not available.
    """
    if isinstance(device, torch.device):
        return device
    if device == "auto":
        return _local_cuda() if torch.cuda.is_available() else torch.device("cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} requested but CUDA is not available; use --device auto or cpu")
    if dev.type == "cuda" and dev.index is None:
        return _local_cuda()
    return dev


def _local_cuda() -> torch.device:
    """``cuda:LOCAL_RANK`` under torchrun, plain ``cuda`` (the current GPU) otherwise."""
    if "LOCAL_RANK" not in os.environ:
        return torch.device("cuda")
    index = int(os.environ["LOCAL_RANK"])
    if index >= torch.cuda.device_count():
        raise ValueError(f"LOCAL_RANK={index} but only {torch.cuda.device_count()} CUDA devices are visible; "
                         "start torchrun with --nproc_per_node <= the number of GPUs")
    return torch.device("cuda", index)


def seed_everything(seed: int, *, deterministic: bool = True) -> None:
    """Seed Python, NumPy and torch; with ``deterministic`` ask torch for deterministic kernels.

    On CPU, runs with the same seed are bit-identical. On CUDA, ``CUBLAS_WORKSPACE_CONFIG`` is set so that
    ``torch.use_deterministic_algorithms`` can be honoured; a few CUDA kernels (e.g. the backward of
    ``grid_sample``) have no deterministic implementation and only warn (``warn_only=True``).
    """
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)
    if deterministic:
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True, warn_only=True)
        # deterministic mode also fills every new tensor with NaN (~1800 fills per training step, ~10 % of a
        # quick-profile step in benchmarks/bench_throughput.py); every tensor we allocate is written before it is
        # read, so results are bit-identical without the fill
        torch.utils.deterministic.fill_uninitialized_memory = False
        torch.backends.cudnn.benchmark = False
        torch.backends.cudnn.deterministic = True


def config_hash(config: Any, *, length: int = 12) -> str:
    """A short, stable hash of a JSON-able configuration (keys sorted), used to key runs and results."""
    blob = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()[:length]


def to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    """Move every tensor value of a (flat) batch dict to ``device``; other values are left as they are."""
    return {k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()}
