"""data_prep.kitti_raw on the real snippet (needs ../shared), on a synthetic raw drive of known geometry and on the
committed sample data/kitti_snippet (these two do not)."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from data_prep.kitti_raw import (convert_kitti_raw, load_raw_calibration, project_points, read_velodyne_bin,
                                 velo_to_image_matrix)
from metacomp_lite.method.data import load_sequences
from metacomp_lite.method.data.io import calib_array, read_calib_file
from metacomp_lite.method.sparsify import ring_ids_from_scan_order

REPO = Path(__file__).resolve().parents[1]
SNIPPET = REPO.parent / "shared" / "data" / "kitti_raw_snippet"
SAMPLE = REPO / "data" / "kitti_snippet"
DATE, DRIVE = "2011_09_26", "2011_09_26_drive_0000_sync"
needs_snippet = pytest.mark.skipif(not (SNIPPET / DATE).is_dir(),
                                   reason=f"KITTI raw snippet not found at {SNIPPET} (../shared beside the clone)")

# KITTI's 2011_09_26 calibration (P_rect_02) and the sample's crop/downscale, written out independently.
FX, CX, CY = 721.5377, 609.5593, 172.854
TOP, LEFT, F = 375 - 352, (1242 - 1232) // 2, 5.5
K_SAMPLE = np.array([[FX / F, 0, (CX - LEFT + 0.5) / F - 0.5], [0, FX / F, (CY - TOP + 0.5) / F - 0.5], [0, 0, 1]])


def _scan(frame: int) -> np.ndarray:
    return read_velodyne_bin(SNIPPET / DATE / DRIVE / "velodyne_points" / "data" / f"{frame:010d}.bin")


@needs_snippet
@pytest.mark.parametrize("frame", [0, 1])
def test_projection_of_real_scans(frame):
    calib = load_raw_calibration(SNIPPET / DATE)
    idx, u, v, d = project_points(_scan(frame), velo_to_image_matrix(calib), 375, 1242)
    assert 14_000 < len(idx) < 18_000  # README: about 15-16k points in the image
    assert 2.5 < d.min() and d.max() < 85.0 and 4.0 < np.median(d) < 30.0
    assert u.min() >= 0 and u.max() < 1242 and v.min() >= 0 and v.max() < 375


@needs_snippet
def test_ring_ids_follow_the_laser_elevations():
    pts = _scan(0)
    rings = ring_ids_from_scan_order(pts)
    assert rings.max() + 1 == 64
    # Independent check: the elevation seen from the sensor falls monotonically from ring to ring (far points).
    r = np.hypot(pts[:, 0], pts[:, 1])
    el = np.degrees(np.arctan2(pts[:, 2], r))
    med = [np.median(el[(rings == k) & (r > 20)]) for k in range(64) if ((rings == k) & (r > 20)).sum() > 10]
    assert len(med) > 15 and np.all(np.diff(med) < 0)
    partial = ring_ids_from_scan_order(_scan(77))
    assert 30 < partial.max() + 1 < 64  # the partial sweep holds only the upper rings


@needs_snippet
def test_convert_two_frames_and_read_back(tmp_path):
    out = tmp_path / "kitti"
    summary = convert_kitti_raw(SNIPPET, out, frames=[76, 77])
    (seq,) = load_sequences("kitti", out)
    assert seq.name == DRIVE and seq.frame_ids == [76, 77]
    a, b = seq[0], seq[1]
    assert a["image"].shape == (3, 64, 224) and a["sparse"].shape == (1, 64, 224)
    np.testing.assert_allclose(a["K"].double().numpy(), K_SAMPLE, atol=1e-4)
    frames = {s["frame"]: s for s in summary["frames"]}
    assert frames[77]["partial_sweep"] and not frames[76]["partial_sweep"]
    assert 0.01 < frames[76]["outliers"] / frames[76]["zbuffered"] < 0.1
    for it in (a, b):
        sp, gt = it["sparse"][0].numpy(), it["gt"][0].numpy()
        assert 2.5 < gt[gt > 0].min() and gt.max() < 80.5
        # every 2nd ring: about half the ground-truth coverage; most sparse pixels carry the gt depth
        assert 0.35 < (sp > 0).mean() / (gt > 0).mean() < 0.75
        both = (sp > 0) & (gt > 0)
        assert np.mean(np.isclose(sp[both], gt[both], atol=1 / 256)) > 0.8
    # area averaging keeps the mean intensity of the crop
    src = cv2.imread(str(SNIPPET / DATE / DRIVE / "image_02" / "data" / "0000000076.png"))[TOP:, LEFT:LEFT + 1232]
    assert abs(a["image"].numpy().mean() - src.mean() / 255.0) < 2e-3
    # the written calibration maps a Velodyne point where the crop + downscale of its full-res pixel lies
    c2c = out / "raw" / DATE / "calib_cam_to_cam.txt"
    v2c = out / "raw" / DATE / "calib_velo_to_cam.txt"
    cal = {"P_rect_02": calib_array(read_calib_file(c2c), "P_rect_02", c2c, (3, 4)),
           "R_rect_00": calib_array(read_calib_file(c2c), "R_rect_00", c2c, (3, 3)),
           "R": calib_array(read_calib_file(v2c), "R", v2c, (3, 3)),
           "T": calib_array(read_calib_file(v2c), "T", v2c, (3,))}
    assert calib_array(read_calib_file(c2c), "S_rect_02", c2c, (2,)).tolist() == [224, 64]
    X = np.array([12.0, 1.5, -0.8, 1.0])
    x_full = velo_to_image_matrix(load_raw_calibration(SNIPPET / DATE)) @ X
    x_out = velo_to_image_matrix(cal) @ X
    u_full, v_full = x_full[:2] / x_full[2]
    np.testing.assert_allclose(x_out[:2] / x_out[2], [(u_full - LEFT + 0.5) / F - 0.5, (v_full - TOP + 0.5) / F - 0.5],
                               atol=1e-6)


def test_committed_sample_reads_back():
    assert (SAMPLE / "LICENSE").is_file() and "Attribution-NonCommercial-ShareAlike 3.0" in \
        (SAMPLE / "LICENSE").read_text()
    readme = (SAMPLE / "README.md").read_text()
    m = re.search(r"fx = fy = ([\d.]+)\s+cx = ([\d.]+)\s+cy = ([\d.]+)", readme)
    assert m, "the README states the sample's K as 'fx = fy = .. cx = .. cy = ..'"
    fx, cx, cy = map(float, m.groups())
    np.testing.assert_allclose([fx, cx, cy], [K_SAMPLE[0, 0], K_SAMPLE[0, 2], K_SAMPLE[1, 2]], atol=1e-5)
    (seq,) = load_sequences("kitti", SAMPLE, sequences=[DRIVE])  # the sample's second drive: test_kitti_poses.py
    assert seq.name == DRIVE and len(seq) == 78 and seq.frame_ids == list(range(78))
    for i in (0, 77):
        item = seq[i]
        assert item["image"].shape == (3, 64, 224) and item["gt"].shape == (1, 64, 224)
        np.testing.assert_allclose(item["K"].double().numpy(), [[fx, 0, cx], [0, fx, cy], [0, 0, 1]], atol=1e-4)
        gt, sp = item["gt"][0].numpy(), item["sparse"][0].numpy()
        assert 0.4 < (gt > 0).mean() < 0.6 and 0.2 < (sp > 0).mean() < 0.35  # README's density table
        assert 2.5 < gt[gt > 0].min() and gt.max() < 80.5
    (small,) = load_sequences("kitti", SAMPLE, sequences=[DRIVE], downscale=2, max_frames=3, resample_density=0.05)
    it = small[2]
    assert it["image"].shape == (3, 32, 112) and abs(float((it["sparse"] > 0).float().mean()) - 0.05) < 0.02


ELEVATIONS_DEG = np.linspace(3.0, -18.0, 8)  # 3 degrees apart: ~3 output pixels at fx = 60


def _synthetic_raw_drive(root: Path, *, h0: int, w0: int, fx: float, cx: float, cy: float, wall_m: float,
                         rings: int, frames: int) -> None:
    """A KITTI raw date folder without ../shared: a camera facing a wall ``wall_m`` metres ahead, a Velodyne at the
    camera centre (KITTI's axis convention) sweeping ``rings`` lasers ring by ring, each from azimuth 0 up through
    +180 deg, then from -180 deg back to 0 (KITTI's scan order)."""
    date = root / DATE
    drive = date / DRIVE
    (drive / "image_02" / "data").mkdir(parents=True)
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    p = [fx, 0, cx, 0, 0, fx, cy, 0, 0, 0, 1, 0]
    (date / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\n"
        f"S_rect_02: {w0:.6e} {h0:.6e}\n"
        "R_rect_00: 1 0 0 0 1 0 0 0 1\n"
        "P_rect_02: " + " ".join(f"{x:.6e}" for x in p) + "\n")
    # Velodyne x forward, y left, z up -> camera x right, y down, z forward.
    (date / "calib_velo_to_cam.txt").write_text(
        "calib_time: 15-Mar-2012 11:37:16\nR: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n")
    az = np.radians(np.concatenate([np.arange(0.0, 180.0, 0.2), np.arange(-180.0, 0.0, 0.2)]))
    elevations = np.radians(ELEVATIONS_DEG[:rings])  # top laser first
    rng = np.random.default_rng(0)
    for fid in range(frames):
        pts = []
        for el in elevations:
            d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.full_like(az, np.sin(el))], 1)
            # in front: on the wall x = wall_m; behind the sensor: 5 m away (never projects into the image)
            t = np.where(d[:, 0] > 1e-3, wall_m / np.maximum(d[:, 0], 1e-3), 5.0)
            pts.append(np.concatenate([d * t[:, None], np.full((len(az), 1), 0.5)], 1))
        np.concatenate(pts).astype(np.float32).tofile(drive / "velodyne_points" / "data" / f"{fid:010d}.bin")
        img = rng.integers(0, 256, (h0, w0, 3), dtype=np.uint8)
        assert cv2.imwrite(str(drive / "image_02" / "data" / f"{fid:010d}.png"), img)


def test_convert_a_synthetic_drive_with_known_geometry(tmp_path):
    """Runs without ../shared: every ground-truth pixel holds the wall's depth, the sparse input keeps every second
    ring, and K follows the crop and the downscale (pixel-centre convention, computed here independently)."""
    h0, w0, fx, cx, cy, wall = 100, 240, 120.0, 119.5, 49.5, 10.0
    _synthetic_raw_drive(tmp_path / "raw", h0=h0, w0=w0, fx=fx, cx=cx, cy=cy, wall_m=wall, rings=8, frames=2)
    summary = convert_kitti_raw(tmp_path / "raw", tmp_path / "dc", crop=(80, 220), downscale=2.0)
    top, left = h0 - 80, (w0 - 220) // 2
    k_expected = [[fx / 2, 0, (cx - left + 0.5) / 2 - 0.5], [0, fx / 2, (cy - top + 0.5) / 2 - 0.5], [0, 0, 1]]
    np.testing.assert_allclose(summary["K"], k_expected, atol=1e-9)
    assert summary["size"] == [40, 110] and [f["rings"] for f in summary["frames"]] == [8, 8]
    assert summary["totals"]["outliers"] == 0  # a flat wall has no parallax outlier
    (seq,) = load_sequences("kitti", tmp_path / "dc")
    assert len(seq) == 2
    item = seq[1]
    assert item["image"].shape == (3, 40, 110)
    np.testing.assert_allclose(item["K"].double().numpy(), k_expected, atol=1e-5)
    gt, sp = item["gt"][0].numpy(), item["sparse"][0].numpy()
    assert (gt > 0).sum() > 100
    np.testing.assert_allclose(gt[gt > 0], wall, atol=1 / 256)  # uint16 / 256 encoding
    assert np.all(gt[sp > 0] > 0)  # the sparse input is a subset of the ground truth here
    # Every second ring: back-project each input pixel onto the wall and read off its laser's elevation; it must be
    # one of the kept rings (0, 2, 4, ..., top first), and every kept ring that crosses the image must be present.
    kinv = np.linalg.inv(np.array(k_expected))
    elevation = {}
    for name, m in (("gt", gt), ("sparse", sp)):
        v, u = np.nonzero(m > 0)
        ray = kinv @ np.stack([u, v, np.ones_like(u)]).astype(np.float64)
        xyz = ray / ray[2] * wall
        el = np.degrees(np.arctan2(-xyz[1], np.hypot(xyz[0], xyz[2])))
        elevation[name] = np.abs(el[:, None] - ELEVATIONS_DEG[None, :]).argmin(1)
    assert set(np.unique(elevation["sparse"])) == {r for r in np.unique(elevation["gt"]) if r % 2 == 0}
    assert len(np.unique(elevation["gt"])) >= 4
