"""Render the geometry of one frame: cast the camera rays once, then albedo, normals and ranges.

Everything here is shared by all lighting conditions of a frame; ``shading.render_condition`` turns it
into an image per condition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import textures as tx
from .scene import GROUND, SKY, Hits, Primitives, camera_rays, cast_camera


@dataclass
class FrameRender:
    """Geometry and albedo of one rendered frame (shared by all conditions).

    Attributes:
        hits: the camera Hits (H, W).
        depth: (H, W) float32 z-depth in metres, inf at sky.
        sky: (H, W) bool.
        albedo: (H, W, 3) float32.
        normal: (H, W, 3) float32 world normals.
        ray_range: (H, W) float32 distance along the ray (inf at sky).
        dirs_unit: (H, W, 3) float32 unit world view directions.
        prims: the frame's primitives.
    """

    hits: Hits
    depth: np.ndarray
    sky: np.ndarray
    albedo: np.ndarray
    normal: np.ndarray
    ray_range: np.ndarray
    dirs_unit: np.ndarray
    prims: Primitives


def render_geometry(prims: Primitives, materials, noise: tx.Noise, K, pose, height, width, *,
                    rays=None, ground_fn=None, far: float = 400.0, ground: bool = True) -> FrameRender:
    """Cast the camera rays once and compute everything shading needs (albedo, normals, ranges).

    Args:
        prims: the frame's primitives.
        materials: ``MaterialTable.arrays()``.
        noise: the world's Noise.
        K: (3, 3) intrinsics; pose: (4, 4) camera-to-world.
        height, width: image size.
        rays: optional ``camera_rays(K, height, width)``.
        ground_fn: ``f(x, z, fw) -> (N, 3)`` albedo of ground hits (None: no ground hits expected).
        far: far limit of the z-depth (metres).
        ground: cast against the ground plane.

    Returns:
        FrameRender.
    """
    if rays is None:
        rays = camera_rays(K, height, width)
    hits = cast_camera(prims, K, pose, height, width, ground=ground, far=far, rays=rays)
    R = np.asarray(pose, np.float64)[:3, :3].astype(np.float32)
    D = rays @ R.T
    ray_len = np.linalg.norm(D, axis=-1)
    dirs_unit = D / ray_len[..., None]
    sky = hits.prim == SKY
    depth = hits.t
    rng_ = np.where(sky, np.inf, depth * ray_len).astype(np.float32)
    albedo = np.zeros((height, width, 3), np.float32)
    flat_p = hits.prim.reshape(-1)
    cos_inc = np.abs((hits.normal * dirs_unit).sum(-1)).reshape(-1)
    fw = tx.footprint(np.where(sky, 0.0, depth).reshape(-1), ray_len.reshape(-1), cos_inc,
                      float(K[0][0]))
    alb = albedo.reshape(-1, 3)
    obj = np.nonzero(flat_p >= 0)[0]
    if obj.size:
        pi = flat_p[obj]
        alb[obj] = tx.object_albedo(noise, materials, prims.material[pi], hits.local.reshape(-1, 3)[obj],
                                    hits.face.reshape(-1)[obj], prims.half[pi], fw[obj])
    gnd = np.nonzero(flat_p == GROUND)[0]
    if gnd.size and ground_fn is not None:
        pts = hits.point.reshape(-1, 3)[gnd]
        alb[gnd] = ground_fn(pts[:, 0], pts[:, 2], fw[gnd])
    return FrameRender(hits, depth, sky, albedo, hits.normal, rng_, dirs_unit.astype(np.float32), prims)
