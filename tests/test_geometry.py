"""Properties of metacomp_lite.method.geometry: Rodrigues, projection, warping, intrinsics bookkeeping."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scipy.spatial.transform import Rotation

from metacomp_lite.method.geometry import (
    backproject,
    crop_intrinsics,
    invert_pose,
    pose_vec_to_mat,
    project,
    relative_pose,
    resize_intrinsics,
    scale_intrinsics_to,
    warp,
)

DT = torch.float64


def _K(fx=50.0, fy=52.0, cx=23.7, cy=19.4, batch=1, dtype=DT):
    K = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=dtype)
    return K.expand(batch, 3, 3).clone()


def _rigid(omega, t):
    """Independent numpy construction of [R|t] via scipy."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(omega).as_matrix()
    T[:3, 3] = t
    return T


# ---------------------------------------------------------------------------------------------------------
# pose_vec_to_mat
# ---------------------------------------------------------------------------------------------------------
def test_pose_vec_matches_scipy_and_is_rigid():
    rng = np.random.default_rng(0)
    omega = rng.normal(size=(16, 3)) * rng.uniform(0.0, 3.0, size=(16, 1))
    omega[0] = 0.0
    omega[1] = [3e-3, -2e-3, 5e-3]  # inside the Taylor branch
    omega[2] = [6e-3, 8e-3, 0.0]  # just above the switch (|w| = 1e-2)
    t = rng.normal(size=(16, 3))
    vec = torch.tensor(np.concatenate([omega, t], axis=1), dtype=DT)
    M = pose_vec_to_mat(vec).numpy()
    R = M[:, :3, :3]
    np.testing.assert_allclose(R, Rotation.from_rotvec(omega).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(M[:, :3, 3], t, atol=0)
    np.testing.assert_array_equal(M[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (16, 1)))
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.tile(np.eye(3), (16, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_pose_vec_zero_is_identity_float32():
    M = pose_vec_to_mat(torch.zeros(2, 6))
    assert M.dtype == torch.float32
    torch.testing.assert_close(M, torch.eye(4).expand(2, 4, 4), atol=0, rtol=0)


def test_pose_vec_gradient_and_hessian_at_zero():
    # d/dw sum(W * R(w)) at w = 0 is given by the skew generators: R ~ I + [w]_x.
    W = torch.randn(3, 3, dtype=DT, generator=torch.Generator().manual_seed(1))
    vec = torch.zeros(1, 6, dtype=DT, requires_grad=True)
    (g,) = torch.autograd.grad((pose_vec_to_mat(vec)[0, :3, :3] * W).sum(), vec, create_graph=True)
    expected = torch.stack([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
    assert torch.isfinite(g).all()
    torch.testing.assert_close(g[0, :3], expected)
    (h,) = torch.autograd.grad(g.square().sum(), vec)
    assert torch.isfinite(h).all()
    # float32 too: no NaN in value or gradient at exactly zero
    v32 = torch.zeros(1, 6, requires_grad=True)
    (g32,) = torch.autograd.grad(pose_vec_to_mat(v32).sum(), v32)
    assert torch.isfinite(g32).all()


def test_pose_vec_gradcheck_small_and_large_angles():
    vec = torch.tensor(
        [[0.0, 0.0, 0.0, 0.1, 0.2, 0.3], [1e-3, -2e-3, 4e-3, 0.0, 0.0, 0.0], [0.4, -1.1, 0.7, 1.0, -1.0, 2.0]],
        dtype=DT,
        requires_grad=True,
    )
    assert torch.autograd.gradcheck(pose_vec_to_mat, (vec,))
    assert torch.autograd.gradgradcheck(pose_vec_to_mat, (vec,))


# ---------------------------------------------------------------------------------------------------------
# poses from camera-to-world, projection round trip
# ---------------------------------------------------------------------------------------------------------
def test_invert_and_relative_pose_move_world_points_correctly():
    rng = np.random.default_rng(2)
    pose_t = _rigid(rng.normal(size=3) * 0.3, rng.normal(size=3))
    pose_s = _rigid(rng.normal(size=3) * 0.3, rng.normal(size=3))
    np.testing.assert_allclose(invert_pose(pose_t) @ pose_t, np.eye(4), atol=1e-12)
    X_w = np.concatenate([rng.normal(size=(3, 5)), np.ones((1, 5))])
    X_t = np.linalg.inv(pose_t) @ X_w
    X_s = np.linalg.inv(pose_s) @ X_w
    T = relative_pose(pose_t, pose_s)
    np.testing.assert_allclose(T @ X_t, X_s, atol=1e-12)
    # torch, batched, same answer
    Tt = relative_pose(torch.tensor(pose_t)[None], torch.tensor(pose_s)[None])
    assert torch.is_tensor(Tt) and Tt.shape == (1, 4, 4)
    np.testing.assert_allclose(Tt[0].numpy(), T, atol=1e-12)
    np.testing.assert_allclose(invert_pose(torch.tensor(pose_t)).numpy(), np.linalg.inv(pose_t), atol=1e-12)


def test_backproject_project_round_trip():
    g = torch.Generator().manual_seed(3)
    depth = torch.rand(2, 1, 5, 7, dtype=DT, generator=g) * 10 + 0.5
    K = _K(batch=2)
    pts = backproject(depth, K)
    assert pts.shape == (2, 3, 35)
    torch.testing.assert_close(pts[:, 2], depth.reshape(2, 35))
    # pixel (u=4, v=2) is column index 2*7+4; X = (u-cx)/fx * z
    i = 2 * 7 + 4
    torch.testing.assert_close(pts[0, 0, i], (4 - 23.7) / 50.0 * depth[0, 0, 2, 4])
    torch.testing.assert_close(pts[0, 1, i], (2 - 19.4) / 52.0 * depth[0, 0, 2, 4])
    uv, z = project(pts, K)
    v, u = torch.meshgrid(torch.arange(5, dtype=DT), torch.arange(7, dtype=DT), indexing="ij")
    torch.testing.assert_close(uv[:, 0], u.reshape(1, -1).expand(2, -1))
    torch.testing.assert_close(uv[:, 1], v.reshape(1, -1).expand(2, -1))
    torch.testing.assert_close(z, depth.reshape(2, 1, 35))


# ---------------------------------------------------------------------------------------------------------
# warp
# ---------------------------------------------------------------------------------------------------------
def test_identity_pose_reproduces_source():
    g = torch.Generator().manual_seed(4)
    src = torch.rand(2, 3, 9, 11, generator=g)
    depth = torch.rand(2, 1, 9, 11, generator=g) * 20 + 1
    warped, valid = warp(src, depth, torch.eye(4).expand(2, 4, 4), _K(batch=2, dtype=torch.float32))
    inner = (slice(None), slice(None), slice(1, -1), slice(1, -1))
    torch.testing.assert_close(warped[inner], src[inner], atol=1e-5, rtol=0)
    assert valid[inner].eq(1).all()


def test_integer_pixel_shift_checks_align_corners():
    # Fronto-parallel depth Z and translation t_x = Z/fx move every pixel exactly one column right:
    # warped(u, v) = src(u + 1, v). A half-pixel convention error would break this.
    src = torch.rand(1, 1, 6, 8, dtype=DT, generator=torch.Generator().manual_seed(5))
    Z, fx = 3.0, 50.0
    T = torch.eye(4, dtype=DT)[None].clone()
    T[0, 0, 3] = Z / fx
    warped, valid = warp(src, torch.full((1, 1, 6, 8), Z, dtype=DT), T, _K(fx=fx))
    torch.testing.assert_close(warped[..., :-1], src[..., 1:], atol=1e-10, rtol=0)
    # column W-2 lands on u = W-1 and row 0 on v = 0 exactly: round-off puts them a hair either side of the border
    # (which side depends on the CPU's kernels); the border tolerance keeps them inside on every machine
    assert valid[..., :-1].eq(1).all() and valid[..., -1].eq(0).all()


def test_border_decision_survives_round_off():
    # samples a round-off outside the image are inside; a sample a whole pixel outside is not, at any tolerance
    src = torch.rand(1, 1, 4, 5, dtype=DT, generator=torch.Generator().manual_seed(6))
    Z, fx = 2.0, 40.0
    for off in (-1e-6, 0.0, 1e-6):  # tiny shifts of the whole image: every pixel stays inside
        T = torch.eye(4, dtype=DT)[None].clone()
        T[0, 0, 3] = off * Z / fx
        T[0, 1, 3] = off * Z / fx
        _, valid = warp(src, torch.full((1, 1, 4, 5), Z, dtype=DT), T, _K(fx=fx, fy=fx))
        assert valid.eq(1).all(), off
    T = torch.eye(4, dtype=DT)[None].clone()
    T[0, 1, 3] = -1.0 * Z / fx  # one row up: the top row samples v = -1
    _, valid = warp(src, torch.full((1, 1, 4, 5), Z, dtype=DT), T, _K(fx=fx, fy=fx))
    assert valid[..., 0, :].eq(0).all() and valid[..., 1:, :].eq(1).all()
    _, strict = warp(src, torch.full((1, 1, 4, 5), Z, dtype=DT), T, _K(fx=fx, fy=fx), border_tol=0.0)
    assert (strict <= valid).all()  # without the tolerance, row 1 (v = 0 up to round-off) may fall either side


def _texture(x, y):
    """Smooth 3-channel texture of plane coordinates (metres) -> (3, ...) in [0.1, 0.9]."""
    k = 2 * np.pi / 1.0
    return np.stack(
        [
            0.5 + 0.2 * np.sin(k * x + 0.5 * y + c) + 0.2 * np.cos(0.8 * k * y - 0.3 * x + 2 * c)
            for c in (0.0, 1.0, 2.0)
        ]
    )


def _render_plane(u, v, K, R, t, Z):
    """Image of the plane z_t = Z (target-camera coordinates) seen by a camera with X_cam = R X_t + t."""
    Kinv = np.linalg.inv(K)
    rays = Kinv @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])  # camera-frame directions
    origin = -R.T @ t  # camera centre in target coordinates
    dirs = R.T @ rays
    lam = (Z - origin[2]) / dirs[2]
    pts = origin[:, None] + lam * dirs
    return _texture(pts[0], pts[1]).reshape(3, *u.shape)


def test_warp_reproduces_analytic_plane_between_two_views():
    H, W, Z = 40, 48, 4.0
    K = np.array([[50.0, 0.0, 23.7], [0.0, 52.0, 19.4], [0.0, 0.0, 1.0]])
    T = _rigid(np.array([0.01, -0.02, 0.015]), np.array([0.3, -0.1, 0.2]))  # target -> source
    R, t = T[:3, :3], T[:3, 3]
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    tgt = _render_plane(u, v, K, np.eye(3), np.zeros(3), Z)
    src = _render_plane(u, v, K, R, t, Z)

    # Bilinear interpolation error of a C^2 function on a unit grid is <= (max|f_uu| + max|f_vv|) / 8.
    # Bound the second derivatives of the source image by central differences on a 1/4-pixel grid.
    vf, uf = np.mgrid[0 : H - 1 : 0.25, 0 : W - 1 : 0.25]
    h = 1e-3
    f0 = _render_plane(uf, vf, K, R, t, Z)
    f_uu = (_render_plane(uf + h, vf, K, R, t, Z) - 2 * f0 + _render_plane(uf - h, vf, K, R, t, Z)) / h**2
    f_vv = (_render_plane(uf, vf + h, K, R, t, Z) - 2 * f0 + _render_plane(uf, vf - h, K, R, t, Z)) / h**2
    bound = 1.1 * (np.abs(f_uu).max() + np.abs(f_vv).max()) / 8.0
    assert bound < 0.05  # the texture is smooth enough for the test to mean something

    src_t = torch.tensor(src)[None]
    depth = torch.full((1, 1, H, W), Z, dtype=DT)
    warped, valid = warp(src_t, depth, torch.tensor(T)[None], torch.tensor(K)[None])
    mask = valid[0, 0].numpy().astype(bool)
    mask[[0, -1], :] = False
    mask[:, [0, -1]] = False
    assert mask.mean() > 0.6
    err = np.abs(warped[0].numpy() - tgt)[:, mask]
    assert err.max() <= bound, (err.max(), bound)
    # The test can fail: without the pose the images differ by far more than the bound.
    unwarped, _ = warp(src_t, depth, torch.eye(4, dtype=DT)[None], torch.tensor(K)[None])
    assert np.abs(unwarped[0].numpy() - tgt)[:, mask].max() > 3 * bound


def test_valid_mask_rules():
    src = torch.rand(1, 1, 5, 6, dtype=DT)
    depth = torch.full((1, 1, 5, 6), 2.0, dtype=DT)
    depth[0, 0, 2, 3] = 0.0  # no depth -> invalid
    T = torch.eye(4, dtype=DT)[None].clone()
    _, valid = warp(src, depth, T, _K(cx=2.5, cy=2.0))
    assert valid[0, 0, 2, 3] == 0 and valid.sum() == 29
    T[0, 2, 3] = -5.0  # everything behind the source camera
    _, valid = warp(src, depth, T, _K(cx=2.5, cy=2.0))
    assert valid.sum() == 0
    assert set(valid.unique().tolist()) <= {0.0, 1.0}


def test_crop_with_adjusted_K_equals_crop_of_full_warp():
    g = torch.Generator().manual_seed(6)
    H, W, top, left, h, w = 20, 24, 3, 5, 12, 14
    src = torch.rand(1, 3, H, W, dtype=DT, generator=g)
    depth = 3 + F.interpolate(torch.rand(1, 1, 4, 5, dtype=DT, generator=g), size=(H, W), mode="bilinear", align_corners=False)
    K = _K(fx=30.0, fy=31.0, cx=11.2, cy=9.6)
    T = pose_vec_to_mat(torch.tensor([[0.01, -0.015, 0.02, 0.08, -0.05, 0.1]], dtype=DT))
    full, full_valid = warp(src, depth, T, K)
    sl = (slice(None), slice(None), slice(top, top + h), slice(left, left + w))
    cw, cvalid = warp(src[sl], depth[sl], T, crop_intrinsics(K, top, left))
    _, inside = warp(src[sl], depth[sl], T, crop_intrinsics(K, top, left), border_tol=0.0)
    assert cvalid.mean() > 0.5
    assert full_valid[sl][cvalid.bool()].eq(1).all()
    m = inside.bool().expand_as(cw)  # strictly inside the crop: the same bilinear sample as the full image's
    torch.testing.assert_close(cw[m], full[sl][m], atol=1e-10, rtol=0)
    # within the border tolerance of the crop's edge, the sample is the edge pixel's: off by <= tol x its gradient
    m = cvalid.bool().expand_as(cw)
    torch.testing.assert_close(cw[m], full[sl][m], atol=1e-3, rtol=0)


def _blob_centroid(img):
    img = img / img.sum()
    v, u = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    return float((img * u).sum()), float((img * v).sum())


@pytest.mark.parametrize("new_size", [(30, 40), (45, 100)])
def test_resize_intrinsics_matches_image_resize(new_size):
    H0, W0 = 60, 80
    K = np.array([[70.0, 0.0, 41.3], [0.0, 68.0, 28.9], [0.0, 0.0, 1.0]])
    X = np.array([0.3, -0.2, 3.0])
    u0, v0 = (K @ X)[:2] / X[2]
    v, u = np.mgrid[0:H0, 0:W0].astype(np.float64)
    blob = np.exp(-((u - u0) ** 2 + (v - v0) ** 2) / (2 * 4.0**2))
    H1, W1 = new_size
    resized = F.interpolate(
        torch.tensor(blob)[None, None], size=new_size, mode="bilinear", align_corners=False, antialias=True
    )[0, 0].numpy()
    uc, vc = _blob_centroid(resized)
    sx, sy = W1 / W0, H1 / H0
    K1 = resize_intrinsics(K, sx, sy)
    u1, v1 = (K1 @ X)[:2] / X[2]
    assert abs(u1 - uc) < 0.02 and abs(v1 - vc) < 0.02, (u1, uc, v1, vc)
    # the naive "multiply cx by the factor" would be off by 0.5 (s - 1) pixels
    assert abs(K[0, 2] * sx - K1[0, 2]) == pytest.approx(abs(0.5 * (sx - 1)))
    # scale_intrinsics_to is the same operation
    np.testing.assert_allclose(scale_intrinsics_to(K, (H0, W0), (H1, W1)), K1, atol=1e-12)
    # and project() agrees with the hand projection
    uv, _ = project(torch.tensor(X)[None, :, None], torch.tensor(K1)[None])
    np.testing.assert_allclose(uv[0, :, 0].numpy(), [u1, v1], atol=1e-10)


def test_intrinsics_helpers_keep_kind_shape_and_input():
    Kn = np.array([[10.0, 0.0, 5.0], [0.0, 11.0, 4.0], [0.0, 0.0, 1.0]], dtype=np.float32)
    Kc = crop_intrinsics(Kn, top=2, left=3)
    assert isinstance(Kc, np.ndarray) and Kc.dtype == np.float32 and Kc.shape == (3, 3)
    np.testing.assert_allclose(Kc, [[10, 0, 2], [0, 11, 2], [0, 0, 1]])
    assert Kn[0, 2] == 5.0  # input untouched
    Kt = torch.tensor(Kn).expand(2, 3, 3)
    Kr = resize_intrinsics(Kt, 2.0, 0.5)
    assert torch.is_tensor(Kr) and Kr.shape == (2, 3, 3) and Kr.dtype == torch.float32
    torch.testing.assert_close(Kr[1], torch.tensor([[20.0, 0, 10.5], [0, 5.5, 1.75], [0, 0, 1]]))
    with pytest.raises(ValueError):
        crop_intrinsics(np.eye(4), 1, 1)
    with pytest.raises(ValueError):
        resize_intrinsics(Kn, 0.0, 1.0)


def test_warp_double_backward():
    # MAML differentiates the inner gradient again: the second-order term through grid_sample must exist.
    g = torch.Generator().manual_seed(7)
    src = torch.rand(1, 3, 6, 7, dtype=DT, generator=g)
    tgt = torch.rand(1, 3, 6, 7, dtype=DT, generator=g)
    depth = (2 + torch.rand(1, 1, 6, 7, dtype=DT, generator=g)).requires_grad_()
    vec = torch.tensor([[0.02, -0.01, 0.01, 0.05, 0.02, -0.03]], dtype=DT, requires_grad=True)
    K = _K(fx=6.0, fy=6.0, cx=3.1, cy=2.4)

    def loss(vec, depth):
        w, valid = warp(src, depth, pose_vec_to_mat(vec), K)
        return (((w - tgt) ** 2) * valid).mean()

    g_vec, g_depth = torch.autograd.grad(loss(vec, depth), (vec, depth), create_graph=True)
    h_vec, h_depth = torch.autograd.grad(g_vec.square().sum() + g_depth.square().sum(), (vec, depth))
    for x in (h_vec, h_depth):
        assert torch.isfinite(x).all() and x.abs().sum() > 0
    assert torch.autograd.gradgradcheck(loss, (vec, depth))
