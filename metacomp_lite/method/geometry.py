"""Camera geometry: poses, back-projection, projection, inverse warping and intrinsics bookkeeping.

Conventions (docs/architecture.md):

* Depth is in metres, ``(B,1,H,W)``; ``0`` means "no measurement".
* ``K`` is ``(B,3,3)`` in pixels with ``[0, 0, 1]`` as its last row.
* Integer pixel coordinates are pixel *centres*: pixel ``(u, v)`` is column ``u``, row ``v`` and the centre of
  the top-left pixel is ``(0, 0)``. Sampling therefore uses ``grid_sample(..., align_corners=True)`` with
  ``x_norm = 2u/(W-1) - 1``.
* ``T_t_to_s`` maps 3-D points of the target camera into the source camera, ``X_s = T_t_to_s @ X_t``.
  From camera-to-world poses, ``T_t_to_s = inv(pose_s) @ pose_t`` (:func:`relative_pose`).
* A pose vector is ``(B,6)``: axis-angle ``omega`` (radians) then translation ``t`` (metres).

Everything that takes tensors is differentiable (to second order: MAML differentiates through
:func:`warp` twice) and device-agnostic (new tensors are created on the inputs' device and dtype).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

__all__ = [
    "pose_vec_to_mat",
    "backproject",
    "project",
    "warp",
    "crop_intrinsics",
    "resize_intrinsics",
    "scale_intrinsics_to",
    "invert_pose",
    "relative_pose",
    "pixel_grid",
]

# Below this squared angle the Rodrigues coefficients use their Taylor series (error ~ theta^6/5040,
# i.e. < 1e-14 at the switch), which keeps value, gradient and Hessian finite at omega = 0.
_SMALL_ANGLE_SQ = 1e-4


# ----------------------------------------------------------------------------------------------------------
# Poses
# ----------------------------------------------------------------------------------------------------------
def _skew(w: torch.Tensor) -> torch.Tensor:
    """(B,3) -> (B,3,3) cross-product matrices [w]_x, so that [w]_x @ v = w x v."""
    zero = torch.zeros_like(w[:, 0])
    w1, w2, w3 = w[:, 0], w[:, 1], w[:, 2]
    rows = [
        torch.stack([zero, -w3, w2], dim=-1),
        torch.stack([w3, zero, -w1], dim=-1),
        torch.stack([-w2, w1, zero], dim=-1),
    ]
    return torch.stack(rows, dim=-2)


def pose_vec_to_mat(vec: torch.Tensor) -> torch.Tensor:
    """Convert axis-angle + translation vectors into rigid 4x4 transforms (Rodrigues' formula).

    ``R = I + A [w]_x + B [w]_x^2`` with ``A = sin(th)/th`` and ``B = (1 - cos(th))/th^2``, ``th = |w|``.
    ``B`` is evaluated as ``0.5 * (sin(th/2)/(th/2))^2`` (no cancellation) and both coefficients switch to
    their Taylor series for ``th^2 < 1e-4``, so the value, the gradient and the second derivative are finite
    (and exact to float precision) at ``w = 0``.

    Args:
        vec: ``(B,6)`` tensor: axis-angle ``w`` (radians, ``|w|`` = rotation angle) then translation ``t``
            (metres).

    Returns:
        ``(B,4,4)`` tensor ``[[R(w), t], [0, 0, 0, 1]]`` with the dtype and device of ``vec``.
    """
    if not torch.is_tensor(vec) or vec.dim() != 2 or vec.shape[-1] != 6:
        raise ValueError(f"pose_vec_to_mat: expected a (B,6) tensor, got {getattr(vec, 'shape', type(vec))}")
    w, t = vec[:, :3], vec[:, 3:]
    th2 = (w * w).sum(dim=-1)  # (B,)
    small = th2 < _SMALL_ANGLE_SQ
    # Large-angle branch on a "safe" angle so that neither branch ever produces inf/NaN gradients.
    th2_safe = torch.where(small, torch.ones_like(th2), th2)
    th_safe = torch.sqrt(th2_safe)
    half = 0.5 * th_safe
    a_big = torch.sin(th_safe) / th_safe
    b_big = 0.5 * (torch.sin(half) / half) ** 2
    a_small = 1.0 - th2 / 6.0 + th2 * th2 / 120.0
    b_small = 0.5 - th2 / 24.0 + th2 * th2 / 720.0
    a = torch.where(small, a_small, a_big)[:, None, None]
    b = torch.where(small, b_small, b_big)[:, None, None]
    k = _skew(w)
    eye = torch.eye(3, dtype=vec.dtype, device=vec.device).expand_as(k)
    rot = eye + a * k + b * (k @ k)
    top = torch.cat([rot, t[:, :, None]], dim=-1)  # (B,3,4)
    bottom = torch.zeros_like(top[:, :1, :])
    bottom = bottom + torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=vec.dtype, device=vec.device)
    return torch.cat([top, bottom], dim=-2)


def invert_pose(T):
    """Rigid inverse of a 4x4 transform: ``[R t; 0 1]^-1 = [R^T, -R^T t; 0 1]``.

    Args:
        T: ``(4,4)`` or ``(B,4,4)``, torch tensor or numpy array, a rigid transform (rotation block
            orthonormal; not checked).

    Returns:
        Same shape and kind as ``T``.
    """
    _check_square(T, 4, "invert_pose")
    if torch.is_tensor(T):
        rot_t = T[..., :3, :3].transpose(-1, -2)
        trans = -(rot_t @ T[..., :3, 3:])
        top = torch.cat([rot_t, trans], dim=-1)
        bottom = torch.zeros_like(T[..., 3:, :])
        bottom[..., 0, 3] = 1
        return torch.cat([top, bottom], dim=-2)
    T = np.asarray(T, dtype=np.result_type(np.asarray(T).dtype, np.float32))
    out = np.zeros_like(T)
    rot_t = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = rot_t
    out[..., :3, 3:] = -(rot_t @ T[..., :3, 3:])
    out[..., 3, 3] = 1
    return out


def relative_pose(pose_t, pose_s):
    """Transform from target camera t to source camera s given camera-to-world poses.

    ``X_s = T_t_to_s @ X_t`` with ``T_t_to_s = inv(pose_s) @ pose_t``.

    Args:
        pose_t: ``(4,4)`` or ``(B,4,4)`` camera-to-world pose of the target frame (torch or numpy).
        pose_s: same shape and kind, camera-to-world pose of the source frame.

    Returns:
        ``T_t_to_s`` with the shape and kind of the inputs.
    """
    _check_square(pose_t, 4, "relative_pose(pose_t)")
    _check_square(pose_s, 4, "relative_pose(pose_s)")
    return invert_pose(pose_s) @ pose_t


# ----------------------------------------------------------------------------------------------------------
# Projection
# ----------------------------------------------------------------------------------------------------------
def pixel_grid(height: int, width: int, *, dtype=torch.float32, device=None) -> torch.Tensor:
    """Homogeneous pixel-centre coordinates of an image, row-major.

    Args:
        height: H (pixels).
        width: W (pixels).
        dtype, device: of the result.

    Returns:
        ``(3, H*W)`` tensor of rows ``u`` (column index), ``v`` (row index), ``1``; column ``i`` is pixel
        ``(u, v) = (i % W, i // W)``.
    """
    v, u = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device),
        torch.arange(width, dtype=dtype, device=device),
        indexing="ij",
    )
    return torch.stack([u.reshape(-1), v.reshape(-1), torch.ones_like(u).reshape(-1)], dim=0)


def _batched_K(K: torch.Tensor, batch: int, like: torch.Tensor, name: str) -> torch.Tensor:
    if not torch.is_tensor(K):
        K = torch.as_tensor(np.asarray(K))
    if K.shape == (3, 3):
        K = K.expand(batch, 3, 3)
    if K.dim() != 3 or K.shape[1:] != (3, 3) or K.shape[0] not in (1, batch):
        raise ValueError(f"{name}: expected K of shape (B,3,3) or (3,3) with B={batch}, got {tuple(K.shape)}")
    return K.to(dtype=like.dtype, device=like.device).expand(batch, 3, 3)


def backproject(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Lift every pixel to a 3-D point in its camera: ``X = depth(u,v) * K^-1 [u, v, 1]^T``.

    Args:
        depth: ``(B,1,H,W)`` depth in metres (z along the optical axis).
        K: ``(B,3,3)`` (or ``(3,3)``, shared) intrinsics in pixels.

    Returns:
        ``(B,3,H*W)`` camera-frame points in metres, pixels in row-major order (see :func:`pixel_grid`).
    """
    if not torch.is_tensor(depth) or depth.dim() != 4 or depth.shape[1] != 1:
        raise ValueError(f"backproject: expected depth of shape (B,1,H,W), got {getattr(depth, 'shape', None)}")
    b, _, h, w = depth.shape
    K = _batched_K(K, b, depth, "backproject")
    pix = pixel_grid(h, w, dtype=depth.dtype, device=depth.device)  # (3,N)
    rays = torch.linalg.inv(K) @ pix  # (B,3,N)
    return rays * depth.reshape(b, 1, h * w)


def project(points: torch.Tensor, K: torch.Tensor, *, eps: float = 1e-6):
    """Pinhole projection of camera-frame points.

    Args:
        points: ``(B,3,N)`` camera-frame points in metres.
        K: ``(B,3,3)`` (or ``(3,3)``) intrinsics in pixels.
        eps: the perspective division uses ``max(z, eps)`` (metres) so that points on or behind the image
            plane give finite (meaningless) pixel coordinates and finite gradients; callers mask them with
            the returned ``z``.

    Returns:
        ``(uv, z)``: ``uv`` ``(B,2,N)`` pixel coordinates (pixel-centre convention), ``z`` ``(B,1,N)`` depth
        of the points in this camera (metres, unclamped).
    """
    if not torch.is_tensor(points) or points.dim() != 3 or points.shape[1] != 3:
        raise ValueError(f"project: expected points of shape (B,3,N), got {getattr(points, 'shape', None)}")
    K = _batched_K(K, points.shape[0], points, "project")
    p = K @ points
    z = points[:, 2:3, :]
    uv = p[:, :2, :] / p[:, 2:3, :].clamp(min=eps)
    return uv, z


def _snap_to_border(x: torch.Tensor, hi: float, tol: float) -> torch.Tensor:
    """``x`` (pixels) with the values within ``tol`` outside ``[0, hi]`` moved onto the border; others unchanged.

    The move is a detached offset: the value is the border's, the gradient w.r.t. ``x`` is the identity."""
    if tol <= 0:
        return x
    with torch.no_grad():
        clamped = x.clamp(0.0, hi)
        near = (x != clamped) & ((x - clamped).abs() <= tol)
        offset = torch.where(near, clamped - x, torch.zeros_like(x))
    return x + offset


def warp(
    src_image: torch.Tensor,
    tgt_depth: torch.Tensor,
    T_t_to_s: torch.Tensor,
    K: torch.Tensor,
    *,
    padding_mode: str = "zeros",
    min_depth: float = 1e-3,
    mode: str = "bilinear",
    border_tol: float = 1e-3,
):
    """Inverse-warp a source image into the target view (the paper's ``I_hat_t(P_t, I_{t-1}, T_{t->t-1})``).

    Each target pixel is back-projected with ``tgt_depth``, moved into the source camera with ``T_t_to_s``,
    projected with ``K`` and the source image is sampled there bilinearly
    (``grid_sample(..., align_corners=True)``, ``x_norm = 2u/(W-1) - 1``). Twice differentiable w.r.t. the
    image, the depth, the pose and ``K``.

    Args:
        src_image: ``(B,C,H,W)`` source image (any range; the losses expect [0, 1]).
        tgt_depth: ``(B,1,H,W)`` target depth in metres (0 = unknown; such pixels are invalid).
        T_t_to_s: ``(B,4,4)`` (or ``(B,3,4)``) target-camera -> source-camera transform.
        K: ``(B,3,3)`` (or ``(3,3)``) intrinsics shared by both frames, pixels.
        padding_mode: ``grid_sample`` padding for samples outside the source (``"zeros"``, ``"border"``,
            ``"reflection"``); those pixels are invalid either way.
        min_depth: a pixel is valid only if its point lies more than this far in front of the source camera
            (metres); also the clamp of the perspective division.
        mode: ``grid_sample`` interpolation (``"bilinear"``; ``"nearest"`` is not differentiable in the
            coordinates).
        border_tol: how far (pixels) a sample may fall outside ``[0, W-1] x [0, H-1]`` and still count as inside.
            A sample that lands on the border exactly in exact arithmetic lands a round-off either side of it
            (~1e-5 px in float32, and which side depends on the CPU's kernels); the tolerance makes that decision
            the same on every machine. Such a sample is moved onto the border (its value is the border pixel's;
            the gradient w.r.t. the coordinate passes through unchanged), so no zero padding leaks into it.

    Returns:
        ``(warped, valid)``: ``warped`` ``(B,C,H,W)``; ``valid`` ``(B,1,H,W)`` float in {0, 1}, 1 where the
        projected ``z > min_depth``, ``tgt_depth > 0`` and the sample lies inside the source image
        (``-tol <= u <= W-1+tol``, ``-tol <= v <= H-1+tol``, ``tol = border_tol``). ``valid`` carries no gradient.
    """
    if not torch.is_tensor(src_image) or src_image.dim() != 4:
        raise ValueError(f"warp: expected src_image (B,C,H,W), got {getattr(src_image, 'shape', None)}")
    b, _, h, w = src_image.shape
    if not torch.is_tensor(tgt_depth) or tuple(tgt_depth.shape) != (b, 1, h, w):
        raise ValueError(
            f"warp: expected tgt_depth of shape {(b, 1, h, w)} (same size as src_image), "
            f"got {getattr(tgt_depth, 'shape', None)}"
        )
    if h < 2 or w < 2:
        raise ValueError(f"warp: images must be at least 2x2 pixels, got {h}x{w}")
    if (
        not torch.is_tensor(T_t_to_s)
        or T_t_to_s.dim() != 3
        or T_t_to_s.shape[1:] not in ((4, 4), (3, 4))
        or T_t_to_s.shape[0] not in (1, b)
    ):
        raise ValueError(f"warp: expected T_t_to_s of shape (B,4,4), got {getattr(T_t_to_s, 'shape', None)}")
    T = T_t_to_s.to(dtype=tgt_depth.dtype, device=tgt_depth.device).expand(b, T_t_to_s.shape[1], 4)
    pts_t = backproject(tgt_depth, K)  # (B,3,N)
    pts_s = T[:, :3, :3] @ pts_t + T[:, :3, 3:]
    uv, z = project(pts_s, K, eps=min_depth)
    u = _snap_to_border(uv[:, 0].reshape(b, h, w), w - 1, border_tol)
    v = _snap_to_border(uv[:, 1].reshape(b, h, w), h - 1, border_tol)
    grid = torch.stack([2.0 * u / (w - 1) - 1.0, 2.0 * v / (h - 1) - 1.0], dim=-1)  # (B,H,W,2)
    warped = F.grid_sample(
        src_image, grid.to(src_image.dtype), mode=mode, padding_mode=padding_mode, align_corners=True
    )
    with torch.no_grad():
        valid = (
            (z.reshape(b, 1, h, w) > min_depth)
            & (tgt_depth > 0)
            & (u >= -border_tol)[:, None]
            & (u <= w - 1 + border_tol)[:, None]
            & (v >= -border_tol)[:, None]
            & (v <= h - 1 + border_tol)[:, None]
        ).to(src_image.dtype)
    return warped, valid


# ----------------------------------------------------------------------------------------------------------
# Intrinsics
# ----------------------------------------------------------------------------------------------------------
def _check_square(M, n: int, name: str) -> None:
    shape = tuple(M.shape) if hasattr(M, "shape") else None
    if shape is None or len(shape) not in (2, 3) or shape[-2:] != (n, n):
        raise ValueError(f"{name}: expected a ({n},{n}) or (B,{n},{n}) matrix (torch or numpy), got {shape}")


def _left_multiply(K, S: np.ndarray):
    """Return S @ K for S a (3,3) numpy matrix and K (3,3)/(B,3,3) torch or numpy; same kind as K."""
    if torch.is_tensor(K):
        dtype = K.dtype if K.is_floating_point() else torch.get_default_dtype()
        Kf = K.to(dtype)
        return torch.as_tensor(S, dtype=dtype, device=K.device) @ Kf
    Ka = np.asarray(K)
    dtype = Ka.dtype if np.issubdtype(Ka.dtype, np.floating) else np.float64
    return (S.astype(dtype) @ Ka.astype(dtype)).astype(dtype)


def crop_intrinsics(K, top: float, left: float):
    """Intrinsics of the crop ``image[..., top:, left:]`` (pixel-centre convention): ``cx -= left, cy -= top``.

    Args:
        K: ``(3,3)`` or ``(B,3,3)`` intrinsics (torch or numpy), last row ``[0, 0, 1]``.
        top: rows removed above the crop (pixels).
        left: columns removed left of the crop (pixels).

    Returns:
        New intrinsics, same shape and kind as ``K`` (float; the input is not modified).
    """
    _check_square(K, 3, "crop_intrinsics")
    S = np.array([[1.0, 0.0, -float(left)], [0.0, 1.0, -float(top)], [0.0, 0.0, 1.0]])
    return _left_multiply(K, S)


def resize_intrinsics(K, sx: float, sy: float):
    """Intrinsics after resizing the image by factors ``(sx, sy)`` (new width = sx * old width).

    Exact under the pixel-centre convention (what ``F.interpolate(..., align_corners=False)`` does to the
    image): ``fx *= sx``, ``cx = (cx + 0.5) * sx - 0.5`` (same for y; a skew term scales with ``sx``).

    Args:
        K: ``(3,3)`` or ``(B,3,3)`` intrinsics (torch or numpy), last row ``[0, 0, 1]``.
        sx: horizontal scale factor (> 0).
        sy: vertical scale factor (> 0).

    Returns:
        New intrinsics, same shape and kind as ``K``.
    """
    _check_square(K, 3, "resize_intrinsics")
    if not (sx > 0 and sy > 0):
        raise ValueError(f"resize_intrinsics: scale factors must be > 0, got sx={sx}, sy={sy}")
    sx, sy = float(sx), float(sy)
    S = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    return _left_multiply(K, S)


def scale_intrinsics_to(K, old_size: Sequence[int], new_size: Sequence[int]):
    """Intrinsics after resizing an image from ``old_size = (H0, W0)`` to ``new_size = (H1, W1)``.

    Equivalent to ``resize_intrinsics(K, W1 / W0, H1 / H0)``.

    Args:
        K: ``(3,3)`` or ``(B,3,3)`` intrinsics (torch or numpy).
        old_size: ``(H0, W0)`` pixels.
        new_size: ``(H1, W1)`` pixels.

    Returns:
        New intrinsics, same shape and kind as ``K``.
    """
    if len(old_size) != 2 or len(new_size) != 2 or min(*old_size, *new_size) <= 0:
        raise ValueError(
            f"scale_intrinsics_to: expected positive (H, W) sizes, got old={tuple(old_size)}, new={tuple(new_size)}"
        )
    (h0, w0), (h1, w1) = old_size, new_size
    return resize_intrinsics(K, w1 / w0, h1 / h0)
