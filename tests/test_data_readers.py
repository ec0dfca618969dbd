"""metacomp_lite.method.data: the three layouts decode right, transforms keep K consistent, errors name the file."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from metacomp_lite.method.data import TripletDataset, load_sequences, pair_t, pair_t1

try:
    from fixtures import (truncate_file, write_kitti_selection, write_kitti_tree, write_png16, write_vkitti2_tree,
                          write_void_tree)
except ImportError:  # tests/ collected as a package
    from tests.fixtures import (truncate_file, write_kitti_selection, write_kitti_tree, write_png16, write_vkitti2_tree,
                                write_void_tree)

DRIVE = "2011_09_26_drive_0001_sync"


# ------------------------------------------------------------------------------------------------- KITTI
def test_kitti_decodes_depth_image_and_K(tmp_path):
    info = write_kitti_tree(tmp_path, gt_missing=[(DRIVE, 7)])
    (seq,) = load_sequences("kitti", tmp_path)
    assert seq.name == DRIVE and seq.frame_ids == [5, 6, 7, 8, 9] and len(seq) == 5
    for i, f in enumerate(seq.frame_ids):
        item = seq[i]
        assert item["video"] == DRIVE and item["frame"] == f
        assert item["image"].shape == (3, 24, 40) and item["image"].dtype == torch.float32
        np.testing.assert_allclose(item["image"].numpy().transpose(1, 2, 0), info["image"][(DRIVE, f)] / 255.0,
                                   atol=1e-6)
        np.testing.assert_allclose(item["sparse"][0].numpy(), info["sparse"][(DRIVE, f)] / 256.0, rtol=1e-6)
        if f == 7:
            assert item["gt"].shape == (1, 24, 40) and float(item["gt"].abs().sum()) == 0.0
        else:
            np.testing.assert_allclose(item["gt"][0].numpy(), info["gt"][(DRIVE, f)] / 256.0, rtol=1e-6)
        np.testing.assert_allclose(item["K"].numpy(), info["P_rect_02"][:, :3], rtol=1e-6)
        assert "pose" not in item


def test_kitti_mix_makes_each_frame_the_files_map_or_a_binomial_of_its_ground_truth(tmp_path):
    """sparse_pattern="mix" on a layout with sparse files: by a seeded coin per frame, either the file's map exactly
    or a binomial draw of the frame's ground truth (every kept value a ground-truth value, about sparse_density of
    the valid pixels); a frame without ground truth keeps its file; the draw is the same on every read; "scan" and a
    mix without a density are clear errors."""
    frames = list(range(5, 45))
    info = write_kitti_tree(tmp_path, drives={DRIVE: frames}, size=(48, 64), gt_missing=[(DRIVE, 44)])
    (seq,) = load_sequences("kitti", tmp_path, sparse_pattern="mix", sparse_density=0.2)
    kinds = []
    for i, f in enumerate(seq.frame_ids):
        sp = seq[i]["sparse"][0].numpy()
        native = info["sparse"][(DRIVE, f)] / 256.0
        if f == 44:
            np.testing.assert_allclose(sp, native, rtol=1e-6)
            continue
        gt = info["gt"][(DRIVE, f)] / 256.0
        if np.allclose(sp, native, rtol=1e-6):
            kinds.append("file")
            continue
        kept = sp > 0
        assert kept.any() and (gt[kept] > 0).all()
        np.testing.assert_allclose(sp[kept], gt[kept], rtol=1e-6)
        assert abs(kept.sum() / (gt > 0).sum() - 0.2) < 0.08
        kinds.append("binomial")
    assert 8 <= kinds.count("binomial") <= 31 and "file" in kinds  # a fair coin over 39 frames
    (again,) = load_sequences("kitti", tmp_path, sparse_pattern="mix", sparse_density=0.2)
    for i in range(0, len(seq), 7):
        assert torch.equal(seq[i]["sparse"], again[i]["sparse"])
    with pytest.raises(ValueError, match="'scan' applies to vkitti2 only"):
        load_sequences("kitti", tmp_path, sparse_pattern="scan")
    with pytest.raises(ValueError, match="'mix' on 'kitti' needs sparse_density"):
        load_sequences("kitti", tmp_path, sparse_pattern="mix")
    with pytest.raises(ValueError, match="sparse_density applies to vkitti2 only"):
        load_sequences("kitti", tmp_path, sparse_density=0.05)


def test_kitti_gap_splits_drive_and_filters(tmp_path):
    write_kitti_tree(tmp_path, drives={DRIVE: [5, 6, 7, 10, 11], "2011_09_26_drive_0002_sync": [5, 6, 7]})
    seqs = load_sequences("kitti", tmp_path)
    assert [s.name for s in seqs] == [f"{DRIVE}_part0", f"{DRIVE}_part1", "2011_09_26_drive_0002_sync"]
    assert seqs[0].frame_ids == [5, 6, 7] and seqs[1].frame_ids == [10, 11]
    only = load_sequences("kitti", tmp_path, sequences=[DRIVE], max_frames=2)
    assert [s.frame_ids for s in only] == [[5, 6], [10, 11]]
    with pytest.raises(ValueError, match="no kitti sequences"):
        load_sequences("kitti", tmp_path, sequences=["nope"])
    with pytest.raises(FileNotFoundError, match="train"):
        load_sequences("kitti", tmp_path, split="train")


def test_kitti_crop_and_downscale_keep_projection_consistent(tmp_path):
    """A 3-D point projects, with the returned K, onto the pixel where its depth sample ends up."""
    H, W = 27, 45
    K = np.array([[40.0, 0.0, 21.3], [0.0, 42.0, 12.8], [0.0, 0.0, 1.0]])
    u, v, z = 32, 22, 7.5  # full-resolution pixel of the point and its depth
    X = z * np.linalg.inv(K) @ np.array([u, v, 1.0])
    sparse = np.zeros((H, W))
    sparse[v, u] = z
    gt = np.full((H, W), 20.0)
    gt[v, u] = z
    gt[v, u - 1] = 3.0  # same 3x3 output block as (u, v) after the crop below: the block keeps the nearest
    info = write_kitti_tree(tmp_path, drives={DRIVE: [5]}, size=(H, W), K=K, sparse_m={(DRIVE, 5): sparse},
                            gt_m={(DRIVE, 5): gt})
    crop, f = (24, 42), 3
    top, left = H - 24, (W - 42) // 2  # bottom crop, horizontally centred: 3, 1
    (seq,) = load_sequences("kitti", tmp_path, crop=crop, downscale=f)
    item = seq[0]
    assert item["image"].shape == (3, 8, 14) and item["sparse"].shape == (1, 8, 14)
    vs, us = np.nonzero(item["sparse"][0].numpy())
    assert len(us) == 1 and np.isclose(item["sparse"][0, vs[0], us[0]].item(), z, atol=1 / 256)
    p = item["K"].double().numpy() @ X
    # (u - left, v - top) = (31, 19) is the centre pixel of output block (10, 6) -> exact projection.
    np.testing.assert_allclose(p[:2] / p[2], [us[0], vs[0]], atol=1e-4)
    assert (us[0], vs[0]) == ((u - left) // f, (v - top) // f)
    # Depth downscale keeps the nearest measurement of the block, never an average.
    assert np.isclose(item["gt"][0, vs[0], us[0]].item(), 3.0, atol=1 / 256)
    assert set(np.round(item["gt"][0].numpy().ravel() * 256).astype(int)) <= {round(3.0 * 256), round(z * 256),
                                                                                20 * 256}
    # Image: block mean of the cropped full-resolution image.
    img = info["image"][(DRIVE, 5)][top:top + 24, left:left + 42].astype(np.float64) / 255.0
    block = img.reshape(8, 3, 14, 3, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(item["image"].numpy().transpose(1, 2, 0), block, atol=1e-5)


def test_kitti_downscale_must_divide(tmp_path):
    write_kitti_tree(tmp_path, drives={DRIVE: [5]}, size=(24, 40))
    (seq,) = load_sequences("kitti", tmp_path, downscale=3)
    with pytest.raises(ValueError, match="divisible by 3"):
        seq[0]


def test_kitti_8bit_depth_png_names_file(tmp_path):
    info = write_kitti_tree(tmp_path, drives={DRIVE: [5, 6]})
    bad = info["paths"][(DRIVE, 6)]["sparse"]
    import cv2
    cv2.imwrite(str(bad), np.full((24, 40), 17, dtype=np.uint8))
    (seq,) = load_sequences("kitti", tmp_path)
    seq[0]
    with pytest.raises(ValueError, match="8-bit") as err:
        seq[1]
    assert str(bad) in str(err.value)


def test_kitti_devkit_max_255_check_is_an_option(tmp_path):
    low = np.zeros((24, 40))
    low[3, 4] = 0.5  # 128 <= 255 stored
    info = write_kitti_tree(tmp_path, drives={DRIVE: [5]}, sparse_m={(DRIVE, 5): low})
    (seq,) = load_sequences("kitti", tmp_path)
    with pytest.raises(ValueError, match="255") as err:
        seq[0]
    assert str(info["paths"][(DRIVE, 5)]["sparse"]) in str(err.value)
    (seq,) = load_sequences("kitti", tmp_path, check_max_255=False)
    assert np.isclose(seq[0]["sparse"][0, 3, 4].item(), 0.5)


def test_kitti_missing_or_malformed_calibration_names_file_and_key(tmp_path):
    info = write_kitti_tree(tmp_path / "a", omit_keys=["P_rect_02"])
    with pytest.raises(ValueError, match="P_rect_02") as err:
        load_sequences("kitti", tmp_path / "a")
    assert str(info["calib"]) in str(err.value)
    info = write_kitti_tree(tmp_path / "b", calib_extra={"P_rect_02": "1 2 3"})
    with pytest.raises(ValueError, match="P_rect_02.*3 numbers") as err:
        load_sequences("kitti", tmp_path / "b")
    assert str(info["calib"]) in str(err.value)
    info = write_kitti_tree(tmp_path / "c", calib_extra={"P_rect_02": "700 0 300 0 0 700 nan 0 0 0 1 0"})
    with pytest.raises(ValueError, match="non-finite") as err:
        load_sequences("kitti", tmp_path / "c")
    assert str(info["calib"]) in str(err.value)
    info = write_kitti_tree(tmp_path / "d")
    info["calib"].unlink()
    with pytest.raises(FileNotFoundError, match="calib_cam_to_cam.txt"):
        load_sequences("kitti", tmp_path / "d")


def test_kitti_size_mismatch_names_both_files(tmp_path):
    info = write_kitti_tree(tmp_path, drives={DRIVE: [5]})
    gt_path = info["paths"][(DRIVE, 5)]["gt"]
    write_png16(gt_path, np.full((20, 40), 2560, dtype=np.uint16))
    (seq,) = load_sequences("kitti", tmp_path)
    with pytest.raises(ValueError, match="size mismatch") as err:
        seq[0]
    msg = str(err.value)
    assert str(gt_path) in msg and str(info["paths"][(DRIVE, 5)]["image"]) in msg
    assert "24x40" in msg and "20x40" in msg


def test_truncated_png_names_file(tmp_path):
    info = write_kitti_tree(tmp_path, drives={DRIVE: [5, 6]}, size=(48, 64))
    for key in ("image", "sparse"):
        path = info["paths"][(DRIVE, 6 if key == "image" else 5)][key]
        truncate_file(path, 0.6)
    (seq,) = load_sequences("kitti", tmp_path)
    for i, key in ((0, "sparse"), (1, "image")):
        with pytest.raises(ValueError, match="truncated|corrupt") as err:
            seq[i]
        assert str(info["paths"][(DRIVE, seq.frame_ids[i])][key]) in str(err.value)


def test_other_layout_given_as_kitti_says_what_was_expected(tmp_path):
    write_vkitti2_tree(tmp_path)
    with pytest.raises(ValueError) as err:
        load_sequences("kitti", tmp_path)
    msg = str(err.value)
    assert "data_depth_velodyne" in msg and "vkitti_2.0.3_rgb" in msg and "'vkitti2'" in msg
    with pytest.raises(ValueError, match="vkitti_2.0.3_rgb"):
        load_sequences("vkitti2", tmp_path / "vkitti_2.0.3_rgb")


def test_kitti_val_selection_cropped(tmp_path):
    info = write_kitti_selection(tmp_path)
    seqs = load_sequences("kitti", tmp_path, split="val_selection_cropped")
    d = "2011_09_26_drive_0002_sync"
    assert [s.name for s in seqs] == [f"{d}_part0", f"{d}_part1"]
    assert seqs[0].frame_ids == [5, 6, 7] and seqs[1].frame_ids == [20, 21]
    item = seqs[1][1]
    np.testing.assert_allclose(item["K"].numpy(), info["K"][(d, 21)], rtol=1e-6)
    np.testing.assert_allclose(item["sparse"][0].numpy(), info["sparse"][(d, 21)] / 256.0, rtol=1e-6)
    np.testing.assert_allclose(item["gt"][0].numpy(), info["gt"][(d, 21)] / 256.0, rtol=1e-6)


def test_resample_density_is_seeded_subset(tmp_path):
    write_kitti_tree(tmp_path, drives={DRIVE: [5, 6]}, size=(48, 64))
    (full,) = load_sequences("kitti", tmp_path)
    (a,) = load_sequences("kitti", tmp_path, resample_density=0.05)
    (b,) = load_sequences("kitti", tmp_path, resample_density=0.05)
    (c,) = load_sequences("kitti", tmp_path, resample_density=0.05, sparse_seed=1)
    s_full, s_a = full[0]["sparse"], a[0]["sparse"]
    assert torch.equal(s_a, b[0]["sparse"]) and not torch.equal(s_a, c[0]["sparse"])
    kept = s_a > 0
    assert torch.equal(s_a[kept], s_full[kept]) and 0 < int(kept.sum()) < int((s_full > 0).sum())
    assert not torch.equal(a[0]["sparse"] > 0, a[1]["sparse"] > 0)  # frames draw different patterns


# ----------------------------------------------------------------------------------------------- VKITTI2
def test_vkitti2_decodes_cm_sky_K_and_pose(tmp_path):
    info = write_vkitti2_tree(tmp_path, conditions=("clone", "fog", "rain"))
    seqs = load_sequences("vkitti2", tmp_path, conditions=["clone", "fog"])
    assert [s.name for s in seqs] == ["Scene01_clone", "Scene01_fog"]
    seq = seqs[0]
    assert seq.frame_ids == [0, 1, 2, 3]
    item = seq[2]
    raw = info["depth"][("Scene01", 2)]
    expect = np.where(raw == 65535, 0.0, raw / 100.0)
    np.testing.assert_allclose(item["gt"][0].numpy(), expect, rtol=1e-6)
    assert (raw == 65535).any() and float(item["gt"][0][torch.from_numpy(raw == 65535)].abs().sum()) == 0.0
    np.testing.assert_allclose(item["K"].numpy(), info["K"][("Scene01", "clone", 2)], rtol=1e-6)
    E = info["E"][("Scene01", "clone", 2)]
    np.testing.assert_allclose(item["pose"].double().numpy() @ E, np.eye(4), atol=1e-5)
    assert np.abs(item["image"].numpy().transpose(1, 2, 0) * 255 - info["image"][("Scene01", "clone", 2)]).mean() < 3


def test_vkitti2_binomial_sparse_is_shared_by_conditions(tmp_path):
    write_vkitti2_tree(tmp_path, frames=range(3), size=(40, 64))
    clone, fog = load_sequences("vkitti2", tmp_path, sparse_density=0.3)
    for i in range(3):
        a, b = clone[i], fog[i]
        assert torch.equal(a["sparse"], b["sparse"])  # one sparse pattern per scene and frame
        kept = a["sparse"] > 0
        assert torch.equal(a["sparse"][kept], a["gt"][kept])  # a subset of the valid ground truth
        n_valid = int((a["gt"] > 0).sum())
        assert 0.2 * n_valid < int(kept.sum()) < 0.4 * n_valid
    assert not torch.equal(clone[0]["sparse"] > 0, clone[1]["sparse"] > 0)
    (dense,) = load_sequences("vkitti2", tmp_path, conditions=["clone"], sparse_density=1.0)
    assert torch.equal(dense[0]["sparse"], dense[0]["gt"])
    with pytest.raises(ValueError, match="vkitti2 only"):
        load_sequences("kitti", tmp_path, sparse_density=0.05)


def test_vkitti2_scan_pattern_is_a_deterministic_subset_of_the_ground_truth(tmp_path):
    """``sparse_pattern="scan"``: the scanner's beams on the frame's depth (no random draw), a subset of the valid
    ground truth, the same for every condition, thinner than the binomial draw at the same density on a small
    image only by what the rings miss; another kind or pattern name is a clear error."""
    from metacomp_lite.method.sparsify import scan_sparsify

    write_vkitti2_tree(tmp_path, frames=range(3), size=(40, 64))
    clone, fog = load_sequences("vkitti2", tmp_path, sparse_density=0.05, sparse_pattern="scan")
    for i in range(3):
        a, b = clone[i], fog[i]
        assert torch.equal(a["sparse"], b["sparse"])
        kept = a["sparse"] > 0
        assert int(kept.sum()) > 0 and torch.equal(a["sparse"][kept], a["gt"][kept])
        expect = scan_sparsify(a["gt"][0].numpy(), a["K"].numpy(), target_density=0.05)
        np.testing.assert_array_equal(a["sparse"][0].numpy(), expect)
    again = load_sequences("vkitti2", tmp_path, conditions=["clone"], sparse_density=0.05, sparse_pattern="scan")
    assert torch.equal(again[0][1]["sparse"], clone[1]["sparse"])
    with pytest.raises(ValueError, match="sparse_pattern must be one of"):
        load_sequences("vkitti2", tmp_path, sparse_pattern="rings")
    with pytest.raises(ValueError, match="vkitti2 only"):
        load_sequences("kitti", tmp_path, sparse_pattern="scan")


def test_vkitti2_mix_pattern_draws_each_frame_from_one_of_the_two_patterns(tmp_path):
    """``sparse_pattern="mix"``: every frame's sparse map equals either the scan of its ground truth or the binomial
    draw of the same seed, both occur over the frames, and the choice repeats for the same seed."""
    write_vkitti2_tree(tmp_path, frames=range(8), size=(40, 64))
    kw = dict(conditions=["clone"], sparse_density=0.05)
    mix = load_sequences("vkitti2", tmp_path, sparse_pattern="mix", **kw)[0]
    scan = load_sequences("vkitti2", tmp_path, sparse_pattern="scan", **kw)[0]
    binom = load_sequences("vkitti2", tmp_path, **kw)[0]
    again = load_sequences("vkitti2", tmp_path, sparse_pattern="mix", **kw)[0]
    chosen = []
    for i in range(len(mix)):
        m = mix[i]["sparse"]
        is_scan, is_binom = torch.equal(m, scan[i]["sparse"]), torch.equal(m, binom[i]["sparse"])
        assert is_scan != is_binom, i
        chosen.append(is_scan)
        assert torch.equal(again[i]["sparse"], m)
    assert any(chosen) and not all(chosen)


def test_vkitti2_scan_thinned_is_a_random_share_of_a_denser_scan_and_scan_mix_picks_per_frame(tmp_path):
    """``"scan_thinned"``: every frame's points are a subset of the scan aimed at ``scan_density`` (same depths), about
    ``sparse_density`` of the pixels, on the same rings; ``"scan_mix"``: each frame is the 5 % scan or the thinned
    one, both occur, and a second read repeats every map (a smooth depth: the scanner needs surfaces, not noise)."""
    write_vkitti2_tree(tmp_path, frames=range(8), size=(40, 64),
                       depth_m={("Scene01", f): np.full((40, 64), 12.0 + f) for f in range(8)})
    kw = dict(conditions=["clone"], sparse_density=0.05)
    thin = load_sequences("vkitti2", tmp_path, sparse_pattern="scan_thinned", scan_density=0.3, **kw)[0]
    dense = load_sequences("vkitti2", tmp_path, sparse_pattern="scan", conditions=["clone"], sparse_density=0.3)[0]
    scan = load_sequences("vkitti2", tmp_path, sparse_pattern="scan", **kw)[0]
    mix = load_sequences("vkitti2", tmp_path, sparse_pattern="scan_mix", scan_density=0.3, **kw)[0]
    again = load_sequences("vkitti2", tmp_path, sparse_pattern="scan_mix", scan_density=0.3, **kw)[0]
    shares, chosen = [], []
    for i in range(len(thin)):
        t, d = thin[i]["sparse"], dense[i]["sparse"]
        assert (d[t > 0] == t[t > 0]).all() and (t > 0).sum() < (d > 0).sum()  # a strict subset, depths unchanged
        shares.append(float((t > 0).float().mean()))
        m = mix[i]["sparse"]
        is_scan, is_thin = torch.equal(m, scan[i]["sparse"]), torch.equal(m, t)
        assert is_scan != is_thin, i
        chosen.append(is_scan)
        assert torch.equal(again[i]["sparse"], m)
    assert abs(sum(shares) / len(shares) - 0.05) < 0.015
    assert any(chosen) and not all(chosen)
    with pytest.raises(ValueError, match="scan_density must lie in"):
        load_sequences("vkitti2", tmp_path, sparse_pattern="scan_thinned", scan_density=0.04, **kw)
    with pytest.raises(ValueError, match="vkitti2 only"):
        load_sequences("kitti", tmp_path, sparse_pattern="scan_mix")


def test_vkitti2_gap_text_errors_and_truncated_jpeg(tmp_path):
    info = write_vkitti2_tree(tmp_path, conditions=("clone",), frames=[0, 1, 2, 4, 5])
    seqs = load_sequences("vkitti2", tmp_path)
    assert [s.name for s in seqs] == ["Scene01_clone_part0", "Scene01_clone_part1"]
    assert [s.frame_ids for s in seqs] == [[0, 1, 2], [4, 5]]
    jpg = tmp_path / "vkitti_2.0.3_rgb/Scene01/clone/frames/rgb/Camera_0/rgb_00001.jpg"
    truncate_file(jpg, 0.7)
    with pytest.raises(ValueError, match="JPEG") as err:
        seqs[0][1]
    assert str(jpg) in str(err.value)
    extr = tmp_path / "vkitti_2.0.3_textgt/Scene01/clone/extrinsic.txt"
    lines = extr.read_text().splitlines()
    extr.write_text("\n".join(ln for ln in lines if not ln.startswith("4 0 ")) + "\n")
    with pytest.raises(ValueError, match="frame 4 cameraID 0") as err:
        load_sequences("vkitti2", tmp_path)
    assert str(extr) in str(err.value)
    extr.write_text("\n".join(lines[:2] + ["1 0 1 2 3"]) + "\n")
    with pytest.raises(ValueError, match="line 3 has 5 columns"):
        load_sequences("vkitti2", tmp_path)


# -------------------------------------------------------------------------------------------------- VOID
def test_void_decodes_validity_K_pose_and_splits(tmp_path):
    info = write_void_tree(tmp_path, shuffle_lists=True)
    train = load_sequences("void", tmp_path)  # default split: train
    assert [s.name for s in train] == ["room_a", "room_b"]
    test = load_sequences("void", tmp_path / "void_1500", split="test")
    assert [s.name for s in test] == ["yard"] and len(test[0]) == 4
    seq = train[0]
    assert seq.frame_ids == [0, 1, 2, 3, 4]
    assert seq.meta["timestamps"] == sorted(seq.meta["timestamps"])  # temporal order from shuffled lists
    for i in range(len(seq)):
        item = seq[i]
        raw, val = info["sparse"][("room_a", i)], info["validity"][("room_a", i)]
        assert ((raw > 0) & (val == 0)).any()  # the fixture leaves points outside the validity map
        np.testing.assert_allclose(item["sparse"][0].numpy(), np.where(val > 0, raw / 256.0, 0.0), rtol=1e-6)
        np.testing.assert_allclose(item["gt"][0].numpy(), info["gt"][("room_a", i)] / 256.0, rtol=1e-6)
        np.testing.assert_allclose(item["K"].numpy(), info["K"]["room_a"], rtol=1e-6)
        np.testing.assert_allclose(item["pose"].numpy(), info["pose"][("room_a", i)], atol=1e-6)


def test_void_time_gap_splits_and_bad_files(tmp_path):
    info = write_void_tree(tmp_path, sequences={"room_a": ("train", 7)}, drop={"room_a": [3]})
    seqs = load_sequences("void", tmp_path)
    assert [s.name for s in seqs] == ["room_a_part0", "room_a_part1"]
    assert [len(s) for s in seqs] == [3, 3]
    k_path = info["void_dir"] / "data" / "room_a" / "K.txt"
    k_path.write_text("40 0 15.5\n0 nan 11.5\n0 0 1\n")
    with pytest.raises(ValueError, match="non-finite") as err:
        load_sequences("void", tmp_path)
    assert str(k_path) in str(err.value)
    lst = info["void_dir"] / "train_ground_truth.txt"
    lst.write_text("\n".join(lst.read_text().splitlines()[:-1]) + "\n")
    with pytest.raises(ValueError, match="parallel"):
        load_sequences("void", tmp_path)


# ---------------------------------------------------------------------------------------------- triplets
def test_triplets_are_consecutive_and_pairs_select_frames(tmp_path):
    write_kitti_tree(tmp_path, drives={DRIVE: [5, 6, 7, 8, 10, 11, 12]})
    seqs = load_sequences("kitti", tmp_path)
    ds = TripletDataset(seqs)
    assert len(ds) == 2 + 1  # frames 6, 7 of part0 and 11 of part1; never across the gap
    assert [ds[i]["frame"] for i in range(len(ds))] == [6, 7, 11]
    by_frame = {s.frame_ids[i]: s[i] for s in seqs for i in range(len(s))}
    for i in range(len(ds)):
        it = ds[i]
        t = it["frame"]
        assert torch.equal(it["image_prev"], by_frame[t - 1]["image"])
        assert torch.equal(it["image"], by_frame[t]["image"]) and torch.equal(it["image_next"],
                                                                            by_frame[t + 1]["image"])
        assert torch.equal(it["sparse_next"], by_frame[t + 1]["sparse"]) and torch.equal(it["gt"],
                                                                                       by_frame[t]["gt"])
    batch = next(iter(DataLoader(ds, batch_size=3, shuffle=False)))
    assert batch["image"].shape == (3, 3, 24, 40) and batch["K"].shape == (3, 3, 3)
    assert batch["frame"].tolist() == [6, 7, 11] and batch["video"][2] == f"{DRIVE}_part1"
    d0, d1 = pair_t(batch), pair_t1(batch)
    assert set(d0) == set(d1) == {"image_prev", "image", "sparse", "gt", "K"}
    assert d0["image_prev"] is batch["image_prev"] and d0["image"] is batch["image"]
    assert d0["sparse"] is batch["sparse"] and d0["gt"] is batch["gt"]
    assert d1["image_prev"] is batch["image"] and d1["image"] is batch["image_next"]
    assert d1["sparse"] is batch["sparse_next"] and d1["gt"] is batch["gt_next"] and d1["K"] is batch["K"]
    assert [ds2["frame"] for ds2 in TripletDataset(seqs, stride=2)] == []  # no run of 5 consecutive frames
    assert [TripletDataset(seqs[:1], stride=1)[i]["frame"] for i in range(2)] == [6, 7]


def test_triplet_rejects_changing_K():
    class Fake:
        name = "fake"

        def __len__(self):
            return 3

        def __getitem__(self, i):
            K = torch.eye(3)
            K[0, 0] = 10.0 + (i == 2)
            z = torch.zeros(1, 2, 2)
            return {"image": torch.zeros(3, 2, 2), "sparse": z, "gt": z, "K": K, "video": "fake", "frame": i}

    with pytest.raises(ValueError, match="share one K"):
        TripletDataset([Fake()])[0]
