"""The Gaussian-SLAM-style backbone: the sub-map switch on motion, alpha³-weighted tracking, the best pose kept,
seeding where alpha < 0.6, the HDR switches, determinism and failure handling (debug=smoke, a few TUM frames)."""
import dataclasses
import math

import numpy as np
import pytest
from conftest import run_smoke_seed
import torch

from backbones import BackboneStopped, make_backbone
from backbones.gaussian_slam import GaussianSLAMBackbone, view_distribution
from rawslam_exp.compose import compose
from rawslam_exp.runner import open_configured_scene, scene_info

TUM = ["backbone=gaussian_slam", "scene=tum/fr1_rpy_test", "bitdepth=8", "debug=smoke", "scene.max_frames=4",
       "backbone.tracking.iters=100"]
PLAIN = ["loss=l1", "weighting=none", "ssim_term=false"]


@pytest.fixture(scope="module")
def tum_scene():
    return open_configured_scene(compose(TUM))


def make(scene, overrides=(), seed=0) -> GaussianSLAMBackbone:
    return make_backbone("gaussian_slam", compose(TUM + list(overrides)), scene_info(scene), seed)


@pytest.fixture(scope="module")
def after_first(tum_scene):
    bb = make(tum_scene, PLAIN)
    bb.process(tum_scene.frames[0])
    return bb


def test_smoke_run_tracks_and_renders(tum_scene):
    bb = make(tum_scene, ["method=gaussian_slam_ldr"])
    rows = [bb.process(tum_scene.frames[i]) for i in range(4)]
    res = bb.result([1, 3])
    assert res.n_frames == 4 and np.isfinite(res.est_c2w).all()
    np.testing.assert_allclose(res.est_c2w[0], tum_scene.gt_c2w[0], atol=1e-5)
    assert res.keyframes == [0, 1, 2, 3]  # map_every 1
    assert set(res.renders) == {1, 3} and res.renders[3]["color"].max() > 0.05
    # every frame is a keyframe: the evaluation protocol's "every 5th non-keyframe" falls back to every 5th frame
    assert set(bb.result(lambda kfs: [i for i in range(0, 3, 2) if i not in kfs]).renders) == {0, 2}
    for key in ("frame", "iters", "loss", "l_photo", "l_depth", "masked_fraction", "mean_weight", "exposure_a",
                "exposure_b", "n_gaussians", "n_keyframes", "keyframe", "mapping_ms", "ms", "submap"):
        assert key in rows[1], key
    assert all(r["loss"] <= r["last_loss"] for r in rows[1:])
    assert {r["submap"] for r in rows} == {0} and res.extra["n_submaps"] == 1  # a few cm: one sub-map
    assert not bb.active.map.isotropic
    assert np.abs(res.est_c2w[:, :3, 3] - tum_scene.gt_c2w[:4, :3, 3]).max() < 0.1


def _shift(w2c: np.ndarray, dx: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """Move the camera by dx along world x and turn it by yaw about world z (applied to camera-to-world)."""
    c2w = np.linalg.inv(w2c)
    a = math.radians(yaw_deg)
    R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    c2w = c2w.copy()
    c2w[:3, :3] = R @ c2w[:3, :3]
    c2w[0, 3] += dx
    return np.linalg.inv(c2w)


def test_motion_threshold_of_the_sub_map_switch(after_first):
    bb = after_first
    w2c0 = bb.est_w2c[0]
    c2w = lambda w: np.linalg.inv(w)  # noqa: E731
    assert not bb.should_start_submap(c2w(_shift(w2c0, dx=0.3)))
    assert bb.should_start_submap(c2w(_shift(w2c0, dx=0.6)))
    assert not bb.should_start_submap(c2w(_shift(w2c0, yaw_deg=40)))
    assert bb.should_start_submap(c2w(_shift(w2c0, yaw_deg=60)))


@pytest.mark.parametrize("jump,new", [(0.4, True), (0.05, False)])
def test_pose_jump_starts_a_new_sub_map(tum_scene, jump, new):
    # no tracking steps: the pose is the constant-velocity prediction, so an injected jump carries through
    bb = make(tum_scene, PLAIN + ["backbone.tracking.iters=0", "backbone.mapping.iters=10"])
    bb.process(tum_scene.frames[0])
    bb.process(tum_scene.frames[1])
    bb.est_w2c[1] = _shift(bb.est_w2c[0], dx=jump)  # frame 2 is predicted at 2 x jump from frame 0
    row = bb.process(tum_scene.frames[2])
    assert (row["submap"] == 1) == new and row["new_submap"] == int(new)
    if new:
        assert [s.first_frame for s in bb.submaps] == [0, 2]
        assert bb.frame_submap == {0: 0, 1: 0, 2: 1}
        assert bb._map_for(0) is bb.submaps[0].map and bb._map_for(2) is bb.submaps[1].map
        assert bb.submaps[1].keyframes[0].index == 2 and len(bb.submaps[0].keyframes) == 2
        res = bb.result([0, 2])
        assert res.n_gaussians == sum(len(s.map) for s in bb.submaps) and res.extra["n_submaps"] == 2
    else:
        assert len(bb.submaps) == 1


def test_tracking_loss_is_weighted_by_alpha_cubed(tum_scene, after_first):
    bb = after_first
    view = bb._view(tum_scene.frames[1], torch.as_tensor(bb.est_w2c[0], dtype=bb.dtype))
    base = bb._base_pixel_weights(view.image)
    with torch.no_grad():
        out = bb._render(bb.active.map, view.w2c)
        loss, stats = bb.tracking_objective(out, view, base)
        a3 = out.alpha.reshape(1, bb.H, bb.W) ** 3
        valid = (view.depth > 0)[None].to(a3)
        n = valid.sum()
        # default (MonoGS): unclamped render, sums over all pixels
        photo = (torch.abs(out.color - view.image) * a3 * valid).sum() / (3 * bb.H * bb.W)
        depth = (torch.abs(out.depth.reshape(1, bb.H, bb.W) - view.depth[None]) * a3 * valid).sum() / (bb.H * bb.W)
        alpha = float(bb.bb.tracking.alpha)
    assert float(loss) == pytest.approx(float(alpha * photo + (1 - alpha) * depth), rel=1e-5)
    default_pcfg = bb.pcfg
    bb.pcfg = dataclasses.replace(default_pcfg, clamp_render=True, normalize="kept_pixels")  # the old knobs
    with torch.no_grad():
        old_loss, _ = bb.tracking_objective(out, view, base)
        photo = (torch.abs(out.color.clamp(0, 1) - view.image) * a3 * valid).sum() / (3 * n)
        depth = (torch.abs(out.depth.reshape(1, bb.H, bb.W) - view.depth[None]) * a3 * valid).sum() / n
    bb.pcfg = default_pcfg
    assert float(old_loss) == pytest.approx(float(alpha * photo + (1 - alpha) * depth), rel=1e-5)
    # a pixel the map does not cover (alpha ~ 0) contributes ~nothing, however wrong its colour
    empty = out.alpha.reshape(bb.H, bb.W) < 0.05
    assert int(empty.sum()) > 0
    view.image = torch.where(empty[None], 1.0 - view.image, view.image)
    with torch.no_grad():
        loss2, _ = bb.tracking_objective(out, view, base)
    assert float(loss2) == pytest.approx(float(loss), rel=2e-3)


def test_best_pose_is_kept(tum_scene, after_first):
    bb = after_first
    view = bb._view(tum_scene.frames[1], torch.as_tensor(bb.est_w2c[0], dtype=bb.dtype))
    stats = bb._track(view)
    base = bb._base_pixel_weights(view.image)
    with torch.no_grad():
        again, _ = bb.tracking_objective(bb._render(bb.active.map, view.w2c), view, base)
    assert float(again) == pytest.approx(stats["loss"], rel=1e-5)  # the returned pose is the one scored
    assert stats["loss"] <= stats["last_loss"] and stats["loss"] <= stats["initial_loss"]


def test_seeding_where_alpha_is_low(tum_scene, after_first):
    bb = after_first
    sub = bb.active
    view = bb._view(tum_scene.frames[0], torch.as_tensor(bb.est_w2c[0], dtype=bb.dtype))
    mask = bb.seeding_mask(sub, view)
    with torch.no_grad():
        alpha = bb._render(sub.map, view.w2c).alpha.reshape(bb.H, bb.W)
    assert bool((alpha[mask] < 0.6).float().mean() > 0.9)  # the alpha rule, rarely the depth rule
    assert int(mask.sum()) <= round(0.0977 * bb.H * bb.W)  # new_frame_sample_size, scaled


def test_view_distribution():
    np.testing.assert_allclose(view_distribution(1, 0.4), [1.0])
    np.testing.assert_allclose(view_distribution(4, 0.4), [0.4, 0.2, 0.2, 0.2])


def test_hdr_switches_act():
    synth = ["backbone=gaussian_slam", "scene=synthetic/standard", "debug=smoke", "scene.max_frames=2",
             "backbone.tracking.iters=20", "backbone.mapping.iters=20", "backbone.mapping.new_submap_iters=20"]
    out = {}
    for name, ov in {"ldr": ["method=gaussian_slam_ldr"], "hdr": ["method=hdr_module"]}.items():
        cfg = compose(synth + ov)
        scene = open_configured_scene(cfg)
        bb = make_backbone("gaussian_slam", cfg, scene_info(scene), 0)
        out[name] = (bb, [bb.process(f) for f in scene.frames])
    ldr, hdr = out["ldr"][0], out["hdr"][0]
    assert ldr.alpha_threshold == pytest.approx(1 / 255) and hdr.alpha_threshold == pytest.approx(1 / 65535)
    assert ldr.active.map.color_param.name == "linear" and hdr.active.map.color_param.name == "log"
    assert "l_ssim" in out["ldr"][1][1] and "l_ssim" not in out["hdr"][1][1]


def test_deterministic_for_a_seed(tum_scene):
    ov = ["backbone.tracking.iters=50", "backbone.mapping.iters=50", "backbone.mapping.new_submap_iters=50"]
    a, b = make(tum_scene, ov, seed=5), make(tum_scene, ov, seed=5)
    for i in range(3):
        a.process(tum_scene.frames[i])
        b.process(tum_scene.frames[i])
    np.testing.assert_array_equal(a.result().est_c2w, b.result().est_c2w)
    assert len(a.active.map) == len(b.active.map)


def test_stops_on_non_finite_map(tum_scene):
    bb = make(tum_scene, ["backbone.mapping.new_submap_iters=10"])
    bb.process(tum_scene.frames[0])
    bb.poison_map()
    with pytest.raises(BackboneStopped, match="non-finite"):
        bb.process(tum_scene.frames[1])


@pytest.mark.slow
def test_smoke_run_through_the_runner(tmp_path):
    out, _ = run_smoke_seed(tmp_path, ["method=gaussian_slam_ldr"], "g")
    assert "ate_rmse_cm" in out.metrics and "psnr" in out.metrics
