"""Rasterizer: the fast numba kernel against the PyTorch reference (images and every gradient), the pose
gradient against finite differences, the runtime alpha threshold, culling, and CUDA (where present).

Scenes are small so the float64 comparisons stay quick; the numba kernels are cached on disk, so only
the first run of the suite pays their compilation (~20 s per dtype).
"""
import pytest
import torch

from rawslam_exp.bench.raster import make_scene
from rawslam_exp.engine.camera import apply_pose_delta
from rawslam_exp.engine.render import RenderOutput, rasterize

THR8, THR16 = 1 / 255, 1 / 65535
NAMES = ("means", "quats", "scales", "opacities", "colors", "w2c")


def _loss_weights(h, w, dtype, seed=1):
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(shape, generator=g, dtype=torch.float64).to(dtype) for shape in ((3, h, w), (1, h, w), (1, h, w))]


def _render_and_grads(impl, inputs, K, w, h, thr, background=None, seed=1):
    leaves = [t.detach().clone().requires_grad_(True) for t in inputs]
    out = rasterize(*leaves, K, w, h, alpha_threshold=thr, impl=impl, background=background)
    wc, wd, wa = _loss_weights(h, w, out.color.dtype, seed)
    ((out.color * wc).sum() + (out.depth * wd).sum() + (out.alpha * wa).sum()).backward()
    return out, [t.grad for t in leaves]


def _rel(a, b):
    a, b = a.detach(), b.detach()
    return float((a - b).norm() / b.norm().clamp_min(1e-30))


def _dense_scene(dtype):
    """Many overlapping, nearly opaque Gaussians: transmittance reaches the 1e-4 stop and the 0.99 cap."""
    inputs, K = make_scene(400, 40, 30, dtype, seed=5, px_sigma=3.0)[:6], make_scene(400, 40, 30, seed=5)[6]
    op = inputs[3].clone()
    op[::3] = 0.999
    inputs[3] = op
    return inputs, K


CASES = [  # (width, height, n): partial edge tiles, exact multiples of 16, a single partial tile
    (37, 29, 80),
    (64, 48, 300),
    (13, 70, 60),
]


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-5), (torch.float32, 1e-4)])
@pytest.mark.parametrize("thr", [THR8, THR16], ids=["thr255", "thr65535"])
@pytest.mark.parametrize("w,h,n", CASES)
def test_fast_matches_reference(w, h, n, thr, dtype, tol):
    *inputs, K = make_scene(n, w, h, dtype, seed=n)
    bg = torch.tensor([0.2, 0.1, 0.3], dtype=dtype)
    of, gf = _render_and_grads("fast", inputs, K, w, h, thr, bg)
    orf, gr = _render_and_grads("reference", inputs, K, w, h, thr, bg)
    assert torch.equal(of.visible, orf.visible)
    for key in ("color", "depth", "alpha"):
        a, b = getattr(of, key), getattr(orf, key)
        assert a.shape == b.shape and a.dtype == dtype
        assert _rel(a, b) <= tol, key
    for name, a, b in zip(NAMES, gf, gr):
        assert a is not None and b is not None, name
        assert torch.isfinite(a).all(), name
        assert _rel(a, b) <= tol, (name, _rel(a, b))


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-5), (torch.float32, 1e-4)])
@pytest.mark.parametrize("thr", [THR8, THR16], ids=["thr255", "thr65535"])
def test_fast_matches_reference_dense_early_stop(thr, dtype, tol):
    inputs, K = _dense_scene(dtype)
    of, gf = _render_and_grads("fast", inputs, K, 40, 30, thr)
    orf, gr = _render_and_grads("reference", inputs, K, 40, 30, thr)
    # T ≥ 1e-4 always holds (the stop rule); many pixels close to it, with more layers behind, stopped
    assert (orf.alpha > 0.999).sum() > 50 and orf.alpha.max() <= 1 - 1e-4 + 1e-12
    for key in ("color", "depth", "alpha"):
        assert _rel(getattr(of, key), getattr(orf, key)) <= tol, key
    for name, a, b in zip(NAMES, gf, gr):
        assert _rel(a, b) <= tol, (name, _rel(a, b))


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-9), (torch.float32, 1e-5)])
def test_fast_lane_windows_at_tile_edges_match_reference(dtype, tol):
    """Small opaque Gaussians whose footprints start in a tile's last columns and rows: the compositing
    windows (8 lanes, or 16 in the forward on a znver5 target) then reach past the tile row into the next row's
    pixels and the padding, where their masked lanes must change nothing. Compared pixel by pixel (the
    largest difference, not a norm that one wrong pixel would hide in)."""
    w, h, f = 48, 40, 40.0
    K = torch.tensor([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]], dtype=torch.float64)
    # left edges at columns 14, 15 of the first two tiles (and 31 of the second), rows 15 / 31 / 39
    uv = torch.tensor([[15.2, 15.6], [14.7, 3.0], [31.4, 15.3], [30.8, 31.5], [46.9, 39.2], [15.5, 39.4],
                       [8.0, 15.7], [47.3, 15.1], [2.2, 31.8]], dtype=torch.float64)
    z = torch.linspace(1.0, 2.0, len(uv), dtype=torch.float64)
    means = torch.stack([(uv[:, 0] - w / 2) / f * z, (uv[:, 1] - h / 2) / f * z, z], 1)
    quats = torch.tensor([[1.0, 0.0, 0.0, 0.0]] * len(uv), dtype=torch.float64)
    scales = (torch.tensor([[1.2, 0.9, 1.0]] * len(uv), dtype=torch.float64) * z[:, None] / f)
    opac = torch.full((len(uv),), 0.95, dtype=torch.float64)
    colors = torch.rand(len(uv), 3, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    inputs = [t.to(dtype) for t in (means, quats, scales, opac, colors, torch.eye(4, dtype=torch.float64))]
    of, gf = _render_and_grads("fast", inputs, K, w, h, THR8)
    orf, gr = _render_and_grads("reference", inputs, K, w, h, THR8)
    assert (orf.alpha > 0.5).sum() >= len(uv)          # every Gaussian covers pixels
    for key in ("color", "depth", "alpha"):
        a, b = getattr(of, key), getattr(orf, key)
        assert float((a - b).detach().abs().max()) <= tol, key
    for name, a, b in zip(NAMES, gf, gr):
        assert _rel(a, b) <= 10 * tol, (name, _rel(a, b))


@pytest.mark.parametrize("impl", ["fast", "reference"])
def test_pose_gradient_matches_finite_differences(impl):
    dt = torch.float64
    w, h = 40, 30
    *inputs, K = make_scene(150, w, h, dt, seed=11)
    means, quats, scales, opac, colors, w2c = inputs
    wc, wd, wa = _loss_weights(h, w, dt, seed=2)

    def loss(tau):
        out = rasterize(means, quats, scales, opac, colors, apply_pose_delta(w2c, tau), K, w, h,
                        alpha_threshold=THR16, impl=impl)
        return (out.color * wc).sum() + (out.depth * wd).sum() + (out.alpha * wa).sum()

    tau = torch.zeros(6, dtype=dt, requires_grad=True)
    loss(tau).backward()
    step = 1e-8      # larger steps can push a (pixel, Gaussian) pair across the alpha-threshold jump
    fd = torch.zeros(6, dtype=dt)
    with torch.no_grad():
        for k in range(6):
            e = torch.zeros(6, dtype=dt)
            e[k] = step
            fd[k] = (loss(e) - loss(-e)) / (2 * step)
    assert _rel(tau.grad, fd) < 1e-5, (tau.grad, fd)


def _faint_scene(dtype=torch.float64):
    """A background scene plus one faint Gaussian in front (peak alpha ≈ 1e-3)."""
    w, h = 32, 24
    *inputs, K = make_scene(60, w, h, dtype, seed=4)
    means, quats, scales, opac, colors, w2c = inputs
    c2w = torch.linalg.inv(w2c)
    faint_c = torch.tensor([(16 - K[0, 2]) / K[0, 0] * 0.5, (12 - K[1, 2]) / K[1, 1] * 0.5, 0.5], dtype=dtype)
    faint_w = c2w[:3, :3] @ faint_c + c2w[:3, 3]
    cat = lambda a, b: torch.cat([a, b[None].to(dtype)])
    faint = [cat(means, faint_w), cat(quats, torch.tensor([1.0, 0, 0, 0])), cat(scales, torch.full((3,), 0.01)),
             cat(opac, torch.tensor(1e-3)), cat(colors, torch.tensor([5.0, 5.0, 5.0])), w2c]
    return inputs, faint, K, w, h


@pytest.mark.parametrize("impl", ["fast", "reference"])
def test_faint_gaussian_counts_at_16_bit_threshold_only(impl):
    base, faint, K, w, h = _faint_scene()
    for thr, should_change in ((THR8, False), (THR16, True)):
        ob, _ = _render_and_grads(impl, base, K, w, h, thr)
        of, gf = _render_and_grads(impl, faint, K, w, h, thr)
        changed = not torch.equal(ob.color, of.color)
        assert changed == should_change, thr
        g_faint = torch.cat([g[-1].reshape(-1) for g in gf[:5]])
        assert bool((g_faint != 0).any()) == should_change, thr


def test_visible_mask_and_culling():
    dt = torch.float64
    *inputs, K = make_scene(50, 32, 24, dt, seed=9)
    means = inputs[0].clone()
    w2c = inputs[5]
    c2w = torch.linalg.inv(w2c)
    means[0] = c2w[:3, :3] @ torch.tensor([0.0, 0.0, -1.0], dtype=dt) + c2w[:3, 3]     # behind the camera
    means[1] = c2w[:3, :3] @ torch.tensor([0.0, 0.0, 0.005], dtype=dt) + c2w[:3, 3]    # before the near plane
    means[2] = c2w[:3, :3] @ torch.tensor([50.0, 0.0, 1.0], dtype=dt) + c2w[:3, 3]     # far off-screen
    inputs[0] = means
    for impl in ("fast", "reference"):
        out = rasterize(*inputs, K, 32, 24, alpha_threshold=THR8, impl=impl)
        assert isinstance(out, RenderOutput)
        assert out.visible.dtype == torch.bool and out.visible.shape == (50,)
        assert not out.visible[:3].any()
        assert out.n_rendered == int(out.visible.sum()) > 30


def test_empty_view_gives_background_and_unnormalised_quats_are_normalised():
    dt = torch.float32
    *inputs, K = make_scene(40, 24, 20, dt, seed=3)
    bg = torch.tensor([0.5, 0.25, 1.0])
    far = inputs.copy()
    far[0] = inputs[0] + 1000.0
    for impl in ("fast", "reference"):
        out = rasterize(*far, K, 24, 20, alpha_threshold=THR8, impl=impl, background=bg)
        assert torch.equal(out.color, bg[:, None, None].expand(3, 20, 24))
        assert out.alpha.abs().max() == 0 and out.depth.abs().max() == 0
        q = inputs[1]
        a = rasterize(*inputs, K, 24, 20, alpha_threshold=THR8, impl=impl)
        scaled = inputs.copy()
        scaled[1] = q * 3.7
        b = rasterize(*scaled, K, 24, 20, alpha_threshold=THR8, impl=impl)
        assert torch.allclose(a.color, b.color, atol=1e-5)


def test_interface_errors():
    *inputs, K = make_scene(10, 16, 16)
    with pytest.raises(TypeError):
        rasterize(*inputs, K, 16, 16)                       # alpha_threshold is required
    with pytest.raises(ValueError, match="impl"):
        rasterize(*inputs, K, 16, 16, alpha_threshold=THR8, impl="cuda_magic")
    with pytest.raises(ValueError, match="quats"):
        rasterize(inputs[0], inputs[1][:, :3], *inputs[2:], K, 16, 16, alpha_threshold=THR8)


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_reference_on_cuda_matches_fast_on_cpu():
    w, h, n = 37, 29, 120
    *inputs, K = make_scene(n, w, h, torch.float64, seed=2)
    of, gf = _render_and_grads("fast", inputs, K, w, h, THR16)
    cuda_inputs = [t.cuda() for t in inputs]
    oc, gc = _render_and_grads("reference", cuda_inputs, K.cuda(), w, h, THR16)
    # impl="fast" on CUDA tensors falls back to the reference (and warns once)
    ofb = rasterize(*cuda_inputs, K.cuda(), w, h, alpha_threshold=THR16, impl="fast")
    assert ofb.color.device.type == "cuda"
    for key in ("color", "depth", "alpha"):
        assert _rel(getattr(oc, key).cpu(), getattr(of, key)) <= 1e-5
    for name, a, b in zip(NAMES, gc, gf):
        assert _rel(a.cpu(), b) <= 1e-5, name


def test_radix_argsort_is_a_stable_sort_of_float_bit_patterns():
    import numpy as np

    from rawslam_exp.engine.render._kernels import radix_argsort

    rng = np.random.default_rng(0)
    for dt, ut, passes in ((np.float32, np.uint32, 3), (np.float64, np.uint64, 6)):
        z = rng.uniform(0.01, 50.0, 3000).astype(dt)
        z[::7] = z[3]                                    # ties must keep index order
        got = radix_argsort(z.view(ut).astype(np.uint64), passes)
        assert (got == np.argsort(z, kind="stable")).all()


def test_background_gradient_matches_reference():
    dt = torch.float64
    *inputs, K = make_scene(80, 37, 29, dt, seed=8)
    grads = {}
    for impl in ("fast", "reference"):
        bg = torch.tensor([0.2, 0.5, 0.9], dtype=dt, requires_grad=True)
        out = rasterize(*inputs, K, 37, 29, alpha_threshold=THR16, impl=impl, background=bg)
        (out.color * _loss_weights(29, 37, dt)[0]).sum().backward()
        grads[impl] = bg.grad
    assert _rel(grads["fast"], grads["reference"]) < 1e-10


@pytest.mark.parametrize("impl", ["fast", "reference"])
def test_empty_map(impl):
    *inputs, K = make_scene(5, 20, 12)
    empty = [t[:0].clone().requires_grad_(True) for t in inputs[:5]] + [inputs[5].clone().requires_grad_(True)]
    out = rasterize(*empty, K, 20, 12, alpha_threshold=THR8, impl=impl)
    assert out.color.shape == (3, 12, 20) and out.alpha.abs().max() == 0 and out.n_rendered == 0
    (out.color.sum() + out.depth.sum()).backward()
    assert empty[0].grad is None or empty[0].grad.shape == (0, 3)
