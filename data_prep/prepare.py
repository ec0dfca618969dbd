"""Data preparation of a profile run: the procedural worlds that no real root replaces, and a check that every
root reads (notebook 01). It lives in ``data_prep`` (which may import ``metacomp_lite``) so that the model package
never imports the renderer (docs/architecture.md).
"""

from __future__ import annotations

from typing import Any

from metacomp_lite.method import atomic
from metacomp_lite.method.data import load_sequences
from metacomp_lite.study.run_specs import Context

from .worlds import generate_all


def prepare_data(ctx: Context, *, seed: int = 0) -> dict[str, Any]:
    """Generate the procedural worlds that no real root replaces, and check every root reads.

    A world already generated for the same spec and seed (its ``manifest.json`` matches) is not rendered again.
    Returns the manifest {domain: {"root", "generated", "sequences": [{name, frames, height, width}]}} and writes
    it to ``OUT/data/manifest.json``.
    """
    data_dir = ctx.out / "data"
    synth = {k: v for k, v in ctx.profile["data"].items() if k in ("vkitti2", "kitti", "void")
             and ctx.roots[k] == data_dir / k}
    if synth:
        stamp = data_dir / "spec.json"
        want = {"spec": synth, "seed": seed}
        if not stamp.exists() or atomic.read_json(stamp) != want or not all((data_dir / k).exists() for k in synth):
            generate_all(data_dir, synth, seed=seed)
            atomic.write_json(stamp, want)
    manifest: dict[str, Any] = {}
    for domain in ("vkitti2", "kitti", "void", "kitti_real"):
        kind = "kitti" if domain == "kitti_real" else domain
        root = ctx.roots[domain]
        if not root.exists():
            manifest[domain] = {"root": str(root), "missing": True}
            continue
        splits = {"kitti": ["train", "val"], "void": ["train", "test"], "vkitti2": [None]}[kind]
        seqs_info = []
        for split in splits:
            opts = {"split": split} if split else {}
            try:
                seqs = load_sequences(kind, root, **opts)
            except (FileNotFoundError, ValueError):
                if domain == "kitti_real" or split == "train":
                    continue
                raise
            for s in seqs:
                first = s[0]
                seqs_info.append({"name": s.name, "split": split, "frames": len(s),
                                  "height": int(first["image"].shape[-2]), "width": int(first["image"].shape[-1])})
        manifest[domain] = {"root": str(root), "generated": domain in synth, "sequences": seqs_info}
    atomic.write_json(data_dir / "manifest.json", manifest)
    return manifest
