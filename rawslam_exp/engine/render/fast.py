"""Fast CPU rasterizer: fused numba kernels (``_kernels.py``) with a hand-written backward.

Same semantics as ``reference.py``. Forward: projection → depth sort + counting sort into 16×16 tiles →
per-tile compositing that keeps the final transmittance and the number of contributors per pixel.
Backward: 3DGS reverse traversal writing one gradient row per (tile, Gaussian) pair, reduced per
Gaussian afterwards (no atomics), then the projection backward to means, quats, scales and w2c.
CPU tensors only; float32 and float64.
"""
from __future__ import annotations

import math

import numba
import numpy as np
import torch

from . import _kernels as kn
from .reference import FOV_CLAMP

__all__ = ["rasterize_fast", "RasterizeFast"]

_COORDS: dict = {}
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
    """fx, fy, cx, cy, the persp_proj clamp limits (computed with the reference's torch ops), W, H."""
    K = K.detach().to(device="cpu", dtype=dtype)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    tan_fovx, tan_fovy = 0.5 * width / fx, 0.5 * height / fy
    vals = [fx, fy, cx, cy,
            (width - cx) / fx + FOV_CLAMP * tan_fovx, cx / fx + FOV_CLAMP * tan_fovx,
            (height - cy) / fy + FOV_CLAMP * tan_fovy, cy / fy + FOV_CLAMP * tan_fovy,
            torch.tensor(float(width), dtype=dtype), torch.tensor(float(height), dtype=dtype)]
    return torch.stack(vals).numpy()


def _np(t: torch.Tensor, dtype) -> np.ndarray:
    return np.ascontiguousarray(t.detach().numpy().astype(dtype, copy=False))


class RasterizeFast(torch.autograd.Function):
    """autograd wrapper: inputs means, quats, scales, opacities, colors, w2c, background."""

    @staticmethod
    def forward(ctx, means, quats, scales, opacities, colors, w2c, background, K, width, height,
                alpha_threshold):
        tdt = means.dtype
        dt = np.float64 if tdt == torch.float64 else np.float32
        n = means.shape[0]
        cst = kn.make_consts(alpha_threshold, dt)
        cam = _cam_params(K, width, height, tdt)
        m, q, s = _np(means, dt), _np(quats, dt), _np(scales, dt)
        o, c = _np(opacities, dt), _np(colors, dt)
        w = _np(w2c, dt)
        bg = _np(background, dt)
        p2d = np.empty((n, 7), dt)
        rect = np.empty((n, 4), np.int32)
        visible = np.empty(n, np.bool_)
        kn.project_fwd(m, q, s, w, cam, width, height, cst, p2d, rect, visible)
        tw, th = math.ceil(width / kn.TILE), math.ceil(height / kn.TILE)
        # camera z as its IEEE bit pattern: for positive floats the integer order is the float order
        zbits = p2d[:, 5].copy().view(np.uint32 if dt == np.float32 else np.uint64).astype(np.uint64)
        tile_offsets, tile_gids, g_offsets, g_pairs = kn.isect_tiles(
            p2d, rect, visible, zbits, 3 if dt == np.float32 else 6, tw * th, tw)
        coords = _coords(max(width, height), dt)
        color = np.empty((3, height, width), dt)
        depth = np.empty((height, width), dt)
        alpha = np.empty((height, width), dt)
        T = np.empty((height, width), dt)
        nc = np.empty((height, width), np.int32)
        ext = np.empty((n, 2), dt)
        kn.ellipse_extent(p2d, o, visible, cst, ext)
        with numba.parallel_chunksize(_TILE_CHUNK):
            kn.raster_fwd(p2d, ext, o, c, tile_offsets, tile_gids, width, height, cst, coords, bg,
                          color, depth, alpha, T, nc)
        LAST_BUFFER_BYTES["forward"] = sum(a.nbytes for a in (
            p2d, rect, visible, ext, tile_offsets, tile_gids, g_offsets, g_pairs, color, depth, alpha, T, nc))
        LAST_BUFFER_BYTES["backward"] = 0
        ctx.save_for_backward(means, quats, scales, w2c)
        ctx.np_state = (m, q, s, w, o, c, bg, cam, cst, p2d, ext, visible, tile_offsets, tile_gids,
                        g_offsets, g_pairs, coords, T, nc, width, height)
        vis_t = torch.from_numpy(visible)
        ctx.mark_non_differentiable(vis_t)
        return (torch.from_numpy(color), torch.from_numpy(depth)[None], torch.from_numpy(alpha)[None],
                vis_t)

    @staticmethod
    def backward(ctx, g_color, g_depth, g_alpha, _g_vis):
        (m, q, s, w, o, c, bg, cam, cst, p2d, ext, visible, tile_offsets, tile_gids, g_offsets, g_pairs,
         coords, T, nc, width, height) = ctx.np_state
        dt = p2d.dtype
        n = m.shape[0]
        tdt = ctx.saved_tensors[0].dtype
        def img(g, shape):
            if g is None:
                return np.zeros(shape, dt)
            return _np(g.reshape(shape), dt)

        gC = img(g_color, (3, height, width))
        gD = img(g_depth, (height, width))
        gA = img(g_alpha, (height, width))
        n_pairs = tile_gids.shape[0]
        pair_grads = np.empty((n_pairs, 10), dt)          # every row is written (zeros where unused)
        with numba.parallel_chunksize(_TILE_CHUNK):
            kn.raster_bwd(p2d, ext, o, c, tile_offsets, tile_gids, width, height, cst, coords, bg,
                          T, nc, gC, gD, gA, pair_grads)
        g_g = np.empty((n, 10), dt)
        kn.reduce_pairs(pair_grads, g_offsets, g_pairs, g_g)
        g_means = np.empty((n, 3), dt)
        g_quats = np.empty((n, 4), dt)
        g_scales = np.empty((n, 3), dt)
        g_pose = np.empty((n, 12), dt)
        kn.project_bwd(m, q, s, w, cam, visible, cst, g_g, g_means, g_quats, g_scales, g_pose)
        LAST_BUFFER_BYTES["backward"] = sum(a.nbytes for a in (
            gC, gD, gA, pair_grads, g_g, g_means, g_quats, g_scales, g_pose))
        # the two reductions in torch: numpy's float64-accumulating sums were ~1 ms here
        gp = torch.from_numpy(g_pose).sum(0, dtype=torch.float64)
        g_w2c = torch.zeros(4, 4, dtype=tdt)
        g_w2c[:3, :3] = gp[:9].reshape(3, 3)
        g_w2c[:3, 3] = gp[9:]
        g_bg = None
        if ctx.needs_input_grad[6]:
            g_bg = (torch.from_numpy(gC) * torch.from_numpy(T)).sum((1, 2), dtype=torch.float64).to(tdt)
        g_all = torch.from_numpy(g_g)
        return (torch.from_numpy(g_means), torch.from_numpy(g_quats), torch.from_numpy(g_scales),
                g_all[:, 5], g_all[:, 6:9], g_w2c, g_bg, None, None, None, None)


def rasterize_fast(means, quats, scales, opacities, colors, w2c, K, width: int, height: int,
                   alpha_threshold: float, background: torch.Tensor | None = None):
    """Fast CPU render → (color (3,H,W), depth (1,H,W), alpha (1,H,W), visible (N,) bool)."""
    dtype = means.dtype
    if dtype not in (torch.float32, torch.float64):
        raise TypeError(f"rasterize(impl='fast'): float32 or float64 tensors expected, got {dtype}")
    if background is None:
        background = torch.zeros(3, dtype=dtype)
    args = [t.to(dtype) for t in (quats, scales, opacities, colors, w2c, background)]
    return RasterizeFast.apply(means, *args[:5], args[5], K, width, height, alpha_threshold)
