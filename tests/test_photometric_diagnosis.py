"""scripts/diagnose_photometric.py: the true motion read from a world's poses, and the photometric floor it measures.

On a rendered vkitti-like scene, the warp of I_{t-1} with the ground-truth depth and the true motion must explain
frame t better than a wrong depth or no motion at all: otherwise the script's "floor" (and the world's consistency
with the warp) would be meaningless.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from data_prep.worlds import generate_vkitti2
from metacomp_lite.method.data import load_sequences
from metacomp_lite.method.model import build_model
from metacomp_lite.study.profiles import resolve

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "diagnose_photometric.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("diagnose_photometric", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def seqs(tmp_path_factory):
    root = tmp_path_factory.mktemp("vk")
    generate_vkitti2(root, height=48, width=160, scenes=[2], frames=6, seed=0, conditions=("clone",),
                     geometry="kitti")
    return load_sequences("vkitti2", root, scenes=["Scene02"], conditions=["clone"], sparse_density=0.05,
                          sparse_pattern="scan")


def test_true_motion_maps_points_of_camera_t_into_camera_t_minus_1(script):
    pose_prev, pose_cur = np.eye(4), np.eye(4)
    pose_cur[:3, 3] = [0.0, 0.0, 1.5]  # camera t is 1.5 m further along its z than camera t-1
    T = script.true_motion({"pose": pose_prev}, {"pose": pose_cur})
    point_t = torch.tensor([1.0, 2.0, 10.0, 1.0])
    torch.testing.assert_close(T[0] @ point_t, torch.tensor([1.0, 2.0, 11.5, 1.0]))


def test_ground_truth_depth_and_true_motion_are_the_photometric_floor(script, seqs):
    net = build_model(seed=0, **resolve("smoke")["model"]).eval()
    res = script.diagnose(net, seqs, every=1)
    floor = res["L_ph ground truth, true pose"]
    assert res["frame pairs"] == sum(len(s) - 1 for s in seqs)
    for worse in ("L_ph ground truth x1.3, true pose", "L_ph ground truth x0.7, true pose",
                  "L_ph ground truth, no motion", "L_ph 10 m plane, true pose"):
        assert res[worse] > 1.1 * floor, (worse, res[worse], floor)
    assert np.isfinite(res["PoseNet |t| / true |t| (median)"])
