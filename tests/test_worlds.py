"""Tests of the procedural worlds (data_prep.worlds): layouts, encodings, determinism and geometry.

Every check is independent of metacomp_lite: files are read back with cv2/numpy and the geometry is
verified with a reprojection written here from the pinhole model.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from data_prep.worlds import generate_all, generate_kitti, generate_void, generate_vkitti2, tree_bytes
from data_prep.worlds.kitti import KittiVideo, resolve_lidar
from data_prep.worlds.shading import CONDITION_NAMES, CONDITIONS
from data_prep.worlds.writers import atomic_write_bytes

H, W = 32, 112
VH, VW = 48, 64
VK_FRAMES = 4
KITTI_VIDEOS = {"train": [3], "val": [4]}
VOID_SEQS = {"train": [4], "test": [3]}


# ------------------------------------------------------------------------------------------------
# fixtures and helpers
# ------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def vk_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("vk")
    generate_vkitti2(root, height=H, width=W, scenes=1, frames=VK_FRAMES, seed=0)
    return root


@pytest.fixture(scope="module")
def kitti_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti")
    summary = generate_kitti(root, height=H, width=W, videos=KITTI_VIDEOS, seed=0)
    return root, summary


@pytest.fixture(scope="module")
def void_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("void")
    generate_void(root, height=VH, width=VW, sequences=VOID_SEQS, seed=0)
    return root


def read_u16(path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH)
    assert img is not None, path
    assert img.dtype == np.uint16 and img.ndim == 2, (path, img.dtype, img.shape)
    return img


def read_rgb(path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None, path
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3, (path, img.dtype, img.shape)
    return img[:, :, ::-1].astype(np.float64) / 255.0


def all_files(root) -> dict:
    root = Path(root)
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def read_vkitti_text(path, header):
    lines = Path(path).read_text().splitlines()
    assert lines[0] == header
    return np.array([[float(v) for v in line.split()] for line in lines[1:]])


def parse_kitti_calib(path) -> dict:
    out = {}
    for line in Path(path).read_text().splitlines():
        key, _, vals = line.partition(":")
        try:
            out[key.strip()] = np.array([float(v) for v in vals.split()])
        except ValueError:
            out[key.strip()] = vals.strip()  # calib_time
    return out


def bilinear(img, u, v):
    """Bilinear sample of img (H, W[, C]) at float pixel coords (pixel centres at integers)."""
    u0 = np.clip(np.floor(u).astype(int), 0, img.shape[1] - 2)
    v0 = np.clip(np.floor(v).astype(int), 0, img.shape[0] - 2)
    a, b = u - u0, v - v0
    if img.ndim == 3:
        a, b = a[:, None], b[:, None]
    return ((1 - a) * (1 - b) * img[v0, u0] + a * (1 - b) * img[v0, u0 + 1]
            + (1 - a) * b * img[v0 + 1, u0] + a * b * img[v0 + 1, u0 + 1])


def reprojection(depth_t, depth_s, K, T_t_to_s, rgb_t=None, rgb_s=None, tol=0.03, min_flow=1.0):
    """Warp frame t's pixels into frame s with their depth; compare depths (inverse depth, bilinear,
    exact for planes) and colours. Depth 0 / non-finite = invalid.

    Returns:
        (fraction of in-view pixels whose depth agrees, mean colour error on agreeing pixels that move
         by more than ``min_flow`` pixels, mean colour error of the same pixels without warping)
    """
    h, w = depth_t.shape
    vv, uu = np.nonzero(np.isfinite(depth_t) & (depth_t > 0))
    z = depth_t[vv, uu]
    X = np.linalg.inv(K) @ np.stack([uu * 1.0, vv * 1.0, np.ones_like(z)]) * z
    Xs = T_t_to_s[:3, :3] @ X + T_t_to_s[:3, 3:4]
    zs = Xs[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        us = K[0, 0] * Xs[0] / zs + K[0, 2]
        vs = K[1, 1] * Xs[1] / zs + K[1, 2]
    inview = (zs > 0.1) & (us >= 0) & (us <= w - 1) & (vs >= 0) & (vs <= h - 1)
    valid_s = np.isfinite(depth_s) & (depth_s > 0)
    inv_s = np.where(valid_s, 1.0 / np.where(valid_s, depth_s, 1.0), 0.0)
    us, vs, zs_in = us[inview], vs[inview], zs[inview]
    u0 = np.clip(np.floor(us).astype(int), 0, w - 2)
    v0 = np.clip(np.floor(vs).astype(int), 0, h - 2)
    all_valid = valid_s[v0, u0] & valid_s[v0, u0 + 1] & valid_s[v0 + 1, u0] & valid_s[v0 + 1, u0 + 1]
    inv_pred = bilinear(inv_s, us, vs)
    agree = all_valid & (np.abs(inv_pred * zs_in - 1.0) < tol)
    frac = float(agree.mean()) if agree.size else 0.0
    if rgb_t is None:
        return frac, None, None
    ut, vt = uu[inview].astype(float), vv[inview].astype(float)
    moving = agree & (np.hypot(us - ut, vs - vt) > min_flow)
    ct = rgb_t[vv[inview][moving], uu[inview][moving]]
    cs = bilinear(rgb_s, us[moving], vs[moving])
    same = rgb_s[vv[inview][moving], uu[inview][moving]]
    return frac, float(np.abs(ct - cs).mean()), float(np.abs(ct - same).mean())


def vk_paths(root, scene="Scene01", cond="clone"):
    rgb = Path(root) / "vkitti_2.0.3_rgb" / scene / cond / "frames" / "rgb" / "Camera_0"
    dep = Path(root) / "vkitti_2.0.3_depth" / scene / cond / "frames" / "depth" / "Camera_0"
    txt = Path(root) / "vkitti_2.0.3_textgt" / scene / cond
    return rgb, dep, txt


def vk_load(root, cond="clone"):
    rgb, dep, txt = vk_paths(root, cond=cond)
    intr = read_vkitti_text(txt / "intrinsic.txt", "frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]")
    extr = read_vkitti_text(txt / "extrinsic.txt", "frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 "
                                                   "r3,1 r3,2 r3,3 t3 0 0 0 1")
    return rgb, dep, intr, extr


# ------------------------------------------------------------------------------------------------
# determinism and atomic writes
# ------------------------------------------------------------------------------------------------

def _small_trees(root, seed):
    generate_vkitti2(root / "vk", height=H, width=W, scenes=1, frames=2, seed=seed,
                     conditions=("clone", "rain"))
    generate_kitti(root / "kitti", height=H, width=W, videos={"val": [2]}, seed=seed)
    generate_void(root / "void", height=VH, width=VW, sequences={"train": [2]}, seed=seed)


def test_determinism_same_seed_identical_bytes_and_different_seed_differs(tmp_path):
    _small_trees(tmp_path / "a", 0)
    _small_trees(tmp_path / "b", 0)
    _small_trees(tmp_path / "c", 1)
    for dom in ("vk", "kitti", "void"):
        a, b, c = (all_files(tmp_path / x / dom) for x in "abc")
        assert a.keys() == b.keys() and len(a) > 0
        assert all(a[k] == b[k] for k in a), dom
        images = [k for k in a if k.endswith((".jpg", ".png")) and ("rgb" in k or "image" in k)]
        assert images
        assert any(a[k] != c.get(k) for k in images), f"{dom}: a different seed gave identical images"


def test_rerun_over_complete_tree_is_identical_and_leaves_no_temp_files(tmp_path):
    generate_vkitti2(tmp_path, height=H, width=W, scenes=1, frames=2, seed=3, conditions=("clone",))
    before = all_files(tmp_path)
    generate_vkitti2(tmp_path, height=H, width=W, scenes=1, frames=2, seed=3, conditions=("clone",))
    after = all_files(tmp_path)
    assert before == after
    assert not [k for k in after if os.path.basename(k).startswith(".")]


def test_atomic_write_never_leaves_partial_final_file(tmp_path):
    target = tmp_path / "sub" / "x.png"
    with pytest.raises(TypeError):
        atomic_write_bytes(target, "not bytes")
    assert not target.exists() and not list((tmp_path / "sub").iterdir())
    atomic_write_bytes(target, b"abc")
    assert target.read_bytes() == b"abc" and len(list((tmp_path / "sub").iterdir())) == 1


# ------------------------------------------------------------------------------------------------
# vkitti-like
# ------------------------------------------------------------------------------------------------

def test_vkitti_layout_dtypes_and_text_formats(vk_root):
    for cond in CONDITION_NAMES:
        rgb, dep, intr, extr = vk_load(vk_root, cond)
        assert sorted(p.name for p in rgb.iterdir()) == [f"rgb_{k:05d}.jpg" for k in range(VK_FRAMES)]
        assert sorted(p.name for p in dep.iterdir()) == [f"depth_{k:05d}.png" for k in range(VK_FRAMES)]
        assert read_rgb(rgb / "rgb_00000.jpg").shape == (H, W, 3)
        assert read_u16(dep / "depth_00000.png").shape == (H, W)
        assert intr.shape == (VK_FRAMES, 6) and extr.shape == (VK_FRAMES, 18)
        assert np.array_equal(intr[:, 0], np.arange(VK_FRAMES)) and np.all(intr[:, 1] == 0)
        assert np.array_equal(extr[:, 0], np.arange(VK_FRAMES)) and np.all(extr[:, 1] == 0)
        fx, fy, cx, cy = intr[0, 2:]
        assert fx == fy and 0 < cx < W - 1 and 0 < cy < H - 1
        for row in extr:
            E = row[2:].reshape(4, 4)
            assert np.allclose(E[3], [0, 0, 0, 1])
            assert np.allclose(E[:3, :3] @ E[:3, :3].T, np.eye(3), atol=1e-6)
            assert np.linalg.det(E[:3, :3]) > 0


def test_vkitti_depth_is_centimetres_with_65535_only_at_sky(vk_root):
    rgb, dep, intr, extr = vk_load(vk_root)
    fx, fy, cx, cy = intr[0, 2:]
    cam_height = 1.5
    n_sky = 0
    for k in range(VK_FRAMES):
        d = read_u16(dep / f"depth_{k:05d}.png")
        sky = d == 65535
        n_sky += int(sky.sum())
        assert d.min() > 0
        rows = np.arange(H)
        below = rows >= cy + 2  # every ray below the horizon hits the ground (or something nearer)
        assert not sky[below].any()
        # nothing below the horizon is farther than the ground plane at that row (z = h fy / (v - cy))
        bound = 1.1 * cam_height * fy / (rows[below] - cy - 0.5)
        assert np.all(d[below] / 100.0 <= bound[:, None])
        # the ground at the bottom row: a known answer within the camera's pitch jitter
        bottom = d[H - 1] / 100.0
        expect = cam_height * fy / (H - 1 - cy)
        assert np.median(bottom) == pytest.approx(expect, rel=0.05)
    assert n_sky > 0  # a street scene shows some sky


def test_vkitti_conditions_share_depth_and_differ_in_images(vk_root):
    for k in range(VK_FRAMES):
        depth_bytes = {c: (vk_paths(vk_root, cond=c)[1] / f"depth_{k:05d}.png").read_bytes()
                       for c in CONDITION_NAMES}
        assert len(set(depth_bytes.values())) == 1
        imgs = {c: read_rgb(vk_paths(vk_root, cond=c)[0] / f"rgb_{k:05d}.jpg") for c in CONDITION_NAMES}
        for i, a in enumerate(CONDITION_NAMES):
            for b in CONDITION_NAMES[i + 1:]:
                assert np.abs(imgs[a] - imgs[b]).mean() > 0.02, (a, b)
    # identical geometry => identical text ground truth
    for name in ("intrinsic.txt", "extrinsic.txt"):
        texts = {(vk_paths(vk_root, cond=c)[2] / name).read_text() for c in CONDITION_NAMES}
        assert len(texts) == 1


def test_vkitti_fog_converges_to_fog_colour_with_depth(vk_root):
    fog = np.asarray(CONDITIONS["fog"].fog_color)
    rgb, dep, _, _ = vk_load(vk_root, "fog")
    d = np.concatenate([read_u16(dep / f"depth_{k:05d}.png").ravel() for k in range(VK_FRAMES)])
    im = np.concatenate([read_rgb(rgb / f"rgb_{k:05d}.jpg").reshape(-1, 3) for k in range(VK_FRAMES)])
    dist = np.abs(im - fog).mean(axis=1)
    valid = d < 65535
    z = d[valid] / 100.0
    q = np.quantile(z, [0.2, 0.8])
    near, far = dist[valid][z <= q[0]].mean(), dist[valid][z >= q[1]].mean()
    assert far < near
    bins = np.quantile(z, np.linspace(0, 1, 5))
    means = [dist[valid][(z >= lo) & (z <= hi)].mean() for lo, hi in zip(bins[:-1], bins[1:])]
    assert all(m1 >= m2 - 0.01 for m1, m2 in zip(means[:-1], means[1:])), means
    assert dist[~valid].mean() < 0.03  # sky = fog colour (JPEG tolerance)


def test_vkitti_reprojection_proves_world_anchored_textures_and_extrinsic_direction(vk_root):
    rgb, dep, intr, extr = vk_load(vk_root, "clone")
    fx, fy, cx, cy = intr[0, 2:]
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    E = [row[2:].reshape(4, 4) for row in extr]
    # frame t against frame s = 0 (1-3 frames apart, so the motion is well above the tolerance)
    for t in range(2, VK_FRAMES):
        dt = read_u16(dep / f"depth_{t:05d}.png").astype(np.float64)
        ds = read_u16(dep / "depth_00000.png").astype(np.float64)
        dt = np.where(dt == 65535, 0.0, dt / 100.0)
        ds = np.where(ds == 65535, 0.0, ds / 100.0)
        it, is_ = read_rgb(rgb / f"rgb_{t:05d}.jpg"), read_rgb(rgb / "rgb_00000.jpg")
        # E is world->camera: pose = inv(E); T_t_to_s = E_s @ inv(E_t)
        right = E[0] @ np.linalg.inv(E[t])
        wrong = np.linalg.inv(E[0]) @ E[t]  # as if E were camera->world
        frac, photo, ident = reprojection(dt, ds, K, right, it, is_, tol=0.01)
        frac_wrong, _, _ = reprojection(dt, ds, K, wrong, tol=0.01)
        print(f"vkitti t={t}: agree {frac:.3f} (wrong direction {frac_wrong:.3f}), photometric "
              f"{photo:.4f} vs unwarped {ident:.4f}")
        assert frac > 0.75, frac
        assert frac_wrong < frac - 0.3, (frac, frac_wrong)
        assert photo < 0.03 and photo < 0.6 * ident, (photo, ident)


# ------------------------------------------------------------------------------------------------
# kitti-like
# ------------------------------------------------------------------------------------------------

def _kitti_drives(root):
    out = []
    for split in ("train", "val"):
        base = Path(root) / "data_depth_velodyne" / split
        for drive in sorted(base.iterdir()) if base.is_dir() else []:
            out.append((split, drive.name))
    return out


def test_kitti_layout_calibration_and_encodings(kitti_root):
    root, summary = kitti_root
    drives = _kitti_drives(root)
    assert drives == [("train", "2000_01_01_drive_0001_sync"), ("val", "2000_01_01_drive_0002_sync")]
    cam = parse_kitti_calib(root / "raw" / "2000_01_01" / "calib_cam_to_cam.txt")
    for key in ("P_rect_00", "R_rect_00", "P_rect_02", "S_rect_02", "K_02"):
        assert key in cam
    P2 = cam["P_rect_02"].reshape(3, 4)
    assert np.allclose(cam["S_rect_02"], [W, H])
    assert np.allclose(P2[:, :3], cam["K_02"].reshape(3, 3))
    assert np.allclose(P2[:, :3], np.array(summary["K"]), atol=1e-4)
    velo = parse_kitti_calib(root / "raw" / "2000_01_01" / "calib_velo_to_cam.txt")
    R, T = velo["R"].reshape(3, 3), velo["T"]
    assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) > 0
    # the LiDAR in the image_02 camera: X_cam2 = X_cam0 + P_rect_02[:, 3] / fx (zero skew, cam 0 = ref)
    lidar_cam2 = T + P2[:, 3] / P2[0, 0]
    assert lidar_cam2[2] == pytest.approx(-0.27) and lidar_cam2[1] == pytest.approx(-0.08)
    assert 0.0 < abs(lidar_cam2[0]) < 0.2
    for (split, drive), n in zip(drives, KITTI_VIDEOS["train"] + KITTI_VIDEOS["val"]):
        names = [f"{5 + k:010d}.png" for k in range(n)]
        vel = root / "data_depth_velodyne" / split / drive / "proj_depth" / "velodyne_raw" / "image_02"
        ann = root / "data_depth_annotated" / split / drive / "proj_depth" / "groundtruth" / "image_02"
        img = root / "raw" / "2000_01_01" / drive / "image_02" / "data"
        for d in (vel, ann, img):
            assert sorted(p.name for p in d.iterdir()) == names
        for name in names:
            assert read_rgb(img / name).shape == (H, W, 3)
            s, g = read_u16(vel / name) / 256.0, read_u16(ann / name) / 256.0
            assert s.max() <= 100.0 and 0 < g.max() <= 80.0


def test_kitti_ground_truth_is_inside_lidar_vertical_fov(kitti_root):
    root, _ = kitti_root
    cam = parse_kitti_calib(root / "raw" / "2000_01_01" / "calib_cam_to_cam.txt")
    velo = parse_kitti_calib(root / "raw" / "2000_01_01" / "calib_velo_to_cam.txt")
    P2 = cam["P_rect_02"].reshape(3, 4)
    K = P2[:, :3]
    lidar_cam2 = velo["T"] + P2[:, 3] / P2[0, 0]
    frac = []
    for split, drive in _kitti_drives(root):
        ann = root / "data_depth_annotated" / split / drive / "proj_depth" / "groundtruth" / "image_02"
        for p in sorted(ann.iterdir()):
            g = read_u16(p) / 256.0
            v, u = np.nonzero(g > 0)
            X = np.linalg.inv(K) @ np.stack([u * 1.0, v * 1.0, np.ones(u.size)]) * g[v, u]
            Y = X - lidar_cam2[:, None]
            el = np.degrees(np.arctan2(-Y[1], np.hypot(Y[0], Y[2])))
            assert el.max() <= 2.0 + 0.5 and el.min() >= -24.8 - 0.5
            frac.append((g > 0).mean())
            # the top rows (above +2 degrees seen from far away) carry no ground truth
            top = int(np.floor(K[1, 2] - K[1, 1] * np.tan(np.radians(2.0 + 1.5))))
            if top > 0:
                assert not (g[:top] > 0).any()
    assert np.mean(frac) > 0.4  # semi-dense


def test_kitti_lidar_density_and_sparse_agrees_with_dense_depth(kitti_root):
    root, summary = kitti_root
    assert 0.04 <= summary["sparse_density"] <= 0.06, summary["sparse_density"]
    # in memory: the dense depth the files were made from, and the same LiDAR configuration
    video = KittiVideo(0, 2, KITTI_VIDEOS["val"][0], H, W)
    cfg = resolve_lidar([video], H, W, video.K, rings=summary["lidar"]["rings"],
                        azimuth_step=summary["lidar"]["azimuth_step_deg"])
    ann = (root / "data_depth_velodyne" / "val" / "2000_01_01_drive_0002_sync" / "proj_depth"
           / "velodyne_raw" / "image_02")
    n_pts = n_out = n_unexplained = 0
    for k in range(video.n_frames):
        out = video.render(k, cfg)
        written = read_u16(ann / f"{5 + k:010d}.png") / 256.0
        assert np.abs(written - out["sparse"]).max() <= 0.5 / 256 + 1e-6
        s, dense = out["sparse"].astype(np.float64), out["depth"].astype(np.float64)
        dense_f = np.where(np.isfinite(dense), dense, 1e4)
        lo = cv2.erode(dense_f, np.ones((3, 3)))  # min over the 3x3 neighbourhood
        hi = cv2.dilate(dense_f, np.ones((3, 3)))
        lo5, hi5 = cv2.erode(dense_f, np.ones((5, 5))), cv2.dilate(dense_f, np.ones((5, 5)))
        v, u = np.nonzero(s > 0)
        rel = np.abs(s[v, u] - dense_f[v, u]) / dense_f[v, u]
        outlier = rel > 0.05
        # explained by sub-pixel projection on slanted surfaces (value within the 3x3 range) ...
        in_range = (s[v, u] >= 0.97 * lo[v, u]) & (s[v, u] <= 1.03 * hi[v, u])
        # ... or by parallax at an occlusion edge (a depth discontinuity within 2 pixels)
        edge = hi5[v, u] / lo5[v, u] > 1.15
        n_pts += v.size
        n_out += int(outlier.sum())
        n_unexplained += int((outlier & ~in_range & ~edge).sum())
    print(f"kitti-like LiDAR at {H}x{W}: {n_pts} points, relative error > 5 %: {n_out / n_pts:.3f}, "
          f"unexplained by sub-pixel slope or an occlusion edge: {n_unexplained / n_pts:.4f}")
    assert n_out / n_pts < 0.25
    assert n_unexplained / n_pts < 0.01


# ------------------------------------------------------------------------------------------------
# void-like
# ------------------------------------------------------------------------------------------------

def test_void_layout_lists_density_validity_and_range(void_root):
    base = Path(void_root) / "void_1500"
    n_points = int(round(0.005 * VH * VW))
    for split, lengths in VOID_SEQS.items():
        lists = {k: (base / f"{split}_{k}.txt").read_text().splitlines()
                 for k in ("image", "sparse_depth", "validity_map", "ground_truth", "absolute_pose",
                           "intrinsics")}
        assert all(len(v) == sum(lengths) for v in lists.values())
        for i in range(sum(lengths)):
            paths = {k: Path(void_root) / v[i] for k, v in lists.items()}
            assert all(p.is_file() for p in paths.values())
            assert read_rgb(paths["image"]).shape == (VH, VW, 3)
            sp = read_u16(paths["sparse_depth"])
            vm = read_u16(paths["validity_map"])
            gt = read_u16(paths["ground_truth"])
            assert set(np.unique(vm)) <= {0, 256}
            assert np.array_equal(vm > 0, sp > 0)
            assert (sp > 0).sum() == n_points  # 0.5 % of the pixels
            assert np.array_equal(sp[sp > 0], gt[sp > 0])  # VIO-like: the true depth at the features
            assert (gt > 0).mean() >= 0.99  # dense
            g = gt[gt > 0] / 256.0
            assert g.min() >= 0.2 and g.max() <= 5.0
            pose = np.loadtxt(paths["absolute_pose"])
            assert pose.shape == (4, 4) and np.allclose(pose[3], [0, 0, 0, 1])
            assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-6)
            K = np.loadtxt(paths["intrinsics"])
            assert K.shape == (3, 3) and K[0, 0] > 0 and K[2, 2] == 1
        # timestamps increase along each list
        ts = [float(Path(p).stem) for p in lists["image"]]
        seqs = [Path(p).parts[2] for p in lists["image"]]
        for a, b, sa, sb in zip(ts[:-1], ts[1:], seqs[:-1], seqs[1:]):
            assert sa != sb or b > a


def test_void_reprojection_proves_camera_to_world_poses(void_root):
    base = Path(void_root) / "void_1500"
    lists = {k: (base / f"train_{k}.txt").read_text().splitlines()
             for k in ("image", "ground_truth", "absolute_pose", "intrinsics")}
    K = np.loadtxt(Path(void_root) / lists["intrinsics"][0])
    for t in range(2, len(lists["image"])):  # frame t against frame 0 (hand-held motion is small)
        g = [read_u16(Path(void_root) / lists["ground_truth"][i]) / 256.0 for i in (t, 0)]
        P = [np.loadtxt(Path(void_root) / lists["absolute_pose"][i]) for i in (t, 0)]
        im = [read_rgb(Path(void_root) / lists["image"][i]) for i in (t, 0)]
        frac, photo, ident = reprojection(g[0], g[1], K, np.linalg.inv(P[1]) @ P[0], im[0], im[1],
                                          tol=0.01, min_flow=0.5)
        frac_wrong, _, _ = reprojection(g[0], g[1], K, P[1] @ np.linalg.inv(P[0]), tol=0.01)
        print(f"void t={t}: agree {frac:.3f} (wrong direction {frac_wrong:.3f}), photometric {photo:.4f} "
              f"vs unwarped {ident:.4f}")
        assert frac > 0.9, frac
        assert frac_wrong < frac, (frac, frac_wrong)
        assert photo < 0.03 and photo < ident, (photo, ident)


def test_void_motion_is_handheld(void_root):
    base = Path(void_root) / "void_1500"
    lines = (base / "train_absolute_pose.txt").read_text().splitlines()
    poses = [np.loadtxt(Path(void_root) / p) for p in lines]
    steps = [np.linalg.norm(b[:3, 3] - a[:3, 3]) for a, b in zip(poses[:-1], poses[1:])]
    assert 0.002 < np.mean(steps) < 0.04


# ------------------------------------------------------------------------------------------------
# generate_all
# ------------------------------------------------------------------------------------------------

def test_generate_all_manifest_and_reuse(tmp_path):
    spec = {"vkitti2": {"height": H, "width": W, "scenes": 1, "frames": 2, "conditions": ["clone", "fog"]},
            "kitti": {"height": H, "width": W, "videos": {"val": [2]}},
            "void": {"height": VH, "width": VW, "sequences": {"train": [2], "test": [2]}}}
    m = generate_all(tmp_path, spec, seed=5)
    on_disk = json.loads((tmp_path / "manifest.json").read_text())
    assert on_disk == m
    for dom in ("vkitti2", "kitti", "void"):
        d = m["domains"][dom]
        assert (tmp_path / dom).is_dir()
        size = sum(p.stat().st_size for p in (tmp_path / dom).rglob("*") if p.is_file())
        assert d["bytes_on_disk"] == size == tree_bytes(tmp_path / dom)
        assert d["seconds_per_frame"] > 0 and d["height"] in (H, VH)
    assert m["domains"]["vkitti2"]["frames"] == 2 * 2
    assert m["domains"]["kitti"]["frames"] == 2 and m["domains"]["void"]["frames"] == 4
    assert 0.0 < m["domains"]["kitti"]["sparse_density"] < 0.2
    mtime = (tmp_path / "kitti").stat().st_mtime_ns
    files_before = all_files(tmp_path)
    assert generate_all(tmp_path, spec, seed=5) == m  # reused, nothing rewritten
    assert all_files(tmp_path) == files_before and (tmp_path / "kitti").stat().st_mtime_ns == mtime
    # a smaller spec over the old tree leaves no stale frames of the old one
    spec2 = {"kitti": {"height": H, "width": W, "videos": {"val": [1]}}}
    m2 = generate_all(tmp_path, spec2, seed=5)
    assert set(m2["domains"]) == {"kitti"} and not (tmp_path / ".generate_all.in_progress").exists()
    vel = tmp_path / "kitti" / "data_depth_velodyne" / "val" / "2000_01_01_drive_0001_sync"
    assert sorted(p.name for p in vel.rglob("*.png")) == ["0000000005.png"]
    # a folder it did not write is never deleted
    foreign = tmp_path / "other"
    (foreign / "void").mkdir(parents=True)
    (foreign / "void" / "mine.txt").write_text("x")
    with pytest.raises(FileExistsError):
        generate_all(foreign, {"void": spec["void"]})
    assert (foreign / "void" / "mine.txt").exists()


def test_the_depth_map_scan_finds_the_ray_cast_lidar_points():
    """metacomp_lite.method.sparsify.scan_sparsify casts the same scanner's beams on a frame's dense depth map instead
    of on the scene: on kitti-like frames (the world's own LiDAR configuration, parallax from its offset included) it
    finds >= 90 % of the ray-cast LiDAR's pixels, adds few others (Jaccard >= 0.85), and the shared pixels agree in
    depth (>= 80 % within 5 %; the rest are parallax at occlusion edges and sub-pixel slopes)."""
    from data_prep.worlds.lidar import simulate_lidar
    from metacomp_lite.method.sparsify import scan_sparsify

    for h, w in ((H, W), (64, 224)):
        video = KittiVideo(0, 9, 3, h, w)
        cfg = resolve_lidar([video], h, w, video.K)
        for k in range(3):
            sim = simulate_lidar(video.prims(k), video.poses[k], video.K, h, w, cfg)[0]
            depth = video.render(k, cfg)["depth"]
            scan = scan_sparsify(np.where(np.isfinite(depth), depth, 0.0), video.K, rings=cfg.rings,
                                 azimuth_step_deg=cfg.azimuth_step_deg, offset=cfg.offset, max_range=cfg.max_range)
            a, b = sim > 0, scan > 0
            both = a & b
            assert both.sum() >= 0.9 * a.sum(), (h, w, k, both.sum() / a.sum())
            assert both.sum() >= 0.85 * (a | b).sum()
            rel = np.abs(scan[both] - sim[both]) / sim[both]
            assert (rel <= 0.05).mean() >= 0.8
    # no depth, no points; the scan of a map is deterministic; shapes are checked
    assert not scan_sparsify(np.zeros((h, w)), video.K).any()
    finite = np.where(np.isfinite(depth), depth, 0.0)
    np.testing.assert_array_equal(scan_sparsify(finite, video.K), scan_sparsify(finite, video.K))
    with pytest.raises(ValueError, match=r"depth must be \(H, W\)"):
        scan_sparsify(np.zeros((1, h, w)), video.K)


def test_lidar_ring_subset_and_calibration_keep_the_density_target():
    video = KittiVideo(0, 9, 3, H, W)
    cfg = resolve_lidar([video], H, W, video.K, rings=2)
    assert cfg.rings == tuple(range(0, 64, 2))
    from data_prep.worlds.lidar import simulate_lidar
    dens = np.mean([simulate_lidar(video.prims(k), video.poses[k], video.K, H, W, cfg)[0].astype(bool).mean()
                    for k in range(3)])
    assert 0.04 <= dens <= 0.06, dens
    fixed = resolve_lidar([video], H, W, video.K, rings=[0, 10, 20, 30, 40], azimuth_step=2.0)
    assert fixed.rings == (0, 10, 20, 30, 40) and fixed.azimuth_step_deg == 2.0
    with pytest.raises(ValueError, match="rings"):
        resolve_lidar([video], H, W, video.K, rings=[70])


def test_bad_arguments_raise_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="conditions"):
        generate_vkitti2(tmp_path, height=H, width=W, scenes=1, frames=1, conditions=("snow",))
    with pytest.raises(ValueError, match="splits"):
        generate_kitti(tmp_path, height=H, width=W, videos={"test": [2]})
    with pytest.raises(ValueError, match="splits"):
        generate_void(tmp_path, height=VH, width=VW, sequences={"val": [2]})
    with pytest.raises(ValueError, match="domains"):
        generate_all(tmp_path, {"nyu": {}})


def test_road_coordinates_invert_the_road_frame():
    from data_prep.worlds.camera_paths import RoadCurve
    road = RoadCurve(np.random.default_rng(0), -50.0, 400.0)
    s = np.array([0.0, 37.0, 150.0, 320.0])
    d = np.array([1.5, -6.0, 12.0, -20.0])
    x, z, _ = road.frame(s, d)
    for guess in (None, s - 8.0):
        s2, d2 = road.road_coords(x, z, guess)
        assert np.allclose(s2, s, atol=0.02) and np.allclose(d2, d, atol=0.02)
