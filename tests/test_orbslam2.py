"""The ORB-SLAM2-style sparse backbone: grey conversion (16-bit is linear), two-frame pose on a known motion,
relocalisation, early termination, and a smoke run through the runner."""
import json

import cv2
import numpy as np
import pytest
import torch

from backbones import BackboneStopped, SceneInfo, make_backbone
from backbones.orbslam2 import OrbSlam2Backbone, to_gray8
from rawslam_exp.compose import compose
from rawslam_exp.data.frame import Frame
from rawslam_exp.runner import run_seed

W, H = 160, 120
K = np.array([[130.0, 0.0, 79.5], [0.0, 130.0, 59.5], [0.0, 0.0, 1.0]])


def test_16bit_is_mapped_linearly_by_the_white_level_not_by_the_ldr_curve():
    img = np.full((3, 4, 4), 0.25, dtype=np.float32)
    assert int(to_gray8(img, 16, 1.0)[0, 0]) == 64  # 0.25 · 255, not 0.25^(1/2.2) · 255 = 136
    assert int(to_gray8(img, 16, 0.5)[0, 0]) == 128
    assert int(to_gray8(np.full((3, 2, 2), 2.0, np.float32), 16, 1.0)[0, 0]) == 255  # clipped at white
    rgb8 = np.random.default_rng(0).integers(0, 256, (4, 5, 3), dtype=np.uint8)
    np.testing.assert_array_equal(to_gray8(rgb8.transpose(2, 0, 1) / 255.0, 8), cv2.cvtColor(rgb8, cv2.COLOR_RGB2GRAY))


def texture(seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random((H, W)).astype(np.float32), (0, 0), 1.2)
    img = (img - img.min()) / (img.max() - img.min())
    return np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)


FG_Z, BG_Z, FG_HALF = 1.0, 2.5, (0.25, 0.2)  # a textured card in front of a textured wall


def scene_view(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth seen by the camera X_cam = R X_world + t, and the world-camera (frame 1) pixels each pixel
    shows: the card (z = FG_Z, |x|, |y| within FG_HALF) if the ray hits it, else the wall (z = BG_Z)."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    r = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], axis=-1)
    o = -R.T @ t  # camera centre in the world
    d = r @ R  # ray directions in the world (R^T r)
    s_fg = (FG_Z - o[2]) / d[..., 2]
    X_fg = o + s_fg[..., None] * d
    hit = (np.abs(X_fg[..., 0]) < FG_HALF[0]) & (np.abs(X_fg[..., 1]) < FG_HALF[1])
    s = np.where(hit, s_fg, (BG_Z - o[2]) / d[..., 2])  # r has z = 1, so s is the camera depth
    X = o + s[..., None] * d
    map_u = (K[0, 0] * X[..., 0] / X[..., 2] + K[0, 2]).astype(np.float32)
    map_v = (K[1, 1] * X[..., 1] / X[..., 2] + K[1, 2]).astype(np.float32)
    return s.astype(np.float32), map_u, map_v


def make_frame(i, grey, depth, c2w) -> Frame:
    img = np.repeat(grey[None].astype(np.float32) / 255.0, 3, axis=0)
    return Frame(index=i, frame_id=f"{i:06d}", timestamp=float(i), image=torch.from_numpy(img),
                 depth=torch.from_numpy(depth), K=torch.from_numpy(K.astype(np.float32)),
                 pose_c2w=torch.from_numpy(c2w), bitdepth=8)


def two_frames():
    """Frame 1 (camera = world) sees a card before a wall; frame 2 is frame 1 warped through the known
    depth by a known rigid motion (cv2.remap)."""
    R = cv2.Rodrigues(np.array([0.01, np.radians(2.0), 0.005]))[0]
    t = np.array([0.03, -0.01, 0.01])  # X2 = R X1 + t
    g1 = texture()
    d1, _, _ = scene_view(np.eye(3), np.zeros(3))
    d2, mu, mv = scene_view(R, t)
    g2 = cv2.remap(g1, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    w2c2 = np.eye(4)
    w2c2[:3, :3], w2c2[:3, 3] = R, t
    return make_frame(0, g1, d1, np.eye(4)), make_frame(1, g2, d2, np.linalg.inv(w2c2))


def backbone(overrides=()):
    cfg = compose(["backbone=orbslam2", "bitdepth=8", *overrides])
    info = SceneInfo(width=W, height=H, K=torch.from_numpy(K.astype(np.float32)), bitdepth=8, n_frames=4,
                     dataset="synthetic", name="plane")
    bb = make_backbone("orbslam2", cfg, info, 0)
    assert isinstance(bb, OrbSlam2Backbone) and not bb.renders_map
    return bb


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    E = np.linalg.inv(a) @ b
    return float(np.linalg.norm(E[:3, 3])), float(np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1))))


def test_two_frame_pose_of_a_known_rigid_motion():
    f1, f2 = two_frames()
    bb = backbone()
    r1, r2 = bb.process(f1), bb.process(f2)
    assert r1["keyframe"] == 1 and r2["n_inliers"] >= 30, r2
    for key in ("frame", "n_features", "n_matches", "n_inliers", "keyframe", "relocalised", "ms"):
        assert key in r2
    est = bb.result().est_c2w
    np.testing.assert_allclose(est[0], np.eye(4))
    dt, dr = pose_error(est[1], f2.pose_c2w.numpy())
    assert dt < 0.006 and dr < 0.3, (dt, dr)  # 3.3 cm / 2.1° of motion, recovered to a few mm / tenths of a degree


def test_lost_on_a_black_frame_then_relocalised_near_the_first_pose():
    f1, f2 = two_frames()
    black = make_frame(2, np.zeros((H, W), np.uint8), np.zeros((H, W), np.float32), np.eye(4))
    again = make_frame(3, np.rint(f1.image.numpy()[0] * 255).astype(np.uint8), f1.depth.numpy(), np.eye(4))
    bb = backbone()
    rows = [bb.process(f) for f in (f1, f2, black, again)]
    assert rows[2]["lost"] == 1 and rows[2]["n_features"] == 0
    assert rows[3]["relocalised"] == 1 and rows[3]["lost"] == 0
    est = bb.result().est_c2w
    np.testing.assert_allclose(est[2], est[1])  # a lost frame keeps the last pose
    dt, dr = pose_error(est[3], np.eye(4))
    assert dt < 0.006 and dr < 0.3, (dt, dr)


def test_too_many_lost_frames_end_the_run():
    f1, _ = two_frames()
    black = make_frame(1, np.zeros((H, W), np.uint8), np.zeros((H, W), np.float32), np.eye(4))
    bb = backbone(["backbone.max_lost_frames=2"])
    bb.process(f1)
    bb.process(black)
    with pytest.raises(BackboneStopped, match="max_lost_frames"):
        bb.process(black)
    assert bb.result().n_frames == 3  # the stopping frame is still recorded


def test_smoke_run_on_tum_has_finite_poses_and_no_rendering_metrics(tmp_path):
    cfg = compose(["scene=tum/fr1_rpy_test", "bitdepth=8", "backbone=orbslam2", "debug=smoke"])
    out = run_seed(cfg, 0, tmp_path / "seed_0", progress=False)
    assert "crashed" not in str(out.reason), out.reason
    metrics = json.loads((tmp_path / "seed_0" / "metrics.json").read_text())
    assert np.isfinite(metrics["ate_rmse_cm"]) and metrics["n_frames"] == 12
    assert not {"psnr", "ssim", "lpips", "psnr_mu", "depth_l1_cm"} & set(metrics)
    assert out.reasons["psnr"] == "backbone renders no map"
    est = np.loadtxt(tmp_path / "seed_0" / "traj_est.txt")
    assert est.shape == (12, 8) and np.isfinite(est).all()


def test_black_start_waits_at_the_first_pose_and_then_maps():
    f1, f2 = two_frames()
    black = make_frame(0, np.zeros((H, W), np.uint8), np.zeros((H, W), np.float32), np.eye(4))
    bb = backbone(["backbone.max_lost_frames=3"])
    rows = [bb.process(f) for f in (black, f1, f2)]
    assert [r["lost"] for r in rows] == [1, 0, 0] and rows[1]["keyframe"] == 1
    est = bb.result().est_c2w
    np.testing.assert_allclose(est[:2], np.repeat(np.eye(4)[None], 2, axis=0))
    with pytest.raises(BackboneStopped):  # a stream that never shows anything ends after max_lost_frames
        bb2 = backbone(["backbone.max_lost_frames=2"])
        for _ in range(3):
            bb2.process(black)
