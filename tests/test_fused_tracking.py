"""The MonoGS tracking iteration without autograd (``backbones.base.FusedTrackingStep``) against the autograd loop it
replaces: the gradients handed to Adam, the loss and its stats bit for bit on a random map, and whole tracked
trajectories bit for bit, with the fused path checked to be the one taken."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from backbones import make_backbone
from backbones.base import FusedTrackingStep, View
from rawslam_exp.bench.raster import make_scene
from rawslam_exp.compose import compose
from rawslam_exp.engine.render import profile, rasterize
from rawslam_exp.hdr.fused import photometric_target
from rawslam_exp.hdr.loss import PhotometricConfig, tracking_loss, tracking_pixel_weights
from rawslam_exp.runner import open_configured_scene, scene_info

W, H = 48, 32


def _view(dtype, seed: int, exposure: bool):
    means, quats, scales, opac, colors, w2c, K = make_scene(300, W, H, dtype, seed=seed)
    g = torch.Generator().manual_seed(seed)
    acts = {"means": means, "quats": quats, "scales": scales, "opacities": opac, "colors": colors}
    with torch.no_grad():
        gt = rasterize(**acts, w2c=w2c, K=K, width=W, height=H, alpha_threshold=1 / 255)
    image = (gt.color + 0.05 * torch.rand(3, H, W, generator=g, dtype=dtype)).clamp_min(0)
    depth = (gt.depth[0] * (1 + 0.02 * torch.rand(H, W, generator=g, dtype=dtype)))
    start = w2c.clone()
    start[:3, 3] += torch.tensor([0.01, -0.02, 0.015], dtype=dtype)     # off the GT pose: a real gradient

    def leaf(n, grad):
        return torch.zeros(n, dtype=dtype, requires_grad=grad)
    view = View(index=1, w2c=start, rot=leaf(3, True), trans=leaf(3, True), a=leaf(1, exposure),
                b=leaf(1, exposure), image=image, depth=depth, rgb_mask=torch.ones(1, H, W, dtype=torch.bool))
    return acts, K, view


def _autograd_grads(acts, K, view, target, cfg):
    out = rasterize(**acts, w2c=view.posed_w2c(), K=K, width=W, height=H, alpha_threshold=1 / 255)
    loss, stats = tracking_loss(out.color, out.depth, view.image, view.depth, cfg=cfg, a=view.a, b=view.b,
                                opacity=out.alpha, target=target)
    loss.backward()
    return loss.detach(), stats


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("method", ["ours_hdr", "vanilla_hdr"])
@pytest.mark.parametrize("exposure", [True, False])
def test_gradients_loss_and_stats_are_the_autograd_loops(dtype, method, exposure):
    cfg = PhotometricConfig(**{"ours_hdr": dict(loss="reinhard", weighting="scharr", ssim_term=True, bitdepth=16),
                               "vanilla_hdr": dict(loss="l1", weighting="none", ssim_term=False, bitdepth=16)}[method])
    acts, K, view = _view(dtype, seed=3, exposure=exposure)
    mask, w = tracking_pixel_weights(view.image, cfg)
    target = photometric_target(view.image, cfg, mask=mask, weight=w)
    assert FusedTrackingStep.applies("fast", acts, target, cfg, view.depth)
    step = FusedTrackingStep(acts, K, W, H, 1 / 255, target, view.depth)
    for it in range(3):                       # later iterations: after a step and a fold, as in the loop
        leaves = (view.trans, view.rot, view.a, view.b)
        loss_f, stats_f = step.loss_and_grads(view)
        grads_f = [None if x.grad is None else x.grad.clone() for x in leaves]
        for x in leaves:
            x.grad = None
        loss_a, stats_a = _autograd_grads(acts, K, view, target, cfg)
        grads_a = [None if x.grad is None else x.grad.clone() for x in leaves]
        assert np.asarray(loss_f).dtype == np.dtype(str(dtype).replace("torch.", "")), it
        assert float(loss_f) == float(loss_a) and stats_f == stats_a, it
        for name, gf, ga in zip(("trans", "rot", "a", "b"), grads_f, grads_a):
            assert (gf is None) == (ga is None), name
            if ga is not None:
                assert gf.dtype == ga.dtype and torch.equal(gf, ga), (name, it)
        assert float(grads_a[0].abs().max()) > 0
        with torch.no_grad():                  # an Adam-like move, then fold as the loop does
            view.trans -= 1e-3 * torch.sign(view.trans.grad)
            view.rot -= 1e-3 * torch.sign(view.rot.grad)
        for x in leaves:
            x.grad = None
        view.fold_increment()


def test_not_applied_where_the_loss_is_not_one_kernel_node():
    cfg = PhotometricConfig(backward="autograd")
    acts, K, view = _view(torch.float32, seed=1, exposure=True)
    target = photometric_target(view.image, cfg)
    assert not FusedTrackingStep.applies("fast", acts, target, cfg, view.depth)
    kernel_cfg = PhotometricConfig()
    kernel_target = photometric_target(view.image, kernel_cfg)
    assert FusedTrackingStep.applies("fast", acts, kernel_target, kernel_cfg, view.depth)
    assert not FusedTrackingStep.applies("reference", acts, kernel_target, kernel_cfg, view.depth)


def test_profile_counts_fused_iterations_as_tracking():
    cfg = PhotometricConfig()
    acts, K, view = _view(torch.float32, seed=2, exposure=True)
    step = FusedTrackingStep(acts, K, W, H, 1 / 255, photometric_target(view.image, cfg), view.depth)
    with profile.profiling() as prof:
        for _ in range(4):
            step.loss_and_grads(view)
    assert prof.iterations["tracking"] == 4 and prof.renders["tracking"] == 4
    assert prof.iterations["mapping"] == 0
    secs = prof.seconds["tracking"]
    assert secs["raster_fwd"] > 0 and secs["raster_bwd"] > 0 and secs["loss_fwd"] > 0
    assert {"raster_fwd", "raster_bwd_pose", "project_bwd_pose"} <= set(prof.kernels["tracking"])


@pytest.mark.parametrize("method", ["ours_hdr", "baseline_ldr"])
def test_tracked_trajectory_is_the_autograd_loops_bit_for_bit(method, monkeypatch):
    """A MonoGS run on the synthetic smoke scene, fused step on (counted) and off: identical poses."""
    cfg = compose([f"method={method}", "scene=synthetic/standard", "debug=smoke", "scene.max_frames=5"])
    scene = open_configured_scene(cfg)
    calls = []
    original = FusedTrackingStep.loss_and_grads

    def counted(self, view):
        calls.append(view.index)
        return original(self, view)

    def run():
        bb = make_backbone(str(cfg.backbone.name), cfg, scene_info(scene), 0)
        for f in scene.frames:
            bb.process(f)
        return bb.result().est_c2w

    monkeypatch.setattr(FusedTrackingStep, "loss_and_grads", counted)
    fused = run()
    assert len(set(calls)) == len(scene.frames) - 1       # every tracked frame went the fused way
    monkeypatch.setattr(FusedTrackingStep, "applies", staticmethod(lambda *a: False))
    n_calls = len(calls)
    autograd = run()
    assert len(calls) == n_calls
    assert np.array_equal(fused, autograd)
    assert not np.allclose(fused[1:], fused[0])           # the poses moved: tracking did something
