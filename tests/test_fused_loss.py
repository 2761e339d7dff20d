"""The cached-target photometric path (``rawslam_exp.hdr.fused``: the GT half in a PhotometricTarget; backward by
numba kernels forming value and gradients in one pass (default), analytic in one torch node, or autograd on the
readable operations) against the readable functions of ``rawslam_exp.hdr.loss``, which stay the definitions: loss
values, stats and gradients (render, opacity, exposure a and b) in float64 to 1e-10 relative; in float32, the
autograd backward bit for bit and the kernel to float32 rounding.
"""
from __future__ import annotations

import itertools

import pytest
import torch

from rawslam_exp.hdr.fused import BACKWARDS, _GaussianWindow, photometric_target
from rawslam_exp.hdr.loss import (PhotometricConfig, depth_l1, mapping_loss, mapping_photometric_loss,
                                  rgb_boundary_mask, ssim_map, tracking_loss, tracking_photometric_loss,
                                  tracking_pixel_weights)
from rawslam_exp.hdr.tonemap import tonemap_for_ssim

H, W = 18, 23
RTOL = 1e-10
CASES = list(itertools.product(["reinhard", "l1"], [8, 16], [True, False], ["all_pixels", "kept_pixels"],
                               [False, True]))


def _scene(seed: int, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    gt = torch.rand(3, H, W, generator=g, dtype=dtype) * 1.1
    gt[:, :4, :5] = 0.002  # a dark corner: the boundary mask and the edge mask drop pixels
    render = gt + 0.15 * torch.randn(3, H, W, generator=g, dtype=dtype)
    render[0, 5, 5] = gt[0, 5, 5]  # a zero residual (|·|'s subgradient)
    render[1, 6, 6] = 1.3  # above 1: the clamp and the SSIM tonemap cut it
    render[2, 7, 7] = -0.05  # below 0
    opacity = torch.rand(1, H, W, generator=g, dtype=dtype)
    valid = torch.rand(1, H, W, generator=g) > 0.25
    depth_gt = torch.rand(H, W, generator=g, dtype=dtype) + 0.5
    depth_gt[0, :3] = 0.0
    depth = depth_gt[None] + 0.1 * torch.randn(1, H, W, generator=g, dtype=dtype)
    return gt, render, opacity, valid, depth_gt, depth


def _grads(fn, render, opacity, depth):
    """fn(render, opacity, depth, a, b) → (loss, stats); returns (loss, stats, grads of all five inputs)."""
    leaves = [render.clone().requires_grad_(), opacity.clone().requires_grad_(), depth.clone().requires_grad_(),
              torch.tensor([0.12], dtype=render.dtype, requires_grad=True),
              torch.tensor([0.03], dtype=render.dtype, requires_grad=True)]
    loss, stats = fn(*leaves)
    loss.backward()
    return loss.detach(), stats, [torch.zeros_like(x) if x.grad is None else x.grad for x in leaves]


def _assert_same(readable, fused):
    (l0, s0, g0), (l1, s1, g1) = readable, fused
    assert torch.allclose(l1, l0, rtol=RTOL, atol=0), (float(l0), float(l1))
    assert s0.keys() == s1.keys()
    for k in s0:
        if s0[k] is None:
            assert s1[k] is None, k
        else:
            assert s1[k] == pytest.approx(s0[k], rel=RTOL, abs=1e-15), k
    for name, a, b in zip(("render", "opacity", "depth", "a", "b"), g0, g1):
        scale = float(a.abs().max()) or 1.0
        assert float((a - b).abs().max()) <= RTOL * scale, name
    assert any(float(g.abs().max()) > 0 for g in g0[:1])  # the render gradient is not trivially zero


@pytest.mark.parametrize("backward", BACKWARDS)
@pytest.mark.parametrize("loss,bits,ssim,normalize,clamp", CASES)
@pytest.mark.parametrize("weighting", ["scharr", "none"])
def test_tracking_loss_matches_readable(loss, bits, ssim, normalize, clamp, weighting, backward):
    cfg = PhotometricConfig(loss=loss, bitdepth=bits, ssim_term=ssim, normalize=normalize, clamp_render=clamp,
                            weighting=weighting)
    gt, render, opacity, valid, depth_gt, depth = _scene(hash((loss, bits, ssim, normalize, clamp)) % 1000)
    mask, w = tracking_pixel_weights(gt, cfg, valid)
    target = photometric_target(gt, cfg, mask=mask, weight=w, ssim_mask=valid, backward=backward)

    def readable(r, o, d, a, b):
        return tracking_loss(r, d, gt, depth_gt, cfg=cfg, a=a, b=b, opacity=o, valid=valid, pixel_weights=(mask, w))

    def fused(r, o, d, a, b):
        return tracking_loss(r, d, gt, depth_gt, cfg=cfg, a=a, b=b, opacity=o, target=target)

    _assert_same(_grads(readable, render, opacity, depth), _grads(fused, render, opacity, depth))


@pytest.mark.parametrize("backward", BACKWARDS)
@pytest.mark.parametrize("loss,bits,ssim,normalize,clamp", CASES)
def test_per_iteration_masks_replace_the_targets(loss, bits, ssim, normalize, clamp, backward):
    """SplaTAM-style: a GT-only target, the mask / weight / SSIM mask given per call; no opacity factor."""
    cfg = PhotometricConfig(loss=loss, bitdepth=bits, ssim_term=ssim, normalize=normalize, clamp_render=clamp)
    gt, render, opacity, valid, _, _ = _scene(7)
    base_mask, w = tracking_pixel_weights(gt, cfg)
    target = photometric_target(gt, cfg, backward=backward)

    def run(use_target):
        def fn(r, o, d, a, b):
            sil = o.detach() > 0.3  # a mask that depends on the render, as SplaTAM's silhouette
            m = sil & valid
            return tracking_photometric_loss(r, gt, cfg=cfg, a=a, b=b, valid=m, pixel_weights=(base_mask & m, w),
                                             target=target if use_target else None)
        return _grads(fn, render, opacity, opacity)

    _assert_same(run(False), run(True))


@pytest.mark.parametrize("backward", BACKWARDS)
@pytest.mark.parametrize("loss,bits,ssim,normalize,clamp", CASES)
@pytest.mark.parametrize("masked", [True, False])
def test_mapping_loss_matches_readable(loss, bits, ssim, normalize, clamp, masked, backward):
    cfg = PhotometricConfig(loss=loss, bitdepth=bits, ssim_term=ssim, normalize=normalize, clamp_render=clamp)
    gt, render, opacity, _, depth_gt, depth = _scene(11)
    valid = rgb_boundary_mask(gt, 0.05) if masked else None
    target = photometric_target(gt, cfg, mask=valid, ssim_mask=valid, backward=backward)

    def readable(r, o, d, a, b):
        return mapping_loss(r, d, gt, depth_gt, cfg=cfg, a=a, b=b, valid=valid)

    def fused(r, o, d, a, b):
        return mapping_loss(r, d, gt, depth_gt, cfg=cfg, a=a, b=b, target=target)

    _assert_same(_grads(readable, render, opacity, depth), _grads(fused, render, opacity, depth))


@pytest.mark.parametrize("backward", BACKWARDS)
def test_opacity_as_plain_image_and_float_exposure(backward):
    """(H, W) opacity (the readable functions accept it) and a = b = 0.0 as floats (MonoGS's initial map)."""
    cfg = PhotometricConfig()
    gt, render, opacity, valid, _, _ = _scene(3)
    mask, w = tracking_pixel_weights(gt, cfg, valid)
    target = photometric_target(gt, cfg, mask=mask, weight=w, ssim_mask=valid, backward=backward)
    out = []
    for tgt in (None, target):
        r, o = render.clone().requires_grad_(), opacity[0].clone().requires_grad_()
        kw = dict(target=tgt) if tgt is not None else dict(valid=valid, pixel_weights=(mask, w))
        loss, _ = tracking_photometric_loss(r, gt, cfg=cfg, a=0.0, b=0.0, opacity=o, **kw)
        loss.backward()
        out.append((loss.detach(), r.grad, o.grad))
    for a, b in zip(*out):
        assert torch.allclose(b, a, rtol=RTOL, atol=1e-18)
    assert out[1][2].shape == (H, W)


def test_target_holds_the_gt_half_of_ssim():
    cfg = PhotometricConfig(bitdepth=16)
    gt = _scene(5)[0]
    t = photometric_target(gt, cfg)
    ys = tonemap_for_ssim(gt, 16)
    assert torch.equal(t.ssim_gt, ys)
    smap = ssim_map(ys[None], ys[None])  # SSIM of an image with itself is 1 wherever the window sees variance
    assert float(smap.min()) > 0.99
    assert t.sigma_y2.shape == (1, 3, H, W) and float(t.sigma_y2.min()) > -1e-12
    assert photometric_target(gt, PhotometricConfig(ssim_term=False)).ssim_gt is None


@pytest.mark.parametrize("shape", [(18, 23), (12, 40)])
def test_window_adjoint_is_the_transpose(shape):
    """<A x, g> = <x, Aᵀ g> for the SSIM window (reflect border included)."""
    g = torch.Generator().manual_seed(0)
    x = torch.rand(1, 4, *shape, generator=g, dtype=torch.float64)
    y = torch.rand(1, 4, *shape, generator=g, dtype=torch.float64)
    win = _GaussianWindow(x)
    lhs = float((win(x) * y).sum())
    rhs = float((x * win.adjoint(y)).sum())
    assert rhs == pytest.approx(lhs, rel=1e-12)


def test_mapping_target_and_valid_together_is_an_error():
    cfg = PhotometricConfig()
    gt, render, _, valid, _, _ = _scene(1)
    with pytest.raises(ValueError, match="valid"):
        mapping_photometric_loss(render, gt, cfg=cfg, a=0.0, b=0.0, valid=valid, target=photometric_target(gt, cfg))


def test_bad_shapes_name_the_problem():
    cfg = PhotometricConfig()
    gt = _scene(1)[0]
    with pytest.raises(ValueError, match=r"\(3, H, W\)"):
        photometric_target(gt[None], cfg)
    target = photometric_target(gt, cfg)
    with pytest.raises(ValueError, match="render shape"):
        mapping_photometric_loss(gt[:, :-1], gt, cfg=cfg, a=0.0, b=0.0, target=target)


def _float32_pair(cfg: PhotometricConfig, backward: str, seed: int):
    """(readable, cached-target) ``_grads`` of the tracking loss on a float32 scene, the target with ``backward``."""
    gt, render, opacity, valid, depth_gt, depth = (t.float() if t.is_floating_point() else t for t in _scene(seed))
    mask, w = tracking_pixel_weights(gt, cfg)
    target = photometric_target(gt, cfg, mask=mask, weight=w, backward=backward)
    readable = _grads(lambda r, o, d, a, b: tracking_loss(r, d, gt, depth_gt, cfg=cfg, a=a, b=b, opacity=o,
                                                          pixel_weights=(mask, w)), render, opacity, depth)
    fused = _grads(lambda r, o, d, a, b: tracking_loss(r, d, gt, depth_gt, cfg=cfg, a=a, b=b, opacity=o,
                                                       target=target), render, opacity, depth)
    return readable, fused


@pytest.mark.parametrize("loss,bits,ssim,normalize,clamp", CASES[::3])
def test_autograd_backward_is_bit_identical_in_float32(loss, bits, ssim, normalize, clamp):
    """``engine.photometric_backward=autograd``: the readable operations in the readable order, so float32 runs
    (the default dtype) track exactly as the readable path — the kernel and analytic backwards differ in the last
    bits, which the tracking loop's convergence test (``|tau| < 1e-4``) can turn into a different iteration
    count."""
    readable, fused = _float32_pair(PhotometricConfig(loss=loss, bitdepth=bits, ssim_term=ssim, normalize=normalize,
                                                      clamp_render=clamp), "autograd", seed=2)
    assert torch.equal(readable[0], fused[0]) and readable[1] == fused[1]
    for a, b in zip(readable[2], fused[2]):
        assert torch.equal(a, b)


@pytest.mark.parametrize("loss,bits,ssim,normalize,clamp", CASES[1::3])
def test_kernel_backward_in_float32_is_close(loss, bits, ssim, normalize, clamp):
    """The default ``kernel`` backward in float32 (the runs' dtype): its arithmetic is float32 as the readable
    path's, in another order, so value and gradients agree to float32 rounding, not bit for bit."""
    readable, fused = _float32_pair(PhotometricConfig(loss=loss, bitdepth=bits, ssim_term=ssim, normalize=normalize,
                                                      clamp_render=clamp), "kernel", seed=4)
    assert fused[0].dtype == torch.float32
    assert float(fused[0]) == pytest.approx(float(readable[0]), rel=1e-5)
    for name, a, b in zip(("render", "opacity", "depth", "a", "b"), readable[2], fused[2]):
        assert b.dtype == torch.float32, name
        assert float((a - b).abs().max()) <= 1e-4 * (float(a.abs().max()) or 1.0), name


def test_default_backward_is_the_configs():
    """``photometric_target`` without ``backward`` takes ``PhotometricConfig.backward`` (``engine.photometric_backward``)."""
    gt = _scene(1)[0]
    assert photometric_target(gt, PhotometricConfig()).backward == "kernel"
    assert photometric_target(gt, PhotometricConfig(backward="autograd")).backward == "autograd"


def test_unknown_backward_is_an_error():
    with pytest.raises(ValueError, match="backward"):
        photometric_target(_scene(1)[0], PhotometricConfig(), backward="nope")


def test_kernel_evaluation_after_warm_up_compiles_nothing():
    from numba.core import event

    from rawslam_exp.hdr import fused

    fused.warm_up(dtypes=("float32", "float64"))
    with event.install_recorder("numba:compile") as rec:
        for dtype in (torch.float32, torch.float64):
            for loss, bits, ssim, clamp in (("reinhard", 16, True, False), ("l1", 8, False, True)):
                cfg = PhotometricConfig(loss=loss, bitdepth=bits, ssim_term=ssim, clamp_render=clamp)
                gt, render, opacity, valid, depth_gt, depth = (t.to(dtype) if t.is_floating_point() else t
                                                               for t in _scene(5))
                _grads(lambda r, o, d, a, b: tracking_loss(  # noqa: B023
                    r, d, gt, depth_gt, cfg=cfg, a=a, b=b, opacity=o,  # noqa: B023
                    target=photometric_target(gt, cfg, backward="kernel")), render, opacity, depth)  # noqa: B023
    assert rec.buffer == [], [ev for _, ev in rec.buffer][:3]


def _composed_tracking_loss(r, d, gt, depth_gt, cfg, a, b, o, target):
    """What ``loss.tracking_loss`` computed before its one-node kernel path: the kernel photometric term, then
    the depth term and the mix as torch ops (autograd differentiates them)."""
    photo, stats = tracking_photometric_loss(r, gt, cfg=cfg, a=a, b=b, opacity=o, target=target)
    op_mask = o.detach().reshape(depth_gt.shape) > cfg.depth_opacity_threshold
    l_depth = depth_l1(d, depth_gt, op_mask, cfg.normalize)
    loss = cfg.tracking_alpha * photo + (1.0 - cfg.tracking_alpha) * l_depth
    return loss, {**stats, "l_depth": float(l_depth.detach()), "loss": float(loss.detach())}


@pytest.mark.parametrize("loss,bits,ssim,normalize,clamp", CASES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_one_node_tracking_loss_is_the_composition_bit_for_bit(loss, bits, ssim, normalize, clamp, dtype):
    """``tracking_loss`` with a kernel target is one node (``hdr.fused.TrackingKernel``); its value, stats and the
    gradients of render, depth, opacity, a and b equal the composition's exactly (float32 runs track as before)."""
    cfg = PhotometricConfig(loss=loss, bitdepth=bits, ssim_term=ssim, normalize=normalize, clamp_render=clamp)
    gt, render, opacity, valid, depth_gt, depth = (t.to(dtype) if t.is_floating_point() else t for t in _scene(3))
    opacity[0, 2, :6] = 0.96   # above the depth mask's 0.95, so the depth term keeps pixels
    opacity[0, 3, :6] = 0.95   # at it (dropped: the test is strict)
    depth[0, 2, 1] = depth_gt[2, 1]  # a zero depth residual
    mask, w = tracking_pixel_weights(gt, cfg)
    target = photometric_target(gt, cfg, mask=mask, weight=w, backward="kernel")
    one = _grads(lambda r, o, d, a, b: tracking_loss(r, d, gt, depth_gt, cfg=cfg, a=a, b=b, opacity=o,
                                                     target=target), render, opacity, depth)
    composed = _grads(lambda r, o, d, a, b: _composed_tracking_loss(r, d, gt, depth_gt, cfg, a, b, o, target),
                      render, opacity, depth)
    loss_node = tracking_loss(render.clone().requires_grad_(), depth, gt, depth_gt, cfg=cfg, a=0.0, b=0.0,
                              opacity=opacity, target=target)[0]
    assert type(loss_node.grad_fn).__name__ == "TrackingKernelBackward"
    assert one[0].dtype == dtype and torch.equal(one[0], composed[0]), (float(one[0]), float(composed[0]))
    assert one[1] == composed[1]
    for name, a, b in zip(("render", "opacity", "depth", "a", "b"), composed[2], one[2]):
        assert b.dtype == dtype and torch.equal(a, b), (name, float((a - b).abs().max()))
    assert float(one[2][2].abs().max()) > 0 and one[1]["l_depth"] > 0  # the depth term is not trivially off


def test_one_node_tracking_loss_is_not_taken_for_other_configs():
    """A target built for another config, or a per-call mask, goes the composed way (the node uses the target's)."""
    cfg = PhotometricConfig()
    gt, render, opacity, valid, depth_gt, depth = _scene(1)
    target = photometric_target(gt, cfg, backward="kernel")
    other = PhotometricConfig(tracking_alpha=0.5)
    loss, _ = tracking_loss(render.requires_grad_(), depth, gt, depth_gt, cfg=other, a=0.0, b=0.0, opacity=opacity,
                            target=target)
    assert type(loss.grad_fn).__name__ != "TrackingKernelBackward"
    loss, _ = tracking_loss(render, depth, gt, depth_gt, cfg=cfg, a=0.0, b=0.0, opacity=opacity, target=target,
                            valid=valid)
    assert type(loss.grad_fn).__name__ != "TrackingKernelBackward"


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", [(90, 160), (18, 23), (12, 14), (13, 11), (11, 12), (40, 17)])
def test_eleven_tap_window_kernels_are_the_general_ones_bit_for_bit(shape, dtype):
    """The unrolled 11-tap SSIM window and its adjoint (the path every run takes) against the general tap-outer
    kernels, on the 9-map stacks they filter: the same values exactly, border rows and columns included."""
    import numpy as np

    from rawslam_exp.hdr import _photometric_kernels as pk

    H_, W_ = shape
    k = _GaussianWindow(torch.zeros(1, dtype=dtype)).k.numpy()
    assert k.shape == (11,)
    stack = (np.random.default_rng(H_ * W_).random(9 * H_ * W_) - 0.3).astype(k.dtype)
    for general, eleven in ((pk.window_filter, pk.window_filter_11),
                            (pk.window_filter_adjoint, pk.window_filter_adjoint_11)):
        want, got = np.empty_like(stack), np.full_like(stack, np.nan)
        general(stack, k, H_, W_, want)
        eleven(stack, k, H_, W_, got)
        assert np.array_equal(got, want), (general.__name__, float(np.nanmax(np.abs(got - want))))
    # the moments formed while the rows are read: the stack's kernel, then the window
    xs, ys = stack[: 3 * H_ * W_], stack[3 * H_ * W_: 6 * H_ * W_]
    moments = np.empty(9 * H_ * W_, k.dtype)
    pk.ssim_moments(xs, ys, moments)
    want, got = np.empty_like(moments), np.full_like(moments, np.nan)
    pk.window_filter(moments, k, H_, W_, want)
    pk.ssim_window_11(xs, ys, k, H_, W_, got)
    assert np.array_equal(got, want), float(np.nanmax(np.abs(got - want)))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_eleven_tap_window_kernels_do_not_depend_on_the_threads(dtype):
    """The 11-tap kernels filter their maps in parallel, each with its own scratch rows: one thread and all of
    them give the same bits (a scratch buffer shared between maps would not), and repeated calls too."""
    import numba
    import numpy as np

    from rawslam_exp.hdr import _photometric_kernels as pk

    H_, W_ = 90, 160
    k = _GaussianWindow(torch.zeros(1, dtype=dtype)).k.numpy()
    stack = (np.random.default_rng(7).random(9 * H_ * W_) - 0.3).astype(k.dtype)
    xs, ys = stack[: 3 * H_ * W_], stack[3 * H_ * W_: 6 * H_ * W_]
    calls = {"window_filter_11": lambda out: pk.window_filter_11(stack, k, H_, W_, out),
             "window_filter_adjoint_11": lambda out: pk.window_filter_adjoint_11(stack, k, H_, W_, out),
             "ssim_window_11": lambda out: pk.ssim_window_11(xs, ys, k, H_, W_, out)}
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        serial = {}
        for name, call in calls.items():
            serial[name] = np.full_like(stack, np.nan)
            call(serial[name])
    finally:
        numba.set_num_threads(threads)
    for name, call in calls.items():
        for _ in range(3):
            got = np.full_like(stack, np.nan)
            call(got)
            assert np.array_equal(got, serial[name]), (name, numba.get_num_threads())


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_tonemap_epsilon_in_the_kernel_is_torchs_add(dtype):
    """The 16-bit SSIM tonemap's + ε, formed in ``photometric_pixels`` (``xc_add``), equals torch's
    ``clamp(x, 0, 1).add_(ε)`` bit for bit (what the kernel path did before), and without ``xc_add`` xc is the
    plain clamp."""
    import numpy as np

    from rawslam_exp.hdr import _photometric_kernels as pk
    from rawslam_exp.hdr.tonemap import TONEMAP_EPS

    g = torch.Generator().manual_seed(3)
    render = (torch.rand(3 * 40 * 17, generator=g, dtype=dtype) * 1.4 - 0.2)
    render[:5] = torch.tensor([0.0, -0.0, 1.0, 1e-9, -1e-30], dtype=dtype)
    R = render.numpy()
    dt = R.dtype
    ones = np.ones(40 * 17, dt)
    for clamp in (True, False):
        outs = {}
        for add in (True, False):
            x, xc, gx, go = np.empty_like(R), np.empty_like(R), np.empty_like(R), np.empty_like(ones)
            pk.photometric_pixels(R, np.ones(3, dt), np.zeros(3, dt), ones, R.copy(), ones, dt.type(1.0), True,
                                  clamp, add, TONEMAP_EPS, x, xc, gx, go)
            outs[add] = xc
        plain = torch.from_numpy(R).clamp(0.0, 1.0)
        assert np.array_equal(outs[False], plain.numpy())
        assert np.array_equal(outs[True], plain.clone().add_(TONEMAP_EPS).numpy())
