"""The paper's constants (MetaComp, Sec. III and IV-B) and the evaluation presets, stated here literally.

A deliberate change of any of them must change a test: the values live once in metacomp_lite.method.defaults and the
functions take them as defaults, so both the module's values and the functions' effective defaults are checked.
"""

from __future__ import annotations

import inspect

import pytest
import torch

from metacomp_lite.method import defaults as D
from metacomp_lite.method import online
from metacomp_lite.method.geometry import pose_vec_to_mat
from metacomp_lite.method.losses import loss_c, loss_f, loss_fc, loss_ph
from metacomp_lite.method.meta import bml_inner, bml_outer_loss
from metacomp_lite.study.profiles import get_profile
from metacomp_lite.method.train import train


def test_the_papers_constants():
    # Sec. IV-B: "w_sd = 1, w_ph = 2 and w_sm = 0.1 for L_f, w_csd = 1 and w_cph = 2 for L_c, lambda = 0.1"
    assert (D.W_SD, D.W_PH, D.W_SM) == (1.0, 2.0, 0.1)
    assert (D.W_CSD, D.W_CPH) == (1.0, 2.0)
    assert D.LAMBDA_C == 0.1
    assert D.SSIM_ALPHA == 0.85  # Eq. 1: "SSIM ... with alpha set to 0.85"
    # "Adam ... initial learning rate 1e-4 ... 15 epochs for training the baseline model"
    assert (D.BASELINE_LR, D.BASELINE_EPOCHS) == (1e-4, 15)
    # "alpha = 1e-7 and beta = 1e-4 using SGD and Adam in meta-training and meta-testing for 10 epochs"
    assert (D.META_ALPHA, D.META_BETA, D.META_EPOCHS) == (1e-7, 1e-4, 10)
    assert D.ONLINE_LR == 1e-6  # "gamma = 1e-6 with Adam optimizer"
    assert D.TRAIN_DENSITY == 0.05  # VKITTI: binomial sampling of 5 % of the pixels


def _pair(seed: int = 0, b: int = 2, h: int = 16, w: int = 24) -> tuple[dict, dict]:
    g = torch.Generator().manual_seed(seed)

    def image():
        x = torch.rand(b, 3, h // 4, w // 4, generator=g, dtype=torch.float64)
        return torch.nn.functional.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)

    def dense():
        return 2 + 8 * torch.rand(b, 1, h, w, generator=g, dtype=torch.float64)

    sparse = dense() * (torch.rand(b, 1, h, w, generator=g, dtype=torch.float64) < 0.3)
    K = torch.tensor([[20.0, 0, w / 2], [0, 20.0, h / 2], [0, 0, 1]], dtype=torch.float64).expand(b, 3, 3)
    vec = torch.tensor([[0.01, -0.02, 0.005, 0.1, -0.05, 0.2]], dtype=torch.float64).expand(b, 6)
    out = {"depth": dense(), "coarse": dense(), "confidence": None, "T_t_to_s": pose_vec_to_mat(vec),
           "pose_vec": vec}
    return out, {"image_prev": image(), "image": image(), "sparse": sparse, "K": K}


def test_the_losses_default_to_the_papers_weights():
    out, D_t = _pair()
    # every term is non-zero here, so a changed weight changes the total
    _, tf = loss_f(out, D_t, return_terms=True)
    _, tc = loss_c(out, D_t, return_terms=True)
    assert min(float(v) for v in (tf["sd"], tf["ph"], tf["sm"], tc["csd"], tc["cph"])) > 1e-3
    lf = loss_f(out, D_t, w_sd=1.0, w_ph=2.0, w_sm=0.1, alpha=0.85)
    lc = loss_c(out, D_t, w_csd=1.0, w_cph=2.0, alpha=0.85)
    assert float(loss_f(out, D_t)) == pytest.approx(float(lf), rel=1e-12)
    assert float(loss_c(out, D_t)) == pytest.approx(float(lc), rel=1e-12)
    assert float(loss_fc(out, D_t)) == pytest.approx(float(lf + 0.1 * lc), rel=1e-12)
    warped, target = D_t["image_prev"], D_t["image"]
    valid = torch.ones_like(target[:, :1])
    assert float(loss_ph(warped, target, valid)) == pytest.approx(float(loss_ph(warped, target, valid, alpha=0.85)),
                                                                  rel=1e-12)
    assert float(loss_ph(warped, target, valid)) != pytest.approx(float(loss_ph(warped, target, valid, alpha=0.8)),
                                                                  rel=1e-6)


def test_the_functions_default_to_the_papers_rates():
    def default(fn, name):
        return inspect.signature(fn).parameters[name].default

    assert default(online.adapt_online, "lr") == 1e-6
    assert default(online.evaluate, "lr") == 1e-6
    assert default(online.adapt_online, "steps_per_frame") == 1
    assert default(train, "lr") == 1e-4
    assert default(train, "alpha") == 1e-7
    assert default(bml_inner, "lam") == 0.1
    assert default(bml_outer_loss, "lam") == 0.1


def test_the_paper_profile_uses_the_papers_hyper_parameters():
    prof = get_profile("paper")
    lf, bml, dml = (prof["train"][m] for m in ("lf", "bml", "dml"))
    assert (lf["lr"], lf["epochs"]) == (1e-4, 15)
    for meta in (bml, dml):
        # the inner step: the adam rule at the paper's online rate gamma = 1e-6 (docs/decisions.md, "Inner update
        # rule"); the paper's literal SGD at alpha = 1e-7 is the variant "paper"
        assert (meta["lr"], meta["alpha"], meta["epochs"], meta["first_order"]) == (1e-4, 1e-6, 10, False)
        assert meta["inner_rule"] == "adam"
        assert not meta.get("init_from_lf")  # the paper meta-trains from scratch
    assert prof["train"]["variants"]["paper"] == {"inner_rule": "paper", "alpha": 1e-7}
    assert (prof["online"]["lr"], prof["online"]["steps_per_frame"], prof["online"]["max_frames"]) == (1e-6, 1, None)
    assert prof["data"]["crop"] == [352, 1216]  # KITTI-DC's bottom crop


def test_the_evaluation_presets():
    # valid ground truth (min_depth, max_depth] and the clamp of predictions [pred_min, pred_max], metres
    assert online.EVAL_PRESETS == {
        "kitti": {"min_depth": 0.0, "max_depth": 100.0, "pred_min": 0.9, "pred_max": 100.0},
        "vkitti2": {"min_depth": 0.0, "max_depth": 80.0, "pred_min": 0.9, "pred_max": 100.0},
        "void": {"min_depth": 0.2, "max_depth": 5.0, "pred_min": 0.1, "pred_max": 8.0},
    }
    assert inspect.signature(online.adapt_online).parameters["preset"].default == "kitti"
