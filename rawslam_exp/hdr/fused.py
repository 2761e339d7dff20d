"""The photometric term of ``rawslam_exp.hdr.loss`` against a GT computed once per frame, with two backwards
(issue 14: "make every iteration cheaper without computing less").

Why: a tracking iteration evaluates the photometric term (exposure-corrected render → T → residual → opacity,
mask, weight → normalisation; plus SSIM on the tonemapped images) 50–100 times against the same GT, and a
keyframe is mapped against hundreds of times. The readable functions in ``loss.py`` recompute the GT half every
time (T(I_GT), the SSIM tonemap of the GT and its windowed moments, inside a 15-channel filter) and autograd
records ~60 small ops on a 14,400-pixel image. Here:

- :class:`PhotometricTarget` (built by :func:`photometric_target`, cached on the backbone's ``View``) holds the
  GT-side tensors and the frame's masks and weight, so an evaluation computes only the render's half
  (9 filtered channels instead of 15);
- ``backward="autograd"`` (default, :func:`photometric_autograd`): the readable operations on that half, in
  their order — values and gradients equal the readable path's bit for bit, so runs track exactly as before;
- ``backward="analytic"`` (:class:`FusedPhotometric`): the same forward as one autograd node with the gradient
  written out (the SSIM window's adjoint as two matrix products). About 1 ms less per evaluation at 160×90, but
  its gradients differ from autograd's in the last float32 bits, and the tracking loop's convergence test
  (``|tau| < 1e-4``) can turn that into a different iteration count: a fixed 30-frame ``ours_hdr`` run moved
  by up to 1.7 mm (frame 1 stopped at 60 instead of 37 iterations; ATE 0.196 vs 0.194 cm). Opt-in, for a
  decision with a multi-seed ATE check.

The readable functions stay the definitions: ``tests/test_fused_loss.py`` checks values and gradients of both
backwards against them in float64 (masks, both bit depths, both loss types, both normalisations, SSIM on/off,
clamp on/off) and the default's bit-identity in float32. The exposure affine and the clamp stay outside, as
ordinary autograd ops (``exposure_corrected_render``). Images are single (3, H, W) frames here (the readable
functions also take batches).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as nn_f
from torch import Tensor

from .loss import (NORMALIZATIONS, PHOTOMETRIC_TRANSFORMS, SSIM_SIGMA, SSIM_WINDOW, PhotometricConfig, _gaussian_1d,
                   pixel_weight_stats)
from .tonemap import SSIM_GAMMA, TONEMAP_EPS, tonemap_for_ssim

_C1, _C2 = 0.01 ** 2, 0.03 ** 2  # SSIM constants, as ``loss.ssim_map``

#: How the target's term is differentiated: ``analytic`` (:class:`FusedPhotometric`, one node) or ``autograd``
#: (:func:`photometric_autograd`, the readable operations on the render's half: the readable gradients' bits).
BACKWARDS = ("analytic", "autograd")


class _GaussianWindow:
    """The SSIM window as ``loss.ssim_map`` applies it (reflect pad, separable 11-tap Gaussian, grouped conv),
    and its adjoint for the backward pass.

    The adjoint uses the window as two dense (H × H) and (W × W) matrices with the reflect border folded in
    (``M_H[i, reflect(i + t − p)] += k[t]``), so the backward is two matrix products, ``M_Hᵀ·G·M_W``: on CPU that
    is faster than transposed grouped convolutions plus the reflect pad's adjoint, and it is the same linear map.
    """

    def __init__(self, like: Tensor, window: int = SSIM_WINDOW, sigma: float = SSIM_SIGMA):
        self.window, self.pad = window, window // 2
        self.k = _gaussian_1d(window, sigma, like)
        self._weights: dict[int, tuple[Tensor, Tensor]] = {}
        self._matrices: dict[tuple[int, int], tuple[Tensor, Tensor]] = {}

    def _w(self, n: int) -> tuple[Tensor, Tensor]:
        if n not in self._weights:
            w = self.window
            self._weights[n] = (self.k.view(1, 1, 1, w).expand(n, 1, 1, w).contiguous(),
                                self.k.view(1, 1, w, 1).expand(n, 1, w, 1).contiguous())
        return self._weights[n]

    def matrix(self, n: int) -> Tensor:
        """(n, n): the 1-D window with reflect border as a matrix, ``(M x)[i] = Σ_t k[t]·x[reflect(i + t − p)]``."""
        if n <= self.pad:
            raise ValueError(f"SSIM window: image side {n} must exceed the reflect pad {self.pad}")
        i = torch.arange(n)
        m = torch.zeros(n, n, dtype=torch.float64)
        k = self.k.to(torch.float64).cpu()
        for t in range(self.window):
            j = (i + t - self.pad).abs()  # reflect below 0 …
            j = torch.where(j > n - 1, 2 * (n - 1) - j, j)  # … and above n − 1
            m.index_put_((i, j), k[t].expand(n), accumulate=True)
        return m.to(dtype=self.k.dtype, device=self.k.device)

    def __call__(self, st: Tensor) -> Tensor:
        """(1, n, H, W) → (1, n, H, W): each channel filtered (the same operations as ``loss.ssim_map``)."""
        n, p = st.shape[1], self.pad
        wh, wv = self._w(n)
        st = nn_f.pad(st, (p, p, p, p), mode="reflect")
        st = nn_f.conv2d(st, wh, groups=n)
        return nn_f.conv2d(st, wv, groups=n)

    def adjoint(self, g: Tensor) -> Tensor:
        """The transpose of :meth:`__call__` as a linear map, applied to ``g`` (…, H, W)."""
        H, W = g.shape[-2:]
        if (H, W) not in self._matrices:
            self._matrices[(H, W)] = (self.matrix(H).t().contiguous(), self.matrix(W))
        mht, mw = self._matrices[(H, W)]
        return torch.matmul(torch.matmul(mht, g), mw)


def _mask_float(mask: Tensor | None, like: Tensor) -> Tensor | None:
    """bool (H, W) / (1, H, W) → float (1, H, W) in ``like``'s dtype (None stays None)."""
    if mask is None:
        return None
    mask = mask.to(device=like.device)
    if mask.ndim == 2:
        mask = mask[None]
    if mask.ndim != 3 or mask.shape[0] != 1:
        raise ValueError(f"fused photometric loss: expected a (1, H, W) mask, got shape {tuple(mask.shape)}")
    return mask.to(torch.bool).to(like.dtype)


def _divisor(m: Tensor | None, n_entries: int, normalize: str):
    """What ``loss.masked_mean`` divides the masked sum of an (3, H, W) map by (same expression, same rounding)."""
    if m is None or normalize == "all_pixels":
        return n_entries
    if normalize != "kept_pixels":
        raise ValueError(f"loss.normalize: expected one of {NORMALIZATIONS}, got {normalize!r}")
    return (m.sum() * (n_entries / m.numel())).clamp_min(1.0)


@dataclass
class PhotometricTarget:
    """GT-side constants of the photometric term for one frame (build with :func:`photometric_target`).

    ``t_gt`` = T(I_GT) for the run's ``loss`` transform; ``ssim_gt`` = ``tonemap_for_ssim(I_GT)``, ``mu_y`` its
    windowed mean, ``mu_y2`` = mu_y², ``sigma_y2`` = windowed E[y²] − mu_y² (None with the SSIM term off).
    ``mask`` / ``weight`` / ``ssim_mask``: the per-frame photometric mask m, weight w and SSIM mask as float
    (1, H, W) (None: all pixels / w = 1), ``masked_fraction`` / ``mean_weight`` their stats.
    """

    cfg: PhotometricConfig
    gt: Tensor
    t_gt: Tensor
    ssim_gt: Tensor | None
    mu_y: Tensor | None
    mu_y2: Tensor | None
    sigma_y2: Tensor | None
    mask: Tensor | None
    weight: Tensor | None
    ssim_mask: Tensor | None
    masked_fraction: float
    mean_weight: float
    window: _GaussianWindow
    backward: str = "autograd"

    def photometric(self, x: Tensor, *, opacity: Tensor | None = None,
                    pixel_weights: tuple[Tensor, Tensor | None] | None = None, ssim_mask: Tensor | None = None):
        """:func:`fused_photometric` against this target (what ``loss.py``'s objectives call)."""
        return fused_photometric(x, self, opacity=opacity, pixel_weights=pixel_weights, ssim_mask=ssim_mask)


@torch.no_grad()
def photometric_target(gt: Tensor, cfg: PhotometricConfig, *, mask: Tensor | None = None,
                       weight: Tensor | None = None, ssim_mask: Tensor | None = None,
                       backward: str = "autograd") -> PhotometricTarget:
    """The GT-side half of the photometric term of ``gt`` (3, H, W) under ``cfg``, with the frame's constant
    photometric mask / weight (e.g. ``loss.tracking_pixel_weights``) and SSIM mask (``valid``)."""
    if gt.ndim != 3 or gt.shape[0] != 3:
        raise ValueError(f"photometric_target: expected a (3, H, W) GT image, got shape {tuple(gt.shape)}")
    if backward not in BACKWARDS:
        raise ValueError(f"photometric_target: backward must be one of {BACKWARDS}, got {backward!r}")
    gt = gt.detach()
    window = _GaussianWindow(gt)
    ssim_gt = mu_y = mu_y2 = sigma_y2 = None
    if cfg.ssim_term:
        ssim_gt = tonemap_for_ssim(gt, cfg.bitdepth)
        my, myy = window(torch.cat([ssim_gt, ssim_gt * ssim_gt], dim=0)[None]).split(3, dim=1)
        mu_y, mu_y2 = my, my * my
        sigma_y2 = myy - mu_y2
    w = None if weight is None else weight.detach().to(gt.dtype).reshape(1, *gt.shape[-2:])
    frac, mean_w = pixel_weight_stats(mask, w) if mask is not None else (1.0, 1.0 if w is None else float(w.mean()))
    return PhotometricTarget(cfg=cfg, gt=gt, t_gt=PHOTOMETRIC_TRANSFORMS[cfg.loss](gt), ssim_gt=ssim_gt, mu_y=mu_y,
                             mu_y2=mu_y2, sigma_y2=sigma_y2, mask=_mask_float(mask, gt), weight=w,
                             ssim_mask=_mask_float(ssim_mask, gt), masked_fraction=frac, mean_weight=mean_w,
                             window=window, backward=backward)


class FusedPhotometric(torch.autograd.Function):
    """``(photo, l_photo, l_ssim)`` of an exposure-corrected render ``x`` (3, H, W) against a
    :class:`PhotometricTarget`: ``photo`` = ``ssim_combination(l_photo, l_ssim, λ)`` with the SSIM term on, else
    ``l_photo``; ``l_photo`` = ``masked_mean(o·w·|T(x) − T(I_GT)|, m)``, ``l_ssim`` = ``ssim_loss`` (both
    non-differentiable outputs, for the stats; ``l_ssim`` is 0 with the term off). Differentiable in ``x`` and
    ``opacity`` (or None). ``m``, ``w``, the SSIM mask: float (1, H, W) or None."""

    @staticmethod
    def forward(ctx, x: Tensor, opacity: Tensor | None, target: PhotometricTarget, m: Tensor | None,
                w: Tensor | None, ms: Tensor | None):
        cfg = target.cfg
        n = x.numel()
        tx = PHOTOMETRIC_TRANSFORMS[cfg.loss](x)
        d = tx - target.t_gt
        r = torch.abs(d)
        o = None if opacity is None else (opacity if opacity.ndim != 2 else opacity[None])
        if o is not None:
            r = r * o
        if w is not None:
            r = r * w
        den = _divisor(m, n, cfg.normalize)
        l_photo = (r.mean() if m is None else (r * m).sum() / den)
        ctx.photo = (d, o, w, m, den)
        ctx.ssim = None
        if cfg.ssim_term:
            xs = tonemap_for_ssim(x, cfg.bitdepth)
            ys = target.ssim_gt
            mx, mxx, mxy = target.window(torch.cat([xs, xs * xs, xs * ys], dim=0)[None]).split(3, dim=1)
            my, my2 = target.mu_y, target.mu_y2
            mx2, mxmy = mx * mx, mx * my
            a1 = 2.0 * mxmy + _C1
            a2 = 2.0 * (mxy - mxmy) + _C2
            b1 = mx2 + my2 + _C1
            b2 = (mxx - mx2) + target.sigma_y2 + _C2
            dd = b1 * b2 + 1e-12
            s = (a1 * a2) / dd
            half = (1.0 - s) / 2.0
            smap = torch.clamp(half, 0.0, 1.0)[0]
            den_s = _divisor(ms, n, cfg.normalize)
            l_ssim = smap.mean() if ms is None else (smap * ms).sum() / den_s
            photo = cfg.lam * l_ssim + (1.0 - cfg.lam) * l_photo
            ctx.ssim = (xs, mx, my, a1, a2, b1, b2, dd, s, (half >= 0.0) & (half <= 1.0), ms, den_s)
        else:
            l_ssim = torch.zeros((), dtype=x.dtype)
            photo = l_photo
        ctx.save_for_backward(x)
        ctx.target, ctx.opacity_shape = target, None if opacity is None else opacity.shape
        l_photo, l_ssim = l_photo.detach().clone(), l_ssim.detach().clone()
        ctx.mark_non_differentiable(l_photo, l_ssim)
        return photo, l_photo, l_ssim

    @staticmethod
    def backward(ctx, g, _g_photo, _g_ssim):
        target, (x,) = ctx.target, ctx.saved_tensors
        cfg = target.cfg
        d, o, w, m, den = ctx.photo
        cp = (1.0 - cfg.lam) if ctx.ssim is not None else 1.0
        q = g * cp / den  # ∂photo/∂r per entry, before the mask
        if m is not None:
            q = q * m
        # r = |d|·o·w, d = T(x) − T(gt)
        grad_o = None
        if o is not None and ctx.needs_input_grad[1]:
            gr = q * torch.abs(d) if w is None else q * torch.abs(d) * w
            grad_o = gr.sum(dim=0, keepdim=True).reshape(ctx.opacity_shape)
        gx = q * torch.sign(d)
        if o is not None:
            gx = gx * o
        if w is not None:
            gx = gx * w
        if cfg.loss == "reinhard":
            gx = gx / ((1.0 + x) * (1.0 + x))
        elif cfg.loss != "l1":
            raise ValueError(f"fused photometric loss: no derivative for loss {cfg.loss!r}")
        gx = gx.expand_as(x)
        if ctx.ssim is not None:
            xs, mx, my, a1, a2, b1, b2, dd, s, inside, ms, den_s = ctx.ssim
            gs = g * cfg.lam / den_s * -0.5  # ∂photo/∂S per entry, before the mask and the clamp
            gs = inside.to(x.dtype) * gs
            if ms is not None:
                gs = gs * ms
            gs = gs / dd
            g_mx = gs * (2.0 * my * (a2 - a1) - 2.0 * mx * s * (b2 - b1))
            g_mxx = gs * (-s * b1)
            g_mxy = gs * (2.0 * a1)
            back = target.window.adjoint(torch.cat([g_mx, g_mxx, g_mxy], dim=1))[0]
            b_mx, b_mxx, b_mxy = back.split(3, dim=0)
            g_xs = b_mx + 2.0 * xs * b_mxx + target.ssim_gt * b_mxy
            in_range = ((x >= 0.0) & (x <= 1.0)).to(x.dtype)
            if cfg.bitdepth == 16:  # d/dc (c + ε)^(1/γ) = (c + ε)^(1/γ) / (γ·(c + ε)), from the forward's xs
                g_xs = g_xs * xs / (SSIM_GAMMA * (torch.clamp(x, 0.0, 1.0) + TONEMAP_EPS))
            gx = gx + g_xs * in_range
        return gx, grad_o, None, None, None, None


def photometric_autograd(x: Tensor, opacity: Tensor | None, target: PhotometricTarget, m: Tensor | None,
                         w: Tensor | None, ms: Tensor | None) -> tuple[Tensor, Tensor, Tensor]:
    """:class:`FusedPhotometric`'s outputs with autograd's backward: the readable functions' operations, in their
    order, on the render's half only (the GT half from ``target``). Its gradients are the readable path's bit
    for bit (``tests/test_fused_loss.py``), at ~60 autograd nodes an evaluation."""
    cfg = target.cfg
    r = torch.abs(PHOTOMETRIC_TRANSFORMS[cfg.loss](x) - target.t_gt)
    if opacity is not None:
        r = r * (opacity if opacity.ndim != 2 else opacity[None])
    if w is not None:
        r = r * w
    l_photo = r.mean() if m is None else (r * m).sum() / _divisor(m, x.numel(), cfg.normalize)
    if not cfg.ssim_term:
        return l_photo, l_photo.detach(), torch.zeros((), dtype=x.dtype)
    xs = tonemap_for_ssim(x, cfg.bitdepth)
    mx, mxx, mxy = target.window(torch.cat([xs, xs * xs, xs * target.ssim_gt], dim=0)[None]).split(3, dim=1)
    mx2, mxmy = mx * mx, mx * target.mu_y
    num = (2.0 * mxmy + _C1) * (2.0 * (mxy - mxmy) + _C2)
    den = (mx2 + target.mu_y2 + _C1) * ((mxx - mx2) + target.sigma_y2 + _C2)
    smap = torch.clamp((1.0 - num / (den + 1e-12)) / 2.0, 0.0, 1.0)[0]
    l_ssim = smap.mean() if ms is None else (smap * ms).sum() / _divisor(ms, x.numel(), cfg.normalize)
    return cfg.lam * l_ssim + (1.0 - cfg.lam) * l_photo, l_photo.detach(), l_ssim.detach()


def fused_photometric(x: Tensor, target: PhotometricTarget, *, opacity: Tensor | None = None,
                      pixel_weights: tuple[Tensor, Tensor | None] | None = None,
                      ssim_mask: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor | None]:
    """``(photo, l_photo, l_ssim)`` (``l_ssim`` None with the SSIM term off) of the exposure-corrected render
    ``x`` against ``target``. ``pixel_weights`` = (bool mask, weight or None for 1) replaces the target's mask
    and weight together, ``ssim_mask`` its SSIM mask (a per-iteration mask such as SplaTAM's silhouette); None:
    the target's."""
    if x.ndim != 3 or x.shape != target.gt.shape:
        raise ValueError(f"fused photometric loss: render shape {tuple(x.shape)} != target {tuple(target.gt.shape)}")
    if pixel_weights is None:
        m, w = target.mask, target.weight
    else:
        m = _mask_float(pixel_weights[0], x)
        w = None if pixel_weights[1] is None else pixel_weights[1].detach().to(x.dtype).reshape(1, *x.shape[-2:])
    ms = _mask_float(ssim_mask, x) if ssim_mask is not None else target.ssim_mask
    if target.backward == "analytic":
        photo, l_photo, l_ssim = FusedPhotometric.apply(x, opacity, target, m, w, ms)
    else:
        photo, l_photo, l_ssim = photometric_autograd(x, opacity, target, m, w, ms)
    return photo, l_photo, (l_ssim if target.cfg.ssim_term else None)
