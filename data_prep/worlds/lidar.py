"""A simulated 64-ring rotating LiDAR (HDL-64E-like) mounted off the camera centre.

The LiDAR casts its own rays from its own origin into the same scene, its hit points are transformed into
the camera and projected (nearest pixel centre), and the nearest point per pixel is kept. Because the
LiDAR sits 0.27 m behind, 0.08 m above and 0.06 m to the right of the camera (as in KITTI), some points
that the LiDAR sees are hidden from the camera behind a nearer edge: the projected map shows rings and the
occlusion/parallax artefacts of KITTI's raw scans at object boundaries.

Frames: the LiDAR is aligned with the camera (same rotation); its origin in the camera frame (x right,
y down, z forward) is ``offset``. The KITTI Velodyne frame (x forward, y left, z up) differs from the
camera-style frame by the fixed permutation ``VELO_TO_CAM_ROTATION``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from metacomp_lite.method.sparsify import HDL64_ELEVATIONS_DEG, beam_azimuth_offsets_deg, scan_pattern

from .scene import Primitives, cast_spherical_grid

__all__ = ["HDL64_ELEVATIONS_DEG", "LidarConfig", "default_lidar_config", "simulate_lidar", "lidar_fov_mask",
           "calibrate_azimuth_step", "azimuths", "ring_azimuth_offsets", "lidar_pose", "VELO_TO_CAM_ROTATION"]

#: Rotation taking Velodyne coordinates (x fwd, y left, z up) to camera coordinates (x right, y down,
#: z fwd): x_cam = -y_velo, y_cam = -z_velo, z_cam = x_velo.
VELO_TO_CAM_ROTATION = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class LidarConfig:
    """Parameters of the simulated LiDAR.

    Attributes:
        rings: indices (0 = top) into ``HDL64_ELEVATIONS_DEG`` of the beams used.
        azimuth_step_deg: horizontal angle between two firings of a beam (degrees).
        offset: (3,) LiDAR origin in the camera frame (metres; x right, y down, z forward).
        min_range, max_range: returns outside [min_range, max_range] metres are dropped.
        azimuth_margin_deg: extra azimuth cast beyond the camera's horizontal field of view.
    """

    rings: tuple
    azimuth_step_deg: float
    offset: tuple = (0.06, -0.08, -0.27)
    min_range: float = 0.9
    max_range: float = 100.0
    azimuth_margin_deg: float = 4.0

    @property
    def elevations_deg(self) -> np.ndarray:
        return HDL64_ELEVATIONS_DEG[np.asarray(self.rings, np.int64)]


def default_lidar_config(height: int, width: int, K: np.ndarray, *, target_density: float = 0.05,
                         min_ring_gap_px: float = 2.0, offset=(0.06, -0.08, -0.27),
                         max_range: float = 100.0) -> LidarConfig:
    """Resolution-dependent default rings and azimuth step (before calibration).

    The ring stride k keeps neighbouring used rings at least ``min_ring_gap_px`` apart in the image
    (at full KITTI resolution k = 1: all 64 rings), and the azimuth step spreads the target number of
    points over the rings that fall inside the image.

    Args:
        height, width: image size.
        K: (3, 3) intrinsics.
        target_density: wanted fraction of pixels with a point.
        min_ring_gap_px: minimum vertical distance between used rings in the image (pixels).
        offset: LiDAR origin in the camera frame (metres).
        max_range: maximum range (metres).
    """
    rings, step = scan_pattern(height, width, K, target_density=target_density, min_ring_gap_px=min_ring_gap_px)
    return LidarConfig(rings=rings, azimuth_step_deg=step, offset=tuple(offset), max_range=max_range)


def lidar_pose(pose_cam: np.ndarray, offset) -> np.ndarray:
    """Camera-style LiDAR-to-world pose: the camera pose moved by ``offset`` (camera frame)."""
    T = np.eye(4)
    T[:3, 3] = offset
    return np.asarray(pose_cam, np.float64) @ T


def azimuths(K: np.ndarray, width: int, cfg: LidarConfig) -> np.ndarray:
    """Firing azimuths (radians, left positive, descending) covering the camera's horizontal view."""
    fx, cx = float(K[0, 0]), float(K[0, 2])
    left = np.rad2deg(np.arctan(cx / fx)) + cfg.azimuth_margin_deg
    right = np.rad2deg(np.arctan((width - 1 - cx) / fx)) + cfg.azimuth_margin_deg
    step = cfg.azimuth_step_deg
    # fixed firing grid (multiples of the step), as a spinning sensor fires at fixed angles
    k0, k1 = int(np.floor(-right / step)), int(np.ceil(left / step))
    az = np.arange(k1, k0 - 1, -1) * step
    az = az[(az > -89.0) & (az < 89.0)]
    return np.deg2rad(az)


def ring_azimuth_offsets(cfg: LidarConfig) -> np.ndarray:
    """Fixed per-beam azimuth offsets (radians, within +-0.4 of a step): a real HDL-64E's lasers fire
    at slightly different rotational angles, so the rings' points are not aligned in columns. The
    offset of beam i is a golden-ratio sequence in i (deterministic, independent of the subset)."""
    return np.deg2rad(beam_azimuth_offsets_deg(cfg.rings, cfg.azimuth_step_deg))


def simulate_lidar(prims: Primitives, pose_cam: np.ndarray, K: np.ndarray, height: int, width: int,
                   cfg: LidarConfig, *, ground: bool = True):
    """Project a simulated LiDAR sweep into the camera.

    Args:
        prims: the frame's primitives (world).
        pose_cam: (4, 4) camera-to-world pose.
        K: (3, 3) intrinsics; height, width: image size.
        cfg: the LiDAR configuration.
        ground: cast against the ground plane.

    Returns:
        sparse: (H, W) float32 z-depth in the camera (metres), 0 where no point;
        stats: dict with ``returns`` (LiDAR returns in range), ``in_image`` (projected into the image)
        and ``points`` (pixels with a point after keeping the nearest per pixel).
    """
    pose_l = lidar_pose(pose_cam, cfg.offset)
    el = np.deg2rad(cfg.elevations_deg)
    az = azimuths(K, width, cfg)
    hits = cast_spherical_grid(prims, pose_l, el, az, azimuth_offsets=ring_azimuth_offsets(cfg),
                               ground=ground, far=cfg.max_range, detail=False)
    t = hits.t.reshape(-1)
    ok = np.isfinite(t) & (t >= cfg.min_range)
    X = hits.point.reshape(-1, 3)[ok].astype(np.float64)
    E = np.linalg.inv(np.asarray(pose_cam, np.float64))
    Xc = X @ E[:3, :3].T + E[:3, 3]
    z = Xc[:, 2]
    front = z > 0.1
    Xc, z = Xc[front], z[front]
    u = np.rint(K[0, 0] * Xc[:, 0] / z + K[0, 2]).astype(np.int64)
    v = np.rint(K[1, 1] * Xc[:, 1] / z + K[1, 2]).astype(np.int64)
    inb = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    u, v, z = u[inb], v[inb], z[inb]
    buf = np.full(height * width, np.inf)
    np.minimum.at(buf, v * width + u, z)
    sparse = np.where(np.isfinite(buf), buf, 0.0).reshape(height, width).astype(np.float32)
    stats = {"returns": int(ok.sum()), "in_image": int(inb.sum()), "points": int((sparse > 0).sum())}
    return sparse, stats


def lidar_fov_mask(points_world: np.ndarray, pose_cam: np.ndarray, cfg: LidarConfig) -> np.ndarray:
    """Pixels whose 3-D point lies inside the LiDAR's full vertical field of view (all 64 beams,
    +2.0 to -24.8 degrees, widened by half a beam spacing), seen from the LiDAR origin.

    Args:
        points_world: (..., 3) world points (NaN where none).
        pose_cam: (4, 4) camera-to-world pose.
        cfg: the LiDAR configuration (for the mount offset).

    Returns:
        (...) bool.
    """
    E = np.linalg.inv(lidar_pose(pose_cam, cfg.offset))
    P = points_world.astype(np.float64) @ E[:3, :3].T + E[:3, 3]
    with np.errstate(invalid="ignore"):
        el = np.rad2deg(np.arctan2(-P[..., 1], np.hypot(P[..., 0], P[..., 2])))
        top = HDL64_ELEVATIONS_DEG[0] + 0.5 * 10.33 / 31.0
        bottom = HDL64_ELEVATIONS_DEG[-1] - 0.5 * 15.97 / 31.0
        return (el <= top) & (el >= bottom)


def calibrate_azimuth_step(cfg: LidarConfig, measure, target_density: float, *, iterations: int = 3,
                           tolerance: float = 0.05) -> LidarConfig:
    """Rescale the azimuth step until the measured density is within ``tolerance`` (relative) of
    ``target_density`` (density is close to inversely proportional to the step).

    Args:
        cfg: starting configuration.
        measure: ``f(cfg) -> density`` (mean fraction of pixels with a point on sample frames).
        target_density: wanted density.
        iterations: maximum number of rescalings.
        tolerance: relative tolerance.

    Returns:
        The calibrated configuration.
    """
    for _ in range(iterations):
        d = measure(cfg)
        if d <= 0:
            break
        if abs(d / target_density - 1.0) <= tolerance:
            break
        step = cfg.azimuth_step_deg * float(np.clip(d / target_density, 0.25, 4.0))
        cfg = replace(cfg, azimuth_step_deg=step)
    return cfg
