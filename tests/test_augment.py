"""Training augmentation: one jitter and one flip per triplet, geometry kept consistent, draws from (seed, step)."""

from __future__ import annotations

import pytest
import torch

from metacomp_lite.method.augment import augment_triplets
from metacomp_lite.method.data import pair_t, pair_t1
from metacomp_lite.method.geometry import warp


def _batch(b=4, h=12, w=20, seed=0):
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(b, 3, h, w, generator=g)
    K = torch.tensor([[15.0, 0.0, 8.5], [0.0, 15.0, 5.5], [0.0, 0.0, 1.0]]).repeat(b, 1, 1)
    return {"image_prev": img.clone(), "image": img.clone(), "image_next": torch.rand(b, 3, h, w, generator=g),
            "sparse": torch.rand(b, 1, h, w, generator=g) * 20, "sparse_next": torch.rand(b, 1, h, w, generator=g),
            "gt": torch.rand(b, 1, h, w, generator=g) * 30, "gt_next": torch.rand(b, 1, h, w, generator=g),
            "K": K, "video": ["v"] * b, "frame": torch.arange(b)}


def test_the_three_frames_of_a_triplet_get_the_same_jitter_and_flip():
    b = _batch()
    out = augment_triplets(b, seed=0, step=5, jitter=0.3, flip=0.5)
    # image_prev and image were equal: one jitter (and one flip) per triplet keeps them equal
    torch.testing.assert_close(out["image_prev"], out["image"], rtol=0, atol=0)
    assert not torch.equal(out["image"], b["image"])  # something happened
    assert float(out["image"].min()) >= 0.0 and float(out["image"].max()) <= 1.0
    assert torch.equal(b["image"], b["image_prev"])  # the input batch is untouched


def test_a_flip_mirrors_every_map_and_the_principal_point_and_nothing_else():
    b = _batch()
    out = augment_triplets(b, seed=1, step=0, jitter=0.0, flip=1.0)
    w = b["image"].shape[-1]
    for key in ("image_prev", "image", "image_next", "sparse", "sparse_next", "gt", "gt_next"):
        torch.testing.assert_close(out[key], b[key].flip(-1), rtol=0, atol=0)
    torch.testing.assert_close(out["K"][:, 0, 2], (w - 1) - b["K"][:, 0, 2])
    torch.testing.assert_close(out["K"][:, 1:], b["K"][:, 1:])
    assert torch.equal(out["frame"], b["frame"])


def test_the_flipped_principal_point_keeps_the_warp_consistent():
    """Warping a flipped image with the flipped depth, the flipped K and the mirrored pose is the flip of the warp."""
    b = _batch(b=1, h=16, w=24, seed=3)
    src, depth = b["image_next"], 5.0 + b["gt"]
    T = torch.eye(4)[None].clone()
    T[0, :3, 3] = torch.tensor([0.2, 0.0, 0.3])
    out = augment_triplets({**b, "image_prev": src, "gt": depth}, seed=0, step=0, jitter=0.0, flip=1.0)
    M = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0]))
    T_flip = M @ T[0] @ M  # the same motion seen in a mirrored world
    a, va = warp(src, depth, T, b["K"], padding_mode="zeros")
    f, vf = warp(out["image_prev"], out["gt"], T_flip[None], out["K"], padding_mode="zeros")
    torch.testing.assert_close(f, a.flip(-1), rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(vf, va.flip(-1))


def test_draws_depend_on_seed_and_step_only_and_a_slice_gets_its_part_of_the_global_draw():
    b = _batch()
    one = augment_triplets(b, seed=2, step=7)
    again = augment_triplets(b, seed=2, step=7)
    other = augment_triplets(b, seed=2, step=8)
    assert torch.equal(one["image"], again["image"]) and not torch.equal(one["image"], other["image"])
    part = augment_triplets({k: v[2:] for k, v in b.items()}, seed=2, step=7, first=2, total=4)
    assert torch.equal(part["image"], one["image"][2:]) and torch.equal(part["K"], one["K"][2:])


def test_zero_strength_is_the_identity():
    b = _batch()
    out = augment_triplets(b, seed=0, step=0, jitter=0.0, flip=0.0)
    for key in ("image", "sparse", "K"):
        assert torch.equal(out[key], b[key])


def _sparse_batch(b=4, h=24, w=40, density=0.3, seed=5):
    """A batch whose sparse maps are 0 except at ``density`` of the pixels (depths 1-21 m)."""
    batch = _batch(b=b, h=h, w=w, seed=seed)
    g = torch.Generator().manual_seed(seed + 1)
    for key in ("sparse", "sparse_next"):
        batch[key] = torch.where(torch.rand(b, 1, h, w, generator=g) < density, 1.0 + batch[key].abs(),
                                 torch.zeros(b, 1, h, w))
    return batch


def test_held_out_points_leave_the_input_a_subset_of_the_target_and_the_target_the_full_map():
    b = _sparse_batch()
    full = augment_triplets(b, seed=3, step=11, flip=0.5)
    held = augment_triplets(b, seed=3, step=11, flip=0.5, sparse_keep=0.6)
    assert "sparse_target" not in full  # sparse_keep = 1 (the paper) adds nothing
    for key in ("sparse", "sparse_next"):
        # the target is the map the model would have seen without held-out points (same flip, same values)
        assert torch.equal(held[key + "_target"], full[key])
        shown, target = held[key], held[key + "_target"]
        # every shown point is a target point with its value; some target points are hidden
        assert torch.equal(shown[shown > 0], target[shown > 0])
        n_target, n_shown = int((target > 0).sum()), int((shown > 0).sum())
        assert 0.5 < n_shown / n_target < 0.7, (n_shown, n_target)
    # the images, K and the other maps are exactly those of the run without it
    for key in ("image_prev", "image", "image_next", "gt", "K"):
        assert torch.equal(held[key], full[key])
    # the pairs of Algorithm 1 / 2 carry each frame's target to the loss
    assert pair_t(held)["sparse_target"] is held["sparse_target"] and pair_t(held)["sparse"] is held["sparse"]
    assert pair_t1(held)["sparse_target"] is held["sparse_next_target"]
    assert "sparse_target" not in pair_t(full) and "sparse_target" not in pair_t1(full)


def test_held_out_draws_depend_on_seed_and_step_and_a_slice_gets_its_part():
    b = _sparse_batch()
    one = augment_triplets(b, seed=4, step=2, sparse_keep=0.5)
    assert torch.equal(one["sparse"], augment_triplets(b, seed=4, step=2, sparse_keep=0.5)["sparse"])
    assert not torch.equal(one["sparse"], augment_triplets(b, seed=4, step=3, sparse_keep=0.5)["sparse"])
    part = augment_triplets({k: v[1:] for k, v in b.items()}, seed=4, step=2, sparse_keep=0.5, first=1, total=4)
    assert torch.equal(part["sparse"], one["sparse"][1:])
    assert torch.equal(part["sparse_next_target"], one["sparse_next_target"][1:])


def test_held_out_share_outside_zero_one_is_refused():
    for bad in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="sparse_keep"):
            augment_triplets(_batch(), seed=0, step=0, sparse_keep=bad)
