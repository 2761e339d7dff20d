"""Gaussian map: insertion from depth, scales, pruning with optimiser state, densification."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rawslam_exp.engine.gaussians import (PARAM_NAMES, GaussianMap, MapLearningRates, backproject_pixels,
                                          knn_mean_sq_dist, position_lr, quat_to_rotmat)
from rawslam_exp.hdr.color import make_color_param

D64 = torch.float64


def _pose(seed=0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(1, 4, generator=g, dtype=D64)
    T = torch.eye(4, dtype=D64)
    T[:3, :3] = quat_to_rotmat(q)[0]
    T[:3, 3] = torch.tensor([0.3, -1.2, 2.0], dtype=D64)
    return T


K = torch.tensor([[50.0, 0.0, 8.0], [0.0, 40.0, 5.5], [0.0, 0.0, 1.0]], dtype=D64)


def _frame(h=12, w=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(3, h, w, generator=g, dtype=D64) * 2.0  # linear HDR, above 1 allowed
    depth = 1.0 + torch.rand(h, w, generator=g, dtype=D64)
    return img, depth


def _filled_map(n=20, param="log", seed=0, dtype=D64):
    m = GaussianMap(param, dtype=dtype)
    g = torch.Generator().manual_seed(seed)
    new = {
        "means": torch.randn(n, 3, generator=g, dtype=dtype),
        "log_scales": torch.log(0.01 + 0.1 * torch.rand(n, 3, generator=g, dtype=dtype)),
        "quats": torch.randn(n, 4, generator=g, dtype=dtype),
        "opacity_logits": torch.randn(n, generator=g, dtype=dtype),
        "features": m.color_param.init_features(torch.rand(n, 3, generator=g, dtype=dtype)),
    }
    m.extend(new)
    return m


def _step(m: GaussianMap, opt, seed=0):
    g = torch.Generator().manual_seed(seed)
    act = m.activated()
    loss = sum((v * torch.randn(v.shape, generator=g, dtype=v.dtype)).sum() for v in act.values())
    opt.zero_grad()
    loss.backward()
    opt.step()


# ---------------------------------------------------------------------------------------------------------
# insertion


def test_backprojection_maps_pixel_to_world_point():
    img, depth = _frame()
    c2w = _pose(1)
    m = GaussianMap("linear", dtype=D64)
    n = m.add_from_depth(img, depth, K, c2w, downsample=1, sampling="stride", scale_mode="depth")
    assert n == 12 * 16 == len(m)
    # pixel (row 7, col 3) is index 7·16 + 3
    i, j = 7, 3
    z = depth[i, j]
    p_cam = torch.tensor([(j - 8.0) / 50.0 * z, (i - 5.5) / 40.0 * z, z], dtype=D64)
    expected = c2w[:3, :3] @ p_cam + c2w[:3, 3]
    assert torch.allclose(m.means[i * 16 + j], expected, atol=1e-12)
    # and every point projects back to its pixel through w2c and K
    w2c = torch.linalg.inv(c2w)
    pc = m.means.detach() @ w2c[:3, :3].T + w2c[:3, 3]
    uv = (pc @ K.T)[:, :2] / pc[:, 2:]
    jj, ii = torch.meshgrid(torch.arange(16, dtype=D64), torch.arange(12, dtype=D64), indexing="xy")
    assert torch.allclose(uv, torch.stack([jj.reshape(-1), ii.reshape(-1)], -1), atol=1e-9)
    assert torch.allclose(pc[:, 2], depth.reshape(-1))
    # colour through the parameterisation's init, identity rotation, opacity 0.5
    assert torch.allclose(m.color_param.colors(m.features), img.reshape(3, -1).T)
    assert torch.allclose(m.quats, torch.tensor([1.0, 0, 0, 0], dtype=D64).expand(n, 4))
    assert torch.allclose(m.opacities, torch.full((n,), 0.5, dtype=D64))
    # SplaTAM scale: z / ((fx + fy) / 2)
    assert torch.allclose(m.scales[:, 0], depth.reshape(-1) / 45.0)
    assert (m.extras["kf_id"] == -1).all()


def test_log_features_and_invalid_depth_and_mask():
    img, depth = _frame()
    depth[0, :] = 0.0  # invalid row
    mask = torch.ones(12, 16, dtype=torch.bool)
    mask[:, :4] = False
    m = GaussianMap("log", dtype=D64)
    n = m.add_from_depth(img, depth, K, torch.eye(4, dtype=D64), downsample=1, sampling="stride", mask=mask,
                         kf_id=3)
    assert n == 11 * 12
    keep = (depth > 0) & mask
    assert torch.allclose(m.features, torch.log(torch.clamp_min(img[:, keep].T, 1e-6)))
    assert (m.extras["kf_id"] == 3).all()


def test_random_downsampling_is_seeded_and_sized():
    img, depth = _frame(30, 40)
    depth[:5] = 0
    maps = []
    for _ in range(2):
        m = GaussianMap("log", dtype=D64)
        n = m.add_from_depth(img, depth, K, torch.eye(4, dtype=D64), downsample=7,
                             generator=torch.Generator().manual_seed(5))
        assert n == int(25 * 40 / 7)
        maps.append(m)
    assert torch.equal(maps[0].means, maps[1].means)
    m3 = GaussianMap("log", dtype=D64)
    m3.add_from_depth(img, depth, K, torch.eye(4, dtype=D64), downsample=7, generator=torch.Generator().manual_seed(6))
    assert not torch.equal(maps[0].means, m3.means)
    m4 = GaussianMap("log", dtype=D64)
    assert m4.add_from_depth(img, depth, K, torch.eye(4, dtype=D64), downsample=7, sampling="stride") == \
        math.ceil(25 * 40 / 7)


def test_knn_mean_sq_dist_brute_force_and_grid():
    g = torch.Generator().manual_seed(2)
    pts = torch.rand(300, 3, generator=g, dtype=D64)
    d2 = ((pts[:, None] - pts[None]) ** 2).sum(-1).numpy()
    np.fill_diagonal(d2, np.inf)
    ref = np.sort(d2, axis=1)[:, :3].mean(1)
    assert np.allclose(knn_mean_sq_dist(pts, chunk=64).numpy(), ref, rtol=1e-12)
    # regular grid with spacing 0.1: an interior point's 3 nearest neighbours are all at 0.1
    grid = torch.stack(torch.meshgrid(*[torch.arange(5, dtype=D64) * 0.1] * 3, indexing="ij"), -1).reshape(-1, 3)
    assert torch.allclose(knn_mean_sq_dist(grid), torch.full((125,), 0.01, dtype=D64))
    assert knn_mean_sq_dist(pts[:1]).tolist() == [0.0]
    assert torch.allclose(knn_mean_sq_dist(pts[:2]), ((pts[0] - pts[1]) ** 2).sum().expand(2))


def test_knn_scales_monogs_formula():
    img, depth = _frame(10, 10)
    depth[:] = 2.0
    depth[0, 0] = 0.0
    m = GaussianMap("linear", dtype=D64)
    m.add_from_depth(img, depth, K, torch.eye(4, dtype=D64), downsample=1, sampling="stride",
                     point_size=1.0, adaptive_point_size=False)
    d2 = knn_mean_sq_dist(m.means.detach())
    assert torch.allclose(m.scales, torch.sqrt(d2)[:, None].expand(-1, 3))
    # MonoGS adaptive point size: min(0.05, 0.01 · median(depth)) = 0.02 here
    m2 = GaussianMap("linear", dtype=D64)
    m2.add_from_depth(img, depth, K, torch.eye(4, dtype=D64), downsample=1, sampling="stride")
    assert torch.allclose(m2.scales[:, 0], torch.sqrt(torch.clamp_min(d2, 1e-7) * 0.02))
    assert torch.allclose(m2.log_scales[:, 0], m2.log_scales[:, 2])  # isotropic at insertion


# ---------------------------------------------------------------------------------------------------------
# optimiser sync


def test_learning_rates_monogs_defaults():
    m = _filled_map(4, "log")
    lr = {g["name"]: g["lr"] for g in m.param_groups()}
    assert lr == pytest.approx({"means": 0.00016 * 6, "log_scales": 0.001 * 6, "quats": 0.001,
                                "opacity_logits": 0.05, "features": 0.0025})
    opt = m.make_optimizer()
    assert opt.defaults["eps"] == 1e-15
    mm = _filled_map(4, "mlp")
    names = [g["name"] for g in mm.param_groups()]
    assert names[-1] == "color_module"
    lr1 = {g["name"]: g["lr"] for g in m.param_groups(MapLearningRates(spatial_lr_scale=1.0, features=0.01))}
    assert lr1["means"] == pytest.approx(0.00016) and lr1["features"] == 0.01
    assert position_lr(0) == pytest.approx(0.00096) and position_lr(30000) == pytest.approx(0.0000096)
    assert position_lr(15000) == pytest.approx(math.sqrt(0.00096 * 0.0000096))


def test_prune_keeps_optimizer_state_aligned():
    m = _filled_map(20, "log")
    opt = m.make_optimizer()
    _step(m, opt, 0)
    _step(m, opt, 1)
    before = {k: {s: opt.state[m._params[k]][s].clone() for s in ("exp_avg", "exp_avg_sq")} for k in PARAM_NAMES}
    values = {k: m._params[k].detach().clone() for k in PARAM_NAMES}
    m.extras["n_obs"] = torch.arange(20)
    keep = torch.zeros(20, dtype=torch.bool)
    keep[[0, 3, 4, 11, 19]] = True
    assert m.prune(keep, optimizer=opt) == 15
    assert len(m) == 5 and m.extras["n_obs"].tolist() == [0, 3, 4, 11, 19]
    for g in opt.param_groups:
        k = g["name"]
        p = g["params"][0]
        assert p is m._params[k]
        assert torch.equal(p.detach(), values[k][keep])
        for s in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(opt.state[p][s], before[k][s][keep])
    _step(m, opt, 2)  # the optimiser still works on the pruned tensors
    assert m.is_finite()


def test_extend_appends_zero_state_and_rejects_stale_optimizer():
    m = _filled_map(6, "linear")
    opt = m.make_optimizer()
    _step(m, opt, 0)
    old = {k: opt.state[m._params[k]]["exp_avg"].clone() for k in PARAM_NAMES}
    img, depth = _frame(4, 4)
    n = m.add_from_depth(img, depth, K, torch.eye(4, dtype=D64), downsample=1, sampling="stride", optimizer=opt)
    assert n == 16 and len(m) == 22
    for k in PARAM_NAMES:
        st = opt.state[m._params[k]]
        assert torch.equal(st["exp_avg"][:6], old[k])
        assert (st["exp_avg"][6:] == 0).all() and (st["exp_avg_sq"][6:] == 0).all()
    _step(m, opt, 1)
    stale = torch.optim.Adam([{"params": [torch.nn.Parameter(torch.zeros(22, 3, dtype=D64))], "name": "means"}])
    with pytest.raises(ValueError, match="stale"):
        m.prune(torch.ones(22, dtype=torch.bool), optimizer=stale)
    with pytest.raises(ValueError, match="entries"):
        m.prune(torch.ones(3, dtype=torch.bool))


# ---------------------------------------------------------------------------------------------------------
# densification and regulariser


def test_densify_clone_and_split_counts():
    m = _filled_map(10, "log")
    with torch.no_grad():
        m.log_scales[:5] = math.log(0.005)  # small: ≤ 0.01 · extent 1
        m.log_scales[5:] = math.log(0.2)  # large
    grads = torch.tensor([1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0], dtype=D64) * 3e-4
    opt = m.make_optimizer()
    _step(m, opt)
    feats = m.features.detach().clone()
    assert m.densify_clone(grads, 2e-4, 1.0, optimizer=opt) == 2
    assert len(m) == 12
    assert torch.equal(m.features[10:], feats[[0, 2]])
    # clones (past len(grads)) count as zero gradient; three large ones split into 2 each
    big = m.scales[[5, 6, 7]].detach().clone()
    n = m.densify_split(grads, 2e-4, 1.0, generator=torch.Generator().manual_seed(0), optimizer=opt)
    assert n == 3 and len(m) == 12 - 3 + 6
    assert torch.allclose(m.scales[-6:], (big / 1.6).repeat(2, 1))
    assert torch.equal(m.features[:10], torch.cat([feats[[0, 1, 2, 3, 4, 8, 9]], feats[[0, 2]], feats[[5]]])[:10])
    assert opt.state[m._params["means"]]["exp_avg"].shape[0] == len(m)
    _step(m, opt)


def test_densify_and_prune_with_stats():
    m = _filled_map(8, "log")
    with torch.no_grad():
        m.log_scales[:] = math.log(0.005)
        m.opacity_logits[:] = 2.0
        m.opacity_logits[7] = -10.0  # transparent: pruned
    vis = torch.tensor([1, 1, 0, 0, 1, 1, 1, 1], dtype=torch.bool)
    vg = torch.zeros(8, 2, dtype=D64)
    vg[0] = torch.tensor([3e-4, 4e-4])  # norm 5e-4
    m.add_densification_stats(vg, vis)
    m.add_densification_stats(torch.zeros(8, 2, dtype=D64), vis)
    g = m.densification_grads()
    assert g[0] == pytest.approx(2.5e-4) and g[2] == 0.0
    out = m.densify_and_prune(2e-4, 0.005, 1.0)
    assert out == {"cloned": 1, "split": 0, "pruned": 1} and len(m) == 8
    assert (m.extras["grad_denom"] == 0).all()


def test_isotropy_loss_hand_value():
    m = GaussianMap("log", dtype=D64)
    s = torch.tensor([[1.0, 2.0, 3.0], [2.0, 2.0, 2.0]], dtype=D64)
    m.extend({"means": torch.zeros(2, 3, dtype=D64), "log_scales": torch.log(s), "quats": torch.zeros(2, 4, dtype=D64),
              "opacity_logits": torch.zeros(2, dtype=D64), "features": torch.zeros(2, 3, dtype=D64)})
    assert m.isotropy_loss().item() == pytest.approx((1 + 0 + 1 + 0 + 0 + 0) / 6)
    m.isotropy_loss().backward()
    assert torch.isfinite(m.log_scales.grad).all()
    assert GaussianMap("log").isotropy_loss().item() == 0.0


# ---------------------------------------------------------------------------------------------------------
# state, device, export


def test_activated_shapes_and_isotropic_map():
    m = _filled_map(5, "mlp", dtype=torch.float32)
    a = m.activated()
    assert {k: tuple(v.shape) for k, v in a.items()} == {"means": (5, 3), "quats": (5, 4), "scales": (5, 3),
                                                        "opacities": (5,), "colors": (5, 3)}
    assert torch.allclose(a["quats"].norm(dim=-1), torch.ones(5))
    iso = GaussianMap("log", isotropic=True)
    img, depth = _frame(4, 4)
    iso.add_from_depth(img.float(), depth.float(), K.float(), torch.eye(4), downsample=1, sampling="stride")
    assert iso.log_scales.shape == (16, 1) and iso.scales.shape == (16, 3)
    assert iso.isotropy_loss().item() == 0.0


def test_is_finite_detects_nan_and_state_dict_round_trip():
    m = _filled_map(6, "mlp")
    assert m.is_finite()
    sd = m.state_dict()
    m2 = GaussianMap(make_color_param("mlp"), dtype=D64).load_state_dict(sd)
    assert len(m2) == 6 and torch.allclose(m2.activated()["colors"], m.activated()["colors"])
    with torch.no_grad():
        m.means[2, 1] = float("nan")
    assert not m.is_finite()
    with torch.no_grad():
        m2.color_param.mlp[0].weight[0, 0] = float("inf")
    assert not m2.is_finite()
    with pytest.raises(ValueError, match="color_param"):
        GaussianMap("log").load_state_dict(sd)
    m3 = _filled_map(3, "log").to(dtype=torch.float32)
    assert m3.means.dtype == torch.float32 and m3.is_finite()


def test_device_parameter_honoured_cpu():
    m = GaussianMap("mlp", device="cpu")
    img, depth = _frame(4, 4)
    m.add_from_depth(img, depth, K, torch.eye(4, dtype=D64), downsample=1, sampling="stride")
    assert m.dtype == torch.float32
    for p in m.parameters():
        assert p.device.type == "cpu" and p.dtype == torch.float32


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_device_parameter_honoured_cuda():
    m = GaussianMap("mlp", device="cuda")
    img, depth = _frame(6, 6)
    n = m.add_from_depth(img, depth, K, torch.eye(4, dtype=D64), downsample=2,
                         generator=torch.Generator().manual_seed(0))
    assert n == 18
    for p in m.parameters():
        assert p.device.type == "cuda"
    assert all(v.device.type == "cuda" for v in m.extras.values())
    opt = m.make_optimizer()
    _step(m, opt)
    m.densify_split(torch.ones(n, device="cuda"), 0.0, 0.0, generator=torch.Generator().manual_seed(0), optimizer=opt)
    m.prune(m.opacities > 0.0, optimizer=opt)
    assert m.is_finite() and m.to("cpu").means.device.type == "cpu"
