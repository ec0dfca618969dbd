"""Procedural driving worlds (shared by the vkitti-like and kitti-like generators).

A world is a road (``RoadCurve``) with lane markings, kerbs and pavements on the ground plane, building
facades (boxes, with gaps), parked cars (body + cabin boxes), poles, trees (trunk box + canopy sphere),
hedges, and optionally cars that move along the lanes at their own speeds (boxes re-posed every frame and
textured in their own frame). Two styles give the source (vkitti-like) and the target (kitti-like) domain
different layouts, palettes and textures.
"""

from __future__ import annotations

from dataclasses import dataclass, replace, field

import numpy as np

from . import textures as tx
from .camera_paths import RoadCurve
from .scene import PrimBuilder, Primitives


@dataclass(frozen=True)
class DrivingStyle:
    """Layout, palette and texture parameters of a driving domain (metres, RGB in [0, 1])."""

    lanes_per_side: int
    lane_width: float
    parking: float
    kerb: float
    pavement: float
    cam_height: float
    building_kinds: tuple
    building_height: tuple
    building_length: tuple
    building_depth: tuple
    setback: tuple
    gap_prob: float
    gap_length: tuple
    wall_palette: tuple
    window_color: tuple
    frame_palette: tuple
    car_palette: tuple
    parked_prob: float
    tree_spacing: tuple
    tree_height: tuple
    canopy_radius: tuple
    foliage_palette: tuple
    hedge_prob: float
    pole_spacing: tuple
    asphalt: tuple
    marking: tuple
    kerb_color: tuple
    pavement_palette: tuple
    verge_palette: tuple
    centre_dashed: bool
    tile_size: float
    focal_ratio: float  # fx / width
    cy_ratio: float  # cy / height
    sun_azimuth_range: tuple = (-60.0, 60.0)

    @property
    def road_half(self) -> float:
        return self.lanes_per_side * self.lane_width + self.parking


VKITTI_STYLE = DrivingStyle(
    lanes_per_side=2, lane_width=3.3, parking=2.2, kerb=0.3, pavement=3.0, cam_height=1.5,
    building_kinds=(tx.FACADE,), building_height=(8.0, 24.0), building_length=(10.0, 24.0),
    building_depth=(8.0, 14.0), setback=(0.0, 2.0), gap_prob=0.22, gap_length=(4.0, 14.0),
    wall_palette=((0.82, 0.76, 0.62), (0.70, 0.72, 0.74), (0.86, 0.84, 0.78), (0.62, 0.66, 0.72),
                  (0.80, 0.66, 0.52), (0.58, 0.62, 0.55)),
    window_color=(0.22, 0.30, 0.40),
    frame_palette=((0.92, 0.92, 0.90), (0.35, 0.33, 0.30), (0.60, 0.55, 0.48)),
    car_palette=((0.80, 0.10, 0.10), (0.10, 0.25, 0.70), (0.90, 0.90, 0.88), (0.15, 0.15, 0.16),
                 (0.85, 0.75, 0.15), (0.40, 0.42, 0.45), (0.10, 0.50, 0.30)),
    parked_prob=0.55, tree_spacing=(12.0, 30.0), tree_height=(2.0, 3.2), canopy_radius=(1.2, 2.2),
    foliage_palette=((0.20, 0.42, 0.15), (0.40, 0.58, 0.22), (0.05, 0.12, 0.04)),
    hedge_prob=0.0, pole_spacing=(18.0, 30.0),
    asphalt=((0.24, 0.24, 0.25), (0.50, 0.50, 0.51)), marking=(0.92, 0.92, 0.88),
    kerb_color=(0.70, 0.70, 0.68), pavement_palette=((0.66, 0.62, 0.56), (0.52, 0.50, 0.47)),
    verge_palette=((0.35, 0.50, 0.22), (0.50, 0.46, 0.30)), centre_dashed=False, tile_size=0.6,
    focal_ratio=725.0087 / 1242.0, cy_ratio=0.5,
)

KITTI_STYLE = DrivingStyle(
    lanes_per_side=1, lane_width=3.0, parking=2.0, kerb=0.2, pavement=2.0, cam_height=1.65,
    building_kinds=(tx.BRICK, tx.BRICK, tx.FACADE), building_height=(5.0, 13.0),
    building_length=(7.0, 16.0), building_depth=(7.0, 11.0), setback=(1.0, 5.0), gap_prob=0.3,
    gap_length=(3.0, 10.0),
    wall_palette=((0.55, 0.30, 0.22), (0.62, 0.45, 0.35), (0.78, 0.74, 0.66), (0.45, 0.40, 0.36),
                  (0.70, 0.62, 0.50)),
    window_color=(0.18, 0.20, 0.22),
    frame_palette=((0.85, 0.83, 0.80), (0.25, 0.22, 0.20), (0.78, 0.78, 0.78)),
    car_palette=((0.55, 0.56, 0.58), (0.20, 0.22, 0.26), (0.75, 0.74, 0.72), (0.35, 0.12, 0.10),
                 (0.15, 0.20, 0.30), (0.60, 0.58, 0.50)),
    parked_prob=0.45, tree_spacing=(5.0, 14.0), tree_height=(1.8, 3.5), canopy_radius=(1.5, 3.2),
    foliage_palette=((0.18, 0.30, 0.10), (0.35, 0.45, 0.18), (0.08, 0.10, 0.05)),
    hedge_prob=0.5, pole_spacing=(25.0, 45.0),
    asphalt=((0.18, 0.18, 0.19), (0.44, 0.43, 0.42)), marking=(0.85, 0.85, 0.80),
    kerb_color=(0.58, 0.58, 0.56), pavement_palette=((0.48, 0.47, 0.45), (0.60, 0.58, 0.55)),
    verge_palette=((0.25, 0.35, 0.14), (0.40, 0.36, 0.22)), centre_dashed=True, tile_size=0.35,
    focal_ratio=721.5377 / 1242.0, cy_ratio=0.43, sun_azimuth_range=(90.0, 200.0),
)

#: The layout and camera fields of a style (everything but palettes, textures and lighting). VKITTI is a virtual
#: *clone* of KITTI's scenes, so ``cloned_geometry(VKITTI_STYLE, KITTI_STYLE)`` gives a source world whose only gap
#: to the kitti-like target is appearance (and the sparse pattern), as in the paper (docs/decisions.md).
GEOMETRY_FIELDS = ("lanes_per_side", "lane_width", "parking", "kerb", "pavement", "cam_height", "building_height",
                   "building_length", "building_depth", "setback", "gap_prob", "gap_length", "parked_prob",
                   "tree_spacing", "tree_height", "canopy_radius", "hedge_prob", "pole_spacing", "focal_ratio",
                   "cy_ratio")


def cloned_geometry(style: DrivingStyle, geometry_of: DrivingStyle) -> DrivingStyle:
    """``style``'s appearance with the layout and camera (:data:`GEOMETRY_FIELDS`) of ``geometry_of``."""
    return replace(style, **{f: getattr(geometry_of, f) for f in GEOMETRY_FIELDS})


@dataclass(frozen=True)
class Mover:
    """A car moving along a lane at constant speed (metres per frame; negative = towards -s)."""

    s0: float
    speed: float
    d: float
    body_half: tuple
    cabin_half: tuple
    cabin_dz: float
    body_mat: int
    glass_mat: int


@dataclass
class DrivingWorld:
    """A built driving world: road, static primitives, movers, materials, noise and style."""

    road: RoadCurve
    static: Primitives
    static_s: np.ndarray
    movers: list
    materials: tuple
    noise: tx.Noise
    style: DrivingStyle
    sun_azimuth: float
    ground_offset: float = 0.0
    stats: dict = field(default_factory=dict)

    def prims_at(self, frame: int, s_cam: float, *, behind: float = 40.0, ahead: float = 260.0):
        """Primitives of frame ``frame`` near arc length ``s_cam``: the static ones in
        ``[s_cam - behind, s_cam + ahead]`` followed by the movers at their frame positions."""
        keep = np.nonzero((self.static_s > s_cam - behind) & (self.static_s < s_cam + ahead))[0]
        parts = [self.static.subset(keep)]
        if self.movers:
            parts.append(mover_prims(self.road, self.movers, frame))
        return Primitives.concat(*parts)

    def ground_albedo(self, x: np.ndarray, z: np.ndarray, fw: np.ndarray, s_guess=None) -> np.ndarray:
        """Albedo of ground points (world x, z; footprints fw), (N,) -> (N, 3); ``s_guess`` as in
        ``RoadCurve.road_coords``."""
        return ground_albedo(self, x, z, fw, s_guess=s_guess)

    def ground_fn(self, pose: np.ndarray, s_cam: float):
        """``f(x, z, fw)`` albedo of ground hits seen from a camera at arc length ``s_cam``: the road
        coordinates start from ``s_cam`` plus the distance along the camera's forward axis."""
        fx, fz = float(pose[0, 2]), float(pose[2, 2])
        cx, cz = float(pose[0, 3]), float(pose[2, 3])
        n = np.hypot(fx, fz)

        def fn(x, z, fw):
            return ground_albedo(self, x, z, fw, s_guess=s_cam + ((x - cx) * fx + (z - cz) * fz) / n)

        return fn


def _pick(rng, palette):
    return np.asarray(palette[int(rng.integers(len(palette)))], np.float64)


def _jitter(rng, colour, amount=0.06):
    return np.clip(colour * rng.uniform(1 - amount, 1 + amount, 3), 0.0, 1.0)


def _car_materials(rng, mats: tx.MaterialTable, style: DrivingStyle):
    body = _jitter(rng, _pick(rng, style.car_palette), 0.05)
    dark = (0.06, 0.06, 0.07)
    light = (0.95, 0.90, 0.70)
    bm = mats.add(tx.CAR_BODY, body, dark, light, offset=rng.uniform(0, 200))
    gm = mats.add(tx.CAR_GLASS, body, (0.16, 0.20, 0.26), offset=rng.uniform(0, 200))
    return bm, gm


def _car_shape(rng):
    length = rng.uniform(3.8, 4.8)
    width = rng.uniform(1.65, 1.85)
    body_h = rng.uniform(0.65, 0.85)
    cabin_h = rng.uniform(0.42, 0.55)
    body_half = (width / 2, body_h / 2, length / 2)
    cabin_half = (width / 2 - 0.08, cabin_h / 2, length * rng.uniform(0.25, 0.32))
    return body_half, cabin_half, rng.uniform(-0.35, 0.05) * length / 2


def _add_car(pb: PrimBuilder, road: RoadCurve, s, d, yaw_flip, body_half, cabin_half, cabin_dz,
             bm, gm, clearance=0.22):
    x, z, psi = road.frame(s, d)
    yaw = psi + (np.pi if yaw_flip else 0.0)
    by = -(clearance + body_half[1])
    pb.box((x, by, z), body_half, yaw, bm)
    fx, fz = np.sin(yaw), np.cos(yaw)
    cy = -(clearance + 2 * body_half[1] + cabin_half[1])
    pb.box((x + cabin_dz * fx, cy, z + cabin_dz * fz), cabin_half, yaw, gm)


def mover_prims(road: RoadCurve, movers, frame: int) -> Primitives:
    """Primitives of the moving cars at ``frame`` (two boxes per car, yaw along the lane)."""
    pb = PrimBuilder()
    for m in movers:
        s = m.s0 + m.speed * frame
        _add_car(pb, road, s, m.d, m.speed < 0, m.body_half, m.cabin_half, m.cabin_dz, m.body_mat,
                 m.glass_mat)
    return pb.build()


def build_driving_world(rng: np.random.Generator, style: DrivingStyle, *, s_min: float, s_max: float,
                        n_movers: int = 0, mover_frames: int = 0, cam_s_range=(0.0, 0.0),
                        cam_max_speed: float = 1.5, max_curvature: float = 1.0 / 150.0) -> DrivingWorld:
    """Build a driving world along ``[s_min, s_max]`` metres of road.

    Args:
        rng: random generator (the world is a deterministic function of its state).
        style: the domain style.
        s_min, s_max: arc-length range to populate (metres).
        n_movers: number of independently moving cars.
        mover_frames: number of frames of the video (to spread the movers over it).
        cam_s_range: (first, last) camera arc length, to place the movers around the camera.
        cam_max_speed: the camera's maximum speed (m/frame); cars ahead in its lane go faster.
        max_curvature: road curvature bound (1/m).

    Returns:
        The DrivingWorld.
    """
    road = RoadCurve(rng, s_min - 20.0, s_max + 20.0, max_curvature=max_curvature)
    mats = tx.MaterialTable()
    pb = PrimBuilder()
    keys = []
    rh = style.road_half

    def add_key(n_before, s):
        keys.extend([s] * (len(pb._rows) - n_before))

    # buildings, both sides
    n_buildings = 0
    for side in (-1.0, 1.0):
        s = s_min + rng.uniform(0, 5)
        while s < s_max:
            length = rng.uniform(*style.building_length)
            if rng.random() < style.gap_prob:
                s += rng.uniform(*style.gap_length)
                continue
            depth = rng.uniform(*style.building_depth)
            height = rng.uniform(*style.building_height)
            setback = rng.uniform(*style.setback)
            sm = s + length / 2
            d = side * (rh + style.kerb + style.pavement + setback + depth / 2)
            x, z, psi = road.frame(sm, d)
            kind = style.building_kinds[int(rng.integers(len(style.building_kinds)))]
            wall = _jitter(rng, _pick(rng, style.wall_palette))
            frame_c = _pick(rng, style.frame_palette)
            off = rng.uniform(0, 200)
            if kind == tx.FACADE:
                fh = rng.uniform(3.0, 3.6)
                sx = rng.uniform(2.2, 3.2)
                ww = rng.uniform(0.9, 0.55 * sx)
                wh = rng.uniform(1.2, 1.7)
                m = mats.add(tx.FACADE, wall, style.window_color, frame_c,
                             (fh, sx, ww, wh, rng.uniform(0.7, 1.1), rng.uniform(0.06, 0.12)), off)
            else:
                m = mats.add(tx.BRICK, wall, style.window_color, _jitter(rng, frame_c, 0.1),
                             (rng.uniform(0.45, 0.8), rng.uniform(0.22, 0.36), 0.03,
                              rng.uniform(2.5, 4.0), rng.uniform(0.8, 1.2), rng.uniform(1.0, 1.4),
                              rng.uniform(2.8, 3.2)), off)
            n0 = len(pb._rows)
            pb.box((x, -height / 2, z), (depth / 2, height / 2, length / 2), psi, m)
            add_key(n0, sm)
            n_buildings += 1
            s += length + rng.uniform(0.0, 0.6)

    # parked cars in the parking strips
    n_parked = 0
    for side in (-1.0, 1.0):
        s = s_min + rng.uniform(0, 6)
        while s < s_max:
            body_half, cabin_half, cdz = _car_shape(rng)
            if rng.random() < style.parked_prob:
                bm, gm = _car_materials(rng, mats, style)
                n0 = len(pb._rows)
                d = side * (rh - style.parking / 2 + rng.uniform(-0.15, 0.15))
                _add_car(pb, road, s, d, rng.random() < 0.3, body_half, cabin_half, cdz, bm, gm)
                add_key(n0, s)
                n_parked += 1
            s += 2 * body_half[2] + rng.uniform(0.8, 4.0)

    # trees, poles and hedges on the pavements
    n_trees = 0
    for side in (-1.0, 1.0):
        s = s_min + rng.uniform(0, 10)
        while s < s_max:
            th = rng.uniform(*style.tree_height)
            r = rng.uniform(*style.canopy_radius)
            d = side * (rh + style.kerb + style.pavement * rng.uniform(0.4, 0.7))
            x, z, psi = road.frame(s, d)
            bark = mats.add(tx.BARK, (0.30, 0.22, 0.15), (0.45, 0.36, 0.26), offset=rng.uniform(0, 200))
            leaf = mats.add(tx.FOLIAGE, _jitter(rng, np.asarray(style.foliage_palette[0]), 0.15),
                            _jitter(rng, np.asarray(style.foliage_palette[1]), 0.15),
                            style.foliage_palette[2], offset=rng.uniform(0, 200))
            n0 = len(pb._rows)
            pb.box((x, -th / 2, z), (0.14, th / 2, 0.14), psi, bark)
            pb.sphere((x, -(th + 0.7 * r), z), r, leaf)
            add_key(n0, s)
            n_trees += 1
            s += rng.uniform(*style.tree_spacing)
        s = s_min + rng.uniform(0, 15)
        while s < s_max:
            d = side * (rh + style.kerb + 0.35)
            x, z, psi = road.frame(s, d)
            pole = mats.add(tx.METAL, (0.45, 0.46, 0.48), (0.60, 0.61, 0.63), (0.20, 0.20, 0.22),
                            (rng.uniform(0.6, 1.2),), offset=rng.uniform(0, 200))
            n0 = len(pb._rows)
            ph = rng.uniform(5.5, 8.0)
            pb.box((x, -ph / 2, z), (0.08, ph / 2, 0.08), psi, pole)
            add_key(n0, s)
            s += rng.uniform(*style.pole_spacing)
        if style.hedge_prob > 0:
            s = s_min
            while s < s_max:
                length = rng.uniform(4.0, 15.0)
                if rng.random() < style.hedge_prob:
                    hh = rng.uniform(0.6, 1.4)
                    d = side * (rh + style.kerb + style.pavement + 0.45)
                    x, z, psi = road.frame(s + length / 2, d)
                    leaf = mats.add(tx.FOLIAGE, _jitter(rng, np.asarray(style.foliage_palette[0]), 0.2),
                                    _jitter(rng, np.asarray(style.foliage_palette[1]), 0.2),
                                    style.foliage_palette[2], offset=rng.uniform(0, 200))
                    n0 = len(pb._rows)
                    pb.box((x, -hh / 2, z), (0.4, hh / 2, length / 2), psi, leaf)
                    add_key(n0, s + length / 2)
                s += length + rng.uniform(0.5, 6.0)

    # independently moving cars
    movers = []
    lane_w = style.lane_width
    s_first, s_last = cam_s_range
    for k in range(n_movers):
        body_half, cabin_half, cdz = _car_shape(rng)
        bm, gm = _car_materials(rng, mats, style)
        if k % 2 == 0:  # oncoming: meets the camera somewhere during the video
            speed = -rng.uniform(0.6, 1.6)
            meet = rng.uniform(0.1, 0.9) * max(mover_frames - 1, 1)
            cam_s = s_first + (s_last - s_first) * meet / max(mover_frames - 1, 1)
            s0 = cam_s - speed * meet
            d = -lane_w * (0.5 + rng.integers(style.lanes_per_side))
        else:  # ahead in a lane of the camera's direction, never slower than the camera
            speed = rng.uniform(cam_max_speed + 0.1, cam_max_speed + 0.6)
            s0 = s_first + rng.uniform(12.0, 45.0)
            d = lane_w * (0.5 + rng.integers(style.lanes_per_side))
        movers.append(Mover(float(s0), float(speed), float(d), body_half, cabin_half, float(cdz),
                            bm, gm))

    world = DrivingWorld(road=road, static=pb.build(), static_s=np.asarray(keys, np.float64),
                         movers=movers, materials=mats.arrays(), noise=tx.Noise(int(rng.integers(2**31))),
                         style=style, sun_azimuth=float(rng.uniform(*style.sun_azimuth_range)),
                         ground_offset=float(rng.uniform(0, 200)))
    world.stats = {"buildings": n_buildings, "parked_cars": n_parked, "trees": n_trees,
                   "movers": len(movers), "primitives": len(world.static)}
    return world


def ground_albedo(world: DrivingWorld, x: np.ndarray, z: np.ndarray, fw: np.ndarray,
                  s_guess=None) -> np.ndarray:
    """Albedo of the ground at world points (x, z): asphalt with lane markings, kerb, pavement, verge.

    Args:
        world: the driving world.
        x, z: (N,) world coordinates of ground hits (metres).
        fw: (N,) pixel footprints (metres).
        s_guess: optional initial arc lengths for ``RoadCurve.road_coords``.

    Returns:
        (N, 3) float32 albedo.
    """
    st = world.style
    nz = world.noise
    off = world.ground_offset
    s, d = world.road.road_coords(x, z, s_guess)
    s = s.astype(np.float32)
    d = d.astype(np.float32)
    x = x.astype(np.float32)
    z = z.astype(np.float32)
    ad = np.abs(d)
    rh = st.road_half
    c = lambda v: np.asarray(v, np.float32)  # noqa: E731
    # two noise fields shared by all ground regions: coarse patches and fine grain
    n1 = tx.contrast(nz.fbm(x, z, fw, 4.0, 5, 0.6, off))
    n2 = tx.contrast(nz.fbm(x, z, fw, 0.3, 3, 0.6, off + 50.0))
    asphalt = tx.mix(c(st.asphalt[0]), c(st.asphalt[1]), 0.55 * n1 + 0.45 * n2)
    # lane markings (widths 0.13 m); dashes 3 m every 9 m
    dash = tx.pulse(s, 9.0, 3.0, fw)
    lw = 0.13
    edge = rh - st.parking - 0.1
    mark = tx.bar(d, edge, lw, fw) + tx.bar(d, -edge, lw, fw)
    if st.centre_dashed:
        mark = mark + tx.bar(d, 0.0, lw, fw) * dash
    else:
        mark = mark + tx.bar(d, -0.12, lw, fw) + tx.bar(d, 0.12, lw, fw)
    for k in range(1, st.lanes_per_side):
        mark = mark + (tx.bar(d, k * st.lane_width, lw, fw) + tx.bar(d, -k * st.lane_width, lw, fw)) * dash
    mark = np.clip(mark, 0, 1) * (0.75 + 0.25 * n2)
    road = tx.mix(asphalt, c(st.marking), mark)
    # kerb stones (1 m blocks)
    kerb = c(st.kerb_color) * (0.8 + 0.35 * n2)[:, None]
    kerb = tx.mix(kerb, kerb * 0.55, tx.pulse(s, 1.0, 0.04, fw))
    # pavement tiles
    ts = st.tile_size
    tile_v = nz.cell(np.floor(s / ts), np.floor(d / ts) + 71.0)
    pave = tx.mix(c(st.pavement_palette[0]), c(st.pavement_palette[1]), 0.5 * tile_v + 0.3 * n1 + 0.2 * n2)
    grout = 1.0 - (1.0 - tx.pulse(s, ts, 0.025, fw)) * (1.0 - tx.pulse(d, ts, 0.025, fw))
    pave = tx.mix(pave, pave * 0.5, grout)
    # verge (grass / dirt)
    verge = tx.mix(c(st.verge_palette[0]), c(st.verge_palette[1]), 0.7 * n1 + 0.3 * n2)
    out = np.where((ad < rh)[:, None], road,
                   np.where((ad < rh + st.kerb)[:, None], kerb,
                            np.where((ad < rh + st.kerb + st.pavement)[:, None], pave, verge)))
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def intrinsics_for(style: DrivingStyle, height: int, width: int) -> np.ndarray:
    """Pinhole K of a driving style at a resolution (fx = fy = focal_ratio * W, cx = (W-1)/2,
    cy = cy_ratio * (H-1))."""
    f = style.focal_ratio * width
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, style.cy_ratio * (height - 1)],
                     [0.0, 0.0, 1.0]])


