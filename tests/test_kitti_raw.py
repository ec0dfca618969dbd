"""data_prep.kitti_raw on the real snippet (needs ../shared) and the committed sample data/kitti_snippet (does not)."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from data_prep.kitti_raw import (convert_kitti_raw, load_raw_calibration, project_points, read_velodyne_bin,
                                 velo_to_image_matrix)
from metacomp_lite.data import load_sequences
from metacomp_lite.data.io import calib_array, read_calib_file
from metacomp_lite.sparsify import ring_ids_from_scan_order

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
    (seq,) = load_sequences("kitti", SAMPLE)
    assert seq.name == DRIVE and len(seq) == 78 and seq.frame_ids == list(range(78))
    for i in (0, 77):
        item = seq[i]
        assert item["image"].shape == (3, 64, 224) and item["gt"].shape == (1, 64, 224)
        np.testing.assert_allclose(item["K"].double().numpy(), [[fx, 0, cx], [0, fx, cy], [0, 0, 1]], atol=1e-4)
        gt, sp = item["gt"][0].numpy(), item["sparse"][0].numpy()
        assert 0.4 < (gt > 0).mean() < 0.6 and 0.2 < (sp > 0).mean() < 0.35  # README's density table
        assert 2.5 < gt[gt > 0].min() and gt.max() < 80.5
    (small,) = load_sequences("kitti", SAMPLE, downscale=2, max_frames=3, resample_density=0.05)
    it = small[2]
    assert it["image"].shape == (3, 32, 112) and abs(float((it["sparse"] > 0).float().mean()) - 0.05) < 0.02
