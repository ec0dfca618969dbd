"""Checkpoints: weights and optimizer tensors as safetensors, everything else as JSON, all written atomically.

Layout of a run folder (self-describing; ``config.json`` is the resolved configuration of the run)::

    RUN_DIR/
      config.json                 resolved configuration (method, model, data, optimisation, seed, profile)
      losses.csv                  one row per step: step, loss and its terms, seconds
      checkpoints/latest.json     {"step": N, "dir": "step-0000N"}: the newest complete checkpoint
      checkpoints/step-0000N/     model.safetensors, optimizer.safetensors, optimizer.json, state.json
      model.safetensors           the final weights (written last)
      final.json                  written after model.safetensors: the run is complete

A checkpoint folder is filled under a temporary name (``.step-N.tmp-*``) and renamed into place, and
``latest.json`` is replaced (atomically) only after the rename, so ``kill -9`` at any moment leaves the previous
checkpoint readable: a ``step-*`` folder under its final name is always complete. Temporaries left by a killed
writer are never read and are removed by the next :func:`save_checkpoint`. Nothing is ever unpickled: weights
load through ``safetensors`` only, configs through ``json``.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import warnings
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from . import atomic

PRODUCER = "metacomp-lite"
_PICKLE_SUFFIXES = {".pt", ".pth", ".ckpt", ".pkl", ".pickle", ".bin"}
_STEP_RE = re.compile(r"^step-(\d{7,})$")


def save_weights(path: str | os.PathLike, tensors: dict[str, torch.Tensor], *, kind: str = "model") -> None:
    """Atomically write ``tensors`` (name -> tensor) as safetensors, tagged as ours (metadata ``producer``)."""
    flat = {k: v.detach().to("cpu").contiguous() for k, v in tensors.items()}
    with atomic.atomic_path(path) as tmp:
        save_file(flat, str(tmp), metadata={"producer": PRODUCER, "kind": kind})


def load_weights(path: str | os.PathLike, *, map_location: str | torch.device = "cpu",
                 kind: str | None = "model") -> dict[str, torch.Tensor]:
    """Read a safetensors file written by :func:`save_weights`.

    Raises ``ValueError`` naming the file for a pickle checkpoint (``.pt``/``.pth``/...), a file that is not
    safetensors, or a safetensors file that metacomp-lite did not write (wrong ``producer``/``kind``).
    """
    path = Path(path)
    if path.suffix.lower() in _PICKLE_SUFFIXES:
        raise ValueError(f"{path}: refused: weights are read from safetensors files only (pickle checkpoints "
                         "can run arbitrary code); convert it to .safetensors first")
    if not path.is_file():
        beside = [path.with_suffix(sfx) for sfx in sorted(_PICKLE_SUFFIXES) if path.with_suffix(sfx).is_file()]
        if beside:
            raise ValueError(f"{beside[0]}: a pickle checkpoint was found where {path.name} was expected, and is "
                             "refused: weights are read from safetensors files only (pickle checkpoints can run "
                             "arbitrary code); convert it to .safetensors with a trusted tool")
        raise FileNotFoundError(f"{path}: expected a safetensors weights file, found nothing")
    try:
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as fh:
            meta = fh.metadata() or {}
    except (SafetensorError, OSError, ValueError) as err:
        raise ValueError(f"{path}: not a safetensors file ({err})") from None
    if meta.get("producer") != PRODUCER or (kind is not None and meta.get("kind") != kind):
        raise ValueError(f"{path}: refused: not a metacomp-lite {kind or ''} checkpoint "
                         f"(metadata {meta!r}, expected producer={PRODUCER!r}, kind={kind!r})")
    device = str(map_location) if not isinstance(map_location, str) else map_location
    return load_file(str(path), device=device)


def pickle_files(folder: str | os.PathLike) -> list[Path]:
    """The pickle checkpoint files (``.pt``, ``.pth``, ``.ckpt``, ...) directly in ``folder`` (never opened)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in _PICKLE_SUFFIXES)


def optimizer_to_files(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Split an optimizer ``state_dict`` into tensors (for safetensors) and a JSON-able rest."""
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for idx, state in sd["state"].items():
        for name, value in state.items():
            if torch.is_tensor(value):
                tensors[f"{idx}.{name}"] = value
            else:
                scalars.setdefault(str(idx), {})[name] = value
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def optimizer_from_files(tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> dict[str, Any]:
    """Rebuild an optimizer ``state_dict`` from :func:`optimizer_to_files`' two parts."""
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        idx, name = key.split(".", 1)
        state.setdefault(int(idx), {})[name] = value
    for idx, extra in meta.get("scalars", {}).items():
        state.setdefault(int(idx), {}).update(extra)
    return {"state": state, "param_groups": meta["param_groups"]}


def save_checkpoint(run_dir: str | os.PathLike, *, step: int, model: torch.nn.Module,
                    optimizer: torch.optim.Optimizer, state: dict[str, Any], keep: int = 2,
                    keep_steps: tuple[int, ...] = ()) -> Path:
    """Write checkpoint ``step`` of a run atomically and point ``checkpoints/latest.json`` at it.

    Order: fill ``.step-N.tmp-*``; move an existing ``step-N`` aside (a re-run of the same step); rename the
    temporary folder to ``step-N``; replace ``latest.json``; delete the old copy, checkpoints beyond ``keep`` and
    any temporaries of killed writers. A kill between any two steps leaves ``latest.json`` pointing at a complete
    folder, or (only in the instant a re-run step is swapped) at a missing one, which :func:`latest_checkpoint`
    resolves to the newest complete folder.

    Args:
        run_dir: the run folder.
        step: optimisation steps done so far.
        model: its ``state_dict`` (parameters and buffers) goes to ``model.safetensors``.
        optimizer: its state goes to ``optimizer.safetensors`` + ``optimizer.json``.
        state: JSON-able loop state (epoch, position in the epoch, ...), written to ``state.json``.
        keep: how many complete checkpoints to keep (older ones are deleted after the pointer moved).
        keep_steps: checkpoints of these steps are never deleted (e.g. the warm start of meta-training).
    Returns:
        The checkpoint folder.
    """
    ckpt_root = Path(run_dir) / "checkpoints"
    ckpt_root.mkdir(parents=True, exist_ok=True)
    name = f"step-{step:07d}"
    final = ckpt_root / name
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.tmp-", dir=ckpt_root))
    old: Path | None = None
    try:
        save_weights(tmp / "model.safetensors", model.state_dict())
        opt_tensors, opt_meta = optimizer_to_files(optimizer)
        save_weights(tmp / "optimizer.safetensors", opt_tensors, kind="optimizer")
        atomic.write_json(tmp / "optimizer.json", opt_meta)
        atomic.write_json(tmp / "state.json", {**state, "step": step})
        if final.exists():  # a re-run of the same step (e.g. after a resume): swap it, never delete it first
            old = Path(tempfile.mkdtemp(prefix=f".{name}.tmp-old-", dir=ckpt_root))
            os.replace(final, old / name)
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            if not final.exists() and (old / name).is_dir():
                os.replace(old / name, final)  # put the previous copy back
            shutil.rmtree(old, ignore_errors=True)
        raise
    atomic.fsync_dir(ckpt_root)
    atomic.write_json(ckpt_root / "latest.json", {"step": step, "dir": name})
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    done = _complete_folders(ckpt_root)
    kept = {f"step-{k:07d}" for k in keep_steps}
    for stale in [p for p in (done[:-keep] if keep > 0 else []) if p.name not in kept]:
        shutil.rmtree(stale, ignore_errors=True)
    atomic.clean_stray_temps(ckpt_root)  # left by a killed writer (one writer per run folder)
    return final


def _complete_folders(ckpt_root: Path) -> list[Path]:
    """The ``step-N`` folders (complete by construction), oldest first by step number."""
    found = [p for p in ckpt_root.iterdir() if p.is_dir() and _STEP_RE.match(p.name)]
    return sorted(found, key=lambda p: int(_STEP_RE.match(p.name).group(1)))


def latest_checkpoint(run_dir: str | os.PathLike) -> Path | None:
    """The newest complete checkpoint folder of a run, or None when there is none.

    Follows ``checkpoints/latest.json``. If the folder it names is missing (a kill in the instant a re-run step is
    swapped, or a folder deleted by hand), the newest ``step-*`` folder is used instead, with a warning;
    temporaries (``.step-*.tmp-*``) are never returned.

    Raises:
        ValueError: ``latest.json`` is not valid JSON or does not name a ``step-N`` folder (names the file).
    """
    ckpt_root = Path(run_dir) / "checkpoints"
    pointer = ckpt_root / "latest.json"
    if not pointer.is_file():
        return None
    info = atomic.read_json(pointer)
    name = info.get("dir") if isinstance(info, dict) else None
    if not isinstance(name, str) or not _STEP_RE.match(name):
        raise ValueError(f"{pointer}: expected {{\"step\": N, \"dir\": \"step-NNNNNNN\"}}, got {info!r}")
    folder = ckpt_root / name
    if folder.is_dir():
        return folder
    done = _complete_folders(ckpt_root)
    if done:
        warnings.warn(f"{pointer} names {name}, which is missing; using the newest complete checkpoint "
                      f"{done[-1].name}", RuntimeWarning, stacklevel=2)
        return done[-1]
    return None


def load_checkpoint(folder: str | os.PathLike, *, model: torch.nn.Module, optimizer: torch.optim.Optimizer | None,
                    map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint folder into ``model`` (strictly) and ``optimizer``; returns its ``state.json``.

    Raises:
        FileNotFoundError / ValueError: a missing or malformed file of the checkpoint (named), a pickle or foreign
            weights file, or a ``state.json`` whose step disagrees with the folder name.
    """
    folder = Path(folder)
    state = atomic.read_json(folder / "state.json")
    m = _STEP_RE.match(folder.name)
    if not isinstance(state, dict) or "step" not in state or (m and int(m.group(1)) != state["step"]):
        raise ValueError(f"{folder / 'state.json'}: expected a JSON object with the step of {folder.name}, "
                         f"got {state!r}")
    model.load_state_dict(load_weights(folder / "model.safetensors", map_location=map_location), strict=True)
    if optimizer is not None:
        tensors = load_weights(folder / "optimizer.safetensors", map_location=map_location, kind="optimizer")
        optimizer.load_state_dict(optimizer_from_files(tensors, atomic.read_json(folder / "optimizer.json")))
    return state


def resume_checkpoint(run_dir: str | os.PathLike, *, model: torch.nn.Module, optimizer: torch.optim.Optimizer | None,
                      map_location: str | torch.device = "cpu") -> dict[str, Any] | None:
    """Load the newest *intact* checkpoint of a run into ``model`` and ``optimizer``; returns its ``state.json``
    (None when the run has no checkpoint yet).

    The pointer's folder (:func:`latest_checkpoint`) is tried first, then every other ``step-*`` folder, newest
    first. A checkpoint that fails to load (a truncated or corrupt weights file, a broken JSON part: disk errors,
    a copy cut short) is skipped with a ``RuntimeWarning`` naming it and the one used instead; it is replaced when
    training reaches its step again. A broken ``latest.json`` is skipped the same way.

    Raises:
        ValueError: checkpoints exist but none of them loads (each one named, with its error).
    """
    ckpt_root = Path(run_dir) / "checkpoints"
    if not ckpt_root.is_dir():
        return None
    candidates: list[Path] = []
    broken: list[str] = []
    try:
        first = latest_checkpoint(run_dir)
    except ValueError as err:
        broken.append(str(err))
        first = None
    if first is not None:
        candidates.append(first)
    candidates += [p for p in reversed(_complete_folders(ckpt_root)) if p not in candidates]
    for folder in candidates:
        try:
            state = load_checkpoint(folder, model=model, optimizer=optimizer, map_location=map_location)
        except (ValueError, FileNotFoundError, RuntimeError, KeyError) as err:
            broken.append(f"{folder} ({err})")
            continue
        if broken:
            warnings.warn(f"{ckpt_root}: skipped broken checkpoint(s): {'; '.join(broken)}; resuming from the "
                          f"newest intact one, {folder.name}", RuntimeWarning, stacklevel=2)
        return state
    if broken:
        raise ValueError(f"{ckpt_root}: no checkpoint loads: {'; '.join(broken)}; delete {ckpt_root} to train "
                         "the run again from step 0")
    return None
