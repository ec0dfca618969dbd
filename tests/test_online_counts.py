"""What `adapt` tells a researcher about every frame: an update refused is not a frame dropped, a frame without
ground truth is counted, and the progress bar counts frames."""

from __future__ import annotations

import math

import pandas as pd
import pytest
import torch

from metacomp_lite.method import atomic
from metacomp_lite import cli
from metacomp_lite.method import train as train_mod
from metacomp_lite.method.data import load_sequences
from metacomp_lite.method.model import build_model
from metacomp_lite.method.online import STATUSES, evaluate

from conftest import TINY_MODEL
from fixtures import ListSequence, truncate_file, write_kitti_tree

LR = 1e-3
DRIVE = "2011_09_26_drive_0002_sync"


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return build_model(**TINY_MODEL, use_coarse=True).eval()


@pytest.fixture()
def damaged_drive(tmp_path):
    """A val drive, frames 5..10: frame 7's image is truncated (unreadable), frame 9 has no ground-truth file."""
    info = write_kitti_tree(tmp_path / "kitti", drives={DRIVE: range(5, 11)}, split="val", gt_missing=[(DRIVE, 9)])
    truncate_file(info["paths"][(DRIVE, 7)]["image"])
    return info


def test_a_non_finite_loss_is_an_update_skipped_not_a_frame_dropped(model, smoke_worlds, tmp_path):
    seq = load_sequences("kitti", smoke_worlds / "kitti", split="val")[0]
    items = [seq[i] for i in range(4)]
    bad = items[1]["sparse"].clone()
    bad[bad > 0] = float("nan")  # the L_f loss of frame 1 is NaN: its update must be refused
    items[1] = {**items[1], "sparse": bad}
    res = evaluate(model, [ListSequence("nan", items)], mode="lf", lr=LR, device="cpu", out_dir=tmp_path)
    frames = pd.read_csv(tmp_path / "frames.csv")
    assert list(frames["status"]) == ["not_adapted", "update_skipped", "adapted", "adapted"]
    assert list(frames["skipped"]) == [0, 1, 0, 0]
    assert "dropped" not in set(frames["status"]) and len(frames) == 4
    counters = atomic.read_json(tmp_path / "summary.json")["counters"]
    assert counters == res["counters"]
    assert counters["frames_update_skipped"] == 1 and counters["updates_skipped"] == 1
    assert counters["frames_dropped"] == 0 and counters["frames_read"] == 4 and counters["frames_adapted"] == 2


def test_an_unreadable_file_is_a_frame_dropped_and_no_ground_truth_is_counted(model, damaged_drive, tmp_path):
    with pytest.warns(RuntimeWarning, match="skipped 1 of 6"):
        seqs = load_sequences("kitti", damaged_drive["root"], split="val", on_bad_frame="skip")
    assert [s.frame_ids for s in seqs] == [[5, 6], [8, 9, 10]]  # the reader split the drive at frame 7
    res = evaluate(model, seqs, mode="lf", lr=LR, device="cpu", out_dir=tmp_path)

    frames = pd.read_csv(tmp_path / "frames.csv")
    assert list(frames["frame"]) == [5, 6, 7, 8, 9, 10]
    row = frames.set_index("frame")
    assert row.loc[7, "status"] == "dropped" and row.loc[7, "skipped"] == 0
    assert row[["index", "mae", "rmse", "imae", "irmse", "loss", "seconds", "gt_pixels"]].loc[7].isna().all()
    assert (row.drop(index=7)["status"] != "dropped").all() and set(frames["status"]) <= set(STATUSES)
    # frame 9 has no ground truth: adapted on like any other, scored nowhere, its pixels counted as 0
    assert row.loc[9, "gt_pixels"] == 0 and math.isnan(row.loc[9, "rmse"]) and row.loc[9, "status"] == "adapted"
    assert (row.drop(index=[7, 9])["gt_pixels"] > 0).all()

    summary = atomic.read_json(tmp_path / "summary.json")
    c = summary["counters"]
    assert (c["frames_read"], c["frames_scored"], c["frames_no_gt"], c["frames_dropped"]) == (5, 4, 1, 1)
    assert [d["frame"] for d in summary["dropped"]] == [7]
    assert str(damaged_drive["paths"][(DRIVE, 7)]["image"]) in summary["dropped"][0]["error"]
    # the dropped row never enters a mean, a count or a curve: those are the frames read, as before
    assert 7 not in set(res["frames"]["frame"]) and res["overall"]["n_frames"] == 5
    assert pd.read_csv(tmp_path / "videos.csv")["n_frames"].sum() == 5
    assert len(pd.read_csv(tmp_path / "curves.csv")) == 5
    scored = res["frames"].dropna(subset=["rmse"])
    assert res["overall"]["rmse"] == pytest.approx(scored.groupby("video", sort=False)["rmse"].mean().mean())


class _Bar:
    """Records what :func:`online.evaluate` asks of tqdm."""

    made: list["_Bar"] = []

    def __init__(self, iterable=None, *, total=None, unit="it", **kwargs):
        self.total, self.unit, self.n, self.kwargs = total, unit, 0, kwargs
        _Bar.made.append(self)

    def update(self, k=1):
        self.n += k

    def set_postfix_str(self, *a, **k):
        pass

    def close(self):
        pass


def test_the_progress_bar_counts_frames(model, smoke_worlds, monkeypatch):
    import tqdm.auto

    monkeypatch.setattr(tqdm.auto, "tqdm", _Bar)
    _Bar.made.clear()
    seqs = load_sequences("kitti", smoke_worlds / "kitti", split="val")
    res = evaluate(model, seqs, mode="none", device="cpu", max_frames=3, progress=True)
    (bar,) = _Bar.made
    assert bar.unit == "frame" and bar.total == sum(min(len(s), 3) for s in seqs) == len(res["frames"])
    assert bar.n == bar.total  # one tick per frame: the rate and the ETA are in frames


def test_metacomp_adapt_warns_about_dropped_and_unscored_frames(damaged_drive, tmp_path, capsys):
    root = damaged_drive["root"]
    write_kitti_tree(root, drives={"2011_09_26_drive_0001_sync": range(5, 10)}, split="train")
    run = train_mod.train(method="lf", data={"kind": "kitti", "root": str(root), "options": {"split": "train"}},
                          out_dir=tmp_path / "run", model_config={**TINY_MODEL, "use_coarse": True}, steps=1,
                          batch_size=2, progress=False, device="cpu")
    out = tmp_path / "eval"
    with pytest.warns(RuntimeWarning) as caught:
        assert cli.main(["adapt", "--checkpoint", str(run), "--data", f"kitti:{root}", "--option", "split=val",
                         "--option", "on_bad_frame=skip", "--mode", "lf", "--profile", "smoke", "--out", str(out),
                         "--device", "cpu", "--quiet"]) == 0
    said = [str(w.message) for w in caught]
    assert any(m.startswith(f"{out / 'frames.csv'}: 1 of 5 frame(s) have no ground truth") for m in said), said
    assert any(m.startswith(f"{out / 'frames.csv'}: 1 frame(s) dropped for unreadable files") for m in said), said
    assert '"frames_dropped": 1' in capsys.readouterr().out  # the counters are printed with the means
    counters = atomic.read_json(out / "summary.json")["counters"]
    assert counters["frames_dropped"] == 1 and counters["frames_no_gt"] == 1
