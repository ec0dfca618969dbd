"""Sparsifiers: draw sparse depth inputs from denser depth maps and LiDAR scans.

* :func:`binomial_sparsify` -- the paper's VKITTI2 input: "randomly sample pixels from ground truth (5 %)" with a
  binomial distribution. ``density`` is the probability of keeping each **valid** pixel (a fraction of the
  valid pixels, not of the image).
* :func:`resample_to_density` -- Table III's test inputs: thin an existing sparse map (e.g. KITTI's LiDAR points)
  to a target fraction of **all image pixels**.
* :func:`ring_subsample` / :func:`ring_ids_from_scan_order` -- keep every k-th laser ring of a LiDAR scan (used by
  ``data_prep.kitti_raw`` to make a sparse input that looks like a lower-resolution LiDAR).
* :func:`scan_sparsify` -- a LiDAR-like input drawn from a dense depth map: the rings and azimuth grid of a
  64-beam rotating scanner mounted off the camera (:func:`scan_pattern`: the same rule as the kitti-like world's
  simulated LiDAR), each beam's hit found on the depth map. Deterministic (no random draw). The CPU profiles can give
  the vkitti-like *source* this pattern (docs/decisions.md, "The source's sensor pattern").

All random draws are explicit: pass ``seed`` (an int) or ``generator`` (``numpy.random.Generator`` for numpy
input, ``torch.Generator`` for torch input). numpy and torch inputs with the same seed give different (but each
reproducible) patterns.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch

__all__ = [
    "binomial_sparsify",
    "resample_to_density",
    "ring_subsample",
    "ring_ids_from_scan_order",
    "density_of",
    "scan_sparsify",
    "scan_pattern",
    "beam_azimuth_offsets_deg",
    "HDL64_ELEVATIONS_DEG",
    "LIDAR_OFFSET",
]

#: HDL-64E-like elevations (degrees, descending): an upper block of 32 lasers from +2.0 to -8.33 and a lower block of
#: 32 from -8.83 to -24.8 (the sensor's 26.8 degree vertical field of view). Shared with the kitti-like world's
#: simulated LiDAR (``data_prep.worlds.lidar``).
HDL64_ELEVATIONS_DEG = np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.8, 32)])
#: the LiDAR's origin in the camera frame (metres; x right, y down, z forward): KITTI's mount, 0.27 m behind, 0.08 m
#: above and 0.06 m to the right of the camera
LIDAR_OFFSET = (0.06, -0.08, -0.27)


def scan_pattern(height: int, width: int, K, *, target_density: float = 0.05,
                 min_ring_gap_px: float = 2.0) -> tuple[tuple[int, ...], float]:
    """``(rings, azimuth_step_deg)`` of a 64-beam scanner for an image of ``height`` x ``width`` with intrinsics
    ``K``: every k-th ring, k the smallest stride that keeps neighbouring used rings ``min_ring_gap_px`` pixels apart
    (at KITTI's full resolution k = 1: all 64), and the azimuth step that spreads ``target_density`` x H x W points
    over the rings that fall inside the image (at least 4 per ring). Rings index :data:`HDL64_ELEVATIONS_DEG` (0 =
    top). The kitti-like world's LiDAR starts from the same rule (and then calibrates the step on its scenes)."""
    K = np.asarray(K, np.float64)
    fy, fx = float(K[1, 1]), float(K[0, 0])
    spacing = np.deg2rad(10.33 / 31.0)  # upper-block spacing, the densest
    stride = max(1, int(np.ceil(min_ring_gap_px / (fy * spacing) - 1e-9)))
    rings = tuple(range(0, 64, stride))
    el = np.deg2rad(HDL64_ELEVATIONS_DEG[list(rings)])
    v = K[1, 2] - fy * np.tan(el)
    n_vis = max(1, int(((v >= 0) & (v <= height - 1)).sum()))
    hfov = np.rad2deg(np.arctan((width - 1 - K[0, 2]) / fx) + np.arctan(K[0, 2] / fx))
    per_ring = max(4.0, target_density * height * width / n_vis)
    return rings, float(hfov / per_ring)


def beam_azimuth_offsets_deg(rings, azimuth_step_deg: float) -> np.ndarray:
    """Fixed per-beam azimuth offsets (degrees, within +-0.4 of a step): a real HDL-64E's lasers fire at slightly
    different rotational angles, so the rings' points are not aligned in columns. Beam i's offset follows a
    golden-ratio sequence in i (deterministic, independent of the subset of rings)."""
    i = np.asarray(rings, np.float64)
    frac = np.mod(i * 0.6180339887498949, 1.0) - 0.5
    return 0.8 * frac * azimuth_step_deg


def scan_sparsify(depth, K, *, rings=None, azimuth_step_deg: float | None = None, target_density: float = 0.05,
                  offset=LIDAR_OFFSET, min_range: float = 0.9, max_range: float = 100.0,
                  azimuth_margin_deg: float = 4.0, iterations: int = 3, tolerance: float = 0.05):
    """A LiDAR-like sparse map drawn from a dense depth map (z-depth, metres, 0 = no surface).

    Each beam (a ring's elevation, an azimuth of the firing grid plus the beam's fixed offset) leaves the LiDAR origin
    ``offset`` (camera frame); its hit on the surface is found by ``iterations`` fixed-point steps on ``depth``:
    project the current point, read the depth there, move the point along the beam to that depth. The hit is kept
    where it lands on a pixel whose depth agrees with it within ``tolerance`` (relative) and its range lies in
    [``min_range``, ``max_range``]; the nearest hit per pixel wins, valued by the map's depth there. Beams that end
    on pixels without depth (sky) return nothing. Parallax between the LiDAR and the camera shifts the rings with
    depth as on a real scan; occlusions seen only from the LiDAR are not modelled (the map has one surface per pixel).

    Args:
        depth: ``(H, W)`` numpy array (metres).
        K: ``(3, 3)`` intrinsics of ``depth``.
        rings, azimuth_step_deg: the scanner (:func:`scan_pattern`); None: ``scan_pattern(H, W, K,
            target_density=target_density)``.
        target_density: the fraction of the image's pixels the default scanner aims at (0.05: KITTI's LiDAR at full
            resolution).
        offset: the LiDAR's origin in the camera frame (metres; x right, y down, z forward).
        min_range, max_range: returns outside are dropped (metres).
        azimuth_margin_deg: azimuths cast beyond the camera's horizontal field of view (degrees).
        iterations: fixed-point steps per beam.
        tolerance: the relative depth agreement that makes a hit.
    Returns:
        ``(H, W)`` float32, metres, 0 where no point. Deterministic.
    """
    d = np.asarray(depth, np.float64)
    if d.ndim != 2:
        raise ValueError(f"scan_sparsify: depth must be (H, W), got shape {d.shape}")
    K = np.asarray(K, np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"scan_sparsify: K must be (3, 3), got shape {K.shape}")
    H, W = d.shape
    if rings is None or azimuth_step_deg is None:
        rings, azimuth_step_deg = scan_pattern(H, W, K, target_density=target_density)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    step = float(azimuth_step_deg)
    left = np.rad2deg(np.arctan(cx / fx)) + azimuth_margin_deg
    right = np.rad2deg(np.arctan((W - 1 - cx) / fx)) + azimuth_margin_deg
    k0, k1 = int(np.floor(-right / step)), int(np.ceil(left / step))
    az = np.arange(k1, k0 - 1, -1)[None, :] * step + beam_azimuth_offsets_deg(rings, step)[:, None]
    az = np.deg2rad(az)  # left positive
    el = np.deg2rad(HDL64_ELEVATIONS_DEG[np.asarray(rings, np.int64)])[:, None] + 0.0 * az
    ray = np.stack([-np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)], -1).reshape(-1, 3)
    o = np.asarray(offset, np.float64)
    ok = ray[:, 2] > 0.05  # beams that can reach the camera's view
    X = o + 50.0 * ray  # first guess: far along the beam

    def pixel(P):
        z = np.where(P[:, 2] > 0.1, P[:, 2], np.inf)
        return np.rint(fx * P[:, 0] / z + cx).astype(np.int64), np.rint(fy * P[:, 1] / z + cy).astype(np.int64)

    for _ in range(int(iterations)):
        u, v = pixel(X)
        inb = ok & (X[:, 2] > 0.1) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        z = np.zeros(len(X))
        z[inb] = d[v[inb], u[inb]]
        ok = inb & (z > 0)
        t = np.where(ok, (z - o[2]) / np.where(ray[:, 2] > 0.05, ray[:, 2], 1.0), 0.0)
        X = np.where(ok[:, None], o + t[:, None] * ray, X)
    u, v = pixel(X)
    keep = ok & (X[:, 2] > 0.1) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    dist = np.linalg.norm(X - o, axis=1)
    keep &= (dist >= min_range) & (dist <= max_range)
    z = np.zeros(len(X))
    z[keep] = d[v[keep], u[keep]]
    keep &= (z > 0) & (np.abs(X[:, 2] - z) <= tolerance * np.maximum(z, 1e-9))
    buf = np.full(H * W, np.inf)
    np.minimum.at(buf, v[keep] * W + u[keep], z[keep])
    return np.where(np.isfinite(buf), buf, 0.0).reshape(H, W).astype(np.float32)


def _uniform_like(depth, *, seed, generator, fn: str):
    """Uniform [0, 1) draws of the shape of ``depth`` (numpy array or torch tensor), from an explicit source."""
    if (seed is None) == (generator is None):
        raise ValueError(f"{fn}: pass exactly one of seed= (int) or generator= (explicit seeding is required)")
    if torch.is_tensor(depth):
        if generator is None:
            generator = torch.Generator(device="cpu").manual_seed(int(seed))
        if not isinstance(generator, torch.Generator):
            raise ValueError(f"{fn}: torch input needs a torch.Generator, got {type(generator).__name__}")
        u = torch.rand(depth.shape, generator=generator, device=generator.device, dtype=torch.float64)
        return u.to(depth.device)
    if generator is None:
        generator = np.random.default_rng(int(seed))
    if not isinstance(generator, np.random.Generator):
        raise ValueError(f"{fn}: numpy input needs a numpy.random.Generator, got {type(generator).__name__}")
    return generator.random(np.shape(depth))


def _as_array(depth, fn: str):
    if torch.is_tensor(depth):
        return depth
    arr = np.asarray(depth)
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{fn}: expected a numeric depth map, got dtype {arr.dtype}")
    return arr


def _check_density(density: float, fn: str) -> float:
    density = float(density)
    if not (0.0 <= density <= 1.0) or not np.isfinite(density):
        raise ValueError(f"{fn}: density must be a fraction in [0, 1], got {density}")
    return density


def density_of(sparse) -> Any:
    """Fraction of image pixels holding a point (``> 0``), per map.

    Args:
        sparse: ``(H,W)``, ``(1,H,W)``, ``(B,1,H,W)`` ... depth map(s), numpy or torch; the last two axes are the
            image.

    Returns:
        Densities with the leading shape (a float for a single ``(H,W)`` map), numpy or torch like the input.
    """
    if sparse.ndim < 2:
        raise ValueError(f"density_of: expected at least (H,W), got shape {tuple(sparse.shape)}")
    valid = sparse > 0
    if torch.is_tensor(sparse):
        d = valid.to(torch.float64).mean(dim=(-2, -1))
        return float(d) if d.dim() == 0 else d
    d = valid.mean(axis=(-2, -1))
    return float(d) if np.ndim(d) == 0 else d


def binomial_sparsify(depth, density: float, *, seed: int | None = None, generator=None):
    """Keep each valid pixel (``depth > 0``) independently with probability ``density``.

    ``density`` is a fraction of the **valid** pixels (the paper samples "5 % of the ground truth"); on a map whose
    pixels are all valid it is also the fraction of the image. The kept count is Binomial(n_valid, density).

    Args:
        depth: depth map(s) of any shape (e.g. ``(H,W)``, ``(1,H,W)``, ``(B,1,H,W)``), metres, ``0`` = invalid;
            numpy array or torch tensor.
        density: keep probability in ``[0, 1]`` (paper: 0.05; Tables III/IV: 0.01, 0.025, 0.05, 0.10).
        seed: int seed (exactly one of ``seed`` / ``generator``).
        generator: ``numpy.random.Generator`` (numpy input) or ``torch.Generator`` (torch input).

    Returns:
        The sparse map, same shape, dtype, kind and device as ``depth``: kept pixels keep their depth, the others
        are 0.
    """
    depth = _as_array(depth, "binomial_sparsify")
    density = _check_density(density, "binomial_sparsify")
    u = _uniform_like(depth, seed=seed, generator=generator, fn="binomial_sparsify")
    keep = (depth > 0) & (u < density)
    if torch.is_tensor(depth):
        return torch.where(keep, depth, torch.zeros_like(depth))
    return np.where(keep, depth, np.zeros_like(depth))


def resample_to_density(sparse, density: float, *, seed: int | None = None, generator=None,
                        on_excess: str = "warn"):
    """Thin a sparse map to ``density`` (a fraction of **all image pixels**), keeping a random subset.

    Each existing point is kept independently with probability ``p = min(1, density / current)``, where
    ``current`` is the map's own fraction of pixels with a point (per map, over the last two axes). The expected
    density is then exactly ``density`` whenever ``density <= current``. Points cannot be added: when
    ``density > current`` every point is kept and ``on_excess`` decides what else happens.

    Args:
        sparse: ``(H,W)``, ``(1,H,W)`` or ``(B,1,H,W)`` (any leading axes) sparse depth, metres, ``0`` = none;
            numpy or torch.
        density: target fraction of image pixels in ``[0, 1]`` (Table III: 0.01, 0.025, 0.05).
        seed: int seed (exactly one of ``seed`` / ``generator``).
        generator: ``numpy.random.Generator`` (numpy input) or ``torch.Generator`` (torch input).
        on_excess: ``"warn"`` (default: a ``RuntimeWarning``, all points kept), ``"error"`` (``ValueError``) or
            ``"ignore"`` (all points kept silently) when the target exceeds the current density.

    Returns:
        A subset of the input points (same shape, dtype, kind and device); values of kept points are unchanged.
    """
    if on_excess not in ("warn", "error", "ignore"):
        raise ValueError(f"resample_to_density: on_excess must be 'warn', 'error' or 'ignore', got {on_excess!r}")
    sparse = _as_array(sparse, "resample_to_density")
    density = _check_density(density, "resample_to_density")
    if sparse.ndim < 2:
        raise ValueError(f"resample_to_density: expected at least (H,W), got shape {tuple(sparse.shape)}")
    is_t = torch.is_tensor(sparse)
    valid = sparse > 0
    current = valid.to(torch.float64).mean(dim=(-2, -1), keepdim=True) if is_t else \
        valid.mean(axis=(-2, -1), keepdims=True)
    excess = current < density
    if bool(excess.any()) and on_excess != "ignore":
        worst = float(current.min())
        msg = (f"resample_to_density: target density {density:.4%} exceeds the current density {worst:.4%} of "
               f"(at least) one map; points cannot be added, all of its points are kept")
        if on_excess == "error":
            raise ValueError(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
    if is_t:
        p = torch.where(current > 0, (density / current.clamp(min=1e-300)).clamp(max=1.0),
                        torch.ones_like(current))
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            p = np.where(current > 0, np.minimum(1.0, density / np.maximum(current, 1e-300)), 1.0)
    u = _uniform_like(sparse, seed=seed, generator=generator, fn="resample_to_density")
    keep = valid & (u < p)
    if is_t:
        return torch.where(keep, sparse, torch.zeros_like(sparse))
    return np.where(keep, sparse, np.zeros_like(sparse))


def ring_ids_from_scan_order(points, *, seam_azimuth_deg: float = 0.0, wrap_jump_deg: float = 10.0) -> np.ndarray:
    """Recover the laser ring of every point of a KITTI Velodyne scan from the order of the points.

    KITTI's ``velodyne_points/*.bin`` store a sweep ring by ring (top laser first), each ring in increasing
    azimuth ``atan2(y, x)``. The sweep starts at the camera trigger, straight ahead (azimuth ``seam_azimuth_deg``,
    about 0 deg), so in scan order ring k runs from the seam up through +180 deg, wraps, and comes back from
    -180 deg up to the seam, and ring k+1 starts there. Two things mark ring k's points therefore:

    * an azimuth *decrease* of more than ``wrap_jump_deg`` between consecutive points closes a "segment" (within
      one ring the azimuth only grows; on scans cut to the front view the wrap is the +45 -> -45 deg jump), and
    * in segment s, the points left of the seam (azimuth < seam) are the end of ring s-1, the others ring s.

    So ``ring = segment - (azimuth < seam)``, shifted to start at 0. A ring with no return at all is not seen
    (ids then count the rings present, top first). On the 77 full sweeps of the project's KITTI snippet this
    gives exactly 64 rings with decreasing elevation; the partial sweep (frame 77) gives its 39 upper rings.

    Args:
        points: ``(N, >=3)`` float array of Velodyne-frame points ``x`` (forward), ``y`` (left), ``z`` (up), metres,
            in the file's order.
        seam_azimuth_deg: azimuth where each sweep (and each ring) starts, degrees.
        wrap_jump_deg: an azimuth decrease larger than this (degrees) between consecutive points starts a new
            segment.

    Returns:
        ``(N,)`` int64 ring ids (0 = the top ring present in the scan).
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"ring_ids_from_scan_order: expected points of shape (N, >=3), got {pts.shape}")
    if len(pts) == 0:
        return np.zeros(0, dtype=np.int64)
    az = np.degrees(np.arctan2(pts[:, 1].astype(np.float64), pts[:, 0].astype(np.float64)))
    segment = np.concatenate([[0], np.cumsum(np.diff(az) < -float(wrap_jump_deg))])
    ring = segment - (az < float(seam_azimuth_deg)).astype(np.int64)
    return (ring - ring.min()).astype(np.int64)


def ring_subsample(points_or_ring_ids, keep_every: int = 2, offset: int = 0, **ring_kwargs) -> np.ndarray:
    """Mask keeping every ``keep_every``-th laser ring: ``ring_id % keep_every == offset``.

    Args:
        points_or_ring_ids: ``(N,)`` integer ring ids, or an ``(N, >=3)`` float point array in scan order (ring ids
            are then recovered with :func:`ring_ids_from_scan_order`).
        keep_every: k >= 1 (1 keeps every ring; 2 halves the vertical resolution, 64 -> 32 rings).
        offset: which residue to keep, ``0 <= offset < keep_every``.
        **ring_kwargs: passed to :func:`ring_ids_from_scan_order` (``seam_azimuth_deg``, ``wrap_jump_deg``).

    Returns:
        ``(N,)`` bool mask of the points to keep.
    """
    keep_every, offset = int(keep_every), int(offset)
    if keep_every < 1 or not (0 <= offset < keep_every):
        raise ValueError(f"ring_subsample: need keep_every >= 1 and 0 <= offset < keep_every, "
                         f"got keep_every={keep_every}, offset={offset}")
    arr = np.asarray(points_or_ring_ids)
    if arr.ndim == 1:
        if arr.size and not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"ring_subsample: 1-D input must hold integer ring ids, got dtype {arr.dtype}")
        rings = arr.astype(np.int64)
    elif arr.ndim == 2:
        rings = ring_ids_from_scan_order(arr, **ring_kwargs)
    else:
        raise ValueError(f"ring_subsample: expected (N,) ring ids or (N, >=3) points, got shape {arr.shape}")
    return (rings % keep_every) == offset
