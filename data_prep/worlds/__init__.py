"""Procedural worlds written in the real datasets' layouts (docs/data_layouts.md).

- ``generate_vkitti2``: vkitti-like source domain (Virtual KITTI 2 layout, six conditions).
- ``generate_kitti``: kitti-like target domain (KITTI depth-completion layout, simulated 64-ring LiDAR).
- ``generate_void``: void-like far domain (VOID layout, indoor rooms, Harris-corner sparse depth).
- ``generate_all``: all three under one folder, with a ``manifest.json``.

Ray casting is vectorised numpy on the CPU; every output is a deterministic function of the arguments.
Choices are documented in docs/decisions.md.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

from .kitti import generate_kitti
from .vkitti import generate_vkitti2
from .void import generate_void
from .writers import atomic_write_text

MANIFEST_VERSION = 1
_GENERATORS = {"vkitti2": generate_vkitti2, "kitti": generate_kitti, "void": generate_void}

__all__ = ["generate_vkitti2", "generate_kitti", "generate_void", "generate_all", "tree_bytes"]


def tree_bytes(path) -> int:
    """Total size in bytes of the regular files under ``path`` (0 if it does not exist)."""
    total = 0
    for dirpath, _, files in os.walk(path):
        for f in files:
            total += os.path.getsize(os.path.join(dirpath, f))
    return total


def _jsonable(obj):
    return json.loads(json.dumps(obj))


def generate_all(out_dir, spec: dict, seed: int = 0, *, reuse: bool = True) -> dict:
    """Generate the worlds named in ``spec`` under ``out_dir`` and write ``out_dir/manifest.json``.

    Args:
        out_dir: output folder; domain ``d`` goes to ``out_dir/d`` (``vkitti2``, ``kitti``, ``void``).
        spec: ``{"vkitti2": {kwargs of generate_vkitti2}, "kitti": {...}, "void": {...}}`` (any subset);
            a ``seed`` inside a domain's kwargs overrides ``seed`` for that domain.
        seed: generator seed.
        reuse: if ``out_dir/manifest.json`` exists with the same spec, seed and version (it is written
            last, so it only exists for a complete tree), return it without regenerating.

    Otherwise the old manifest is removed first and a marker ``.generate_all.in_progress`` is written
    until the new manifest is; domain folders left by an earlier ``generate_all`` (manifest or marker
    present) are deleted before they are regenerated, so no stale frames of an older spec remain. A
    non-empty domain folder that ``generate_all`` did not write raises FileExistsError.

    Returns:
        The manifest dict: ``version``, ``seed``, ``spec``, and per domain ``root``, ``sequences``,
        ``frames`` (images; VKITTI2 counts each condition), ``height``/``width``, densities,
        ``bytes_on_disk``, ``bytes_per_frame``, ``seconds``, ``seconds_per_frame``.
    """
    unknown = set(spec) - set(_GENERATORS)
    if unknown:
        raise ValueError(f"generate_all: unknown domains {sorted(unknown)}; expected {sorted(_GENERATORS)}")
    out_dir = Path(out_dir)
    norm_spec = _jsonable(spec)
    manifest_path = out_dir / "manifest.json"
    if reuse and manifest_path.is_file():
        try:
            old = json.loads(manifest_path.read_text())
        except (OSError, json.JSONDecodeError):
            old = None
        if (old and old.get("version") == MANIFEST_VERSION and old.get("seed") == seed
                and old.get("spec") == norm_spec
                and all((out_dir / d).is_dir() for d in norm_spec)):
            return old
    marker = out_dir / ".generate_all.in_progress"
    ours = manifest_path.is_file() or marker.is_file()
    for name in spec:
        d = out_dir / name
        if d.is_dir() and any(d.iterdir()):
            if not ours:
                raise FileExistsError(f"generate_all: {d} exists and was not written by generate_all; "
                                      "remove it or choose another out_dir")
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(marker, "generate_all in progress\n")
    manifest_path.unlink(missing_ok=True)
    for name in spec:
        if (out_dir / name).is_dir():
            shutil.rmtree(out_dir / name)
    t0 = time.perf_counter()
    domains = {}
    for name in ("vkitti2", "kitti", "void"):
        if name not in spec:
            continue
        kwargs = dict(spec[name])
        dseed = kwargs.pop("seed", seed)
        summary = _GENERATORS[name](out_dir / name, seed=dseed, **kwargs)
        on_disk = tree_bytes(out_dir / name)
        frames = max(summary["frames"], 1)
        summary.update({"root": name, "seed": dseed, "bytes_on_disk": on_disk,
                        "bytes_per_frame": on_disk / frames,
                        "seconds_per_frame": summary["seconds"] / frames})
        domains[name] = summary
    manifest = {"version": MANIFEST_VERSION, "generator": "data_prep.worlds", "seed": seed,
                "spec": norm_spec, "domains": _jsonable(domains),
                "seconds": time.perf_counter() - t0}
    atomic_write_text(manifest_path, json.dumps(manifest, indent=2) + "\n")
    marker.unlink(missing_ok=True)
    return manifest
