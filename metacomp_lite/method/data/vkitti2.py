"""Virtual KITTI 2 reader. Layout: docs/data_layouts.md, ``vkitti2``.

One sequence per ``Scene<NN>/<condition>`` (name ``Scene<NN>_<condition>``), camera ``Camera_0`` by default; a gap
in the frame numbering splits it (``..._part0``, ``..._part1``). Depth is uint16 centimetres with 65535 (sky,
beyond 655.34 m) invalid. ``intrinsic.txt`` gives K per frame; ``extrinsic.txt`` is world -> camera and the
item's ``pose`` is its inverse (camera -> world). There is no LiDAR: ``sparse`` is a binomial sample of the valid
depth at ``sparse_density``, seeded by ``(sparse_seed, scene, frame)`` -- not by condition, so the conditions of
a scene share one sparse pattern.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .base import FrameOptions, FrameRecord, Sequence, layout_error, sequences_from_runs, split_consecutive
from .io import BadFileError, check_finite, read_depth_png

__all__ = ["load_vkitti2", "VKITTI2_TOP_LEVEL", "read_vkitti2_table"]

VKITTI2_TOP_LEVEL = ["vkitti_2.0.3_rgb", "vkitti_2.0.3_depth", "vkitti_2.0.3_textgt"]
_RGB_RE = re.compile(r"^rgb_(\d{5})\.jpg$")
_DEPTH_RE = re.compile(r"^depth_(\d{5})\.png$")


def read_vkitti2_table(path: Path, n_values: int) -> dict[tuple[int, int], np.ndarray]:
    """Read ``intrinsic.txt`` / ``extrinsic.txt``: a header line, then ``frame cameraID v1 ... vn`` rows.

    Args:
        path: the text file.
        n_values: numbers per row after ``frame cameraID`` (intrinsic: 4; extrinsic: 16).

    Returns:
        ``{(frame, camera): values}`` (float64 arrays of ``n_values``).
    """
    if not path.is_file():
        raise FileNotFoundError(f"{path}: VKITTI2 text ground truth not found")
    lines = path.read_text().splitlines()
    if not lines or not lines[0].split() or lines[0].split()[0] != "frame":
        raise BadFileError(f"{path}: expected a header line starting with 'frame cameraID ...'")
    table: dict[tuple[int, int], np.ndarray] = {}
    for lineno, line in enumerate(lines[1:], start=2):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 2 + n_values:
            raise BadFileError(f"{path}: line {lineno} has {len(parts)} columns, expected {2 + n_values} "
                             f"(frame cameraID and {n_values} numbers)")
        try:
            key = (int(parts[0]), int(parts[1]))
            values = np.array([float(v) for v in parts[2:]], dtype=np.float64)
        except ValueError:
            raise BadFileError(f"{path}: line {lineno} is not numeric: {line.strip()!r}") from None
        check_finite(values, path, f"line {lineno}")
        table[key] = values
    return table


def _read_depths(rec: FrameRecord):
    gt = read_depth_png(rec.gt, scale=100.0, invalid_value=65535)
    return None, gt


def _scene_matches(scene: str, wanted: set[str] | None) -> bool:
    if wanted is None:
        return True
    m = re.match(r"^Scene(\d+)$", scene)
    return scene in wanted or (m is not None and (m.group(1) in wanted or str(int(m.group(1))) in wanted))


def load_vkitti2(root: Path, *, options: FrameOptions, scenes: set[str] | None = None,
                 conditions: set[str] | None = None, sequences: set[str] | None = None,
                 max_frames: int | None = None, camera: int = 0, on_bad_frame: str = "error") -> list[Sequence]:
    """Read the sequences of a VKITTI2 root (see the module docstring; options in ``load_sequences``).

    With ``on_bad_frame="skip"`` every frame of a selected scene/condition is read once here; a frame whose files
    are unreadable (or whose depth file is missing) is dropped and splits the sequence like a gap.
    """
    if not all((root / d).is_dir() for d in VKITTI2_TOP_LEVEL):
        raise layout_error(root, "vkitti2", VKITTI2_TOP_LEVEL)
    rgb_root, depth_root, text_root = (root / d for d in VKITTI2_TOP_LEVEL)
    cam = f"Camera_{camera}"
    skip = on_bad_frame == "skip"
    out: list[Sequence] = []
    for scene_dir in sorted(p for p in rgb_root.iterdir() if p.is_dir()):
        scene = scene_dir.name
        if not _scene_matches(scene, scenes):
            continue
        for cond_dir in sorted(p for p in scene_dir.iterdir() if p.is_dir()):
            cond = cond_dir.name
            if conditions is not None and cond not in conditions:
                continue
            base = f"{scene}_{cond}"
            if sequences is not None and base not in sequences and not any(n.startswith(base + "_part")
                                                                             for n in sequences):
                continue
            rgb_dir = cond_dir / "frames" / "rgb" / cam
            depth_dir = depth_root / scene / cond / "frames" / "depth" / cam
            rgb = {int(m.group(1)): p for p in (rgb_dir.iterdir() if rgb_dir.is_dir() else [])
                   if (m := _RGB_RE.match(p.name))}
            if not rgb:
                raise FileNotFoundError(f"{rgb_dir}: no rgb_<frame:05d>.jpg frames found")
            depth = {int(m.group(1)): p for p in (depth_dir.iterdir() if depth_dir.is_dir() else [])
                     if (m := _DEPTH_RE.match(p.name))}
            missing = sorted(set(rgb) - set(depth))
            if missing and not skip:
                raise FileNotFoundError(f"{depth_dir / f'depth_{missing[0]:05d}.png'}: depth not found for "
                                        f"{rgb[missing[0]]} ({len(missing)} frame(s) lack depth)")
            bad = {i: f"{depth_dir / f'depth_{i:05d}.png'}: depth not found for {rgb[i]}" for i in missing}
            intr_path = text_root / scene / cond / "intrinsic.txt"
            extr_path = text_root / scene / cond / "extrinsic.txt"
            intr = read_vkitti2_table(intr_path, 4)
            extr = read_vkitti2_table(extr_path, 16)
            records: dict[int, FrameRecord] = {}
            for i in sorted(rgb):
                if i in bad:
                    continue
                for table, path in ((intr, intr_path), (extr, extr_path)):
                    if (i, camera) not in table:
                        raise BadFileError(f"{path}: no row for key 'frame {i} cameraID {camera}'")
                fx, fy, cx, cy = intr[(i, camera)]
                K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
                E = extr[(i, camera)].reshape(4, 4)
                if not np.allclose(E[3], [0, 0, 0, 1]):
                    raise BadFileError(f"{extr_path}: row 'frame {i} cameraID {camera}' is not a rigid 4x4 "
                                       f"(last row {E[3].tolist()})")
                records[i] = FrameRecord(frame=i, image=rgb[i], sparse=None, gt=depth[i], K=K,
                                         pose=np.linalg.inv(E), extra={"scene": scene})
            out += sequences_from_runs(base, "vkitti2", records, split_consecutive(sorted(rgb)), bad,
                                       options=options, read_depths=_read_depths, skip=skip, n_total=len(rgb),
                                       sequences=sequences, max_frames=max_frames, seed_key=scene, has_pose=True,
                                       meta=lambda recs: {"scene": scene, "condition": cond, "camera": camera})
    return out
