"""HDR module: each piece against its equation (paper, Method) with hand-computed values."""
from __future__ import annotations

import itertools
import math

import cv2
import kornia
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from rawslam_exp.hdr import (C0, COLOR_PARAMS, PhotometricConfig, depth_l1, exposure_affine, l1_loss,
                             log_color_activation, log_color_init, make_color_param, mapping_loss,
                             mapping_photometric_loss, monogs_edge_mask, reinhard, reinhard_l1_loss,
                             rgb_boundary_mask, rgb_to_sh, scharr_gradient_magnitude, scharr_weight, sh_to_rgb,
                             ssim_loss, ssim_map, tonemap_for_ssim, tracking_loss, tracking_photometric_loss,
                             tracking_pixel_weights)

D64 = torch.float64


def _img(seed=0, shape=(3, 20, 24), lo=0.0, hi=1.0):
    g = torch.Generator().manual_seed(seed)
    return lo + (hi - lo) * torch.rand(shape, generator=g, dtype=D64)


# ---------------------------------------------------------------------------------------------------------
# colour parameterisations


def test_registry_and_unknown_name():
    assert set(COLOR_PARAMS) == {"linear", "log", "mlp"}
    for name in ("linear", "log", "mlp"):
        p = make_color_param(name)
        assert p.name == name and p.lr == 0.0025
    assert list(make_color_param("linear").parameters()) == []
    assert list(make_color_param("log").parameters()) == []
    assert len(list(make_color_param("mlp").parameters())) > 0
    with pytest.raises(ValueError, match="unknown colour parameterisation 'sh'"):
        make_color_param("sh")


def test_linear_sh_dc_values_and_dead_clamp():
    assert C0 == pytest.approx(0.5 / math.sqrt(math.pi), abs=1e-15)
    rgb = torch.tensor([[0.5, 1.0, 0.0]], dtype=D64)
    f = rgb_to_sh(rgb)
    assert torch.allclose(f, torch.tensor([[0.0, 0.5 / C0, -0.5 / C0]], dtype=D64))
    assert torch.allclose(sh_to_rgb(f), rgb)
    p = make_color_param("linear")
    assert torch.allclose(p.colors(p.init_features(rgb)), rgb)
    # a feature driven below c = 0 is clamped and gets no gradient (MonoGS's dead gradient)
    f = torch.tensor([[-3.0, 0.0, 1.0]], dtype=D64, requires_grad=True)
    c = p.colors(f)
    assert c[0, 0] == 0.0
    c.sum().backward()
    assert torch.equal(f.grad, torch.tensor([[0.0, C0, C0]], dtype=D64))


def test_log_init_and_activation_values():
    c = torch.tensor([[0.0, 1e-8, 0.25], [1.0, 2.0, 1e-6]], dtype=D64)
    f = log_color_init(c)
    expected = torch.tensor([[math.log(1e-6), math.log(1e-6), math.log(0.25)],
                             [0.0, math.log(2.0), math.log(1e-6)]], dtype=D64)
    assert torch.allclose(f, expected, rtol=0, atol=1e-15)
    assert torch.allclose(log_color_activation(f), torch.clamp_min(c, 1e-6))
    p = make_color_param("log")
    assert torch.allclose(p.colors(p.init_features(c)), torch.clamp_min(c, 1e-6))
    assert (p.colors(torch.full((1, 3), -50.0, dtype=D64)) > 0).all()  # positive by construction


def test_log_gradient_identity_dL_df_equals_dL_dc_times_c():
    """Paper eq. (exp_param): ∂L/∂f = ∂L/∂c · c (autograd through exp vs the formula)."""
    g = torch.Generator().manual_seed(3)
    f = (torch.randn(50, 3, generator=g, dtype=D64) * 2).requires_grad_(True)
    gt = torch.rand(50, 3, generator=g, dtype=D64)
    p = make_color_param("log")

    def loss_of(c):
        return reinhard_l1_loss(c, gt) + (c ** 2).mean()

    c = p.colors(f)
    loss_of(c).backward()
    c_leaf = torch.exp(f.detach()).requires_grad_(True)
    loss_of(c_leaf).backward()
    assert torch.allclose(f.grad, c_leaf.grad * c_leaf.detach(), rtol=1e-12, atol=1e-15)


def test_mlp_has_no_skip_and_residual_knob_keeps_the_old_form():
    """Paper form (default): c = exp(g(f)) — with g's weights zeroed every colour is exp(0) = 1 whatever the
    latent; the residual knob's exp(f[:3] + g(f)) then still gives the log colour."""
    torch.manual_seed(0)
    rgb = _img(7, (20, 3), 0.01, 2.0)
    for residual, expected in ((False, torch.ones_like(rgb)), (True, rgb)):
        p = make_color_param("mlp", residual=residual).double()
        f = p.init_features(rgb)
        assert torch.allclose(p.colors(f), rgb, rtol=1e-12)  # both start at the pixel colour
        with torch.no_grad():
            for layer in p.mlp:
                if isinstance(layer, torch.nn.Linear):
                    layer.weight.zero_()
                    layer.bias.zero_()
        assert torch.allclose(p.colors(f), expected, rtol=1e-12)
    # no skip: the feature gradient passes through g only
    p = make_color_param("mlp").double()
    f = p.init_features(rgb).requires_grad_(True)
    with torch.no_grad():
        p.mlp[-1].weight.zero_()
    p.colors(f).sum().backward()
    assert float(f.grad.abs().max()) == 0.0
    with pytest.raises(ValueError, match="hidden"):
        make_color_param("mlp", hidden=4)


def test_mlp_initial_output_is_pixel_colour_and_trains():
    torch.manual_seed(0)
    p = make_color_param("mlp", latent_dim=8, hidden=32).double()
    rgb = _img(1, (40, 3), 0.001, 1.5)
    f = p.init_features(rgb)
    assert f.shape == (40, 8)
    assert torch.allclose(p.colors(f), rgb, rtol=1e-12)
    f.requires_grad_(True)
    (p.colors(f) - 0.3).abs().mean().backward()
    assert f.grad.abs().sum() > 0 and p.mlp[-1].weight.grad.abs().sum() > 0  # joint training
    # optional view-direction input (off by default)
    pv = make_color_param("mlp", use_view_dir=True).double()
    d = F.normalize(torch.randn(40, 3, dtype=D64), dim=-1)
    assert torch.allclose(pv.colors(pv.init_features(rgb), view_dirs=d), rgb, rtol=1e-12)
    with pytest.raises(ValueError, match="view_dirs"):
        pv.colors(pv.init_features(rgb))


# ---------------------------------------------------------------------------------------------------------
# pixel transforms and losses


def test_reinhard_exposure_tonemap_values():
    x = torch.tensor([0.0, 0.5, 1.0, 3.0], dtype=D64)
    assert torch.allclose(reinhard(x), torch.tensor([0.0, 1 / 3, 0.5, 0.75], dtype=D64))
    img = torch.full((3, 2, 2), 0.25, dtype=D64)
    out = exposure_affine(img, torch.tensor([math.log(2.0)], dtype=D64), torch.tensor([0.1], dtype=D64))
    assert torch.allclose(out, torch.full_like(img, 0.6))
    out = exposure_affine(img, torch.zeros(3, dtype=D64), torch.tensor([0.0, 0.1, 0.2], dtype=D64))
    assert torch.allclose(out[:, 0, 0], torch.tensor([0.25, 0.35, 0.45], dtype=D64))
    t = tonemap_for_ssim(torch.tensor([-1.0, 0.0, 0.25, 1.0, 2.0], dtype=D64), 16)
    e = 1e-6
    assert torch.allclose(t, torch.tensor([e, e, 0.25 + e, 1 + e, 1 + e], dtype=D64) ** (1 / 2.2))
    y = _img(2)
    assert torch.equal(tonemap_for_ssim(y, 8), y)
    with pytest.raises(ValueError, match="bitdepth"):
        tonemap_for_ssim(y, 12)


def test_tonemap_gradient_at_zero_is_finite():
    x = torch.zeros(4, dtype=D64, requires_grad=True)
    tonemap_for_ssim(x, 16).sum().backward()
    expected = (1 / 2.2) * 1e-6 ** (1 / 2.2 - 1)
    assert torch.isfinite(x.grad).all()
    assert torch.allclose(x.grad, torch.full_like(x, expected))


def test_l1_and_reinhard_l1_hand_values_and_valid_mask():
    r = torch.tensor([[[0.0, 1.0], [3.0, 0.5]]], dtype=D64)  # (1, 2, 2)
    g = torch.tensor([[[1.0, 1.0], [1.0, 0.0]]], dtype=D64)
    assert l1_loss(r, g) == pytest.approx((1 + 0 + 2 + 0.5) / 4)
    valid = torch.tensor([[True, False], [True, False]])
    assert l1_loss(r, g, valid, normalize="kept_pixels") == pytest.approx((1 + 2) / 2)
    assert reinhard_l1_loss(r, g) == pytest.approx((0.5 + 0 + 0.25 + 1 / 3) / 4)
    assert reinhard_l1_loss(r, g, valid[None], normalize="kept_pixels") == pytest.approx((0.5 + 0.25) / 2)
    # MonoGS's normalisation (the default): the masked sum over ALL pixels
    assert l1_loss(r, g, valid) == pytest.approx((1 + 2) / 4)
    assert reinhard_l1_loss(r, g, valid[None]) == pytest.approx((0.5 + 0.25) / 4)
    # opacity and weight factors, in that order, before the normalisation
    op = torch.tensor([[0.5, 1.0], [0.25, 1.0]], dtype=D64)
    w = torch.tensor([[[2.0, 1.0], [4.0, 1.0]]], dtype=D64)
    assert l1_loss(r, g, valid, opacity=op, weight=w) == pytest.approx((1 * 0.5 * 2 + 2 * 0.25 * 4) / 4)
    with pytest.raises(ValueError, match="loss.normalize"):
        l1_loss(r, g, valid, normalize="some_pixels")


def test_reinhard_gradient_shrinkage():
    """∂L_1-Reinhard/∂I_R = sign(T(I_R) − T(I_GT)) / (1 + I_R)² / N."""
    r = _img(4, lo=0.0, hi=4.0).requires_grad_(True)
    g = _img(5, lo=0.0, hi=4.0)
    reinhard_l1_loss(r, g).backward()
    expected = torch.sign(reinhard(r.detach()) - reinhard(g)) / (1 + r.detach()) ** 2 / r.numel()
    assert torch.allclose(r.grad, expected, rtol=1e-12, atol=0)


# ---------------------------------------------------------------------------------------------------------
# gradient weighting and MonoGS masks


def _cv2_scharr_weight(img: torch.Tensor) -> np.ndarray:
    grey = img.mean(0).numpy().astype(np.float64)
    gx = cv2.Scharr(grey, cv2.CV_64F, 1, 0, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Scharr(grey, cv2.CV_64F, 0, 1, borderType=cv2.BORDER_REPLICATE)
    mag = np.sqrt(gx ** 2 + gy ** 2)
    return mag / (mag.max() + 1e-6) + 0.1


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("scale", [1.0, 0.01])  # 0.01: a dark linear HDR frame
def test_scharr_weight_matches_cv2_and_range(dtype, scale):
    img = (_img(6, (3, 30, 40)) ** 3 * scale).to(dtype)
    w = scharr_weight(img)
    assert w.shape == (1, 30, 40)
    ref = _cv2_scharr_weight(img.double())
    assert np.abs(w[0].double().numpy() - ref).max() <= 1e-5
    assert w.min() >= 0.1 and w.max() <= 1.1
    assert w.max() == pytest.approx(1.1, abs=1e-4)
    flat = torch.full((3, 8, 8), 0.3, dtype=dtype)
    assert torch.allclose(scharr_weight(flat), torch.full((1, 8, 8), 0.1, dtype=dtype))
    wb = scharr_weight(torch.stack([img, img * 0.5]))  # batched, max per image
    assert wb.shape == (2, 1, 30, 40) and torch.allclose(wb[0], wb[1], atol=1e-5)


def test_scharr_magnitude_hand_value_step_edge():
    img = torch.zeros(3, 6, 6, dtype=D64)
    img[:, :, 3:] = 1.0
    mag = scharr_gradient_magnitude(img)[0]
    # columns 2 and 3 straddle the step: the x-kernel sees (3 + 10 + 3)·1 = 16; elsewhere 0
    assert torch.allclose(mag[:, 2], torch.full((6,), 16.0, dtype=D64))
    assert torch.allclose(mag[:, 3], torch.full((6,), 16.0, dtype=D64))
    assert mag[:, [0, 1, 4, 5]].max() < 1e-12


def test_rgb_boundary_mask_hand_values():
    g = torch.zeros(3, 1, 3, dtype=D64)
    g[:, 0, 1] = 0.004  # sum 0.012 > 0.01
    g[:, 0, 2] = 0.003  # sum 0.009
    m = rgb_boundary_mask(g, 0.01)
    assert m.shape == (1, 1, 3) and m.tolist() == [[[False, True, False]]]


def _monogs_grad_mask_reference(gt: torch.Tensor, edge_threshold: float) -> torch.Tensor:
    """MonoGS ``Camera.compute_grad_mask`` (non-Replica), transcribed with plain conv2d on CPU."""
    gray = gt.mean(dim=0, keepdim=True)
    conv_y = torch.tensor([[3, 0, -3], [10, 0, -10], [3, 0, -3]], dtype=gt.dtype)
    conv_x = torch.tensor([[3, 10, 3], [0, 0, 0], [-3, -10, -3]], dtype=gt.dtype)
    norm = 1.0 / conv_y.abs().sum()
    p = F.pad(gray, (1, 1, 1, 1), mode="reflect")[None]
    gv = norm * F.conv2d(p, conv_x.view(1, 1, 3, 3))[0]
    gh = norm * F.conv2d(p, conv_y.view(1, 1, 3, 3))[0]
    pm = (p.abs() > 0.01).to(gt.dtype)
    ones = torch.ones(1, 1, 3, 3, dtype=gt.dtype)
    mv = F.conv2d(pm, ones)[0] == 9
    mag = torch.sqrt((gv * mv) ** 2 + (gh * mv) ** 2)
    return mag > mag.median() * edge_threshold


@pytest.mark.parametrize("seed,scale", [(7, 1.0), (8, 0.05)])
def test_monogs_edge_mask_matches_monogs_code(seed, scale):
    gt = _img(seed, (3, 25, 31)) ** 2 * scale
    ours = monogs_edge_mask(gt, edge_threshold=1.1)
    ref = _monogs_grad_mask_reference(gt, 1.1)
    assert ours.shape == (1, 25, 31) and torch.equal(ours, ref)
    assert 0 < ours.float().mean() < 1


def test_monogs_edge_mask_drops_gradients_next_to_dark_pixels():
    gt = torch.full((3, 8, 8), 0.5, dtype=D64)
    gt[:, :, :4] = 0.005  # a step from a dark region (≤ eps = 0.01) ...
    gt[:, :, 6:] = 0.9  # ... and a step between bright regions
    m = monogs_edge_mask(gt)[0]
    assert not m[:, 2:5].any()  # the dark step's gradient is masked out (neighbourhood touches dark pixels)
    assert m[:, 5].all() and m[:, 6].all()


# ---------------------------------------------------------------------------------------------------------
# SSIM term


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-12), (torch.float32, 1e-5)])
def test_ssim_map_equals_kornia(dtype, tol):
    x, y = _img(23, (2, 3, 19, 27)).to(dtype), _img(24, (2, 3, 19, 27)).to(dtype)
    assert (ssim_map(x, y) - kornia.metrics.ssim(x, y, 11)).abs().max() <= tol
    xr = x.clone().requires_grad_(True)
    xk = x.clone().requires_grad_(True)
    ssim_map(xr, y).sum().backward()
    kornia.metrics.ssim(xk, y, 11).sum().backward()
    assert torch.allclose(xr.grad, xk.grad, rtol=1e-4 if dtype == torch.float32 else 1e-10, atol=tol)


def test_ssim_term_values_not_doubled():
    x, y = _img(9, (3, 32, 32)), _img(10, (3, 32, 32))
    for bd in (8, 16):
        tx, ty = tonemap_for_ssim(x, bd), tonemap_for_ssim(y, bd)
        s = kornia.metrics.ssim(tx[None], ty[None], 11).mean()
        assert 0.2 * ssim_loss(x, y, bd) == pytest.approx(0.2 * 0.5 * (1 - float(s)), rel=1e-10)
        assert ssim_loss(x, y, bd) == pytest.approx(float(kornia.losses.ssim_loss(tx[None], ty[None], 11)))
    assert float(ssim_loss(x, x, 16)) == pytest.approx(0.0, abs=1e-10)


# ---------------------------------------------------------------------------------------------------------
# photometric objectives


def _cfg(**kw):
    base = dict(loss="reinhard", weighting="scharr", ssim_term=False, bitdepth=16)
    base.update(kw)
    return PhotometricConfig(**base)


def test_config_validation():
    with pytest.raises(ValueError, match="loss"):
        _cfg(loss="l2")
    with pytest.raises(ValueError, match="weighting"):
        _cfg(weighting="sobel")
    with pytest.raises(ValueError, match="bitdepth"):
        _cfg(bitdepth=10)


def test_no_clamp_by_default_a_render_above_one_gets_a_gradient():
    """MonoGS: ``exp(a)·I + b`` enters the residual unclamped. Render 1.5 against 0.5: T(1.5) − T(0.5) = 0.6 − 1/3
    = 4/15, ∂/∂I_R = 1/(1 + 1.5)² / N = 0.16 / N per pixel; the old clamp zeroes that gradient."""
    g = torch.full((3, 4, 4), 0.5, dtype=D64)
    r = torch.full((3, 4, 4), 1.5, dtype=D64, requires_grad=True)
    loss, _ = mapping_photometric_loss(r, g, cfg=_cfg(), a=0.0, b=0.0)
    assert float(loss.detach()) == pytest.approx(4 / 15, abs=1e-12)
    loss.backward()
    assert torch.allclose(r.grad, torch.full_like(r, 0.16 / r.numel()), rtol=1e-12)
    r.grad = None
    clamped, _ = mapping_photometric_loss(r, g, cfg=_cfg(clamp_render=True), a=0.0, b=0.0)
    clamped.backward()
    assert float(clamped.detach()) == pytest.approx(1 / 6, abs=1e-12) and float(r.grad.abs().max()) == 0.0
    # the exposure gradient flows through an over-bright render too
    a = torch.zeros(1, dtype=D64, requires_grad=True)
    loss, _ = tracking_photometric_loss(r.detach(), g, cfg=_cfg(weighting="scharr"), a=a, b=0.0)
    loss.backward()
    assert float(a.grad.abs()) > 0
    # the SSIM term's tonemap still clips: a render of 1.5 and one of 1.0 look the same to it
    for bd in (8, 16):
        assert torch.equal(tonemap_for_ssim(r.detach(), bd), tonemap_for_ssim(torch.ones_like(g), bd))


def test_order_clamp_before_reinhard():
    """``loss.clamp_render=true``: render 1.5 → clamp 1 → T = 0.5 against T(0.5) = 1/3: residual 1/6
    (Reinhard-then-clamp would give T(1.5) − 1/3 = 0.6 − 1/3 = 4/15)."""
    r = torch.full((3, 4, 4), 1.5, dtype=D64)
    g = torch.full((3, 4, 4), 0.5, dtype=D64)
    loss, _ = mapping_photometric_loss(r, g, cfg=_cfg(clamp_render=True), a=0.0, b=0.0)
    assert float(loss) == pytest.approx(1 / 6, abs=1e-12)
    wrong = float(torch.clamp(reinhard(r), 0, 1).sub(reinhard(g)).abs().mean())
    assert wrong == pytest.approx(4 / 15) and abs(wrong - float(loss)) > 0.05
    # exposure before the clamp: 0.4·exp(log 2) + 0.3 = 1.1 → 1 → T = 0.5
    r2 = torch.full((3, 4, 4), 0.4, dtype=D64)
    loss2, _ = mapping_photometric_loss(r2, g, cfg=_cfg(clamp_render=True), a=math.log(2.0), b=0.3)
    assert float(loss2) == pytest.approx(1 / 6, abs=1e-12)
    # l1 applies no transform: |clamp(1.5) − 0.5| = 0.5
    loss3, _ = mapping_photometric_loss(r, g, cfg=_cfg(loss="l1", clamp_render=True), a=0.0, b=0.0)
    assert float(loss3) == pytest.approx(0.5)


def test_ssim_sees_clamped_exposure_corrected_render():
    r, g = _img(11, (3, 24, 24), 0.0, 1.4), _img(12, (3, 24, 24))
    a, b = torch.tensor([0.2], dtype=D64), torch.tensor([-0.05], dtype=D64)
    cfg = _cfg(ssim_term=True, weighting="scharr", clamp_render=True)
    loss, st = mapping_photometric_loss(r, g, cfg=cfg, a=a, b=b)
    x = torch.clamp(torch.exp(a) * r + b, 0, 1)
    l_ssim = 0.5 * (1 - kornia.metrics.ssim(tonemap_for_ssim(x, 16)[None], tonemap_for_ssim(g, 16)[None], 11).mean())
    l_photo = (reinhard(x) - reinhard(g)).abs().mean()
    assert float(loss) == pytest.approx(float(0.2 * l_ssim + 0.8 * l_photo), rel=1e-10)
    assert st["l_ssim"] == pytest.approx(float(l_ssim)) and st["l_photo"] == pytest.approx(float(l_photo))
    # default: the residual sees the unclamped render, SSIM the same clipped one
    loss, st = mapping_photometric_loss(r, g, cfg=_cfg(ssim_term=True, weighting="scharr"), a=a, b=b)
    l_photo = (reinhard(torch.exp(a) * r + b) - reinhard(g)).abs().mean()
    assert float(loss) == pytest.approx(float(0.2 * l_ssim + 0.8 * l_photo), rel=1e-10)


def test_tracking_scharr_hand_computation_and_stats():
    r, g = _img(13, (3, 16, 20), 0.0, 1.2), _img(14, (3, 16, 20)) ** 2
    g[:, :3, :] = 0.001  # dark band: dropped by the RGB boundary mask (sum 0.003 < 0.01)
    opacity = _img(15, (1, 16, 20))
    valid = torch.ones(16, 20, dtype=torch.bool)
    valid[:, :5] = False
    cfg = _cfg(weighting="scharr", ssim_term=False, clamp_render=True, normalize="kept_pixels")
    a, b = torch.tensor([0.1], dtype=D64), torch.tensor([0.02], dtype=D64)
    loss, st = tracking_photometric_loss(r, g, cfg=cfg, a=a, b=b, opacity=opacity, valid=valid)
    x = torch.clamp(torch.exp(a) * r + b, 0, 1)
    res = (reinhard(x) - reinhard(g)).abs() * opacity
    m = (g.sum(0, keepdim=True) > 0.01) & valid[None]
    w = torch.from_numpy(_cv2_scharr_weight(g))[None]
    expected = (res * w * m).sum() / (3 * m.sum())
    assert float(loss) == pytest.approx(float(expected), rel=1e-6)
    assert st["masked_fraction"] == pytest.approx(float(m.sum()) / (16 * 20))
    assert st["masked_fraction"] == pytest.approx(13 * 15 / (16 * 20))
    assert st["mean_weight"] == pytest.approx(float((w * m).sum() / m.sum()), rel=1e-6)
    assert st["l_ssim"] is None and st["l_photo"] == pytest.approx(float(loss))
    # MonoGS's normalisation (default), by hand: Σ over kept pixels and channels / (3·H·W), unclamped render
    loss, st = tracking_photometric_loss(r, g, cfg=_cfg(weighting="scharr"), a=a, b=b, opacity=opacity, valid=valid)
    res = (reinhard(torch.exp(a) * r + b) - reinhard(g)).abs() * opacity
    hand = sum(float(res[c, i, j] * w[0, i, j]) for c in range(3) for i in range(16) for j in range(20) if m[0, i, j])
    assert float(loss) == pytest.approx(hand / (3 * 16 * 20), rel=1e-6)
    assert st["masked_fraction"] == pytest.approx(13 * 15 / (16 * 20))


def test_tracking_none_uses_monogs_masks_and_ssim_combination():
    r, g = _img(16, (3, 24, 24), 0.0, 1.0), _img(17, (3, 24, 24))
    opacity = torch.ones(24, 24, dtype=D64)
    cfg = _cfg(weighting="none", loss="l1", ssim_term=True, bitdepth=8, normalize="kept_pixels")
    loss, st = tracking_photometric_loss(r, g, cfg=cfg, a=0.0, b=0.0, opacity=opacity)
    m = rgb_boundary_mask(g) & monogs_edge_mask(g)
    l_photo = ((r - g).abs() * m).sum() / (3 * m.sum())
    l_ssim = 0.5 * (1 - kornia.metrics.ssim(r[None], g[None], 11).mean())
    assert float(loss) == pytest.approx(float(0.2 * l_ssim + 0.8 * l_photo), rel=1e-10)
    assert st["mean_weight"] == 1.0 and st["masked_fraction"] == pytest.approx(float(m.float().mean()))
    # precomputed per-frame weights give the same loss
    pw = tracking_pixel_weights(g, cfg)
    loss_pw, _ = tracking_photometric_loss(r, g, cfg=cfg, a=0.0, b=0.0, opacity=opacity, pixel_weights=pw)
    assert float(loss_pw) == float(loss)


def test_empty_mask_gives_zero_not_nan():
    r, g = _img(18), torch.zeros(3, 20, 24, dtype=D64)  # all below the boundary threshold
    loss, st = tracking_photometric_loss(r.requires_grad_(True), g, cfg=_cfg(), a=0.0, b=0.0)
    assert loss.item() == 0.0 and st["masked_fraction"] == 0.0
    loss.backward()
    assert torch.isfinite(r.grad).all()


@pytest.mark.parametrize("loss,weighting,ssim,bd", list(itertools.product(["l1", "reinhard"], ["none", "scharr"],
                                                                          [False, True], [8, 16])))
def test_no_nonfinite_gradient_at_zero_one_and_clamp(loss, weighting, ssim, bd):
    g = _img(19, (3, 16, 16))
    g[:, :4] = 0.0
    g[:, 4:8] = 1.0
    base = _img(20, (3, 16, 16), 0.0, 2.0)
    base[:, :, :4] = 0.0  # exactly 0
    base[:, :, 4:8] = 1.0  # exactly 1
    f = log_color_init(base).requires_grad_(True)  # log features, so c = exp(f) ≥ 1e-6
    r0 = base.clone().requires_grad_(True)
    a = torch.tensor([0.5], dtype=D64, requires_grad=True)  # exposure pushes most pixels above 1
    b = torch.tensor([0.0], dtype=D64, requires_grad=True)
    opacity = torch.ones(1, 16, 16, dtype=D64, requires_grad=True)
    cfg = _cfg(loss=loss, weighting=weighting, ssim_term=ssim, bitdepth=bd)
    depth = torch.ones(1, 16, 16, dtype=D64, requires_grad=True)
    gt_depth = torch.ones(16, 16, dtype=D64)
    gt_depth[0] = 0.0
    for render in (r0, torch.exp(f)):
        lt, _ = tracking_loss(render, depth, g, gt_depth, cfg=cfg, a=a, b=b, opacity=opacity)
        lm, _ = mapping_loss(render, depth, g, gt_depth, cfg=cfg, a=a, b=b)
        (lt + lm).backward()
    for t in (r0, f, a, b, opacity, depth):
        assert torch.isfinite(t.grad).all()
    x0 = torch.zeros(3, 16, 16, dtype=D64, requires_grad=True)  # a render of exactly 0 against itself
    ssim_loss(x0, x0.detach(), bd).backward()
    scharr_gradient_magnitude(x0).sum().backward()
    assert torch.isfinite(x0.grad).all()


def test_depth_l1_and_rgbd_mixes():
    rd = torch.tensor([[1.0, 2.0], [3.0, 5.0]], dtype=D64)
    gd = torch.tensor([[1.5, 0.0], [2.0, 4.0]], dtype=D64)
    assert float(depth_l1(rd, gd, normalize="kept_pixels")) == pytest.approx((0.5 + 1 + 1) / 3)
    keep = torch.tensor([[True, True], [False, True]])
    assert float(depth_l1(rd[None], gd, keep, normalize="kept_pixels")) == pytest.approx(0.75)
    assert float(depth_l1(rd, gd)) == pytest.approx((0.5 + 1 + 1) / 4)  # MonoGS: over all pixels
    assert float(depth_l1(rd[None], gd, keep)) == pytest.approx(1.5 / 4)

    g = _img(21, (3, 2, 2), 0.2, 1.0)
    r = _img(22, (3, 2, 2), 0.2, 1.0)
    cfg = _cfg(weighting="scharr", normalize="kept_pixels")
    opacity = torch.tensor([[[1.0, 1.0], [0.5, 0.99]]], dtype=D64)
    lt, st = tracking_loss(r, rd[None], g, gd, cfg=cfg, a=0.0, b=0.0, opacity=opacity)
    photo, _ = tracking_photometric_loss(r, g, cfg=cfg, a=0.0, b=0.0, opacity=opacity)
    dl = (0.5 + 1.0) / 2  # opacity > 0.95 ∧ gt > 0 keeps (0, 0) and (1, 1)
    assert float(lt) == pytest.approx(0.9 * float(photo) + 0.1 * dl)
    assert st["l_depth"] == pytest.approx(dl)

    iso = torch.tensor(0.03, dtype=D64)
    lm, sm = mapping_loss(r, rd, g, gd, cfg=cfg, a=0.0, b=0.0, isotropy=iso)
    mphoto, _ = mapping_photometric_loss(r, g, cfg=cfg, a=0.0, b=0.0)
    assert float(lm) == pytest.approx(0.9 * float(mphoto) + 0.1 * (0.5 + 1 + 1) / 3 + 10 * 0.03)
    assert sm["l_isotropy"] == pytest.approx(0.03)
    # MonoGS's normalisation (default): depth also over all pixels, in tracking and mapping
    lt, st = tracking_loss(r, rd[None], g, gd, cfg=_cfg(weighting="scharr"), a=0.0, b=0.0, opacity=opacity)
    assert st["l_depth"] == pytest.approx((0.5 + 1.0) / 4)
    _, sm = mapping_loss(r, rd, g, gd, cfg=_cfg(weighting="scharr"), a=0.0, b=0.0)
    assert sm["l_depth"] == pytest.approx((0.5 + 1 + 1) / 4)
