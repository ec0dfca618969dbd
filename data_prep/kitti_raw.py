"""KITTI raw (images + Velodyne scans + calibration) -> the KITTI depth-completion layout of docs/data_layouts.md.

For each frame of one drive:

1. Project the scan into the left colour camera: ``x = P_rect_02 . R_rect_00 . [R|T] . X`` (``X`` homogeneous,
   Velodyne frame; ``R, T`` from ``calib_velo_to_cam.txt``), ``u = x0/x2, v = x1/x2, depth = x2``; keep
   ``depth > 0`` and the pixel ``(floor(u + 0.5), floor(v + 0.5))`` inside the full-resolution image
   (pixel-centre convention).
2. Z-buffer at full resolution (the nearest point per pixel).
3. **Ground truth** = the z-buffered points minus LiDAR-camera parallax outliers: a point is dropped when a
   clearly nearer point lies in a small window around it (``outlier_window`` pixels, nearer by more than
   ``outlier_rel`` of its depth). Background points that the LiDAR sees past an object's edge but the camera
   does not land inside the object's silhouette with a much larger depth than their neighbours; KITTI-DC removed
   them by comparing with stereo, which a single scan lacks.
4. **Sparse input** = the raw projection of every ``sparse_rings_every``-th laser ring (ring ids recovered from the
   scan order, :func:`metacomp_lite.method.sparsify.ring_ids_from_scan_order`), *not* outlier-filtered -- like KITTI's
   ``velodyne_raw``, which keeps the parallax outliers.
5. Crop (bottom, horizontally centred) and downscale: the kept 3-D points are projected again with the adjusted
   matrix ``P' = A . P_rect_02`` (``A`` = crop then resize, pixel-centre convention, via
   :func:`metacomp_lite.method.geometry.crop_intrinsics` / :func:`~metacomp_lite.method.geometry.resize_intrinsics`) and
   z-buffered at the output resolution -- depth maps are never resampled. Images are resized with
   ``cv2.INTER_AREA``. The default 352x1232 crop of 1242x375 downscaled by 5.5 gives exactly 64x224.

The output is ``data_depth_velodyne/<split>/<drive>/proj_depth/velodyne_raw/image_02/<id>.png``,
``data_depth_annotated/<split>/<drive>/proj_depth/groundtruth/image_02/<id>.png``,
``raw/<date>/<drive>/image_02/data/<id>.png`` and ``raw/<date>/calib_{cam_to_cam,velo_to_cam}.txt`` with
``P_rect_02`` and ``S_rect_02`` adjusted for the crop and downscale (every other key copied unchanged).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from metacomp_lite.method import atomic
from metacomp_lite.method.data.io import (
    BadFileError,
    calib_array,
    check_finite,
    read_calib_file,
    read_image_file,
    write_calib_file,
    write_depth_png,
)
from metacomp_lite.method.data.oxts import drive_camera_poses, read_timestamps, velo_to_camera
from metacomp_lite.method.geometry import crop_intrinsics, resize_intrinsics
from metacomp_lite.method.sparsify import ring_ids_from_scan_order

__all__ = [
    "convert_kitti_raw",
    "read_velodyne_bin",
    "load_raw_calibration",
    "velo_to_image_matrix",
    "project_points",
    "zbuffer",
    "parallax_outliers",
    "crop_resize_matrix",
    "consistent_with_scan",
    "transform_points",
    "ACCUMULATE_DEFAULTS",
]

#: The multi-scan ground truth's settings, in one place (docs/decisions.md, "Ground truth from several scans"):
#: ``k`` neighbours on each side (0: the frame's own scan only), the consistency window (rows, cols, full
#: resolution) and margins (relative, metres) against the frame's own scan.
ACCUMULATE_DEFAULTS: dict[str, Any] = {"k": 1, "window": (9, 5), "rel": 0.05, "abs_m": 0.3}

_DATE_RE = re.compile(r"^\d{4}_\d{2}_\d{2}$")
_DRIVE_RE = re.compile(r"^(?P<date>\d{4}_\d{2}_\d{2})_drive_\d{4}_sync$")


# ---------------------------------------------------------------------------------------------- reading
def read_velodyne_bin(path: str | Path) -> np.ndarray:
    """Read a KITTI Velodyne scan.

    Args:
        path: ``.bin`` file of float32 ``x, y, z, reflectance`` records (Velodyne frame, metres).

    Returns:
        ``(N,4)`` float32 array in file (scan) order.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: Velodyne scan not found")
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size % 4:
        raise ValueError(f"{path}: truncated Velodyne scan ({raw.size} float32 values, not a multiple of 4)")
    pts = raw.reshape(-1, 4)
    check_finite(pts, path, "Velodyne points")
    return pts


def load_raw_calibration(date_dir: str | Path) -> dict[str, Any]:
    """Read the calibration of one KITTI raw date folder.

    Args:
        date_dir: folder holding ``calib_cam_to_cam.txt`` and ``calib_velo_to_cam.txt``.

    Returns:
        dict with ``P_rect_02`` (3,4), ``R_rect_00`` (3,3), ``S_rect_02`` (2,) = (W, H) pixels, ``R`` (3,3),
        ``T`` (3,), and ``cam_to_cam`` (the whole parsed file, ``{key: text}``, in file order).
    """
    date_dir = Path(date_dir)
    c2c_path = date_dir / "calib_cam_to_cam.txt"
    v2c_path = date_dir / "calib_velo_to_cam.txt"
    c2c = read_calib_file(c2c_path)
    v2c = read_calib_file(v2c_path)
    return {
        "P_rect_02": calib_array(c2c, "P_rect_02", c2c_path, (3, 4)),
        "R_rect_00": calib_array(c2c, "R_rect_00", c2c_path, (3, 3)),
        "S_rect_02": calib_array(c2c, "S_rect_02", c2c_path, (2,)),
        "R": calib_array(v2c, "R", v2c_path, (3, 3)),
        "T": calib_array(v2c, "T", v2c_path, (3,)),
        "cam_to_cam": c2c,
    }


def velo_to_image_matrix(calib: dict[str, Any]) -> np.ndarray:
    """``P_rect_02 . R_rect_00 . [R|T]`` as a (3,4) matrix: homogeneous Velodyne point -> homogeneous pixel."""
    r_rect = np.eye(4)
    r_rect[:3, :3] = calib["R_rect_00"]
    velo_to_cam = np.eye(4)
    velo_to_cam[:3, :3] = calib["R"]
    velo_to_cam[:3, 3] = calib["T"]
    return calib["P_rect_02"] @ r_rect @ velo_to_cam


def crop_resize_matrix(top: int, left: int, scale: float) -> np.ndarray:
    """(3,3) pixel affine of "crop at (top, left), then resize by ``scale``" (pixel-centre convention)."""
    return resize_intrinsics(crop_intrinsics(np.eye(3), top, left), scale, scale)


def project_points(points: np.ndarray, M: np.ndarray, height: int, width: int):
    """Project Velodyne points with a (3,4) matrix and keep those in front of the camera and inside the image.

    Args:
        points: ``(N, >=3)`` Velodyne-frame points, metres.
        M: ``(3,4)`` Velodyne -> homogeneous pixel matrix (e.g. :func:`velo_to_image_matrix`).
        height, width: image size in pixels.

    Returns:
        ``(index, u, v, depth)``: indices into ``points`` of the kept points, their integer pixel column/row
        (``floor(x + 0.5)``, pixel-centre convention) and depth ``x2`` in metres.
    """
    xyz1 = np.concatenate([points[:, :3].astype(np.float64), np.ones((len(points), 1))], axis=1)
    x = xyz1 @ M.T
    depth = x[:, 2]
    front = depth > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.floor(x[:, 0] / depth + 0.5)
        v = np.floor(x[:, 1] / depth + 0.5)
    inside = front & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    idx = np.nonzero(inside)[0]
    return idx, u[idx].astype(np.int64), v[idx].astype(np.int64), depth[idx]


def zbuffer(u: np.ndarray, v: np.ndarray, depth: np.ndarray, height: int, width: int):
    """Nearest point per pixel.

    Args:
        u, v: ``(N,)`` integer pixel columns / rows inside the image.
        depth: ``(N,)`` depths (metres, > 0).
        height, width: image size.

    Returns:
        ``(image, winner)``: ``(H,W)`` float32 depth (0 = no point) and the ``(M,)`` indices (into the inputs) of the
        points that won a pixel.
    """
    flat = v * width + u
    order = np.lexsort((depth, flat))  # by pixel, then nearest first
    first = np.ones(len(order), dtype=bool)
    first[1:] = flat[order][1:] != flat[order][:-1]
    winner = order[first]
    image = np.zeros(height * width, dtype=np.float32)
    image[flat[winner]] = depth[winner]
    return image.reshape(height, width), winner


def parallax_outliers(depth_image: np.ndarray, *, window: tuple[int, int] = (9, 9), rel: float = 0.3,
                      abs_m: float = 1.0) -> np.ndarray:
    """Mask of the z-buffered points that a clearly nearer point hides (LiDAR-camera parallax at object edges).

    A point of depth ``d`` is an outlier when some point in the ``window`` (rows, cols) centred on it has depth
    ``< d - max(rel * d, abs_m)``. ``rel`` must exceed the depth step between neighbouring laser rings on the
    road (about 15 % at 50 m for rings 4 rows apart), so the ground is kept while a background point seen
    through a foreground object (typically 2x or more its depth) is dropped.

    Args:
        depth_image: ``(H,W)`` z-buffered depth, metres, 0 = none.
        window: ``(rows, cols)`` odd window size in pixels.
        rel: relative depth margin.
        abs_m: absolute margin in metres (the larger of the two applies).

    Returns:
        ``(H,W)`` bool, True at the outlier points.
    """
    from scipy.ndimage import minimum_filter

    valid = depth_image > 0
    big = np.where(valid, depth_image, np.inf).astype(np.float64)
    near = minimum_filter(big, size=window, mode="constant", cval=np.inf)
    d = np.where(valid, depth_image, 0.0).astype(np.float64)
    margin = np.maximum(rel * d, abs_m)
    return valid & (near < d - margin)


def transform_points(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Apply a (4,4) rigid transform to the ``x, y, z`` columns of ``(N, >=3)`` points (metres); other columns
    (reflectance) are kept. Returns float64."""
    out = np.array(points, dtype=np.float64, copy=True)
    out[:, :3] = out[:, :3] @ T[:3, :3].T + T[:3, 3]
    return out


def consistent_with_scan(u: np.ndarray, v: np.ndarray, depth: np.ndarray, own_depth: np.ndarray, *,
                         window: tuple[int, int] = (9, 5), rel: float = 0.05, abs_m: float = 0.3) -> np.ndarray:
    """Which points of a neighbouring scan, moved into frame t, agree with frame t's own scan.

    A point at pixel ``(u, v)`` with depth ``d`` agrees when frame t's own z-buffered scan has points in the
    ``window`` (rows, cols) around the pixel and ``d`` lies in ``[min - m, max + m]`` of their depths, with
    ``m = max(rel * d, abs_m)``. Between two laser rings of the own scan (4-6 rows apart at full resolution) a
    static surface lies between the rings' depths; a moving object seen elsewhere in the neighbour, or the
    background it uncovered, does not, and is dropped. A pixel with no own point nearby gives no evidence and
    drops the point.

    Args:
        u, v: ``(N,)`` integer pixel columns / rows inside ``own_depth``.
        depth: ``(N,)`` depths of the moved points, metres.
        own_depth: ``(H,W)`` z-buffered depth of frame t's own scan, metres, 0 = none.
        window: odd ``(rows, cols)`` window, pixels.
        rel, abs_m: margins (fraction of ``d``; metres).

    Returns:
        ``(N,)`` bool, True where the point agrees.
    """
    from scipy.ndimage import maximum_filter, minimum_filter

    valid = own_depth > 0
    lo = minimum_filter(np.where(valid, own_depth, np.inf).astype(np.float64), size=window, mode="constant",
                        cval=np.inf)
    hi = maximum_filter(np.where(valid, own_depth, 0.0).astype(np.float64), size=window, mode="constant", cval=0.0)
    lo, hi = lo[v, u], hi[v, u]
    m = np.maximum(rel * depth, abs_m)
    return (hi > 0) & (depth >= lo - m) & (depth <= hi + m)


# ---------------------------------------------------------------------------------------------- converter
def _find_drive(raw_root: Path, date: str | None, drive: str | None) -> tuple[Path, Path]:
    if not raw_root.is_dir():
        raise FileNotFoundError(f"{raw_root}: KITTI raw folder not found")
    dates = sorted(p.name for p in raw_root.iterdir() if p.is_dir() and _DATE_RE.match(p.name))
    if date is None:
        if len(dates) != 1:
            raise ValueError(f"{raw_root}: expected exactly one KITTI raw date folder (YYYY_MM_DD) or date=..., "
                             f"found {dates or 'none'}")
        date = dates[0]
    date_dir = raw_root / date
    if not date_dir.is_dir():
        raise FileNotFoundError(f"{date_dir}: date folder not found (available: {dates})")
    drives = sorted(p.name for p in date_dir.iterdir() if p.is_dir() and _DRIVE_RE.match(p.name))
    if drive is None:
        if len(drives) != 1:
            raise ValueError(f"{date_dir}: expected exactly one <date>_drive_NNNN_sync folder or drive=..., "
                             f"found {drives or 'none'}")
        drive = drives[0]
    drive_dir = date_dir / drive
    if not drive_dir.is_dir():
        raise FileNotFoundError(f"{drive_dir}: drive folder not found (available: {drives})")
    return date_dir, drive_dir


def _frame_ids(drive_dir: Path) -> list[int]:
    img_dir = drive_dir / "image_02" / "data"
    velo_dir = drive_dir / "velodyne_points" / "data"
    for d in (img_dir, velo_dir):
        if not d.is_dir():
            raise FileNotFoundError(f"{d}: folder not found (KITTI raw layout: <drive>/image_02/data, "
                                    f"<drive>/velodyne_points/data)")
    imgs = {int(p.stem) for p in img_dir.glob("*.png") if p.stem.isdigit()}
    velos = {int(p.stem) for p in velo_dir.glob("*.bin") if p.stem.isdigit()}
    if imgs != velos:
        only_i, only_v = sorted(imgs - velos)[:5], sorted(velos - imgs)[:5]
        raise ValueError(f"{drive_dir}: image_02 and velodyne_points frames differ (images without a scan: "
                         f"{only_i}, scans without an image: {only_v})")
    if not imgs:
        raise ValueError(f"{img_dir}: no frames found")
    return sorted(imgs)


def _has_poses(date_dir: Path, drive_dir: Path) -> bool:
    return (drive_dir / "oxts" / "data").is_dir() and (date_dir / "calib_imu_to_velo.txt").is_file()


def _copy_timestamps(src: Path, dst: Path, last_id: int) -> None:
    """Copy a ``timestamps.txt`` up to line ``last_id`` (line i = frame i), checking that it has that many lines."""
    lines = [ln for ln in src.read_text().splitlines() if ln.strip()]
    if len(lines) <= last_id:
        raise BadFileError(f"{src}: {len(lines)} timestamps, expected at least {last_id + 1} (one line per frame, "
                           f"frames 0..{last_id})")
    read_timestamps(src)  # every line parses
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text("\n".join(lines[:last_id + 1]) + "\n")


def _merge_calibration(path: Path, entries: list[tuple[str, Any]]) -> list[tuple[str, Any]]:
    """The entries to write into a date's calibration file that another drive of the same date may already have
    written: keys in both must agree (numbers to 1e-9 relative), keys only in the old file are kept (appended)."""
    if not path.is_file():
        return entries
    old = read_calib_file(path)
    new_keys = {k for k, _ in entries}
    for key, value in entries:
        if key not in old:
            continue
        a = (np.asarray(value, dtype=np.float64).ravel() if not isinstance(value, str)
             else np.array(value.split()))
        b = np.array(old[key].split())
        try:
            same = a.shape == b.shape and np.allclose(np.asarray(a, dtype=np.float64), b.astype(np.float64),
                                                      rtol=1e-9, atol=1e-12)
        except ValueError:  # text (calib_time)
            same = list(a) == list(b)
        if not same:
            raise ValueError(f"{path}: calibration key {key!r} differs from the one another drive of this date wrote "
                             f"({old[key]!r}); a date folder holds one calibration. Convert into another out_root")
    return entries + [(k, v) for k, v in old.items() if k not in new_keys]


def convert_kitti_raw(raw_root: str | Path, out_root: str | Path, *, date: str | None = None,
                      drive: str | None = None, split: str = "val",
                      crop: tuple[int, int] | None = (352, 1232), downscale: float = 5.5,
                      sparse_rings_every: int = 2, ring_offset: int = 0,
                      outlier_window: tuple[int, int] = (9, 9), outlier_rel: float = 0.3,
                      outlier_abs_m: float = 1.0, filter_sparse: bool = False,
                      frames: list[int] | None = None, seam_azimuth_deg: float = 0.0,
                      wrap_jump_deg: float = 10.0, accumulate: int | None = None,
                      accumulate_window: tuple[int, int] = ACCUMULATE_DEFAULTS["window"],
                      accumulate_rel: float = ACCUMULATE_DEFAULTS["rel"],
                      accumulate_abs_m: float = ACCUMULATE_DEFAULTS["abs_m"],
                      summary_name: str | None = "conversion_summary.json") -> dict[str, Any]:
    """Convert one KITTI raw drive into the KITTI depth-completion layout (see the module docstring).

    Args:
        raw_root: KITTI raw root holding ``<date>/calib_*.txt`` and ``<date>/<drive>/{image_02,velodyne_points}``
            (and, for poses, ``<drive>/oxts`` and ``<date>/calib_imu_to_velo.txt``).
        out_root: output root (created); files already there are overwritten, except a date's calibration, which
            another drive of the same date may share: its keys must agree (else an error) and are merged.
        date: date folder (default: the only one under ``raw_root``).
        drive: drive folder (default: the only one under the date).
        split: output split, ``"val"`` or ``"train"``.
        crop: ``(H, W)`` bottom crop, horizontally centred (left offset ``(W0 - W) // 2``), applied before the
            downscale; ``None`` keeps the full image.
        downscale: factor f > 0 (may be fractional): the output is ``(H/f, W/f)``, which must be whole numbers.
        sparse_rings_every: sparse input keeps laser rings with ``ring % k == ring_offset``.
        ring_offset: see ``sparse_rings_every``.
        outlier_window: ``(rows, cols)`` full-resolution window of the parallax-outlier rule.
        outlier_rel: relative depth margin of the rule (:func:`parallax_outliers`).
        outlier_abs_m: absolute depth margin of the rule, metres.
        filter_sparse: also remove the parallax outliers from the sparse input (KITTI's velodyne_raw keeps them).
        frames: frame ids to convert (default: all).
        seam_azimuth_deg, wrap_jump_deg: ring recovery
            (:func:`~metacomp_lite.method.sparsify.ring_ids_from_scan_order`).
        accumulate: ground truth from the scans of the ``k`` neighbouring frames on each side (``2k + 1`` scans,
            fewer at the ends of the drive), moved into frame t with the OXTS camera poses
            (:func:`metacomp_lite.method.data.oxts.drive_camera_poses`), each neighbour's points kept only where they
            agree with frame t's own scan (:func:`consistent_with_scan`), then the parallax-outlier rule on the union.
            0: the frame's own scan only. None: ``ACCUMULATE_DEFAULTS["k"]`` when the drive has OXTS packets and
            ``calib_imu_to_velo.txt``, else 0 (the summary records the k used). The sparse input is always the
            frame's own scan.
        accumulate_window, accumulate_rel, accumulate_abs_m: the consistency check (:func:`consistent_with_scan`;
            full-resolution pixels, fraction, metres).
        summary_name: file name (under ``out_root``) of the JSON summary; None writes none.

    Returns:
        A summary dict (also written as JSON): ``K`` (3x3 of the output), ``size`` (H, W), ``crop_offsets``
        (top, left), ``accumulate`` (k and the consistency rule), ``totals`` and ``frames``: one dict per frame
        with point counts (``points``, ``in_image``, ``zbuffered``, ``outliers``, ``rings``; with k > 0
        ``scans``, ``neighbour_points``, ``neighbour_kept``), ``gt_density``/``sparse_density`` (fractions of
        output pixels), the gt depth range in metres, ``partial_sweep`` (fewer rings than the drive's median) and,
        with k > 0, ``gt_single_density`` and ``single_vs_accumulated_rmse_m`` (the single-scan ground truth
        against the accumulated one on the pixels both have).
    """
    raw_root, out_root = Path(raw_root), Path(out_root)
    if split not in ("train", "val"):
        raise ValueError(f"split must be 'train' or 'val', got {split!r}")
    date_dir, drive_dir = _find_drive(raw_root, date, drive)
    date_name, drive_name = date_dir.name, drive_dir.name
    calib = load_raw_calibration(date_dir)
    w0, h0 = (int(round(x)) for x in calib["S_rect_02"])
    all_ids = _frame_ids(drive_dir)
    ids = all_ids
    if frames is not None:
        missing = sorted(set(frames) - set(ids))
        if missing:
            raise ValueError(f"{drive_dir}: frames {missing[:5]} not found")
        ids = sorted(set(frames))
    has_poses = _has_poses(date_dir, drive_dir)
    k_acc = (int(ACCUMULATE_DEFAULTS["k"]) if has_poses else 0) if accumulate is None else int(accumulate)
    if k_acc < 0:
        raise ValueError(f"accumulate must be >= 0, got {accumulate}")
    if k_acc and not has_poses:
        raise FileNotFoundError(f"{drive_dir}: accumulate={k_acc} needs the OXTS packets ({drive_dir / 'oxts' / 'data'}) "
                                f"and {date_dir / 'calib_imu_to_velo.txt'}; use accumulate=0 for single-scan ground "
                                f"truth")
    if has_poses:
        pose_ids, poses = drive_camera_poses(date_dir, drive_dir, all_ids)
        pose_of = dict(zip(pose_ids, poses))
        V = velo_to_camera(date_dir)
        V_inv = np.linalg.inv(V)

    ch, cw = (h0, w0) if crop is None else (int(crop[0]), int(crop[1]))
    if ch > h0 or cw > w0:
        raise ValueError(f"crop {ch}x{cw} is larger than the {h0}x{w0} image (S_rect_02 of "
                         f"{date_dir / 'calib_cam_to_cam.txt'})")
    top, left = h0 - ch, (w0 - cw) // 2
    f = float(downscale)
    if not f > 0:
        raise ValueError(f"downscale must be > 0, got {downscale}")
    ho, wo = ch / f, cw / f
    if abs(ho - round(ho)) > 1e-6 or abs(wo - round(wo)) > 1e-6:
        raise ValueError(f"crop {ch}x{cw} / downscale {f} = {ho:g}x{wo:g} is not a whole number of pixels")
    ho, wo = int(round(ho)), int(round(wo))
    A = crop_resize_matrix(top, left, 1.0 / f)
    M_full = velo_to_image_matrix(calib)
    M_out = A @ M_full
    P_out = A @ calib["P_rect_02"]

    depth_dirs = {
        "sparse": out_root / "data_depth_velodyne" / split / drive_name / "proj_depth" / "velodyne_raw" / "image_02",
        "gt": out_root / "data_depth_annotated" / split / drive_name / "proj_depth" / "groundtruth" / "image_02",
    }
    img_out_dir = out_root / "raw" / date_name / drive_name / "image_02" / "data"
    velo_path = lambda fid: drive_dir / "velodyne_points" / "data" / f"{fid:010d}.bin"  # noqa: E731
    scans: dict[int, np.ndarray] = {}

    def scan(fid: int) -> np.ndarray:
        if fid not in scans:
            scans[fid] = read_velodyne_bin(velo_path(fid))
        return scans[fid]

    stats = []
    for fid in ids:
        name = f"{fid:010d}"
        img_path = drive_dir / "image_02" / "data" / f"{name}.png"
        img = read_image_file(img_path)
        if img.shape[:2] != (h0, w0):
            raise ValueError(f"{img_path}: image is {img.shape[0]}x{img.shape[1]} but S_rect_02 says {h0}x{w0}")
        pts = scan(fid)
        rings = ring_ids_from_scan_order(pts, seam_azimuth_deg=seam_azimuth_deg, wrap_jump_deg=wrap_jump_deg)

        # Full resolution: projection, z-buffer, parallax outliers.
        idx, u, v, d = project_points(pts, M_full, h0, w0)
        zimg, win = zbuffer(u, v, d, h0, w0)
        out_mask = parallax_outliers(zimg, window=outlier_window, rel=outlier_rel, abs_m=outlier_abs_m)
        is_outlier = out_mask[v[win], u[win]]
        gt_single = pts[idx[win[~is_outlier]]]
        extra: dict[str, Any] = {}
        if k_acc:
            # Neighbouring scans moved into this frame's Velodyne frame, checked against its own scan.
            T_t = np.linalg.inv(pose_of[fid])
            pool, pu, pv, pd = [pts[idx]], [u], [v], [d]
            n_nb = n_kept = used = 0
            for s in range(fid - k_acc, fid + k_acc + 1):
                if s == fid or s not in pose_of:
                    continue
                q = transform_points(scan(s), V_inv @ T_t @ pose_of[s] @ V)
                j, qu, qv, qd = project_points(q, M_full, h0, w0)
                ok = consistent_with_scan(qu, qv, qd, zimg, window=accumulate_window, rel=accumulate_rel,
                                          abs_m=accumulate_abs_m)
                used += 1
                n_nb += len(j)
                n_kept += int(ok.sum())
                pool.append(q[j[ok]])
                pu.append(qu[ok]), pv.append(qv[ok]), pd.append(qd[ok])
            all_pts = np.concatenate(pool)
            au, av, ad = np.concatenate(pu), np.concatenate(pv), np.concatenate(pd)
            zacc, awin = zbuffer(au, av, ad, h0, w0)
            acc_out = parallax_outliers(zacc, window=outlier_window, rel=outlier_rel, abs_m=outlier_abs_m)
            acc_outlier = acc_out[av[awin], au[awin]]
            gt_pts = all_pts[awin[~acc_outlier]]
            extra = {"scans": used + 1, "neighbour_points": int(n_nb), "neighbour_kept": int(n_kept),
                     "zbuffered_accumulated": int(len(awin)), "outliers_accumulated": int(acc_outlier.sum())}
        else:
            gt_pts = gt_single
        ring_keep = (rings[idx] % int(sparse_rings_every)) == int(ring_offset)
        if filter_sparse:
            keep = np.zeros(len(idx), dtype=bool)
            keep[win[~is_outlier]] = True
            ring_keep &= keep
        sparse_idx = idx[ring_keep]

        # Output resolution: re-project the kept points with the adjusted matrix and z-buffer them.
        maps = {}
        for key, sel in (("gt", gt_pts), ("sparse", pts[sparse_idx])):
            j, uo, vo, do = project_points(sel, M_out, ho, wo)
            maps[key], _ = zbuffer(uo, vo, do, ho, wo)
            write_depth_png(depth_dirs[key] / f"{name}.png", maps[key], scale=256.0)
        if k_acc:
            j, uo, vo, do = project_points(gt_single, M_out, ho, wo)
            single, _ = zbuffer(uo, vo, do, ho, wo)
            both = (single > 0) & (maps["gt"] > 0)
            extra["gt_single_density"] = float((single > 0).mean())
            extra["single_vs_accumulated_rmse_m"] = (float(np.sqrt(np.mean((single[both] - maps["gt"][both]) ** 2)))
                                                     if both.any() else 0.0)

        crop_img = img[top:top + ch, left:left + cw]
        small = crop_img if (ho, wo) == (ch, cw) else cv2.resize(crop_img, (wo, ho), interpolation=cv2.INTER_AREA)
        img_out_dir.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(img_out_dir / f"{name}.png"), small):
            raise OSError(f"{img_out_dir / (name + '.png')}: could not write the image")

        gt = maps["gt"]
        stats.append({
            "frame": fid, "points": int(len(pts)), "rings": int(rings.max() + 1) if len(rings) else 0,
            "in_image": int(len(idx)), "zbuffered": int(len(win)), "outliers": int(is_outlier.sum()),
            "gt_points": int(len(gt_pts)), "sparse_points": int(len(sparse_idx)),
            "gt_density": float((gt > 0).mean()), "sparse_density": float((maps["sparse"] > 0).mean()),
            "gt_min_m": float(gt[gt > 0].min()) if (gt > 0).any() else 0.0,
            "gt_max_m": float(gt.max()), **extra,
        })
        for old in [s for s in scans if s < fid - k_acc]:  # keep only the scans later frames still need
            del scans[old]

    # A partial sweep (fewer rings than the drive's usual count, e.g. the snippet's last frame) still converts;
    # it is flagged so that a reader of the summary knows why its lower image part is empty.
    usual = int(np.median([s["rings"] for s in stats]))
    for s in stats:
        s["partial_sweep"] = bool(s["rings"] < usual)

    # Calibration: P_rect_02 / S_rect_02 adjusted, the other keys copied (merged with another drive's of the date).
    out_date = out_root / "raw" / date_name
    entries = []
    for key, text in calib["cam_to_cam"].items():
        if key == "P_rect_02":
            entries.append((key, P_out))
        elif key == "S_rect_02":
            entries.append((key, np.array([wo, ho], dtype=np.float64)))
        else:
            entries.append((key, text))
    c2c_out = out_date / "calib_cam_to_cam.txt"
    write_calib_file(c2c_out, _merge_calibration(c2c_out, entries))
    v2c_out = out_date / "calib_velo_to_cam.txt"
    write_calib_file(v2c_out, _merge_calibration(v2c_out, list(read_calib_file(date_dir / "calib_velo_to_cam.txt")
                                                           .items())))
    timing: dict[str, Any] = {}
    if has_poses:
        # The poses' sources travel with the frames (KITTI raw layout), so that readers can rebuild the poses.
        i2v_out = out_date / "calib_imu_to_velo.txt"
        write_calib_file(i2v_out, _merge_calibration(i2v_out, list(read_calib_file(date_dir / "calib_imu_to_velo.txt")
                                                               .items())))
        oxts_out = out_root / "raw" / date_name / drive_name / "oxts"
        (oxts_out / "data").mkdir(parents=True, exist_ok=True)
        for fid in ids:
            shutil.copyfile(drive_dir / "oxts" / "data" / f"{fid:010d}.txt", oxts_out / "data" / f"{fid:010d}.txt")
        if (drive_dir / "oxts" / "dataformat.txt").is_file():
            shutil.copyfile(drive_dir / "oxts" / "dataformat.txt", oxts_out / "dataformat.txt")
    for sub, stamp in (("oxts", "timestamps.txt"), ("image_02", "timestamps.txt"),
                       ("velodyne_points", "timestamps.txt"), ("velodyne_points", "timestamps_start.txt"),
                       ("velodyne_points", "timestamps_end.txt")):
        src = drive_dir / sub / stamp
        if src.is_file() and (sub != "oxts" or has_poses):
            _copy_timestamps(src, out_root / "raw" / date_name / drive_name / sub / stamp, max(ids))
    if has_poses and (drive_dir / "image_02" / "timestamps.txt").is_file() \
            and (drive_dir / "oxts" / "timestamps.txt").is_file():
        dt = _stamp_offsets_ms(drive_dir / "oxts" / "timestamps.txt", drive_dir / "image_02" / "timestamps.txt", ids)
        timing = {"oxts_minus_image_ms": {"min": float(dt.min()), "mean": float(dt.mean()), "max": float(dt.max())}}
    acc_frames = [s for s in stats if "single_vs_accumulated_rmse_m" in s]
    summary = {
        "date": date_name, "drive": drive_name, "split": split, "size": [ho, wo], "crop": [ch, cw],
        "crop_offsets": [top, left], "downscale": f, "K": P_out[:, :3].tolist(), "P_rect_02": P_out.tolist(),
        "sparse_rings_every": int(sparse_rings_every), "ring_offset": int(ring_offset),
        "outlier_rule": {"window": list(outlier_window), "rel": float(outlier_rel), "abs_m": float(outlier_abs_m),
                         "filter_sparse": bool(filter_sparse)},
        "accumulate": {"k": k_acc, "poses": "oxts" if has_poses else None, "window": list(accumulate_window),
                       "rel": float(accumulate_rel), "abs_m": float(accumulate_abs_m)},
        "calibration_keys": [k for k, _ in entries],
        **({"timing": timing} if timing else {}),
        "totals": {
            "frames": len(stats),
            "zbuffered": int(sum(s["zbuffered"] for s in stats)),
            "outliers": int(sum(s["outliers"] for s in stats)),
            "outlier_fraction": float(sum(s["outliers"] for s in stats) / max(1, sum(s["zbuffered"] for s in stats))),
            "gt_density_mean": float(np.mean([s["gt_density"] for s in stats])),
            "sparse_density_mean": float(np.mean([s["sparse_density"] for s in stats])),
            "partial_sweeps": [s["frame"] for s in stats if s["partial_sweep"]],
            **({"gt_single_density_mean": float(np.mean([s["gt_single_density"] for s in acc_frames])),
                "single_vs_accumulated_rmse_m_mean": float(np.mean([s["single_vs_accumulated_rmse_m"]
                                                                    for s in acc_frames])),
                "neighbour_kept_fraction": float(sum(s["neighbour_kept"] for s in acc_frames)
                                                 / max(1, sum(s["neighbour_points"] for s in acc_frames)))}
               if acc_frames else {}),
        },
        "frames": stats,
    }
    if summary_name:
        atomic.write_json(out_root / summary_name, summary)
    return summary


def _stamp_offsets_ms(a: Path, b: Path, ids: list[int]) -> np.ndarray:
    """Per-frame ``a - b`` of two timestamps files (line i = frame i), milliseconds."""
    def parse(p: Path) -> np.ndarray:
        lines = [ln.strip() for ln in p.read_text().splitlines() if ln.strip()]
        return np.array([np.datetime64(lines[i].replace(" ", "T"), "ns") for i in ids])
    return (parse(a) - parse(b)).astype(np.int64) * 1e-6


def main(argv: list[str] | None = None) -> int:
    """``python -m data_prep.kitti_raw --raw DIR --out DIR [--split val] [--crop H W] [--downscale F] ...``."""
    import argparse
    import json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--raw", required=True, help="KITTI raw root holding <date>/ (calib files, <drive>_sync/)")
    ap.add_argument("--out", required=True, help="output root (KITTI depth-completion layout)")
    ap.add_argument("--date", default=None)
    ap.add_argument("--drive", default=None)
    ap.add_argument("--split", default="val", choices=("train", "val"))
    ap.add_argument("--crop", type=int, nargs=2, default=(352, 1232), metavar=("H", "W"))
    ap.add_argument("--downscale", type=float, default=5.5)
    ap.add_argument("--sparse-rings-every", type=int, default=2)
    ap.add_argument("--ring-offset", type=int, default=0)
    ap.add_argument("--accumulate", type=int, default=None,
                    help="ground truth from the scans of k neighbours on each side (default: "
                         f"{ACCUMULATE_DEFAULTS['k']} when the drive has OXTS, else 0)")
    ap.add_argument("--summary-name", default="conversion_summary.json",
                    help="JSON summary file under --out (one per drive when several share a tree)")
    args = ap.parse_args(argv)
    s = convert_kitti_raw(args.raw, args.out, date=args.date, drive=args.drive, split=args.split,
                          crop=tuple(args.crop), downscale=args.downscale,
                          sparse_rings_every=args.sparse_rings_every, ring_offset=args.ring_offset,
                          accumulate=args.accumulate, summary_name=args.summary_name)
    print(json.dumps({k: s[k] for k in ("drive", "size", "crop_offsets", "K", "accumulate", "totals")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
