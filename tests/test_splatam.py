"""The SplaTAM-style backbone: silhouette-masked tracking, silhouette densification, isotropic map, the HDR
switches acting through the engine, determinism and failure handling (debug=smoke, a few TUM frames)."""
import numpy as np
import pytest
from conftest import run_smoke_seed
import torch

from backbones import BackboneStopped, make_backbone
from backbones.splatam import SplaTAMBackbone
from rawslam_exp.compose import compose
from rawslam_exp.runner import open_configured_scene, scene_info

TUM = ["backbone=splatam", "scene=tum/fr1_rpy_test", "bitdepth=8", "debug=smoke", "scene.max_frames=5"]
PLAIN = ["loss=l1", "weighting=none", "ssim_term=false"]  # no window or image-wide term reaches across the mask


@pytest.fixture(scope="module")
def tum_scene():
    return open_configured_scene(compose(TUM))


def make(scene, overrides=(), seed=0) -> SplaTAMBackbone:
    cfg = compose(TUM + list(overrides))
    return make_backbone("splatam", cfg, scene_info(scene), seed)


@pytest.fixture(scope="module")
def after_first(tum_scene):
    bb = make(tum_scene, PLAIN)
    bb.process(tum_scene.frames[0])
    return bb


def test_smoke_run_tracks_and_renders(tum_scene):
    bb = make(tum_scene, ["method=splatam_ldr", "backbone.tracking.iters=100"])
    rows = [bb.process(f) for f in tum_scene.frames]
    res = bb.result([1, 3])
    assert res.n_frames == 5 and np.isfinite(res.est_c2w).all()
    np.testing.assert_allclose(res.est_c2w[0], tum_scene.gt_c2w[0], atol=1e-5)  # frame 0 anchored at GT
    # SplaTAM keyframes: frame 0, every 5th ((t + 1) % 5 == 0) and the second-to-last frame
    assert res.keyframes == [0, 3, 4]
    assert set(res.renders) == {1, 3} and res.renders[1]["color"].shape == (3, tum_scene.height, tum_scene.width)
    for key in ("frame", "iters", "loss", "l_photo", "l_depth", "masked_fraction", "mean_weight", "exposure_a",
                "exposure_b", "n_gaussians", "n_keyframes", "keyframe", "mapping_ms", "ms"):
        assert key in rows[1], key
    assert rows[1]["iters"] == 10  # 100 x iteration_scale 0.1
    assert all(r["loss"] <= r["last_loss"] for r in rows[1:])  # the lowest-loss pose is kept
    assert rows[1]["exposure_a"] == 0.0 and rows[1]["exposure_b"] == 0.0  # SplaTAM has no exposure affine
    assert bb.map.isotropic and bb.map.log_scales.shape[1] == 1
    # translation error of the tracked frames stays at smoke level (the camera turns, it barely moves)
    assert np.abs(res.est_c2w[:, :3, 3] - tum_scene.gt_c2w[:5, :3, 3]).max() < 0.05


def test_first_frame_seeds_every_valid_pixel_with_depth_radius(tum_scene, after_first):
    depth = tum_scene.frames[0].depth
    bb = make(tum_scene, PLAIN + ["backbone.mapping.iters=0"])
    bb.process(tum_scene.frames[0])
    assert len(bb.map) == int((depth > 0).sum())
    K = tum_scene.K
    radius = torch.exp(bb.map.log_scales[:, 0]).detach()
    z = torch.sort(depth[depth > 0].reshape(-1).to(radius)).values
    np.testing.assert_allclose(torch.sort(radius).values.numpy(), (z / ((K[0, 0] + K[1, 1]) / 2)).numpy(),
                               rtol=1e-5)


def test_tracking_loss_ignores_pixels_outside_the_silhouette(tum_scene, after_first):
    bb = after_first
    view = bb._view(tum_scene.frames[1], torch.as_tensor(bb.est_w2c[0], dtype=bb.dtype))
    base = bb._base_pixel_weights(view.image)

    def loss_and_grad(v):
        out = bb._render(bb.map, v.posed_w2c())
        loss, _ = bb.tracking_objective(out, v, base)
        (g,) = torch.autograd.grad(loss, v.trans)
        return float(loss.detach()), g, out.alpha.detach().reshape(bb.H, bb.W)

    loss0, g0, sil = loss_and_grad(view)
    outside = sil <= float(bb.bb.tracking.sil_thres)
    assert 0 < int(outside.sum()) < outside.numel()
    corrupted = bb._view(tum_scene.frames[1], view.w2c)
    corrupted.image = torch.where(outside[None], 1.0 - view.image, view.image)
    corrupted.depth = torch.where(outside, view.depth + 1.0, view.depth)
    loss1, g1, _ = loss_and_grad(corrupted)
    assert loss1 == pytest.approx(loss0, rel=1e-6)
    torch.testing.assert_close(g1, g0)
    # ... while a change inside the silhouette does move it
    inside = bb._view(tum_scene.frames[1], view.w2c)
    inside.image = torch.where(~outside[None], 1.0 - view.image, view.image)
    assert loss_and_grad(inside)[0] > loss0 * 1.5


def test_densification_only_where_the_silhouette_is_empty(tum_scene, after_first):
    bb = after_first
    n0 = len(bb.map)
    # the same frame at the same pose: the map already covers it
    again = bb._view(tum_scene.frames[0], torch.as_tensor(bb.est_w2c[0], dtype=bb.dtype))
    n_again = int(bb.densify_mask(again).sum())
    assert n_again < 0.05 * n0
    # a frame seen from farther to the side exposes empty space: that is where Gaussians go
    shifted = again.w2c.clone()
    shifted[0, 3] += 0.5
    moved = bb._view(tum_scene.frames[0], shifted)
    mask = bb.densify_mask(moved)
    out = bb._render(bb.map, shifted)
    empty = out.alpha.reshape(bb.H, bb.W) < 0.5
    assert int(mask.sum()) > 5 * max(1, n_again)
    assert bool((empty & (moved.depth > 0))[mask].float().mean() > 0.9)  # mostly the silhouette rule


def test_hdr_switches_act(tum_scene):
    synth = ["backbone=splatam", "scene=synthetic/standard", "debug=smoke", "scene.max_frames=2",
             "backbone.tracking.iters=20"]
    scene16 = open_configured_scene(compose(synth + ["bitdepth=16"]))
    runs = {}
    for name, ov in {"ldr": ["method=splatam_ldr"], "hdr": ["method=hdr_module"],
                     "reinhard": ["method=hdr_module", "loss=reinhard"]}.items():
        cfg = compose(synth + ov)
        scene = scene16 if int(cfg.bitdepth.bits) == 16 else open_configured_scene(cfg)
        bb = make_backbone("splatam", cfg, scene_info(scene), 0)
        rows = [bb.process(f) for f in scene.frames]
        runs[name] = (bb, rows)
    ldr, hdr, rein = runs["ldr"][0], runs["hdr"][0], runs["reinhard"][0]
    assert ldr.alpha_threshold == pytest.approx(1 / 255) and hdr.alpha_threshold == pytest.approx(1 / 65535)
    assert ldr.map.color_param.name == "linear" and hdr.map.color_param.name == "log"
    assert "l_ssim" in runs["ldr"][1][1] and "l_ssim" not in runs["hdr"][1][1]  # ssim_term on / off
    assert runs["reinhard"][1][1]["l_photo"] != pytest.approx(runs["hdr"][1][1]["l_photo"], rel=1e-3)
    assert rein.pcfg.loss == "reinhard"


def test_deterministic_for_a_seed(tum_scene):
    ov = ["backbone.tracking.iters=50", "backbone.mapping.iters=20"]
    a, b = make(tum_scene, ov, seed=3), make(tum_scene, ov, seed=3)
    for f in (tum_scene.frames[i] for i in range(3)):
        a.process(f)
        b.process(f)
    np.testing.assert_array_equal(a.result().est_c2w, b.result().est_c2w)
    assert len(a.map) == len(b.map)


def test_stops_on_non_finite_map(tum_scene):
    bb = make(tum_scene, ["backbone.mapping.iters=1"])
    bb.process(tum_scene.frames[0])
    bb.poison_map()
    with pytest.raises(BackboneStopped, match="non-finite"):
        bb.process(tum_scene.frames[1])


@pytest.mark.slow
def test_smoke_run_through_the_runner(tmp_path):
    out, _ = run_smoke_seed(tmp_path, ["method=splatam_ldr"], "s")
    assert "ate_rmse_cm" in out.metrics and "psnr" in out.metrics
