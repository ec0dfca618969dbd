"""The void-like far domain (indoor rooms, hand-held camera), written in the VOID layout.

A room is six slabs (floor, ceiling, four walls) seen from inside, with furniture boxes (tables, shelves
of books, cabinets, sofas, chairs, a lamp, pictures on the walls). The camera moves like a hand-held one
(1-3 cm per frame, slow pan, rotation jitter). Sparse depth imitates VIO features: the true depth at
the strongest Harris corners of the rendered image (~0.5 % of the pixels, ``void_1500``); the ground
truth is dense (valid everywhere in the room, 0.2-5 m by construction).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from skimage.feature import corner_harris, peak_local_max

from . import textures as tx
from .camera_paths import handheld_path
from .render import render_geometry
from .scene import PrimBuilder, camera_rays
from .shading import Condition, render_condition
from .writers import (atomic_write_bytes, atomic_write_text, depth_to_u16, encode_png_rgb, encode_png_u16,
                      float_rgb_to_uint8, fmt_row)

_DOMAIN = 3
MIN_DEPTH, MAX_DEPTH = 0.2, 5.0

#: indoor light: a soft directional "window" light plus strong ambient
INDOOR_LIGHT = Condition("indoor", 35.0, 0.0, (0.45, 0.43, 0.40), (0.62, 0.61, 0.60),
                         (0.8, 0.8, 0.8), (0.8, 0.8, 0.8))

_WALL_COLOURS = ((0.85, 0.83, 0.78), (0.75, 0.80, 0.82), (0.88, 0.80, 0.70), (0.70, 0.74, 0.66),
                 (0.90, 0.90, 0.88))
_WOODS = (((0.55, 0.38, 0.22), (0.38, 0.25, 0.14)), ((0.72, 0.58, 0.40), (0.55, 0.42, 0.28)),
          ((0.35, 0.24, 0.16), (0.22, 0.15, 0.10)))
_FABRICS = (((0.30, 0.35, 0.55), (0.20, 0.24, 0.40)), ((0.60, 0.25, 0.20), (0.45, 0.18, 0.15)),
            ((0.45, 0.50, 0.40), (0.30, 0.35, 0.28)), ((0.55, 0.55, 0.55), (0.35, 0.35, 0.38)))


def _pick(rng, seq):
    return seq[int(rng.integers(len(seq)))]


class VoidRoom:
    """One void-like sequence: a furnished room and a hand-held camera path (in memory).

    Args:
        seed: generator seed; number: sequence number (decorrelates sequences).
        n_frames: frames; height, width: image size.
        step_range: camera translation per frame (metres).
    """

    def __init__(self, seed: int, number: int, n_frames: int, height: int, width: int, *,
                 step_range=(0.01, 0.03)):
        self.height, self.width, self.n_frames = height, width, n_frames
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), _DOMAIN, int(number)]))
        self._build(rng)
        path_rng = np.random.default_rng(np.random.SeedSequence([int(seed), _DOMAIN, int(number), 1]))
        self.poses = handheld_path(path_rng, n_frames, centre=self.cam_centre, yaw0=self.yaw0,
                                   pitch0_deg=float(path_rng.uniform(-18.0, -6.0)), step_range=step_range)
        f = 0.80 * width
        self.K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
        self.rays = camera_rays(self.K, height, width)
        self.frame_seed = int(path_rng.integers(2**31))

    def _build(self, rng):
        mats = tx.MaterialTable()
        pb = PrimBuilder()
        W = rng.uniform(3.0, 4.0)  # x extent
        D = rng.uniform(3.2, 4.2)  # z extent
        Hh = rng.uniform(2.4, 2.8)
        th = 0.1
        wall = _pick(rng, _WALL_COLOURS)
        wall_m = mats.add(tx.PAINT, wall, (1.0, 1.0, 1.0), (0.1, 0.1, 0.1),
                          (rng.uniform(1.0, 1.6), rng.uniform(0.35, 0.6)), offset=rng.uniform(0, 200))
        wall_m2 = mats.add(tx.PAINT, np.clip(np.asarray(wall) * rng.uniform(0.85, 1.0, 3), 0, 1),
                           (1.0, 1.0, 1.0), (0.1, 0.1, 0.1), (rng.uniform(1.0, 1.6), rng.uniform(0.35, 0.6)),
                           offset=rng.uniform(0, 200))
        if rng.random() < 0.5:
            wood = _pick(rng, _WOODS)
            floor_m = mats.add(tx.PLANKS, wood[0], wood[1], (0.12, 0.08, 0.05), (rng.uniform(0.12, 0.2),),
                               offset=rng.uniform(0, 200))
        else:
            floor_m = mats.add(tx.TILES, (0.80, 0.78, 0.74), (0.60, 0.58, 0.55), (0.30, 0.30, 0.30),
                               (rng.uniform(0.3, 0.5),), offset=rng.uniform(0, 200))
        ceil_m = mats.add(tx.CEILING, (0.92, 0.92, 0.90), (0.9, 0.9, 0.9), (0.65, 0.65, 0.65),
                          offset=rng.uniform(0, 200))
        # slabs (their inner faces bound the room 0 >= y >= -Hh, |x| <= W/2, |z| <= D/2)
        pb.box((0.0, th / 2, 0.0), (W / 2 + th, th / 2, D / 2 + th), 0.0, floor_m)
        pb.box((0.0, -Hh - th / 2, 0.0), (W / 2 + th, th / 2, D / 2 + th), 0.0, ceil_m)
        pb.box((-(W / 2 + th / 2), -Hh / 2, 0.0), (th / 2, Hh / 2 + th, D / 2 + th), 0.0, wall_m)
        pb.box((W / 2 + th / 2, -Hh / 2, 0.0), (th / 2, Hh / 2 + th, D / 2 + th), 0.0, wall_m2)
        pb.box((0.0, -Hh / 2, D / 2 + th / 2), (W / 2 + th, Hh / 2 + th, th / 2), 0.0, wall_m2)
        pb.box((0.0, -Hh / 2, -(D / 2 + th / 2)), (W / 2 + th, Hh / 2 + th, th / 2), 0.0, wall_m)
        # camera zone: near the back wall (z = -D/2), looking towards +z
        cx = rng.uniform(-0.35, 0.35) * (W / 2 - 0.8)
        cz = -D / 2 + rng.uniform(0.85, 1.1)
        self.cam_centre = np.array([cx, -rng.uniform(1.25, 1.55), cz])
        self.yaw0 = float(rng.uniform(-0.3, 0.3))
        keep_out = 1.0  # no furniture within 1 m (horizontally) of the camera zone

        def free(x, z, hx, hz):
            inside = (abs(x) + hx <= W / 2 - 0.02) and (abs(z) + hz <= D / 2 - 0.02)
            dx = max(abs(x - cx) - hx, 0.0)
            dz = max(abs(z - cz) - hz, 0.0)
            return inside and np.hypot(dx, dz) > keep_out

        placed = []

        def overlaps(x, z, hx, hz):
            return any(abs(x - x2) < hx + h2x + 0.05 and abs(z - z2) < hz + h2z + 0.05
                       for x2, z2, h2x, h2z in placed)

        def try_place(hx, hz, against_wall: bool):
            for _ in range(30):
                ax, az = hx, hz
                if against_wall:
                    side = int(rng.integers(3))  # 0: far wall, 1: left, 2: right (depth along x)
                    if side == 0:
                        x, z = rng.uniform(-W / 2 + ax, W / 2 - ax), D / 2 - az - 0.01
                    else:
                        ax, az = hz, hx
                        x = (-1 if side == 1 else 1) * (W / 2 - ax - 0.01)
                        z = rng.uniform(-D / 2 + az, D / 2 - az)
                else:
                    x, z = rng.uniform(-W / 2 + ax, W / 2 - ax), rng.uniform(-D / 2 + az, D / 2 - az)
                if free(x, z, ax, az) and not overlaps(x, z, ax, az):
                    placed.append((x, z, ax, az))
                    return x, z, ax, az
            return None

        def wood_mat():
            w = _pick(rng, _WOODS)
            return mats.add(tx.WOOD, w[0], w[1], (0.1, 0.07, 0.05), offset=rng.uniform(0, 200))

        n_items = int(rng.integers(4, 8))
        for _ in range(n_items):
            kind = _pick(rng, ("table", "shelf", "shelf", "cabinet", "sofa", "chair", "boxes", "lamp"))
            if kind == "table":
                got = try_place(rng.uniform(0.5, 0.8), rng.uniform(0.3, 0.45), False)
                if got:
                    x, z, hx, hz = got
                    h = rng.uniform(0.70, 0.76)
                    m = wood_mat()
                    pb.box((x, -h + 0.02, z), (hx, 0.02, hz), 0.0, m)
                    for sx in (-1, 1):
                        for sz in (-1, 1):
                            pb.box((x + sx * (hx - 0.05), -(h - 0.04) / 2, z + sz * (hz - 0.05)),
                                   (0.025, (h - 0.04) / 2, 0.025), 0.0, m)
                    # things on the table
                    for _ in range(int(rng.integers(1, 4))):
                        bh = rng.uniform(0.05, 0.25)
                        bw = rng.uniform(0.08, 0.2)
                        ox, oz = rng.uniform(-hx + bw, hx - bw), rng.uniform(-hz + bw, hz - bw)
                        pb.box((x + ox, -h - bh, z + oz),
                               (bw, bh, bw * rng.uniform(0.6, 1.2)), float(rng.uniform(-0.5, 0.5)),
                               mats.add(tx.PLAIN, rng.uniform(0.2, 0.9, 3), rng.uniform(0.1, 0.6, 3),
                                        par=(0.1,), offset=rng.uniform(0, 200)))
            elif kind == "shelf":
                got = try_place(rng.uniform(0.4, 0.8), 0.17, True)
                if got:
                    x, z, hx, hz = got
                    h = rng.uniform(1.4, 2.0)
                    m = mats.add(tx.BOOKS, _pick(rng, _WOODS)[0], (0, 0, 0), (0, 0, 0),
                                 (rng.uniform(0.03, 0.06), rng.uniform(0.3, 0.4)), offset=rng.uniform(0, 200))
                    pb.box((x, -h / 2, z), (hx, h / 2, hz), 0.0, m)
            elif kind == "cabinet":
                got = try_place(rng.uniform(0.3, 0.6), rng.uniform(0.2, 0.3), True)
                if got:
                    x, z, hx, hz = got
                    h = rng.uniform(0.6, 1.1)
                    pb.box((x, -h / 2, z), (hx, h / 2, hz), 0.0, wood_mat())
            elif kind == "sofa":
                got = try_place(rng.uniform(0.7, 1.0), 0.42, True)
                if got:
                    x, z, hx, hz = got
                    fab = _pick(rng, _FABRICS)
                    m = mats.add(tx.FABRIC, fab[0], fab[1], par=(rng.uniform(0.08, 0.2),),
                                 offset=rng.uniform(0, 200))
                    pb.box((x, -0.22, z), (hx, 0.22, hz), 0.0, m)
                    # back rest towards the nearest wall
                    if abs(abs(z) + hz - D / 2) < 0.05:
                        pb.box((x, -0.65, z + np.sign(z) * (hz - 0.1)), (hx, 0.22, 0.1), 0.0, m)
                    else:
                        pb.box((x + np.sign(x) * (hx - 0.1), -0.65, z), (0.1, 0.22, hz), 0.0, m)
            elif kind == "chair":
                got = try_place(0.23, 0.23, False)
                if got:
                    x, z, hx, hz = got
                    m = wood_mat()
                    pb.box((x, -0.45, z), (hx, 0.025, hz), 0.0, m)
                    pb.box((x, -0.21, z), (0.03, 0.21, 0.03), 0.0, m)
                    pb.box((x, -0.72, z + hz - 0.02), (hx, 0.25, 0.02), 0.0, m)
            elif kind == "boxes":
                got = try_place(rng.uniform(0.2, 0.4), rng.uniform(0.2, 0.4), False)
                if got:
                    x, z, hx, hz = got
                    h = rng.uniform(0.2, 0.5)
                    m = mats.add(tx.PLAIN, (0.62, 0.48, 0.32), (0.45, 0.34, 0.22), par=(0.2,),
                                 offset=rng.uniform(0, 200))
                    pb.box((x, -h / 2, z), (hx, h / 2, hz), float(rng.uniform(-0.3, 0.3)), m)
                    pb.box((x, -h - h / 4, z), (hx * 0.7, h / 4, hz * 0.7), float(rng.uniform(-0.5, 0.5)), m)
            else:  # lamp
                got = try_place(0.2, 0.2, False)
                if got:
                    x, z, _, _ = got
                    h = rng.uniform(1.2, 1.6)
                    pb.box((x, -h / 2, z), (0.02, h / 2, 0.02), 0.0,
                           mats.add(tx.METAL, (0.3, 0.3, 0.32), (0.5, 0.5, 0.5), (0.2, 0.2, 0.2), (0.3,)))
                    pb.sphere((x, -h - 0.15, z), 0.18,
                              mats.add(tx.PLAIN, (0.95, 0.92, 0.80), (0.85, 0.80, 0.65), par=(0.15,),
                                       offset=rng.uniform(0, 200)))
        # pictures on the walls
        for _ in range(int(rng.integers(2, 5))):
            pw, ph = rng.uniform(0.3, 0.8), rng.uniform(0.25, 0.6)
            y = -rng.uniform(1.3, 1.9)
            side = int(rng.integers(3))
            m = mats.add(tx.PAINT, rng.uniform(0.2, 0.8, 3), (1.0, 1.0, 1.0), rng.uniform(0, 0.3, 3),
                         (max(pw, ph) * 1.9, -1.0), offset=rng.uniform(0, 200))
            if side == 0:
                pb.box((rng.uniform(-W / 2 + pw, W / 2 - pw), y, D / 2 - 0.015), (pw, ph, 0.015), 0.0, m)
            else:
                sx = -1 if side == 1 else 1
                zc = rng.uniform(-D / 2 + pw, D / 2 - pw)
                pb.box((sx * (W / 2 - 0.015), y, zc), (0.015, ph, pw), 0.0, m)
        self.prims = pb.build()
        self.materials = mats.arrays()
        self.noise = tx.Noise(int(rng.integers(2**31)))
        self.light_azimuth = float(rng.uniform(-180, 180))
        self.room = (W, D, Hh)

    def render(self, k: int, *, density: float = 0.005, noise_std: float = 0.004):
        """Render frame index k.

        Returns:
            dict with ``image`` (H, W, 3) uint8, ``gt`` (H, W) float32 dense depth (0 outside
            [0.2, 5] m), ``sparse`` (H, W) float32 (0 = none), ``pose`` (4, 4) camera-to-world.
        """
        fr = render_geometry(self.prims, self.materials, self.noise, self.K, self.poses[k], self.height,
                             self.width, rays=self.rays, ground=False, far=50.0)
        img = render_condition(fr.albedo, fr.normal, fr.sky, fr.ray_range, fr.dirs_unit, INDOOR_LIGHT,
                               base_azimuth_deg=self.light_azimuth)
        rng = np.random.default_rng(np.random.SeedSequence([self.frame_seed, k]))
        if noise_std > 0:
            img = img + rng.normal(0.0, noise_std, img.shape).astype(np.float32)
        image = float_rgb_to_uint8(np.clip(img, 0.0, 1.0))
        depth = fr.depth
        valid = np.isfinite(depth) & (depth >= MIN_DEPTH) & (depth <= MAX_DEPTH)
        gt = np.where(valid, depth, 0.0).astype(np.float32)
        sparse = np.zeros_like(gt)
        n = int(round(density * self.height * self.width))
        if n > 0:
            rows, cols = harris_points(image, n, valid)
            sparse[rows, cols] = gt[rows, cols]
        return {"image": image, "gt": gt, "sparse": sparse, "pose": self.poses[k]}


def harris_points(image_u8: np.ndarray, n: int, valid: np.ndarray, *, sigma: float = 1.0):
    """The ``n`` strongest Harris corners of an image among valid pixels (VIO-like features).

    ``skimage.feature.peak_local_max`` (3x3 non-maximum suppression) picks local maxima in order of
    response; if there are fewer than ``n`` of them, the strongest remaining responses (away from the
    border when possible) fill up.

    Args:
        image_u8: (H, W, 3) uint8 RGB.
        n: number of points.
        valid: (H, W) bool, pixels allowed to carry a point.
        sigma: Harris integration scale (pixels).

    Returns:
        (rows, cols) int arrays of length min(n, valid.sum()).
    """
    gray = image_u8.astype(np.float64).mean(axis=2) / 255.0
    resp = corner_harris(gray, method="k", k=0.05, sigma=sigma)
    resp = np.where(valid, resp, 0.0)
    # local maxima (3x3) with a positive response (corners), strongest first; corner_peaks would also
    # drop equal-valued neighbours (plateaus, which float responses do not have) but is ~8x slower
    peaks = peak_local_max(resp, min_distance=1, threshold_abs=1e-12, exclude_border=1, num_peaks=n)
    peaks = np.asarray(peaks, np.int64).reshape(-1, 2)
    peaks = peaks[valid[peaks[:, 0], peaks[:, 1]]]
    chosen = np.zeros(valid.shape, bool)
    chosen[peaks[:, 0], peaks[:, 1]] = True
    need = min(n, int(valid.sum())) - int(chosen.sum())
    if need > 0:
        inner = np.zeros(valid.shape, bool)
        inner[1:-1, 1:-1] = True
        allowed = valid & ~chosen
        allowed = np.where((allowed & inner).sum() >= need, allowed & inner, allowed)
        order = np.argsort(-np.where(allowed, resp, -np.inf), axis=None, kind="stable")[:need]
        chosen.flat[order] = True
    rows, cols = np.nonzero(chosen)
    return rows, cols


def _timestamp(number: int, k: int, fps: float) -> str:
    return f"{1.5e9 + 1.0e4 * number + k / fps:.4f}"


def generate_void(root, *, height: int, width: int, sequences: dict, seed: int = 0,
                  density: float = 0.005, noise_std: float = 0.004, fps: float = 30.0,
                  step_range=(0.01, 0.03), points_name: int = 1500) -> dict:
    """Render void-like sequences into the VOID layout under ``root/void_<points_name>``.

    Args:
        root: output folder.
        height, width: image size (pixels), e.g. 48x64 or 96x128 (VGA-like 4:3).
        sequences: ``{"train": [n_frames, ...], "test": [n_frames, ...]}``.
        seed: generator seed (the output is a deterministic function of all arguments).
        density: fraction of pixels with a sparse point (VOID-1500: 1500 / (640*480) ~ 0.5 %).
        noise_std: Gaussian image noise (image in [0, 1]).
        fps: frame rate of the timestamps.
        step_range: camera translation per frame (metres).
        points_name: the ``<N>`` of the ``void_<N>`` folder.

    Returns:
        Summary dict: ``sequences``, ``sparse_density``, ``depth_range`` (min, max over all gt),
        ``bytes``, ``frames``, ``seconds``.
    """
    if height < 8 or width < 8:
        raise ValueError(f"generate_void: image size must be at least 8x8, got {height}x{width}")
    unknown = set(sequences) - {"train", "test"}
    if unknown:
        raise ValueError(f"generate_void: sequences has unknown splits {sorted(unknown)}; "
                         "expected train/test")
    t0 = time.perf_counter()
    base = Path(root) / f"void_{points_name}"
    rel0 = f"void_{points_name}"
    lists = {(s, k): [] for s in ("train", "test") for k in
             ("image", "sparse_depth", "validity_map", "ground_truth", "absolute_pose", "intrinsics")}
    nbytes, frames, dens, dmin, dmax, seqs = 0, 0, [], np.inf, 0.0, []
    number = 0
    for split in ("train", "test"):
        for n in sequences.get(split, []):
            if int(n) < 1:
                raise ValueError(f"generate_void: a sequence needs at least 1 frame, got {n}")
            number += 1
            name = f"synthetic_room_{number:02d}"
            room = VoidRoom(seed, number, int(n), height, width, step_range=step_range)
            sdir = base / "data" / name
            nbytes += atomic_write_text(sdir / "K.txt", "\n".join(fmt_row(r) for r in room.K) + "\n")
            for k in range(int(n)):
                out = room.render(k, density=density, noise_std=noise_std)
                ts = _timestamp(number, k, fps)
                sp16 = depth_to_u16(out["sparse"], 256.0)
                files = {
                    "image": ("image", f"{ts}.png", encode_png_rgb(out["image"])),
                    "sparse_depth": ("sparse_depth", f"{ts}.png", encode_png_u16(sp16)),
                    "validity_map": ("validity_map", f"{ts}.png",
                                     encode_png_u16(np.where(sp16 > 0, 256, 0).astype(np.uint16))),
                    "ground_truth": ("ground_truth", f"{ts}.png",
                                     encode_png_u16(depth_to_u16(out["gt"], 256.0))),
                    "absolute_pose": ("absolute_pose", f"{ts}.txt",
                                      ("\n".join(fmt_row(r) for r in out["pose"]) + "\n").encode()),
                }
                for key, (folder, fname, data) in files.items():
                    nbytes += atomic_write_bytes(sdir / folder / fname, data)
                    lists[(split, key)].append(f"{rel0}/data/{name}/{folder}/{fname}")
                lists[(split, "intrinsics")].append(f"{rel0}/data/{name}/K.txt")
                dens.append(float((sp16 > 0).mean()))
                g = out["gt"][out["gt"] > 0]
                if g.size:
                    dmin, dmax = min(dmin, float(g.min())), max(dmax, float(g.max()))
                frames += 1
            seqs.append({"split": split, "sequence": name, "frames": int(n), "room_m": list(room.room)})
    for (split, key), paths in lists.items():
        nbytes += atomic_write_text(base / f"{split}_{key}.txt", "".join(p + "\n" for p in paths))
    return {"sequences": seqs, "height": height, "width": width,
            "sparse_density": float(np.mean(dens)) if dens else 0.0,
            "depth_range": [dmin if np.isfinite(dmin) else 0.0, dmax],
            "bytes": nbytes, "frames": frames, "seconds": time.perf_counter() - t0}
