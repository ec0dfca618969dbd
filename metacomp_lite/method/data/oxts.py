"""KITTI raw OXTS (GPS/IMU) packets -> camera poses, in the KITTI devkit's convention.

A KITTI raw drive holds one OXTS packet per frame, ``<drive>/oxts/data/<frame:010d>.txt`` (30 numbers, meaning
in ``oxts/dataformat.txt``; :data:`OXTS_FIELDS`), and the time of each packet in ``oxts/timestamps.txt``. The
devkit (``convertOxtsToPose.m``; pykitti's ``pose_from_oxts_packet``) turns a packet into the IMU's pose in a local
metric world frame:

* translation: Mercator projection of (lat, lon) with the scale ``s = cos(lat_0)`` of the **first** frame's
  latitude, ``tx = s * lon * pi * R / 180``, ``ty = s * R * ln(tan((90 + lat) * pi / 360))``, ``tz = alt``
  (``R`` = 6 378 137 m, the WGS-84 equatorial radius; metres; x east, y north, z up);
* rotation: ``Rz(yaw) . Ry(pitch) . Rx(roll)`` (radians; the IMU's x forward, y left, z up).

The camera is the rectified left colour camera (``image_02``, the one the depth maps are projected into):

``T_cam_imu = T_rect02_rect00 . R_rect_00 . T_cam0_velo . T_velo_imu``

with ``T_velo_imu`` from ``calib_imu_to_velo.txt`` (R, T), ``T_cam0_velo`` from ``calib_velo_to_cam.txt``,
``R_rect_00`` and ``P_rect_02 = K [I | t]`` (so ``t = K^-1 P_rect_02[:, 3]``, metres) from
``calib_cam_to_cam.txt``. This is the chain the converter projects the Velodyne points with
(``P_rect_02 . R_rect_00 . [R|T]``), so the poses and the depth maps share one camera. The camera pose of frame i
relative to the first frame is ``inv(T_w_cam_0) . T_w_cam_i`` with ``T_w_cam = T_w_imu . inv(T_cam_imu)``:
camera-to-world with the world = the first frame's camera (docs/architecture.md: OpenCV axes, x right, y down,
z forward; metres). The paper's ``T_{t->t-1}`` is then ``inv(pose_{t-1}) . pose_t``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .io import BadFileError, calib_array, check_finite, read_calib_file

__all__ = [
    "OXTS_FIELDS",
    "EARTH_RADIUS_M",
    "read_oxts_packets",
    "read_timestamps",
    "oxts_imu_poses",
    "rotation_rpy",
    "imu_to_camera",
    "velo_to_camera",
    "camera_poses",
    "drive_camera_poses",
    "relative_motion",
]

#: The 30 values of an OXTS packet, in file order (``oxts/dataformat.txt``); angles in rad, speeds in m/s.
OXTS_FIELDS = ("lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu", "ax", "ay", "az",
               "af", "al", "au", "wx", "wy", "wz", "wf", "wl", "wu", "pos_accuracy", "vel_accuracy", "navstat",
               "numsats", "posmode", "velmode", "orimode")
EARTH_RADIUS_M = 6378137.0


def read_oxts_packets(oxts_dir: str | os.PathLike, frames: list[int] | None = None) -> tuple[list[int], np.ndarray]:
    """Read the OXTS packets of one drive.

    Args:
        oxts_dir: the drive's ``oxts`` folder (holding ``data/<frame:010d>.txt``).
        frames: frame ids to read (default: every ``data/*.txt``, in frame order).

    Returns:
        ``(frame_ids, packets)``: the ids and a ``(N, 30)`` float64 array (columns :data:`OXTS_FIELDS`).

    Raises:
        FileNotFoundError: the folder or a packet file is missing.
        BadFileError: a packet does not hold 30 finite numbers.
    """
    data_dir = Path(oxts_dir) / "data"
    if not data_dir.is_dir():
        raise FileNotFoundError(f"{data_dir}: OXTS folder not found (KITTI raw layout: <drive>/oxts/data/"
                                f"<frame:010d>.txt)")
    if frames is None:
        frames = sorted(int(p.stem) for p in data_dir.glob("*.txt") if p.stem.isdigit() and len(p.stem) == 10)
        if not frames:
            raise FileNotFoundError(f"{data_dir}: no OXTS packets (<frame:010d>.txt) found")
    rows = []
    for fid in frames:
        path = data_dir / f"{int(fid):010d}.txt"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: OXTS packet not found")
        try:
            values = np.array([float(x) for x in path.read_text().split()], dtype=np.float64)
        except ValueError:
            raise BadFileError(f"{path}: OXTS packet is malformed (expected {len(OXTS_FIELDS)} numbers: "
                               f"{', '.join(OXTS_FIELDS[:6])}, ...)") from None
        if values.size != len(OXTS_FIELDS):
            raise BadFileError(f"{path}: OXTS packet holds {values.size} numbers, expected {len(OXTS_FIELDS)} "
                               f"({', '.join(OXTS_FIELDS[:6])}, ...)")
        check_finite(values, path, "OXTS packet")
        rows.append(values)
    return [int(f) for f in frames], np.stack(rows)


def read_timestamps(path: str | os.PathLike) -> np.ndarray:
    """Read a KITTI raw ``timestamps.txt`` (``YYYY-MM-DD hh:mm:ss.fffffffff`` a line, one per frame).

    Returns:
        ``(N,)`` float64 seconds since the first line (nanosecond resolution kept through ``datetime64[ns]``).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: timestamps file not found")
    lines = [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]
    if not lines:
        raise BadFileError(f"{path}: no timestamps (expected 'YYYY-MM-DD hh:mm:ss.fffffffff' lines)")
    try:
        stamps = np.array([np.datetime64(ln.replace(" ", "T"), "ns") for ln in lines])
    except ValueError:
        bad = next(ln for ln in lines if not _parses(ln))
        raise BadFileError(f"{path}: malformed timestamp {bad!r} (expected 'YYYY-MM-DD hh:mm:ss.fffffffff')") \
            from None
    return (stamps - stamps[0]).astype(np.int64) * 1e-9


def _parses(line: str) -> bool:
    try:
        np.datetime64(line.replace(" ", "T"), "ns")
        return True
    except ValueError:
        return False


def rotation_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``Rz(yaw) . Ry(pitch) . Rx(roll)`` (radians), the devkit's rotation of an OXTS packet, as a (3,3) array."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def oxts_imu_poses(packets: np.ndarray) -> np.ndarray:
    """IMU-to-world poses ``(N,4,4)`` of OXTS packets (devkit convention, module docstring), world = the local
    Mercator frame (metres) scaled by the first packet's latitude; not yet relative to the first frame."""
    packets = np.asarray(packets, dtype=np.float64)
    if packets.ndim != 2 or packets.shape[1] != len(OXTS_FIELDS):
        raise ValueError(f"packets must be (N, {len(OXTS_FIELDS)}), got {packets.shape}")
    scale = np.cos(np.radians(packets[0, 0]))
    out = np.tile(np.eye(4), (len(packets), 1, 1))
    for i, p in enumerate(packets):
        lat, lon, alt, roll, pitch, yaw = p[:6]
        out[i, 0, 3] = scale * lon * np.pi * EARTH_RADIUS_M / 180.0
        out[i, 1, 3] = scale * EARTH_RADIUS_M * np.log(np.tan((90.0 + lat) * np.pi / 360.0))
        out[i, 2, 3] = alt
        out[i, :3, :3] = rotation_rpy(roll, pitch, yaw)
    return out


def _rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def velo_to_camera(date_dir: str | os.PathLike) -> np.ndarray:
    """(4,4) Velodyne -> rectified ``image_02`` camera (metres): ``T_rect02_rect00 . R_rect_00 . [R|T]``."""
    date_dir = Path(date_dir)
    c2c_path, v2c_path = date_dir / "calib_cam_to_cam.txt", date_dir / "calib_velo_to_cam.txt"
    c2c, v2c = read_calib_file(c2c_path), read_calib_file(v2c_path)
    P = calib_array(c2c, "P_rect_02", c2c_path, (3, 4))
    K = P[:, :3]
    if not (K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1])):
        raise BadFileError(f"{c2c_path}: calibration key 'P_rect_02' does not hold K [I | t] (expected fx, fy > 0 "
                           f"and a last row 0 0 1 ...), got {P.ravel().tolist()}")
    r_rect = _rigid(calib_array(c2c, "R_rect_00", c2c_path, (3, 3)), np.zeros(3))
    rect02 = _rigid(np.eye(3), np.linalg.solve(K, P[:, 3]))
    velo = _rigid(calib_array(v2c, "R", v2c_path, (3, 3)), calib_array(v2c, "T", v2c_path, (3,)))
    return rect02 @ r_rect @ velo


def imu_to_camera(date_dir: str | os.PathLike) -> np.ndarray:
    """(4,4) IMU -> rectified ``image_02`` camera (metres), from the three calibration files of a date folder."""
    date_dir = Path(date_dir)
    i2v_path = date_dir / "calib_imu_to_velo.txt"
    i2v = read_calib_file(i2v_path)
    imu_to_velo = _rigid(calib_array(i2v, "R", i2v_path, (3, 3)), calib_array(i2v, "T", i2v_path, (3,)))
    return velo_to_camera(date_dir) @ imu_to_velo


def camera_poses(imu_poses: np.ndarray, T_cam_imu: np.ndarray) -> np.ndarray:
    """Camera-to-world poses ``(N,4,4)`` with the world = the first frame's camera (the first pose is the identity).

    Args:
        imu_poses: ``(N,4,4)`` IMU-to-world (:func:`oxts_imu_poses`).
        T_cam_imu: ``(4,4)`` IMU -> camera (:func:`imu_to_camera`).
    """
    imu = np.array(imu_poses, dtype=np.float64, copy=True)
    imu[:, :3, 3] -= imu[0, :3, 3]  # a world origin at the first frame: no cancellation of Mercator's ~1e6 m
    w_cam = imu @ np.linalg.inv(T_cam_imu)
    return np.linalg.inv(w_cam[0]) @ w_cam


def drive_camera_poses(date_dir: str | os.PathLike, drive_dir: str | os.PathLike,
                       frames: list[int] | None = None) -> tuple[list[int], np.ndarray]:
    """The ``image_02`` camera poses of a KITTI raw drive from its OXTS packets and its date's calibration.

    Args:
        date_dir: ``<date>`` folder with ``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt``, ``calib_imu_to_velo.txt``.
        drive_dir: ``<date>/<drive>`` folder holding ``oxts/data``.
        frames: frame ids (default: every packet); the first of them is the reference (identity) frame.

    Returns:
        ``(frame_ids, poses)``: ``(N,4,4)`` float64 camera-to-first-camera poses (metres).
    """
    ids, packets = read_oxts_packets(Path(drive_dir) / "oxts", frames)
    return ids, camera_poses(oxts_imu_poses(packets), imu_to_camera(date_dir))


def relative_motion(poses: np.ndarray) -> np.ndarray:
    """``T_{t->t-1} = inv(pose_{t-1}) . pose_t`` for t = 1..N-1, ``(N-1,4,4)``: maps points of camera t into camera
    t-1 (docs/architecture.md, ``T_t_to_s`` with s = t-1)."""
    poses = np.asarray(poses, dtype=np.float64)
    return np.linalg.inv(poses[:-1]) @ poses[1:]
