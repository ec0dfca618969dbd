"""Tests of metacomp_lite.method.nets: NConv2d, CoarseNet, DepthNet, PoseNet."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import ndimage
from torch.func import functional_call
from torchvision.models import resnet18, resnet34

from metacomp_lite.method.nets import CoarseNet, DepthNet, NConv2d, PoseNet
from metacomp_lite.method.nets.nconv import inverse_softplus
from metacomp_lite.method.nets.resnet import gn_groups


def _n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def _set_equal_weights(layer: NConv2d, value: float = 1.0) -> None:
    with torch.no_grad():
        layer.weight_raw.copy_(inverse_softplus(torch.full_like(layer.weight_raw, value), layer.beta))
        layer.bias.zero_()


# ---------------------------------------------------------------------------------------------- NConv2d
def test_nconv_full_confidence_equal_weights_is_normalized_box_filter():
    torch.manual_seed(0)
    layer = NConv2d(1, 1, 5, padding=2).double()
    _set_equal_weights(layer)
    x = torch.rand(1, 1, 17, 23, dtype=torch.float64) * 30.0
    c = torch.ones_like(x)
    x_out, c_out = layer(x, c)
    xn = x[0, 0].numpy()
    # interior pixels: a plain box filter
    box = ndimage.uniform_filter(xn, size=5, mode="reflect")
    np.testing.assert_allclose(x_out[0, 0, 2:-2, 2:-2].detach().numpy(), box[2:-2, 2:-2], rtol=1e-7, atol=1e-9)
    # everywhere: the normalized box filter (zero padding = no measurement outside the image)
    norm_box = ndimage.uniform_filter(xn, 5, mode="constant") / ndimage.uniform_filter(np.ones_like(xn), 5, mode="constant")
    np.testing.assert_allclose(x_out[0, 0].detach().numpy(), norm_box, rtol=1e-7, atol=1e-9)
    # confidence: 1 inside, the in-image fraction of the window at the border
    frac = ndimage.uniform_filter(np.ones_like(xn), 5, mode="constant")
    np.testing.assert_allclose(c_out[0, 0].detach().numpy(), frac, rtol=1e-7, atol=1e-9)


def test_nconv_multichannel_equal_weights_averages_channels_and_window():
    layer = NConv2d(3, 2, 3, padding=1).double()
    _set_equal_weights(layer, 0.3)  # the scale of equal weights does not matter
    x = torch.rand(2, 3, 9, 11, dtype=torch.float64)
    x_out, _ = layer(x, torch.ones_like(x))
    expected = np.stack([ndimage.uniform_filter(x[b].numpy(), size=(3, 3, 3), mode="reflect")[1] for b in range(2)])
    for o in range(2):
        np.testing.assert_allclose(x_out[:, o, 1:-1, 1:-1].detach().numpy(), expected[:, 1:-1, 1:-1], rtol=1e-7, atol=1e-9)


def test_nconv_hole_in_constant_map_takes_the_constant():
    torch.manual_seed(1)
    layer = NConv2d(1, 2, 5, padding=2, bias_init=0.0)  # Poisson init + noise: arbitrary positive weights
    x = torch.full((1, 1, 15, 15), 3.7)
    c = torch.ones_like(x)
    x[..., 6:9, 6:9] = 1000.0  # garbage under the hole
    c[..., 6:9, 6:9] = 0.0
    x_out, c_out = layer(x, c)
    torch.testing.assert_close(x_out, torch.full_like(x_out, 3.7), rtol=1e-5, atol=1e-5)
    assert 0.0 < c_out[0, 0, 7, 7].item() < 1.0  # the hole centre is filled with reduced confidence


def test_nconv_zero_confidence_gives_bias_and_zero_confidence_without_nan():
    layer = NConv2d(1, 2, 3, padding=1, bias_init=0.25)
    x = torch.randn(1, 1, 8, 8, requires_grad=True)
    x_out, c_out = layer(x, torch.zeros_like(x))
    assert torch.equal(x_out, torch.full_like(x_out, 0.25))
    assert torch.equal(c_out, torch.zeros_like(c_out))
    (x_out.sum() + c_out.sum()).backward()
    assert all(torch.isfinite(p.grad).all() for p in layer.parameters())


@pytest.mark.parametrize("scale", [0.1, 3.0, 30.0])
def test_nconv_confidence_in_unit_interval_and_weights_nonnegative(scale):
    torch.manual_seed(2)
    layer = NConv2d(2, 3, 3, padding=1)
    with torch.no_grad():
        layer.weight_raw.normal_(0.0, scale)
        layer.weight_raw[0, 0, 0, 0] = -1e3  # extreme raw values
        layer.weight_raw[1, 0, 0, 0] = 1e3
    w = layer.effective_weight()
    assert torch.isfinite(w).all() and (w >= 0).all()
    x = torch.rand(2, 2, 10, 12) * 80.0
    c = torch.rand(2, 2, 10, 12) * (torch.rand(2, 2, 10, 12) > 0.5)
    x_out, c_out = layer(x, c)
    assert torch.isfinite(x_out).all()
    assert (c_out >= 0).all() and (c_out <= 1).all()


def test_nconv_poisson_init_matches_poisson_pmf_outer_product():
    layer = NConv2d(2, 3, 5, padding=2, init_noise=0.0)
    mu = 2.5
    pmf = np.array([math.exp(-mu) * mu**k / math.factorial(k) for k in range(5)])
    expected = torch.from_numpy(np.outer(pmf, pmf)).float().expand(3, 2, 5, 5)
    torch.testing.assert_close(layer.effective_weight(), expected, rtol=1e-5, atol=1e-7)


def test_nconv_gradient_flows_through_the_softplus_reparameterisation():
    torch.manual_seed(3)
    layer = NConv2d(1, 1, 3, padding=1).double()
    x = torch.rand(1, 1, 6, 6, dtype=torch.float64)
    c = (torch.rand(1, 1, 6, 6, dtype=torch.float64) > 0.4).double()

    def f(v, b):
        return functional_call(layer, {"weight_raw": v, "bias": b}, (x, c))

    v = layer.weight_raw.detach().clone().requires_grad_(True)
    b = layer.bias.detach().clone().requires_grad_(True)
    assert torch.autograd.gradcheck(f, (v, b))


def test_nconv_functional_call_equals_loading_the_weights():
    torch.manual_seed(4)
    layer = NConv2d(2, 2, 5, padding=2)
    x = torch.rand(1, 2, 12, 12) * 20
    c = torch.rand(1, 2, 12, 12) * (torch.rand(1, 2, 12, 12) > 0.7)
    new = {"weight_raw": torch.randn(2, 2, 5, 5), "bias": torch.randn(2)}
    before = layer(x, c)
    fc = functional_call(layer, new, (x, c))
    loaded = NConv2d(2, 2, 5, padding=2)
    loaded.load_state_dict(new)
    ref = loaded(x, c)
    for a, r, b0 in zip(fc, ref, before):
        torch.testing.assert_close(a, r, rtol=0, atol=0)
        assert not torch.allclose(a, b0)
    # the module itself is untouched by functional_call
    torch.testing.assert_close(layer(x, c)[0], before[0], rtol=0, atol=0)


# ---------------------------------------------------------------------------------------------- CoarseNet
def test_coarse_net_has_nconv_parameter_count():
    # 3 layers of 5x5 (1->2, 2->2, 2->2), 3 of 3x3 4->2, one 1x1 2->1, each with one bias per output
    expected = (1 * 2 * 25 + 2) + 2 * (2 * 2 * 25 + 2) + 3 * (4 * 2 * 9 + 2) + (2 * 1 + 1)
    assert _n_params(CoarseNet(2)) == expected == 481


def test_coarse_net_zero_sparse_points_is_finite_bias_and_zero_confidence():
    torch.manual_seed(5)
    net = CoarseNet()
    sparse = torch.zeros(2, 1, 37, 101)
    coarse, conf = net(sparse)
    assert torch.isfinite(coarse).all()
    torch.testing.assert_close(coarse, torch.full_like(coarse, net.nconv7.bias.item()))
    assert torch.equal(conf, torch.zeros_like(conf))
    (coarse.mean() + conf.mean()).backward()
    assert all(torch.isfinite(p.grad).all() for p in net.parameters())


@pytest.mark.parametrize("hw", [(37, 101), (33, 33), (16, 48), (9, 7)])
def test_coarse_net_shapes_any_size(hw):
    torch.manual_seed(6)
    sparse = torch.rand(2, 1, *hw) * 50 * (torch.rand(2, 1, *hw) < 0.1)
    coarse, conf = CoarseNet()(sparse)
    assert coarse.shape == conf.shape == (2, 1, *hw)
    assert torch.isfinite(coarse).all() and (conf >= 0).all() and (conf <= 1).all()


def test_coarse_net_output_is_within_input_range_plus_accumulated_bias():
    # every NConv output is a convex combination of its inputs plus a bias of 0.01 (11 layers at most in
    # sequence), so a densely supported map stays inside [min, max] of the valid input (+ <= 0.11)
    torch.manual_seed(7)
    hw = (24, 40)
    sparse = (5.0 + 20.0 * torch.rand(1, 1, *hw)) * (torch.rand(1, 1, *hw) < 0.3)
    coarse, conf = CoarseNet()(sparse)
    valid = sparse[sparse > 0]
    assert conf.min() > 0
    assert coarse.min() >= valid.min() - 1e-4
    assert coarse.max() <= valid.max() + 0.11 + 1e-4
    # a constant map stays constant (+ accumulated biases) everywhere, including the holes
    const = 12.5 * (sparse > 0).float()
    coarse_c, _ = CoarseNet()(const)
    assert (coarse_c >= 12.5 - 1e-4).all() and (coarse_c <= 12.5 + 0.11 + 1e-4).all()


# ---------------------------------------------------------------------------------------------- DepthNet
def _ma_depthnet_count(width: float, layers: int = 18) -> int:
    """Parameter count of Ma's net with BatchNorm, from the channel counts (independent of the module)."""
    r = lambda c: max(1, int(round(c * width)))  # noqa: E731
    cd, ci = r(16), r(48)
    c1, c2, c3, c4 = r(64), r(128), r(256), r(512)
    blocks = {18: (2, 2, 2, 2), 34: (3, 4, 6, 3)}[layers]

    def block(cin, cout, project):
        n = cin * cout * 9 + 2 * cout + cout * cout * 9 + 2 * cout
        return n + (cin * cout + 2 * cout if project else 0)

    def stage(cin, cout, nb, stride):
        return block(cin, cout, stride != 1 or cin != cout) + (nb - 1) * block(cout, cout, False)

    enc = stage(cd + ci, c1, blocks[0], 1) + stage(c1, c2, blocks[1], 2) + stage(c2, c3, blocks[2], 2) + stage(c3, c4, blocks[3], 2)
    cbr = lambda cin, cout: cin * cout * 9 + 2 * cout  # noqa: E731
    first = cbr(1, cd) + cbr(3, ci)
    dec = cbr(c4, c4) + cbr(c4, c3) + cbr(c3 + c4, c2) + cbr(c2 + c3, c1) + cbr(c1 + c2, c1) + cbr(2 * c1, c1)
    return first + enc + dec + (c1 + cd + ci) + 1


@pytest.mark.parametrize("layers,tv,expected_m", [(18, resnet18, 16.0), (34, resnet34, 26.1)])
def test_depthnet_full_size_count_matches_torchvision(layers, tv, expected_m):
    ref = tv(weights=None)
    stages = sum(_n_params(getattr(ref, f"layer{i}")) for i in range(1, 5))
    # Ma's layers around torchvision's layer1..4: first-layer branches, conv6 and the decoder (+BN)
    extra = (1 * 16 * 9 + 32) + (3 * 48 * 9 + 96) + (512 * 512 * 9 + 1024)
    extra += (512 * 256 * 9 + 512) + (768 * 128 * 9 + 256) + (384 * 64 * 9 + 128) + (192 * 64 * 9 + 128)
    extra += (128 * 64 * 9 + 128) + (128 + 1)
    n_batch = _n_params(DepthNet(layers=layers, norm="batch"))
    assert n_batch == stages + extra
    assert abs(n_batch / (expected_m * 1e6) - 1) < 0.02
    assert abs(_n_params(DepthNet(layers=layers, norm="group")) / n_batch - 1) < 1e-5


@pytest.mark.parametrize("width", [0.125, 0.25, 0.5])
def test_depthnet_width_multiplier_parameter_count(width):
    n = _n_params(DepthNet(width=width, norm="batch"))
    assert n == _ma_depthnet_count(width)
    # convolutions dominate, so the count scales ~ width^2
    assert 1.0 <= n / (width**2 * _ma_depthnet_count(1.0)) < 1.0 + 0.1 / width


@pytest.mark.parametrize("hw", [(50, 170), (37, 101), (32, 112)])
@pytest.mark.parametrize("norm", ["group", "batch", "none"])
def test_depthnet_shapes_any_size(hw, norm):
    torch.manual_seed(8)
    net = DepthNet(width=0.125, norm=norm)
    out = net(torch.rand(2, 3, *hw), 30 * torch.rand(2, 1, *hw))
    assert out.shape == (2, 1, *hw) and torch.isfinite(out).all()


def test_depthnet_same_function_in_train_and_eval_mode_by_default():
    torch.manual_seed(9)
    net = DepthNet(width=0.125)
    img, d = torch.rand(1, 3, 32, 48), 20 * torch.rand(1, 1, 32, 48)
    a = net.train()(img, d)
    b = net.eval()(img, d)
    torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_depthnet_eval_clamp_reproduces_ma_in_eval_only():
    torch.manual_seed(10)
    net = DepthNet(width=0.125, eval_clamp=0.9, init="ma")  # Ma's init: output ~ 0, below 0.9
    img, d = torch.rand(1, 3, 32, 48), 20 * torch.rand(1, 1, 32, 48)
    train_out = net.train()(img, d)
    eval_out = net.eval()(img, d)
    torch.testing.assert_close(eval_out, torch.clamp(train_out, min=0.9))
    assert train_out.min() < 0.9


def test_depthnet_group_norm_keeps_metric_scale_of_the_depth_input():
    # a per-sample normalisation right after the depth branch would make the output invariant to a global
    # rescaling of the depth input; the default (group) net must depend on it
    torch.manual_seed(11)
    net = DepthNet(width=0.125, norm="group")
    img, d = torch.rand(1, 3, 32, 48), 5 + 20 * torch.rand(1, 1, 32, 48)
    diff = (net(img, 2 * d) - net(img, d)).abs().mean()
    assert diff > 1e-3


def test_depthnet_output_at_init_is_near_depth_scale():
    torch.manual_seed(12)
    net = DepthNet(width=0.125, depth_scale=10.0)
    out = net(torch.rand(2, 3, 32, 48), 20 * torch.rand(2, 1, 32, 48))
    assert 5.0 < out.mean().item() < 15.0


@pytest.mark.parametrize("train_mode", [True, False])
def test_depthnet_batch_norm_works_with_functional_call(train_mode):
    torch.manual_seed(13)
    net = DepthNet(width=0.125, norm="batch").train(train_mode)
    img, d = torch.rand(2, 3, 32, 48), 20 * torch.rand(2, 1, 32, 48)
    net(img, d)  # move the running stats away from their init
    net.train(train_mode)
    params = {n: p.detach() + 0.01 * torch.randn_like(p) for n, p in net.named_parameters()}
    buffers = {n: b.clone() for n, b in net.named_buffers()}
    fc = functional_call(net, {**params, **buffers}, (img, d))
    other = DepthNet(width=0.125, norm="batch").train(train_mode)
    other.load_state_dict({**params, **{n: b.clone() for n, b in net.named_buffers()}})
    torch.testing.assert_close(fc, other(img, d), rtol=1e-6, atol=1e-5)


def test_depthnet_rejects_bad_inputs():
    net = DepthNet(width=0.125)
    with pytest.raises(ValueError, match="image"):
        net(torch.rand(1, 1, 32, 32), torch.rand(1, 1, 32, 32))
    with pytest.raises(ValueError, match="differ"):
        net(torch.rand(1, 3, 32, 32), torch.rand(1, 1, 32, 16))
    with pytest.raises(ValueError, match="norm"):
        DepthNet(norm="layer")
    with pytest.raises(ValueError, match="layers"):
        DepthNet(layers=50)


def test_gn_groups_rule():
    assert [gn_groups(c) for c in (1, 2, 6, 8, 12, 16, 64, 128, 512, 24)] == [1, 1, 1, 2, 3, 4, 16, 32, 32, 6]


# ---------------------------------------------------------------------------------------------- PoseNet
def test_posenet_full_size_count_matches_torchvision():
    ref = resnet18(weights=None)
    enc = _n_params(ref) - _n_params(ref.fc) - ref.conv1.weight.numel() + 6 * 64 * 7 * 7
    dec = (512 * 256 + 256) + 2 * (256 * 256 * 9 + 256) + (256 * 6 + 6)
    assert _n_params(PoseNet(norm="batch")) == enc + dec


def test_posenet_width_changes_parameter_count():
    n1, n2 = _n_params(PoseNet(width=0.25)), _n_params(PoseNet(width=0.125))
    assert 3.5 < n1 / n2 < 4.0  # ~ width^2, biases and norms scale linearly


def _skew(w):
    z = torch.zeros_like(w[:, 0])
    return torch.stack(
        [torch.stack([z, -w[:, 2], w[:, 1]], -1), torch.stack([w[:, 2], z, -w[:, 0]], -1), torch.stack([-w[:, 1], w[:, 0], z], -1)], -2
    )


@pytest.mark.parametrize("hw", [(50, 170), (37, 101), (16, 20)])
def test_posenet_shapes_small_initial_pose_and_rigid_transform(hw):
    torch.manual_seed(14)
    net = PoseNet(width=0.125)
    T, vec = net(torch.rand(3, 3, *hw), torch.rand(3, 3, *hw))
    assert T.shape == (3, 4, 4) and vec.shape == (3, 6)
    assert vec.abs().max() < 0.05  # x0.01 output scale
    R = T[:, :3, :3].double()
    eye = torch.eye(3, dtype=torch.float64).expand_as(R)
    torch.testing.assert_close(R.transpose(1, 2) @ R, eye, atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(3, dtype=torch.float64), atol=1e-5, rtol=0)
    torch.testing.assert_close(T[:, 3], torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(3, 4))
    # the vector is read directly as T_t_to_s (no inversion): R = exp([w]_x), t = translation
    torch.testing.assert_close(R, torch.linalg.matrix_exp(_skew(vec[:, :3].double())), atol=1e-6, rtol=0)
    torch.testing.assert_close(T[:, :3, 3], vec[:, 3:])


def test_posenet_pose_scale_multiplies_the_output():
    img0, img1 = torch.rand(2, 3, 32, 48), torch.rand(2, 3, 32, 48)
    torch.manual_seed(15)
    a = PoseNet(width=0.125, pose_scale=0.01)(img0, img1)[1]
    torch.manual_seed(15)
    b = PoseNet(width=0.125, pose_scale=1.0)(img0, img1)[1]
    torch.testing.assert_close(100 * a, b, rtol=1e-5, atol=1e-7)


def test_posenet_rejects_mismatched_images():
    with pytest.raises(ValueError, match="PoseNet"):
        PoseNet(width=0.125)(torch.rand(1, 3, 32, 32), torch.rand(1, 3, 32, 16))


# ---------------------------------------------------------------------------------------------- determinism
def test_same_seed_same_weights_and_outputs():
    img, d = torch.rand(1, 3, 32, 48), 20 * torch.rand(1, 1, 32, 48) * (torch.rand(1, 1, 32, 48) < 0.1)
    outs = []
    for _ in range(2):
        torch.manual_seed(42)
        nets = (CoarseNet(), DepthNet(width=0.125), PoseNet(width=0.125))
        outs.append((nets, nets[0](d), nets[1](img, d), nets[2](img, img)))
    (n1, *o1), (n2, *o2) = outs
    for a, b in zip(n1, n2):
        for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
            assert ka == kb and torch.equal(va, vb)
    for a, b in zip(o1, o2):
        a, b = (a,) if torch.is_tensor(a) else a, (b,) if torch.is_tensor(b) else b
        for x, y in zip(a, b):
            assert torch.equal(x, y)


def test_coarse_net_channels_last_option_gives_the_same_result():
    # float64: in float32, nconv7's raw-weight gradient is a cancellation of two large terms whose rounding depends
    # on the thread count (48 % apart at one thread); in float64 the two layouts agree to ~1e-9
    torch.manual_seed(16)
    a = CoarseNet().double()
    b = CoarseNet(channels_last=True).double()
    b.load_state_dict(a.state_dict())
    sparse = ((2 + 40 * torch.rand(2, 1, 37, 101)) * (torch.rand(2, 1, 37, 101) < 0.08)).double()
    outs = []
    for net in (a, b):
        coarse, conf = net(sparse)
        (coarse.square().mean() + conf.mean()).backward()
        outs.append((coarse, conf, {n: p.grad for n, p in net.named_parameters()}))
    (ca, fa, ga), (cb, fb, gb) = outs
    torch.testing.assert_close(cb, ca, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(fb, fa, rtol=1e-10, atol=1e-12)
    for n in ga:
        torch.testing.assert_close(gb[n], ga[n], rtol=1e-6, atol=1e-6 * ga[n].abs().max().item())
