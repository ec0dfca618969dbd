"""Robustness: bad inputs, interrupted runs, safe checkpoints, determinism.

One section per row of the robustness matrix (docs/troubleshooting.md lists the errors). Rows already covered
elsewhere are cited, not repeated:

* truncated PNG / JPEG: tests/test_data_readers.py::test_truncated_png_names_file,
  ::test_vkitti2_gap_text_errors_and_truncated_jpeg
* 8-bit KITTI depth PNG, the devkit max <= 255 rule: test_data_readers.py::test_kitti_8bit_depth_png_names_file,
  ::test_kitti_devkit_max_255_check_is_an_option
* KITTI depth/image size mismatch: test_data_readers.py::test_kitti_size_mismatch_names_both_files
* gaps in the numbering (KITTI, VKITTI2, VOID time gaps), triplets never across a gap:
  test_data_readers.py::test_kitti_gap_splits_drive_and_filters, ::test_vkitti2_gap_text_errors_and_truncated_jpeg,
  ::test_void_time_gap_splits_and_bad_files, ::test_triplets_are_consecutive_and_pairs_select_frames
* missing / malformed / NaN KITTI calibration key, NaN in VOID K.txt:
  test_data_readers.py::test_kitti_missing_or_malformed_calibration_names_file_and_key,
  ::test_void_time_gap_splits_and_bad_files
* a VKITTI2 root given as KITTI: test_data_readers.py::test_other_layout_given_as_kitti_says_what_was_expected
* NaN sparse depth during online adaptation: tests/test_online.py::test_non_finite_loss_skips_the_update_and_is_counted
* kill -9 during training, then resume, bit-identical:
  tests/test_train.py::test_kill_9_during_training_then_resume_is_bit_identical
  (and ::test_resume_after_interruption_is_bit_identical)
* pickle / foreign / garbage weights refused: tests/test_train.py::test_pickle_and_foreign_checkpoints_are_refused
* a failing notebook names itself and its cell:
  tests/test_notebooks.py::test_a_failing_notebook_names_itself_and_its_cell
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch

from metacomp_lite.method import atomic, checkpoint, online
from metacomp_lite.method import train as train_mod
from metacomp_lite.method.data import BadFileError, TripletDataset, load_sequences
from metacomp_lite.method.losses import loss_c, loss_f, loss_fc
from metacomp_lite.method.meta import bml_step, dml_step
from metacomp_lite.method.model import build_model
from metacomp_lite.method.online import adapt_online

from fixtures import ListSequence
from conftest import TINY_MODEL

try:
    from fixtures import (truncate_file, write_kitti_selection, write_kitti_tree, write_png16, write_vkitti2_tree,
                          write_void_tree)
except ImportError:  # tests/ collected as a package
    from tests.fixtures import (truncate_file, write_kitti_selection, write_kitti_tree, write_png16, write_vkitti2_tree,
                                write_void_tree)

REPO = Path(__file__).resolve().parents[1]
DRIVE = "2011_09_26_drive_0001_sync"
LR = 1e-3


# =============================================================================================== bad image files
def _corrupt_idat(path: Path) -> None:
    """Flip bytes inside the first IDAT chunk of a PNG: the file keeps its size and its IEND chunk."""
    data = bytearray(path.read_bytes())
    i = data.find(b"IDAT")
    for k in range(i + 8, min(i + 40, len(data) - 12)):
        data[k] ^= 0xFF
    path.write_bytes(bytes(data))


def _eight_bit(path: Path) -> None:
    cv2.imwrite(str(path), np.full((24, 40), 200, dtype=np.uint8))


def _wrong_size(path: Path) -> None:
    write_png16(path, np.full((20, 40), 2560, dtype=np.uint16))


def _empty(path: Path) -> None:
    path.write_bytes(b"")


# (what is broken, which file of frame 8, how, a regex the error must match)
BAD_FRAMES = [
    ("truncated image", "image", lambda p: truncate_file(p, 0.5), r"truncated|corrupt"),
    ("corrupt image data", "image", _corrupt_idat, r"corrupt"),
    ("empty sparse file", "sparse", _empty, r"empty file"),
    ("8-bit sparse PNG", "sparse", _eight_bit, r"8-bit"),
    ("gt of another size", "gt", _wrong_size, r"size mismatch.*24x40.*20x40"),
]


@pytest.mark.parametrize("what,key,breaker,pattern", BAD_FRAMES, ids=[b[0] for b in BAD_FRAMES])
def test_bad_frame_error_names_the_file_and_skip_splits_like_a_gap(tmp_path, what, key, breaker, pattern):
    info = write_kitti_tree(tmp_path, drives={DRIVE: range(5, 12)})
    bad_path = info["paths"][(DRIVE, 8)][key]
    breaker(bad_path)
    # default on_bad_frame="error": lazy reading; frame 8 raises when read, naming its file; the others read.
    (seq,) = load_sequences("kitti", tmp_path)
    assert seq.frame_ids == list(range(5, 12)) and seq.skipped == []
    seq[2]
    with pytest.raises(BadFileError, match=pattern) as err:
        seq[3]
    assert str(bad_path) in str(err.value) and isinstance(err.value, ValueError)
    # on_bad_frame="skip": frame 8 is dropped, counted once, and splits the drive like a gap in the numbering.
    with pytest.warns(RuntimeWarning, match=r"skipped 1 of 7 frame"):
        seqs = load_sequences("kitti", tmp_path, on_bad_frame="skip")
    assert [s.name for s in seqs] == [f"{DRIVE}_part0", f"{DRIVE}_part1"]
    assert [s.frame_ids for s in seqs] == [[5, 6, 7], [9, 10, 11]]
    assert sum(len(s.skipped) for s in seqs) == 1
    (frame, message), = seqs[0].skipped
    assert frame == 8 and str(bad_path) in message and re.search(pattern, message)
    # every kept frame reads, and no triplet spans the dropped frame
    ds = TripletDataset(seqs)
    assert [ds[i]["frame"] for i in range(len(ds))] == [6, 10]


def test_skip_never_hides_a_configuration_error(tmp_path):
    write_kitti_tree(tmp_path, drives={DRIVE: range(5, 8)})
    with pytest.raises(ValueError, match="larger than the image"):  # same for every frame: not a bad frame
        load_sequences("kitti", tmp_path, crop=(100, 100), on_bad_frame="skip")
    with pytest.raises(ValueError, match="on_bad_frame"):
        load_sequences("kitti", tmp_path, on_bad_frame="ignore")


def test_skip_drops_missing_frames_and_bad_poses_in_every_reader(tmp_path):
    # KITTI: a sparse frame without its image. Error mode names both files; skip mode splits.
    info = write_kitti_tree(tmp_path / "k", drives={DRIVE: range(5, 10)})
    img = info["paths"][(DRIVE, 6)]["image"]
    img.unlink()
    with pytest.raises(FileNotFoundError) as err:
        load_sequences("kitti", tmp_path / "k")
    assert str(img) in str(err.value) and str(info["paths"][(DRIVE, 6)]["sparse"]) in str(err.value)
    with pytest.warns(RuntimeWarning, match="skipped 1 of 5"):
        seqs = load_sequences("kitti", tmp_path / "k", on_bad_frame="skip")
    assert [s.frame_ids for s in seqs] == [[5], [7, 8, 9]] and seqs[0].skipped[0][0] == 6
    # VKITTI2: an rgb frame without its depth map.
    write_vkitti2_tree(tmp_path / "v", conditions=("clone",), frames=range(5))
    depth = tmp_path / "v/vkitti_2.0.3_depth/Scene01/clone/frames/depth/Camera_0/depth_00002.png"
    depth.unlink()
    with pytest.raises(FileNotFoundError, match="depth_00002.png"):
        load_sequences("vkitti2", tmp_path / "v")
    with pytest.warns(RuntimeWarning):
        seqs = load_sequences("vkitti2", tmp_path / "v", on_bad_frame="skip")
    assert [s.frame_ids for s in seqs] == [[0, 1], [3, 4]]
    # VOID: a pose file holding NaN (read lazily in error mode; dropped in skip mode). Frame ids stay the
    # positions in time order, so the dropped frame shows as a missing id.
    vinfo = write_void_tree(tmp_path / "o", sequences={"room": ("train", 6)})
    pose = vinfo["void_dir"] / "data" / "room" / "absolute_pose" / f"{vinfo['times'][('room', 3)]:.4f}.txt"
    pose.write_text("1 0 0 nan\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    (seq,) = load_sequences("void", tmp_path / "o")
    with pytest.raises(BadFileError, match="non-finite") as err:
        seq[3]
    assert str(pose) in str(err.value)
    with pytest.warns(RuntimeWarning):
        seqs = load_sequences("void", tmp_path / "o", on_bad_frame="skip")
    assert [s.frame_ids for s in seqs] == [[0, 1, 2], [4, 5]]
    assert [len(s.skipped) for s in seqs] == [1, 0]


# ============================================================================ 8-bit and wrong-size depth, all readers
def test_8bit_or_multichannel_depth_is_an_error_in_every_reader(tmp_path):
    write_vkitti2_tree(tmp_path / "v", conditions=("clone",), frames=range(2))
    depth = tmp_path / "v/vkitti_2.0.3_depth/Scene01/clone/frames/depth/Camera_0/depth_00001.png"
    cv2.imwrite(str(depth), np.full((24, 40), 99, dtype=np.uint8))
    (seq,) = load_sequences("vkitti2", tmp_path / "v")
    with pytest.raises(BadFileError, match="8-bit.*16-bit") as err:
        seq[1]
    assert str(depth) in str(err.value)
    info = write_void_tree(tmp_path / "o", sequences={"room": ("train", 3)})
    ts = f"{info['times'][('room', 1)]:.4f}"
    validity = info["void_dir"] / "data" / "room" / "validity_map" / f"{ts}.png"
    cv2.imwrite(str(validity), np.zeros((24, 32, 3), dtype=np.uint16))  # 16-bit, but three channels
    (seq,) = load_sequences("void", tmp_path / "o")
    with pytest.raises(BadFileError, match="validity map PNG has 3 channels") as err:
        seq[1]
    assert str(validity) in str(err.value)


def test_size_mismatch_names_both_files_and_sizes_in_vkitti2_and_void(tmp_path):
    write_vkitti2_tree(tmp_path / "v", conditions=("clone",), frames=range(2))
    depth = tmp_path / "v/vkitti_2.0.3_depth/Scene01/clone/frames/depth/Camera_0/depth_00000.png"
    write_png16(depth, np.full((24, 38), 1000, dtype=np.uint16))
    (seq,) = load_sequences("vkitti2", tmp_path / "v")
    with pytest.raises(BadFileError, match="size mismatch") as err:
        seq[0]
    msg = str(err.value)
    assert str(depth) in msg and "rgb_00000.jpg" in msg and "24x40" in msg and "24x38" in msg
    info = write_void_tree(tmp_path / "o", sequences={"room": ("train", 3)})
    ts = f"{info['times'][('room', 0)]:.4f}"
    validity = info["void_dir"] / "data" / "room" / "validity_map" / f"{ts}.png"
    write_png16(validity, np.full((12, 32), 256, dtype=np.uint16))
    (seq,) = load_sequences("void", tmp_path / "o")
    with pytest.raises(BadFileError, match="24x32.*12x32") as err:
        seq[0]
    assert str(validity) in str(err.value) and "sparse_depth" in str(err.value)


# ================================================================================================ zero sparse points
def test_an_all_zero_kitti_depth_map_reads_as_no_measurement(tmp_path):
    """The devkit's max <= 255 check rejects 8-bit maps; a map with no point at all is not evidence of 8 bits."""
    info = write_kitti_tree(tmp_path, drives={DRIVE: [5, 6]}, sparse_m={(DRIVE, 6): np.zeros((24, 40))})
    (seq,) = load_sequences("kitti", tmp_path)
    item = seq[1]
    assert float(item["sparse"].abs().sum()) == 0.0
    np.testing.assert_allclose(item["gt"][0].numpy(), info["gt"][(DRIVE, 6)] / 256.0, rtol=1e-6)


def _video(n: int, *, h: int = 24, w: int = 40, seed: int = 0, sparse: bool = True) -> list[dict]:
    """``n`` in-memory frames: smooth images in [0, 1], a tilted-plane depth of 5-20 m, 5 % sparse samples."""
    g = torch.Generator().manual_seed(seed)
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    K = torch.tensor([[30.0, 0.0, (w - 1) / 2], [0.0, 30.0, (h - 1) / 2], [0.0, 0.0, 1.0]])
    frames = []
    for i in range(n):
        img = torch.nn.functional.interpolate(torch.rand(1, 3, 4, 6, generator=g), size=(h, w), mode="bilinear",
                                              align_corners=False)[0].clamp(0, 1)
        gt = (5.0 + 15.0 * (v / h) + 0.05 * u + 0.1 * i)[None]
        keep = (torch.rand(1, h, w, generator=g) < 0.05).float() if sparse else torch.zeros(1, h, w)
        frames.append({"image": img, "sparse": gt * keep, "gt": gt, "K": K, "video": "mem", "frame": i})
    return frames




@pytest.fixture(scope="module")
def tiny_model():
    torch.manual_seed(0)
    return build_model(**TINY_MODEL, use_coarse=True).eval()


def _batch(frames: list[dict], i: int) -> dict:
    """D_t of frame i (B=1)."""
    return {"image_prev": frames[i - 1]["image"][None], "image": frames[i]["image"][None],
            "sparse": frames[i]["sparse"][None], "K": frames[i]["K"][None]}


def test_zero_sparse_points_run_through_the_model_and_every_loss_without_nan(tiny_model):
    model = build_model(**TINY_MODEL, use_coarse=True)
    model.load_state_dict(tiny_model.state_dict())
    model.train()
    empty = _video(2, sparse=False, seed=1)
    D = _batch(empty, 1)
    assert float(D["sparse"].abs().sum()) == 0.0
    out = model(D)
    # CoarseNet without any point: zero confidence everywhere and one constant depth (nconv7's bias)
    assert torch.equal(out["confidence"], torch.zeros_like(out["confidence"]))
    assert torch.allclose(out["coarse"], out["coarse"].flatten()[0].expand_as(out["coarse"]))
    assert all(torch.isfinite(out[k]).all() for k in ("depth", "coarse", "T_t_to_s"))
    for name, fn in (("loss_f", loss_f), ("loss_c", loss_c), ("loss_fc", loss_fc)):
        model.zero_grad(set_to_none=True)
        total, terms = fn(model(D), D, return_terms=True)
        for key in ("sd", "csd"):
            if key in terms:
                assert float(terms[key]) == 0.0, (name, key)  # no sparse pixel: the term is exactly 0
        assert math.isfinite(float(total.detach())) and float(total.detach()) > 0, name  # photometric term acts
        total.backward()
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        assert grads and all(torch.isfinite(g).all() for g in grads), name
    # in a batch, the empty item contributes 0 to L_sd while the other item keeps its own value
    full = _video(2, seed=2)
    B = {k: torch.cat([D[k], _batch(full, 1)[k]]) for k in D}
    _, terms = loss_f(model(B), B, reduction="none", return_terms=True)
    assert float(terms["sd"][0]) == 0.0 and float(terms["sd"][1]) > 0.0


def test_zero_sparse_points_meta_steps_stay_finite(tiny_model):
    frames = _video(3, sparse=False, seed=3)
    batch = {"image_prev": frames[0]["image"][None], "image": frames[1]["image"][None],
             "image_next": frames[2]["image"][None], "sparse": frames[1]["sparse"][None],
             "sparse_next": frames[2]["sparse"][None], "gt": frames[1]["gt"][None], "gt_next": frames[2]["gt"][None],
             "K": frames[1]["K"][None]}
    for step in (bml_step, dml_step):
        model = build_model(**TINY_MODEL, use_coarse=True)
        model.load_state_dict(tiny_model.state_dict())
        before = {k: v.detach().clone() for k, v in model.named_parameters()}
        info = step(model, torch.optim.Adam(model.parameters(), lr=LR), batch, alpha=1e-4)
        assert math.isfinite(info["loss"]), step.__name__
        assert all(torch.isfinite(p).all() for p in model.parameters()), step.__name__
        assert any(not torch.equal(before[k], p) for k, p in model.named_parameters()), step.__name__


@pytest.mark.parametrize("mode", ["none", "lf", "bml", "dml"])
def test_zero_sparse_points_adapt_online_in_every_mode(tiny_model, mode):
    seq = ListSequence("empty", _video(3, sparse=False, seed=4))
    rows, _ = adapt_online(tiny_model, seq, mode, LR, device="cpu")
    assert all(math.isfinite(r[m]) for r in rows for m in ("mae", "rmse", "imae", "irmse"))
    assert [r["skipped"] for r in rows] == [0, 0, 0]  # every update accepted: loss and gradients finite
    if mode != "none":
        assert all(math.isfinite(r["loss"]) for r in rows[1:])
        base, _ = adapt_online(tiny_model, seq, "none", LR, device="cpu")
        assert rows[2]["rmse"] != base[2]["rmse"]  # frame 2 is scored after a real update on frame 1


# ===================================================================================== NaN / inf: text files
@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_numbers_in_text_files_are_rejected_naming_the_file(tmp_path, bad):
    # VKITTI2 intrinsic.txt and extrinsic.txt: rejected when the root is opened, naming the file and the line.
    write_vkitti2_tree(tmp_path / "v", conditions=("clone",), frames=range(2))
    for name, col in (("intrinsic.txt", 2), ("extrinsic.txt", 5)):
        path = tmp_path / "v/vkitti_2.0.3_textgt/Scene01/clone" / name
        good = path.read_text()
        lines = good.splitlines()
        parts = lines[2].split()
        parts[col] = bad
        lines[2] = " ".join(parts)
        path.write_text("\n".join(lines) + "\n")
        with pytest.raises(BadFileError, match=r"line 3.*non-finite") as err:
            load_sequences("vkitti2", tmp_path / "v")
        assert str(path) in str(err.value)
        path.write_text(good)
    # VOID K.txt (NaN case: test_data_readers.py) and a pose file (read with its frame).
    info = write_void_tree(tmp_path / "o", sequences={"room": ("train", 3)})
    k_path = info["void_dir"] / "data" / "room" / "K.txt"
    k_path.write_text(f"40 0 15.5\n0 41 11.5\n0 0 {bad}\n")
    with pytest.raises(BadFileError, match="non-finite") as err:
        load_sequences("void", tmp_path / "o")
    assert str(k_path) in str(err.value)
    np.savetxt(k_path, info["K"]["room"])
    pose = info["void_dir"] / "data" / "room" / "absolute_pose" / f"{info['times'][('room', 2)]:.4f}.txt"
    pose.write_text(f"1 0 0 0\n0 1 0 {bad}\n0 0 1 0\n0 0 0 1\n")
    (seq,) = load_sequences("void", tmp_path / "o")
    with pytest.raises(BadFileError, match="pose contain 1 non-finite") as err:
        seq[2]
    assert str(pose) in str(err.value)
    # KITTI val_selection_cropped: one 9-number intrinsics file per frame.
    write_kitti_selection(tmp_path / "s", frames={"2011_09_26_drive_0002_sync": [5, 6, 7]})
    intr = next((tmp_path / "s/depth_selection/val_selection_cropped/intrinsics").glob("*0000000006*.txt"))
    intr.write_text(f"20 0 15.5 0 21 7.5 0 0 {bad}")
    with pytest.raises(BadFileError, match="intrinsics contain 1 non-finite") as err:
        load_sequences("kitti", tmp_path / "s", split="val_selection_cropped")
    assert str(intr) in str(err.value)


# ============================================================================ NaN / inf: in-memory tensors at run time
def test_nan_image_in_memory_skips_both_updates_that_use_it(tiny_model):
    """A NaN image gives a non-finite loss (never a finite wrong one); D_t and D_{t+1} both hold I_t."""
    frames = _video(5, seed=5)
    frames[1] = {**frames[1], "image": torch.full_like(frames[1]["image"], float("nan"))}
    seq = ListSequence("nan_image", frames)
    D = _batch(frames, 1)
    with torch.no_grad():
        assert not math.isfinite(float(loss_f(tiny_model(D), D)))
    rows, _ = adapt_online(tiny_model, seq, "lf", LR, device="cpu")
    assert [r["skipped"] for r in rows] == [0, 1, 1, 0, 0]
    base, _ = adapt_online(tiny_model, seq, "none", LR, device="cpu")
    assert rows[3]["rmse"] == base[3]["rmse"]  # the two refused updates left the weights untouched
    assert rows[4]["rmse"] != base[4]["rmse"]  # frame 3's update went through


def test_inf_sparse_depth_skips_the_update_and_is_counted(tiny_model):
    frames = _video(4, seed=6)
    sp = frames[1]["sparse"].clone()
    sp[sp > 0] = float("inf")
    frames[1] = {**frames[1], "sparse": sp}
    seq = ListSequence("inf_sparse", frames)
    rows, _ = adapt_online(tiny_model, seq, "lf", LR, device="cpu")
    assert [r["skipped"] for r in rows] == [0, 1, 0, 0]
    base, _ = adapt_online(tiny_model, seq, "none", LR, device="cpu")
    assert rows[2]["rmse"] == base[2]["rmse"]
    assert all(math.isfinite(r["rmse"]) for r in rows[2:])


@pytest.mark.parametrize("ratio", [10.0, None])
def test_exploding_loss_is_skipped_with_explode_ratio(tiny_model, monkeypatch, ratio):
    """A loss 100x the others is refused with explode_ratio=10 (and only then).

    Frames 4 and 5 are the same frame, so both are scored by the same weights exactly when frame 4's update was
    refused (scoring depends only on the current frame and the weights).
    """
    frames = _video(5, seed=7)
    frames.append(dict(frames[4]))
    calls = {"n": 0}
    real = online.loss_f

    def loss_f_x100_on_frame_4(out, D, **kw):
        calls["n"] += 1
        value = real(out, D, **kw)
        return value * 100.0 if calls["n"] == 4 else value  # adapted frames 1, 2, 3 come first

    monkeypatch.setattr(online, "loss_f", loss_f_x100_on_frame_4)
    res = online.evaluate(tiny_model, [ListSequence("explode", frames)], mode="lf", lr=LR, device="cpu",
                          explode_ratio=ratio)
    rows = res["frames"]
    losses = rows["loss"].tolist()
    assert losses[4] > 50 * np.median(losses[1:4])  # the injected loss really is ~100x the running median
    if ratio is None:
        assert rows["skipped"].tolist() == [0] * 6 and res["skipped"] == 0
        assert rows["rmse"][5] != rows["rmse"][4]
    else:
        assert rows["skipped"].tolist() == [0, 0, 0, 0, 1, 0] and res["skipped"] == 1
        assert rows["rmse"][5] == rows["rmse"][4]


def test_nan_during_training_stops_before_any_checkpoint_of_it_and_resumes(tmp_path, monkeypatch):
    """train() raises FloatingPointError at the first non-finite loss; the last checkpoint stays valid."""
    write_kitti_tree(tmp_path / "data", drives={DRIVE: range(5, 11)}, split="train")
    kw = dict(method="lf", data={"kind": "kitti", "root": str(tmp_path / "data"), "options": {"split": "train"}},
              model_config={**TINY_MODEL, "use_coarse": False}, steps=4, batch_size=2, lr=LR, seed=0,
              progress=False, ckpt_every=2, device="cpu")
    real = train_mod.load_training_data

    class Poisoned:
        def __init__(self, ds):
            self.ds, self.reads = ds, 0

        def __len__(self):
            return len(self.ds)

        def __getitem__(self, i):
            self.reads += 1
            item = self.ds[i]
            if self.reads > 4:  # steps 1-2 read 4 triplets; step 3 gets NaN images
                item = {**item, "image": torch.full_like(item["image"], float("nan"))}
            return item

    monkeypatch.setattr(train_mod, "load_training_data", lambda data: Poisoned(real(data)))
    run = tmp_path / "run"
    with pytest.raises(FloatingPointError, match="non-finite training loss at step 3") as err:
        train_mod.train(out_dir=run, **kw)
    assert str(run) in str(err.value)
    assert checkpoint.latest_checkpoint(run).name == "step-0000002"
    assert not (run / "final.json").exists() and not (run / "model.safetensors").exists()
    assert len(pd.read_csv(run / "losses.csv")) == 2
    model = build_model(**TINY_MODEL, use_coarse=False)
    state = checkpoint.load_checkpoint(checkpoint.latest_checkpoint(run), model=model, optimizer=None)
    assert state["step"] == 2 and all(torch.isfinite(p).all() for p in model.parameters())
    monkeypatch.setattr(train_mod, "load_training_data", real)  # the data fixed: the run resumes and finishes
    train_mod.train(out_dir=run, **kw)
    assert (run / "final.json").exists() and pd.read_csv(run / "losses.csv")["step"].tolist() == [1, 2, 3, 4]


# ============================================================================ missing / malformed calibration
def test_missing_or_malformed_intrinsics_name_the_file_and_key(tmp_path):
    info = write_kitti_tree(tmp_path / "a", calib_extra={"P_rect_02": "700 0 300 0 0 700 x 0 0 0 1 0"})
    with pytest.raises(BadFileError, match=r"'P_rect_02' is malformed") as err:
        load_sequences("kitti", tmp_path / "a")
    assert str(info["calib"]) in str(err.value)
    info = write_kitti_tree(tmp_path / "b", calib_extra={"P_rect_02": "-700 0 300 0 0 700 100 0 0 0 1 0"})
    with pytest.raises(BadFileError, match=r"'P_rect_02' does not hold a pinhole") as err:
        load_sequences("kitti", tmp_path / "b")
    assert str(info["calib"]) in str(err.value)
    # VOID K.txt: missing, wrong count, not numeric
    vinfo = write_void_tree(tmp_path / "o", sequences={"room": ("train", 3)})
    k_path = vinfo["void_dir"] / "data" / "room" / "K.txt"
    for text, pattern in (("40 0 15.5\n0 41 11.5\n0 0\n", "malformed|holds 8 numbers"),
                          ("40 0 15.5 0 41 11.5 0 0\n", "holds 8 numbers, expected 9"),
                          ("fx 0 15.5\n0 41 11.5\n0 0 1\n", "malformed")):
        k_path.write_text(text)
        with pytest.raises(BadFileError, match=pattern) as err:
            load_sequences("void", tmp_path / "o")
        assert str(k_path) in str(err.value)
    k_path.unlink()
    with pytest.raises(FileNotFoundError, match="intrinsics") as err:
        load_sequences("void", tmp_path / "o")
    assert str(k_path) in str(err.value)
    # VKITTI2 intrinsic.txt: missing file, no header, a missing row (the key 'frame f cameraID c')
    write_vkitti2_tree(tmp_path / "v", conditions=("clone",), frames=range(3))
    intr = tmp_path / "v/vkitti_2.0.3_textgt/Scene01/clone/intrinsic.txt"
    good = intr.read_text()
    intr.write_text("\n".join(good.splitlines()[1:]) + "\n")
    with pytest.raises(BadFileError, match="header line") as err:
        load_sequences("vkitti2", tmp_path / "v")
    assert str(intr) in str(err.value)
    intr.write_text("\n".join(ln for ln in good.splitlines() if not ln.startswith("2 0 ")) + "\n")
    with pytest.raises(BadFileError, match="no row for key 'frame 2 cameraID 0'") as err:
        load_sequences("vkitti2", tmp_path / "v")
    assert str(intr) in str(err.value)
    intr.unlink()
    with pytest.raises(FileNotFoundError) as err:
        load_sequences("vkitti2", tmp_path / "v")
    assert str(intr) in str(err.value)


# ============================================================================================ wrong folder layout
def _write(kind: str, root: Path) -> None:
    {"kitti": lambda: write_kitti_tree(root), "vkitti2": lambda: write_vkitti2_tree(root, frames=range(2)),
     "void": lambda: write_void_tree(root, sequences={"room": ("train", 3)})}[kind]()


EXPECTED_NAMES = {"kitti": "data_depth_velodyne", "vkitti2": "vkitti_2.0.3_rgb", "void": "void_<N>"}
FOUND_NAMES = {"kitti": "data_depth_velodyne/", "vkitti2": "vkitti_2.0.3_rgb/", "void": "void_1500/"}


@pytest.mark.parametrize("actual,asked", [("kitti", "void"), ("void", "kitti"), ("void", "vkitti2"),
                                          ("vkitti2", "void"), ("kitti", "vkitti2")])
def test_a_root_of_another_layout_says_what_was_expected_and_found(tmp_path, actual, asked):
    _write(actual, tmp_path)
    with pytest.raises(ValueError) as err:
        load_sequences(asked, tmp_path)
    msg = str(err.value)
    assert f"not a {asked!r} root" in msg and EXPECTED_NAMES[asked] in msg  # what was expected
    assert FOUND_NAMES[actual] in msg and f"looks like a {actual!r} root" in msg  # what was found


@pytest.mark.parametrize("kind", ["kitti", "vkitti2", "void"])
def test_an_empty_folder_a_file_or_nothing_is_reported_as_such(tmp_path, kind):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="empty folder") as err:
        load_sequences(kind, tmp_path / "empty")
    assert EXPECTED_NAMES[kind] in str(err.value)
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(ValueError, match="a file, not a folder"):
        load_sequences(kind, tmp_path / "file")
    with pytest.raises(FileNotFoundError, match="dataset root not found"):
        load_sequences(kind, tmp_path / "missing")


# =============================================================================================== interrupted writes
def _tiny_module():
    torch.manual_seed(0)
    m = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(m.parameters(), lr=0.1)
    m(torch.ones(1, 3)).sum().backward()
    opt.step()
    return m, opt


_CHILD = textwrap.dedent("""
    import os, signal, sys
    import torch
    from metacomp_lite.method import atomic, checkpoint
    run, where = sys.argv[1], sys.argv[2]
    torch.manual_seed(0)
    m = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(m.parameters(), lr=0.1)
    m(torch.ones(1, 3)).sum().backward()
    opt.step()
    checkpoint.save_checkpoint(run, step=1, model=m, optimizer=opt, state={"epoch": 0})
    m(torch.ones(1, 3)).sum().backward()
    opt.step()
    if where == "state.json":  # inside the temporary checkpoint folder, after the weights are written
        real_write = atomic.write_json
        def write_json(path, obj):
            if os.path.basename(path) == "state.json":
                os.kill(os.getpid(), signal.SIGKILL)
            real_write(path, obj)
        atomic.write_json = write_json
    else:  # the pointer: its temporary file is complete, the kill comes just before the rename
        real_replace = os.replace
        def replace(src, dst):
            if os.path.basename(dst) == "latest.json":
                os.kill(os.getpid(), signal.SIGKILL)
            real_replace(src, dst)
        os.replace = replace
    checkpoint.save_checkpoint(run, step=2, model=m, optimizer=opt, state={"epoch": 0})
""")


KILL_POINTS = ("state.json", "latest.json")


@pytest.fixture(scope="module")
def killed_runs(tmp_path_factory):
    """One child per kill point, started together (each pays the torch import once, in parallel)."""
    base = tmp_path_factory.mktemp("killed")
    procs = {w: subprocess.Popen([sys.executable, "-c", _CHILD, str(base / w), w], cwd=REPO,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for w in KILL_POINTS}
    out = {}
    for w, proc in procs.items():
        _, err = proc.communicate(timeout=300)
        out[w] = (base / w, proc.returncode, err)
    return out


@pytest.mark.parametrize("where", KILL_POINTS)
def test_kill_9_inside_save_checkpoint_leaves_the_previous_checkpoint_readable(killed_runs, where):
    run, returncode, stderr = killed_runs[where]
    assert returncode == -signal.SIGKILL, stderr
    ck = run / "checkpoints"
    strays = [p for p in ck.iterdir() if atomic.is_temp_name(p.name)]
    assert strays, "the kill should leave the writer's temporary behind"
    if where == "state.json":  # a half-filled temporary checkpoint folder: weights there, state.json not
        (tmp,) = strays
        assert tmp.name.startswith(".step-0000002.tmp-") and (tmp / "model.safetensors").exists()
        assert not (tmp / "state.json").exists() and not (ck / "step-0000002").exists()
    else:  # step 2 complete but unpublished; the pointer's temporary is whole, never renamed
        assert (ck / "step-0000002" / "state.json").exists()
        assert any(p.name.startswith(".latest.json.tmp-") for p in strays)
    assert atomic.read_json(ck / "latest.json") == {"step": 1, "dir": "step-0000001"}
    # the stray is ignored: the pointer still leads to step 1, which loads to exactly the weights of step 1
    folder = checkpoint.latest_checkpoint(run)
    assert folder.name == "step-0000001"
    expect, expect_opt = _tiny_module()
    model = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(model.parameters(), lr=0.1)
    assert checkpoint.load_checkpoint(folder, model=model, optimizer=opt)["step"] == 1
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), expect.state_dict().values()))
    assert torch.equal(opt.state_dict()["state"][0]["exp_avg"], expect_opt.state_dict()["state"][0]["exp_avg"])
    # ... and cleaned by the next checkpoint
    checkpoint.save_checkpoint(run, step=3, model=model, optimizer=opt, state={})
    assert not [p for p in ck.iterdir() if atomic.is_temp_name(p.name)]
    assert checkpoint.latest_checkpoint(run).name == "step-0000003"


@pytest.mark.parametrize("fail", ["os.replace", "os.fsync"])
def test_a_failing_rename_or_fsync_leaves_no_temporary_and_the_old_checkpoint(tmp_path, monkeypatch, fail):
    m, opt = _tiny_module()
    checkpoint.save_checkpoint(tmp_path, step=1, model=m, optimizer=opt, state={})
    before = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    mod, fn = fail.split(".")
    real = getattr(os, fn)

    def broken(*args):
        if fn == "fsync" or os.path.basename(args[1]) == "latest.json":
            raise OSError(28, "No space left on device")
        return real(*args)

    monkeypatch.setattr(os, fn, broken)
    with pytest.raises(OSError, match="No space left"):
        checkpoint.save_checkpoint(tmp_path, step=2, model=m, optimizer=opt, state={})
    monkeypatch.undo()
    after = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert not [n for n in after if atomic.is_temp_name(n)]
    if fail == "os.fsync":  # the very first file write failed: nothing changed
        assert after == before
    assert checkpoint.latest_checkpoint(tmp_path).name == "step-0000001"
    assert checkpoint.load_checkpoint(tmp_path / "checkpoints" / "step-0000001", model=m, optimizer=opt)["step"] == 1


def test_a_rerun_of_the_same_step_swaps_the_folder_and_a_missing_pointer_target_falls_back(tmp_path, monkeypatch):
    m, opt = _tiny_module()
    checkpoint.save_checkpoint(tmp_path, step=1, model=m, optimizer=opt, state={"tag": "first"})
    checkpoint.save_checkpoint(tmp_path, step=2, model=m, optimizer=opt, state={"tag": "first"})
    real = os.rename

    def no_rename(src, dst):
        raise OSError("rename refused")

    monkeypatch.setattr(os, "rename", no_rename)  # the new step-2 cannot be put in place ...
    with pytest.raises(OSError):
        checkpoint.save_checkpoint(tmp_path, step=2, model=m, optimizer=opt, state={"tag": "second"})
    monkeypatch.setattr(os, "rename", real)
    ck = tmp_path / "checkpoints"
    assert atomic.read_json(ck / "step-0000002" / "state.json")["tag"] == "first"  # ... the old one is back
    assert not [p for p in ck.iterdir() if atomic.is_temp_name(p.name)]
    checkpoint.save_checkpoint(tmp_path, step=2, model=m, optimizer=opt, state={"tag": "second"})
    assert atomic.read_json(ck / "step-0000002" / "state.json")["tag"] == "second"
    # a pointer to a folder that is gone (deleted by hand): the newest complete checkpoint, with a warning
    shutil.rmtree(ck / "step-0000002")
    with pytest.warns(RuntimeWarning, match="step-0000002, which is missing"):
        assert checkpoint.latest_checkpoint(tmp_path).name == "step-0000001"
    atomic.write_json(ck / "latest.json", {"step": 9, "dir": "../../elsewhere"})
    with pytest.raises(ValueError, match="latest.json"):
        checkpoint.latest_checkpoint(tmp_path)


def test_kill_9_in_the_middle_of_a_result_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "summary.json"
    script = textwrap.dedent(f"""
        import os, signal
        from metacomp_lite.method import atomic
        atomic.write_json({str(target)!r}, {{"rmse": 1.0}})
        with atomic.atomic_path({str(target)!r}) as tmp:
            tmp.write_text('{{"rmse": 2.0, "vid')  # half of the new content
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert atomic.read_json(target) == {"rmse": 1.0}
    (stray,) = [p for p in tmp_path.iterdir() if p != target]
    assert atomic.is_temp_name(stray.name) and stray.read_text().startswith('{"rmse": 2.0')
    assert atomic.clean_stray_temps(tmp_path, min_age_s=3600) == []  # too young: maybe a live writer's
    assert atomic.clean_stray_temps(tmp_path) == [stray]
    assert sorted(tmp_path.iterdir()) == [target]


def test_a_failed_evaluation_write_keeps_every_previous_table_whole(tmp_path, monkeypatch):
    frames = pd.DataFrame({"video": ["a", "a"], "frame": [0, 1], "index": [0, 1], "mae": [1.0, 2.0],
                           "rmse": [1.5, 2.5], "imae": [0.1, 0.2], "irmse": [0.2, 0.3], "loss": [np.nan, 1.0],
                           "skipped": [0, 0], "seconds": [0.1, 0.1]})
    result = {"frames": frames, "videos": frames.groupby("video", as_index=False)[["rmse"]].mean(),
              "overall": {"rmse": 2.0}, "skipped": 0}
    online.write_evaluation(tmp_path, result, settings={"mode": "lf"})
    old = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real = os.replace

    def fail_on_summary(src, dst):
        if os.path.basename(dst) == "summary.json":
            raise OSError("disk full")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", fail_on_summary)
    result2 = {**result, "frames": frames.assign(rmse=[9.0, 9.0]), "overall": {"rmse": 9.0}}
    with pytest.raises(OSError):
        online.write_evaluation(tmp_path, result2, settings={"mode": "lf"})
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(old)  # no temporary left behind
    assert atomic.read_json(tmp_path / "summary.json") == json.loads(old["summary.json"])
    for name in ("frames.csv", "videos.csv", "curves.csv"):
        pd.read_csv(tmp_path / name)  # each file whole (old or new), never half-written


# =============================================================================== configs and checkpoints not ours
def test_configs_that_are_not_json_and_foreign_checkpoint_files_are_refused(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_bytes(b"\x80\x04\x95 pickled, not JSON")
    (run / "final.json").write_text("{}")
    with pytest.raises(ValueError, match=r"config.json: not valid JSON") as err:
        train_mod.train(method="lf", data={"kind": "kitti", "root": str(tmp_path)}, out_dir=run,
                        model_config=dict(TINY_MODEL), steps=1, progress=False)
    assert str(run / "config.json") in str(err.value)
    with pytest.raises(ValueError, match=r"config.json: not valid JSON"):
        train_mod.load_trained(run, device="cpu")
    # a checkpoint folder whose JSON parts are broken, or whose weights file is a pickle under a .safetensors name
    m, opt = _tiny_module()
    folder = checkpoint.save_checkpoint(tmp_path / "r2", step=1, model=m, optimizer=opt, state={})
    good = (folder / "optimizer.json").read_text()
    (folder / "optimizer.json").write_text(good[: len(good) // 2])
    with pytest.raises(ValueError, match="optimizer.json: not valid JSON"):
        checkpoint.load_checkpoint(folder, model=m, optimizer=opt)
    (folder / "optimizer.json").write_text(good)
    (folder / "state.json").write_text('{"step": 7}')
    with pytest.raises(ValueError, match="state.json: expected a JSON object with the step of step-0000001"):
        checkpoint.load_checkpoint(folder, model=m, optimizer=opt)
    (folder / "state.json").write_text('{"step": 1}')
    torch.save(m.state_dict(), folder / "model.safetensors")
    with pytest.raises(ValueError, match="not a safetensors file"):
        checkpoint.load_checkpoint(folder, model=m, optimizer=opt)
    with pytest.raises(ValueError, match="not a metacomp-lite model checkpoint"):  # right producer, wrong kind
        checkpoint.load_weights(folder / "optimizer.safetensors")


def test_no_unsafe_loader_anywhere_in_the_code():
    """Weights are safetensors, configs JSON; YAML, if ever read, only with yaml.safe_load. Nothing unpickles."""
    unsafe = re.compile(r"\bpickle\.loads?\(|\btorch\.load\(|allow_pickle\s*=\s*True|\byaml\.(?:load|unsafe_load|"
                        r"full_load|load_all)\(|yaml\.(?:Unsafe|Full)?Loader\b|\bdill\b|\bcloudpickle\b|"
                        r"\bjoblib\.load\(|pd\.read_pickle\(")
    hits = []
    for folder in ("metacomp_lite", "data_prep", "notebooks", "benchmarks", "paper_figures"):
        for path in sorted((REPO / folder).rglob("*.py")):
            for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if unsafe.search(line):
                    hits.append(f"{path.relative_to(REPO)}:{lineno}: {line.strip()}")
    assert not hits, "unsafe deserialisation:\n" + "\n".join(hits)


# ================================================================================================== determinism
def _pipeline(out: Path) -> tuple[pd.DataFrame, dict[str, torch.Tensor]]:
    """Smoke kitti data -> 2 steps of L_f training (TINY_MODEL) -> DML online evaluation on the val videos."""
    from data_prep.worlds import generate_all

    from metacomp_lite.study.profiles import get_profile

    generate_all(out / "data", {"kitti": get_profile("smoke")["data"]["kitti"]}, seed=0)
    run = train_mod.train(method="lf", data={"kind": "kitti", "root": str(out / "data" / "kitti"),
                                             "options": {"split": "train"}},
                          out_dir=out / "run", model_config={**TINY_MODEL, "use_coarse": True}, steps=2,
                          batch_size=2, lr=LR, seed=0, progress=False, ckpt_every=2, device="cpu")
    seqs = load_sequences("kitti", out / "data" / "kitti", split="val")
    res = online.evaluate(train_mod.load_trained(run, device="cpu"), seqs, mode="dml", lr=1e-4, max_frames=4,
                          device="cpu", out_dir=out / "eval")
    return res["frames"], checkpoint.load_weights(run / "model.safetensors")


def test_same_seed_same_profile_gives_identical_results_run_to_run(tmp_path):
    frames_a, weights_a = _pipeline(tmp_path / "a")
    frames_b, weights_b = _pipeline(tmp_path / "b")
    # the written data are byte-identical (the manifest holds timings, so it is left out) ...
    files_a = sorted(p.relative_to(tmp_path / "a" / "data") for p in (tmp_path / "a" / "data").rglob("*")
                     if p.is_file() and p.name != "manifest.json")
    files_b = sorted(p.relative_to(tmp_path / "b" / "data") for p in (tmp_path / "b" / "data").rglob("*")
                     if p.is_file() and p.name != "manifest.json")
    assert files_a == files_b and len(files_a) > 10
    for rel in files_a:
        assert (tmp_path / "a" / "data" / rel).read_bytes() == (tmp_path / "b" / "data" / rel).read_bytes(), rel
    # ... the weights bit-identical, and every per-frame number equal (only the timing column may differ)
    assert weights_a.keys() == weights_b.keys() and all(torch.equal(weights_a[k], weights_b[k]) for k in weights_a)
    assert len(frames_a) == 8 and frames_a["loss"].iloc[1:4].notna().all()
    pd.testing.assert_frame_equal(frames_a.drop(columns="seconds"), frames_b.drop(columns="seconds"),
                                  check_exact=True)
    on_disk = pd.read_csv(tmp_path / "b" / "eval" / "frames.csv")
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "a" / "eval" / "frames.csv").drop(columns="seconds"),
                                  on_disk.drop(columns="seconds"), check_exact=True)


# ====================================================================================== a failing notebook, end to end
def test_reproduce_with_a_failing_notebook_exits_non_zero_naming_it_and_keeps_the_traceback(tmp_path, capsys):
    from metacomp_lite import cli

    out = tmp_path / "out"
    code = cli.main(["reproduce", "--profile", "smoke", "--out", str(out), "--notebooks", "02_baseline_training",
                     "--device", "cpu", "--figures", str(tmp_path / "figures")])
    err = capsys.readouterr().err
    assert code != 0
    assert "02_baseline_training FAILED" in err and re.search(r"02_baseline_training failed in cell \d+", err)
    assert "dataset root not found" in err  # the notebook's own error, not just "something failed"
    executed = out / "notebooks" / "02_baseline_training.ipynb"
    assert str(executed) in err
    nb = json.loads(executed.read_text())
    errors = [o for c in nb["cells"] for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert len(errors) == 1 and errors[0]["ename"] == "FileNotFoundError"
    tb = re.sub(r"\x1b\[[0-9;]*m", "", "\n".join(errors[0]["traceback"]))  # IPython colours its tracebacks
    assert "dataset root not found" in tb and "load_sequences" in tb  # the full traceback, down to the reader
    summary = atomic.read_json(out / "reproduce.json")
    assert summary["failed"] == "02_baseline_training" and isinstance(summary["cell"], int)


def test_a_cell_timeout_is_reported_with_the_notebook_and_the_cell(tmp_path, monkeypatch):
    """Not an error inside a cell (papermill's usual path) but a timeout: still names the notebook and the cell."""
    import nbformat

    from metacomp_lite import reproduce as pipeline
    from metacomp_lite.study import run_specs

    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    params = nbformat.v4.new_code_cell("OUT_DIR = ''")
    params.metadata["tags"] = ["parameters"]
    nb.cells = [params, nbformat.v4.new_code_cell("x = 1"), nbformat.v4.new_code_cell("import time\ntime.sleep(60)"),
                nbformat.v4.new_code_cell("y = 2")]
    nbformat.write(nb, tmp_path / "99_sleeps.ipynb")
    monkeypatch.setattr(run_specs, "NOTEBOOK_DIR", tmp_path)
    with pytest.raises(pipeline.NotebookFailed, match=r"99_sleeps failed in cell \d+ .*import time.*Timeout") as err:
        pipeline.run_notebook("99_sleeps", out_dir=tmp_path / "out", parameters={}, timeout=3)
    executed = json.loads(err.value.executed.read_text())
    assert "time.sleep(60)" in "".join(executed["cells"][err.value.cell]["source"])
    assert err.value.notebook == "99_sleeps" and "Timeout" in err.value.error


def test_a_cut_off_loss_row_is_dropped_on_resume(tmp_path):
    write_kitti_tree(tmp_path / "data", drives={DRIVE: range(5, 11)}, split="train")
    kw = dict(method="lf", data={"kind": "kitti", "root": str(tmp_path / "data"), "options": {"split": "train"}},
              model_config={**TINY_MODEL, "use_coarse": False}, steps=4, batch_size=2, lr=LR, seed=0,
              progress=False, ckpt_every=2, device="cpu")
    run = train_mod.train(out_dir=tmp_path / "run", stop_after=3, **kw)  # rows 1-3 written, checkpoint at step 2
    with open(run / "losses.csv", "a") as fh:
        fh.write("1")  # the first byte of a later row, then the writer died
    train_mod.train(out_dir=run, **kw)
    assert pd.read_csv(run / "losses.csv")["step"].tolist() == [1, 2, 3, 4]


# ======================================================================= the command line's bad inputs
def _lf_kwargs(root: Path, **extra) -> dict:
    return {**dict(method="lf", data={"kind": "kitti", "root": str(root), "options": {"split": "train"}},
                   model_config={**TINY_MODEL, "use_coarse": False}, steps=4, batch_size=2, lr=LR, seed=0,
                   progress=False, ckpt_every=2, device="cpu"), **extra}


def _kitti_train(root: Path) -> Path:
    write_kitti_tree(root, drives={DRIVE: range(5, 11)}, split="train")
    return root


# (what is wrong with the data, how to make that root, the error)
BAD_TRAINING_DATA = [
    ("wrong kind", lambda p: write_vkitti2_tree(p, conditions=("clone",), frames=range(3)), r"not a 'kitti' root"),
    ("missing root", lambda p: None, r"dataset root not found"),
    ("empty folder", lambda p: p.mkdir(), r"empty folder"),
    ("no train split", lambda p: write_kitti_tree(p, drives={DRIVE: range(5, 9)}, split="val"),
     r"split 'train' not found"),
]


@pytest.mark.parametrize("what,make,pattern", BAD_TRAINING_DATA, ids=[b[0] for b in BAD_TRAINING_DATA])
def test_a_train_that_fails_on_its_data_leaves_no_config_and_the_corrected_call_runs(tmp_path, what, make, pattern):
    bad = tmp_path / "bad"
    make(bad)
    run = tmp_path / "run"
    with pytest.raises((ValueError, FileNotFoundError), match=pattern):
        train_mod.train(out_dir=run, **_lf_kwargs(bad))
    assert not (run / "config.json").exists() and not run.exists()
    train_mod.train(out_dir=run, **_lf_kwargs(_kitti_train(tmp_path / "good")))  # not "holds a different run"
    assert (run / "final.json").exists()


def test_the_same_root_spelled_otherwise_is_the_same_run_and_a_different_run_names_its_keys(tmp_path, monkeypatch):
    root = _kitti_train(tmp_path / "data")
    run = train_mod.train(out_dir=tmp_path / "run", stop_after=2, **_lf_kwargs(root))
    monkeypatch.chdir(tmp_path)
    for spelling in (f"{root}/", "data", "./data/", str(tmp_path / "x" / ".." / "data")):
        with warnings_as_errors():
            train_mod.train(out_dir=run, **{**_lf_kwargs(root), "data": {**_lf_kwargs(root)["data"],
                                                                         "root": spelling}})
        assert (run / "final.json").exists()
    kw = _lf_kwargs(root)
    kw = {**kw, "lr": 0.5, "data": {**kw["data"], "options": {"split": "train", "crop": (16, 32)}}}
    with pytest.raises(ValueError, match="holds a different run") as err:
        train_mod.train(out_dir=run, **kw)
    msg = str(err.value)
    assert "2 key(s)" in msg and "lr: 0.001 in config.json, 0.5 now" in msg
    assert "data.options.crop: (absent) in config.json, [16, 32] now" in msg and "data.root" not in msg


class warnings_as_errors:
    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("error")

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


def _truncate_weights(folder: Path) -> None:
    truncate_file(folder / "model.safetensors", 0.3)


def _garbage_state(folder: Path) -> None:
    (folder / "state.json").write_text('{"step": ')


def _pickled_weights(folder: Path) -> None:
    (folder / "model.safetensors").unlink()
    torch.save({"w": torch.zeros(1)}, folder / "model.pt")


# (how the newest checkpoint is broken, a regex its warning must match)
BROKEN_CHECKPOINTS = [
    ("truncated weights", _truncate_weights, r"not a safetensors file"),
    ("broken state.json", _garbage_state, r"state.json: not valid JSON"),
    ("weights replaced by a pickle", _pickled_weights, r"pickle checkpoint was found .* refused"),
]


@pytest.mark.parametrize("what,breaker,pattern", BROKEN_CHECKPOINTS, ids=[b[0] for b in BROKEN_CHECKPOINTS])
def test_a_broken_newest_checkpoint_falls_back_to_the_newest_intact_one_with_a_warning(tmp_path, what, breaker,
                                                                                       pattern):
    root = _kitti_train(tmp_path / "data")
    kw = _lf_kwargs(root, steps=6)
    whole = train_mod.train(out_dir=tmp_path / "whole", **kw)
    run = train_mod.train(out_dir=tmp_path / "run", stop_after=4, **kw)  # checkpoints at steps 2 and 4
    newest = run / "checkpoints" / "step-0000004"
    assert checkpoint.latest_checkpoint(run) == newest
    breaker(newest)
    with pytest.warns(RuntimeWarning, match=rf"step-0000004 .*{pattern}.*resuming from the newest intact one, "
                                            r"step-0000002") as rec:
        train_mod.train(out_dir=run, **kw)
    assert str(newest) in str(rec[0].message)
    a, b = (checkpoint.load_weights(r / "model.safetensors") for r in (whole, run))
    assert all(torch.equal(a[k], b[k]) for k in a)  # resumed from step 2: the same final weights
    assert pd.read_csv(run / "losses.csv")["step"].tolist() == [1, 2, 3, 4, 5, 6]


def test_when_no_checkpoint_loads_the_error_names_each_one(tmp_path):
    root = _kitti_train(tmp_path / "data")
    run = train_mod.train(out_dir=tmp_path / "run", stop_after=2, **_lf_kwargs(root))
    _truncate_weights(run / "checkpoints" / "step-0000002")
    with pytest.raises(ValueError, match=r"no checkpoint loads: .*step-0000002 .*not a safetensors file.*delete"):
        train_mod.train(out_dir=run, **_lf_kwargs(root))


def test_a_pickled_model_pt_in_a_run_folder_is_named_and_refused(tmp_path, capsys):
    from metacomp_lite import cli

    run = train_mod.train(out_dir=tmp_path / "run", **_lf_kwargs(_kitti_train(tmp_path / "data"), steps=1))
    (run / "model.safetensors").unlink()
    torch.save(build_model(**TINY_MODEL, use_coarse=False).state_dict(), run / "model.pt")
    with pytest.raises(ValueError, match=r"model.pt: a pickle checkpoint was found where model.safetensors was "
                                         r"expected, and is refused"):
        train_mod.load_trained(run, device="cpu")
    (run / "final.json").unlink()  # a folder holding only a pickle (another tool's run)
    with pytest.raises(ValueError, match=r"model.pt: a pickle checkpoint was found in .* refused"):
        train_mod.load_trained(run, device="cpu")
    assert cli.main(["adapt", "--checkpoint", str(run), "--data", f"kitti:{tmp_path / 'data'}", "--mode", "none",
                     "--out", str(tmp_path / "eval"), "--device", "cpu"]) == 1
    err = capsys.readouterr().err
    assert "error: " in err and "pickle checkpoint was found" in err and "Traceback" not in err


@pytest.fixture()
def eval_setup(tmp_path):
    root = tmp_path / "data"
    write_kitti_tree(root, drives={DRIVE: range(5, 9)}, split="val")
    _kitti_train(root)
    run = train_mod.train(out_dir=tmp_path / "run", **_lf_kwargs(root, steps=1))
    argv = ["adapt", "--checkpoint", str(run), "--data", f"kitti:{root}", "--profile", "smoke", "--device", "cpu",
            "--quiet"]
    return run, root, argv


def _no_evaluation(monkeypatch):
    calls = []
    monkeypatch.setattr(online, "adapt_online", lambda *a, **k: calls.append(1) or ([], {}))
    return calls


# (what is in the way of the output folder, a regex the error must match)
UNWRITABLE_OUTPUTS = [
    ("a file where the folder should be", lambda out, mp: out.write_text("x"), r"not writable"),
    ("a file above it", lambda out, mp: out.parent.write_text("x"), r"not writable"),
    ("a read-only folder", lambda out, mp: mp.setattr("tempfile.mkstemp", _denied), r"not writable.*ermission"),
]


def _denied(*a, **k):
    raise PermissionError(13, "Permission denied")


@pytest.mark.parametrize("what,block,pattern", UNWRITABLE_OUTPUTS, ids=[u[0] for u in UNWRITABLE_OUTPUTS])
def test_adapt_into_a_folder_it_cannot_write_fails_before_evaluating(eval_setup, tmp_path, monkeypatch, capsys,
                                                                     what, block, pattern):
    from metacomp_lite import cli

    _, _, argv = eval_setup
    out = tmp_path / "eval"
    if what == "a file above it":
        out = tmp_path / "blocker" / "eval"
    block(out, monkeypatch)
    calls = _no_evaluation(monkeypatch)
    assert cli.main([*argv, "--mode", "none", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert re.search(rf"error: .*{pattern}", err) and "choose another --out" in err
    assert calls == []  # nothing was evaluated


def test_adapt_never_silently_overwrites_an_evaluation_of_something_else(eval_setup, tmp_path, capsys):
    from metacomp_lite import cli

    run, root, argv = eval_setup
    out = str(tmp_path / "eval")
    assert cli.main([*argv, "--mode", "none", "--out", out]) == 0
    assert cli.main([*argv, "--mode", "none", "--out", out]) == 0  # the same evaluation again: redone, fine
    first = (tmp_path / "eval" / "frames.csv").read_bytes()
    for other, key in ((["--mode", "lf"], "settings.mode"), (["--mode", "none", "--lr", "0.5"], "settings.lr"),
                       (["--mode", "none", "--option", "max_frames=2"], "data.options.max_frames")):
        capsys.readouterr()
        assert cli.main([*argv, *other, "--out", out]) == 1
        err = capsys.readouterr().err
        assert "holds the evaluation of another checkpoint, data or setting" in err and key in err, err
        assert "--overwrite" in err
        assert (tmp_path / "eval" / "frames.csv").read_bytes() == first
    run2 = train_mod.train(out_dir=tmp_path / "run2", **_lf_kwargs(root, steps=2))
    assert cli.main([*argv[:2], str(run2), *argv[3:], "--mode", "none", "--out", out]) == 1
    assert "checkpoint.path" in capsys.readouterr().err
    assert cli.main([*argv, "--mode", "lf", "--out", out, "--overwrite"]) == 0
    assert atomic.read_json(tmp_path / "eval" / "summary.json")["settings"]["mode"] == "lf"
