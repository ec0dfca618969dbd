"""The kitti-like target domain, written in the KITTI depth-completion layout (docs/data_layouts.md).

Different layouts, palettes and textures from the vkitti-like source (narrower streets, brick houses
with setbacks, hedges and many trees), camera at 1.65 m, sensor effects (exposure drift, slight blur,
Gaussian noise), a few independently moving cars, and sparse depth from a simulated 64-ring LiDAR
mounted off the camera centre. Ground truth is "semi-dense": the exact rendered z-depth at pixels inside
the LiDAR's vertical field of view, at most ``gt_max_depth`` metres away, and not sky.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from . import driving as dv
from . import lidar as ld
from .camera_paths import driving_path, smooth_signal
from .render import render_geometry
from .scene import camera_rays
from .shading import Condition, render_condition
from .writers import (atomic_write_bytes, atomic_write_text, depth_to_u16, encode_png_rgb, encode_png_u16,
                      float_rgb_to_uint8)

DATE = "2000_01_01"

#: daylight of the target domain (a hazier sky and a different sun than the source's clone)
KITTI_LIGHT = Condition("kitti", 38.0, 0.0, (0.78, 0.76, 0.70), (0.44, 0.45, 0.48),
                        (0.50, 0.60, 0.78), (0.82, 0.85, 0.88), fog_color=(0.80, 0.83, 0.86),
                        fog_density=0.004)

_DOMAIN = 2  # seed-sequence tag of this domain


def drive_name(number: int, date: str = DATE) -> str:
    """KITTI drive folder name, e.g. ``2000_01_01_drive_0001_sync``."""
    return f"{date}_drive_{number:04d}_sync"


def _calib_cam_to_cam(K: np.ndarray, height: int, width: int, baselines) -> str:
    """KITTI raw ``calib_cam_to_cam.txt`` text for four rectified cameras sharing K.

    Camera i sits at ``-baselines[i]`` metres along x of camera 0, so ``P_rect_0i = K [I | (b_i, 0, 0)]``
    (KITTI's convention: the 4th column is ``K @ (b_i, 0, 0)``)."""
    def f(vals):
        return " ".join(f"{float(v):.6e}" for v in np.ravel(vals))

    lines = ["calib_time: 01-Jan-2000 00:00:00", f"corner_dist: {f([0.0995])}"]
    for i, b in enumerate(baselines):
        P = np.zeros((3, 4))
        P[:, :3] = K
        P[:, 3] = K @ np.array([b, 0.0, 0.0])
        lines += [f"S_0{i}: {f([width, height])}", f"K_0{i}: {f(K)}", f"D_0{i}: {f(np.zeros(5))}",
                  f"R_0{i}: {f(np.eye(3))}", f"T_0{i}: {f([b, 0.0, 0.0])}",
                  f"S_rect_0{i}: {f([width, height])}", f"R_rect_0{i}: {f(np.eye(3))}",
                  f"P_rect_0{i}: {f(P)}"]
    return "\n".join(lines) + "\n"


def _calib_velo_to_cam(R: np.ndarray, T: np.ndarray) -> str:
    def f(vals):
        return " ".join(f"{float(v):.6e}" for v in np.ravel(vals))

    return (f"calib_time: 01-Jan-2000 00:00:00\nR: {f(R)}\nT: {f(T)}\n"
            f"delta_f: {f([0.0, 0.0])}\ndelta_c: {f([0.0, 0.0])}\n")


#: baselines of cameras 0..3 (metres) as in KITTI: image_02 is 0.06 m left of camera 0
CAMERA_BASELINES = (0.0, -0.54, 0.06, -0.47)


def velo_to_cam0(offset) -> tuple:
    """R (3x3) and T (3,) of ``calib_velo_to_cam.txt``: ``X_cam0 = R X_velo + T``, for a LiDAR at
    ``offset`` (metres) in the image_02 camera frame (camera 0 = image_02 moved by -0.06 m in x)."""
    T = np.asarray(offset, np.float64) - np.array([CAMERA_BASELINES[2], 0.0, 0.0])
    return ld.VELO_TO_CAM_ROTATION.copy(), T


class KittiVideo:
    """One kitti-like drive: world, camera path and per-frame rendering (in memory).

    Args:
        seed: the generator's seed; number: the drive number (decorrelates drives).
        n_frames: number of frames; height, width: image size.
        moving_cars: number of independently moving cars.
        speed_range: camera speed range (m/frame).
    """

    def __init__(self, seed: int, number: int, n_frames: int, height: int, width: int, *,
                 moving_cars: int = 4, speed_range=(0.3, 1.5)):
        self.height, self.width, self.n_frames = height, width, n_frames
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), _DOMAIN, int(number)]))
        self.style = dv.KITTI_STYLE
        length = speed_range[1] * n_frames
        probe = np.random.default_rng(np.random.SeedSequence([int(seed), _DOMAIN, int(number), 1]))
        self.world = dv.build_driving_world(rng, self.style, s_min=-40.0, s_max=length + 280.0,
                                            n_movers=moving_cars, mover_frames=n_frames,
                                            cam_s_range=(0.0, 0.6 * length),
                                            cam_max_speed=speed_range[1])
        self.poses, self.s = driving_path(probe, self.world.road, n_frames, height=self.style.cam_height,
                                          lane_offset=self.style.lane_width / 2, speed_range=speed_range)
        self.K = dv.intrinsics_for(self.style, height, width)
        self.rays = camera_rays(self.K, height, width)
        self.gain = np.exp(0.08 * smooth_signal(probe, n_frames, min_period=20, max_period=90))
        self.frame_seed = int(probe.integers(2**31))

    def prims(self, k: int):
        """Primitives of frame index k (0-based)."""
        return self.world.prims_at(k, self.s[k])

    def render(self, k: int, lidar_cfg: ld.LidarConfig, *, gt_max_depth: float = 80.0,
               noise_std: float = 0.01, blur_sigma: float = 0.6):
        """Render frame index k.

        Returns:
            dict with ``image`` (H, W, 3) uint8, ``depth`` (H, W) float32 dense z-depth (inf = sky),
            ``gt`` (H, W) float32 semi-dense ground truth (0 = invalid), ``sparse`` (H, W) float32
            LiDAR depth (0 = none), ``lidar`` stats, ``pose`` (4, 4) camera-to-world.
        """
        prims = self.prims(k)
        fr = render_geometry(prims, self.world.materials, self.world.noise, self.K, self.poses[k],
                             self.height, self.width, rays=self.rays,
                             ground_fn=self.world.ground_fn(self.poses[k], self.s[k]))
        img = render_condition(fr.albedo, fr.normal, fr.sky, fr.ray_range, fr.dirs_unit, KITTI_LIGHT,
                               base_azimuth_deg=self.world.sun_azimuth)
        rng = np.random.default_rng(np.random.SeedSequence([self.frame_seed, k]))
        gain = self.gain[k] * np.exp(0.01 * rng.standard_normal())
        img = img * np.float32(gain)
        if blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
        if noise_std > 0:
            img = img + rng.normal(0.0, noise_std, img.shape).astype(np.float32)
        image = float_rgb_to_uint8(np.clip(img, 0.0, 1.0))
        sparse, stats = ld.simulate_lidar(prims, self.poses[k], self.K, self.height, self.width, lidar_cfg)
        fov = ld.lidar_fov_mask(fr.hits.point, self.poses[k], lidar_cfg)
        valid = ~fr.sky & (fr.depth <= gt_max_depth) & fov
        gt = np.where(valid, fr.depth, 0.0).astype(np.float32)
        return {"image": image, "depth": fr.depth, "gt": gt, "sparse": sparse, "lidar": stats,
                "pose": self.poses[k]}


def resolve_lidar(videos, height: int, width: int, K: np.ndarray, *, rings=None, azimuth_step=None,
                  target_density: float = 0.05, offset=(0.06, -0.08, -0.27), max_range: float = 100.0,
                  calibrate: bool = True, sample_frames: int = 4) -> ld.LidarConfig:
    """The LiDAR configuration of a run: defaults per resolution, overridden by ``rings`` (a stride
    k or a sequence of ring indices) and ``azimuth_step`` (degrees); when the step is not given and
    ``calibrate`` is set, it is rescaled on a few frames of the first videos to hit ``target_density``.
    """
    cfg = ld.default_lidar_config(height, width, K, target_density=target_density, offset=offset,
                                  max_range=max_range)
    if rings is not None:
        if isinstance(rings, (int, np.integer)):
            if rings < 1:
                raise ValueError(f"rings: a stride must be >= 1, got {rings}")
            ring_idx = tuple(range(0, 64, int(rings)))
        else:
            ring_idx = tuple(sorted(int(r) for r in rings))
            if not ring_idx or ring_idx[0] < 0 or ring_idx[-1] > 63 or len(set(ring_idx)) != len(ring_idx):
                raise ValueError(f"rings: expected distinct indices in 0..63, got {rings}")
        # keep the density target with the new ring set
        cfg = ld.LidarConfig(rings=ring_idx,
                             azimuth_step_deg=cfg.azimuth_step_deg * len(ring_idx) / len(cfg.rings),
                             offset=cfg.offset, max_range=max_range)
    if azimuth_step is not None:
        if azimuth_step <= 0:
            raise ValueError(f"azimuth_step must be > 0 degrees, got {azimuth_step}")
        return ld.LidarConfig(rings=cfg.rings, azimuth_step_deg=float(azimuth_step), offset=cfg.offset,
                              max_range=max_range)
    if not calibrate or not videos:
        return cfg
    samples = []
    for video in videos[:2]:
        for k in np.linspace(0, video.n_frames - 1, max(1, sample_frames // 2)).round().astype(int):
            samples.append((video, int(k)))

    def measure(c):
        dens = [ld.simulate_lidar(v.prims(k), v.poses[k], v.K, height, width, c)[1]["points"]
                for v, k in samples]
        return float(np.mean(dens)) / (height * width)

    return ld.calibrate_azimuth_step(cfg, measure, target_density)


def generate_kitti(root, *, height: int, width: int, videos: dict, seed: int = 0, rings=None,
                   azimuth_step: float | None = None, target_density: float = 0.05,
                   lidar_offset=(0.06, -0.08, -0.27), lidar_max_range: float = 100.0,
                   gt_max_depth: float = 80.0, moving_cars: int = 4, noise_std: float = 0.01,
                   blur_sigma: float = 0.6, first_frame: int = 5, date: str = DATE) -> dict:
    """Render kitti-like drives into the KITTI depth-completion layout under ``root``.

    Args:
        root: output folder (``<root>/data_depth_velodyne``, ``data_depth_annotated``, ``raw``).
        height, width: image size (pixels).
        videos: ``{"train": [n_frames, ...], "val": [n_frames, ...]}``; one drive per entry, drives
            numbered 1, 2, ... across the splits in that order.
        seed: generator seed (the output is a deterministic function of all arguments).
        rings: LiDAR rings: None (per-resolution default), a stride k, or ring indices (0 = top).
        azimuth_step: LiDAR azimuth step (degrees); None: calibrated to ``target_density``.
        target_density: wanted fraction of pixels with a LiDAR point.
        lidar_offset: LiDAR origin in the image_02 camera frame (metres; x right, y down, z fwd).
        lidar_max_range: LiDAR maximum range (metres).
        gt_max_depth: ground truth is limited to this z-depth (metres).
        moving_cars: independently moving cars per drive.
        noise_std: Gaussian image noise (std, image in [0, 1]).
        blur_sigma: Gaussian blur of the image (pixels); 0 disables.
        first_frame: id of the first frame (KITTI-DC starts at 5).
        date: the date folder (synthetic: 2000_01_01).

    Returns:
        Summary dict: ``sequences`` (split, drive, frames), ``K``, ``lidar`` (rings, azimuth step),
        ``sparse_density`` and ``gt_density`` (means over frames), ``sparse_outlier_fraction`` (LiDAR
        points more than 5 % off the camera's dense depth at their pixel: sub-pixel projection on slanted
        surfaces and parallax), ``parallax_fraction`` (points farther than all 3x3 neighbours' depth:
        seen by the LiDAR past a foreground edge that hides them from the camera), ``bytes``,
        ``frames``, ``seconds``.
    """
    if height < 8 or width < 8:
        raise ValueError(f"generate_kitti: image size must be at least 8x8, got {height}x{width}")
    unknown = set(videos) - {"train", "val"}
    if unknown:
        raise ValueError(f"generate_kitti: videos has unknown splits {sorted(unknown)}; expected train/val")
    root = Path(root)
    t0 = time.perf_counter()
    plan = []
    number = 0
    for split in ("train", "val"):
        for n in videos.get(split, []):
            if int(n) < 1:
                raise ValueError(f"generate_kitti: a video needs at least 1 frame, got {n}")
            number += 1
            plan.append((split, number, int(n)))
    built = [KittiVideo(seed, num, n, height, width, moving_cars=moving_cars) for _, num, n in plan]
    K = dv.intrinsics_for(dv.KITTI_STYLE, height, width)
    cfg = resolve_lidar(built, height, width, K, rings=rings, azimuth_step=azimuth_step,
                        target_density=target_density, offset=lidar_offset, max_range=lidar_max_range)
    nbytes = 0
    raw = root / "raw" / date
    nbytes += atomic_write_text(raw / "calib_cam_to_cam.txt",
                                _calib_cam_to_cam(K, height, width, CAMERA_BASELINES))
    R, T = velo_to_cam0(cfg.offset)
    nbytes += atomic_write_text(raw / "calib_velo_to_cam.txt", _calib_velo_to_cam(R, T))
    sparse_d, gt_d, seqs, outliers, parallax = [], [], [], [], []
    frames = 0
    for (split, num, n), video in zip(plan, built):
        drive = drive_name(num, date)
        vel = root / "data_depth_velodyne" / split / drive / "proj_depth" / "velodyne_raw" / "image_02"
        ann = root / "data_depth_annotated" / split / drive / "proj_depth" / "groundtruth" / "image_02"
        img_dir = raw / drive / "image_02" / "data"
        for k in range(n):
            out = video.render(k, cfg, gt_max_depth=gt_max_depth, noise_std=noise_std,
                               blur_sigma=blur_sigma)
            name = f"{first_frame + k:010d}.png"
            nbytes += atomic_write_bytes(img_dir / name, encode_png_rgb(out["image"]))
            nbytes += atomic_write_bytes(vel / name, encode_png_u16(depth_to_u16(out["sparse"], 256.0)))
            nbytes += atomic_write_bytes(ann / name, encode_png_u16(depth_to_u16(out["gt"], 256.0)))
            sp = out["sparse"] > 0
            sparse_d.append(float(sp.mean()))
            gt_d.append(float((out["gt"] > 0).mean()))
            dense = out["depth"]
            both = sp & np.isfinite(dense)
            if both.any():
                sv, dv_ = out["sparse"][both], dense[both]
                outliers.append(float((np.abs(sv - dv_) / dv_ > 0.05).mean()))
                # occlusion parallax: the LiDAR point lies behind everything the camera sees around it
                hi = cv2.dilate(np.where(np.isfinite(dense), dense, 0.0).astype(np.float32), np.ones((3, 3)))
                parallax.append(float((sv > 1.05 * hi[both]).mean()))
            frames += 1
        seqs.append({"split": split, "drive": drive, "frames": n, "first_frame": first_frame})
    return {"sequences": seqs, "K": K.tolist(), "height": height, "width": width,
            "lidar": {"rings": list(cfg.rings), "azimuth_step_deg": cfg.azimuth_step_deg,
                      "offset": list(cfg.offset), "max_range": cfg.max_range},
            "sparse_density": float(np.mean(sparse_d)) if sparse_d else 0.0,
            "gt_density": float(np.mean(gt_d)) if gt_d else 0.0,
            "sparse_outlier_fraction": float(np.mean(outliers)) if outliers else 0.0,
            "parallax_fraction": float(np.mean(parallax)) if parallax else 0.0,
            "bytes": nbytes, "frames": frames, "seconds": time.perf_counter() - t0}
