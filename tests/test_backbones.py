"""Backbone interface, registry, the static reference and the MonoGS-style backbone's behaviour."""
import numpy as np
import pytest
import torch

from backbones import REGISTRY, SceneInfo, make_backbone
from backbones.base import photometric_config
from backbones.monogs import MonoGSBackbone
from rawslam_exp.compose import compose
from rawslam_exp.runner import open_configured_scene, scene_info

TUM_SMOKE = ["scene=tum/fr1_rpy_test", "bitdepth=8", "debug=smoke", "scene.max_frames=6"]


@pytest.fixture(scope="module")
def tum_scene():
    cfg = compose(TUM_SMOKE)
    return open_configured_scene(cfg)


def run_backbone(overrides, scene, seed=0, n=None):
    cfg = compose(TUM_SMOKE + overrides)
    bb = make_backbone(str(cfg.backbone.name), cfg, scene_info(scene), seed)
    rows = [bb.process(f) for i, f in enumerate(scene.frames) if n is None or i < n]
    return bb, rows


def test_registry_names_and_unknown_backbone():
    assert {"monogs", "static"} <= set(REGISTRY)
    info = SceneInfo(width=8, height=6, K=torch.eye(3), bitdepth=8, n_frames=1, dataset="tum", name="x")
    with pytest.raises(ValueError, match="backbone.name.*nope"):
        make_backbone("nope", compose(), info, 0)


def test_static_backbone_repeats_the_first_pose(tum_scene):
    bb, _ = run_backbone(["backbone=static"], tum_scene)
    res = bb.result()
    assert res.n_frames == len(tum_scene.frames)
    np.testing.assert_allclose(res.est_c2w, np.repeat(tum_scene.gt_c2w[:1], res.n_frames, axis=0))
    assert res.renders == {} and not bb.renders_map


def test_photometric_config_follows_the_switches():
    p = photometric_config(compose(["method=ours_ldr"]))
    assert (p.loss, p.weighting, p.ssim_term, p.bitdepth) == ("reinhard", "scharr", True, 8)
    p = photometric_config(compose(["method=vanilla_hdr"]))
    assert (p.loss, p.weighting, p.ssim_term, p.bitdepth) == ("l1", "none", False, 16)


def test_monogs_tracks_and_renders(tum_scene):
    bb, rows = run_backbone(["method=ours_ldr"], tum_scene)
    assert isinstance(bb, MonoGSBackbone)
    res = bb.result([2, 4])
    assert res.n_frames == len(tum_scene.frames) and res.keyframes[0] == 0
    # frame 0 is anchored at its GT pose, as MonoGS does
    np.testing.assert_allclose(res.est_c2w[0], tum_scene.gt_c2w[0], atol=1e-5)
    assert np.isfinite(res.est_c2w).all()
    assert set(res.renders) == {2, 4}
    color = res.renders[2]["color"]
    assert color.shape == (3, tum_scene.height, tum_scene.width) and color.dtype == np.float32
    assert color.max() > 0.05  # the map shows something at a tracked pose
    tracked = [r for r in rows[1:]]
    assert all(r["iters"] >= 1 for r in tracked)
    for key in ("loss", "l_photo", "l_depth", "masked_fraction", "mean_weight", "exposure_a", "exposure_b",
                "n_gaussians", "ms"):
        assert key in tracked[0], key
    assert 0.0 < tracked[0]["masked_fraction"] <= 1.0
    assert 0.1 <= tracked[0]["mean_weight"] <= 1.1  # scharr weight lies in [0.1, 1.1]
    assert res.n_gaussians > 100 and res.tracking_s > 0 and res.mapping_s > 0


def test_monogs_weighting_none_keeps_binary_mask(tum_scene):
    _, rows = run_backbone(["method=baseline_ldr"], tum_scene, n=3)
    assert rows[1]["mean_weight"] == pytest.approx(1.0)
    assert rows[1]["masked_fraction"] < 0.9  # MonoGS's edge mask drops flat pixels


def test_monogs_is_deterministic(tum_scene):
    a, _ = run_backbone(["method=ours_ldr"], tum_scene, seed=3, n=4)
    b, _ = run_backbone(["method=ours_ldr"], tum_scene, seed=3, n=4)
    np.testing.assert_array_equal(a.result().est_c2w, b.result().est_c2w)
    assert len(a.map) == len(b.map)


def test_monogs_gt_pose_mapping_returns_gt(tum_scene):
    bb, rows = run_backbone(["method=ours_ldr", "backbone.tracking.use_gt_poses=true"], tum_scene, n=4)
    res = bb.result()
    np.testing.assert_allclose(res.est_c2w, tum_scene.gt_c2w[:4], atol=1e-5)
    assert all(r["iters"] == 0 for r in rows)


def test_monogs_stops_on_non_finite_map(tum_scene):
    from backbones import BackboneStopped

    cfg = compose(TUM_SMOKE + ["method=ours_ldr"])
    bb = make_backbone("monogs", cfg, scene_info(tum_scene), 0)
    bb.process(tum_scene.frames[0])
    bb.poison_map()
    with pytest.raises(BackboneStopped, match="non-finite"):
        bb.process(tum_scene.frames[1])


def test_monogs_rejects_unknown_schedule(tum_scene):
    cfg = compose(TUM_SMOKE + ["backbone.mapping.schedule=sometimes"])
    with pytest.raises(ValueError, match="backbone.mapping.schedule"):
        make_backbone("monogs", cfg, scene_info(tum_scene), 0)


# ------------------------------------------------------------------------------------------- live knobs
@pytest.mark.parametrize("backbone", ["monogs", "splatam", "gaussian_slam"])
def test_feature_lr_sets_the_colour_feature_rate(tum_scene, backbone):
    """``param.feature_lr`` reaches the Adam group of the colour features (two values, two rates)."""
    rates = []
    for lr in (0.0025, 0.04):
        cfg = compose(TUM_SMOKE + [f"backbone={backbone}", f"param.feature_lr={lr}"])
        bb = make_backbone(backbone, cfg, scene_info(tum_scene), 0)
        gmap = bb._new_map()
        groups = {g["name"]: g["lr"] for g in gmap.make_optimizer().param_groups}
        rates.append(groups["features"])
    assert rates == [0.0025, 0.04]


def test_feature_lr_changes_the_map(tum_scene):
    feats = []
    for lr in (0.0025, 0.04):
        bb, _ = run_backbone(["method=ours_ldr", f"param.feature_lr={lr}"], tum_scene, n=2)
        assert {g["name"]: g["lr"] for g in bb.opt.param_groups}["features"] == lr
        feats.append(bb.map.features.detach().clone())
    assert feats[0].shape == feats[1].shape and not torch.allclose(feats[0], feats[1])


def test_color_refinement_iters_refines_before_the_renders(tum_scene):
    """``eval.color_refinement_iters`` > 0 runs MonoGS's colour refinement once before rendering evaluation:
    the same run renders differently; 0 leaves the map as tracking left it."""
    renders, feats = [], []
    for iters in (0, 30):  # × iteration_scale 0.1 under debug=smoke → 3 iterations
        bb, _ = run_backbone(["method=ours_ldr", f"eval.color_refinement_iters={iters}"], tum_scene, n=3)
        before = bb.map.features.detach().clone()
        res = bb.result([2])
        after = bb.map.features.detach().clone()
        assert torch.equal(before, after) == (iters == 0)
        renders.append(res.renders[2]["color"])
        feats.append(before)
        bb.result([2])  # a second result() does not refine again
        assert torch.equal(after, bb.map.features.detach())
    assert torch.equal(feats[0], feats[1])  # the runs agree up to the refinement
    assert not np.allclose(renders[0], renders[1])


def test_no_backbone_imports_another():
    """Backbones share only the interface (``backbones``), ``backbones.base`` and ``backbones.schemas``."""
    import ast
    from pathlib import Path

    shared = {"backbones", "backbones.base", "backbones.schemas"}
    root = Path(__file__).resolve().parents[1] / "backbones"
    for path in root.glob("*.py"):
        if path.stem in ("__init__", "base", "schemas"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module] if isinstance(node, ast.ImportFrom) and node.module else []
            for name in names:
                if name.split(".")[0] == "backbones":
                    assert name in shared, f"{path.name} imports {name}"
    assert not (root / "_common.py").exists()


def test_view_target_cache_follows_the_image_and_the_config():
    """A View's cached photometric target is rebuilt when its image or the photometric config changes."""
    import dataclasses

    from backbones.base import View
    from rawslam_exp.hdr.fused import photometric_target
    from rawslam_exp.hdr.loss import PhotometricConfig

    z = lambda n: torch.zeros(n)  # noqa: E731
    view = View(index=0, w2c=torch.eye(4), rot=z(3), trans=z(3), a=z(1), b=z(1), image=torch.rand(3, 12, 14),
                depth=torch.ones(12, 14), rgb_mask=torch.ones(1, 12, 14, dtype=torch.bool))
    cfg = PhotometricConfig()
    built = []
    build = lambda c: lambda: built.append(1) or photometric_target(view.image, c)  # noqa: E731
    t1 = view.target("track", cfg, build(cfg))
    assert view.target("track", cfg, build(cfg)) is t1 and len(built) == 1
    view.image = 1.0 - view.image  # a new image
    t2 = view.target("track", cfg, build(cfg))
    assert t2 is not t1 and torch.equal(t2.gt, view.image)
    view.image.mul_(0.5)  # changed in place
    assert torch.equal(view.target("track", cfg, build(cfg)).gt, view.image)
    other = dataclasses.replace(cfg, loss="l1")
    assert view.target("track", other, build(other)).cfg == other and len(built) == 4
