"""Tiny dataset trees in the real layouts of docs/data_layouts.md, for tests (import: ``from tests.fixtures import
...`` or ``from fixtures import ...`` with ``tests/`` on the path).

Each writer returns a dict with what it wrote (raw uint16 arrays, images, K, poses, paths), so tests can compare
decoded values against values computed independently from the written ones. All content is drawn from a seeded
numpy generator; sizes default to a few dozen pixels.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

import cv2
import numpy as np

__all__ = [
    "DEFAULT_K",
    "write_png16",
    "write_rgb8",
    "random_depth_u16",
    "smooth_rgb",
    "write_kitti_tree",
    "write_kitti_selection",
    "write_vkitti2_tree",
    "write_void_tree",
    "truncate_file",
    "ListSequence",
    "kitti_raw_0013_tiny",
]

DEFAULT_K = np.array([[30.0, 0.0, 19.5], [0.0, 31.0, 11.5], [0.0, 0.0, 1.0]])


class ListSequence:
    """An in-memory video (``name``, ``len``, items), as :func:`metacomp_lite.method.data.load_sequences` gives; items
    may
    be edited (e.g. to inject a NaN)."""

    def __init__(self, name, items):
        self.name, self.items = name, items

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


def write_png16(path: Path, raw: np.ndarray) -> Path:
    """Write a ``(H,W)`` uint16 array as a 16-bit PNG (parents created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    assert raw.dtype == np.uint16 and raw.ndim == 2
    assert cv2.imwrite(str(path), raw)
    return path


def write_rgb8(path: Path, rgb: np.ndarray, quality: int = 100) -> Path:
    """Write an ``(H,W,3)`` uint8 **RGB** array as PNG or JPEG (by suffix)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if path.suffix == ".jpg" else []
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    return path


def random_depth_u16(rng: np.random.Generator, shape: tuple[int, int], *, scale: float, density: float,
                     lo_m: float = 2.0, hi_m: float = 80.0) -> np.ndarray:
    """Random depth map stored as ``round(metres * scale)`` on a random ``density`` fraction of pixels, else 0."""
    d = rng.uniform(lo_m, hi_m, size=shape)
    raw = np.round(d * scale).astype(np.uint16)
    raw[rng.random(shape) >= density] = 0
    return raw


def smooth_rgb(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """A smooth random ``(H,W,3)`` uint8 RGB image (bilinear upsampling of a 3x4 colour grid)."""
    grid = rng.integers(0, 256, size=(3, 4, 3)).astype(np.float32)
    return np.clip(cv2.resize(grid, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR), 0, 255).astype(np.uint8)


def truncate_file(path: Path, keep_fraction: float = 0.5) -> Path:
    """Cut a file to the first ``keep_fraction`` of its bytes (a corrupt/truncated image)."""
    data = Path(path).read_bytes()
    Path(path).write_bytes(data[: max(1, int(len(data) * keep_fraction))])
    return Path(path)


def _calib_line(key: str, values) -> str:
    return f"{key}: " + " ".join(f"{float(v):.12e}" for v in np.ravel(values))


def write_kitti_tree(root: Path, *, drives: dict[str, Iterable[int]] | None = None, split: str = "val",
                     size: tuple[int, int] = (24, 40), K: np.ndarray = DEFAULT_K, seed: int = 0,
                     with_gt: bool = True, gt_missing: Iterable[tuple[str, int]] = (),
                     sparse_m: dict[tuple[str, int], np.ndarray] | None = None,
                     gt_m: dict[tuple[str, int], np.ndarray] | None = None,
                     calib_extra: dict[str, Any] | None = None, omit_keys: Iterable[str] = ()) -> dict[str, Any]:
    """Write a KITTI depth-completion + raw tree.

    Args:
        root: output root.
        drives: ``{drive: frame ids}``; default one drive ``2011_09_26_drive_0001_sync`` with frames 5..9.
        split: ``"train"`` or ``"val"``.
        size: ``(H, W)``.
        K: intrinsics written as the first 3x3 of ``P_rect_02`` (its 4th column is set to a non-zero baseline).
        seed: content seed.
        with_gt: write ground-truth maps.
        gt_missing: ``(drive, frame)`` pairs without a ground-truth file.
        sparse_m / gt_m: explicit depth maps in metres for some ``(drive, frame)`` (stored as ``round(256 d)``).
        calib_extra: extra/overriding ``calib_cam_to_cam.txt`` entries (``{key: values or raw text}``).
        omit_keys: calibration keys to leave out (to test the missing-key error).

    Returns:
        ``{"root", "K", "P_rect_02", "sparse": {(drive, f): uint16}, "gt": {...}, "image": {...: uint8 RGB},
        "paths": {(drive, f): {"sparse", "gt", "image"}}, "calib": Path}``.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    drives = drives or {"2011_09_26_drive_0001_sync": range(5, 10)}
    h, w = size
    P = np.concatenate([np.asarray(K, dtype=np.float64), [[44.85], [0.2163], [0.0027]]], axis=1)
    info: dict[str, Any] = {"root": root, "K": np.asarray(K, dtype=np.float64), "P_rect_02": P, "sparse": {},
                            "gt": {}, "image": {}, "paths": {}}
    gt_missing = set(gt_missing)
    dates = set()
    for drive, frames in drives.items():
        date = drive[:10]
        dates.add(date)
        for f in frames:
            name = f"{f:010d}.png"
            sp = root / "data_depth_velodyne" / split / drive / "proj_depth" / "velodyne_raw" / "image_02" / name
            gp = root / "data_depth_annotated" / split / drive / "proj_depth" / "groundtruth" / "image_02" / name
            ip = root / "raw" / date / drive / "image_02" / "data" / name
            if sparse_m and (drive, f) in sparse_m:
                s_raw = np.round(np.asarray(sparse_m[(drive, f)]) * 256).astype(np.uint16)
            else:
                s_raw = random_depth_u16(rng, (h, w), scale=256, density=0.3)
            write_png16(sp, s_raw)
            info["sparse"][(drive, f)] = s_raw
            if with_gt and (drive, f) not in gt_missing:
                if gt_m and (drive, f) in gt_m:
                    g_raw = np.round(np.asarray(gt_m[(drive, f)]) * 256).astype(np.uint16)
                else:
                    g_raw = random_depth_u16(rng, (h, w), scale=256, density=0.7)
                write_png16(gp, g_raw)
                info["gt"][(drive, f)] = g_raw
            img = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
            write_rgb8(ip, img)
            info["image"][(drive, f)] = img
            info["paths"][(drive, f)] = {"sparse": sp, "gt": gp, "image": ip}
    entries = {
        "calib_time": "09-Jan-2012 13:57:47",
        "S_rect_02": [w, h],
        "R_rect_00": np.eye(3),
        "P_rect_02": P,
    }
    entries.update(calib_extra or {})
    for key in omit_keys:
        entries.pop(key, None)
    for date in dates:
        cpath = root / "raw" / date / "calib_cam_to_cam.txt"
        lines = [f"{k}: {v}" if isinstance(v, str) else _calib_line(k, v) for k, v in entries.items()]
        cpath.write_text("\n".join(lines) + "\n")
        (root / "raw" / date / "calib_velo_to_cam.txt").write_text(
            "calib_time: 15-Mar-2012 11:37:16\n" + _calib_line("R", np.eye(3)) + "\n" + _calib_line("T", [0, 0, 0])
            + "\n")
        info["calib"] = cpath
    return info


def write_kitti_selection(root: Path, *, frames: dict[str, Iterable[int]] | None = None,
                          size: tuple[int, int] = (16, 32), seed: int = 0) -> dict[str, Any]:
    """Write ``depth_selection/val_selection_cropped`` with per-frame 9-number intrinsics files.

    Returns:
        ``{"root", "K": {(drive, f): 3x3}, "sparse": {...: uint16}, "gt": {...}}``.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    frames = frames or {"2011_09_26_drive_0002_sync": [5, 6, 7, 20, 21]}
    sel = root / "depth_selection" / "val_selection_cropped"
    info: dict[str, Any] = {"root": root, "K": {}, "sparse": {}, "gt": {}}
    h, w = size
    for drive, ids in frames.items():
        for f in ids:
            tag = f"{f:010d}_image_02"
            write_rgb8(sel / "image" / f"{drive}_image_{tag}.png", rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
            s = random_depth_u16(rng, (h, w), scale=256, density=0.3)
            g = random_depth_u16(rng, (h, w), scale=256, density=0.7)
            write_png16(sel / "velodyne_raw" / f"{drive}_velodyne_raw_{tag}.png", s)
            write_png16(sel / "groundtruth_depth" / f"{drive}_groundtruth_depth_{tag}.png", g)
            K = np.array([[20.0 + f, 0, 15.5], [0, 21.0 + f, 7.5], [0, 0, 1]])
            (sel / "intrinsics").mkdir(parents=True, exist_ok=True)
            (sel / "intrinsics" / f"{drive}_image_{tag}.txt").write_text(" ".join(f"{v:.6f}" for v in K.ravel()))
            info["K"][(drive, f)] = K
            info["sparse"][(drive, f)] = s
            info["gt"][(drive, f)] = g
    return info


def _rigid(rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    T = np.eye(4)
    T[:3, :3] = q
    T[:3, 3] = rng.normal(size=3)
    return T


def write_vkitti2_tree(root: Path, *, scenes: Iterable[str] = ("Scene01",),
                       conditions: Iterable[str] = ("clone", "fog"), frames: Iterable[int] = range(4),
                       size: tuple[int, int] = (24, 40), seed: int = 0, sky_fraction: float = 0.2,
                       depth_m: dict[tuple[str, int], np.ndarray] | None = None) -> dict[str, Any]:
    """Write a VKITTI2 tree (rgb JPEG, depth PNG in cm with 65535 sky, intrinsic/extrinsic text files).

    The depth of a scene and frame is the same for every condition (as in VKITTI2); images differ.

    Returns:
        ``{"root", "depth": {(scene, f): uint16 cm}, "K": {(scene, cond, f): 3x3}, "E": {(scene, cond, f): 4x4
        world->camera}, "image": {(scene, cond, f): uint8 RGB}}``.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    h, w = size
    frames = list(frames)
    info: dict[str, Any] = {"root": root, "depth": {}, "K": {}, "E": {}, "image": {}}
    for scene in scenes:
        for f in frames:
            if depth_m and (scene, f) in depth_m:
                raw = np.round(np.asarray(depth_m[(scene, f)]) * 100).astype(np.uint16)
            else:
                raw = np.round(rng.uniform(1.0, 300.0, size=(h, w)) * 100).astype(np.uint16)
                raw[rng.random((h, w)) < sky_fraction] = 65535
            info["depth"][(scene, f)] = raw
        for cond in conditions:
            text = root / "vkitti_2.0.3_textgt" / scene / cond
            text.mkdir(parents=True, exist_ok=True)
            intr = ["frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]"]
            extr = ["frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1"]
            for f in frames:
                rgb = smooth_rgb(rng, (h, w))  # smooth: JPEG keeps it within a few levels
                write_rgb8(root / "vkitti_2.0.3_rgb" / scene / cond / "frames" / "rgb" / "Camera_0" /
                           f"rgb_{f:05d}.jpg", rgb)
                write_png16(root / "vkitti_2.0.3_depth" / scene / cond / "frames" / "depth" / "Camera_0" /
                            f"depth_{f:05d}.png", info["depth"][(scene, f)])
                K = np.array([[25.0 + f, 0, 19.5], [0, 25.0 + f, 11.5], [0, 0, 1]])
                E = _rigid(rng)
                for cam in (0, 1):
                    intr.append(f"{f} {cam} {K[0, 0]:.6f} {K[1, 1]:.6f} {K[0, 2]:.6f} {K[1, 2]:.6f}")
                    extr.append(f"{f} {cam} " + " ".join(f"{v:.9f}" for v in E.ravel()))
                info["K"][(scene, cond, f)] = K
                info["E"][(scene, cond, f)] = E
                info["image"][(scene, cond, f)] = rgb
            (text / "intrinsic.txt").write_text("\n".join(intr) + "\n")
            (text / "extrinsic.txt").write_text("\n".join(extr) + "\n")
    return info


def write_void_tree(root: Path, *, points: int = 1500, sequences: dict[str, tuple[str, int]] | None = None,
                    size: tuple[int, int] = (24, 32), seed: int = 0, dt: float = 0.1,
                    drop: dict[str, Iterable[int]] | None = None, shuffle_lists: bool = False) -> dict[str, Any]:
    """Write a VOID tree: ``<root>/void_<points>/data/<seq>/...`` plus the split path lists.

    Args:
        sequences: ``{name: (split, n_frames)}``; default ``{"room_a": ("train", 5), "room_b": ("train", 4),
            "yard": ("test", 4)}``.
        dt: time step between frames (s); timestamps start at 1552000000.0 + 10 * sequence index.
        drop: ``{name: frame indices}`` left out of the lists (time gaps).
        shuffle_lists: write the list lines in a random order (the reader must sort by time).
        The sparse_depth PNGs also hold values where the validity map is 0 (the reader must mask them).

    Returns:
        ``{"root", "void_dir", "sparse": {(seq, i): uint16 raw}, "validity": {...}, "gt": {...},
        "pose": {(seq, i): 4x4}, "K": {seq: 3x3}, "times": {(seq, i): float}, "image": {...}}``.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    sequences = sequences or {"room_a": ("train", 5), "room_b": ("train", 4), "yard": ("test", 4)}
    drop = {k: set(v) for k, v in (drop or {}).items()}
    vd = root / f"void_{points}"
    h, w = size
    info: dict[str, Any] = {"root": root, "void_dir": vd, "sparse": {}, "validity": {}, "gt": {}, "pose": {},
                            "K": {}, "times": {}, "image": {}}
    lists: dict[str, dict[str, list[str]]] = {s: {k: [] for k in ("image", "sparse_depth", "validity_map",
                                                                  "ground_truth", "absolute_pose", "intrinsics")}
                                              for s in ("train", "test")}
    for si, (name, (split, n)) in enumerate(sequences.items()):
        sd = vd / "data" / name
        K = np.array([[40.0 + si, 0, 15.5], [0, 41.0 + si, 11.5], [0, 0, 1]])
        sd.mkdir(parents=True, exist_ok=True)
        np.savetxt(sd / "K.txt", K)
        info["K"][name] = K
        for i in range(n):
            t = 1552000000.0 + 10 * si + dt * i
            ts = f"{t:.4f}"
            img = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
            write_rgb8(sd / "image" / f"{ts}.png", img)
            validity = np.where(rng.random((h, w)) < 0.2, 256, 0).astype(np.uint16)
            sparse = np.round(rng.uniform(0.2, 8.0, (h, w)) * 256).astype(np.uint16)
            sparse[(validity == 0) & (rng.random((h, w)) < 0.7)] = 0  # leftovers where validity == 0 stay
            gt = random_depth_u16(rng, (h, w), scale=256, density=0.8, lo_m=0.2, hi_m=8.0)
            write_png16(sd / "sparse_depth" / f"{ts}.png", sparse)
            write_png16(sd / "validity_map" / f"{ts}.png", validity)
            write_png16(sd / "ground_truth" / f"{ts}.png", gt)
            pose = _rigid(rng)
            (sd / "absolute_pose").mkdir(parents=True, exist_ok=True)
            np.savetxt(sd / "absolute_pose" / f"{ts}.txt", pose)
            info["sparse"][(name, i)] = sparse
            info["validity"][(name, i)] = validity
            info["gt"][(name, i)] = gt
            info["pose"][(name, i)] = pose
            info["times"][(name, i)] = float(ts)
            info["image"][(name, i)] = img
            if i in drop.get(name, ()):
                continue
            rel = f"void_{points}/data/{name}"
            L = lists[split]
            L["image"].append(f"{rel}/image/{ts}.png")
            L["sparse_depth"].append(f"{rel}/sparse_depth/{ts}.png")
            L["validity_map"].append(f"{rel}/validity_map/{ts}.png")
            L["ground_truth"].append(f"{rel}/ground_truth/{ts}.png")
            L["absolute_pose"].append(f"{rel}/absolute_pose/{ts}.txt")
            L["intrinsics"].append(f"{rel}/K.txt")
    for split, L in lists.items():
        order = np.arange(len(L["image"]))
        if shuffle_lists:
            order = rng.permutation(order)
        for k, lines in L.items():
            (vd / f"{split}_{k}.txt").write_text("".join(lines[j] + "\n" for j in order))
    return info


KITTI_RAW_0013_TINY = Path(__file__).resolve().parent / "data" / "kitti_raw_0013_tiny"


def kitti_raw_0013_tiny(dst: Path) -> dict[str, Any]:
    """Expand the committed three-frame cut of KITTI raw drive 0013 (``tests/data/kitti_raw_0013_tiny``, see its
    README) into a KITTI raw tree under ``dst``: ``<date>/calib_*.txt``, ``<date>/<drive>/{image_02/data,
    velodyne_points/data, oxts/data}`` and the timestamp files. Returns ``{"root", "date_dir", "drive_dir",
    "frames"}``."""
    import shutil

    date, drive = "2011_09_26", "2011_09_26_drive_0013_sync"
    src = KITTI_RAW_0013_TINY / date
    out = Path(dst) / date
    shutil.copytree(src, out, ignore=shutil.ignore_patterns("image_small", "points_f16"))
    frames = []
    for jpg in sorted((src / drive / "image_02" / "image_small").glob("*.jpg")):
        img = cv2.imread(str(jpg), cv2.IMREAD_COLOR)
        (out / drive / "image_02" / "data").mkdir(parents=True, exist_ok=True)
        assert cv2.imwrite(str(out / drive / "image_02" / "data" / f"{jpg.stem}.png"),
                           cv2.resize(img, (1242, 375), interpolation=cv2.INTER_LINEAR))
        pts = np.load(src / drive / "velodyne_points" / "points_f16" / f"{jpg.stem}.npy").astype(np.float32)
        (out / drive / "velodyne_points" / "data").mkdir(parents=True, exist_ok=True)
        pts.tofile(out / drive / "velodyne_points" / "data" / f"{jpg.stem}.bin")
        frames.append(int(jpg.stem))
    return {"root": Path(dst), "date_dir": out, "drive_dir": out / drive, "frames": frames}


def grab_adapted_copies(monkeypatch) -> list:
    """Record every ``torch.nn.Module`` that ``metacomp_lite.method.online`` deep-copies (adapt_online adapts one copy
    of
    the model): patches ``online.copy.deepcopy`` through ``monkeypatch`` and returns the list the copies go to."""
    import copy

    import torch

    from metacomp_lite.method import online

    grabbed: list = []
    real_copy = copy.deepcopy

    def grab(obj, *a, **k):
        out = real_copy(obj, *a, **k)
        if isinstance(obj, torch.nn.Module):
            grabbed.append(out)
        return out

    monkeypatch.setattr(online.copy, "deepcopy", grab)
    return grabbed
