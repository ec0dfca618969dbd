"""The vkitti-like source domain, written in the Virtual KITTI 2 layout (docs/data_layouts.md).

Each scene is one static driving world and one camera path, rendered under the six conditions with
identical geometry: the camera rays are cast once per frame, the albedo is computed once, and only the
lighting / weather is applied six times. Depth is the z-depth in centimetres (uint16), 65535 at sky.
There is no LiDAR: the reader draws the sparse input at read time (binomial sampling, see
docs/data_layouts.md).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import driving as dv
from .camera_paths import driving_path
from .render import render_geometry
from .scene import camera_rays
from .shading import CONDITION_NAMES, CONDITIONS, render_condition
from .writers import (atomic_write_bytes, atomic_write_text, depth_to_u16, encode_jpg_rgb, encode_png_u16,
                      float_rgb_to_uint8, fmt_row)

INTRINSIC_HEADER = "frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]"
EXTRINSIC_HEADER = ("frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1")
_DOMAIN = 1


def intrinsic_text(K: np.ndarray, n_frames: int, camera: int = 0) -> str:
    """VKITTI2 ``intrinsic.txt``: header, then ``frame cameraID fx fy cx cy`` per frame."""
    rows = [INTRINSIC_HEADER]
    rows += [fmt_row([f, camera, K[0, 0], K[1, 1], K[0, 2], K[1, 2]]) for f in range(n_frames)]
    return "\n".join(rows) + "\n"


def extrinsic_text(poses_c2w: np.ndarray, camera: int = 0) -> str:
    """VKITTI2 ``extrinsic.txt``: header, then ``frame cameraID`` and the row-major 4x4
    **world-to-camera** matrix (the inverse of the camera-to-world pose) per frame."""
    rows = [EXTRINSIC_HEADER]
    for f, P in enumerate(poses_c2w):
        E = np.linalg.inv(P)
        E[np.abs(E) < 1e-12] = 0.0
        E[3] = (0.0, 0.0, 0.0, 1.0)
        rows.append(fmt_row([f, camera] + E.reshape(-1).tolist()))
    return "\n".join(rows) + "\n"


class VkittiScene:
    """One vkitti-like scene: static world and camera path (in memory).

    Args:
        seed: generator seed; number: the scene number (SceneNN).
        n_frames: frames; height, width: image size.
        speed_range: camera speed range (m/frame).
        moving_cars: independently moving cars (VKITTI2 has some; default 0 keeps the scene static).
        geometry: ``"vkitti"`` (the vkitti-like layout and camera) or ``"kitti"`` (the kitti-like layout and
            camera with the vkitti-like appearance: a clone of the target's geometry, as VKITTI is of KITTI).
    """

    def __init__(self, seed: int, number: int, n_frames: int, height: int, width: int, *,
                 speed_range=(0.3, 1.5), moving_cars: int = 0, geometry: str = "vkitti"):
        self.height, self.width, self.n_frames, self.number = height, width, n_frames, number
        self.style = _style(geometry)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), _DOMAIN, int(number)]))
        path_rng = np.random.default_rng(np.random.SeedSequence([int(seed), _DOMAIN, int(number), 1]))
        length = speed_range[1] * n_frames
        self.world = dv.build_driving_world(rng, self.style, s_min=-40.0, s_max=length + 280.0,
                                            n_movers=moving_cars, mover_frames=n_frames,
                                            cam_s_range=(0.0, 0.6 * length), cam_max_speed=speed_range[1])
        self.poses, self.s = driving_path(path_rng, self.world.road, n_frames, height=self.style.cam_height,
                                          lane_offset=self.style.lane_width / 2, speed_range=speed_range)
        self.K = dv.intrinsics_for(self.style, height, width)
        self.rays = camera_rays(self.K, height, width)
        self.frame_seed = int(path_rng.integers(2**31))

    def geometry(self, k: int):
        """Cast frame index k once: the FrameRender shared by all conditions."""
        return render_geometry(self.world.prims_at(k, self.s[k]), self.world.materials, self.world.noise,
                               self.K, self.poses[k], self.height, self.width, rays=self.rays,
                               ground_fn=self.world.ground_fn(self.poses[k], self.s[k]))

    def shade(self, fr, k: int, condition: str) -> np.ndarray:
        """Image (H, W, 3) float32 in [0, 1] of a FrameRender under a condition."""
        rng = np.random.default_rng(np.random.SeedSequence([self.frame_seed, k]))
        return render_condition(fr.albedo, fr.normal, fr.sky, fr.ray_range, fr.dirs_unit,
                                CONDITIONS[condition], base_azimuth_deg=self.world.sun_azimuth, rng=rng)


def _as_list(value, n, name):
    if isinstance(value, (int, np.integer)):
        return [int(value)] * n
    value = [int(v) for v in value]
    if len(value) != n:
        raise ValueError(f"{name}: expected {n} entries (one per scene), got {len(value)}")
    return value


def _style(geometry: str) -> dv.DrivingStyle:
    if geometry == "vkitti":
        return dv.VKITTI_STYLE
    if geometry == "kitti":
        return dv.cloned_geometry(dv.VKITTI_STYLE, dv.KITTI_STYLE)
    raise ValueError(f"vkitti-like world: geometry must be 'vkitti' or 'kitti', got {geometry!r}")


def generate_vkitti2(root, *, height: int, width: int, scenes, frames, seed: int = 0,
                     conditions=CONDITION_NAMES, jpeg_quality: int = 95, speed_range=(0.3, 1.5),
                     moving_cars: int = 0, geometry: str = "vkitti") -> dict:
    """Render vkitti-like scenes into the Virtual KITTI 2 layout under ``root``.

    Args:
        root: output folder (``<root>/vkitti_2.0.3_{rgb,depth,textgt}``).
        height, width: image size (pixels).
        scenes: number of scenes (Scene01 .. SceneNN) or a sequence of scene numbers.
        frames: frames per scene (int) or one count per scene.
        seed: generator seed (the output is a deterministic function of all arguments).
        conditions: subset of ``clone, fog, morning, overcast, rain, sunset``.
        jpeg_quality: JPEG quality of ``rgb_%05d.jpg``.
        speed_range: camera speed range (metres per frame).
        moving_cars: independently moving cars per scene (0: static scenes).
        geometry: ``"vkitti"`` or ``"kitti"`` (:class:`VkittiScene`).

    Returns:
        Summary dict: ``sequences`` (scene, conditions, frames), ``K``, ``gt_density`` (non-sky
        fraction), ``bytes``, ``frames`` (images, i.e. frames x conditions), ``seconds``.
    """
    if height < 8 or width < 8:
        raise ValueError(f"generate_vkitti2: image size must be at least 8x8, got {height}x{width}")
    conditions = tuple(conditions)
    bad = [c for c in conditions if c not in CONDITIONS]
    if bad or not conditions:
        raise ValueError(f"generate_vkitti2: unknown conditions {bad}; "
                         f"expected a subset of {CONDITION_NAMES}")
    if isinstance(scenes, (int, np.integer)):
        numbers = list(range(1, int(scenes) + 1))
    else:
        numbers = [int(s) for s in scenes]
    if not numbers or len(set(numbers)) != len(numbers) or min(numbers) < 0 or max(numbers) > 99:
        raise ValueError("generate_vkitti2: scenes must be a count >= 1 or distinct numbers 0..99, "
                         f"got {scenes}")
    counts = _as_list(frames, len(numbers), "frames")
    if min(counts) < 1:
        raise ValueError(f"generate_vkitti2: every scene needs at least 1 frame, got {counts}")
    root = Path(root)
    t0 = time.perf_counter()
    nbytes, images, gt_d, seqs = 0, 0, [], []
    for number, n in zip(numbers, counts):
        scene = VkittiScene(seed, number, n, height, width, speed_range=speed_range, moving_cars=moving_cars,
                            geometry=geometry)
        sname = f"Scene{number:02d}"
        for cond in conditions:
            tdir = root / "vkitti_2.0.3_textgt" / sname / cond
            nbytes += atomic_write_text(tdir / "intrinsic.txt", intrinsic_text(scene.K, n))
            nbytes += atomic_write_text(tdir / "extrinsic.txt", extrinsic_text(scene.poses))
        for k in range(n):
            fr = scene.geometry(k)
            depth_png = encode_png_u16(depth_to_u16(fr.depth, 100.0, invalid_value=65535, valid=~fr.sky))
            gt_d.append(float((~fr.sky).mean()))
            for cond in conditions:
                img = float_rgb_to_uint8(scene.shade(fr, k, cond))
                rgb = root / "vkitti_2.0.3_rgb" / sname / cond / "frames" / "rgb" / "Camera_0"
                dep = root / "vkitti_2.0.3_depth" / sname / cond / "frames" / "depth" / "Camera_0"
                nbytes += atomic_write_bytes(rgb / f"rgb_{k:05d}.jpg", encode_jpg_rgb(img, jpeg_quality))
                nbytes += atomic_write_bytes(dep / f"depth_{k:05d}.png", depth_png)
                images += 1
        seqs.append({"scene": sname, "conditions": list(conditions), "frames": n})
    return {"sequences": seqs, "K": dv.intrinsics_for(_style(geometry), height, width).tolist(),
            "height": height, "width": width, "gt_density": float(np.mean(gt_d)) if gt_d else 0.0,
            "sparse": "drawn at read time (binomial sampling of valid depth)",
            "bytes": nbytes, "frames": images, "seconds": time.perf_counter() - t0}
