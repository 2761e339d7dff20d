"""Metrics of rawslam_exp.eval against hand-computed values on tiny inputs."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from rawslam_exp.eval import depth as D
from rawslam_exp.eval import failure as F
from rawslam_exp.eval import image as I
from rawslam_exp.eval import lpips as L
from rawslam_exp.eval import trajectory as T


@pytest.fixture(autouse=True, scope="module")
def _evo_home(tmp_path_factory):
    # evo may write $HOME/.evo/settings.json; keep it out of the real home.
    old = os.environ.get("HOME")
    os.environ["HOME"] = str(tmp_path_factory.mktemp("home"))
    yield
    if old is None:
        os.environ.pop("HOME", None)
    else:
        os.environ["HOME"] = old


def _helix(n: int = 30) -> np.ndarray:
    """A non-degenerate c2w trajectory: a rising helix with turning orientation."""
    s = np.linspace(0, 2 * np.pi, n)
    T_ = np.tile(np.eye(4), (n, 1, 1))
    T_[:, :3, 3] = np.stack([np.cos(s), np.sin(s), 0.3 * s], axis=1)
    T_[:, :3, :3] = Rotation.from_euler("xyz", np.stack([0.1 * s, 0.2 * np.sin(s), s], axis=1)).as_matrix()
    return T_


def _rigid(rot_deg=(10.0, -20.0, 30.0), t=(0.5, -1.0, 2.0), scale=1.0) -> np.ndarray:
    G = np.eye(4)
    G[:3, :3] = scale * Rotation.from_euler("xyz", rot_deg, degrees=True).as_matrix()
    G[:3, 3] = t
    return G


# ---------------------------------------------------------------- trajectory

def test_ate_pure_translation_offset_known_rmse_without_alignment():
    gt = _helix()
    est = gt.copy()
    est[:, :3, 3] += [0.03, 0.04, 0.0]  # |d| = 5 cm at every frame
    r = T.ate(gt, est, align="none")
    assert r.rmse_cm == pytest.approx(5.0, abs=1e-9)
    assert r.mean_cm == pytest.approx(5.0, abs=1e-9)
    assert r.std_cm == pytest.approx(0.0, abs=1e-9)
    assert r.sse == pytest.approx(len(gt) * 0.05 ** 2, rel=1e-9)
    assert (r.n, r.align, r.correct_scale) == (30, "none", False)
    assert T.ate(gt, est, align="se3").rmse_cm == pytest.approx(0.0, abs=1e-7)


def test_ate_rigid_offset_vanishes_after_se3_alignment():
    gt = _helix()
    G = _rigid()
    est = G @ gt  # the estimate lives in another world frame
    assert T.ate(gt, est).rmse_cm == pytest.approx(0.0, abs=1e-7)
    # Without alignment: the hand value sqrt(mean |R p + t − p|²).
    p = gt[:, :3, 3]
    err = (p @ G[:3, :3].T + G[:3, 3]) - p
    want = 100.0 * math.sqrt(float((err ** 2).sum(axis=1).mean()))
    assert T.ate(gt, est, align="none").rmse_cm == pytest.approx(want, rel=1e-12)


def test_ate_sim3_recovers_scale_se3_does_not():
    gt = _helix()
    est = gt.copy()
    est[:, :3, 3] = 0.5 * gt[:, :3, 3] @ _rigid()[:3, :3].T + [1.0, 2.0, 3.0]
    assert T.ate(gt, est, align="sim3").rmse_cm == pytest.approx(0.0, abs=1e-7)
    assert T.ate(gt, est, align="se3").rmse_cm > 10.0


def test_ate_inputs_are_not_modified_and_bad_inputs_raise():
    gt, est = _helix(), _rigid() @ _helix()
    gt0, est0 = gt.copy(), est.copy()
    T.ate(gt, est)
    np.testing.assert_array_equal(gt, gt0)
    np.testing.assert_array_equal(est, est0)
    with pytest.raises(ValueError, match="non-finite"):
        bad = est.copy()
        bad[3, 0, 3] = np.nan
        T.ate(gt, bad)
    with pytest.raises(ValueError, match="30 poses, est has 29"):
        T.ate(gt, est[:-1])
    with pytest.raises(ValueError, match="align"):
        T.ate(gt, est, align="umeyama")


def test_ate_metrics_keyframes_aligned_on_keyframes_alone():
    gt = _helix(40)
    kf = [0, 7, 15, 22, 31, 39]
    est = _rigid() @ gt
    rng = np.random.default_rng(0)
    non_kf = [i for i in range(40) if i not in kf]
    est[non_kf, :3, 3] += rng.normal(0, 0.02, (len(non_kf), 3))  # only non-keyframes are wrong
    reasons: dict = {}
    m = T.ate_metrics(gt, est, kf, reasons=reasons)
    assert set(m) == {"ate_rmse_cm", "ate_rmse_kf_cm", "ate_mean_cm"} and not reasons
    assert m["ate_rmse_kf_cm"] == pytest.approx(0.0, abs=1e-7)
    assert m["ate_rmse_cm"] > 1.0
    full = T.ate(gt, est)
    assert (m["ate_rmse_cm"], m["ate_mean_cm"]) == (full.rmse_cm, full.mean_cm)
    assert m["ate_rmse_kf_cm"] == T.ate(gt[kf], est[kf]).rmse_cm


def test_ate_metrics_too_few_keyframes_is_absent_with_reason():
    gt = _helix()
    est = gt.copy()
    est[:, :3, 3] += 0.01
    for kf in ([], [0, 5]):  # nothing / collinear pair: Umeyama is degenerate
        reasons: dict = {}
        m = T.ate_metrics(gt, est, kf, reasons=reasons)
        assert "ate_rmse_kf_cm" not in m and "ate_rmse_kf_cm" in reasons
        assert m["ate_rmse_cm"] == pytest.approx(0.0, abs=1e-7)
    with pytest.raises(ValueError, match="out of range"):
        T.ate_metrics(gt, est, [0, 30])


def test_rpe_known_step_error():
    n = 10
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 0, 3] = np.arange(n) * 1.0
    est = gt.copy()
    est[:, 0, 3] = np.arange(n) * 1.1  # every step 10 cm too long
    r = T.rpe(gt, est)
    assert r.rmse_cm == pytest.approx(10.0, rel=1e-9)
    assert r.n_pairs == n - 1 and r.delta == 1
    assert T.rpe(gt, _rigid() @ gt).rmse_cm == pytest.approx(0.0, abs=1e-7)


def test_path_length():
    gt = np.tile(np.eye(4), (3, 1, 1))
    gt[1, :3, 3] = [3, 4, 0]
    gt[2, :3, 3] = [3, 4, 2]
    assert T.path_length_m(gt) == pytest.approx(7.0)
    assert T.path_length_m(gt[:1]) == 0.0


def test_ate_from_files_rawslam_format_equals_tum(tmp_path):
    from rawslam_exp.data.poses import read_tum_trajectory, write_rawslam_groundtruth, write_tum_trajectory

    gt = _helix(50)
    ts = 100.0 + np.arange(50) / 30.0
    est = _rigid() @ gt
    est[:, :3, 3] += np.random.default_rng(1).normal(0, 0.01, (50, 3))
    write_tum_trajectory(tmp_path / "gt.txt", ts, gt)
    write_tum_trajectory(tmp_path / "est.txt", ts + 0.002, est)  # associated within 0.01 s
    write_rawslam_groundtruth(tmp_path / "groundtruth.txt", list(range(50)), ts, gt)
    want = T.ate(gt, est).rmse_cm
    r_tum = T.ate_from_files(tmp_path / "gt.txt", tmp_path / "est.txt")
    r_raw = T.ate_from_files(tmp_path / "groundtruth.txt", tmp_path / "est.txt", gt_format="rawslam",
                             est_format="tum")
    assert r_tum.n == r_raw.n == 50
    assert r_tum.rmse_cm == pytest.approx(want, rel=1e-6)
    assert r_raw.rmse_cm == pytest.approx(want, rel=1e-6)
    assert read_tum_trajectory(tmp_path / "gt.txt")[0][0] == pytest.approx(100.0)
    with pytest.raises(ValueError, match="no timestamps associate"):
        T.ate_from_files(tmp_path / "gt.txt", tmp_path / "est.txt", t_max_diff=0.001)
    with pytest.raises(FileNotFoundError, match="missing.txt"):
        T.ate_from_files(tmp_path / "missing.txt", tmp_path / "est.txt")


# ---------------------------------------------------------------- images

def test_srgb_oetf_known_points():
    x = torch.tensor([0.0, 0.001, 0.0031308, 0.5, 1.0], dtype=torch.float64)
    want = [0.0, 0.01292, 12.92 * 0.0031308, 1.055 * 0.5 ** (1 / 2.4) - 0.055, 1.0]
    np.testing.assert_allclose(I.srgb_oetf(x).numpy(), want, rtol=1e-12, atol=1e-12)
    assert 1.055 * 0.0031308 ** (1 / 2.4) - 0.055 == pytest.approx(12.92 * 0.0031308, abs=1e-6)  # continuous


def test_tonemap_percentile_maps_to_098_then_srgb():
    # 101 values 0..99 (/ 1000) and one highlight 0.5: the 99th percentile is exactly 0.099.
    img = torch.arange(101, dtype=torch.float64).view(1, 1, 101) / 1000.0
    img[0, 0, 100] = 0.5
    out = I.tonemap_for_eval(img, 16)
    scale = 0.98 / 0.099
    assert float(out[0, 0, 99]) == pytest.approx(1.055 * 0.98 ** (1 / 2.4) - 0.055, rel=1e-12)
    assert float(out[0, 0, 10]) == pytest.approx(1.055 * (0.010 * scale) ** (1 / 2.4) - 0.055, rel=1e-12)
    assert float(out[0, 0, 100]) == pytest.approx(1.0, abs=1e-15)  # the highlight: 0.5 · scale > 1 → clamped
    assert float(out[0, 0, 0]) == 0.0
    # Each image uses its own percentile: a brighter copy tonemaps to the same display image.
    torch.testing.assert_close(I.tonemap_for_eval(4.0 * img, 16), out)
    batch = torch.stack([img, 4.0 * img])[:, None, 0]  # (2, 1, 1, 101): per-image white level
    torch.testing.assert_close(I.tonemap_for_eval(batch, 16), torch.stack([out, out]))
    # LDR: identity.
    assert I.tonemap_for_eval(img, 8) is img or torch.equal(I.tonemap_for_eval(img, 8), img)
    assert torch.equal(I.tonemap_for_eval(torch.zeros(3, 2, 2), 16), torch.zeros(3, 2, 2))
    with pytest.raises(ValueError, match="bitdepth"):
        I.tonemap_for_eval(img, 12)


def test_percentile_matches_numpy():
    x = torch.rand(3, 17, 23, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    assert float(I._percentile(x, 99.0)) == pytest.approx(np.percentile(x.numpy(), 99.0), rel=1e-12)


def test_psnr_known_mse_and_mask():
    a = torch.zeros(3, 4, 4)
    b = torch.full((3, 4, 4), 0.1)
    assert I.psnr(a, b) == pytest.approx(20.0, abs=1e-5)  # MSE 0.01
    assert I.psnr(a, a) == math.inf
    b2 = b.clone()
    b2[:, :2] = 0.0  # half the pixels right
    assert I.psnr(a, b2) == pytest.approx(10 * math.log10(1 / 0.005), abs=1e-5)
    valid = torch.zeros(4, 4, dtype=torch.bool)
    valid[2:] = True  # only the wrong half → MSE 0.01 again
    assert I.psnr(a, b2, valid) == pytest.approx(20.0, abs=1e-5)
    with pytest.raises(ValueError, match="no valid"):
        I.psnr(a, b, torch.zeros(4, 4, dtype=torch.bool))


def test_ssim_constant_images_hand_value():
    a, b = torch.full((3, 16, 16), 0.5), torch.full((3, 16, 16), 0.25)
    c1 = 0.01 ** 2
    want = (2 * 0.5 * 0.25 + c1) / (0.5 ** 2 + 0.25 ** 2 + c1)  # variances 0 → contrast term 1
    assert I.ssim(a, b) == pytest.approx(want, rel=1e-5)
    assert I.ssim(a, a) == pytest.approx(1.0, abs=1e-6)


def test_mu_law_and_psnr_mu_constant_images():
    assert float(I.mu_law(torch.tensor(1.0))) == pytest.approx(1.0)
    assert float(I.mu_law(torch.tensor(0.0))) == 0.0
    r, g = torch.full((3, 4, 4), 0.5), torch.full((3, 4, 4), 0.25)
    d = math.log(1 + 5000 * 0.5) / math.log(5001) - math.log(1 + 5000 * 0.25) / math.log(5001)
    assert I.psnr_mu(r, g) == pytest.approx(-20 * math.log10(abs(d)), rel=1e-12)
    # Fixed global scale: no rescaling, so a common factor changes the value (T_µ is not scale invariant) …
    assert I.psnr_mu(0.1 * r, 0.1 * g) != pytest.approx(I.psnr_mu(r, g), rel=1e-3)
    # … and values beyond 1 are clamped, not renormalised.
    assert I.psnr_mu(3.0 * r, 2.0 * r) == math.inf


def test_eval_frame_indices_reproduce_monogs():
    # MonoGS: range(0, len(frames) - 1, 5), keyframes skipped.
    assert I.eval_frame_indices(23, [0, 10]) == [5, 15, 20]
    assert I.eval_frame_indices(21, []) == [0, 5, 10, 15]  # frame 20 (= n − 1) is never scored
    assert I.eval_frame_indices(10, [1, 2], every=3) == [0, 3, 6]
    with pytest.raises(ValueError):
        I.eval_frame_indices(10, [], every=0)


def test_rendering_metrics_per_frame_mean_and_keys():
    g = torch.full((3, 16, 16), 0.2, dtype=torch.float64)
    g[:, :8] = 0.4  # texture so the percentile scaling is not degenerate
    r1, r2 = g * 1.0, g.clone()
    r2[0] += 0.05
    m16 = I.rendering_metrics([r1, r2], [g, g], 16, radiance=[g, g])
    assert set(m16) == {"psnr", "ssim", "psnr_mu", "psnr_mu_clean"}
    m8 = I.rendering_metrics([r2, r2], [g, g], 8)
    assert set(m8) == {"psnr", "ssim"}
    # Averaged per frame (MonoGS), not pooled; the identical frame (PSNR inf) counts as the 100 dB cap, so the
    # mean stays finite (issue 15, item 10).
    t1, t2 = I.tonemap_for_eval(r2, 16), I.tonemap_for_eval(g, 16)
    assert m16["psnr"] == pytest.approx((I.PSNR_MAX_DB + I.psnr(t1, t2)) / 2, rel=1e-12)
    assert math.isfinite(m16["psnr"]) and I.psnr(I.tonemap_for_eval(r1, 16), t2) == math.inf
    assert m8["psnr"] == pytest.approx(I.psnr(r2, g), rel=1e-12)
    pm = [I.psnr_mu(r1, g), I.psnr_mu(r2, g)]
    assert math.isinf(pm[0]) and m16["psnr_mu"] == pytest.approx((I.PSNR_MAX_DB + pm[1]) / 2, rel=1e-12)
    m = I.rendering_metrics([r2, r2 * 0 + 0.3], [g, g], 16)
    assert m["psnr_mu"] == pytest.approx((I.psnr_mu(r2, g) + I.psnr_mu(r2 * 0 + 0.3, g)) / 2, rel=1e-12)
    assert m["psnr"] == pytest.approx((I.psnr(I.tonemap_for_eval(r2, 16), I.tonemap_for_eval(g, 16))
                                       + I.psnr(I.tonemap_for_eval(r2 * 0 + 0.3, 16),
                                                I.tonemap_for_eval(g, 16))) / 2, rel=1e-12)
    with pytest.raises(ValueError, match="renders"):
        I.rendering_metrics([r1], [g, g], 16)


# ---------------------------------------------------------------- depth, fps, failure

def test_depth_l1_with_holes():
    gt = torch.tensor([[1.0, 0.0], [2.0, 3.0]], dtype=torch.float64)
    rd = torch.tensor([[1.1, 0.5], [2.0, 2.8]], dtype=torch.float64)
    assert D.depth_l1_cm(rd, gt) == pytest.approx(10.0, rel=1e-9)  # (0.1 + 0 + 0.2) / 3
    assert D.depth_l1_all_cm(rd, gt) == pytest.approx(20.0, rel=1e-9)  # (0.1 + 0.5 + 0 + 0.2) / 4
    with pytest.raises(ValueError, match="no valid"):
        D.depth_l1_cm(rd, torch.zeros(2, 2))
    m = D.depth_metrics([rd, rd], [gt, torch.zeros(2, 2)])
    assert m["depth_l1_cm"] == pytest.approx(10.0)  # the hole-only frame is skipped
    assert m["depth_l1_all_cm"] == pytest.approx((20.0 + 100 * 6.4 / 4) / 2)


def test_fps():
    assert D.fps(100, 20.0, 30.0) == pytest.approx(2.0)
    with pytest.raises(ValueError):
        D.fps(10, 0.0, 0.0)


def test_tum_rpy_trackers_are_not_failed_by_the_path_fraction():
    """fr1_rpy_test-like numbers: 28 cm of GT path; the LDR baseline at 2.87 cm, ORB-SLAM2 at 3.34 cm, zero
    motion at 4.05 cm. Under the old 10 %-of-path rule (2.8 cm) every tracker failed; the paper's 2.5 m keeps them,
    while the synthetic scenes keep 10 % of their path."""
    from rawslam_exp.compose import compose

    cfg = compose(["scene=tum/fr1_rpy_test"])
    threshold = F.failure_threshold_m("tum", 0.28, cfg.scene.fail_ate_m)
    assert threshold == 2.5
    for ate_m in (0.0287, 0.0334, 0.0405):
        assert F.classify_run(ate_rmse_m=ate_m, threshold_m=threshold) == ("ok", None)
    assert F.classify_run(ate_rmse_m=2.6, threshold_m=threshold)[0] == "failed"
    assert F.failure_threshold_m("synthetic", 0.28) == pytest.approx(0.028)
    assert F.classify_run(ate_rmse_m=0.0287, threshold_m=F.failure_threshold_m("synthetic", 0.28))[0] == "failed"


def test_failure_threshold_and_rule():
    assert F.failure_threshold_m("rawslam", 20.0) == 2.5
    assert F.failure_threshold_m("synthetic", 4.0) == pytest.approx(0.4)
    assert F.failure_threshold_m("tum", 12.0) == 2.5  # the paper's rule on TUM (issue 15, item 8)
    assert F.failure_threshold_m("tum", None) == 2.5  # no path length needed
    assert F.failure_threshold_m("tum", 12.0, fail_ate_m=0.3) == 0.3
    with pytest.raises(ValueError, match="dataset"):
        F.failure_threshold_m("kitti", 1.0)
    with pytest.raises(ValueError, match="path length"):
        F.failure_threshold_m("synthetic", None)
    assert F.classify_run(ate_rmse_m=0.1, threshold_m=0.4) == ("ok", None)
    assert F.classify_run() == ("ok", None)
    st, why = F.classify_run(ate_rmse_m=0.5, threshold_m=0.4)
    assert st == "failed" and "above the failure threshold" in why
    assert F.classify_run(crashed_reason="killed by signal 9", ate_rmse_m=0.1, threshold_m=1) == \
        ("failed", "crashed: killed by signal 9")
    assert F.classify_run(early_termination="lost tracking at frame 12")[1].startswith("early termination")
    assert F.classify_run(early_termination=True)[0] == "failed"
    assert F.classify_run(finite=False) == ("failed", "non-finite state")
    assert F.classify_run(ate_rmse_m=float("nan"), threshold_m=1.0)[0] == "failed"
    with pytest.raises(ValueError, match="threshold_m"):
        F.classify_run(ate_rmse_m=0.1)


# ---------------------------------------------------------------- LPIPS

def _random_lpips_state(seed: int = 0) -> dict:
    torch.manual_seed(seed)
    net = L.LpipsAlex()
    for i in range(5):
        # Real lpips heads are non-negative; keep that so different images score > 0.
        w = getattr(net, f"lin{i}").model[1].weight
        w.data = w.data.abs()
    return net.state_dict()


def test_lpips_state_dict_keys_match_torchvision_and_lpips_layout():
    keys = set(L.LpipsAlex().state_dict())
    trunk = {f"features.{i}.{p}" for i in (0, 3, 6, 8, 10) for p in ("weight", "bias")}
    heads = {f"lin{i}.model.1.weight" for i in range(5)}
    assert keys == trunk | heads


def test_lpips_loads_and_scores_from_combined_file(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))
    sd = _random_lpips_state()
    sd["classifier.1.weight"] = torch.zeros(2, 2)  # torchvision extras are ignored
    path = tmp_path / "lpips_alex.pth"
    torch.save(sd, path)
    net, reason = L.load_lpips(path)
    assert reason is None and net is not None
    g = torch.Generator().manual_seed(1)
    a = torch.rand(3, 64, 64, generator=g)
    b = (a + 0.2 * torch.rand(3, 64, 64, generator=g)).clamp(0, 1)
    assert net.score(a, a) == pytest.approx(0.0, abs=1e-7)
    d_ab, d_ba = net.score(a, b), net.score(b, a)
    assert d_ab > 0 and d_ab == pytest.approx(d_ba, rel=1e-6)
    x = a.clone().requires_grad_(True)
    net(x, b).sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    # The scorer plugs into rendering_metrics.
    m = I.rendering_metrics([b.double()], [a.double()], 8, lpips=net.score)
    assert m["lpips"] == pytest.approx(d_ba, rel=1e-5)


def test_lpips_found_in_torch_hub_cache_as_two_files(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "th"))
    ck = tmp_path / "th" / "hub" / "checkpoints"
    ck.mkdir(parents=True)
    sd = _random_lpips_state(2)
    torch.save({k: v for k, v in sd.items() if k.startswith("features.")}, ck / L.ALEXNET_FILE)
    torch.save({k: v for k, v in sd.items() if k.startswith("lin")}, ck / L.HEADS_FILE)
    net, reason = L.load_lpips()
    assert reason is None
    torch.testing.assert_close(net.state_dict()["lin3.model.1.weight"], sd["lin3.model.1.weight"])


def test_lpips_not_found_or_unusable_gives_reason(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "empty_home"))
    net, reason = L.load_lpips(tmp_path / "nope.pth")
    assert net is None
    assert "no AlexNet weights found" in reason and "nope.pth" in reason
    assert str(tmp_path / "empty_home" / "hub" / "checkpoints") in reason and "locally" in reason
    net, reason = L.load_lpips()
    assert net is None and reason.startswith("no AlexNet weights found in the torch hub cache")
    bad = tmp_path / "bad.pth"
    torch.save({"features.0.weight": torch.zeros(1)}, bad)
    net, reason = L.load_lpips(bad)
    assert net is None and "bad.pth" in reason and "missing" in reason


def test_stationary_estimate_has_the_centroid_ate():
    """A static estimate cannot be Umeyama-aligned; its optimum puts it at the GT centroid."""
    from rawslam_exp.eval.trajectory import ate

    gt = np.tile(np.eye(4), (4, 1, 1))
    gt[:, :3, 3] = [[0, 0, 0], [0.04, 0, 0], [0.04, 0.04, 0], [0, 0.04, 0]]  # a 4 cm square
    est = np.tile(np.eye(4), (4, 1, 1))
    r = ate(gt, est)
    assert r.rmse_cm == pytest.approx(100 * np.sqrt(0.02 ** 2 + 0.02 ** 2))  # each corner to the centre
    # and it is never better than a moving estimate that follows the GT
    assert ate(gt, gt).rmse_cm < r.rmse_cm


# ---------------------------------------------------------------- issue 15: ate_paper_cm, honest edges

def _evo_ape(gt: np.ndarray, est: np.ndarray) -> dict:
    """evo's own APE (translation part, SE(3) Umeyama) statistics in cm, straight from evo's API."""
    from evo.core import metrics
    from evo.core.trajectory import PosePath3D

    ref, e = PosePath3D(poses_se3=list(gt)), PosePath3D(poses_se3=list(est))
    e.align(ref, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, e))
    return {k: 100.0 * v for k, v in ape.get_all_statistics().items()}


def _noisy_run(n: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    gt = _helix(n)
    est = _rigid() @ gt
    est[:, :3, 3] += np.random.default_rng(seed).normal(0, 0.03, (n, 3))
    return gt, est


def test_ate_paper_follows_each_backbones_protocol():
    gt, est = _noisy_run()
    kf = [0, 6, 13, 20, 27, 33, 39]
    on_kf, on_all = _evo_ape(gt[kf], est[kf]), _evo_ape(gt, est)
    # MonoGS eval_ate: keyframes, evo SE(3), RMSE
    assert T.ate_paper(gt, est, kf, "monogs") == pytest.approx(on_kf["rmse"], rel=1e-9)
    # SplaTAM evaluate_ate: all frames, mean of the aligned errors
    assert T.ate_paper(gt, est, kf, "splatam") == pytest.approx(on_all["mean"], rel=1e-9)
    # Gaussian-SLAM, ORB-SLAM2, external systems (any name), zero motion: all frames, RMSE
    for name in ("gaussian_slam", "orbslam2", "external", "droid_w", "static"):
        assert T.ate_paper(gt, est, kf, name) == pytest.approx(on_all["rmse"], rel=1e-9)
    assert on_kf["rmse"] != pytest.approx(on_all["rmse"], rel=1e-3)  # the protocols do differ here
    with pytest.raises(ValueError, match="keyframes"):
        T.ate_paper(gt, est, [], "monogs")


class _Scene:
    """The slice of a SceneStream that ``evaluate_result`` reads."""

    def __init__(self, gt: np.ndarray, dataset: str = "synthetic"):
        self.gt_c2w, self.dataset, self.bitdepth, self.frames = gt, dataset, 8, [None] * len(gt)
        self.gt_path_length_m = T.path_length_m(gt)


def _result(est: np.ndarray, keyframes: list[int]):
    from backbones import BackboneResult

    return BackboneResult(est_c2w=est, frame_indices=list(range(len(est))), keyframes=keyframes, renders={},
                          n_gaussians=0, tracking_s=1.0, mapping_s=1.0, frame_log=[], renders_map=False)


def test_evaluate_result_logs_ate_paper_cm_of_a_monogs_run_as_evo_on_its_keyframes():
    from rawslam_exp.eval.evaluate import evaluate_result

    gt, est = _noisy_run()
    kf = [0, 10, 20, 30, 39]
    out = evaluate_result(_result(est, kf), _Scene(gt, "rawslam"), fail_ate_m=None, eval_every=5, backbone="monogs")
    assert out.status == "ok"
    assert out.metrics["ate_paper_cm"] == pytest.approx(_evo_ape(gt[kf], est[kf])["rmse"], rel=1e-9)
    assert out.metrics["ate_paper_cm"] == out.metrics["ate_rmse_kf_cm"]
    none = evaluate_result(_result(est, kf), _Scene(gt, "rawslam"), fail_ate_m=None, eval_every=5)
    assert "ate_paper_cm" not in none.metrics and "ate_paper_cm" in none.reasons


def test_a_degenerate_ate_alignment_fails_the_run_with_a_reason():
    """GT on a line (a pure dolly): Umeyama's covariance is rank-deficient, so there is no ATE; the run is not
    left ``ok`` without its headline metric."""
    from rawslam_exp.eval.evaluate import evaluate_result

    n = 10
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 0, 3] = np.linspace(0, 1, n)
    est = gt.copy()
    est[:, 0, 3] *= 1.01
    out = evaluate_result(_result(est, [0, 5]), _Scene(gt), fail_ate_m=None, eval_every=5, backbone="monogs")
    assert "ate_rmse_cm" not in out.metrics and "ate_rmse_cm" in out.reasons
    assert out.status == "failed" and out.reason.startswith("no ATE: ")
