"""The external-backbone adapter, driven by tests/fixtures/fake_slam.py: trajectory and renders read back and
matched by timestamp, a run recorded like any other, and each failure named clearly."""
import json
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from backbones import make_backbone
from backbones.external import ExternalBackbone, ExternalSystemError, match_timestamps
from rawslam_exp.compose import compose
from rawslam_exp.data.poses import read_tum_trajectory
from rawslam_exp.runner import open_configured_scene, run_seed, scene_info

FAKE = Path(__file__).parent / "fixtures" / "fake_slam.py"
BASE = ["scene=tum/fr1_rpy_test", "bitdepth=8", "debug=smoke", "scene.max_frames=6", "backbone=external",
        f"backbone.script={FAKE}"]
CMD = "{python} {script} --scene {scene_dir} --stream {stream} --out {out_dir}"


def external_cfg(extra_args="", overrides=()):
    cfg = compose(BASE + list(overrides))
    OmegaConf.update(cfg, "backbone.command", f"{CMD} {extra_args}".strip())
    return cfg


@pytest.fixture(scope="module")
def scene():
    return open_configured_scene(compose(BASE))


def run_adapter(cfg, scene, render=()):
    bb = make_backbone(str(cfg.backbone.name), cfg, scene_info(scene), 0)
    assert isinstance(bb, ExternalBackbone)
    for f in scene.frames:
        bb.process(f)
    return bb.result(render)


def test_match_timestamps_nearest_within_tolerance():
    ref = np.array([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(match_timestamps(np.array([0.004, 1.6, 2.99, -0.5]), ref, 0.02), [0, -1, 3, -1])


def test_trajectory_and_renders_are_read_back_and_matched(scene):
    # offset 0.1 m in x (the system's own world frame): absorbed by anchoring at frame 0
    res = run_adapter(external_cfg("--offset 0.1 --renders 6"), scene, render=[2, 4])
    assert res.frame_indices == list(range(6)) and res.early_stop_reason is None
    np.testing.assert_allclose(res.est_c2w, scene.gt_c2w, atol=1e-6)  # anchored at frame 0's GT: offset gone
    assert res.keyframes == [0]  # keyframes.txt: every 10th frame
    assert set(res.renders) == {2, 4}
    color, depth = res.renders[2]["color"], res.renders[2]["depth"]
    assert color.shape == (3, scene.height, scene.width) and color.dtype == np.float32
    assert 0.0 <= color.min() and color.max() <= 1.0 and color.max() > 0.1
    assert depth.shape == (scene.height, scene.width) and 0.3 < np.median(depth[depth > 0]) < 5.0
    assert res.tracking_s > 0 and res.mapping_s == 0.0


def test_recorded_like_any_run(tmp_path):
    cfg = external_cfg("--offset 0.1")
    out = run_seed(cfg, 0, tmp_path / "seed_0", progress=False)
    assert out.status == "ok", out.reason
    ts, est = read_tum_trajectory(tmp_path / "seed_0" / "traj_est.txt")
    _, gt = read_tum_trajectory(tmp_path / "seed_0" / "traj_gt.txt")
    assert len(ts) == 6
    np.testing.assert_allclose(est, gt, atol=1e-6)
    metrics = json.loads((tmp_path / "seed_0" / "metrics.json").read_text())
    assert metrics["ate_rmse_cm"] < 1e-3 and "psnr" not in metrics  # no renders written: no rendering metrics


def test_no_pose_near_any_frame_is_named(scene):
    cfg = external_cfg("--jitter 0.5")  # every pose far from every frame
    with pytest.raises(ExternalSystemError, match="match_tolerance_s"):
        run_adapter(cfg, scene)


def test_non_zero_exit_names_command_code_and_stderr(scene):
    with pytest.raises(ExternalSystemError) as err:
        run_adapter(external_cfg("--exit-code 3"), scene)
    msg = str(err.value)
    assert "exit code 3" in msg and "fake_slam.py" in msg and "CUDA out of memory (simulated)" in msg


def test_missing_trajectory_is_named(scene):
    with pytest.raises(ExternalSystemError, match=r"no trajectory at .*traj_est\.txt.*backbone\.trajectory"):
        run_adapter(external_cfg("--no-trajectory"), scene)


def test_timeout_kills_the_system(scene):
    with pytest.raises(ExternalSystemError, match=r"timed out after 1 s \(backbone.timeout_s\)"):
        run_adapter(external_cfg("--sleep 30", ["backbone.timeout_s=1"]), scene)


def test_unknown_placeholder_is_named(scene):
    with pytest.raises(ExternalSystemError, match=r"unknown placeholder \{nope\}"):
        run_adapter(external_cfg("--x {nope}"), scene)


def test_droid_w_without_checkout_says_how_to_configure(scene, tmp_path):
    cfg = compose(["scene=tum/fr1_rpy_test", "bitdepth=8", "debug=smoke", "backbone=droid_w"])
    with pytest.raises(ExternalSystemError, match=r"backbone.checkout=/path/to/DROID-W"):
        make_backbone("droid_w", cfg, scene_info(scene), 0)
    cfg = compose(["scene=tum/fr1_rpy_test", "bitdepth=8", "debug=smoke", "backbone=droid_w",
                   f"backbone.checkout={tmp_path / 'absent'}"])
    with pytest.raises(ExternalSystemError, match=r"backbone.checkout=.*absent: no such directory"):
        make_backbone("droid_w", cfg, scene_info(scene), 0)
    # and through the runner: a failed record naming the key, recorded under the system's name
    out = run_seed(compose(["scene=tum/fr1_rpy_test", "bitdepth=8", "debug=smoke", "backbone=droid_w"]), 0,
                   tmp_path / "seed_0", progress=False)
    assert out.status == "failed" and "backbone.checkout" in out.reason


def test_rawslam_format_16bit_renders_read_back_linear_with_the_scene_depth_scale():
    # the fake copies the scene's hdr/ and depth/ PNGs as its renders: they must come back as the stream's frames
    # scene.requantize=false: a render read back is resized in float, while the stream's frames are also rounded to
    # the 16-bit grid by default (up to 0.5/65535 apart); this test is about the read-back, not that rounding
    cfg = compose(["scene=synthetic/standard", "debug=smoke", "bitdepth=16", "scene.max_frames=4", "backbone=external",
                   f"backbone.script={FAKE}", "scene.requantize=false"])
    OmegaConf.update(cfg, "backbone.command", f"{CMD} --renders 4")
    scene = open_configured_scene(cfg)
    bb = make_backbone("external", cfg, scene_info(scene), 0)
    assert bb.stream() == "hdr"
    for f in scene.frames:
        bb.process(f)
    res = bb.result([1, 3])
    np.testing.assert_allclose(res.est_c2w, scene.gt_c2w, atol=1e-6)
    for i in (1, 3):
        np.testing.assert_allclose(res.renders[i]["color"], scene.frames[i].image.numpy(), atol=1e-6)
        np.testing.assert_allclose(res.renders[i]["depth"], scene.frames[i].depth.numpy(), atol=1e-6)
