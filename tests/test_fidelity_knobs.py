"""The fidelity knobs of the HDR module and the Gaussian-map backbones (issue 15): MonoGS's behaviour by default,
the old behaviour one knob away, each exercised at both values under debug=smoke."""
from pathlib import Path

import numpy as np
import pytest
import torch

from backbones import make_backbone
from rawslam_exp.compose import compose
from rawslam_exp.hdr.bitdepth import mask_thresholds, radiance_matched_threshold
from rawslam_exp.hdr.loss import monogs_edge_mask, rgb_boundary_mask
from rawslam_exp.runner import open_configured_scene, scene_info

SMOKE = ["debug=smoke", "scene.max_frames=3"]
DNG = Path(__file__).resolve().parents[2] / "shared" / "testdata" / "raw" / "canon_eos_6d_photoprism.dng"


@pytest.fixture(scope="module")
def smoke_scene():
    return open_configured_scene(compose(SMOKE))


def _run(overrides, scene, n=3):
    cfg = compose(SMOKE + overrides)
    bb = make_backbone(str(cfg.backbone.name), cfg, scene_info(scene), 0)
    rows = [bb.process(f) for f in list(scene.frames)[:n]]
    return bb, rows


def _trajectory(bb):
    return np.stack([bb.est_w2c[i] for i in bb.frame_order])


def test_defaults_are_monogs_and_the_papers():
    cfg = compose(["method=ours_hdr"])
    assert not cfg.loss.clamp_render and cfg.loss.normalize.value == "all_pixels"
    assert not cfg.bitdepth.radiance_matched_masks and not cfg.param.mlp.residual
    assert cfg.engine.max_keyframe_gap is None and compose(["debug=smoke"]).engine.max_keyframe_gap == 4


@pytest.mark.parametrize("knob,values,extra", [
    # the bare bulbs of high_contrast render above 1 from frame 0: there the clamp matters
    ("loss.clamp_render", ("false", "true"), ["method=ours_hdr", "scene=synthetic/high_contrast"]),
    ("loss.normalize", ("all_pixels", "kept_pixels"), ["method=ours_hdr"]),
    ("param.mlp.residual", ("false", "true"), ["method=mlp_hdr"]),
])
def test_knob_changes_the_smoke_run(knob, values, extra):
    scene = open_configured_scene(compose(SMOKE + extra))
    runs = [_run(extra + [f"{knob}={v}"], scene) for v in values]
    (b0, r0), (b1, r1) = runs
    assert np.isfinite(_trajectory(b0)).all() and np.isfinite(_trajectory(b1)).all()
    assert not np.array_equal(_trajectory(b0), _trajectory(b1)) or r0[1]["loss"] != r1[1]["loss"]


def test_radiance_matched_masks_under_smoke(smoke_scene):
    """Both values under debug=smoke; on a dark frame the converted thresholds keep pixels that 0.01 drops
    (from the tracking masks and, through the view's RGB mask, from seeding)."""
    frame = list(smoke_scene.frames)[0]
    dark = torch.clamp(frame.image * 0.01, 0.0, 1.0)
    kept = []
    for value in ("false", "true"):
        bb, rows = _run(["method=vanilla_hdr", f"bitdepth.radiance_matched_masks={value}"], smoke_scene, n=2)
        assert np.isfinite(_trajectory(bb)).all()
        kept.append((float(rgb_boundary_mask(dark, bb.pcfg.rgb_boundary_threshold).float().mean()),
                     float(monogs_edge_mask(dark, bb.pcfg.edge_threshold, bb.pcfg.edge_eps).float().mean())))
    assert kept[1][0] > kept[0][0]
    # 8-bit streams are already in MonoGS's units: the knob leaves them alone
    assert mask_thresholds(8, True, 0.01, 0.01) == (0.01, 0.01)


def test_radiance_matched_threshold_hand_values():
    assert radiance_matched_threshold(0.01, 3) == pytest.approx(3 * (0.01 / 3) ** 2.2)
    assert radiance_matched_threshold(0.01, 1) == pytest.approx(0.01 ** 2.2)
    # a grey pixel exactly at the gamma threshold sits exactly at the linear one
    g = 0.01 / 3
    assert 3 * g ** 2.2 == pytest.approx(radiance_matched_threshold(0.01, 3), rel=1e-12)


@pytest.mark.skipif(not DNG.exists(), reason="shared testdata DNG not present")
def test_radiance_matched_masks_keep_the_same_pixels_on_16_and_8_bit():
    """The Canon DNG decoded once: the 16-bit linear stream with converted thresholds keeps the pixels the
    same-scaling 8-bit decode keeps with MonoGS's 0.01; MonoGS's 0.01 on the linear stream drops far more."""
    from rawslam_exp.data.raw import decode_raw, ldr_from_hdr

    hdr, _ = decode_raw(DNG)
    ldr = ldr_from_hdr(hdr)
    lin = torch.from_numpy(hdr.astype(np.float64) / 65535.0).permute(2, 0, 1)
    gam = torch.from_numpy(ldr.astype(np.float64) / 255.0).permute(2, 0, 1)
    ref_rgb, ref_grey = rgb_boundary_mask(gam, 0.01), gam.mean(0) > 0.01
    agree = {}
    for matched in (False, True):
        t_rgb, eps = mask_thresholds(16, matched, 0.01, 0.01)
        agree[matched] = (float((rgb_boundary_mask(lin, t_rgb) == ref_rgb).double().mean()),
                          float(((lin.mean(0) > eps) == ref_grey).double().mean()))
    assert agree[True][0] >= 0.9995 and agree[True][1] >= 0.999
    assert agree[False][0] < 0.99 and agree[False][1] < 0.9


def test_run_means_of_weight_and_kept_fraction_are_metrics(smoke_scene):
    bb, rows = _run(["method=ours_hdr"], smoke_scene)
    res = bb.result()
    tracked = [r for r in rows if "mean_weight" in r]
    assert res.metrics["mean_pixel_weight"] == pytest.approx(np.mean([r["mean_weight"] for r in tracked]))
    assert res.metrics["kept_fraction"] == pytest.approx(np.mean([r["masked_fraction"] for r in tracked]))
    assert 0.1 <= res.metrics["mean_pixel_weight"] <= 1.1 and 0.0 < res.metrics["kept_fraction"] <= 1.0


def test_smoke_makes_three_keyframes(smoke_scene):
    """debug=smoke's max_keyframe_gap: a MonoGS keyframe at least every 4th frame; without it, none after 0."""
    scene = open_configured_scene(compose(["debug=smoke", "scene.max_frames=9"]))
    bb, _ = _run(["scene.max_frames=9"], scene, n=9)
    assert bb.kf_indices == [0, 4, 8]
    bb, _ = _run(["scene.max_frames=9", "engine.max_keyframe_gap=null"], scene, n=9)
    assert bb.kf_indices == [0]


def test_knobs_are_recorded_params(smoke_scene):
    from rawslam_exp.app import contract_params

    params = contract_params(compose(SMOKE + ["loss.normalize=kept_pixels", "loss.clamp_render=true"]),
                             config_hash="x", scene=smoke_scene)
    assert params["cfg.loss.normalize"] == "kept_pixels" and params["cfg.loss.clamp_render"] == "true"
    assert params["cfg.bitdepth.radiance_matched_masks"] == "false" and params["cfg.param.mlp.residual"] == "false"
    assert params["cfg.param.feature_lr"] == "0.0025" and params["cfg.engine.max_keyframe_gap"] == "4"


def test_photometric_backward_is_how_not_what(smoke_scene):
    """``engine.photometric_backward``: the three ways of differentiating the cached photometric term track the
    same smoke run to float rounding (well under a millimetre), and a misspelt value stops at compose time."""
    trajectories = {}
    for backward in ("kernel", "analytic", "autograd"):
        bb, rows = _run([f"engine.photometric_backward={backward}"], smoke_scene)
        assert bb.pcfg.backward == backward
        assert next(iter(bb.views.values())).targets, "the cached target path is what runs"
        trajectories[backward] = _trajectory(bb)
    for backward in ("kernel", "analytic"):
        assert np.abs(trajectories[backward] - trajectories["autograd"]).max() < 1e-3
    with pytest.raises(Exception, match="photometric_backward"):
        compose(SMOKE + ["engine.photometric_backward=numba"])
