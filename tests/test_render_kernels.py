"""Kernel-level checks of the fast rasterizer: the vectorisable exp, the warm-up (no JIT after it), and the
pose-only backward (tracking) against the full one and the PyTorch reference."""
import numpy as np
import pytest
from numba import njit

from rawslam_exp.engine.render import _kernels as kn


@njit(cache=False, fastmath=kn.FM, error_model="numpy")  # the flags of the kernels that inline it
def _exp_many(x, cst):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = kn._exp(x[i], cst[kn.C_EXPMIN], cst)
    return out


@pytest.mark.parametrize("dtype,tol", [(np.float32, 2e-7), (np.float64, 1e-9)])
def test_kernel_exp_is_accurate_in_its_own_dtype(dtype, tol):
    """exp(x) on [−30, 0] within a few float32 ulp (float32) / 1e-9 (float64), computed in the data dtype."""
    cst = kn.make_consts(1 / 255, dtype)
    x = np.concatenate([np.linspace(-30, 0, 20001), -np.logspace(-8, 0, 200), [0.0]]).astype(dtype)
    got = _exp_many(x, cst)
    assert got.dtype == dtype
    want = np.exp(x.astype(np.float64))
    assert np.max(np.abs(got / want - 1)) < tol
    assert float(_exp_many(np.array([-60.0], dtype), cst)[0]) == pytest.approx(np.exp(-30.0), rel=tol)  # clamp


@njit(cache=False, fastmath=kn.FM, error_model="numpy")
def _floor_ceil_many(x, cst):
    lo = np.empty(x.shape[0], np.int64)
    hi = np.empty(x.shape[0], np.int64)
    for i in range(x.shape[0]):
        lo[i] = kn._floor_int(x[i], cst)
        hi[i] = kn._ceil_int(x[i], cst)
    return lo, hi


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_floor_and_ceil_without_libm_are_math_floor_and_ceil(dtype):
    """The compositing loops' call-free floor / ceil give math.floor / math.ceil for |x| ≤ 2^30 (integers, halves,
    values just off an integer, ±0, tiny values), and the clamped bound beyond it."""
    cst = kn.make_consts(1 / 255, dtype)
    rng = np.random.default_rng(0)
    ints = np.arange(-300, 301, dtype=np.float64)
    x = np.concatenate([rng.uniform(-500, 500, 20000), ints, ints + 0.5, ints - 0.5,
                        np.nextafter(ints.astype(dtype), dtype(np.inf)), np.nextafter(ints.astype(dtype), dtype(-np.inf)),
                        [0.0, -0.0, 1e-30, -1e-30, 2.0 ** 29 + 0.5, -(2.0 ** 29) - 0.5, 2.0 ** 30, -(2.0 ** 30)]]).astype(dtype)
    lo, hi = _floor_ceil_many(x, cst)
    assert lo.tolist() == [int(np.floor(v)) for v in x]
    assert hi.tolist() == [int(np.ceil(v)) for v in x]
    lo, hi = _floor_ceil_many(np.array([1e12, -1e12], dtype), cst)      # beyond the bound: clamped to ±2^30
    assert lo.tolist() == [2 ** 30, -(2 ** 30)] and hi.tolist() == [2 ** 30, -(2 ** 30)]


@njit(cache=False, fastmath=kn.FM, error_model="numpy")
def _pixels_outside_box(p2d, opac, cst, reach):
    """For each Gaussian: the pixels within ``reach`` of its extent box that pass the compositing loops' alpha
    test (their arithmetic) but lie outside :func:`_span_box`'s box; and how many pass in all."""
    n = p2d.shape[0]
    ext = np.empty((n, 2), p2d.dtype)
    visible = np.ones(n, np.bool_)
    one, zero, nhalf = cst[kn.C_ONE], cst[kn.C_ZERO], -cst[kn.C_HALF]
    thr, amax, emin = cst[kn.C_THR], cst[kn.C_AMAX], cst[kn.C_EXPMIN]
    outside, passing = 0, 0
    for g in range(n):
        kn._extent_one(g, p2d, opac, visible, cst, ext)
        mx, my, a, b, c, o = p2d[g, 0], p2d[g, 1], p2d[g, 2], p2d[g, 3], p2d[g, 4], opac[g]
        hx, hy = ext[g, 0], ext[g, 1]
        ya, yb, xa, xb = kn._span_box(mx, my, hx, hy, -100000, 100000, -100000, 100000, cst)
        for py in range(int(np.floor(my - hy)) - reach, int(np.ceil(my + hy)) + reach + 1):
            dy = my - py * one
            cyy = c * dy * dy
            for px in range(int(np.floor(mx - hx)) - reach, int(np.ceil(mx + hx)) + reach + 1):
                dx = mx - px * one
                power = nhalf * (a * dx * dx + cyy) - b * dx * dy
                al = min(amax, o * kn._exp(power, emin, cst))
                if power <= zero and al >= thr:
                    passing += 1
                    if not (ya <= py <= yb and xa <= px <= xb):
                        outside += 1
    return outside, passing


@pytest.mark.parametrize("thr", [1 / 255, 1 / 65535], ids=["thr255", "thr65535"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_span_box_holds_every_pixel_that_passes_the_alpha_test(dtype, thr):
    """The compositing box (pixel centres inside the margin-enlarged extent, rows ceil(my − hy) … floor(my + hy),
    columns floor(mx − hx) … floor(mx + hx)) leaves out no pixel that the loops' own alpha test would pass:
    sub-pixel to 6-pixel footprints, any orientation, opacities from just above the threshold to 1."""
    rng = np.random.default_rng(7)
    n = 4000
    sx, sy = np.exp(rng.uniform(np.log(0.2), np.log(6.0), (2, n)))
    th = rng.uniform(0, np.pi, n)
    cos, sin = np.cos(th), np.sin(th)
    A = cos ** 2 * sx ** 2 + sin ** 2 * sy ** 2
    B = cos * sin * (sx ** 2 - sy ** 2)
    C = sin ** 2 * sx ** 2 + cos ** 2 * sy ** 2
    det = A * C - B * B
    p2d = np.zeros((n, 7))
    p2d[:, 0], p2d[:, 1] = rng.uniform(20, 80, (2, n))
    p2d[:, 2], p2d[:, 3], p2d[:, 4] = C / det, -B / det, A / det
    opac = np.where(rng.random(n) < 0.5, thr * rng.uniform(1.0, 1.5, n), rng.uniform(thr, 1.0, n))
    cst = kn.make_consts(thr, dtype)
    outside, passing = _pixels_outside_box(p2d.astype(dtype), opac.astype(dtype), cst, 3)
    assert passing > n
    assert outside == 0


# ---------------------------------------------------------------------------------------------------------
# warm-up: no compilation afterwards

def test_second_render_after_warm_up_compiles_nothing():
    import torch
    from numba.core import event
    from numba.core.registry import CPUDispatcher

    from rawslam_exp.bench.raster import make_scene
    from rawslam_exp.engine.render import fast, rasterize

    fast.warm_up(dtypes=("float32", "float64"))
    dispatchers = {k: v for k, v in vars(kn).items() if isinstance(v, CPUDispatcher)}
    before = {k: list(d.signatures) for k, d in dispatchers.items()}
    with event.install_recorder("numba:compile") as rec:
        for dtype in (torch.float32, torch.float64):
            *inputs, K = make_scene(300, 57, 41, dtype, seed=3)    # other size, N and threshold than warm_up's
            for map_grad in (True, False):                         # mapping (full) and tracking (pose-only)
                leaves = [t.clone().requires_grad_(map_grad or i == 5) for i, t in enumerate(inputs)]
                out = rasterize(*leaves, K, 57, 41, alpha_threshold=1 / 255)
                (out.color.sum() + out.depth.sum() + out.alpha.sum()).backward()
                assert leaves[5].grad is not None and (leaves[0].grad is not None) == map_grad
            with torch.no_grad():
                rasterize(*inputs, K, 57, 41, alpha_threshold=1 / 65535)
    assert rec.buffer == [], [ev for _, ev in rec.buffer][:3]
    assert {k: list(d.signatures) for k, d in dispatchers.items()} == before
    assert before["raster_bwd_pose"] and before["project_bwd_pose"]      # warm_up did reach both paths


# ---------------------------------------------------------------------------------------------------------
# pose-only backward (tracking) = full backward's pose gradient = reference

@pytest.mark.parametrize("thr", [1 / 255, 1 / 65535], ids=["thr255", "thr65535"])
@pytest.mark.parametrize("w,h,n,seed", [(37, 29, 120, 1), (64, 48, 400, 2), (13, 70, 60, 3)])
def test_pose_only_backward_matches_full_and_reference(w, h, n, seed, thr):
    import torch

    from rawslam_exp.bench.raster import make_scene
    from rawslam_exp.engine.camera import apply_pose_delta
    from rawslam_exp.engine.render import rasterize

    dt = torch.float64
    *inputs, K = make_scene(n, w, h, dt, seed=seed)
    g = torch.Generator().manual_seed(seed)
    wc, wd, wa = (torch.randn(s, generator=g, dtype=dt) for s in ((3, h, w), (1, h, w), (1, h, w)))
    bg = torch.tensor([0.2, 0.1, 0.3], dtype=dt)

    def pose_grad(impl, map_grad):
        leaves = [t.clone().requires_grad_(map_grad) for t in inputs[:5]]
        tau = torch.zeros(6, dtype=dt, requires_grad=True)
        out = rasterize(*leaves, apply_pose_delta(inputs[5], tau), K, w, h, alpha_threshold=thr, impl=impl,
                        background=bg)
        ((out.color * wc).sum() + (out.depth * wd).sum() + (out.alpha * wa).sum()).backward()
        assert all((t.grad is not None) == map_grad for t in leaves)
        return tau.grad, out

    g_pose, o_pose = pose_grad("fast", False)
    g_full, o_full = pose_grad("fast", True)
    g_ref, o_ref = pose_grad("reference", False)
    assert torch.equal(o_pose.color, o_full.color)
    assert float((g_pose - g_full).norm() / g_full.norm()) < 1e-12
    assert float((g_pose - g_ref).norm() / g_ref.norm()) < 1e-6
    assert float((o_pose.color - o_ref.color).detach().norm() / o_ref.color.detach().norm()) < 1e-6


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n", [0, 37, 900, 5000])   # 5000: chunks of 78, so two full blocks and a partial one
def test_pose_only_projection_backward_folds_reduction_and_sum(dtype, n):
    """project_bwd_pose sums the pairs per Gaussian exactly as reduce_pairs does (bit for bit, columns 5-8
    zero), forms the same per-Gaussian pose rows as project_bwd (its scalar form against project_bwd's small
    matrices, bit for bit), and its float64 chunk sums add up to the
    float64 sum of those rows that the backward used to take in torch."""
    import torch

    from rawslam_exp.bench.raster import make_scene
    from rawslam_exp.engine.render import fast

    tdt = torch.float32 if dtype == np.float32 else torch.float64
    *inputs, K = make_scene(max(n, 1), 64, 48, tdt, seed=n)
    inputs = [t[:n] if i < 5 else t for i, t in enumerate(inputs)]

    m, q, s, o, c = fast.numpy_inputs(*inputs[:5], dtype)
    *_, st = fast.forward_arrays(m, q, s, o, c, inputs[5].numpy().astype(dtype), np.zeros(3, dtype),
                                 fast._cam_params(K, 64, 48, tdt), fast._consts(1 / 255, dtype), 64, 48)
    (w, bg, cam, cst, p2d, ext, visible, tile_offsets, tile_gids, g_offsets, g_pairs, coords, T, nc, width,
     height) = (getattr(st, k) for k in ("w", "bg", "cam", "cst", "p2d", "ext", "visible", "tile_offsets",
                                         "tile_gids", "g_offsets", "g_pairs", "coords", "T", "nc", "width",
                                         "height"))
    rng = np.random.default_rng(n)
    gC, gD, gA = (rng.standard_normal(shape).astype(dtype) for shape in ((3, 48, 64), (48, 64), (48, 64)))
    pair_grads = np.empty((tile_gids.shape[0], 10), dtype)
    kn.raster_bwd(p2d, ext, o, c, tile_offsets, tile_gids, width, height, cst, coords, bg, T, nc, gC, gD, gA,
                  pair_grads)
    g_ref = np.empty((n, 10), dtype)
    kn.reduce_pairs(pair_grads, g_offsets, g_pairs, g_ref)
    g_ref[:, 5:9] = 0
    full_rows = np.empty((n, 12), dtype)
    full_sums = np.empty((kn.pose_chunks(n), 12))
    kn.project_bwd(m, q, s, w, cam, visible, cst, g_ref, np.empty((n, 3), dtype), np.empty((n, 4), dtype),
                   np.empty((n, 3), dtype), full_rows, full_sums)
    g2d, rows = np.full((n, 10), np.nan, dtype), np.full((n, 12), np.nan, dtype)
    sums = np.full((kn.pose_chunks(n), 12), np.nan)
    kn.project_bwd_pose(m, q, s, w, cam, visible, cst, pair_grads, g_offsets, g_pairs, g2d, rows, sums)
    assert np.array_equal(g2d, g_ref) and np.array_equal(rows, full_rows)
    want = torch.from_numpy(rows).sum(0, dtype=torch.float64).numpy()
    assert sums.dtype == np.float64 and np.allclose(sums.sum(0), want, rtol=1e-12, atol=1e-12 * np.abs(want).max(initial=1))
    if dtype == np.float32:                       # the float64 sums round to the same float32 gradient
        assert np.array_equal(sums.sum(0).astype(dtype), want.astype(dtype))
    if n:
        assert np.abs(want).max() > 0                 # the case exercises the gradient


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_projection_blocks_give_each_gaussian_the_record_it_gets_alone(dtype):
    """project_fwd projects GAUSSIAN_BLOCK Gaussians at a time (padded blocks, 64 chunks): every Gaussian's record,
    tile rectangle, visibility and extent are the ones a map of that Gaussian alone gets, bit for bit, for the
    cases that leave the block's floating-point part as NaN or inf (behind the camera, before the near plane,
    degenerate and huge scales, off-screen) as for ordinary ones."""
    import torch

    from rawslam_exp.bench.raster import make_scene
    from rawslam_exp.engine.render import fast

    tdt = torch.float32 if dtype == np.float32 else torch.float64
    n, width, height = 3001, 64, 48                      # chunks of 46-47: one full block and a partial one
    *inputs, K = make_scene(n, width, height, tdt, seed=5)
    means, quats, scales = inputs[0].clone(), inputs[1].clone(), inputs[2].clone()
    c2w = torch.linalg.inv(inputs[5].double())
    to_world = lambda p: (c2w[:3, :3] @ torch.tensor(p, dtype=torch.float64) + c2w[:3, 3]).to(tdt)  # noqa: E731
    odd = {0: ("mean", [0.0, 0.0, -1.0]), 33: ("mean", [0.0, 0.0, 0.005]), 70: ("mean", [50.0, 0.0, 1.0]),
           101: ("mean", [0.0, 0.0, 0.0]), 140: ("scale", 0.0), 177: ("scale", 1e18), 230: ("quat", 1e-30)}
    for i, (what, value) in odd.items():
        if what == "mean":
            means[i] = to_world(value)
        elif what == "scale":
            scales[i] = value
        else:
            quats[i] = value
    m, q, s, o, _ = fast.numpy_inputs(means, quats, scales, inputs[3], inputs[4], dtype)
    w2c = inputs[5].numpy().astype(dtype)
    cam, cst = fast._cam_params(K, width, height, tdt), fast._consts(1 / 255, dtype)

    def project(sl):
        k = len(range(*sl.indices(n)))
        out = (np.full((k, 7), np.nan, dtype), np.full((k, 4), -9, np.int32), np.ones(k, np.bool_),
               np.full((k, 2), np.nan, dtype))
        kn.project_fwd(m[sl], q[sl], s[sl], o[sl], w2c, cam, width, height, cst, *out)
        return out

    together = project(slice(None))
    assert together[2].sum() > 2000 and not together[2][[0, 33, 70, 101]].any()
    for i in [*odd, *range(1, n, 29), n - 1]:
        alone = project(slice(i, i + 1))
        for got, want in zip(together, alone):
            assert np.array_equal(got[i], want[0], equal_nan=True), (i, got[i], want[0])


# ---------------------------------------------------------------------------------------------------------
# per-phase profile: attributes time to tracking / mapping without changing what is computed

def test_profile_attributes_phases_and_changes_nothing():
    import torch

    from rawslam_exp.bench.raster import make_scene
    from rawslam_exp.engine.camera import apply_pose_delta
    from rawslam_exp.engine.render import profile, rasterize

    *inputs, K = make_scene(200, 40, 30, torch.float64, seed=4)
    target = torch.rand(3, 30, 40, generator=torch.Generator().manual_seed(0), dtype=torch.float64)

    def loop():
        tau = torch.zeros(6, dtype=torch.float64, requires_grad=True)
        means = inputs[0].clone().requires_grad_(True)
        opt_t, opt_m = torch.optim.Adam([tau], lr=1e-3), torch.optim.Adam([means], lr=1e-3)
        for _ in range(3):                                  # tracking: frozen map, pose only
            out = rasterize(*inputs[:5], apply_pose_delta(inputs[5], tau), K, 40, 30, alpha_threshold=1 / 255)
            opt_t.zero_grad()
            (out.color - target).abs().mean().backward()
            opt_t.step()
        for _ in range(2):                                  # mapping: two views per iteration
            loss = sum((rasterize(means, *inputs[1:5], w, K, 40, 30, alpha_threshold=1 / 255).color
                        - target).abs().mean() for w in (inputs[5], apply_pose_delta(inputs[5], tau.detach())))
            opt_m.zero_grad()
            loss.backward()
            opt_m.step()
        with torch.no_grad():
            rasterize(means, *inputs[1:], K, 40, 30, alpha_threshold=1 / 255)
        return tau.detach().clone(), means.detach().clone()

    plain = loop()
    original_backward = torch.Tensor.backward
    with profile.profiling() as prof:
        assert torch.Tensor.backward is not original_backward
        profiled = loop()
    assert profile.active() is None and torch.Tensor.backward is original_backward
    assert all(torch.equal(a, b) for a, b in zip(plain, profiled))
    assert prof.iterations == {"tracking": 3, "mapping": 2, "no_grad": 0}
    assert prof.renders == {"tracking": 3, "mapping": 4, "no_grad": 1}
    for phase in ("tracking", "mapping"):
        assert all(prof.seconds[phase][part] > 0 for part in profile.PARTS), (phase, prof.seconds[phase])
    ms = prof.per_iteration_ms("tracking", phase_total_s=10.0)
    assert ms["total"] == pytest.approx(1e4 / 3) and ms["bookkeeping"] < ms["total"]
    # the kernels of each phase, each inside its part: the pose-only backward in tracking, the full one in mapping
    assert set(prof.kernels["tracking"]) == {"project_fwd", "isect_tiles", "raster_fwd", "raster_bwd_pose",
                                             "project_bwd_pose"}
    assert set(prof.kernels["mapping"]) == {"project_fwd", "isect_tiles", "raster_fwd", "raster_bwd",
                                            "reduce_pairs", "project_bwd"}
    assert set(prof.kernels["no_grad"]) == {"project_fwd", "isect_tiles", "raster_fwd"}
    for phase in ("tracking", "mapping"):
        fwd = sum(v for k, v in prof.kernels[phase].items() if k in ("project_fwd", "isect_tiles", "raster_fwd"))
        assert 0 < fwd <= prof.seconds[phase]["raster_fwd"]
        assert 0 < sum(prof.kernels[phase].values()) - fwd <= prof.seconds[phase]["raster_bwd"]
    k_ms = prof.kernels_per_iteration_ms("tracking")
    assert k_ms["raster_fwd"] == pytest.approx(1e3 * prof.kernels["tracking"]["raster_fwd"] / 3)


# ---------------------------------------------------------------------------------------------------------
# raster_fwd's window width (16 lanes on a znver5 target, else 8): either width renders the same, bit for bit

def test_forward_lanes_follow_the_compile_targets_features():
    from numba.core.registry import cpu_target

    assert kn.forward_lanes("znver5", "+avx,+avx2,+avx512f,+fma") == 16
    assert kn.forward_lanes("znver5", "+avx,+avx2,-avx512f,+fma") == 8
    assert kn.forward_lanes("znver5", "+avx2,+avx512f,-avx512f") == 8       # the last setting wins, as in LLVM
    assert kn.forward_lanes("znver5", "+avx512fp16,+avx2") == 8             # only a name that starts with avx512f
    assert kn.forward_lanes("sapphirerapids", "+avx2,+avx512f") == 8        # LLVM prefers 256-bit vectors there
    assert kn.forward_lanes("znver3", "+avx2,-avx512f") == 8
    assert kn.forward_lanes("generic", "") == 8                             # NUMBA_CPU_NAME=generic
    # the width this process compiles with is the one for numba's own target (what its cache keys kernels by)
    codegen = cpu_target.target_context.codegen()
    assert kn.FWD_LANES == kn.forward_lanes(codegen._get_host_cpu_name(), codegen._tm_features)
    assert kn.FROW == kn.TILE_PIX + kn.FWD_LANES


_OTHER_WIDTH = r'''
import sys
import numba
import numpy as np
from rawslam_exp.engine.render import _kernels as kn
lanes = int(sys.argv[1])
kn.FWD_LANES = lanes              # before anything compiles: numba freezes globals into the code it compiles
kn.FROW, kn._F, kn._F2, kn._F3, kn._F4, kn._F5, kn._F6 = kn.forward_layout(lanes)
from tests.test_render_kernels import raster_fwd_outputs
np.savez(sys.argv[3], *raster_fwd_outputs(np.load(sys.argv[2])))
assert not kn.raster_fwd.stats.cache_hits, "loaded from a cache: not compiled at this width"
'''


def raster_fwd_outputs(cases) -> list:
    """raster_fwd's outputs (colour, depth, alpha, T, contributor counts) for each case of :func:`forward_cases`."""
    import numba

    outs = []
    for k in range(len(cases.files) // 11):
        p2d, ext, o, c, offsets, gids, size, cst, coords, bg, chunk = (cases[f"arr_{11 * k + j}"] for j in range(11))
        cst.flags.writeable = False                     # as runs pass it (another signature otherwise)
        w, h = (int(v) for v in size)
        out = [np.empty((3, h, w), p2d.dtype), *(np.empty((h, w), p2d.dtype) for _ in range(3)),
               np.empty((h, w), np.int32)]
        with numba.parallel_chunksize(int(chunk)):
            kn.raster_fwd(p2d, ext, o, c, offsets, gids, w, h, cst, coords, bg, *out)
        outs += out
    return outs


def _edge_case(seed: int, u_lo: float, u_hi: float, sigma_lo: float, sigma_hi: float) -> list:
    """raster_fwd's inputs for 60 wide, faint Gaussians centred in [u_lo, u_hi) of a 48×16 image, in each of its
    three tiles: near the image's left edge their dx are inexact, where an early 16-lane kernel rounded them
    differently from the 8-lane windows."""
    rng = np.random.default_rng(seed)
    w, h, n, f = 48, 16, 60, np.float32
    p2d = np.zeros((n, 7), f)
    p2d[:, 0] = rng.uniform(u_lo, u_hi, n)
    p2d[:, 1] = rng.uniform(0, 16, n)
    sx, sy = rng.uniform(sigma_lo, sigma_hi, n), rng.uniform(2, 5, n)
    p2d[:, 2], p2d[:, 3], p2d[:, 4] = 1 / sx ** 2, rng.uniform(-0.002, 0.002, n), 1 / sy ** 2
    p2d[:, 5] = np.sort(rng.uniform(1, 4, n))
    ext = np.full((n, 2), 40, f)
    o, c = rng.uniform(0.05, 0.3, n).astype(f), rng.uniform(0, 1, (n, 3)).astype(f)
    offsets = np.arange(4, dtype=np.int64) * n
    gids = np.tile(np.arange(n, dtype=np.int64), 3)
    return [p2d, ext, o, c, offsets, gids, np.array([w, h]), kn.make_consts(1 / 255, f), np.arange(w, dtype=f),
            np.zeros(3, f), np.array(4)]


def forward_cases() -> list:
    """raster_fwd's inputs: SLAM-like scenes of several sizes, densities and both thresholds (rows of one and two
    8-pixel windows, partial tiles, early stops), then wide Gaussians at and left of the image's left edge."""
    import torch

    from rawslam_exp.bench.raster import make_scene
    from rawslam_exp.engine.render import fast

    ins = []
    for (w, h, n, sigma, seed), thr in [((37, 29, 120, 1.0, 1), 1 / 255), ((64, 48, 900, 3.0, 2), 1 / 65535),
                                        ((160, 90, 4000, 1.5, 3), 1 / 255)]:
        *inputs, K = make_scene(n, w, h, torch.float32, seed=seed, px_sigma=sigma)
        m, q, s, o, c, w2c = (fast._np(t, np.float32) for t in inputs)
        cam, cst = fast._cam_params(K, w, h, torch.float32), fast._consts(thr, np.float32)
        *_, st = fast.forward_arrays(m, q, s, o, c, w2c, np.zeros(3, np.float32), cam, cst, w, h)
        ins += [st.p2d, st.ext, st.o, st.c, st.tile_offsets, st.tile_gids, np.array([w, h]), cst, st.coords, st.bg,
                np.array(fast._TILE_CHUNK)]
    return ins + _edge_case(0, -12, 8, 6, 12) + _edge_case(1, -3, 0, 2.5, 4) + _edge_case(2, 20, 40, 6, 12)


def test_forward_windows_of_either_width_render_the_same_bit_for_bit(tmp_path):
    """raster_fwd at the other width, compiled in a child (with its own numba cache: the cache does not key on
    the width; the child checks it compiled), against this process's on the same inputs: the outputs equal bit
    for bit, so a run's trajectory does not depend on which width its host gets."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    other = 8 if kn.FWD_LANES == 16 else 16
    root = Path(__file__).resolve().parents[1]          # the child imports tests.test_render_kernels from here
    np.savez(tmp_path / "cases.npz", *forward_cases())
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    subprocess.run([sys.executable, "-c", _OTHER_WIDTH, str(other), str(tmp_path / "cases.npz"),
                    str(tmp_path / "other.npz")], check=True, env=env, cwd=root, timeout=600)
    ours = raster_fwd_outputs(np.load(tmp_path / "cases.npz"))
    theirs = np.load(tmp_path / "other.npz")
    assert len(theirs.files) == len(ours) == 30
    for k, mine in enumerate(ours):
        assert np.array_equal(mine, theirs[f"arr_{k}"]), (k, other)
    counts = ours[4::5]
    assert all((nc > 0).mean() > 0.5 for nc in counts[:3])      # the scenes: most pixels composited something
    assert all((nc[:, :16] > 0).mean() > 0.2 for nc in counts[3:])   # the edge cases: the first tile column too
