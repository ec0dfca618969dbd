"""The second real KITTI drive: OXTS poses (devkit convention), multi-scan ground truth, the converter on a three-frame
cut of the drive (tests/data/kitti_raw_0013_tiny, committed) and the reader of both committed real videos."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from data_prep.kitti_raw import convert_kitti_raw, transform_points
from conftest import TINY_MODEL
from fixtures import kitti_raw_0013_tiny
from metacomp_lite.method.data import BadFileError, load_sequences
from metacomp_lite.method.data.io import read_calib_file
from metacomp_lite.method.data.oxts import (EARTH_RADIUS_M, OXTS_FIELDS, camera_poses, drive_camera_poses,
                                            imu_to_camera, oxts_imu_poses, read_oxts_packets, read_timestamps,
                                            relative_motion, rotation_rpy, velo_to_camera)
from metacomp_lite.study.pose_check import motion_errors

REPO = Path(__file__).resolve().parents[1]
SHARED_0013 = REPO.parent / "shared" / "data" / "kitti_raw_0013"
SAMPLE = REPO / "data" / "kitti_snippet"
DATE, DRIVE = "2011_09_26", "2011_09_26_drive_0013_sync"
needs_shared = pytest.mark.skipif(not (SHARED_0013 / DATE).is_dir(),
                                  reason=f"KITTI raw drive 0013 not found at {SHARED_0013} (../shared beside the clone)")
SPEED_REL_TOL = 0.03  # |pose speed - packet speed| / packet speed, per interval


def _speeds(date_dir: Path, drive_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(speed from consecutive camera poses over the OXTS time step, mean packet speed |(vf, vl, vu)|), m/s."""
    ids, poses = drive_camera_poses(date_dir, drive_dir)
    _, packets = read_oxts_packets(drive_dir / "oxts", ids)
    t = read_timestamps(drive_dir / "oxts" / "timestamps.txt")[ids]
    step = np.linalg.norm(relative_motion(poses)[:, :3, 3], axis=1)
    v = np.linalg.norm(packets[:, [OXTS_FIELDS.index(k) for k in ("vf", "vl", "vu")]], axis=1)
    return step / np.diff(t), (v[1:] + v[:-1]) / 2


# ============================================================================= the pose reader
def test_rotation_is_rz_ry_rx_as_scipy_composes_it():
    rng = np.random.default_rng(0)
    for roll, pitch, yaw in rng.uniform(-1.5, 1.5, (5, 3)):
        want = Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()  # extrinsic x, y, z = Rz Ry Rx
        np.testing.assert_allclose(rotation_rpy(roll, pitch, yaw), want, atol=1e-12)


def test_mercator_translation_is_metric_along_a_parallel_and_a_meridian():
    lat0, lon0 = 49.0, 8.4
    pk = np.zeros((3, len(OXTS_FIELDS)))
    pk[:, 0], pk[:, 1] = lat0, lon0
    dlon, dlat = 1e-4, 1e-4  # degrees
    pk[1, 1] += dlon
    pk[2, 0] += dlat
    T = oxts_imu_poses(pk)
    east = np.linalg.norm(T[1, :3, 3] - T[0, :3, 3])
    north = np.linalg.norm(T[2, :3, 3] - T[0, :3, 3])
    # independent: arc lengths on a sphere of the equatorial radius (the devkit's Mercator is conformal)
    np.testing.assert_allclose(east, EARTH_RADIUS_M * np.cos(np.radians(lat0)) * np.radians(dlon), rtol=1e-6)
    np.testing.assert_allclose(north, EARTH_RADIUS_M * np.radians(dlat), rtol=1e-4)


def test_poses_of_the_tiny_drive(tmp_path):
    """First pose = identity; speed from consecutive poses = the packets' |(vf, vl, vu)|; the camera moves along +z."""
    fx = kitti_raw_0013_tiny(tmp_path)
    ids, poses = drive_camera_poses(fx["date_dir"], fx["drive_dir"])
    assert ids == [0, 1, 2]
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-12)
    for P in poses:  # rigid: orthonormal rotation, last row 0 0 0 1
        np.testing.assert_allclose(P[:3, :3] @ P[:3, :3].T, np.eye(3), atol=1e-9)
        np.testing.assert_allclose(P[3], [0, 0, 0, 1])
    pose_speed, packet_speed = _speeds(fx["date_dir"], fx["drive_dir"])
    assert packet_speed.min() > 5  # the drive moves (about 11.8 m/s)
    np.testing.assert_array_less(np.abs(pose_speed / packet_speed - 1), SPEED_REL_TOL)
    t = relative_motion(poses)[:, :3, 3]  # T_{t->t-1}: camera t's centre in camera t-1 = forward motion
    assert np.all(t[:, 2] / np.linalg.norm(t, axis=1) > 0.99)


@needs_shared
def test_poses_of_the_whole_drive_follow_the_packets():
    date_dir = SHARED_0013 / DATE
    pose_speed, packet_speed = _speeds(date_dir, date_dir / DRIVE)
    assert len(pose_speed) == 119
    np.testing.assert_array_less(np.abs(pose_speed / packet_speed - 1), SPEED_REL_TOL)
    ids, poses = drive_camera_poses(date_dir, date_dir / DRIVE)
    t = relative_motion(poses)[:, :3, 3]
    assert np.median(t[:, 2] / np.linalg.norm(t, axis=1)) > 0.99 and np.all(t[:, 2] > 0)


def test_camera_poses_express_a_known_imu_motion_in_the_camera_frame():
    """IMU 1 m forward (its x) with the IMU -> camera of KITTI's axes (camera z = IMU x): camera moves +1 m in z."""
    imu = np.tile(np.eye(4), (2, 1, 1))
    imu[1, 0, 3] = 1.0
    T_cam_imu = np.eye(4)
    T_cam_imu[:3, :3] = [[0, -1, 0], [0, 0, -1], [1, 0, 0]]  # x forward, y left, z up -> x right, y down, z forward
    T_cam_imu[:3, 3] = [0.1, -0.2, 0.3]
    P = camera_poses(imu, T_cam_imu)
    np.testing.assert_allclose(P[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(P[1][:3, 3], [0, 0, 1.0], atol=1e-12)
    np.testing.assert_allclose(P[1][:3, :3], np.eye(3), atol=1e-12)


def test_motion_errors_of_known_perturbations():
    gt = np.tile(np.eye(4), (2, 1, 1))
    gt[:, 2, 3] = 1.0
    pred = gt.copy()
    pred[0, :3, :3] = Rotation.from_rotvec([0, np.radians(2.0), 0]).as_matrix()
    pred[1, 2, 3] = 1.5
    e = motion_errors(pred, gt)
    np.testing.assert_allclose(e["rot_err_deg"], [2.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(e["t_err_m"], [0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(e["scale"], [1.0, 1.5])
    np.testing.assert_allclose(e["t_dir_deg"], [0.0, 0.0], atol=1e-6)


def test_bad_oxts_packet_and_timestamps_name_the_file(tmp_path):
    fx = kitti_raw_0013_tiny(tmp_path)
    packet = fx["drive_dir"] / "oxts" / "data" / "0000000001.txt"
    packet.write_text(" ".join(packet.read_text().split()[:29]))
    with pytest.raises(BadFileError, match=r"0000000001\.txt.*29 numbers, expected 30"):
        read_oxts_packets(fx["drive_dir"] / "oxts")
    stamps = fx["drive_dir"] / "oxts" / "timestamps.txt"
    stamps.write_text("2011-09-26 13:10:51.175862102\nnot a time\n")
    with pytest.raises(BadFileError, match="timestamps.txt.*malformed timestamp 'not a time'"):
        read_timestamps(stamps)
    (fx["date_dir"] / "calib_imu_to_velo.txt").unlink()
    with pytest.raises(FileNotFoundError, match="calib_imu_to_velo.txt"):
        imu_to_camera(fx["date_dir"])


# ============================================================================= accumulation
def _wall_drive(root: Path, *, wall_m: float, step_m: float, frames: int, car_in_frame: int | None = None) -> None:
    """A KITTI raw drive of a static wall ``wall_m`` ahead of frame 0, driven towards it ``step_m`` per frame (east,
    yaw 0, OXTS packets), Velodyne = IMU = camera centre (KITTI's axes); optionally a car (a patch 5 m ahead of the
    sensor) that only frame ``car_in_frame`` sees: a moving object."""
    date = root / DATE
    drive = date / DRIVE
    for sub in ("image_02/data", "velodyne_points/data", "oxts/data"):
        (drive / sub).mkdir(parents=True, exist_ok=True)
    h0, w0, f, cx, cy = 100, 240, 120.0, 119.5, 49.5
    (date / "calib_cam_to_cam.txt").write_text(
        f"S_rect_02: {w0} {h0}\nR_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: {f} 0 {cx} 0 0 {f} {cy} 0 0 0 1 0\n")
    (date / "calib_velo_to_cam.txt").write_text("R: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n")
    (date / "calib_imu_to_velo.txt").write_text("R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n")
    lat0, lon0 = 49.0, 8.4
    metres_per_deg_lon = np.cos(np.radians(lat0)) * np.pi * EARTH_RADIUS_M / 180.0  # the devkit's tx per degree
    az = np.radians(np.concatenate([np.arange(0.0, 180.0, 0.2), np.arange(-180.0, 0.0, 0.2)]))
    elevations = np.radians(np.linspace(3.0, -18.0, 8))
    stamps = []
    for fid in range(frames):
        dist = wall_m - fid * step_m
        pts = []
        for el in elevations:
            d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.full_like(az, np.sin(el))], 1)
            t = np.where(d[:, 0] > 1e-3, dist / np.maximum(d[:, 0], 1e-3), 5.0)
            if fid == car_in_frame:  # the car fills azimuths -5..5 deg at 5 m
                car = (np.abs(np.degrees(az)) < 5) & (d[:, 0] > 0)
                t = np.where(car, 5.0 / np.maximum(d[:, 0], 1e-3), t)
            pts.append(np.concatenate([d * t[:, None], np.full((len(az), 1), 0.5)], 1))
        np.concatenate(pts).astype(np.float32).tofile(drive / "velodyne_points" / "data" / f"{fid:010d}.bin")
        assert cv2.imwrite(str(drive / "image_02" / "data" / f"{fid:010d}.png"), np.full((h0, w0, 3), 128, np.uint8))
        packet = np.zeros(len(OXTS_FIELDS))
        packet[0], packet[1] = lat0, lon0 + fid * step_m / metres_per_deg_lon
        packet[OXTS_FIELDS.index("vf")] = step_m * 10
        (drive / "oxts" / "data" / f"{fid:010d}.txt").write_text(" ".join(f"{x:.12g}" for x in packet))
        stamps.append(f"2011-09-26 13:10:51.{fid:01d}00000000")
    (drive / "oxts" / "timestamps.txt").write_text("\n".join(stamps) + "\n")


def test_a_static_scene_seen_from_two_poses_accumulates_to_the_same_points(tmp_path):
    _wall_drive(tmp_path / "raw", wall_m=10.0, step_m=1.0, frames=2)
    date_dir = tmp_path / "raw" / DATE
    ids, poses = drive_camera_poses(date_dir, date_dir / DRIVE)
    np.testing.assert_allclose(poses[1][:3, 3], [0, 0, 1.0], atol=1e-6)  # 1 m east = 1 m along the camera's z
    # frame 1's scan moved into frame 0's Velodyne frame lies on frame 0's wall (x = 10 m)
    V = velo_to_camera(date_dir)
    scan1 = np.fromfile(date_dir / DRIVE / "velodyne_points" / "data" / "0000000001.bin", np.float32).reshape(-1, 4)
    moved = transform_points(scan1, np.linalg.inv(V) @ np.linalg.inv(poses[0]) @ poses[1] @ V)
    ahead = scan1[:, 0] > 1.0
    np.testing.assert_allclose(moved[ahead, 0], 10.0, atol=1e-4)
    s0 = convert_kitti_raw(tmp_path / "raw", tmp_path / "k0", crop=(80, 220), downscale=2.0, accumulate=0)
    s1 = convert_kitti_raw(tmp_path / "raw", tmp_path / "k1", crop=(80, 220), downscale=2.0, accumulate=1)
    assert s1["accumulate"]["k"] == 1 and s0["accumulate"]["k"] == 0
    assert [f["scans"] for f in s1["frames"]] == [2, 2]
    assert all(f["neighbour_kept"] > 0 for f in s1["frames"])
    (seq0,), (seq1,) = load_sequences("kitti", tmp_path / "k0"), load_sequences("kitti", tmp_path / "k1")
    for i, wall in ((0, 10.0), (1, 9.0)):
        g0, g1 = seq0[i]["gt"][0].numpy(), seq1[i]["gt"][0].numpy()
        np.testing.assert_allclose(g1[g1 > 0], wall, atol=1 / 256)  # every accumulated point on the wall
        assert (g1 > 0).sum() > 1.2 * (g0 > 0).sum()  # the neighbour's rings fall between this frame's rings
        assert np.all(g1[g0 > 0] > 0)


def test_a_moving_object_seen_by_a_neighbour_only_does_not_smear(tmp_path):
    _wall_drive(tmp_path / "raw", wall_m=10.0, step_m=1.0, frames=2, car_in_frame=1)
    s = convert_kitti_raw(tmp_path / "raw", tmp_path / "dc", crop=(80, 220), downscale=2.0, accumulate=1)
    (seq,) = load_sequences("kitti", tmp_path / "dc")
    g0 = seq[0]["gt"][0].numpy()
    np.testing.assert_allclose(g0[g0 > 0], 10.0, atol=1 / 256)  # frame 0 never sees the car's points
    assert s["frames"][0]["neighbour_kept"] < s["frames"][0]["neighbour_points"]
    g1 = seq[1]["gt"][0].numpy()
    assert np.isclose(g1[g1 > 0], 5.0, atol=0.1).any()  # frame 1's own scan keeps the car


# ============================================================================= the converter on a cut of the drive
def test_convert_the_tiny_cut_of_drive_0013(tmp_path):
    fx = kitti_raw_0013_tiny(tmp_path / "raw")
    out = tmp_path / "dc"
    summary = convert_kitti_raw(fx["root"], out)
    assert summary["accumulate"]["k"] >= 1 and summary["accumulate"]["poses"] == "oxts"  # OXTS present: default k
    assert summary["size"] == [64, 224]
    # the genuine calibration: every key of the source file written, P_rect_02 / S_rect_02 adjusted, the rest as is
    src = read_calib_file(fx["date_dir"] / "calib_cam_to_cam.txt")
    got = read_calib_file(out / "raw" / DATE / "calib_cam_to_cam.txt")
    assert set(got) == set(src) and len(src) > 30
    assert all(got[k] == src[k] for k in src if k not in ("P_rect_02", "S_rect_02"))
    assert [float(x) for x in got["S_rect_02"].split()] == [224.0, 64.0]
    assert read_calib_file(out / "raw" / DATE / "calib_imu_to_velo.txt") == \
        read_calib_file(fx["date_dir"] / "calib_imu_to_velo.txt")
    for sub, name in (("oxts", "timestamps.txt"), ("image_02", "timestamps.txt"),
                      ("velodyne_points", "timestamps_start.txt")):
        assert (out / "raw" / DATE / DRIVE / sub / name).read_text().split() == \
            (fx["drive_dir"] / sub / name).read_text().split()
    (seq,) = load_sequences("kitti", out)
    assert seq.name == DRIVE and seq.frame_ids == [0, 1, 2] and seq.has_pose
    poses = np.stack([seq[i]["pose"].double().numpy() for i in range(3)])
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-6)
    # the reader's poses are the ones of the raw drive (same packets and calibration, travelled with the frames)
    np.testing.assert_allclose(poses, drive_camera_poses(fx["date_dir"], fx["drive_dir"])[1], atol=1e-4)
    for f in summary["frames"]:
        assert f["gt_density"] >= f["gt_single_density"] > 0
        assert f["scans"] == (2 if f["frame"] in (0, 2) else 3)  # fewer neighbours at the ends of the drive
    # a different calibration for the same date in the same tree is refused, naming the file
    other = tmp_path / "raw2"
    shutil.copytree(fx["root"], other)
    c2c = other / DATE / "calib_cam_to_cam.txt"
    c2c.write_text(c2c.read_text().replace("R_rect_00: 9.999239e-01", "R_rect_00: 9.899239e-01"))
    with pytest.raises(ValueError, match=r"calib_cam_to_cam.txt: calibration key 'R_rect_00' differs"):
        convert_kitti_raw(other, out, frames=[0])


def test_accumulation_without_poses_is_refused_naming_what_is_missing(tmp_path):
    fx = kitti_raw_0013_tiny(tmp_path)
    shutil.rmtree(fx["drive_dir"] / "oxts")
    with pytest.raises(FileNotFoundError, match="accumulate=1 needs the OXTS packets"):
        convert_kitti_raw(fx["root"], tmp_path / "dc", accumulate=1)
    summary = convert_kitti_raw(fx["root"], tmp_path / "dc", frames=[0])  # default: single scan without OXTS
    assert summary["accumulate"]["k"] == 0


# ============================================================================= both committed real videos
def test_the_committed_real_sample_holds_two_videos_one_with_poses():
    seqs = {s.name: s for s in load_sequences("kitti", SAMPLE)}
    assert sorted(seqs) == ["2011_09_26_drive_0000_sync", DRIVE]
    snip, d13 = seqs["2011_09_26_drive_0000_sync"], seqs[DRIVE]
    assert len(snip) == 78 and len(d13) == 120 and d13.frame_ids == list(range(120))
    assert not snip.has_pose and d13.has_pose
    np.testing.assert_allclose(snip[0]["K"].numpy(), d13[0]["K"].numpy())  # one date, one calibration
    item = d13[60]
    assert item["image"].shape == (3, 64, 224) and item["gt"].shape == (1, 64, 224)
    gt, sp = item["gt"][0].numpy(), item["sparse"][0].numpy()
    assert 0.45 < (gt > 0).mean() < 0.75 and 0.2 < (sp > 0).mean() < 0.4
    assert 1.0 < gt[gt > 0].min() and gt.max() < 90
    # a drive of 120 frames at ~11.8 m/s: the camera has gone about 140 m forward, 12 s after the first frame
    last = d13[119]["pose"].double().numpy()
    assert 120 < last[2, 3] < 160 and abs(last[0, 3]) < 15
    summary = json.loads((SAMPLE / f"conversion_summary_{DRIVE}.json").read_text())
    assert summary["accumulate"]["k"] >= 1 and summary["totals"]["frames"] == 120
    assert (SAMPLE / "LICENSE").is_file() and "0013" in (SAMPLE / "LICENSE").read_text()


def test_the_kitti_real_target_reads_both_videos_thinned_to_5_percent(tmp_path):
    from metacomp_lite import experiments as X

    ctx = X.context("smoke", tmp_path)
    data, preset = X.target_spec(ctx, "kitti_real")
    assert data["options"]["resample_density"] == 0.05 and preset == "kitti"
    seqs = load_sequences(data["kind"], data["root"], **data["options"])
    assert [s.name for s in seqs] == list(X.REAL_KITTI_DRIVES)
    for s in seqs:
        sp = s[3]["sparse"]
        assert sp.shape[-2:] == (32, 112)  # the smoke profile reads the sample at half size
        assert abs(float((sp > 0).float().mean()) - 0.05) < 0.02


# ============================================================================= the PoseNet check
def test_posenet_check_reads_the_weights_that_score_each_frame():
    """Before OA every frame sees the pre-trained PoseNet; along OA frame 1 still does (no update precedes it) and
    frame 2 sees the weights after one update; the ground truth is the OXTS motion of the committed drive."""
    import torch

    from metacomp_lite.method.model import build_model
    from metacomp_lite.study.pose_check import figure_pose, pose_table, posenet_errors

    (seq,) = load_sequences("kitti", SAMPLE, sequences=[DRIVE], downscale=2, max_frames=4, resample_density=0.05)
    model = build_model(seed=0, **TINY_MODEL, use_coarse=True).eval()
    before = posenet_errors(model, seq, mode="none", device="cpu")
    after = posenet_errors(model, seq, mode="lf", lr=1e-3, device="cpu")
    assert list(before["index"]) == [1, 2, 3] and list(after["index"]) == [1, 2, 3]
    poses = [seq[i]["pose"].double().numpy() for i in range(4)]
    gt = np.stack([np.linalg.inv(poses[i - 1]) @ poses[i] for i in (1, 2, 3)])
    with torch.no_grad():
        T = [model.forward_pose(seq[i - 1]["image"][None], seq[i]["image"][None])[0][0].double().numpy()
             for i in (1, 2, 3)]
    want = motion_errors(np.stack(T), gt)
    np.testing.assert_allclose(before["t_err_m"], want["t_err_m"], rtol=1e-5)
    np.testing.assert_allclose(before["gt_step_m"], np.linalg.norm(gt[:, :3, 3], axis=1), rtol=1e-6)
    assert 0.8 < before["gt_step_m"].min() and before["gt_step_m"].max() < 1.6  # ~11.8 m/s at 10 Hz
    np.testing.assert_allclose(after["t_err_m"].iloc[0], before["t_err_m"].iloc[0], rtol=1e-5)
    assert not np.isclose(after["rot_err_deg"].iloc[1], before["rot_err_deg"].iloc[1], rtol=1e-7)
    table = pose_table(before.assign(method="lf", label="L_f"))
    assert len(table) == 1 and table["n_frames"].iloc[0] == 3
    figure_pose(after.assign(method="lf", label="L_f+OA"))
    (snippet,) = load_sequences("kitti", SAMPLE, sequences=["2011_09_26_drive_0000_sync"], max_frames=2)
    with pytest.raises(ValueError, match="frames without a pose"):
        posenet_errors(model, snippet)


def test_cli_prepare_kitti_raw_passes_accumulate_and_the_summary_name(tmp_path):
    from metacomp_lite import cli

    fx = kitti_raw_0013_tiny(tmp_path / "raw")
    assert cli.main(["prepare", "kitti-raw", "--raw", str(fx["root"]), "--out", str(tmp_path / "dc"),
                     "--accumulate", "0", "--summary-name", "summary_0013.json"]) == 0
    summary = json.loads((tmp_path / "dc" / "summary_0013.json").read_text())
    assert summary["accumulate"]["k"] == 0 and summary["drive"] == DRIVE
    assert not (tmp_path / "dc" / "conversion_summary.json").exists()
