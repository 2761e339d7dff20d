"""Fast CPU rasterizer: fused numba kernels (``_kernels.py``) with a hand-written backward.

Same semantics as ``reference.py``. Forward: projection → depth sort + counting sort into 16×16 tiles →
per-tile compositing that keeps the final transmittance and the number of contributors per pixel.
Backward: 3DGS reverse traversal writing one gradient row per (tile, Gaussian) pair, reduced per
Gaussian afterwards (no atomics), then the projection backward to means, quats, scales and w2c; with a
frozen map (tracking) pose-only variants of the backward kernels, the per-Gaussian reduction and the
pose sum folded into the projection backward. ``warm_up()`` compiles every kernel
signature before a timed loop. CPU tensors only; float32 and float64.
"""
from __future__ import annotations

import math
import time

import numba
import numpy as np
import torch

from . import _kernels as kn
from . import profile as render_profile
from .reference import FOV_CLAMP

__all__ = ["rasterize_fast", "RasterizeFast", "FrozenMapRenderer", "forward_arrays", "backward_arrays", "warm_up"]

_COORDS: dict = {}
_CAMS: dict = {}
_CONSTS: dict = {}
# Tiles differ a lot in cost (depth complexity); handing them to the threads a few at a time instead of
# in one static block per thread balances the load, also when another process takes a core for a while.
_TILE_CHUNK = 4
#: bytes of the numpy buffers the last call allocated ("forward", "backward"): the benchmark reports them
#: beside the RSS high-water rise, which cannot see buffers that reuse memory freed by a previous call
LAST_BUFFER_BYTES = {"forward": 0, "backward": 0}


def _coords(n: int, dtype) -> np.ndarray:
    """Pixel coordinates 0..n-1 in the data dtype (kept so the kernels never mix int and float)."""
    key = (n, np.dtype(dtype).str)
    if key not in _COORDS:
        _COORDS[key] = np.arange(n, dtype=dtype)
    return _COORDS[key]


def _cam_params(K: torch.Tensor, width: int, height: int, dtype: torch.dtype) -> np.ndarray:
    """fx, fy, cx, cy, the persp_proj clamp limits (computed with the reference's torch ops), W, H.

    Cached per (K, size, dtype): the dozen small torch ops cost more than a render's projection here."""
    Kc = K.detach().to(device="cpu", dtype=dtype)
    key = (Kc.numpy().tobytes(), width, height, dtype)
    cam = _CAMS.get(key)
    if cam is not None:
        return cam
    fx, fy, cx, cy = Kc[0, 0], Kc[1, 1], Kc[0, 2], Kc[1, 2]
    tan_fovx, tan_fovy = 0.5 * width / fx, 0.5 * height / fy
    vals = [fx, fy, cx, cy,
            (width - cx) / fx + FOV_CLAMP * tan_fovx, cx / fx + FOV_CLAMP * tan_fovx,
            (height - cy) / fy + FOV_CLAMP * tan_fovy, cy / fy + FOV_CLAMP * tan_fovy,
            torch.tensor(float(width), dtype=dtype), torch.tensor(float(height), dtype=dtype)]
    cam = torch.stack(vals).numpy()
    cam.flags.writeable = False
    if len(_CAMS) > 64:
        _CAMS.clear()
    _CAMS[key] = cam
    return cam


def _consts(alpha_threshold: float, dt) -> np.ndarray:
    key = (alpha_threshold, np.dtype(dt).str)
    cst = _CONSTS.get(key)
    if cst is None:
        cst = _CONSTS[key] = kn.make_consts(alpha_threshold, dt)
        cst.flags.writeable = False
    return cst


def _run(prof, kernel, *args, backward: bool = False):
    """``kernel(*args)``, timed into the active profile (``bench slam --profile``) under the kernel's name."""
    if prof is None:
        return kernel(*args)
    t0 = time.perf_counter()
    out = kernel(*args)
    prof.add_kernel(kernel.__name__, time.perf_counter() - t0, backward=backward)
    return out


def _np(t: torch.Tensor, dtype) -> np.ndarray:
    return np.ascontiguousarray(t.detach().numpy().astype(dtype, copy=False))


class RasterState:
    """What a forward leaves for its backward: the numpy inputs, the projection and tile lists, the final
    transmittance and contributor counts (:func:`forward_arrays` → :func:`backward_arrays`)."""

    __slots__ = ("m", "q", "s", "w", "o", "c", "bg", "cam", "cst", "p2d", "ext", "visible", "tile_offsets",
                 "tile_gids", "g_offsets", "g_pairs", "coords", "T", "nc", "width", "height")

    def __init__(self, **kw):
        for k, v in kw.items():
            setattr(self, k, v)


def forward_arrays(m, q, s, o, c, w, bg, cam, cst, width: int, height: int):
    """The forward on numpy arrays of the data dtype: → (color (3, H, W), depth (1, H, W), alpha (1, H, W),
    visible (N,), :class:`RasterState`). What :class:`RasterizeFast` runs; the MonoGS tracking step calls it
    directly (``backbones.base.FusedTrackingStep``)."""
    dt = m.dtype.type
    n = m.shape[0]
    p2d = np.empty((n, 7), dt)
    rect = np.empty((n, 4), np.int32)
    visible = np.empty(n, np.bool_)
    ext = np.empty((n, 2), dt)
    prof = render_profile.active()
    _run(prof, kn.project_fwd, m, q, s, o, w, cam, width, height, cst, p2d, rect, visible, ext)
    tw, th = math.ceil(width / kn.TILE), math.ceil(height / kn.TILE)
    # camera z as its IEEE bit pattern: for positive floats the integer order is the float order
    zbits = p2d[:, 5].copy().view(np.uint32 if dt == np.float32 else np.uint64).astype(np.uint64)
    tile_offsets, tile_gids, g_offsets, g_pairs = _run(
        prof, kn.isect_tiles, p2d, rect, visible, zbits, 3 if dt == np.float32 else 6, tw * th, tw)
    coords = _coords(max(width, height), dt)
    color = np.empty((3, height, width), dt)
    depth = np.empty((1, height, width), dt)
    alpha = np.empty((1, height, width), dt)
    T = np.empty((height, width), dt)
    nc = np.empty((height, width), np.int32)
    with numba.parallel_chunksize(_TILE_CHUNK):
        _run(prof, kn.raster_fwd, p2d, ext, o, c, tile_offsets, tile_gids, width, height, cst, coords, bg,
             color, depth[0], alpha[0], T, nc)
    LAST_BUFFER_BYTES["forward"] = sum(a.nbytes for a in (
        p2d, rect, visible, ext, tile_offsets, tile_gids, g_offsets, g_pairs, color, depth, alpha, T, nc))
    LAST_BUFFER_BYTES["backward"] = 0
    state = RasterState(m=m, q=q, s=s, w=w, o=o, c=c, bg=bg, cam=cam, cst=cst, p2d=p2d, ext=ext, visible=visible,
                        tile_offsets=tile_offsets, tile_gids=tile_gids, g_offsets=g_offsets, g_pairs=g_pairs,
                        coords=coords, T=T, nc=nc, width=width, height=height)
    return color, depth, alpha, visible, state


def backward_arrays(st: RasterState, gC: np.ndarray, gD: np.ndarray, gA: np.ndarray, full: bool):
    """The backward of :func:`forward_arrays` from the image gradients (contiguous (3, H, W), (H, W), (H, W) in
    the data dtype): → (g_w2c (4, 4) float64 NumPy, the per-Gaussian (N, 10) rows and means / quats / scales
    gradients, the last four None unless ``full``). Pose-only (``full`` false): the tracking kernels."""
    dt = st.p2d.dtype
    n = st.m.shape[0]
    prof = render_profile.active()
    n_pairs = st.tile_gids.shape[0]
    pair_grads = np.empty((n_pairs, 10), dt)   # every row written (zeros where unused; pose-only: 0–4, 9)
    with numba.parallel_chunksize(_TILE_CHUNK):
        _run(prof, kn.raster_bwd if full else kn.raster_bwd_pose,
             st.p2d, st.ext, st.o, st.c, st.tile_offsets, st.tile_gids, st.width, st.height, st.cst, st.coords,
             st.bg, st.T, st.nc, gC, gD, gA, pair_grads, backward=True)
    g_g = np.empty((n, 10), dt)
    g_pose = np.empty((n, 12), dt)
    pose_sums = np.empty((kn.pose_chunks(n), 12), np.float64)
    if full:
        _run(prof, kn.reduce_pairs, pair_grads, st.g_offsets, st.g_pairs, g_g, backward=True)
        g_means = np.empty((n, 3), dt)
        g_quats = np.empty((n, 4), dt)
        g_scales = np.empty((n, 3), dt)
        _run(prof, kn.project_bwd, st.m, st.q, st.s, st.w, st.cam, st.visible, st.cst, g_g, g_means, g_quats,
             g_scales, g_pose, pose_sums, backward=True)
        bufs = (g_means, g_quats, g_scales)
    else:
        _run(prof, kn.project_bwd_pose, st.m, st.q, st.s, st.w, st.cam, st.visible, st.cst, pair_grads,
             st.g_offsets, st.g_pairs, g_g, g_pose, pose_sums, backward=True)
        bufs = (None, None, None)
    LAST_BUFFER_BYTES["backward"] = sum(a.nbytes for a in (gC, gD, gA, pair_grads, g_g, g_pose, pose_sums,
                                                            *(b for b in bufs if b is not None)))
    gp = pose_sums.sum(0)            # the chunks' float64 sums (64 rows at most)
    g_w2c = np.zeros((4, 4))
    g_w2c[:3, :3] = gp[:9].reshape(3, 3)
    g_w2c[:3, 3] = gp[9:]
    return g_w2c, (g_g if full else None), *bufs


def numpy_inputs(means, quats, scales, opacities, colors, dtype):
    """The map tensors as contiguous numpy arrays of ``dtype`` (views where they already are)."""
    return tuple(_np(t, dtype) for t in (means, quats, scales, opacities, colors))


class FrozenMapRenderer:
    """Renders of one frozen map (tracking: only the pose changes) and their pose-only backward, on numpy arrays
    without autograd: the map, camera and constants converted once, then :meth:`forward` per pose and
    :meth:`backward_w2c` for the last forward. The same kernels and arithmetic as :class:`RasterizeFast`'s
    forward and its pose-only backward (the gradient of ``w2c``), so the values are its values bit for bit
    (``tests/test_fused_tracking.py``). Counted in ``bench slam --profile`` as tracking renders."""

    def __init__(self, means, quats, scales, opacities, colors, K, width: int, height: int, alpha_threshold: float):
        self.dtype = means.dtype
        if self.dtype not in (torch.float32, torch.float64):
            raise TypeError(f"FrozenMapRenderer: float32 or float64 tensors expected, got {self.dtype}")
        dt = np.float64 if self.dtype == torch.float64 else np.float32
        self._dt = dt
        self.arrays = numpy_inputs(means, quats, scales, opacities, colors, dt)
        self.cam = _cam_params(K, width, height, self.dtype)
        self.cst = _consts(alpha_threshold, dt)
        self.bg = np.zeros(3, dt)
        self.width, self.height = int(width), int(height)
        self.state: RasterState | None = None

    def forward(self, w2c: torch.Tensor):
        """→ (color (3, H, W), depth (1, H, W), alpha (1, H, W), visible (N,)) as numpy arrays."""
        prof = render_profile.active()
        t0 = prof.render_start("tracking") if prof is not None else 0.0
        color, depth, alpha, visible, self.state = forward_arrays(
            *self.arrays, _np(w2c, self._dt), self.bg, self.cam, self.cst, self.width, self.height)
        if prof is not None:
            prof.render_end("tracking", t0)
        return color, depth, alpha, visible

    def backward_w2c(self, g_color: np.ndarray, g_depth: np.ndarray, g_alpha: np.ndarray) -> torch.Tensor:
        """The gradient of the last forward's ``w2c`` (4, 4) in the data dtype, from the image gradients."""
        h, w = self.height, self.width
        gw = backward_arrays(self.state, np.ascontiguousarray(g_color.reshape(3, h, w)),
                             np.ascontiguousarray(g_depth.reshape(h, w)), np.ascontiguousarray(g_alpha.reshape(h, w)),
                             full=False)[0]
        return torch.from_numpy(gw.astype(self._dt))    # NumPy's cast: torch's .to rounds the same


class RasterizeFast(torch.autograd.Function):
    """autograd wrapper: inputs means, quats, scales, opacities, colors, w2c, background.

    When none of the map tensors (means … colors) needs a gradient (tracking: the map is frozen), the
    backward takes the pose-only kernels: the same per-pair u, v, conic and z gradients, but no opacity,
    colour, means, quats or scales gradients are formed.
    """

    @staticmethod
    def forward(ctx, means, quats, scales, opacities, colors, w2c, background, K, width, height,
                alpha_threshold):
        tdt = means.dtype
        dt = np.float64 if tdt == torch.float64 else np.float32
        m, q, s, o, c = numpy_inputs(means, quats, scales, opacities, colors, dt)
        color, depth, alpha, visible, state = forward_arrays(
            m, q, s, o, c, _np(w2c, dt), _np(background, dt), _cam_params(K, width, height, tdt),
            _consts(alpha_threshold, dt), width, height)
        # saved so that autograd's version check catches an in-place change of the tensors the numpy
        # views below share memory with, before the backward would use stale data
        ctx.save_for_backward(means, quats, scales, w2c)
        ctx.state, ctx.tdt = state, tdt
        vis_t = torch.from_numpy(visible)
        ctx.mark_non_differentiable(vis_t)
        return torch.from_numpy(color), torch.from_numpy(depth), torch.from_numpy(alpha), vis_t

    @staticmethod
    def backward(ctx, g_color, g_depth, g_alpha, _g_vis):
        prof = render_profile.active()
        t0 = time.perf_counter() if prof is not None else 0.0
        st, tdt = ctx.state, ctx.tdt
        ctx.saved_tensors                          # the version check (raises if modified in place)
        dt = st.p2d.dtype
        height, width = st.height, st.width
        full = any(ctx.needs_input_grad[:5])

        def img(g, shape):
            if g is None:
                return np.zeros(shape, dt)
            return _np(g.reshape(shape), dt)

        gC = img(g_color, (3, height, width))
        gD = img(g_depth, (height, width))
        gA = img(g_alpha, (height, width))
        gw, g_g, g_means, g_quats, g_scales = backward_arrays(st, gC, gD, gA, full)
        g_w2c = torch.from_numpy(gw).to(tdt)
        g_bg = None
        if ctx.needs_input_grad[6]:
            g_bg = (torch.from_numpy(gC) * torch.from_numpy(st.T)).sum((1, 2), dtype=torch.float64).to(tdt)
        if full:
            g_all = torch.from_numpy(g_g)
            grads = (torch.from_numpy(g_means), torch.from_numpy(g_quats), torch.from_numpy(g_scales),
                     g_all[:, 5], g_all[:, 6:9])
        else:
            grads = (None,) * 5
        if prof is not None:
            prof.add_raster_backward(time.perf_counter() - t0)
        return (*grads, g_w2c, g_bg, None, None, None, None)


def rasterize_fast(means, quats, scales, opacities, colors, w2c, K, width: int, height: int,
                   alpha_threshold: float, background: torch.Tensor | None = None):
    """Fast CPU render → (color (3,H,W), depth (1,H,W), alpha (1,H,W), visible (N,) bool)."""
    dtype = means.dtype
    if dtype not in (torch.float32, torch.float64):
        raise TypeError(f"rasterize(impl='fast'): float32 or float64 tensors expected, got {dtype}")
    if background is None:
        background = torch.zeros(3, dtype=dtype)
    args = [t if t.dtype == dtype else t.to(dtype) for t in (quats, scales, opacities, colors, w2c, background)]
    return RasterizeFast.apply(means, *args[:5], args[5], K, width, height, alpha_threshold)


def _warm_up_scene(dtype: torch.dtype):
    """A few Gaussians in front of an identity camera, some overlapping, on a 40×24 image (3×2 tiles,
    partial edge tiles), so every branch of every kernel is compiled."""
    g = torch.Generator().manual_seed(0)
    n = 24
    z = 1.0 + torch.rand(n, generator=g, dtype=torch.float64)
    means = torch.stack([(torch.rand(n, generator=g, dtype=torch.float64) - 0.5) * z,
                         (torch.rand(n, generator=g, dtype=torch.float64) - 0.5) * z * 0.6, z], 1)
    quats = torch.randn(n, 4, generator=g, dtype=torch.float64)
    scales = torch.full((n, 3), 0.05, dtype=torch.float64)
    opac = torch.full((n,), 0.7, dtype=torch.float64)
    colors = torch.rand(n, 3, generator=g, dtype=torch.float64)
    w2c = torch.eye(4, dtype=torch.float64)
    K = torch.tensor([[32.0, 0, 20.0], [0, 32.0, 12.0], [0, 0, 1]], dtype=torch.float64)
    return [t.to(dtype) for t in (means, quats, scales, opac, colors, w2c)], K


#: what :func:`warm_up` can cover: the forward alone, the full backward (mapping), the pose-only one (tracking)
WARM_UP_PATHS = ("forward", "mapping", "tracking")


def warm_up(dtypes=("float32",), paths=WARM_UP_PATHS) -> None:
    """Compile (or load from numba's cache) every kernel signature a render uses, for each dtype in
    ``dtypes`` and each of ``paths`` (:data:`WARM_UP_PATHS`): the forward, the full backward (mapping) and the
    pose-only backward (tracking); each backward path runs its forward first.

    The alpha threshold and the image size are data, not part of a signature, so one tiny render per
    path covers every run of that dtype. Called before any timed loop (``runner.warm_up_kernels``, the
    benchmarks), so FPS figures exclude JIT. ``paths`` lets ``runner.prepare_kernel_cache`` compile the two
    backwards in two processes at once.
    """
    unknown = set(paths) - set(WARM_UP_PATHS)
    if unknown:
        raise ValueError(f"warm_up: unknown paths {sorted(unknown)}; choose from {WARM_UP_PATHS}")
    for name in dtypes:
        dtype = {"float32": torch.float32, "float64": torch.float64}[str(name).replace("torch.", "")]
        inputs, K = _warm_up_scene(dtype)
        with torch.no_grad():
            rasterize_fast(*inputs, K, 40, 24, 1 / 255)
        kn.pose_chunks(inputs[0].shape[0])  # the one jitted helper both backwards call: ready with the forward
        for pose_only, path in ((False, "mapping"), (True, "tracking")):
            if path not in paths:
                continue
            leaves = [t.clone().requires_grad_(not pose_only or i == 5) for i, t in enumerate(inputs)]
            bg = torch.zeros(3, dtype=dtype, requires_grad=True)
            color, depth, alpha, _ = rasterize_fast(*leaves, K, 40, 24, 1 / 65535, bg)
            (color.sum() + depth.sum() + alpha.sum()).backward()
