"""World-anchored procedural textures (albedo as a function of the hit point in the object's frame).

A texture is evaluated on 2-D *surface coordinates* ``(a, b)`` in metres that are a fixed function of the
3-D hit point in the object's own frame (world frame for static objects and the ground, the car's frame
for moving cars), so a surface point has the same albedo from every view. For a box face the coordinates
are (along the face, height above the box's bottom); for a top/bottom face (x, z); a sphere uses the
face of its dominant normal axis (tri-planar without blending); the ground uses world (x, z) and the
road coordinates (s along the road, d to its right).

Anti-aliasing: every pattern is box-filtered over the pixel's footprint ``fw`` on the surface (metres per
pixel): noise octaves whose wavelength is below ~2 footprints fade to their mean, and stripes, grids,
bricks and windows use the exact integral of a pulse train over the footprint. So a texture keeps as
much high-frequency detail as the resolution can carry without aliasing into view-dependent noise, which
is what keeps the photometric error between neighbouring frames small at 64x224.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TABLE = 256  # period of the value-noise lattice (cells)

# pattern ids
FACADE, BRICK, CAR_BODY, CAR_GLASS, METAL, BARK, FOLIAGE, ROOF = 0, 1, 2, 3, 4, 5, 6, 7
PLANKS, TILES, PAINT, CEILING, WOOD, FABRIC, BOOKS, PLAIN = 8, 9, 10, 11, 12, 13, 14, 15
N_PATTERNS = 16


class Noise:
    """Periodic 2-D value noise (smoothstep-interpolated random lattice) and a cell hash.

    Args:
        seed: seed of the random lattice (deterministic).
    """

    def __init__(self, seed: int):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7E47]))
        self.table = rng.random((TABLE, TABLE)).astype(np.float32)
        self._flat = self.table.reshape(-1)
        # padded by one wrapped row and column, so the four lattice neighbours are base + (0, 1, P, P+1)
        self._pad = np.pad(self.table, ((0, 1), (0, 1)), mode="wrap").reshape(-1)

    def cell(self, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
        """Hash of integer cells in [0, 1) (period 256)."""
        ia = np.asarray(ia).astype(np.int32) & (TABLE - 1)
        ib = np.asarray(ib).astype(np.int32) & (TABLE - 1)
        return self._flat[ib * TABLE + ((ia * 37 + ib * 11) & (TABLE - 1))]

    def value(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Value noise in [0, 1] at lattice coordinates (a, b) (one lattice cell = 1 unit)."""
        fa = np.floor(a)
        fb = np.floor(b)
        ta = (a - fa).astype(np.float32)
        tb = (b - fb).astype(np.float32)
        P = TABLE + 1
        base = (fb.astype(np.int32) & (TABLE - 1)) * P + (fa.astype(np.int32) & (TABLE - 1))
        t = self._pad
        v00 = t[base]
        v10 = t[base + 1]
        v01 = t[base + P]
        v11 = t[base + (P + 1)]
        ta = ta * ta * (3.0 - 2.0 * ta)
        tb = tb * tb * (3.0 - 2.0 * tb)
        top = v00 + (v10 - v00) * ta
        bot = v01 + (v11 - v01) * ta
        return top + (bot - top) * tb

    def fbm(self, a, b, fw, wavelength, octaves: int = 4, gain: float = 0.5, offset=0.0,
            stretch: float = 1.0) -> np.ndarray:
        """Anti-aliased fractal value noise in [0, 1] (mean 0.5).

        Args:
            a, b: surface coordinates (metres), arrays of one shape.
            fw: pixel footprint on the surface (metres), same shape (or scalar).
            wavelength: wavelength of the first octave (metres), scalar or per-point array.
            octaves: number of octaves (each halves the wavelength).
            gain: amplitude ratio between octaves.
            offset: added to both coordinates (decorrelates objects), scalar or array.
            stretch: anisotropy; ``b`` is multiplied by it (e.g. wood grain).
        """
        acc = np.zeros(np.shape(a), np.float32)
        wsum = 0.0
        amp = 1.0
        lam = np.asarray(wavelength, np.float32)
        fw = np.asarray(fw, np.float32)
        for k in range(octaves):
            # fade octave k out where its wavelength is below ~2 footprints
            w = np.clip(lam / (2.0 * fw) - 1.0, 0.0, 1.0)
            n = self.value(a / lam + offset + 17.31 * k, b * stretch / lam + offset - 9.73 * k)
            acc += amp * (0.5 + w * (n - 0.5))
            wsum += amp
            amp *= gain
            lam = lam * 0.5
        return acc / np.float32(wsum)


def pulse(x, period, width, fw):
    """Box-filtered pulse train: mean coverage of bars ``[k*period, k*period + width)`` over a
    window of size ``fw`` centred on ``x`` (exact integral; all arguments broadcast, metres)."""
    fw = np.maximum(np.asarray(fw, np.float32), np.float32(1e-4))
    period = np.asarray(period, np.float32)
    width = np.asarray(width, np.float32)

    def integral(y):
        q = np.floor(y / period)
        return q * width + np.clip(y - q * period, 0.0, width)

    return np.clip((integral(x + 0.5 * fw) - integral(x - 0.5 * fw)) / fw, 0.0, 1.0)


def bar(x, centre, width, fw):
    """Box-filtered single bar of ``width`` centred at ``centre`` (coverage in [0, 1])."""
    fw = np.maximum(np.asarray(fw, np.float32), np.float32(1e-4))
    lo = x - 0.5 * fw
    hi = x + 0.5 * fw
    a = centre - 0.5 * width
    b = centre + 0.5 * width
    return np.clip((np.minimum(hi, b) - np.maximum(lo, a)) / fw, 0.0, 1.0)


def mix(c0, c1, t):
    """Linear blend of colours (..., 3) by weights t (...)."""
    t = np.asarray(t, np.float32)[..., None]
    return c0 + (c1 - c0) * t


@dataclass
class MaterialTable:
    """Per-material parameters (rows), filled by the world builders.

    Columns: ``pattern`` id, three colours ``col[:, 0..2]`` (RGB in [0, 1]) and eight floats ``par``
    whose meaning depends on the pattern (see ``_PATTERNS``); ``par[:, 7]`` is a texture offset that
    decorrelates objects sharing a pattern.
    """

    pattern: list = field(default_factory=list)
    col: list = field(default_factory=list)
    par: list = field(default_factory=list)

    def add(self, pattern: int, c0, c1, c2=(0.0, 0.0, 0.0), par=(), offset: float = 0.0) -> int:
        """Add a material; returns its row."""
        p = list(par)[:7] + [0.0] * (7 - min(len(par), 7)) + [float(offset)]
        self.pattern.append(int(pattern))
        self.col.append([list(c0), list(c1), list(c2)])
        self.par.append(p)
        return len(self.pattern) - 1

    def arrays(self):
        """(pattern (M,), col (M, 3, 3), par (M, 8)) as numpy arrays."""
        return (np.array(self.pattern, np.int32), np.array(self.col, np.float32).reshape(-1, 3, 3),
                np.array(self.par, np.float32).reshape(-1, 8))


def surface_coords(local: np.ndarray, face: np.ndarray, half: np.ndarray):
    """Surface coordinates (a, b) in metres of object-frame hit points.

    Args:
        local: (N, 3) hit points in the object frame.
        face: (N,) face ids (2*axis + positive side).
        half: (N, 3) half extents of the hit objects.

    Returns:
        a: along the face (side faces) or x (top/bottom); b: height above the object's bottom
        (side faces) or z (top/bottom). Opposite faces get offset coordinates so they differ.
    """
    axis = face // 2
    x = local[:, 0] + half[:, 0]
    y = half[:, 1] - local[:, 1]  # height above the bottom (y is down)
    z = local[:, 2] + half[:, 2]
    side = (face % 2).astype(np.float32) * 31.7
    a = np.where(axis == 0, z + side, np.where(axis == 2, x + 13.1 + side, x))
    b = np.where(axis == 1, z + 57.3 + side, y)
    return a.astype(np.float32), b.astype(np.float32)


# --------------------------------------------------------------------------------------------------
# patterns: f(noise, a, b, fw, face_axis, col (N,3,3), par (N,8), n1, n2) -> (N, 3) albedo, where n1 is
# a 4-octave and n2 a 2-octave contrast-stretched fbm at the pattern's wavelengths (NOISE_CFG), both
# computed once for all object hits of a frame.
# --------------------------------------------------------------------------------------------------

def _facade(nz, a, b, fw, axis, col, par, n1, n2):
    # par: 0 floor height, 1 window spacing, 2 window width, 3 window height, 4 sill height, 5 frame
    off = par[:, 7]
    wall = mix(col[:, 0], col[:, 0] * 0.5, n1) * (0.72 + 0.56 * n2)[:, None]
    fr = par[:, 5]
    sx, fh = par[:, 1], par[:, 0]
    ww, wh, sill = par[:, 2], par[:, 3], par[:, 4]
    ax = a + off * 7.0
    fx = pulse(ax - 0.5 * (sx - ww) + fr, sx, ww + 2 * fr, fw)
    fy = pulse(b - sill + fr, fh, wh + 2 * fr, fw)
    gx = pulse(ax - 0.5 * (sx - ww), sx, ww, fw)
    gy = pulse(b - sill, fh, wh, fw)
    # mullion: a vertical bar in the middle of each window
    mull = pulse(ax - 0.5 * sx - 0.03, sx, 0.06, fw)
    wall_side = axis != 1  # roofs: no windows
    frame = np.where(wall_side, fx * fy, 0.0)
    win = np.where(wall_side, gx * gy * (1.0 - mull), 0.0)
    lit = nz.cell(np.floor(ax / sx), np.floor(b / fh) + 101.0 * off)
    glass = col[:, 1] * ((0.45 + 1.1 * lit) * (0.7 + 0.6 * n2))[:, None]
    out = wall * (1.0 - frame)[:, None] + col[:, 2] * (frame - win)[:, None] + glass * win[:, None]
    # a darker ground-floor band (shop fronts / plinth) up to the first sill
    plinth = np.where(wall_side, 1.0 - np.clip((b - 0.6) / np.maximum(fw, 0.05) + 0.5, 0.0, 1.0), 0.0)
    out = mix(out, col[:, 2] * 0.5 * (0.7 + 0.6 * n1)[:, None], plinth)
    roof = mix(col[:, 2] * 0.5, col[:, 2] * 0.9, n1)
    return np.where(wall_side[:, None], out, roof)


def _brick(nz, a, b, fw, axis, col, par, n1, n2):
    # par: 0 block length, 1 block height, 2 mortar, 3 window spacing, 4 window width, 5 window height,
    #      6 floor height
    off = par[:, 7]
    bl, bh, mo = par[:, 0], par[:, 1], par[:, 2]
    row = np.floor(b / bh)
    aa = a + 0.5 * bl * (row % 2) + off * 5.0
    colv = nz.cell(np.floor(aa / bl), row + 37.0 * off)
    brick = col[:, 0] * ((0.65 + 0.7 * colv) * (0.75 + 0.5 * n2))[:, None]
    mortar = 1.0 - (1.0 - pulse(aa, bl, mo, fw)) * (1.0 - pulse(b, bh, mo, fw))
    wall = mix(brick, col[:, 2], mortar) * (0.8 + 0.4 * n1)[:, None]
    sx, ww, wh, fh = par[:, 3], par[:, 4], par[:, 5], par[:, 6]
    win = pulse(a + off * 3.0 - 0.5 * (sx - ww), sx, ww, fw) * pulse(b - 1.0, fh, wh, fw)
    win = np.where(axis != 1, win, 0.0)
    glass = col[:, 1] * (0.5 + 1.0 * n2)[:, None]
    out = wall * (1.0 - win)[:, None] + glass * win[:, None]
    roof = mix(col[:, 2] * 0.4, col[:, 0] * 0.6, n1)
    return np.where((axis != 1)[:, None], out, roof)


def _car_body(nz, a, b, fw, axis, col, par, n1, n2):
    off = par[:, 7]
    base = col[:, 0] * (0.7 + 0.6 * n1)[:, None]
    seam = pulse(a + off, 1.3, 0.05, fw)
    low = bar(b, 0.0, 0.36, fw)  # dark bottom band (bumpers, wheel arches)
    light = bar(b, 0.5, 0.15, fw) * pulse(a + 0.15, 1.7, 0.3, fw) * (axis == 2)
    out = mix(base, col[:, 0] * 0.4, seam)
    out = mix(out, col[:, 1] * (0.6 + 0.8 * n2)[:, None], low)
    return mix(out, col[:, 2], light)


def _car_glass(nz, a, b, fw, axis, col, par, n1, n2):
    off = par[:, 7]
    glass = col[:, 1] * (0.5 + 1.0 * n1)[:, None]
    pillar = pulse(a + off, 1.15, 0.14, fw)
    out = mix(glass, col[:, 0], pillar)
    return np.where((axis == 1)[:, None], col[:, 0] * (0.8 + 0.3 * n2)[:, None], out)


def _metal(nz, a, b, fw, axis, col, par, n1, n2):
    base = mix(col[:, 0], col[:, 1], n1)
    ring = pulse(b, par[:, 0], 0.06, fw)
    return mix(base, col[:, 2], ring)


def _bark(nz, a, b, fw, axis, col, par, n1, n2):
    return mix(col[:, 0], col[:, 1], 0.6 * n1 + 0.4 * n2)


def _foliage(nz, a, b, fw, axis, col, par, n1, n2):
    out = mix(col[:, 0], col[:, 1], n1)
    holes = np.clip((n2 - 0.62) * 4.0, 0.0, 1.0)
    return mix(out, col[:, 2], holes)


def _roof(nz, a, b, fw, axis, col, par, n1, n2):
    return mix(col[:, 0], col[:, 1], 0.7 * n1 + 0.3 * n2)


def _planks(nz, a, b, fw, axis, col, par, n1, n2):
    off = par[:, 7]
    pw = par[:, 0]
    plank = np.floor(b / pw)
    shade = nz.cell(plank + 13.0 * off, np.floor((a + 0.9 * plank) / 1.8))
    wood = mix(col[:, 0], col[:, 1], 0.45 * shade + 0.55 * n1) * (0.85 + 0.3 * n2)[:, None]
    seam = 1.0 - (1.0 - pulse(b, pw, 0.01, fw)) * (1.0 - pulse(a + 0.9 * plank, 1.8, 0.01, fw))
    return mix(wood, col[:, 2], seam)


def _tiles(nz, a, b, fw, axis, col, par, n1, n2):
    off = par[:, 7]
    ts = par[:, 0]
    cv = nz.cell(np.floor(a / ts) + 7.0 * off, np.floor(b / ts))
    tile = mix(col[:, 0], col[:, 1], cv) * (0.8 + 0.4 * n2)[:, None] * (0.9 + 0.2 * n1)[:, None]
    grout = 1.0 - (1.0 - pulse(a, ts, 0.015, fw)) * (1.0 - pulse(b, ts, 0.015, fw))
    return mix(tile, col[:, 2], grout)


def _paint(nz, a, b, fw, axis, col, par, n1, n2):
    # walls with posters / pictures: cells of par[0] metres, a poster where the cell hash > par[1]
    off = par[:, 7]
    wall = col[:, 0] * (0.85 + 0.25 * n1)[:, None] * (0.95 + 0.1 * n2)[:, None]
    cs = par[:, 0]
    ca, cb = np.floor(a / cs), np.floor((b - 0.4) / cs)
    has = nz.cell(ca + 3.0 * off, cb) > par[:, 1]
    pw, ph = 0.55 * cs, 0.45 * cs
    inside = pulse(a - 0.2 * cs, cs, pw, fw) * pulse(b - 0.4 - 0.25 * cs, cs, ph, fw)
    inside = np.where(has & (axis != 1), inside, 0.0)
    # poster content: coloured blocks of 8 cm (many corners)
    blk = nz.cell(np.floor(a / 0.08) + 11.0 * off, np.floor(b / 0.08))
    blk2 = nz.cell(np.floor(a / 0.08) + 5.0, np.floor(b / 0.08) + 3.0 * off)
    poster = np.stack([blk, blk2, 1.0 - 0.6 * blk], axis=1) * 0.8 + 0.1
    return mix(wall, poster * col[:, 1] + 0.2 * col[:, 2], inside)


def _ceiling(nz, a, b, fw, axis, col, par, n1, n2):
    base = col[:, 0] * (0.88 + 0.2 * n1)[:, None]
    grid = 1.0 - (1.0 - pulse(a, 0.6, 0.02, fw)) * (1.0 - pulse(b, 0.6, 0.02, fw))
    return mix(base, col[:, 2], grid)


def _wood(nz, a, b, fw, axis, col, par, n1, n2):
    off = par[:, 7]
    rings = pulse(a + 0.15 * n1 + off, 0.05, 0.012, fw)
    out = mix(col[:, 0], col[:, 1], n1) * (0.85 + 0.3 * n2)[:, None]
    edge = bar(b, 0.01, 0.03, fw)
    return mix(mix(out, col[:, 1] * 0.75, 0.5 * rings), col[:, 2], edge)


def _fabric(nz, a, b, fw, axis, col, par, n1, n2):
    off = par[:, 7]
    chk = pulse(a + off, par[:, 0], 0.5 * par[:, 0], fw)
    chk2 = pulse(b + off, par[:, 0], 0.5 * par[:, 0], fw)
    base = mix(col[:, 0], col[:, 1], np.abs(chk - chk2))
    return base * (0.75 + 0.3 * n1 + 0.2 * n2)[:, None]


def _books(nz, a, b, fw, axis, col, par, n1, n2):
    off = par[:, 7]
    w = par[:, 0]
    sh = par[:, 1]
    spine = nz.cell(np.floor(a / w) + 9.0 * off, np.floor(b / sh))
    spine2 = nz.cell(np.floor(a / w) + 3.0, np.floor(b / sh) + 5.0 * off)
    book = np.stack([spine, spine2, (spine + spine2) * 0.5], axis=1) * 0.75 + 0.1
    shelf = pulse(b, sh, 0.025, fw)
    out = mix(book * (0.85 + 0.3 * n2)[:, None], col[:, 0], shelf)
    return np.where((axis == 1)[:, None], col[:, 0], out)


def _plain(nz, a, b, fw, axis, col, par, n1, n2):
    return mix(col[:, 0], col[:, 1], 0.7 * n1 + 0.3 * n2)


_PATTERNS = {FACADE: _facade, BRICK: _brick, CAR_BODY: _car_body, CAR_GLASS: _car_glass, METAL: _metal,
             BARK: _bark, FOLIAGE: _foliage, ROOF: _roof, PLANKS: _planks, TILES: _tiles,
             PAINT: _paint, CEILING: _ceiling, WOOD: _wood, FABRIC: _fabric, BOOKS: _books,
             PLAIN: _plain}

# per pattern: (wavelength of n1, anisotropy of n1 (b is multiplied), wavelength of n2), metres
NOISE_CFG = np.array([
    (3.0, 1.0, 0.35),   # FACADE
    (2.0, 1.0, 0.40),   # BRICK
    (0.8, 1.0, 0.25),   # CAR_BODY
    (0.7, 1.0, 0.30),   # CAR_GLASS
    (0.5, 0.3, 0.20),   # METAL
    (0.5, 0.25, 0.12),  # BARK
    (0.8, 1.0, 0.20),   # FOLIAGE
    (1.5, 1.0, 0.30),   # ROOF
    (0.9, 6.0, 0.15),   # PLANKS
    (0.6, 1.0, 0.10),   # TILES
    (0.8, 1.0, 0.15),   # PAINT
    (0.6, 1.0, 0.20),   # CEILING
    (0.5, 5.0, 0.10),   # WOOD
    (0.3, 1.0, 0.08),   # FABRIC
    (0.5, 1.0, 0.10),   # BOOKS
    (0.5, 1.0, 0.10),   # PLAIN
], np.float32)


def contrast(n, k: float = 2.2):
    """Stretch an fbm value around its mean 0.5 (clipped to [0, 1])."""
    return np.clip(0.5 + k * (n - 0.5), 0.0, 1.0)


def footprint(t: np.ndarray, ray_len: np.ndarray, cos_incidence: np.ndarray, focal: float) -> np.ndarray:
    """Pixel footprint on the surface (metres per pixel).

    Args:
        t: ray parameter (camera: z-depth) of the hits (N,).
        ray_len: |d| of the ray directions (so ``t * ray_len`` is the range) (N,).
        cos_incidence: |n . d_hat| (N,).
        focal: focal length in pixels.
    """
    return (t * ray_len / focal / np.maximum(cos_incidence, 0.2)).astype(np.float32)


def object_albedo(noise: Noise, materials, mat_index: np.ndarray, local: np.ndarray, face: np.ndarray,
                  half: np.ndarray, fw: np.ndarray) -> np.ndarray:
    """Albedo of object hits.

    Args:
        noise: the world's Noise.
        materials: ``MaterialTable.arrays()`` tuple (pattern, col, par).
        mat_index: (N,) material rows of the hits.
        local: (N, 3) object-frame hit points; face: (N,) face ids; half: (N, 3) object half extents.
        fw: (N,) pixel footprints (metres).

    Returns:
        (N, 3) float32 albedo in [0, 1].
    """
    pattern, col, par = materials
    out = np.zeros((mat_index.shape[0], 3), np.float32)
    if mat_index.size == 0:
        return out
    a, b = surface_coords(local, face, half)
    pat = pattern[mat_index]
    axis = face // 2
    cfg = NOISE_CFG[pat]
    off = par[mat_index, 7]
    st = cfg[:, 1]
    n1 = contrast(noise.fbm(a, b * st, fw * np.maximum(st, 1.0), cfg[:, 0], 4, 0.6, off))
    n2 = contrast(noise.fbm(a, b, fw, cfg[:, 2], 2, 0.6, off + 3.7))
    # group the hits by pattern once (contiguous slices instead of a boolean mask per pattern)
    order = np.argsort(pat, kind="stable")
    ps = pat[order]
    bounds = np.flatnonzero(np.diff(ps)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [ps.size]])
    mo = mat_index[order]
    ao, bo, fo, xo, n1o, n2o = a[order], b[order], fw[order], axis[order], n1[order], n2[order]
    co, po = col[mo], par[mo]
    res = np.empty((ps.size, 3), np.float32)
    for i0, i1 in zip(starts.tolist(), ends.tolist()):
        sl = slice(i0, i1)
        res[sl] = _PATTERNS[int(ps[i0])](noise, ao[sl], bo[sl], fo[sl], xo[sl], co[sl], po[sl], n1o[sl],
                                         n2o[sl])
    out[order] = res
    return np.clip(out, 0.0, 1.0)
