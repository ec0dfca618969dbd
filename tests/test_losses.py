"""Properties of metacomp_lite.method.losses (paper Eq. 1, 4, 5, 6)."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from skimage.metrics import structural_similarity

from metacomp_lite.method import defaults
from metacomp_lite.method.geometry import pose_vec_to_mat, resize_intrinsics, warp
from metacomp_lite.method.losses import loss_c, loss_f, loss_fc, loss_ph, loss_sd, loss_sm, ssim

DT = torch.float64


def _gen(seed):
    return torch.Generator().manual_seed(seed)


# ---------------------------------------------------------------------------------------------------------
# SSIM
# ---------------------------------------------------------------------------------------------------------
def test_ssim_of_identical_images_is_one():
    x = torch.rand(2, 3, 8, 9, generator=_gen(0))
    s = ssim(x, x)
    assert s.shape == x.shape
    torch.testing.assert_close(s, torch.ones_like(s), atol=1e-6, rtol=0)


def test_ssim_decreases_with_noise():
    x = torch.rand(1, 3, 16, 16, dtype=DT, generator=_gen(1))
    noise = torch.randn(1, 3, 16, 16, dtype=DT, generator=_gen(2))
    means = [ssim(x, (x + s * noise).clamp(0, 1)).mean().item() for s in (0.0, 0.02, 0.1, 0.3)]
    assert means[0] == pytest.approx(1.0)
    assert all(a > b for a, b in zip(means, means[1:])), means


def test_ssim_constant_images_closed_form():
    # no variance: SSIM = (2ab + C1) / (a^2 + b^2 + C1)
    a, b, c1 = 0.3, 0.7, 0.01**2
    s = ssim(torch.full((1, 1, 4, 5), a, dtype=DT), torch.full((1, 1, 4, 5), b, dtype=DT))
    torch.testing.assert_close(s, torch.full_like(s, (2 * a * b + c1) / (a * a + b * b + c1)))


def test_ssim_matches_skimage_on_interior():
    # skimage: uniform 3x3 window, population moments, data range 1 -> same C1, C2. Borders differ only
    # by the padding rule, so compare pixels whose window lies inside the image.
    rng = np.random.default_rng(3)
    x = rng.uniform(size=(12, 13))
    y = np.clip(x + 0.1 * rng.normal(size=x.shape), 0, 1)
    _, ref = structural_similarity(
        x, y, win_size=3, data_range=1.0, use_sample_covariance=False, gaussian_weights=False, full=True
    )
    ours = ssim(torch.tensor(x)[None, None], torch.tensor(y)[None, None])[0, 0].numpy()
    np.testing.assert_allclose(ours[1:-1, 1:-1], ref[1:-1, 1:-1], atol=1e-10)


# ---------------------------------------------------------------------------------------------------------
# L_sd, L_ph, L_sm
# ---------------------------------------------------------------------------------------------------------
def test_loss_sd_hand_computation_excludes_empty_pixels():
    pred = torch.tensor([[[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]], [[[2.0, 2.0, 2.0], [2.0, 2.0, 2.0]]]], dtype=DT)
    sparse = torch.tensor([[[[1.5, 0.0, 1.0], [0.0, 0.0, 8.0]]], [[[0.0, 3.0, 0.0], [0.0, 0.0, 0.0]]]], dtype=DT)
    item0 = (0.5**2 + 2.0**2 + 2.0**2) / 3  # pixels with sparse > 0 only
    item1 = 1.0**2
    assert loss_sd(pred, sparse).item() == pytest.approx((item0 + item1) / 2)
    assert loss_sd(pred, sparse, reduction="sum").item() == pytest.approx(item0 + item1)
    torch.testing.assert_close(loss_sd(pred, sparse, reduction="none"), torch.tensor([item0, item1], dtype=DT))


def test_loss_sd_without_sparse_points_is_zero_and_connected():
    pred = torch.rand(2, 1, 4, 4, requires_grad=True)
    val = loss_sd(pred, torch.zeros(2, 1, 4, 4))
    assert val.item() == 0.0 and val.requires_grad
    val.backward()
    assert torch.isfinite(pred.grad).all() and pred.grad.abs().sum() == 0


def test_loss_ph_zero_for_identical_images():
    x = torch.rand(2, 3, 7, 8, generator=_gen(4))
    assert loss_ph(x, x, torch.ones(2, 1, 7, 8)).item() == pytest.approx(0.0, abs=1e-7)


def test_loss_ph_l1_part_hand_computation_and_masking():
    g = _gen(5)
    a, b = torch.rand(1, 3, 5, 6, dtype=DT, generator=g), torch.rand(1, 3, 5, 6, dtype=DT, generator=g)
    valid = (torch.rand(1, 1, 5, 6, dtype=DT, generator=g) > 0.4).to(DT)
    # alpha = 0: pure L1, channel mean, mean over valid pixels only
    expected = (a - b).abs().mean(dim=1)[valid[:, 0].bool()].mean()
    torch.testing.assert_close(loss_ph(a, b, valid, alpha=0.0), expected)
    # changing invalid pixels does not change the L1 loss
    a2 = torch.where(valid.bool(), a, torch.zeros_like(a))
    torch.testing.assert_close(loss_ph(a2, b, valid, alpha=0.0), expected)
    # full formula: alpha/2 (1 - SSIM) + (1 - alpha) L1
    alpha = defaults.SSIM_ALPHA
    per_px = 0.5 * alpha * (1 - ssim(a, b)).mean(dim=1) + (1 - alpha) * (a - b).abs().mean(dim=1)
    torch.testing.assert_close(loss_ph(a, b, valid), per_px[valid[:, 0].bool()].mean())


def test_loss_ph_without_valid_pixels_is_zero_and_connected():
    a = torch.rand(1, 3, 5, 6, requires_grad=True)
    val = loss_ph(a, torch.rand(1, 3, 5, 6), torch.zeros(1, 1, 5, 6))
    assert val.item() == 0.0 and val.requires_grad
    val.backward()
    assert torch.isfinite(a.grad).all()


def test_loss_sm_zero_on_plane_and_hand_computation():
    v, u = torch.meshgrid(torch.arange(6, dtype=DT), torch.arange(7, dtype=DT), indexing="ij")
    plane = (3.0 + 0.5 * u - 0.25 * v)[None, None]
    assert loss_sm(plane).item() == pytest.approx(0.0, abs=1e-12)
    x = np.array([[1.0, 2.0, 4.0, 7.0], [0.0, 3.0, 1.0, 2.0], [5.0, 1.0, 0.0, 2.0]])
    terms = []
    for i in (1,):
        for j in (1, 2):
            terms.append(abs(2 * x[i, j] - x[i, j - 1] - x[i, j + 1]) + abs(2 * x[i, j] - x[i - 1, j] - x[i + 1, j]))
    # (1,1): |6-0-1| + |6-2-1| = 5 + 3; (1,2): |2-3-2| + |2-4-0| = 3 + 2
    assert terms == [8.0, 5.0]
    assert loss_sm(torch.tensor(x)[None, None]).item() == pytest.approx(np.mean(terms))


# ---------------------------------------------------------------------------------------------------------
# L_f, L_c, L_{f+c}
# ---------------------------------------------------------------------------------------------------------
def _pair(batch=2, h=10, w=12, seed=6):
    g = _gen(seed)
    K = torch.tensor([[8.0, 0, 5.6], [0, 8.2, 4.7], [0, 0, 1]], dtype=DT).expand(batch, 3, 3)
    D = {
        "image_prev": torch.rand(batch, 3, h, w, dtype=DT, generator=g),
        "image": torch.rand(batch, 3, h, w, dtype=DT, generator=g),
        "sparse": torch.where(
            torch.rand(batch, 1, h, w, generator=g, dtype=DT) < 0.2,
            2 + 3 * torch.rand(batch, 1, h, w, generator=g, dtype=DT),
            torch.zeros(batch, 1, h, w, dtype=DT),
        ),
        "K": K,
    }
    vec = torch.tensor([[0.01, -0.02, 0.01, 0.05, 0.0, 0.1]], dtype=DT).expand(batch, 6)
    out = {
        "depth": (2 + 3 * torch.rand(batch, 1, h, w, dtype=DT, generator=g)).requires_grad_(),
        "coarse": (2 + 3 * torch.rand(batch, 1, h, w, dtype=DT, generator=g)).requires_grad_(),
        "T_t_to_s": pose_vec_to_mat(vec),
    }
    return out, D


def _ph(depth, out, D, alpha=defaults.SSIM_ALPHA):
    warped, valid = warp(D["image_prev"], depth, out["T_t_to_s"], D["K"])
    return loss_ph(warped, D["image"], valid, alpha=alpha)


def test_loss_f_c_fc_combine_their_terms():
    out, D = _pair()
    P, C = out["depth"], out["coarse"]
    sd, ph, sm = loss_sd(P, D["sparse"]), _ph(P, out, D), loss_sm(P)
    csd, cph = loss_sd(C, D["sparse"]), _ph(C, out, D)
    assert min(sd.item(), ph.item(), sm.item(), csd.item(), cph.item()) > 0

    total, t = loss_f(out, D, w_sd=0.3, w_ph=1.7, w_sm=0.05, return_terms=True)
    torch.testing.assert_close(total, 0.3 * sd + 1.7 * ph + 0.05 * sm)
    for k, ref in (("sd", sd), ("ph", ph), ("sm", sm)):
        torch.testing.assert_close(t[k], ref)
    torch.testing.assert_close(
        loss_f(out, D), defaults.W_SD * sd + defaults.W_PH * ph + defaults.W_SM * sm
    )

    lc, tc = loss_c(out, D, w_csd=0.7, w_cph=1.3, return_terms=True)
    torch.testing.assert_close(lc, 0.7 * csd + 1.3 * cph)
    torch.testing.assert_close(tc["csd"], csd)
    torch.testing.assert_close(tc["cph"], cph)

    lfc, tfc = loss_fc(out, D, lam=0.25, w_sd=0.3, w_ph=1.7, w_sm=0.05, w_csd=0.7, w_cph=1.3, return_terms=True)
    torch.testing.assert_close(lfc, (0.3 * sd + 1.7 * ph + 0.05 * sm) + 0.25 * (0.7 * csd + 1.3 * cph))
    assert {"sd", "ph", "sm", "csd", "cph", "f", "c", "total"} <= set(tfc)
    assert all(isinstance(float(v), float) for v in tfc.values())
    assert lfc.requires_grad and not any(v.requires_grad for v in tfc.values())  # components are for logging
    lf_def, lc_def = loss_f(out, D), loss_c(out, D)
    torch.testing.assert_close(loss_fc(out, D), lf_def + defaults.LAMBDA_C * lc_def)


def test_held_out_points_score_the_sparse_terms_on_the_target_and_leave_the_rest_alone():
    """With ``sparse_target`` (the model saw part of the points), L_sd of P and of C is taken on the full target;
    the photometric and smoothness terms do not read the sparse map, so they are unchanged."""
    out, D = _pair()
    shown = torch.where(torch.arange(D["sparse"].numel()).view_as(D["sparse"]) % 2 == 0, D["sparse"],
                        torch.zeros_like(D["sparse"]))
    held = {**D, "sparse": shown, "sparse_target": D["sparse"]}
    assert loss_sd(out["depth"], shown).item() != loss_sd(out["depth"], D["sparse"]).item()  # the maps differ
    _, t = loss_fc(out, held, return_terms=True)
    _, ref = loss_fc(out, D, return_terms=True)
    for k in ("sd", "csd", "ph", "sm", "cph"):
        torch.testing.assert_close(t[k], ref[k], rtol=0, atol=0)


def test_the_supervised_diagnostic_term_is_l_sd_on_the_dense_ground_truth():
    out, D = _pair()
    D = {**D, "gt": 1.0 + 4.0 * torch.rand_like(D["sparse"])}
    base, t0 = loss_f(out, D, return_terms=True)
    total, t = loss_f(out, D, w_gt=0.5, return_terms=True)
    assert "gt" not in t0  # off by default: the paper's loss, unchanged
    torch.testing.assert_close(t["gt"], loss_sd(out["depth"], D["gt"]))
    torch.testing.assert_close(total, base + 0.5 * loss_sd(out["depth"], D["gt"]))
    with pytest.raises(ValueError, match="gt"):
        loss_f(out, {k: v for k, v in D.items() if k != "gt"}, w_gt=1.0)
    # pixels beyond gt_max_depth leave the term (as if they had no ground truth)
    _, t_cut = loss_f(out, D, w_gt=1.0, gt_max_depth=3.0, return_terms=True)
    near = torch.where(D["gt"] <= 3.0, D["gt"], torch.zeros_like(D["gt"]))
    assert 0 < int((near > 0).sum()) < near.numel()
    torch.testing.assert_close(t_cut["gt"], loss_sd(out["depth"], near))


def test_reduction_sum_is_sum_of_per_item_losses():
    out, D = _pair(batch=3)
    singles = []
    for i in range(3):
        o = {k: v[i : i + 1] for k, v in out.items()}
        d = {k: v[i : i + 1] for k, v in D.items()}
        singles.append(loss_fc(o, d))
    torch.testing.assert_close(loss_fc(out, D, reduction="sum"), torch.stack(singles).sum())
    torch.testing.assert_close(loss_fc(out, D, reduction="mean"), torch.stack(singles).mean())
    torch.testing.assert_close(loss_fc(out, D, reduction="none"), torch.stack(singles))


def test_loss_c_requires_coarse():
    out, D = _pair()
    out["coarse"] = None
    with pytest.raises(ValueError, match="coarse"):
        loss_c(out, D)
    with pytest.raises(ValueError, match="coarse"):
        loss_fc(out, D)
    loss_f(out, D)  # L_f does not need it


def test_zero_sparse_and_zero_valid_give_finite_zero_terms():
    out, D = _pair()
    D["sparse"] = torch.zeros_like(D["sparse"])
    out["T_t_to_s"] = out["T_t_to_s"].clone()
    out["T_t_to_s"][:, 2, 3] = -100.0  # every point ends up behind the source camera: no valid pixel
    total, t = loss_fc(out, D, return_terms=True)
    for k in ("sd", "ph", "csd", "cph"):
        assert t[k].item() == 0.0, k
    assert torch.isfinite(total)
    torch.testing.assert_close(total, defaults.W_SM * loss_sm(out["depth"]))
    total.backward()
    assert torch.isfinite(out["depth"].grad).all() and torch.isfinite(out["coarse"].grad).all()


def test_exclude_sparse_drops_lidar_pixels_from_photometric_mask():
    out, D = _pair(batch=1)
    warped, valid = warp(D["image_prev"], out["depth"], out["T_t_to_s"], D["K"])
    keep = valid * (D["sparse"] <= 0)
    expected = (warped - D["image"]).abs().mean(dim=1, keepdim=True)[keep.bool()].mean()
    _, t = loss_f(out, D, alpha=0.0, exclude_sparse=True, return_terms=True)
    torch.testing.assert_close(t["ph"], expected)
    _, t_all = loss_f(out, D, alpha=0.0, exclude_sparse=False, return_terms=True)
    assert not torch.isclose(t_all["ph"], expected)


def test_multiscale_is_mean_of_pyramid_levels():
    out, D = _pair(batch=1, h=12, w=16)
    full = _ph(out["depth"], out, D)
    half_out = {"T_t_to_s": out["T_t_to_s"]}
    half_D = {
        "image_prev": F.avg_pool2d(D["image_prev"], 2),
        "image": F.avg_pool2d(D["image"], 2),
        "K": resize_intrinsics(D["K"], 0.5, 0.5),
    }
    half = _ph(F.avg_pool2d(out["depth"], 2), half_out, half_D)
    _, t = loss_f(out, D, num_scales=2, return_terms=True)
    torch.testing.assert_close(t["ph"], (full + half) / 2)


def test_identity_warp_of_same_image_has_zero_photometric_loss():
    out, D = _pair(batch=1)
    D["image_prev"] = D["image"]
    out["T_t_to_s"] = torch.eye(4, dtype=DT)[None]
    for scales in (1, 2):
        _, t = loss_f(out, D, num_scales=scales, return_terms=True)
        assert t["ph"].item() == pytest.approx(0.0, abs=1e-7)


def test_second_order_gradient_through_loss_f():
    out, D = _pair(batch=1, h=8, w=9)
    vec = torch.tensor([[0.01, 0.0, -0.01, 0.05, 0.02, 0.1]], dtype=DT, requires_grad=True)
    out["T_t_to_s"] = pose_vec_to_mat(vec)
    (g_d, g_v) = torch.autograd.grad(loss_f(out, D), (out["depth"], vec), create_graph=True)
    (h,) = torch.autograd.grad(g_d.square().sum() + g_v.square().sum(), vec)
    assert torch.isfinite(h).all() and h.abs().sum() > 0


def test_image_range_is_checked():
    out, D = _pair(batch=1)
    D["image"] = D["image"] * 255
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        loss_f(out, D)
    loss_f(out, D, check_image_range=False)


def test_split_loss_kwargs_routes_each_keyword_to_the_losses_that_take_it():
    from metacomp_lite.method.losses import split_loss_kwargs

    f_kw, c_kw, lam = split_loss_kwargs({"w_sd": 2.0, "w_cph": 3.0, "alpha": 0.5, "lam": 0.3})
    assert f_kw == {"w_sd": 2.0, "alpha": 0.5} and c_kw == {"w_cph": 3.0, "alpha": 0.5} and lam == 0.3
    assert split_loss_kwargs(None) == ({}, {}, defaults.LAMBDA_C)
    with pytest.raises(ValueError, match="w_typo"):
        split_loss_kwargs({"w_typo": 1.0})


def test_split_loss_kwargs_gives_loss_fc_its_parts():
    """L_{f+c} with one dict equals L_f + lam L_c with the routed dicts (the routing loses nothing)."""
    from metacomp_lite.method.losses import split_loss_kwargs

    torch.manual_seed(0)
    D = {"image_prev": torch.rand(1, 3, 16, 24), "image": torch.rand(1, 3, 16, 24),
         "sparse": (torch.rand(1, 1, 16, 24) < 0.3) * 5.0, "K": torch.tensor([[[20.0, 0, 12], [0, 20.0, 8], [0, 0, 1]]])}
    out = {"depth": 1 + 4 * torch.rand(1, 1, 16, 24), "coarse": 1 + 4 * torch.rand(1, 1, 16, 24),
           "T_t_to_s": torch.eye(4)[None].clone()}
    out["T_t_to_s"][0, 0, 3] = 0.1
    kw = {"w_sd": 0.5, "w_ph": 3.0, "w_csd": 2.0, "w_cph": 0.7, "alpha": 0.6, "lam": 0.25}
    f_kw, c_kw, lam = split_loss_kwargs(kw)
    torch.testing.assert_close(loss_fc(out, D, **kw), loss_f(out, D, **f_kw) + lam * loss_c(out, D, **c_kw))


# ---------------------------------------------------------------------------------------------------------
# monodepth2's photometric options: auto-mask and minimum reprojection (off by default)
# ---------------------------------------------------------------------------------------------------------
def _two_sources(batch=2, h=10, w=12):
    out, D = _pair(batch=batch, h=h, w=w)
    g = _gen(11)
    D["image_next"] = torch.rand(batch, 3, h, w, dtype=DT, generator=g)
    # a larger sideways motion than I_{t-1}'s, so that the two sources' in-view masks differ
    out["T_t_to_next"] = pose_vec_to_mat(torch.tensor([[-0.02, 0.01, 0.0, -0.4, 0.05, -0.1]], dtype=DT).expand(batch, 6))
    return out, D


def _errors(depth, src, T, D, alpha):
    from metacomp_lite.method.losses import photometric_error

    warped, valid = warp(src, depth, T, D["K"])
    return photometric_error(warped, D["image"], alpha=alpha), valid


@pytest.mark.parametrize("alpha", [0.0, defaults.SSIM_ALPHA])
def test_min_reprojection_is_the_elementwise_min_of_the_two_single_source_errors(alpha):
    out, D = _two_sources()
    P = out["depth"]
    e_prev, v_prev = _errors(P, D["image_prev"], out["T_t_to_s"], D, alpha)
    e_next, v_next = _errors(P, D["image_next"], out["T_t_to_next"], D, alpha)
    assert (v_prev != v_next).any()  # the case that needs the union mask is exercised
    inf = torch.full_like(e_prev, float("inf"))
    both = torch.minimum(torch.where(v_prev > 0, e_prev, inf), torch.where(v_next > 0, e_next, inf))
    union = torch.maximum(v_prev, v_next)
    expected = torch.stack([both[i][union[i] > 0].mean() for i in range(P.shape[0])]).mean()
    _, t = loss_f(out, D, alpha=alpha, min_reprojection=True, return_terms=True)
    torch.testing.assert_close(t["ph"], expected)
    # never above either single-source loss on the pixels both see
    _, t_prev = loss_f(out, D, alpha=alpha, return_terms=True)
    assert t["ph"] < t_prev["ph"]


def test_min_reprojection_with_the_same_source_twice_is_the_single_source_loss():
    out, D = _pair()
    D["image_next"], out["T_t_to_next"] = D["image_prev"], out["T_t_to_s"]
    _, t1 = loss_f(out, D, return_terms=True)
    _, t2 = loss_f(out, D, min_reprojection=True, return_terms=True)
    torch.testing.assert_close(t2["ph"], t1["ph"])
    g1 = torch.autograd.grad(loss_f(out, D), out["depth"])[0]
    g2 = torch.autograd.grad(loss_f(out, D, min_reprojection=True), out["depth"])[0]
    torch.testing.assert_close(g2, g1)


def test_min_reprojection_needs_the_next_frame():
    out, D = _pair()
    with pytest.raises(ValueError, match="image_next"):
        loss_f(out, D, min_reprojection=True)


@pytest.mark.parametrize("min_reprojection", [False, True])
def test_auto_mask_keeps_a_pixel_iff_its_warped_error_is_below_the_identity_error(min_reprojection):
    from metacomp_lite.method.losses import photometric_error

    out, D = _two_sources()
    P, a = out["depth"], defaults.SSIM_ALPHA
    e_prev, v_prev = _errors(P, D["image_prev"], out["T_t_to_s"], D, a)
    ident = photometric_error(D["image_prev"], D["image"], alpha=a)
    err, valid = e_prev, v_prev
    if min_reprojection:
        e_next, v_next = _errors(P, D["image_next"], out["T_t_to_next"], D, a)
        inf = torch.full_like(e_prev, float("inf"))
        err = torch.minimum(torch.where(v_prev > 0, e_prev, inf), torch.where(v_next > 0, e_next, inf))
        valid = torch.maximum(v_prev, v_next)
        ident = torch.minimum(ident, photometric_error(D["image_next"], D["image"], alpha=a))
    keep = (valid > 0) & (err < ident)
    assert keep.any() and ((valid > 0) & ~keep).any()  # the mask drops some in-view pixels and keeps others
    expected = torch.stack([err[i][keep[i]].mean() for i in range(P.shape[0])]).mean()
    _, t = loss_f(out, D, auto_mask=True, min_reprojection=min_reprojection, return_terms=True)
    torch.testing.assert_close(t["ph"], expected)


def test_auto_mask_drops_a_static_scene_seen_by_a_static_camera():
    out, D = _pair(batch=1)
    D["image_prev"] = D["image"].clone()
    out["T_t_to_s"] = torch.eye(4, dtype=DT)[None]
    _, t = loss_f(out, D, auto_mask=True, return_terms=True)
    assert t["ph"].item() == 0.0  # warped error = identity error everywhere: no pixel kept, no gradient
    assert torch.autograd.grad(loss_f(out, D, auto_mask=True, w_sd=0, w_sm=0), out["depth"])[0].abs().max() == 0
