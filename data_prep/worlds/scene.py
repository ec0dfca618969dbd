"""Scene primitives and vectorised numpy ray casting.

World frame: x right, **y down**, z forward (the OpenCV camera axes of a level camera with zero yaw);
the ground is the plane ``y = 0`` and "up" is ``-y``. Every primitive has an object frame
``X_world = centre + Ry(yaw) @ X_local`` (rotation about the world y axis only):

- ``BOX``: the axis-aligned box ``|X_local| <= half`` of its object frame, seen from outside;
- ``SPHERE``: the sphere of radius ``half[0]`` around the centre;
- ``ROOM``: a box seen from inside (an inside-out box: the ray's exit point is the hit).

Camera rays are ``d = R @ K^-1 [u, v, 1]`` (pixel centres at integer coordinates), so the ray parameter
``t`` of a hit *is* the z-depth along the optical axis. Rays of other sensors (the LiDAR) use unit
directions, so there ``t`` is the range.

The camera cast culls primitives against the view frustum and tests each one only against the pixels of
its projected bounding rectangle (exact convex-hull bound, also for boxes that cross the near plane);
that keeps a frame of a street with ~100 visible primitives at a few milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BOX, SPHERE, ROOM = 0, 1, 2
SKY = -1  # prim index of a ray that hits nothing (within ``far``)
GROUND = -2  # prim index of a hit of the ground plane y = 0

_EPS_T = 1e-4
# corner c of a box has local signs ((c>>0)&1, (c>>1)&1, (c>>2)&1) for (x, y, z)
_CORNER_SIGNS = np.array([[(c >> 0) & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)],
                         dtype=np.float64) * 2.0 - 1.0
_EDGES = np.array([(a, a | (1 << k)) for k in range(3) for a in range(8) if not a & (1 << k)])


def rot_y(yaw):
    """Rotation matrix about the (downward) world y axis.

    Args:
        yaw: angle in radians (scalar). A positive yaw turns the forward axis +z towards +x (right).

    Returns:
        (3, 3) float64 ``[[c, 0, s], [0, 1, 0], [-s, 0, c]]``.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass
class Primitives:
    """A flat list of primitives (arrays of length N).

    Attributes:
        kind: (N,) int8, BOX / SPHERE / ROOM.
        centre: (N, 3) float64, world position of the object frame's origin (metres).
        half: (N, 3) float64, half extents in the object frame (sphere: radius in column 0).
        yaw: (N,) float64, rotation of the object frame about world y (radians).
        material: (N,) int32, row of the world's material table.
    """

    kind: np.ndarray
    centre: np.ndarray
    half: np.ndarray
    yaw: np.ndarray
    material: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.shape[0])

    @staticmethod
    def empty() -> "Primitives":
        """An empty list."""
        return Primitives(np.zeros(0, np.int8), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                          np.zeros(0, np.int32))

    @staticmethod
    def concat(*parts: "Primitives") -> "Primitives":
        """Concatenate lists (order kept, so prim indices of the first part are unchanged)."""
        parts = [p for p in parts if p is not None and len(p) > 0]
        if not parts:
            return Primitives.empty()
        return Primitives(
            np.concatenate([p.kind for p in parts]).astype(np.int8),
            np.concatenate([p.centre for p in parts]).astype(np.float64),
            np.concatenate([p.half for p in parts]).astype(np.float64),
            np.concatenate([p.yaw for p in parts]).astype(np.float64),
            np.concatenate([p.material for p in parts]).astype(np.int32),
        )

    def subset(self, index: np.ndarray) -> "Primitives":
        """The primitives at ``index``."""
        return Primitives(self.kind[index], self.centre[index], self.half[index], self.yaw[index],
                          self.material[index])


class PrimBuilder:
    """Accumulates primitives one by one (a convenience for the world builders)."""

    def __init__(self):
        self._rows = []

    def box(self, centre, half, yaw, material) -> int:
        """Add a box; returns its index."""
        self._rows.append((BOX, centre, half, yaw, material))
        return len(self._rows) - 1

    def sphere(self, centre, radius, material) -> int:
        """Add a sphere; returns its index."""
        self._rows.append((SPHERE, centre, (radius, radius, radius), 0.0, material))
        return len(self._rows) - 1

    def room(self, centre, half, yaw, material) -> int:
        """Add an inside-out box; returns its index."""
        self._rows.append((ROOM, centre, half, yaw, material))
        return len(self._rows) - 1

    def build(self) -> Primitives:
        """The accumulated list as arrays."""
        if not self._rows:
            return Primitives.empty()
        kind, centre, half, yaw, mat = zip(*self._rows)
        return Primitives(np.array(kind, np.int8), np.array(centre, np.float64).reshape(-1, 3),
                          np.array(half, np.float64).reshape(-1, 3), np.array(yaw, np.float64),
                          np.array(mat, np.int32))


@dataclass
class Hits:
    """Result of a ray cast (all arrays flattened to the hit rays where noted).

    Attributes:
        t: (...) float32 ray parameter of the nearest hit (camera: z-depth in metres; unit rays: range);
            ``inf`` where nothing was hit.
        prim: (...) int32 index of the hit primitive, ``GROUND`` (-2) or ``SKY`` (-1).
        point: (...,3) float32 world hit point (NaN where sky).
        local: (...,3) float32 hit point in the hit object's frame (world frame for the ground).
        normal: (...,3) float32 unit world normal facing the ray origin (0 where sky).
        face: (...) int8 face id: 2*axis + (local coordinate > 0) for boxes/rooms, dominant normal axis
            likewise for spheres, 2 (the y axis, upward) for the ground, -1 for sky.
    """

    t: np.ndarray
    prim: np.ndarray
    point: np.ndarray
    local: np.ndarray
    normal: np.ndarray
    face: np.ndarray


def camera_rays(K: np.ndarray, height: int, width: int) -> np.ndarray:
    """Camera-frame ray directions ``K^-1 [u, v, 1]`` of every pixel centre.

    Args:
        K: (3, 3) intrinsics in pixels.
        height, width: image size.

    Returns:
        (H, W, 3) float32 directions with z = 1 (so a ray parameter is a z-depth).
    """
    Kinv = np.linalg.inv(np.asarray(K, np.float64))
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    d = pix @ Kinv.T
    return (d / d[..., 2:3]).astype(np.float32)


def _prim_frames(prims: Primitives, origin: np.ndarray):
    """Per-primitive float32 constants of a cast from ``origin``.

    Returns:
        dict with ``c``, ``s`` (cos/sin of the yaw), ``o_local`` (N, 3) the origin in the object
        frame, ``lo``/``hi`` (3, N) the slab planes relative to that origin (``-half - o``,
        ``half - o``), ``rel`` (N, 3) origin minus centre, ``r2`` squared sphere radii and ``half``.
    """
    c = np.cos(prims.yaw)
    s = np.sin(prims.yaw)
    rel = origin[None, :] - prims.centre
    o_local = np.stack([c * rel[:, 0] - s * rel[:, 2], rel[:, 1], s * rel[:, 0] + c * rel[:, 2]], 1)
    return {"c": c.astype(np.float32), "s": s.astype(np.float32), "o_local": o_local.astype(np.float32),
            "lo": np.ascontiguousarray((-prims.half - o_local).T.astype(np.float32)),
            "hi": np.ascontiguousarray((prims.half - o_local).T.astype(np.float32)),
            "rel": rel.astype(np.float32), "half": prims.half.astype(np.float32),
            "r2": (prims.half[:, 0] ** 2).astype(np.float32),
            # face-axis test: |p| / half for boxes, |p| for spheres (dominant normal axis)
            "inv_half": np.ascontiguousarray(
                np.where((prims.kind == SPHERE)[:, None], 1.0, 1.0 / np.maximum(prims.half, 1e-9))
                .T.astype(np.float32)),
            "ox": o_local[:, 0].astype(np.float32), "oy": o_local[:, 1].astype(np.float32),
            "oz": o_local[:, 2].astype(np.float32),
            "flip": np.where(prims.kind == ROOM, -1.0, 1.0).astype(np.float32)}


_MISS = np.float32(1e30)  # ray parameter of a miss inside the intersection kernels


def _box_pairs(kind, consts, q, dx, dy, dz) -> np.ndarray:
    """Slab test of ray/box pairs (q: box index per pair; d*: ray directions per pair)."""
    c, s, lo, hi = consts["c"], consts["s"], consts["lo"], consts["hi"]
    cq, sq = c[q], s[q]
    lx = cq * dx - sq * dz
    lz = sq * dx + cq * dz
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        tn = tf = None
        for k, lk in ((0, lx), (1, dy), (2, lz)):
            inv = np.float32(1.0) / lk
            t1 = lo[k][q] * inv
            t2 = hi[k][q] * inv
            a, b = np.fmin(t1, t2), np.fmax(t1, t2)
            tn = a if tn is None else np.fmax(tn, a)
            tf = b if tf is None else np.fmin(tf, b)
    hit = (tn <= tf) & (tn > _EPS_T)
    t = np.fmax(tn, (~hit) * _MISS)
    room = kind[q] == ROOM
    if room.any():  # seen from inside: the exit point
        t = np.where(room, np.where(tf > _EPS_T, tf, _MISS), t)
    return t


def _sphere_pairs(consts, q, dx, dy, dz) -> np.ndarray:
    """First crossing of ray/sphere pairs."""
    oc = consts["rel"][q]
    a = dx * dx + dy * dy + dz * dz
    b = dx * oc[:, 0] + dy * oc[:, 1] + dz * oc[:, 2]
    cc = (oc * oc).sum(1) - consts["r2"][q]
    disc = b * b - a * cc
    with np.errstate(invalid="ignore"):
        ts = (-b - np.sqrt(disc)) / a
    return np.where((disc >= 0) & (ts > _EPS_T), ts, _MISS)


def _pairs_from_rects(idx, r0, r1, c0, c1, ncols: int):
    """All (primitive, ray) pairs of the index rectangles ``[r0:r1, c0:c1]`` of a ray grid.

    Returns:
        (pair_prim, pair_ray) int64 arrays; ``pair_ray`` indexes the flattened grid.
    """
    h = r1 - r0
    w = c1 - c0
    area = h * w
    total = int(area.sum())
    if total == 0:
        z = np.zeros(0, np.int64)
        return z, z
    rep = np.repeat(np.arange(idx.shape[0]), area)
    start = np.cumsum(area) - area
    k = np.arange(total, dtype=np.int64) - start[rep]
    wr = w[rep]
    row = r0[rep] + k // wr
    col = c0[rep] + k % wr
    return idx[rep], row * ncols + col


def _zbuffer(T: np.ndarray, P: np.ndarray, pp: np.ndarray, ray: np.ndarray, t: np.ndarray):
    """Keep the nearest hit per ray (in place on the flat buffers T, P)."""
    m = t < T[ray]
    pp, ray, t = pp[m], ray[m], t[m]
    np.minimum.at(T, ray, t)
    win = t == T[ray]
    P[ray[win]] = pp[win]


def _finish(prims: Primitives, consts, origin, D, t, prim):
    """Hit points, object-frame points, normals and face ids of the final hits (flat arrays).

    Args:
        prims: the primitives; consts: ``_prim_frames(prims, origin)`` (or None when no prims).
        origin: (3,) ray origin; D: (N, 3) float32 ray directions; t: (N,) ray parameters;
        prim: (N,) hit primitive indices (or GROUND / SKY).
    """
    n = t.shape[0]
    sky = prim == SKY
    tt = np.where(sky, np.float32(np.nan), t)
    Dx, Dy, Dz = (np.ascontiguousarray(D[:, k]) for k in range(3))
    point = np.empty((n, 3), np.float32)
    for k, dk in enumerate((Dx, Dy, Dz)):
        point[:, k] = np.float32(origin[k]) + tt * dk
    local = np.zeros((n, 3), np.float32)
    normal = np.zeros((n, 3), np.float32)
    face = np.full(n, -1, np.int8)
    g = np.nonzero(prim == GROUND)[0]
    for k in range(3):
        local[g, k] = point[g, k]
    normal[g, 1] = -1.0
    face[g] = 2
    o = np.nonzero(prim >= 0)[0]
    if o.size:
        c, s = consts["c"], consts["s"]
        idx = prim[o]
        to = t[o]
        cq, sq = c[idx], s[idx]
        dxo, dyo, dzo = Dx[o], Dy[o], Dz[o]
        # object-frame point from the origin in the object frame (precise also far from the world origin)
        lx = consts["ox"][idx] + to * (cq * dxo - sq * dzo)
        ly = consts["oy"][idx] + to * dyo
        lz = consts["oz"][idx] + to * (sq * dxo + cq * dzo)
        # face axis: the coordinate closest to its slab (relative to the half extent)
        ihx, ihy, ihz = consts["inv_half"]
        rx, ry, rz = np.abs(lx) * ihx[idx], np.abs(ly) * ihy[idx], np.abs(lz) * ihz[idx]
        a0 = (rx >= ry) & (rx >= rz)
        a1 = ~a0 & (ry >= rz)
        a2 = ~(a0 | a1)
        sel = lx * a0 + ly * a1 + lz * a2
        sg = np.float32(2.0) * (sel >= 0) - np.float32(1.0)
        sgn = sg * consts["flip"][idx]  # ROOM normals point inwards
        nlx, nly, nlz = sgn * a0, sgn * a1, sgn * a2
        sph = np.nonzero(prims.kind[idx] == SPHERE)[0]
        if sph.size:
            r = consts["half"][idx[sph], 0]
            nlx[sph], nly[sph], nlz[sph] = lx[sph] / r, ly[sph] / r, lz[sph] / r
        nwx = cq * nlx + sq * nlz
        nwz = -sq * nlx + cq * nlz
        if sph.size:
            inv = np.float32(1.0) / np.sqrt(nwx[sph] ** 2 + nly[sph] ** 2 + nwz[sph] ** 2)
            nwx[sph] *= inv
            nly[sph] *= inv
            nwz[sph] *= inv
        for k, (lv, nv) in enumerate(((lx, nwx), (ly, nly), (lz, nwz))):
            local[o, k] = lv
            normal[o, k] = nv
        face[o] = (2 * (a1 + 2 * a2) + (sg > 0)).astype(np.int8)
    return point, local, normal, face


def _normalised_bounds(prims: Primitives, E: np.ndarray, far: float, near: float = 0.05):
    """Bounds of each primitive's projection ``(x/z, y/z)`` in the frame ``X' = E X`` (z forward).

    The box (a sphere's bounding cube) is clipped at ``z = near`` first, so the bound is exact for the
    convex hull also when the box crosses the near plane. ROOM boxes (the viewer inside) get infinite
    bounds.

    Returns:
        (index of the primitives kept, pmin, pmax, qmin, qmax) float64 arrays.
    """
    n = len(prims)
    if n == 0:
        z = np.zeros(0)
        return np.zeros(0, np.int64), z, z, z, z
    R, tv = E[:3, :3], E[:3, 3]
    half = prims.half
    local = _CORNER_SIGNS[None, :, :] * half[:, None, :]  # (n, 8, 3)
    c, s = np.cos(prims.yaw), np.sin(prims.yaw)
    wx = c[:, None] * local[..., 0] + s[:, None] * local[..., 2]
    wz = -s[:, None] * local[..., 0] + c[:, None] * local[..., 2]
    world = np.stack([wx, local[..., 1], wz], axis=-1) + prims.centre[:, None, :]
    cam = world @ R.T + tv  # (n, 8, 3)
    radius = np.linalg.norm(half, axis=1)
    cen_cam = prims.centre @ R.T + tv
    room = prims.kind == ROOM
    keep = ((np.linalg.norm(cen_cam, axis=1) - radius < far) & (cam[..., 2].max(axis=1) > near)) | room
    a, b = cam[:, _EDGES[:, 0]], cam[:, _EDGES[:, 1]]  # (n, 12, 3)
    za, zb = a[..., 2], b[..., 2]
    cross = (za - near) * (zb - near) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(cross, (near - za) / (zb - za), 0.0)
    pc = a + f[..., None] * (b - a)
    pts = np.concatenate([cam, pc], axis=1)
    ok = np.concatenate([cam[..., 2] >= near, cross], axis=1)
    z = np.where(ok, np.maximum(pts[..., 2], near), 1.0)
    p = pts[..., 0] / z
    q = pts[..., 1] / z
    pmin = np.where(ok, p, np.inf).min(axis=1)
    pmax = np.where(ok, p, -np.inf).max(axis=1)
    qmin = np.where(ok, q, np.inf).min(axis=1)
    qmax = np.where(ok, q, -np.inf).max(axis=1)
    pmin[room], qmin[room] = -np.inf, -np.inf
    pmax[room], qmax[room] = np.inf, np.inf
    idx = np.nonzero(keep)[0]
    return idx, pmin[idx], pmax[idx], qmin[idx], qmax[idx]


def _ground_init(origin, dy, far, ground: bool):
    T = np.full(dy.shape, np.float32(far), np.float32)
    P = np.full(dy.shape, SKY, np.int32)
    if ground and origin[1] < 0:
        with np.errstate(divide="ignore"):
            tg = np.float32(-origin[1]) / dy
        m = (dy > 0) & (tg > _EPS_T) & (tg < T)
        T[m] = tg[m]
        P[m] = GROUND
    return T, P


def _cast_grid(prims, origin, D, idx, r0, r1, c0, c1, far, ground, detail: bool = True):
    """Cast a grid of rays (D: (R, C, 3) float32) against the primitives' index rectangles."""
    nr, nc = D.shape[:2]
    Df = D.reshape(-1, 3)
    dx, dy, dz = (np.ascontiguousarray(Df[:, k]) for k in range(3))
    T, P = _ground_init(origin, dy, far, ground)
    consts = _prim_frames(prims, origin) if len(prims) else None
    if idx.size:
        order = np.argsort(prims.kind[idx] == SPHERE, kind="stable")  # boxes first, then spheres
        idx, r0, r1, c0, c1 = idx[order], r0[order], r1[order], c0[order], c1[order]
        pp, ray = _pairs_from_rects(idx, r0, r1, c0, c1, nc)
        if pp.size:
            n_box = int(((r1 - r0) * (c1 - c0))[prims.kind[idx] != SPHERE].sum())
            t = np.empty(pp.shape[0], np.float32)
            pdx, pdy, pdz = dx[ray], dy[ray], dz[ray]
            if n_box:
                t[:n_box] = _box_pairs(prims.kind, consts, pp[:n_box], pdx[:n_box], pdy[:n_box], pdz[:n_box])
            if n_box < pp.shape[0]:
                t[n_box:] = _sphere_pairs(consts, pp[n_box:], pdx[n_box:], pdy[n_box:], pdz[n_box:])
            _zbuffer(T, P, pp, ray, t)
    T[P == SKY] = np.inf
    if not detail:
        tt = np.where(P == SKY, np.float32(np.nan), T)
        point = origin[None, :].astype(np.float32) + tt[:, None] * Df
        return Hits(T.reshape(nr, nc), P.reshape(nr, nc), point.reshape(nr, nc, 3), None, None, None)
    point, local, normal, face = _finish(prims, consts, origin, Df, T, P)
    return Hits(T.reshape(nr, nc), P.reshape(nr, nc), point.reshape(nr, nc, 3),
                local.reshape(nr, nc, 3), normal.reshape(nr, nc, 3), face.reshape(nr, nc))


def cast_camera(prims: Primitives, K: np.ndarray, pose: np.ndarray, height: int, width: int, *,
                ground: bool = True, far: float = 400.0, rays: np.ndarray | None = None) -> Hits:
    """Cast one ray per pixel centre of a pinhole camera.

    Args:
        prims: the scene's primitives (world frame).
        K: (3, 3) intrinsics (pixels, zero skew).
        pose: (4, 4) camera-to-world pose (OpenCV camera axes).
        height, width: image size.
        ground: intersect the ground plane y = 0 as well.
        far: maximum z-depth (metres); anything farther is sky.
        rays: optional precomputed ``camera_rays(K, height, width)``.

    Returns:
        Hits with arrays of shape (H, W) / (H, W, 3); ``t`` is the z-depth (inf = sky).
    """
    K = np.asarray(K, np.float64)
    if abs(K[0, 1]) > 1e-12:
        raise ValueError("cast_camera: K must have zero skew")
    pose = np.asarray(pose, np.float64)
    if rays is None:
        rays = camera_rays(K, height, width)
    origin = pose[:3, 3].copy()
    D = rays @ pose[:3, :3].astype(np.float32).T
    idx, pmin, pmax, qmin, qmax = _normalised_bounds(prims, np.linalg.inv(pose), far)
    with np.errstate(invalid="ignore"):
        c0 = np.clip(np.floor(K[0, 0] * pmin + K[0, 2]), 0, width).astype(np.int64)
        c1 = np.clip(np.ceil(K[0, 0] * pmax + K[0, 2]) + 1, 0, width).astype(np.int64)
        r0 = np.clip(np.floor(K[1, 1] * qmin + K[1, 2]), 0, height).astype(np.int64)
        r1 = np.clip(np.ceil(K[1, 1] * qmax + K[1, 2]) + 1, 0, height).astype(np.int64)
    ok = (c1 > c0) & (r1 > r0)
    return _cast_grid(prims, origin, D, idx[ok], r0[ok], r1[ok], c0[ok], c1[ok], far, ground)


def cast_spherical_grid(prims: Primitives, pose: np.ndarray, elevation: np.ndarray,
                        azimuth: np.ndarray, *, azimuth_offsets: np.ndarray | None = None,
                        ground: bool = True, far: float = 120.0, detail: bool = True) -> Hits:
    """Cast the unit rays of a rotating multi-beam sensor (a LiDAR) from one origin.

    Args:
        prims: the scene's primitives (world frame).
        pose: (4, 4) sensor-to-world pose in camera-style axes (x right, y down, z forward).
        elevation: (R,) beam elevations (radians, up positive), strictly decreasing.
        azimuth: (A,) azimuths (radians, left positive as in a Velodyne frame), strictly decreasing
            (so columns run left to right), all within (-pi/2, pi/2).
        azimuth_offsets: optional (R,) per-beam azimuth offsets (radians), each smaller in magnitude
            than the smallest azimuth step (the per-laser rotational offsets of a real sensor).
        ground: intersect the ground plane.
        far: maximum range (metres).
        detail: also compute object-frame points, normals and faces (not needed for a LiDAR).

    Returns:
        Hits with (R, A) arrays; ``t`` is the range (inf = no return).
    """
    el = np.asarray(elevation, np.float64)
    az = np.asarray(azimuth, np.float64)
    if np.any(np.diff(el) >= 0) or np.any(np.diff(az) >= 0) or np.any(np.abs(az) >= np.pi / 2):
        raise ValueError("cast_spherical_grid: elevations and azimuths must be strictly decreasing "
                         "and |azimuth| < pi/2")
    pose = np.asarray(pose, np.float64)
    az_rc = az[None, :] + (0.0 if azimuth_offsets is None else np.asarray(azimuth_offsets)[:, None])
    if azimuth_offsets is not None and az.size > 1:
        if np.abs(azimuth_offsets).max() >= np.abs(np.diff(az)).min():
            raise ValueError("cast_spherical_grid: |azimuth_offsets| must be below the azimuth step")
    ce, se = np.cos(el)[:, None], np.sin(el)[:, None]
    ca, sa = np.cos(az_rc), np.sin(az_rc)
    local = np.stack(np.broadcast_arrays(-ce * sa, -se, ce * ca), axis=-1)  # (R, A, 3) right/down/fwd
    D = (local @ pose[:3, :3].T).astype(np.float32)
    origin = pose[:3, 3].copy()
    idx, pmin, pmax, qmin, qmax = _normalised_bounds(prims, np.linalg.inv(pose), far)
    # columns: p = x/z = -tan(az) increases along the columns
    pcol = -np.tan(az)
    c0 = np.searchsorted(pcol, pmin, side="left")
    c1 = np.searchsorted(pcol, pmax, side="right")
    c0 = np.maximum(c0 - 1, 0)
    c1 = np.minimum(c1 + 1, az.size)
    ok = c1 > c0
    idx, c0, c1, qmin, qmax = idx[ok], c0[ok], c1[ok], qmin[ok], qmax[ok]
    # rows: q = y/z = -tan(el)/cos(az) over the columns' cos(az) range [cmin, cmax]
    a0, a1 = az[c0], az[c1 - 1]
    cmin = np.minimum(np.cos(a0), np.cos(a1))
    cmax = np.where((a0 >= 0) & (a1 <= 0), 1.0, np.maximum(np.cos(a0), np.cos(a1)))
    te = -np.tan(el)[None, :]
    q1 = te / cmax[:, None]
    q2 = te / cmin[:, None]
    lo, hi = np.minimum(q1, q2), np.maximum(q1, q2)
    inc = (hi >= qmin[:, None]) & (lo <= qmax[:, None])  # (n, R), contiguous per primitive
    anyr = inc.any(axis=1)
    r0 = np.argmax(inc, axis=1)
    r1 = el.size - np.argmax(inc[:, ::-1], axis=1)
    r0 = np.maximum(r0 - 1, 0)
    r1 = np.minimum(r1 + 1, el.size)
    return _cast_grid(prims, origin, D, idx[anyr], r0[anyr], r1[anyr], c0[anyr], c1[anyr], far, ground,
                      detail=detail)


def cast_rays(prims: Primitives, origin: np.ndarray, dirs: np.ndarray, *, ground: bool = True,
              far: float = 120.0) -> Hits:
    """Cast rays from one origin in arbitrary directions against every primitive (no culling;
    a slow reference for tests and small ray sets).

    Args:
        prims: the scene's primitives (world frame).
        origin: (3,) world origin of all rays (metres).
        dirs: (N, 3) world directions; with unit directions ``t`` is the range.
        ground: intersect the ground plane y = 0.
        far: maximum ray parameter.

    Returns:
        Hits with (N,) / (N, 3) arrays.
    """
    origin = np.asarray(origin, np.float64)
    D = np.asarray(dirs, np.float32).reshape(1, -1, 3)
    n, m = D.shape[1], len(prims)
    idx = np.arange(m)
    hits = _cast_grid(prims, origin, D, idx, np.zeros(m, np.int64), np.ones(m, np.int64),
                      np.zeros(m, np.int64), np.full(m, n, np.int64), far, ground)
    return Hits(hits.t[0], hits.prim[0], hits.point[0], hits.local[0], hits.normal[0], hits.face[0])
