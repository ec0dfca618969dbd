"""A training run's folder: which configuration it holds, its loss log, its final model, and how it is interrupted.

The folder itself is described in :mod:`metacomp_lite.method.checkpoint`. Here: :func:`config_differences` /
:func:`check_same_run` (is ``config.json`` the run asked for, with roots compared resolved), :func:`refuse_pickles`,
``losses.csv`` (:func:`append_loss`, :func:`truncate_losses` for a resumed run), :func:`load_trained`, and Ctrl-C
(:class:`StopOnInterrupt`, :class:`TrainingInterrupted`). :func:`metacomp_lite.method.train.train` uses all of them.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any

import torch

from . import atomic, checkpoint
from .model import build_model
from .utils import resolve_device

__all__ = ["config_differences", "check_same_run", "refuse_pickles", "append_loss", "truncate_losses",
           "load_trained", "StopOnInterrupt", "TrainingInterrupted"]

#: Keys of config.json that do not change the result (never compared) and keys that hold paths (compared resolved).
_NOT_COMPARED = ("ckpt_every", "keep_steps")
_PATH_KEYS = ("data.root", "init_from")


def _flat(obj: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(obj, dict) and obj:
        out: dict[str, Any] = {}
        for k, v in obj.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: obj}


def _same_path(a: Any, b: Any) -> bool:
    if not (isinstance(a, str) and isinstance(b, str)):
        return False
    return a == b or os.path.realpath(os.path.expanduser(a)) == os.path.realpath(os.path.expanduser(b))


def config_differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """The keys (dotted, e.g. ``data.options.split``) in which two run configurations differ, each with both values.

    Keys that do not change the result (``ckpt_every``, ``keep_steps``) are ignored; roots and ``init_from`` are
    compared resolved (a trailing slash, a relative or a symlinked spelling of the same folder is the same run);
    tuples and lists are the same (the JSON round trip).
    """
    import json  # noqa: PLC0415

    a = _flat({k: v for k, v in json.loads(json.dumps(old, default=str)).items() if k not in _NOT_COMPARED})
    b = _flat({k: v for k, v in json.loads(json.dumps(new, default=str)).items() if k not in _NOT_COMPARED})
    missing = object()
    diffs = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key, missing), b.get(key, missing)
        if x == y or (key in _PATH_KEYS and _same_path(x, y)):
            continue
        show = lambda v: "(absent)" if v is missing else repr(v)  # noqa: E731
        diffs.append(f"{key}: {show(x)} in config.json, {show(y)} now")
    return diffs


def check_same_run(out: Path, config: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming the differing keys when ``out/config.json`` holds another run than ``config``."""
    diffs = config_differences(atomic.read_json(out / "config.json"), config)
    if diffs:
        raise ValueError(f"{out}: holds a different run (config.json differs in {len(diffs)} key(s): "
                         f"{'; '.join(diffs)}); choose another out_dir, or delete the folder to start it again")


def refuse_pickles(folder: Path) -> None:
    found = checkpoint.pickle_files(folder)
    if found:
        raise ValueError(f"{found[0]}: a pickle checkpoint was found in {folder} and is refused (weights are read "
                         "from safetensors files only: pickle checkpoints can run arbitrary code); convert it to "
                         ".safetensors with a trusted tool, or choose another out_dir")


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`train`: the step in progress was finished and checkpointed; calling ``train`` again with
    the same arguments resumes there (bit-identically on CPU). ``step``: the steps done; ``run``: the folder."""

    def __init__(self, run: Path, step: int, total: int) -> None:
        super().__init__(f"{run}: interrupted at step {step} of {total}; checkpoint step-{step:07d} is written; "
                         "run the same command to resume")
        self.run, self.step, self.total = run, step, total


class StopOnInterrupt:
    """A SIGINT handler for the training loop: the first Ctrl-C asks the loop to stop after the current step (which
    is then checkpointed), a second one interrupts at once. Only in the main thread of a single process (under
    torchrun every rank would stop at another step)."""

    def __init__(self, *, enabled: bool) -> None:
        import signal  # noqa: PLC0415
        import threading  # noqa: PLC0415

        self.requested = False
        self._old = None
        if enabled and threading.current_thread() is threading.main_thread():
            try:
                self._old = signal.signal(signal.SIGINT, self._handle)
            except (ValueError, OSError):  # not allowed here (e.g. an embedded interpreter)
                self._old = None

    def _handle(self, signum, frame) -> None:  # noqa: ARG002
        if self.requested:  # the second Ctrl-C: stop now (the last checkpoint stays intact)
            self.restore()
            raise KeyboardInterrupt
        self.requested = True
        import sys  # noqa: PLC0415

        print("\ninterrupt: finishing the current step and writing its checkpoint (Ctrl-C again: stop at once)",
              file=sys.stderr, flush=True)

    def restore(self) -> None:
        if self._old is not None:
            import signal  # noqa: PLC0415

            signal.signal(signal.SIGINT, self._old)
            self._old = None


def append_loss(path: Path, row: dict[str, Any]) -> None:
    """Append one row to ``losses.csv`` (its header written first when the file is new)."""
    new = not path.exists()
    fields = list(row)
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerow(row)


def truncate_losses(path: Path, step: int) -> None:
    """Drop loss rows beyond ``step`` (written after the checkpoint a resumed run restarts from)."""
    if not path.exists():
        return
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    keep = [r for r in rows if None not in r.values() and str(r["step"]).isdigit() and int(r["step"]) <= step]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(keep)
    atomic.write_text(path, buf.getvalue())


def load_trained(run_dir: str | os.PathLike, *, device: str = "auto") -> torch.nn.Module:
    """The final model of a finished run folder, in eval mode on ``device`` (``map_location`` honoured)."""
    run = Path(run_dir)
    if not (run / "final.json").exists():
        if run.is_dir():
            refuse_pickles(run)
        raise FileNotFoundError(f"{run}: not a finished training run (no final.json); train it first")
    cfg = atomic.read_json(run / "config.json")
    dev = resolve_device(device)
    model = build_model(**cfg["model_config"]).to(dev)
    model.load_state_dict(checkpoint.load_weights(run / "model.safetensors", map_location=dev), strict=True)
    return model.eval()
