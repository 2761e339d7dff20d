"""Readable pure-PyTorch Gaussian rasterizer: the ground truth for the fast kernel's tests.

Pipeline (named like gsplat's steps): ``quat_scale_to_covar`` → ``world_to_cam`` → ``persp_proj`` →
``covar_to_conic_and_radius`` → ``isect_tiles`` → ``rasterize_to_pixels``. Autograd provides the backward.
Runs on any device (CPU or CUDA); one Python iteration per 16×16 tile, vectorised over (pixel, Gaussian).

Conventions shared with ``fast.py`` (3DGS / gsplat):
- pixel ``(x, y)`` is sampled at the point ``(x, y)`` (integer coordinates, no +0.5), and the projected mean is
  ``u = fx·x/z + cx``, ``v = fy·y/z + cy``;
- 2D covariance ``J Σ_cam Jᵀ + 0.3·I`` with the perspective Jacobian evaluated at x/z, y/z clamped to 1.3× the
  field-of-view limits (gsplat ``persp_proj``); Gaussians with camera z ≤ 0.01 are culled;
- radius ``ceil(3·sqrt(λ_max))`` with ``λ_max = m + sqrt(max(0.01, m² − det))``; a Gaussian is visible when its
  radius is positive and its ``±radius`` box overlaps the image; tile rectangle (3DGS ``getRect``)
  ``[floor((u − r)/16), floor((u + r + 15)/16))`` clamped to the tile grid;
- per-tile front-to-back order = stable sort by camera z (ties by index);
- ``alpha = min(0.99, o·exp(−½ dᵀ Σ⁻¹ d))``, a (pixel, Gaussian) pair is skipped when ``alpha < alpha_threshold``;
  compositing stops, before adding the Gaussian, when ``T·(1 − alpha) < 1e-4``;
- outputs ``color = Σ w_i c_i + T_N·background``, ``depth = Σ w_i z_i`` (un-normalised), ``alpha = 1 − T_N``.
"""
from __future__ import annotations

import math

import torch

TILE = 16
EPS2D = 0.3           # dilation of the 2D covariance diagonal (pixels²)
NEAR = 0.01           # near plane on camera z
ALPHA_MAX = 0.99
T_STOP = 1e-4         # transmittance below which compositing stops
FOV_CLAMP = 0.3       # Jacobian evaluated within (1 + 0.3)× the field of view


def quat_to_rotmat(quats: torch.Tensor) -> torch.Tensor:
    """(N, 4) wxyz quaternions (any norm) → (N, 3, 3) rotations; normalised differentiably."""
    q = quats / quats.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(-1, 3, 3)


def quat_scale_to_covar(quats: torch.Tensor, scales: torch.Tensor) -> torch.Tensor:
    """3D covariance ``Σ = R S Sᵀ Rᵀ`` with ``S = diag(scales)``: (N, 3, 3)."""
    M = quat_to_rotmat(quats) * scales[:, None, :]
    return M @ M.transpose(-1, -2)


def world_to_cam(means: torch.Tensor, covars: torch.Tensor, w2c: torch.Tensor):
    """Means and covariances into the camera frame: ``p_c = R p + t``, ``Σ_c = R Σ Rᵀ``."""
    R, t = w2c[:3, :3], w2c[:3, 3]
    return means @ R.T + t, R @ covars @ R.T


def persp_proj(means_c: torch.Tensor, covars_c: torch.Tensor, K: torch.Tensor, width: int, height: int):
    """EWA perspective projection (gsplat ``persp_proj``) → means2d (N, 2), undilated cov2d (N, 2, 2).

    Culled Gaussians (z ≤ NEAR) are evaluated at z = 1 so that nothing non-finite enters autograd.
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    x, y, z = means_c.unbind(-1)
    z = torch.where(z > NEAR, z, torch.ones_like(z))
    tan_fovx, tan_fovy = 0.5 * width / fx, 0.5 * height / fy
    lim_x_pos = (width - cx) / fx + FOV_CLAMP * tan_fovx
    lim_x_neg = cx / fx + FOV_CLAMP * tan_fovx
    lim_y_pos = (height - cy) / fy + FOV_CLAMP * tan_fovy
    lim_y_neg = cy / fy + FOV_CLAMP * tan_fovy
    rz = 1.0 / z
    rz2 = rz * rz
    tx = z * torch.clamp(x * rz, min=-lim_x_neg, max=lim_x_pos)
    ty = z * torch.clamp(y * rz, min=-lim_y_neg, max=lim_y_pos)
    zero = torch.zeros_like(z)
    J = torch.stack([fx * rz, zero, -fx * tx * rz2,
                     zero, fy * rz, -fy * ty * rz2], dim=-1).reshape(-1, 2, 3)
    cov2d = J @ covars_c @ J.transpose(-1, -2)
    means2d = torch.stack([fx * x * rz + cx, fy * y * rz + cy], dim=-1)
    return means2d, cov2d


def covar_to_conic_and_radius(cov2d: torch.Tensor, eps2d: float = EPS2D):
    """Dilate by ``eps2d``, invert → conic (N, 3) = (a, b, c) of Σ⁻¹, det (N,), radius (N,) (no gradient)."""
    A = cov2d[:, 0, 0] + eps2d
    B = cov2d[:, 0, 1]
    C = cov2d[:, 1, 1] + eps2d
    det = A * C - B * B
    det_safe = torch.where(det > 0, det, torch.ones_like(det))
    conic = torch.stack([C / det_safe, -B / det_safe, A / det_safe], dim=-1)
    with torch.no_grad():
        m = 0.5 * (A + C)
        v1 = m + torch.sqrt(torch.clamp(m * m - det, min=0.01))
        radius = torch.ceil(3.0 * torch.sqrt(v1))
        radius = torch.where(det > 0, radius, torch.zeros_like(radius))
    return conic, det, radius


def visibility(means_c, means2d, radius, width, height):
    """Visible = in front of the near plane, positive radius, ±radius box overlapping the image."""
    with torch.no_grad():
        u, v = means2d[:, 0], means2d[:, 1]
        return ((means_c[:, 2] > NEAR) & (radius > 0) & (u + radius > 0) & (u - radius < width)
                & (v + radius > 0) & (v - radius < height))


def isect_tiles(means2d, radius, depths, visible, width: int, height: int, tile: int = TILE):
    """Tile/Gaussian intersections → list (one per tile, row-major) of Gaussian ids sorted front to back."""
    tw, th = math.ceil(width / tile), math.ceil(height / tile)
    with torch.no_grad():
        ids = torch.nonzero(visible).flatten()
        ids = ids[torch.argsort(depths[ids], stable=True)]
        u, v, r = means2d[ids, 0], means2d[ids, 1], radius[ids]
        x0 = torch.clamp(torch.floor((u - r) / tile), 0, tw)
        x1 = torch.clamp(torch.floor((u + r + tile - 1) / tile), 0, tw)
        y0 = torch.clamp(torch.floor((v - r) / tile), 0, th)
        y1 = torch.clamp(torch.floor((v + r + tile - 1) / tile), 0, th)
        out = []
        for ty in range(th):
            in_row = (y0 <= ty) & (ty < y1)
            for tx in range(tw):
                out.append(ids[in_row & (x0 <= tx) & (tx < x1)])
    return out


def rasterize_to_pixels(means2d, conics, colors, opacities, depths, tile_ids, width: int, height: int,
                        alpha_threshold: float, background: torch.Tensor | None = None):
    """Composite front to back per tile → color (3, H, W), depth (1, H, W), alpha (1, H, W)."""
    dev, dt = means2d.device, means2d.dtype
    tile = TILE
    tw = math.ceil(width / tile)
    feats = torch.cat([colors, depths[:, None]], dim=1)          # colour and depth composite together
    pieces, pix_index, trans = [], [], []
    for t, ids in enumerate(tile_ids):
        ty, tx = divmod(t, tw)
        xs = torch.arange(tx * tile, min((tx + 1) * tile, width), device=dev)
        ys = torch.arange(ty * tile, min((ty + 1) * tile, height), device=dev)
        py, px = torch.meshgrid(ys, xs, indexing="ij")
        px, py = px.reshape(-1), py.reshape(-1)
        pix_index.append(py * width + px)
        if ids.numel() == 0:
            pieces.append(torch.zeros(px.numel(), 4, dtype=dt, device=dev))
            trans.append(torch.ones(px.numel(), dtype=dt, device=dev))
            continue
        dx = means2d[ids, 0][None, :] - px.to(dt)[:, None]        # (P, G): mean minus pixel (3DGS)
        dy = means2d[ids, 1][None, :] - py.to(dt)[:, None]
        a, b, c = conics[ids, 0], conics[ids, 1], conics[ids, 2]
        power = -0.5 * (a * dx * dx + c * dy * dy) - b * dx * dy
        alpha = torch.clamp(opacities[ids][None, :] * torch.exp(power), max=ALPHA_MAX)
        with torch.no_grad():
            ok = (power <= 0) & (alpha >= alpha_threshold)
            # the stop test T·(1−α) < 1e-4 on the running product; it is monotone, so `keep` is a prefix
            keep = ok & (torch.cumprod(torch.where(ok, 1 - alpha, torch.ones_like(alpha)), dim=1) >= T_STOP)
        alpha = torch.where(keep, alpha, torch.zeros_like(alpha))
        t_incl = torch.cumprod(1 - alpha, dim=1)
        t_excl = torch.cat([torch.ones_like(t_incl[:, :1]), t_incl[:, :-1]], dim=1)
        pieces.append((alpha * t_excl) @ feats[ids])
        trans.append(t_incl[:, -1])
    pix_index = torch.cat(pix_index)
    acc = torch.zeros(width * height, 4, dtype=dt, device=dev).index_copy(0, pix_index, torch.cat(pieces))
    t_final = torch.ones(width * height, dtype=dt, device=dev).index_copy(0, pix_index, torch.cat(trans))
    color = acc[:, :3]
    if background is not None:
        color = color + t_final[:, None] * background.to(dt)[None, :]
    color = color.T.reshape(3, height, width)
    depth = acc[:, 3].reshape(1, height, width)
    alpha_img = (1 - t_final).reshape(1, height, width)
    return color, depth, alpha_img


def project_gaussians(means, quats, scales, w2c, K, width: int, height: int):
    """Steps 1–4 → means2d, conics, camera depths, radius, visible mask."""
    covars = quat_scale_to_covar(quats, scales)
    means_c, covars_c = world_to_cam(means, covars, w2c)
    means2d, cov2d = persp_proj(means_c, covars_c, K, width, height)
    conics, _, radius = covar_to_conic_and_radius(cov2d)
    visible = visibility(means_c, means2d, radius, width, height)
    return means2d, conics, means_c[:, 2], radius, visible


def rasterize_reference(means, quats, scales, opacities, colors, w2c, K, width: int, height: int,
                        alpha_threshold: float, background: torch.Tensor | None = None):
    """Full reference render → (color (3,H,W), depth (1,H,W), alpha (1,H,W), visible (N,) bool)."""
    K = K.to(device=means.device, dtype=means.dtype)
    w2c = w2c.to(means.dtype)
    means2d, conics, depths, radius, visible = project_gaussians(means, quats, scales, w2c, K, width, height)
    tile_ids = isect_tiles(means2d, radius, depths, visible, width, height)
    color, depth, alpha = rasterize_to_pixels(means2d, conics, colors, opacities, depths, tile_ids,
                                              width, height, alpha_threshold, background)
    if not color.requires_grad and torch.is_grad_enabled():
        # nothing visible: keep the outputs in the graph (zero gradients, as the fast path gives)
        # instead of making backward() raise
        tie = sum((t.sum() * 0 for t in (means, quats, scales, opacities, colors, w2c) if t.requires_grad),
                  torch.zeros((), dtype=color.dtype, device=color.device))
        color, depth, alpha = color + tie, depth + tie, alpha + tie
    return color, depth, alpha, visible
