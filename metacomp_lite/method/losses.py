"""Self-supervised losses of MetaComp (paper Eq. 1, 4, 5, 6).

* ``L_sd(P, S)``  sparse-depth consistency: squared error on pixels with a sparse (LiDAR) measurement.
* ``L_ph(I_hat, I)`` photometric: ``alpha/2 (1 - SSIM) + (1 - alpha) |I_hat - I|`` on in-view pixels.
* ``L_sm(P)`` second-order smoothness: L1 of the discrete Laplacian-like second differences of depth.
* ``L_f = w_sd L_sd(P_t) + w_ph L_ph(warp(I_{t-1}, P_t)) + w_sm L_sm(P_t)`` (Eq. 4, the outer loss),
  ``L_c = w_csd L_sd(C_t) + w_cph L_ph(warp(I_{t-1}, C_t))`` (Eq. 5), ``L_{f+c} = L_f + lambda L_c`` (Eq. 6).

Every loss is computed **per batch item** (a masked mean over that item's pixels) and then reduced over
the batch with ``reduction="mean"`` (default), ``"sum"`` (Algorithm 1's ``L_in``, a sum over items) or
``"none"`` (a ``(B,)`` tensor). Choices the paper leaves open are listed in
docs/decisions.md. Images are RGB in [0, 1]; depths in metres.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from metacomp_lite.method import defaults
from metacomp_lite.method.geometry import resize_intrinsics, warp

__all__ = ["ssim", "photometric_error", "sd_target", "loss_sd", "loss_ph", "loss_sm", "loss_f", "loss_c", "loss_fc",
           "photometric_term", "split_loss_kwargs", "require_unit_range", "F_WEIGHTS", "C_WEIGHTS", "SHARED_OPTIONS"]

#: The weights of :func:`loss_f` (Eq. 4) and of :func:`loss_c` (Eq. 5), and the options both take.
#: (``w_gt`` and its range ``gt_max_depth``: L_f's supervised diagnostic, off by default.)
F_WEIGHTS = ("w_sd", "w_ph", "w_sm", "w_gt", "gt_max_depth")
C_WEIGHTS = ("w_csd", "w_cph")
SHARED_OPTIONS = ("alpha", "num_scales", "exclude_sparse", "padding_mode", "min_depth", "auto_mask",
                  "min_reprojection")

_REDUCTIONS = ("mean", "sum", "none")


# ----------------------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------------------
def _check_4d(x, name: str, channels: int | None = None) -> None:
    if not torch.is_tensor(x) or x.dim() != 4 or (channels is not None and x.shape[1] != channels):
        want = f"(B,{channels},H,W)" if channels is not None else "(B,C,H,W)"
        raise ValueError(f"{name}: expected a tensor of shape {want}, got {getattr(x, 'shape', type(x))}")


def _reduce(per_item: torch.Tensor, reduction: str) -> torch.Tensor:
    if reduction == "mean":
        return per_item.mean()
    if reduction == "sum":
        return per_item.sum()
    if reduction == "none":
        return per_item
    raise ValueError(f"reduction must be one of {_REDUCTIONS}, got {reduction!r}")


def _masked_item_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per-item mean of ``values`` over ``mask`` (both (B,1,H,W)); 0 (graph-connected) for an empty mask."""
    num = (values * mask).flatten(1).sum(dim=1)
    den = mask.flatten(1).sum(dim=1)
    return num / torch.where(den > 0, den, torch.ones_like(den))


# ----------------------------------------------------------------------------------------------------------
# the three terms
# ----------------------------------------------------------------------------------------------------------
def ssim(x: torch.Tensor, y: torch.Tensor, *, c1: float = 0.01**2, c2: float = 0.03**2) -> torch.Tensor:
    """Per-pixel SSIM (Wang et al. 2004) with a 3x3 box window, monodepth2-style.

    Local means, variances and covariance come from ``avg_pool2d(3, stride=1)`` after reflection padding
    by 1 (so the map has the input's size); population (biased) moments.

    Args:
        x: ``(B,C,H,W)`` image in [0, 1] (H, W >= 2).
        y: same shape.
        c1: stabiliser ``(K1 L)^2`` with ``K1 = 0.01``, ``L = 1`` (dynamic range).
        c2: stabiliser ``(K2 L)^2`` with ``K2 = 0.03``.

    Returns:
        ``(B,C,H,W)`` SSIM map (1 = identical windows; not clamped).
    """
    _check_4d(x, "ssim(x)")
    if x.shape != y.shape:
        raise ValueError(f"ssim: x and y must have the same shape, got {tuple(x.shape)} and {tuple(y.shape)}")
    xp = F.pad(x, (1, 1, 1, 1), mode="reflect")
    yp = F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x = F.avg_pool2d(xp, 3, stride=1)
    mu_y = F.avg_pool2d(yp, 3, stride=1)
    sigma_x = F.avg_pool2d(xp * xp, 3, stride=1) - mu_x * mu_x
    sigma_y = F.avg_pool2d(yp * yp, 3, stride=1) - mu_y * mu_y
    sigma_xy = F.avg_pool2d(xp * yp, 3, stride=1) - mu_x * mu_y
    num = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
    den = (mu_x * mu_x + mu_y * mu_y + c1) * (sigma_x + sigma_y + c2)
    return num / den


def sd_target(D: dict[str, Any]) -> torch.Tensor:
    """The sparse-depth loss's target map of a pair: ``D["sparse_target"]`` when the model was shown only part of
    the points (held-out sparse points, :func:`metacomp_lite.method.augment.augment_triplets`), else ``D["sparse"]``
    (the paper: the input itself). ``(B,1,H,W)`` metres, 0 = no point."""
    target = D.get("sparse_target")
    return D["sparse"] if target is None else target


def loss_sd(pred: torch.Tensor, sparse: torch.Tensor, *, reduction: str = "mean") -> torch.Tensor:
    """Sparse-depth consistency ``L_sd`` (Eq. 1): mean of ``(pred - sparse)^2`` over pixels with sparse > 0.

    The paper writes a squared norm (a sum); a per-item mean keeps the weights independent of image size
    and LiDAR density (see the decisions file).

    Args:
        pred: ``(B,1,H,W)`` predicted depth, metres.
        sparse: ``(B,1,H,W)`` sparse depth, metres, 0 = no measurement.
        reduction: over the batch: ``"mean"`` | ``"sum"`` | ``"none"`` (per-item ``(B,)``).

    Returns:
        Scalar (or ``(B,)``) in metres^2; an item without sparse points contributes 0 (still attached to
        ``pred``'s graph).
    """
    _check_4d(pred, "loss_sd(pred)", 1)
    if sparse.shape != pred.shape:
        raise ValueError(f"loss_sd: sparse must match pred's shape {tuple(pred.shape)}, got {tuple(sparse.shape)}")
    mask = (sparse > 0).to(pred.dtype)
    err = (pred - sparse) ** 2
    return _reduce(_masked_item_mean(err, mask), reduction)


def photometric_error(warped: torch.Tensor, target: torch.Tensor, *,
                      alpha: float = defaults.SSIM_ALPHA) -> torch.Tensor:
    """Per-pixel photometric error ``alpha/2 (1 - SSIM) + (1 - alpha) |warped - target|``, channel mean.

    Args:
        warped, target: ``(B,C,H,W)`` images in [0, 1].
        alpha: SSIM weight (paper: 0.85).

    Returns:
        ``(B,1,H,W)``, dimensionless, >= 0.
    """
    l1 = (warped - target).abs().mean(dim=1, keepdim=True)
    if alpha == 0:
        return l1
    dssim = (1.0 - ssim(warped, target)).clamp(0.0, 2.0).mean(dim=1, keepdim=True)
    return 0.5 * alpha * dssim + (1.0 - alpha) * l1


def loss_ph(
    warped: torch.Tensor,
    target: torch.Tensor,
    valid: torch.Tensor,
    *,
    alpha: float = defaults.SSIM_ALPHA,
    reduction: str = "mean",
) -> torch.Tensor:
    """Photometric loss ``L_ph`` (Eq. 1): ``alpha/2 (1 - SSIM) + (1 - alpha) |warped - target|``.

    Both parts are averaged over the colour channels, then the per-pixel map is averaged over the pixels
    where ``valid`` is set (per item). SSIM windows near an invalid pixel still see its (padded) value;
    only the centre pixel's validity is used, as in monodepth2.

    Args:
        warped: ``(B,C,H,W)`` source image warped into the target view, [0, 1].
        target: ``(B,C,H,W)`` target image, [0, 1].
        valid: ``(B,1,H,W)`` weights in [0, 1] (normally the {0,1} mask from :func:`warp`).
        alpha: SSIM weight (paper: 0.85).
        reduction: over the batch: ``"mean"`` | ``"sum"`` | ``"none"``.

    Returns:
        Scalar (or ``(B,)``), dimensionless; 0 (graph-connected) for an item without valid pixels.
    """
    _check_4d(warped, "loss_ph(warped)")
    if target.shape != warped.shape:
        raise ValueError(f"loss_ph: target must match warped's shape {tuple(warped.shape)}, got {tuple(target.shape)}")
    b, _, h, w = warped.shape
    if tuple(valid.shape) != (b, 1, h, w):
        raise ValueError(f"loss_ph: valid must have shape {(b, 1, h, w)}, got {tuple(valid.shape)}")
    per_pixel = photometric_error(warped, target, alpha=alpha)
    return _reduce(_masked_item_mean(per_pixel, valid.to(per_pixel.dtype)), reduction)


def loss_sm(depth: torch.Tensor, *, reduction: str = "mean") -> torch.Tensor:
    """Second-order smoothness ``L_sm = ||nabla^2 P||_1`` (Eq. 1), Ma et al.'s discretisation.

    On interior pixels, ``|2x(i,j) - x(i,j-1) - x(i,j+1)| + |2x(i,j) - x(i-1,j) - x(i+1,j)|``, averaged over
    the ``(H-2)(W-2)`` interior pixels (and channels) of each item. Not edge-aware. Zero on any plane
    ``a + b u + c v``.

    Args:
        depth: ``(B,C,H,W)`` (normally ``(B,1,H,W)``) depth in metres, H, W >= 3.
        reduction: over the batch: ``"mean"`` | ``"sum"`` | ``"none"``.

    Returns:
        Scalar (or ``(B,)``) in metres.
    """
    _check_4d(depth, "loss_sm(depth)")
    if depth.shape[-1] < 3 or depth.shape[-2] < 3:
        raise ValueError(f"loss_sm: depth must be at least 3x3 pixels, got {tuple(depth.shape[-2:])}")
    c = depth[:, :, 1:-1, 1:-1]
    d_uu = 2 * c - depth[:, :, 1:-1, :-2] - depth[:, :, 1:-1, 2:]
    d_vv = 2 * c - depth[:, :, :-2, 1:-1] - depth[:, :, 2:, 1:-1]
    per_item = (d_uu.abs() + d_vv.abs()).flatten(1).mean(dim=1)
    return _reduce(per_item, reduction)


# ----------------------------------------------------------------------------------------------------------
# photometric term with the warp (shared by L_f and L_c)
# ----------------------------------------------------------------------------------------------------------
def photometric_term(
    depth: torch.Tensor,
    D: dict,
    T_t_to_s: torch.Tensor,
    *,
    alpha: float = defaults.SSIM_ALPHA,
    num_scales: int = 1,
    exclude_sparse: bool = False,
    padding_mode: str = "zeros",
    min_depth: float = 1e-3,
    auto_mask: bool = False,
    min_reprojection: bool = False,
    T_t_to_next: torch.Tensor | None = None,
    reduction: str = "mean",
) -> torch.Tensor:
    """``L_ph(warp(I_{t-1}, depth, T_t_to_s, K), I_t, valid)``, optionally averaged over a pyramid.

    monodepth2's two options (peer facts; both off by default, the paper's single-source loss):
    ``min_reprojection``: the second source ``I_{t+1}`` (``D["image_next"]``, pose ``T_t_to_next``) is warped
    too and each pixel takes the smaller of the two errors (a pixel that warps outside one source takes the
    other's; the mask is the union of the two in-view masks). ``auto_mask``: a pixel is kept only where the
    (minimum) warped error is strictly below the (minimum) error of the *unwarped* source(s) against ``I_t``
    (monodepth2 ``automask``; no tie-breaking noise, so a pixel whose warp changes nothing is dropped): static
    scenes, objects moving with the camera and textureless regions do not pull the depth.

    Scale ``s`` (0 = full resolution) 2x2-average-pools the depth and both images ``s`` times and uses
    ``resize_intrinsics(K, 2^-s, 2^-s)`` (exact for area pooling under the pixel-centre convention); the
    result is the plain mean over scales.

    Args:
        depth: ``(B,1,H,W)`` target depth (P_t or C_t), metres.
        D: pair dict with ``"image_prev"`` (source I_{t-1}), ``"image"`` (target I_t), ``"sparse"``, ``"K"``.
        T_t_to_s: ``(B,4,4)`` target -> source transform.
        alpha: SSIM weight.
        num_scales: pyramid levels (1 = full resolution only, the default).
        exclude_sparse: also drop pixels with a sparse measurement from the photometric mask (Ma et al.).
        padding_mode, min_depth: passed to :func:`metacomp_lite.method.geometry.warp`.
        auto_mask: monodepth2's auto-mask (above).
        min_reprojection: monodepth2's per-pixel minimum over the sources I_{t-1}, I_{t+1} (above); needs
            ``D["image_next"]`` and ``T_t_to_next`` ``(B,4,4)``.
        reduction: over the batch.

    Returns:
        Scalar (or ``(B,)``).
    """
    if num_scales < 1:
        raise ValueError(f"num_scales must be >= 1, got {num_scales}")
    src, tgt, K = D["image_prev"], D["image"], D["K"]
    _check_4d(src, "D['image_prev']")
    if tgt.shape != src.shape:
        raise ValueError(f"D['image'] must match D['image_prev'] {tuple(src.shape)}, got {tuple(tgt.shape)}")
    sources = [(src, T_t_to_s)]
    if min_reprojection:
        if D.get("image_next") is None or T_t_to_next is None:
            raise ValueError("photometric_term(min_reprojection=True) needs D['image_next'] (I_{t+1}) and "
                             "T_t_to_next (a training triplet; online adaptation has no next frame)")
        if D["image_next"].shape != src.shape:
            raise ValueError(f"D['image_next'] must match D['image_prev'] {tuple(src.shape)}, got "
                             f"{tuple(D['image_next'].shape)}")
        sources.append((D["image_next"], T_t_to_next))
    keep = None
    if exclude_sparse:
        keep = (sd_target(D) <= 0).to(depth.dtype)
    terms = []
    for s in range(num_scales):
        if s > 0:
            f = 2**s
            if depth.shape[-2] // f < 2 or depth.shape[-1] // f < 2:
                raise ValueError(f"num_scales={num_scales} too large for a {tuple(depth.shape[-2:])} image")
            d_s, tgt_s = F.avg_pool2d(depth, f), F.avg_pool2d(tgt, f)
            srcs_s = [(F.avg_pool2d(img, f), T) for img, T in sources]
            K_s = resize_intrinsics(K, 1.0 / f, 1.0 / f)
            # a low-res pixel is kept only if its whole window was kept (Ma et al.'s rule)
            keep_s = None if keep is None else (F.avg_pool2d(keep, f) > 1 - 1e-6).to(depth.dtype)
        else:
            d_s, srcs_s, tgt_s, K_s, keep_s = depth, sources, tgt, K, keep
        if not (auto_mask or min_reprojection):  # the paper's loss, computed exactly as before these options
            warped, valid = warp(srcs_s[0][0], d_s, T_t_to_s, K_s, padding_mode=padding_mode, min_depth=min_depth)
            if keep_s is not None:
                valid = valid * keep_s
            terms.append(loss_ph(warped, tgt_s, valid, alpha=alpha, reduction="none"))
            continue
        errors, valids = [], []
        for img, T in srcs_s:
            warped, valid = warp(img, d_s, T, K_s, padding_mode=padding_mode, min_depth=min_depth)
            errors.append(photometric_error(warped, tgt_s, alpha=alpha))
            valids.append(valid)
        # out of view in one source: that source cannot be the minimum (+inf there; the union mask zeroes the rest)
        masked = [torch.where(v > 0, e, torch.full_like(e, float("inf"))) for e, v in zip(errors, valids)]
        reproj = torch.stack(masked, 0).amin(0)
        valid = torch.stack(valids, 0).amax(0)
        reproj = torch.where(valid > 0, reproj, torch.zeros_like(reproj))
        if auto_mask:
            with torch.no_grad():
                identity = torch.stack([photometric_error(img, tgt_s, alpha=alpha) for img, _ in srcs_s], 0).amin(0)
                valid = valid * (reproj.detach() < identity).to(valid.dtype)
        if keep_s is not None:
            valid = valid * keep_s
        terms.append(_reduce(_masked_item_mean(reproj, valid.to(reproj.dtype)), "none"))
    per_item = torch.stack(terms, dim=0).mean(dim=0)
    return _reduce(per_item, reduction)


def _check_pair(out: dict, D: dict, fn: str) -> None:
    for key in ("image_prev", "image", "sparse", "K"):
        if key not in D:
            raise ValueError(f"{fn}: pair dict D is missing key {key!r} (expected image_prev, image, sparse, K)")
    if "T_t_to_s" not in out:
        raise ValueError(f"{fn}: model output is missing key 'T_t_to_s'")


def require_unit_range(D: dict, fn: str, tol: float = 1e-3) -> None:
    for key in ("image_prev", "image"):
        img = D[key]
        lo, hi = float(img.detach().min()), float(img.detach().max())
        if lo < -tol or hi > 1 + tol:
            raise ValueError(
                f"{fn}: D[{key!r}] must be RGB in [0, 1] (SSIM constants assume it), got range [{lo:.3g}, {hi:.3g}]"
            )


def split_loss_kwargs(loss_kwargs: dict | None) -> tuple[dict, dict, float]:
    """Route one dict of loss options to ``(keywords of loss_f, keywords of loss_c, lam)``.

    The one place that knows which keyword belongs to which loss (training, meta-learning and online adaptation
    all take a single ``loss_kwargs``): :data:`F_WEIGHTS` go to L_f, :data:`C_WEIGHTS` to L_c,
    :data:`SHARED_OPTIONS` (SSIM weight, scales, ...) to both, ``lam`` (lambda of L_{f+c}, Eq. 6; default the
    paper's) is returned on its own.

    Raises:
        ValueError: on a keyword no loss takes (named).
    """
    kw = dict(loss_kwargs or {})
    lam = kw.pop("lam", defaults.LAMBDA_C)
    unknown = sorted(set(kw) - set(F_WEIGHTS) - set(C_WEIGHTS) - set(SHARED_OPTIONS))
    if unknown:
        raise ValueError(f"loss_kwargs: unknown keyword(s) {unknown}; expected lam, {F_WEIGHTS} (L_f), {C_WEIGHTS} "
                         f"(L_c) or {SHARED_OPTIONS} (both)")
    f_kw = {k: v for k, v in kw.items() if k not in C_WEIGHTS}
    c_kw = {k: v for k, v in kw.items() if k not in F_WEIGHTS}
    return f_kw, c_kw, lam


def _finish(total, terms, return_terms):
    # The components are for logging: detached, so float(...) neither warns nor keeps the graph alive.
    if return_terms:
        terms = {k: v.detach() for k, v in terms.items()}
        terms["total"] = total.detach()
        return total, terms
    return total


# ----------------------------------------------------------------------------------------------------------
# Eq. 4, 5, 6
# ----------------------------------------------------------------------------------------------------------
def loss_f(
    out: dict,
    D: dict,
    *,
    w_sd: float = defaults.W_SD,
    w_ph: float = defaults.W_PH,
    w_sm: float = defaults.W_SM,
    w_gt: float = 0.0,
    gt_max_depth: float = 80.0,
    alpha: float = defaults.SSIM_ALPHA,
    num_scales: int = 1,
    exclude_sparse: bool = False,
    padding_mode: str = "zeros",
    min_depth: float = 1e-3,
    auto_mask: bool = False,
    min_reprojection: bool = False,
    reduction: str = "mean",
    check_image_range: bool = True,
    return_terms: bool = False,
):
    """Final-depth loss ``L_f`` (Eq. 4): ``w_sd L_sd(P,S) + w_ph L_ph(warp(I_{t-1},P,T,K), I_t) + w_sm L_sm(P)``.

    Args:
        out: model output with ``"depth"`` (P_t, ``(B,1,H,W)`` metres) and ``"T_t_to_s"`` (``(B,4,4)``).
        D: pair dict with ``"image_prev"``, ``"image"`` (``(B,3,H,W)`` in [0, 1]), ``"sparse"``
            (``(B,1,H,W)`` metres) and ``"K"`` (``(B,3,3)``).
        w_sd, w_ph, w_sm: weights (paper: 1, 2, 0.1).
        w_gt: weight of a *supervised* term, L_sd taken on the dense ground truth ``D["gt"]`` (m^2; 0, the default:
            off, and the paper is self-supervised). A diagnostic only (docs/decisions.md, "The training signal or
            the transfer"): how much of DepthNet's gain the self-supervised signal leaves on the table; no profile
            uses it.
        gt_max_depth: the supervised term uses ground-truth pixels in (0, gt_max_depth] metres only (80: the
            kitti-like ground truth's range and the vkitti2 preset's; the vkitti-like ground truth reaches hundreds
            of metres, which a squared error would let dominate).
        alpha: SSIM weight of L_ph (paper: 0.85).
        num_scales: photometric pyramid levels (1 = full resolution only).
        exclude_sparse: drop LiDAR pixels from the photometric mask (Ma et al.; default off).
        padding_mode, min_depth: passed to the warp.
        auto_mask, min_reprojection: monodepth2's photometric options (:func:`photometric_term`; default off);
            ``min_reprojection`` needs ``D["image_next"]`` and ``out["T_t_to_next"]``.
        reduction: over the batch items: ``"mean"`` | ``"sum"`` (Algorithm 1's L_in) | ``"none"``.
        check_image_range: raise ValueError if an image leaves [0, 1] (e.g. a 0-255 image).
        return_terms: also return the components.

    Returns:
        ``total`` or ``(total, {"sd", "ph", "sm", "total"})``. ``total`` carries the graph; the dict holds
        *detached* copies of the components (scalars, or ``(B,)`` with reduction="none") for logging.
    """
    _check_pair(out, D, "loss_f")
    if check_image_range:
        require_unit_range(D, "loss_f")
    P = out["depth"]
    _check_4d(P, "loss_f: out['depth']", 1)
    sd = loss_sd(P, sd_target(D), reduction=reduction)
    ph = photometric_term(
        P, D, out["T_t_to_s"], alpha=alpha, num_scales=num_scales, exclude_sparse=exclude_sparse,
        padding_mode=padding_mode, min_depth=min_depth, auto_mask=auto_mask, min_reprojection=min_reprojection,
        T_t_to_next=out.get("T_t_to_next"), reduction=reduction,
    )
    sm = loss_sm(P, reduction=reduction)
    total = w_sd * sd + w_ph * ph + w_sm * sm
    terms = {"sd": sd, "ph": ph, "sm": sm}
    if w_gt:
        if D.get("gt") is None:
            raise ValueError("loss_f(w_gt > 0) needs the dense ground truth D['gt'] (a training pair with gt)")
        gt = D["gt"]
        terms["gt"] = loss_sd(P, torch.where(gt <= gt_max_depth, gt, torch.zeros_like(gt)), reduction=reduction)
        total = total + w_gt * terms["gt"]
    return _finish(total, terms, return_terms)


def loss_c(
    out: dict,
    D: dict,
    *,
    w_csd: float = defaults.W_CSD,
    w_cph: float = defaults.W_CPH,
    alpha: float = defaults.SSIM_ALPHA,
    num_scales: int = 1,
    exclude_sparse: bool = False,
    padding_mode: str = "zeros",
    min_depth: float = 1e-3,
    auto_mask: bool = False,
    min_reprojection: bool = False,
    reduction: str = "mean",
    check_image_range: bool = True,
    return_terms: bool = False,
):
    """Coarse-depth loss ``L_c`` (Eq. 5): ``w_csd L_sd(C,S) + w_cph L_ph(warp(I_{t-1},C,T,K), I_t)``.

    No smoothness term. Arguments as :func:`loss_f`, with ``out["coarse"]`` (C_t, ``(B,1,H,W)``) in place
    of ``out["depth"]``.

    Returns:
        ``total`` or ``(total, {"csd", "cph", "total"})`` (dict entries detached, as in :func:`loss_f`).

    Raises:
        ValueError: if ``out["coarse"]`` is missing or None (a model without CoarseNet).
    """
    _check_pair(out, D, "loss_c")
    C = out.get("coarse")
    if C is None:
        raise ValueError("loss_c: out['coarse'] is None (model without CoarseNet); use loss_f instead")
    if check_image_range:
        require_unit_range(D, "loss_c")
    _check_4d(C, "loss_c: out['coarse']", 1)
    csd = loss_sd(C, sd_target(D), reduction=reduction)
    cph = photometric_term(
        C, D, out["T_t_to_s"], alpha=alpha, num_scales=num_scales, exclude_sparse=exclude_sparse,
        padding_mode=padding_mode, min_depth=min_depth, auto_mask=auto_mask, min_reprojection=min_reprojection,
        T_t_to_next=out.get("T_t_to_next"), reduction=reduction,
    )
    total = w_csd * csd + w_cph * cph
    return _finish(total, {"csd": csd, "cph": cph}, return_terms)


def loss_fc(
    out: dict,
    D: dict,
    *,
    lam: float = defaults.LAMBDA_C,
    w_sd: float = defaults.W_SD,
    w_ph: float = defaults.W_PH,
    w_sm: float = defaults.W_SM,
    w_gt: float = 0.0,
    gt_max_depth: float = 80.0,
    w_csd: float = defaults.W_CSD,
    w_cph: float = defaults.W_CPH,
    alpha: float = defaults.SSIM_ALPHA,
    num_scales: int = 1,
    exclude_sparse: bool = False,
    padding_mode: str = "zeros",
    min_depth: float = 1e-3,
    auto_mask: bool = False,
    min_reprojection: bool = False,
    reduction: str = "mean",
    check_image_range: bool = True,
    return_terms: bool = False,
):
    """Inner loss ``L_{f+c} = L_f + lam * L_c`` (Eq. 6). Arguments as :func:`loss_f` / :func:`loss_c`.

    Returns:
        ``total`` or ``(total, {"sd", "ph", "sm", "csd", "cph", "f", "c", "total"})`` (dict entries detached).

    Raises:
        ValueError: if ``out["coarse"]`` is None.
    """
    common = dict(
        alpha=alpha, num_scales=num_scales, exclude_sparse=exclude_sparse, padding_mode=padding_mode,
        min_depth=min_depth, auto_mask=auto_mask, min_reprojection=min_reprojection, reduction=reduction,
        return_terms=True,
    )
    if out.get("coarse") is None:
        raise ValueError("loss_fc: out['coarse'] is None (model without CoarseNet); use loss_f instead")
    if check_image_range:
        _check_pair(out, D, "loss_fc")
        require_unit_range(D, "loss_fc")
    lf, tf = loss_f(out, D, w_sd=w_sd, w_ph=w_ph, w_sm=w_sm, w_gt=w_gt, gt_max_depth=gt_max_depth,
                    check_image_range=False, **common)
    lc, tc = loss_c(out, D, w_csd=w_csd, w_cph=w_cph, check_image_range=False, **common)
    total = lf + lam * lc
    terms = {"sd": tf["sd"], "ph": tf["ph"], "sm": tf["sm"], "csd": tc["csd"], "cph": tc["cph"], "f": lf, "c": lc}
    if "gt" in tf:
        terms["gt"] = tf["gt"]
    return _finish(total, terms, return_terms)
