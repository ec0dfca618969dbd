"""KITTI depth completion (+ KITTI raw images and calibration) reader. Layout: docs/data_layouts.md, ``kitti``.

* ``split="train"`` / ``"val"``: one sequence per drive (``<date>_drive_<NNNN>_sync``); a gap in the frame
  numbering splits a drive into ``<drive>_part0``, ``<drive>_part1``, ... Frames are those with a
  ``velodyne_raw`` file; each needs its ``raw/<date>/<drive>/image_02/data`` image; a missing ground-truth file
  gives a zero map. ``K`` is the first 3x3 of ``P_rect_02`` in ``raw/<date>/calib_cam_to_cam.txt``.
* ``split="val_selection_cropped"``: KITTI's ``depth_selection/val_selection_cropped`` (images already
  1216x352, one 9-number intrinsics file per frame), grouped into sequences by drive, camera and consecutive
  frame id (camera 3 frames get the suffix ``_image_03``).
* Poses: a drive whose ``raw/<date>/<drive>/oxts/data`` holds the OXTS packets, with
  ``raw/<date>/calib_imu_to_velo.txt``, gives each item a ``pose``: the ``image_02`` camera's camera-to-world
  pose (metres), the world being the camera of the drive's first frame read (:mod:`metacomp_lite.method.data.oxts`,
  KITTI devkit convention). A drive without OXTS has no pose.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .base import FrameOptions, FrameRecord, Sequence, layout_error, sequences_from_runs, split_consecutive
from .io import BadFileError, calib_array, load_matrix_txt, read_calib_file, read_depth_png
from .oxts import drive_camera_poses

__all__ = ["load_kitti", "KITTI_TOP_LEVEL", "read_kitti_K"]

KITTI_TOP_LEVEL = ["data_depth_velodyne", "data_depth_annotated", "raw"]
_DATE_RE = re.compile(r"^\d{4}_\d{2}_\d{2}$")
_FRAME_RE = re.compile(r"^\d{10}$")
_SELECTION_RE = re.compile(r"^(?P<drive>\d{4}_\d{2}_\d{2}_drive_\d{4}_sync)"
                           r"_image_(?P<frame>\d{10})_image_0(?P<cam>[23])\.png$")


def read_kitti_K(calib_path: Path, camera: int = 2) -> np.ndarray:
    """``K`` = first 3x3 of ``P_rect_0<camera>`` (12 numbers, 3x4 row-major) of a ``calib_cam_to_cam.txt``."""
    key = f"P_rect_0{camera}"
    P = calib_array(read_calib_file(calib_path), key, calib_path, (3, 4))
    K = P[:, :3].copy()
    if not (K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1])):
        raise BadFileError(f"{calib_path}: calibration key {key!r} does not hold a pinhole projection "
                         f"(expected fx, fy > 0 and a last row 0 0 1 ...), got {P.ravel().tolist()}")
    return K


def _frame_files(folder: Path, suffix: str = ".png") -> dict[int, Path]:
    if not folder.is_dir():
        return {}
    return {int(p.stem): p for p in folder.iterdir() if p.suffix == suffix and _FRAME_RE.match(p.stem)}


def _wanted(name_filter: set[str] | None, drive: str) -> bool:
    return name_filter is None or drive in name_filter or any(n.startswith(drive + "_") for n in name_filter)


def _make_reader(check_max_255: bool):
    def read_depths(rec: FrameRecord):
        sparse = read_depth_png(rec.sparse, scale=256.0, check_max_255=check_max_255)
        gt = read_depth_png(rec.gt, scale=256.0, check_max_255=check_max_255) if rec.gt is not None else None
        return sparse, gt
    return read_depths


def load_kitti(root: Path, *, split: str, options: FrameOptions, sequences: set[str] | None = None,
               max_frames: int | None = None, check_max_255: bool = True,
               on_bad_frame: str = "error") -> list[Sequence]:
    """Read the sequences of a KITTI root (see the module docstring; options in ``load_sequences``).

    With ``on_bad_frame="skip"`` every frame of a selected drive is read once here; a frame whose files are
    unreadable (or whose image is missing) is dropped and splits the drive like a gap in the numbering.
    """
    if split == "val_selection_cropped":
        return _load_selection(root, options=options, sequences=sequences, max_frames=max_frames,
                               check_max_255=check_max_255, on_bad_frame=on_bad_frame)
    if split not in ("train", "val"):
        raise ValueError(f"kitti: split must be 'train', 'val' or 'val_selection_cropped', got {split!r}")
    if not (root / "data_depth_velodyne").is_dir() or not (root / "raw").is_dir():
        hint = (" (this root has depth_selection/: use split='val_selection_cropped')"
                if (root / "depth_selection").is_dir() else "")
        raise layout_error(root, "kitti", KITTI_TOP_LEVEL, hint)
    split_dir = root / "data_depth_velodyne" / split
    if not split_dir.is_dir():
        avail = sorted(p.name for p in (root / "data_depth_velodyne").iterdir() if p.is_dir())
        raise FileNotFoundError(f"{split_dir}: split {split!r} not found (splits present: {avail})")
    reader = _make_reader(check_max_255)
    skip = on_bad_frame == "skip"
    calib_cache: dict[str, np.ndarray] = {}
    out: list[Sequence] = []
    for drive_dir in sorted(p for p in split_dir.iterdir() if p.is_dir()):
        drive = drive_dir.name
        if not _wanted(sequences, drive):
            continue
        date = drive[:10]
        if not _DATE_RE.match(date):
            raise ValueError(f"{drive_dir}: drive folder name must start with the date YYYY_MM_DD "
                             f"(<date>_drive_<NNNN>_sync)")
        sparse_dir = drive_dir / "proj_depth" / "velodyne_raw" / "image_02"
        sparse_files = _frame_files(sparse_dir)
        if not sparse_files:
            raise FileNotFoundError(f"{sparse_dir}: no sparse depth frames (<frame:010d>.png) found")
        gt_files = _frame_files(root / "data_depth_annotated" / split / drive / "proj_depth" / "groundtruth"
                                / "image_02")
        img_dir = root / "raw" / date / drive / "image_02" / "data"
        img_files = _frame_files(img_dir)
        missing = sorted(set(sparse_files) - set(img_files))
        bad: dict[int, str] = {}
        if missing and not skip:
            raise FileNotFoundError(f"{img_dir / f'{missing[0]:010d}.png'}: image not found for the sparse depth "
                                    f"{sparse_files[missing[0]]} ({len(missing)} frame(s) of {drive} lack images)")
        for i in missing:
            bad[i] = f"{img_dir / f'{i:010d}.png'}: image not found for the sparse depth {sparse_files[i]}"
        if date not in calib_cache:
            calib_cache[date] = read_kitti_K(root / "raw" / date / "calib_cam_to_cam.txt")
        K = calib_cache[date]
        poses = _drive_poses(root / "raw" / date, root / "raw" / date / drive, sorted(sparse_files))
        records = {i: FrameRecord(frame=i, image=img_files[i], sparse=sparse_files[i], gt=gt_files.get(i), K=K,
                                  pose=poses.get(i))
                   for i in sorted(sparse_files) if i not in bad}
        out += sequences_from_runs(drive, "kitti", records, split_consecutive(sorted(sparse_files)), bad,
                                   options=options, read_depths=reader, skip=skip, n_total=len(sparse_files),
                                   has_pose=bool(poses),
                                   sequences=sequences, max_frames=max_frames,
                                   meta=lambda recs: {"date": date, "drive": drive, "split": split})
    return out


def _drive_poses(date_dir: Path, drive_dir: Path, frames: list[int]) -> dict[int, np.ndarray]:
    """Camera poses of a converted drive from its OXTS packets (every frame needs one), or {} without OXTS."""
    if not (drive_dir / "oxts" / "data").is_dir():
        return {}
    if not (date_dir / "calib_imu_to_velo.txt").is_file():
        raise FileNotFoundError(f"{date_dir / 'calib_imu_to_velo.txt'}: calibration file not found; the OXTS packets "
                                f"of {drive_dir / 'oxts'} need it for the camera poses")
    ids, poses = drive_camera_poses(date_dir, drive_dir, frames)
    return dict(zip(ids, poses))


def _load_selection(root: Path, *, options: FrameOptions, sequences: set[str] | None, max_frames: int | None,
                    check_max_255: bool, on_bad_frame: str = "error") -> list[Sequence]:
    sel = root / "depth_selection" / "val_selection_cropped"
    subdirs = ["image", "velodyne_raw", "groundtruth_depth", "intrinsics"]
    if not sel.is_dir():
        if (root / "data_depth_velodyne").is_dir():
            raise FileNotFoundError(f"{sel}: not found; split='val_selection_cropped' needs KITTI's "
                                    f"depth_selection/val_selection_cropped/{{{','.join(subdirs)}}} (this root has "
                                    f"data_depth_velodyne/: use split='train' or 'val')")
        raise layout_error(root, "kitti", ["depth_selection/val_selection_cropped/{" + ",".join(subdirs) + "}"])
    for sub in subdirs:
        if not (sel / sub).is_dir():
            raise FileNotFoundError(f"{sel / sub}: folder not found (expected {subdirs} under {sel})")
    groups: dict[tuple[str, str], dict[int, Path]] = {}
    for p in (sel / "image").iterdir():
        m = _SELECTION_RE.match(p.name)
        if m:
            groups.setdefault((m["drive"], m["cam"]), {})[int(m["frame"])] = p
    if not groups:
        raise FileNotFoundError(f"{sel / 'image'}: no <drive>_image_<frame>_image_0X.png files found")
    reader = _make_reader(check_max_255)
    skip = on_bad_frame == "skip"
    out: list[Sequence] = []
    for (drive, cam), frames in sorted(groups.items()):
        base = drive if cam == "2" else f"{drive}_image_0{cam}"
        if not _wanted(sequences, base):
            continue
        records: dict[int, FrameRecord] = {}
        bad: dict[int, str] = {}
        for i in sorted(frames):
            tag = f"{i:010d}_image_0{cam}"
            sparse = sel / "velodyne_raw" / f"{drive}_velodyne_raw_{tag}.png"
            gt = sel / "groundtruth_depth" / f"{drive}_groundtruth_depth_{tag}.png"
            k_path = sel / "intrinsics" / f"{drive}_image_{tag}.txt"
            if not sparse.is_file():
                msg = f"{sparse}: sparse depth not found for the image {frames[i]}"
                if not skip:
                    raise FileNotFoundError(msg)
                bad[i] = msg
                continue
            # Intrinsics are read here (one small file per frame), so a bad one fails fast, naming the file.
            K = load_matrix_txt(k_path, (3, 3), what="intrinsics")
            records[i] = FrameRecord(frame=i, image=frames[i], sparse=sparse, gt=gt if gt.is_file() else None, K=K)
        out += sequences_from_runs(base, "kitti", records, split_consecutive(sorted(frames)), bad,
                                   options=options, read_depths=reader, skip=skip, n_total=len(frames),
                                   sequences=sequences, max_frames=max_frames,
                                   meta=lambda recs: {"drive": drive, "camera": int(cam),
                                                      "split": "val_selection_cropped"})
    return out
