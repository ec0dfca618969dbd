"""torchrun worker of tests/test_distributed.py: runs a JSON plan on every rank (not a test module itself).

    python -m torch.distributed.run --nproc_per_node 2 --master_port PORT tests/distributed_worker.py PLAN.json

PLAN.json keys, each optional, run in this order:

- ``steps64``: float64 step-level check: ``{"data", "model_config", "batch_size", "steps", "lr", "alpha",
  "methods", "out"}``; every rank runs :func:`float64_steps` on its slice of each global batch and writes its
  weights and last gradients to ``out/<method>-rank<r>.safetensors``;
- ``train``: a list of :func:`metacomp_lite.method.train.train` keyword dicts (``stop_after`` included: a later entry
  with the same ``out_dir`` resumes it);
- ``evaluate``: a list of ``{"run", "data": {kind, root, options}, "mode", "out_dir", ...}`` run with
  ``evaluate(..., distributed=True)``;
- ``cli``: a list of ``{"argv": [...], "stdout": PREFIX}``: ``metacomp_lite.cli.main(argv)`` with this rank's
  stdout captured in ``PREFIX.rank<r>.txt`` (last: the CLI destroys the process group it finds it owns).

Every path comes from the test (its tmp dirs, the rendered smoke worlds). Replica mismatches are errors.
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import warnings
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import default_collate

from metacomp_lite.method import distributed
from metacomp_lite.method.checkpoint import save_weights
from metacomp_lite.method.meta import bml_step, dml_step
from metacomp_lite.method.model import build_model
from metacomp_lite.method.train import baseline_step, load_training_data


def float64_steps(method: str, spec: dict[str, Any], *, lo: int, hi: int,
                  grad_reduce=None) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """``spec["steps"]`` Adam steps of ``method`` in float64 on items ``[lo, hi)`` of each global batch.

    Global batch s = triplets ``s*B .. (s+1)*B - 1`` of the training data (B = ``spec["batch_size"]``). Returns
    (weights, gradients of the last step) by parameter name. With ``grad_reduce=None`` and the whole batch
    this is the single-process reference.
    """
    ds = load_training_data(spec["data"])
    B = int(spec["batch_size"])
    torch.manual_seed(0)
    model = build_model(**spec["model_config"]).double().train()
    opt = torch.optim.Adam(model.parameters(), lr=spec["lr"])
    for s in range(int(spec["steps"])):
        items = [ds[i] for i in range(s * B, (s + 1) * B)][lo:hi]
        batch = {k: (v.double() if torch.is_tensor(v) and v.is_floating_point() else v)
                 for k, v in default_collate(items).items()}
        if method == "lf":
            baseline_step(model, opt, batch, grad_reduce=grad_reduce, global_batch=B if grad_reduce else None)
        elif method == "bml":
            bml_step(model, opt, batch, alpha=spec["alpha"], grad_reduce=grad_reduce)
        else:
            dml_step(model, opt, batch, alpha=spec["alpha"], grad_reduce=grad_reduce)
    weights = {n: p.detach().clone() for n, p in model.named_parameters()}
    grads = {n: p.grad.detach().clone() for n, p in model.named_parameters() if p.grad is not None}
    return weights, grads


def main(plan_path: str) -> int:
    warnings.simplefilter("error", distributed.ReplicaMismatchWarning)
    plan = json.loads(Path(plan_path).read_text())
    torch.set_num_threads(int(plan.get("threads", 1)))
    assert distributed.init_from_env("cpu"), "expected to be started by torchrun with WORLD_SIZE > 1"
    rank, world = distributed.rank(), distributed.world_size()

    spec = plan.get("steps64")
    if spec:
        lo, hi = distributed.shard_bounds(int(spec["batch_size"]), rank=rank, world=world)
        for method in spec["methods"]:
            w, g = float64_steps(method, spec, lo=lo, hi=hi, grad_reduce=distributed.sum_gradients)
            save_weights(Path(spec["out"]) / f"{method}-rank{rank}.safetensors",
                         {**{f"w.{k}": v for k, v in w.items()}, **{f"g.{k}": v for k, v in g.items()}})

    for kw in plan.get("train", []):
        from metacomp_lite.method.train import train

        train(**kw)

    for ev in plan.get("evaluate", []):
        from metacomp_lite.method.data import load_sequences
        from metacomp_lite.method.online import evaluate
        from metacomp_lite.method.train import load_trained

        ev = dict(ev)
        data = ev.pop("data")
        model = load_trained(ev.pop("run"), device="cpu")
        seqs = load_sequences(data["kind"], data["root"], **data.get("options", {}))
        evaluate(model, seqs, distributed=True, device="cpu", **ev)

    for call in plan.get("cli", []):
        from metacomp_lite import cli

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = cli.main(call["argv"])
        Path(f"{call['stdout']}.rank{rank}.txt").write_text(buf.getvalue())
        if rc != 0:
            return rc

    distributed.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
