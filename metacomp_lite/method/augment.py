"""Training-time augmentation of triplets: colour jitter and horizontal flip, as in Ma et al.'s training code.

Ma et al.'s self-supervised sparse-to-dense network (the paper's DepthNet, peer facts sec. 2.2) trains with a
colour jitter of 0.1 (brightness, contrast, saturation) and a random horizontal flip. :func:`augment_triplets`
applies both to a collated batch of triplets (:class:`metacomp_lite.method.data.TripletDataset`):

- the **same** jitter factors and the same flip to the three frames of a triplet, so the photometric loss still
  compares views of one scene under one exposure (the model and the loss see the same augmented images);
- a flip mirrors every ``(..., H, W)`` map (images, sparse depth, ground truth) and the principal point
  (``cx -> W - 1 - cx`` under the pixel-centre convention of docs/architecture.md); depth values are unchanged;
- optionally (``sparse_keep < 1``, not Ma's: docs/decisions.md, "The training signal or the transfer") the model
  is shown only a random share ``sparse_keep`` of each frame's sparse points, and the full map becomes the
  sparse-depth loss's target (``sparse_target``, ``sparse_next_target``): L_sd then also scores the prediction at
  points the model did not see, a direct signal for correcting the coarse map *between* the points.

Every draw comes from a generator seeded by ``(seed, step)`` alone, so a resumed run draws the same augmentation
as an uninterrupted one (bit-identical resume, docs/decisions.md).
"""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["IMAGE_KEYS", "MAP_KEYS", "SPARSE_KEYS", "augment_triplets"]

IMAGE_KEYS = ("image_prev", "image", "image_next")
MAP_KEYS = IMAGE_KEYS + ("sparse", "sparse_next", "gt", "gt_next")
SPARSE_KEYS = ("sparse", "sparse_next")  # thinned by ``sparse_keep``; the full maps go to ``<key>_target``
_GRAY = (0.299, 0.587, 0.114)  # ITU-R 601 luma weights


def _gray(x: torch.Tensor) -> torch.Tensor:
    w = torch.tensor(_GRAY, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return (x * w).sum(dim=1, keepdim=True)


def augment_triplets(batch: dict[str, Any], *, seed: int, step: int, jitter: float = 0.1,
                     flip: float = 0.5, sparse_keep: float = 1.0, first: int = 0,
                     total: int | None = None) -> dict[str, Any]:
    """A new batch with jittered colours and (per item, with probability ``flip``) mirrored maps.

    Args:
        batch: collated triplets: ``image_prev``, ``image``, ``image_next`` ``(B,3,H,W)`` in [0, 1]; ``sparse``,
            ``sparse_next``, ``gt``, ``gt_next`` ``(B,1,H,W)`` metres; ``K`` ``(B,3,3)`` pixels; other keys copied.
        seed, step: the draw is a function of these two alone.
        jitter: brightness, contrast and saturation factors are drawn from ``U[1 - jitter, 1 + jitter]`` per
            item (Ma: 0.1); 0 disables the jitter.
        flip: probability of a horizontal flip per item (Ma: 0.5); 0 disables it.
        sparse_keep: share in (0, 1] of the sparse points (``sparse``, ``sparse_next``) kept in the model's input,
            each point by an independent draw; 1 (Ma, the paper) keeps all and adds no key. Below 1 the full maps
            are returned as ``sparse_target`` / ``sparse_next_target`` (the sparse-depth loss's target).
        first, total: data parallel: ``batch`` holds items ``first .. first+B-1`` of a global batch of ``total``;
            the draws are made for the global batch, so every item gets what a single process would give it.

    Returns:
        a dict with the same keys (the input batch is not modified; plus the ``*_target`` keys when
        ``sparse_keep < 1``); images stay in [0, 1].
    """
    if not 0.0 <= jitter < 1.0 or not 0.0 <= flip <= 1.0:
        raise ValueError(f"augment_triplets: jitter must be in [0, 1) and flip in [0, 1], got {jitter}, {flip}")
    if not 0.0 < sparse_keep <= 1.0:
        raise ValueError(f"augment_triplets: sparse_keep must be in (0, 1], got {sparse_keep}")
    gen = torch.Generator().manual_seed(int(seed) * 1_000_003 + int(step) + 7_777_777)
    b = batch["image"].shape[0]
    total = b + int(first) if total is None else int(total)
    if first < 0 or first + b > total:
        raise ValueError(f"augment_triplets: items {first}..{first + b - 1} are not in a batch of {total}")
    u = torch.rand(total, 4, generator=gen)[int(first):int(first) + b]
    out = dict(batch)
    if jitter > 0:
        dev, dt = batch["image"].device, batch["image"].dtype
        bri, con, sat = ((1.0 - jitter + 2.0 * jitter * u[:, k]).to(dev, dt).view(b, 1, 1, 1) for k in range(3))
        for key in IMAGE_KEYS:
            if key not in batch:
                continue
            x = batch[key] * bri
            mean = _gray(x).mean(dim=(2, 3), keepdim=True)
            x = (x - mean) * con + mean
            g = _gray(x)
            out[key] = (g + (x - g) * sat).clamp(0.0, 1.0)
    if flip > 0:
        mirror = (u[:, 3] < flip).to(batch["image"].device)
        if bool(mirror.any()):
            m4 = mirror.view(b, 1, 1, 1)
            for key in MAP_KEYS:
                if key in out:
                    out[key] = torch.where(m4, out[key].flip(-1), out[key])
            K = batch["K"].clone()
            w = batch["image"].shape[-1]
            K[:, 0, 2] = torch.where(mirror, (w - 1) - K[:, 0, 2], K[:, 0, 2])
            out["K"] = K
    if sparse_keep < 1.0:
        # a generator of its own, so that the jitter and flip draws stay those of a run without it
        gen_s = torch.Generator().manual_seed(int(seed) * 1_000_003 + int(step) + 9_191_919)
        for key in SPARSE_KEYS:
            if key not in out:
                continue
            full = out[key]
            u_s = torch.rand((total,) + tuple(full.shape[1:]), generator=gen_s)[int(first):int(first) + b]
            out[key + "_target"] = full
            out[key] = torch.where(u_s.to(full.device) < sparse_keep, full, torch.zeros_like(full))
    return out
