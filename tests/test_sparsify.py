"""metacomp_lite.method.sparsify: binomial densities within their confidence intervals, seeding, subsets, ring ids."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from scipy.stats import binom

from metacomp_lite.method.sparsify import (binomial_sparsify, density_of, resample_to_density, ring_ids_from_scan_order,
                                           ring_subsample)


def _ci(n: int, p: float, level: float = 0.999) -> tuple[int, int]:
    """Two-sided binomial interval of the count (exact quantiles)."""
    a = (1 - level) / 2
    return int(binom.ppf(a, n, p)), int(binom.ppf(1 - a, n, p))


def _map(rng, shape=(400, 500), valid=0.6):
    d = rng.uniform(1, 80, size=shape)
    d[rng.random(shape) >= valid] = 0
    return d


@pytest.mark.parametrize("density", [0.01, 0.025, 0.05, 0.10])
def test_binomial_density_in_ci_numpy_and_torch(density):
    depth = _map(np.random.default_rng(3))
    n_valid = int((depth > 0).sum())
    lo, hi = _ci(n_valid, density)
    out_np = binomial_sparsify(depth, density, seed=11)
    out_t = binomial_sparsify(torch.from_numpy(depth).float()[None, None], density, seed=11)
    for out in (out_np, out_t.numpy()[0, 0]):
        kept = out > 0
        assert lo <= int(kept.sum()) <= hi  # density is a fraction of the VALID pixels
        assert not (kept & (depth == 0)).any()
        np.testing.assert_allclose(out[kept], depth[kept].astype(out.dtype))
    assert isinstance(out_t, torch.Tensor) and out_t.shape == (1, 1, 400, 500) and out_t.dtype == torch.float32


def test_binomial_seeding():
    depth = _map(np.random.default_rng(0), (64, 64))
    a = binomial_sparsify(depth, 0.2, seed=5)
    assert np.array_equal(a, binomial_sparsify(depth, 0.2, seed=5))
    assert not np.array_equal(a, binomial_sparsify(depth, 0.2, seed=6))
    g1, g2 = np.random.default_rng(9), np.random.default_rng(9)
    assert np.array_equal(binomial_sparsify(depth, 0.2, generator=g1), binomial_sparsify(depth, 0.2, generator=g2))
    t = torch.from_numpy(depth)
    assert torch.equal(binomial_sparsify(t, 0.2, generator=torch.Generator().manual_seed(1)),
                       binomial_sparsify(t, 0.2, seed=1))
    with pytest.raises(ValueError, match="exactly one"):
        binomial_sparsify(depth, 0.2)
    with pytest.raises(ValueError, match="torch.Generator"):
        binomial_sparsify(t, 0.2, generator=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        binomial_sparsify(depth, 1.5, seed=0)
    assert np.array_equal(binomial_sparsify(depth, 1.0, seed=0), depth)
    assert not binomial_sparsify(depth, 0.0, seed=0).any()


@pytest.mark.parametrize("target", [0.01, 0.025])
def test_resample_hits_target_and_is_subset(target):
    rng = np.random.default_rng(1)
    sparse = _map(rng, (300, 400), valid=0.05)
    cur = density_of(sparse)
    n_cur = int((sparse > 0).sum())
    p = target / cur
    lo, hi = _ci(n_cur, p)
    out = resample_to_density(sparse, target, seed=2)
    kept = out > 0
    assert lo <= int(kept.sum()) <= hi
    assert abs(kept.mean() - target) < 4 * np.sqrt(n_cur * p * (1 - p)) / sparse.size
    assert not (kept & (sparse == 0)).any() and np.array_equal(out[kept], sparse[kept])
    assert np.array_equal(out, resample_to_density(sparse, target, seed=2))


def test_resample_per_map_in_a_batch_and_torch():
    rng = np.random.default_rng(4)
    batch = np.stack([_map(rng, (200, 300), valid=v)[None] for v in (0.05, 0.2)])  # (2,1,H,W)
    out = resample_to_density(torch.from_numpy(batch), 0.02, seed=0)
    for b in range(2):
        n_cur = int((batch[b] > 0).sum())
        lo, hi = _ci(n_cur, 0.02 / density_of(batch[b, 0]))
        assert lo <= int((out[b] > 0).sum()) <= hi
    assert torch.equal(out[out > 0], torch.from_numpy(batch)[out > 0])


def test_resample_cannot_add_points():
    sparse = _map(np.random.default_rng(5), (50, 50), valid=0.01)
    with pytest.warns(RuntimeWarning, match="exceeds"):
        out = resample_to_density(sparse, 0.05, seed=0)
    assert np.array_equal(out, sparse)
    with pytest.raises(ValueError, match="exceeds"):
        resample_to_density(sparse, 0.05, seed=0, on_excess="error")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.array_equal(resample_to_density(sparse, 0.05, seed=0, on_excess="ignore"), sparse)
        assert not resample_to_density(np.zeros((4, 4)), 0.0, seed=0).any()


def _synthetic_scan(rng, n_rings=8, seam=0.0, fov=45.0, step=0.5, missing=()):
    """Points in KITTI's order: ring by ring (top first); each ring from the seam up to +fov, then -fov to seam."""
    pts, truth = [], []
    for k in range(n_rings):
        el = np.radians(2.0 - 1.5 * k)
        az = np.concatenate([np.arange(seam + step / 2, fov, step), np.arange(-fov, seam, step)])
        if k in missing:  # no returns right of -10 deg (e.g. an occluded side): the wrap jump gets small
            az = az[(az < 0) & (az < -10) | (az >= 0) & (az < 15)]
        az = az + rng.uniform(-0.05, 0.05, size=az.shape)
        r = rng.uniform(5, 50, size=az.shape)
        a = np.radians(az)
        pts.append(np.stack([r * np.cos(el) * np.cos(a), r * np.cos(el) * np.sin(a), r * np.sin(el)], 1))
        truth.append(np.full(len(az), k))
    return np.concatenate(pts), np.concatenate(truth)


def test_ring_ids_from_scan_order_recover_the_rings():
    rng = np.random.default_rng(0)
    pts, truth = _synthetic_scan(rng, missing=(3,))
    assert np.array_equal(ring_ids_from_scan_order(pts), truth)
    mask = ring_subsample(pts, keep_every=2, offset=1)
    assert np.array_equal(mask, truth % 2 == 1)
    # a partial sweep (the last rings missing) keeps the ids of the rings present
    n = int((truth < 5).sum())
    assert np.array_equal(ring_ids_from_scan_order(pts[:n]), truth[:n])


def test_ring_subsample_from_ids():
    ids = np.array([0, 0, 1, 2, 3, 3, 4, 5])
    assert ring_subsample(ids, keep_every=2).tolist() == (ids % 2 == 0).tolist()
    assert ring_subsample(ids, keep_every=3, offset=2).tolist() == (ids % 3 == 2).tolist()
    assert ring_subsample(ids, keep_every=1).all()
    with pytest.raises(ValueError, match="offset"):
        ring_subsample(ids, keep_every=2, offset=2)
    with pytest.raises(ValueError, match="integer"):
        ring_subsample(ids.astype(float), keep_every=2)
