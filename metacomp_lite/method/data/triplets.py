"""Triplets of consecutive frames (t-1, t, t+1) for training, and the pairs D_t / D_{t+1} of the paper."""

from __future__ import annotations

from typing import Any, Sequence as Seq

import torch
from torch.utils.data import Dataset

__all__ = ["TripletDataset", "pair_t", "pair_t1"]


class TripletDataset(Dataset):
    """All triplets ``(t - stride, t, t + stride)`` inside each sequence (never across sequences).

    An item (collatable by the default collate; see docs/architecture.md, "Batches")::

        {"image_prev": I_{t-1}, "image": I_t, "image_next": I_{t+1},     # (3,H,W) float32 in [0, 1]
         "sparse": S_t, "sparse_next": S_{t+1}, "gt": G_t, "gt_next": G_{t+1},   # (1,H,W) metres, 0 = none
         "K": K,                                                          # (3,3) float32
         "video": str, "frame": int}                                      # sequence name, frame id of t

    ``K`` is the same for the three frames of a triplet (one camera, one crop/downscale per sequence); this is
    checked on every item (``ValueError`` if the three K differ by more than 1e-4 px), since the warp of
    ``I_{t-1}`` into frame t uses a single K.

    Args:
        sequences: sequences of :func:`metacomp_lite.method.data.load_sequences` (anything with ``name``, ``len`` and
            ``seq[i]`` items works, e.g. a caching wrapper).
        stride: frame step between the three frames (1 = consecutive frames).
        include_pose: also return ``pose_prev``, ``pose``, ``pose_next`` (4,4 camera-to-world; requires
            sequences with poses).
    """

    def __init__(self, sequences: Seq[Any], *, stride: int = 1, include_pose: bool = False):
        if int(stride) < 1:
            raise ValueError(f"TripletDataset: stride must be >= 1, got {stride}")
        self.sequences = list(sequences)
        self.stride = int(stride)
        self.include_pose = include_pose
        self.index: list[tuple[int, int]] = [
            (s, t) for s, seq in enumerate(self.sequences) for t in range(self.stride, len(seq) - self.stride)
        ]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        s, t = self.index[idx]
        seq = self.sequences[s]
        prev, cur, nxt = seq[t - self.stride], seq[t], seq[t + self.stride]
        for other in (prev, nxt):
            if not torch.allclose(other["K"], cur["K"], atol=1e-4, rtol=0):
                raise ValueError(f"TripletDataset: {seq.name} frames {prev['frame']}, {cur['frame']}, "
                                 f"{nxt['frame']} do not share one K ({other['K'].tolist()} vs {cur['K'].tolist()})")
        item = {
            "image_prev": prev["image"], "image": cur["image"], "image_next": nxt["image"],
            "sparse": cur["sparse"], "sparse_next": nxt["sparse"], "gt": cur["gt"], "gt_next": nxt["gt"],
            "K": cur["K"], "video": cur["video"], "frame": cur["frame"],
        }
        if self.include_pose:
            for key, it in (("pose_prev", prev), ("pose", cur), ("pose_next", nxt)):
                if "pose" not in it:
                    raise ValueError(f"TripletDataset(include_pose=True): {seq.name} frame {it['frame']} has no pose")
                item[key] = it["pose"]
        return item


def pair_t(batch: dict[str, Any]) -> dict[str, Any]:
    """``D_t = {I_{t-1}, I_t, S_t}`` (+ ``G_t``, ``K``) of a triplet item or batch.

    Returns:
        ``{"image_prev", "image", "sparse", "gt", "K"}`` (the tensors of ``batch``, not copies), plus
        ``sparse_target`` when the batch holds one (held-out sparse points, :mod:`metacomp_lite.method.augment`).
    """
    D = {"image_prev": batch["image_prev"], "image": batch["image"], "sparse": batch["sparse"],
         "gt": batch["gt"], "K": batch["K"]}
    if "sparse_target" in batch:
        D["sparse_target"] = batch["sparse_target"]
    return D


def pair_t1(batch: dict[str, Any]) -> dict[str, Any]:
    """``D_{t+1} = {I_t, I_{t+1}, S_{t+1}}`` (+ ``G_{t+1}``, ``K``) of a triplet item or batch.

    Returns:
        ``{"image_prev": image, "image": image_next, "sparse": sparse_next, "gt": gt_next, "K": K}``, plus
        ``sparse_target`` = ``sparse_next_target`` when the batch holds one.
    """
    D = {"image_prev": batch["image"], "image": batch["image_next"], "sparse": batch["sparse_next"],
         "gt": batch["gt_next"], "K": batch["K"]}
    if "sparse_next_target" in batch:
        D["sparse_target"] = batch["sparse_next_target"]
    return D
