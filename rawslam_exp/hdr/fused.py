"""The photometric term of ``rawslam_exp.hdr.loss`` against a GT computed once per frame, with three backwards
(issue 14: "make every iteration cheaper without computing less"), chosen by ``engine.photometric_backward``.

Why: a tracking iteration evaluates the photometric term (exposure-corrected render → T → residual → opacity,
mask, weight → normalisation; plus SSIM on the tonemapped images) 50–100 times against the same GT, and a
keyframe is mapped against hundreds of times. The readable functions in ``loss.py`` recompute the GT half every
time (T(I_GT), the SSIM tonemap of the GT and its windowed moments, inside a 15-channel filter) and autograd
records ~60 small ops on a 14,400-pixel image. Here:

- :class:`PhotometricTarget` (built by :func:`photometric_target`, cached on the backbone's ``View``) holds the
  GT-side tensors and the frame's masks and weight, so an evaluation computes only the render's half
  (9 filtered channels instead of 15);
- ``backward="kernel"`` (default, :class:`PhotometricKernel`): exposure affine, clamp, the term and all its
  gradients in one pass of numba kernels (``_photometric_kernels.py``), one autograd node;
- ``backward="analytic"`` (:class:`FusedPhotometric`): the same forward in torch ops as one autograd node with
  the gradient written out (the SSIM window's adjoint as two matrix products);
- ``backward="autograd"`` (:func:`photometric_autograd`): the readable operations on that half, in their order —
  values and gradients equal the readable path's bit for bit.

The kernel and analytic gradients differ from autograd's in the last float32 bits, and the tracking loop's
convergence test (``|tau| < 1e-4``) can turn that into a different iteration count, so a trajectory moves by
float noise (a fixed 30-frame ``ours_hdr`` run moved by up to 1.7 mm with the analytic backward); the ATE over
seeds is what stays (``docs/benchmarks.md``, 2026-12-19). The readable functions stay the definitions:
``tests/test_fused_loss.py`` checks values and gradients of every backward against them in float64 (masks, both
bit depths, both loss types, both normalisations, SSIM on/off, clamp on/off), the autograd one's bit-identity and
the kernel's closeness in float32. Images are single (3, H, W) frames here (the readable functions also take batches).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as nn_f
from torch import Tensor

from . import _photometric_kernels as pk
from .loss import (NORMALIZATIONS, PHOTOMETRIC_TRANSFORMS, SSIM_SIGMA, SSIM_WINDOW, PhotometricConfig, _gaussian_1d,
                   exposure_corrected_render, pixel_weight_stats)
from .tonemap import SSIM_GAMMA, TONEMAP_EPS, tonemap_for_ssim

_C1, _C2 = 0.01 ** 2, 0.03 ** 2  # SSIM constants, as ``loss.ssim_map``

#: How the target's term is differentiated: ``kernel`` (:class:`PhotometricKernel`: exposure affine, clamp and
#: the whole term with its gradients in numba, one node), ``analytic`` (:class:`FusedPhotometric`, one node, torch
#: ops) or ``autograd`` (:func:`photometric_autograd`, the readable operations on the render's half: the readable
#: gradients' bits).
BACKWARDS = ("kernel", "analytic", "autograd")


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
    _kernel_arrays: dict | None = None

    def photometric(self, x: Tensor, *, opacity: Tensor | None = None,
                    pixel_weights: tuple[Tensor, Tensor | None] | None = None, ssim_mask: Tensor | None = None):
        """:func:`fused_photometric` of an exposure-corrected render ``x`` against this target."""
        return fused_photometric(x, self, opacity=opacity, pixel_weights=pixel_weights, ssim_mask=ssim_mask)

    def photometric_of_render(self, render: Tensor, a, b, *, opacity: Tensor | None = None,
                              pixel_weights: tuple[Tensor, Tensor | None] | None = None,
                              ssim_mask: Tensor | None = None):
        """The term of a raw render: ``exposure_corrected_render(render, a, b, cfg.clamp_render)`` then
        :meth:`photometric`; with ``backward="kernel"`` all of it in one node (:class:`PhotometricKernel`).
        What ``loss.py``'s objectives call."""
        if self.backward != "kernel":
            x = exposure_corrected_render(render, a, b, self.cfg.clamp_render)
            return self.photometric(x, opacity=opacity, pixel_weights=pixel_weights, ssim_mask=ssim_mask)
        m, w, ms = _masks(render, self, pixel_weights, ssim_mask)
        photo, l_photo, l_ssim = PhotometricKernel.apply(render, a, b, opacity, self, m, w, ms)
        return photo, l_photo, (l_ssim if self.cfg.ssim_term else None)

    def fuses_tracking(self, cfg: PhotometricConfig, render_depth: Tensor, gt_depth: Tensor) -> bool:
        """Whether :meth:`tracking_loss_of_render` applies: the kernel backward, this target's config, one depth
        value per pixel in the target's dtype (``loss.tracking_loss`` takes the composed path otherwise)."""
        return (self.backward == "kernel" and render_depth.numel() == gt_depth.numel() == self.gt[0].numel()
                and render_depth.dtype == gt_depth.dtype == self.gt.dtype and cfg == self.cfg)

    def tracking_loss_of_render(self, render: Tensor, render_depth: Tensor, opacity: Tensor, gt_depth: Tensor,
                                a, b) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``loss.tracking_loss`` with this target's masks as one node (:class:`TrackingKernel`):
        ``(loss, l_photo, l_ssim, l_depth)``, the last three non-differentiable."""
        _masks(render, self, None, None)  # the shape check
        return TrackingKernel.apply(render, render_depth, opacity, a, b, gt_depth, self)

    def tracking_stats(self, loss, l_photo, l_ssim, l_depth) -> dict:
        """:func:`tracking_stats` of this target."""
        return tracking_stats(self, loss, l_photo, l_ssim, l_depth)

    def kernel_arrays(self) -> dict:
        """The target's tensors as flat numpy arrays for :class:`PhotometricKernel` (built once; views, no copy)."""
        if self._kernel_arrays is None:
            flat = lambda t: t.detach().reshape(-1).contiguous().numpy()  # noqa: E731
            dt = self.gt.numpy().dtype
            arr = {"t_gt": flat(self.t_gt), "ones": np.ones(self.gt[0].numel(), dtype=dt),
                   "k": self.window.k.detach().cpu().numpy().astype(dt)}
            if self.cfg.ssim_term:
                for name in ("ssim_gt", "mu_y", "mu_y2", "sigma_y2"):
                    arr[name] = flat(getattr(self, name))
            self._kernel_arrays = arr
        return self._kernel_arrays


@torch.no_grad()
def photometric_target(gt: Tensor, cfg: PhotometricConfig, *, mask: Tensor | None = None,
                       weight: Tensor | None = None, ssim_mask: Tensor | None = None,
                       backward: str | None = None) -> PhotometricTarget:
    """The GT-side half of the photometric term of ``gt`` (3, H, W) under ``cfg``, with the frame's constant
    photometric mask / weight (e.g. ``loss.tracking_pixel_weights``) and SSIM mask (``valid``); ``backward``
    (one of :data:`BACKWARDS`) None: ``cfg.backward``."""
    backward = cfg.backward if backward is None else backward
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


def _masks(x: Tensor, target: PhotometricTarget, pixel_weights, ssim_mask):
    """(m, w, ms) of an evaluation: the target's, or ``pixel_weights`` = (mask, weight) and ``ssim_mask``."""
    if x.ndim != 3 or x.shape != target.gt.shape:
        raise ValueError(f"fused photometric loss: render shape {tuple(x.shape)} != target {tuple(target.gt.shape)}")
    if pixel_weights is None:
        m, w = target.mask, target.weight
    else:
        m = _mask_float(pixel_weights[0], x)
        w = None if pixel_weights[1] is None else pixel_weights[1].detach().to(x.dtype).reshape(1, *x.shape[-2:])
    ms = _mask_float(ssim_mask, x) if ssim_mask is not None else target.ssim_mask
    return m, w, ms


def _mask_times_weight(m_plane: np.ndarray, w_plane: np.ndarray, m, w) -> np.ndarray:
    """m·w per pixel (flat), with None as 1 (then the plane is the shared ones)."""
    if m is None or w is None:
        return w_plane if m is None else m_plane
    return m_plane * w_plane


def _channels(v, np_dtype) -> np.ndarray:
    """An exposure parameter (float, (), (1,) or (3,)) as a (3,) array in the data dtype."""
    t = torch.as_tensor(v.detach() if isinstance(v, Tensor) else v, dtype=torch.float64).reshape(-1)
    if t.numel() not in (1, 3):
        raise ValueError(f"photometric kernel: exposure parameter of {t.numel()} values (expected 1 or 3)")
    return np.ascontiguousarray(t.expand(3).numpy().astype(np_dtype))


def _channel_grad(g3: np.ndarray, like, dtype) -> Tensor | None:
    """The (3,) per-channel gradient sums reduced to the parameter's shape (autograd's broadcast rule)."""
    if not isinstance(like, Tensor):
        return None
    g = torch.from_numpy(g3)
    g = g if like.numel() == 3 else g.sum().reshape(1)
    return g.reshape(like.shape).to(dtype)


def _kernel_pass(render: Tensor, a, b, opacity: Tensor | None, target: PhotometricTarget, m: Tensor | None,
                 w: Tensor | None, ms: Tensor | None):
    """The photometric term of a raw render by the numba kernels: ``(photo, l_photo, l_ssim)`` as Python floats
    (float64 sums) and the gradients of ``photo`` as (render (3, H, W) ndarray, a, b, opacity (H·W,) ndarray or
    None); a and b as :func:`_channel_grad` tensors (None where not a tensor)."""
    cfg = target.cfg
    arr = target.kernel_arrays()
    C, H, W = render.shape
    n = render.numel()
    R = render.detach().reshape(-1).contiguous().numpy()
    dt = R.dtype
    ea = np.exp(_channels(a, np.float64)).astype(dt)
    b3 = _channels(b, dt)

    def plane(t):
        return arr["ones"] if t is None else t.detach().reshape(-1).contiguous().numpy()

    if m is target.mask and w is target.weight:
        mw = arr.get("mw")
        if mw is None:
            mw = arr["mw"] = _mask_times_weight(plane(m), plane(w), m, w)
    else:
        mw = _mask_times_weight(plane(m), plane(w), m, w)
    x, xs, gx = np.empty(n, dt), np.empty(n, dt), np.empty(n, dt)
    go = np.empty(H * W, dt)
    # tonemap_for_ssim from the clamped x, (clamp(x, 0, 1) + ε)^(1/γ): the + ε in photometric_pixels (as a torch
    # add_ it woke torch's thread pool, ~50 µs with the passive OpenMP wait), the power torch's pow
    tonemap16 = cfg.ssim_term and cfg.bitdepth == 16
    l_photo = pk.photometric_pixels(R, ea, b3, plane(opacity), arr["t_gt"], mw,
                                    dt.type(1.0 / float(_divisor(m, n, cfg.normalize))), cfg.loss == "reinhard",
                                    cfg.clamp_render, tonemap16, TONEMAP_EPS, x, xs, gx, go)
    l_ssim = 0.0
    photo = l_photo
    if cfg.ssim_term:
        if tonemap16:
            torch.from_numpy(xs).pow_(1.0 / SSIM_GAMMA)
        stack = np.empty(3 * n, dt)
        filt = np.empty_like(stack)
        eleven = arr["k"].shape[0] == 11   # the SSIM window: its unrolled kernels (the same sums, bit for bit)
        if eleven:                          # the moments formed as the rows are read
            pk.ssim_window_11(xs, arr["ssim_gt"], arr["k"], H, W, filt)
        else:
            pk.ssim_moments(xs, arr["ssim_gt"], stack)
            pk.window_filter(stack, arr["k"], H, W, filt)
        inv_den_s = dt.type(1.0 / float(_divisor(ms, n, cfg.normalize)))
        l_ssim = pk.ssim_map_grads(filt, arr["mu_y"], arr["mu_y2"], arr["sigma_y2"], plane(ms), inv_den_s, stack)
        (pk.window_filter_adjoint_11 if eleven else pk.window_filter_adjoint)(stack, arr["k"], H, W, filt)
        pk.ssim_chain(filt, xs, arr["ssim_gt"], x, cfg.lam, cfg.bitdepth == 16, 1.0 / SSIM_GAMMA, TONEMAP_EPS,
                      gx)
        go *= dt.type(1.0 - cfg.lam)
        photo = cfg.lam * l_ssim + (1.0 - cfg.lam) * l_photo
    g_render = np.empty(n, dt)
    g_a, g_b = np.empty(3), np.empty(3)
    pk.exposure_grads(R, ea, b3, cfg.clamp_render, gx, g_render, g_a, g_b)
    grads = (g_render.reshape(C, H, W), _channel_grad(g_a, a, render.dtype), _channel_grad(g_b, b, render.dtype),
             None if opacity is None else go)
    return (photo, l_photo, l_ssim), grads


class PhotometricKernel(torch.autograd.Function):
    """``(photo, l_photo, l_ssim)`` of a raw render (3, H, W) with exposure ``a``, ``b`` (floats or tensors of 1
    or 3 values) against a :class:`PhotometricTarget`: what :class:`FusedPhotometric` computes from
    ``exposure_corrected_render(render, a, b, cfg.clamp_render)``, with the affine, the clamp and all gradients
    formed in one pass of numba kernels (``hdr/_photometric_kernels.py``; the render's dtype, sums in float64).
    The forward stores the gradients; the backward only scales them. Differentiable in ``render``, ``a``, ``b``
    and ``opacity``."""

    @staticmethod
    def forward(ctx, render: Tensor, a, b, opacity: Tensor | None, target: PhotometricTarget, m: Tensor | None,
                w: Tensor | None, ms: Tensor | None):
        values, (g_render, g_a, g_b, go) = _kernel_pass(render, a, b, opacity, target, m, w, ms)
        ctx.grads = (torch.from_numpy(g_render), g_a, g_b,
                     None if go is None else torch.from_numpy(go).reshape(opacity.shape))
        out = [torch.tensor(v, dtype=render.dtype) for v in values]
        ctx.mark_non_differentiable(out[1], out[2])
        return tuple(out)

    @staticmethod
    def backward(ctx, g, _g_photo, _g_ssim):
        g_render, g_a, g_b, g_o = ctx.grads
        scaled = [None if t is None else g * t for t in (g_render, g_a, g_b, g_o)]
        return (*scaled, None, None, None, None)


def tracking_terms(render: Tensor, depth: Tensor, alpha: Tensor, a, b, gt_depth: Tensor, target: PhotometricTarget):
    """``loss.tracking_loss`` of a render against a kernel target, its value and gradients without autograd:
    ``alpha·photo + (1 − alpha)·depth_l1`` with the photometric term of :func:`_kernel_pass` (``opacity`` = the
    rendered alpha, the target's masks) and the depth residual where GT depth > 0 and alpha >
    ``depth_opacity_threshold``.

    The arithmetic is the composition's (photometric node, then the depth term and the mix as torch ops), in its
    order: each gradient is the float product autograd forms (the mix's factors, the depth term's ``(s·v)·sgn``),
    the depth sum is torch's, the mix is scalar arithmetic in the data dtype; ``tests/test_fused_loss.py`` checks
    value, stats and gradients equal the composition's bit for bit in float32 and float64.

    Returns ``(loss, l_photo, l_ssim, l_depth)`` as numpy scalars of the data dtype (``l_ssim`` 0 with the term
    off) and the gradients of ``loss``: render (3, H, W), depth (H·W,), alpha (H·W,) as ndarrays, a and b as
    tensors (None where not a tensor)."""
    cfg = target.cfg
    (photo, l_photo, l_ssim), (g_render, g_a, g_b, go) = _kernel_pass(
        render, a, b, alpha, target, target.mask, target.weight, target.ssim_mask)
    dt = g_render.dtype.type
    rd = depth.detach().reshape(-1).contiguous().numpy()
    gd = gt_depth.detach().reshape(-1).contiguous().numpy()
    op = alpha.detach().reshape(-1).contiguous().numpy()
    thr = dt(cfg.depth_opacity_threshold)
    masked_abs = np.empty_like(rd)
    kept = pk.depth_l1_pixels(rd, gd, op, thr, masked_abs)
    # depth_l1 → masked_mean: the masked sum over all entries (MonoGS) or over the kept ones, torch's sum
    den = rd.shape[0] if cfg.normalize == "all_pixels" else max(dt(kept), dt(1.0))
    l_depth = dt(float(torch.from_numpy(masked_abs).sum() / den))
    ta, td = dt(cfg.tracking_alpha), dt(1.0 - cfg.tracking_alpha)   # autograd's factors of the mix
    loss = ta * dt(photo) + td * l_depth
    g_depth = np.empty_like(rd)
    pk.depth_l1_grad(rd, gd, op, thr, td / dt(den), g_depth)
    g_render *= ta
    go *= ta
    grads = (g_render, g_depth, go, None if g_a is None else ta * g_a, None if g_b is None else ta * g_b)
    return (loss, dt(l_photo), dt(l_ssim), l_depth), grads


def tracking_stats(target: PhotometricTarget, loss, l_photo, l_ssim, l_depth) -> dict:
    """The stats ``loss.tracking_loss`` reports, from :func:`tracking_terms`' values."""
    return {"masked_fraction": target.masked_fraction, "mean_weight": target.mean_weight, "l_photo": float(l_photo),
            "l_ssim": float(l_ssim) if target.cfg.ssim_term else None, "l_depth": float(l_depth),
            "loss": float(loss)}


class TrackingKernel(torch.autograd.Function):
    """:func:`tracking_terms` as one autograd node (what ``loss.tracking_loss`` takes with a kernel target).

    Why: with the photometric term one node, the rest of the objective was ~20 small torch ops and 11 autograd
    nodes an iteration (the depth residual, its mask, the mix, the stats) on a 14,400-pixel image. Outputs:
    loss, and the non-differentiable ``l_photo``, ``l_ssim``, ``l_depth``."""

    @staticmethod
    def forward(ctx, render: Tensor, depth: Tensor, alpha: Tensor, a, b, gt_depth: Tensor,
                target: PhotometricTarget):
        values, (g_render, g_depth, g_alpha, g_a, g_b) = tracking_terms(render, depth, alpha, a, b, gt_depth, target)
        ctx.grads = (torch.from_numpy(g_render), torch.from_numpy(g_depth).reshape(depth.shape),
                     torch.from_numpy(g_alpha).reshape(alpha.shape), g_a, g_b)
        out = [torch.tensor(v, dtype=render.dtype) for v in values]
        ctx.mark_non_differentiable(*out[1:])
        return tuple(out)

    @staticmethod
    def backward(ctx, g, _g_photo, _g_ssim, _g_depth):
        g_render, g_depth, g_alpha, g_a, g_b = ctx.grads
        return (*(None if t is None else g * t for t in (g_render, g_depth, g_alpha, g_a, g_b)), None, None)


def fused_photometric(x: Tensor, target: PhotometricTarget, *, opacity: Tensor | None = None,
                      pixel_weights: tuple[Tensor, Tensor | None] | None = None,
                      ssim_mask: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor | None]:
    """``(photo, l_photo, l_ssim)`` (``l_ssim`` None with the SSIM term off) of the exposure-corrected render
    ``x`` against ``target``. ``pixel_weights`` = (bool mask, weight or None for 1) replaces the target's mask
    and weight together, ``ssim_mask`` its SSIM mask (a per-iteration mask such as SplaTAM's silhouette); None:
    the target's."""
    m, w, ms = _masks(x, target, pixel_weights, ssim_mask)
    if target.backward == "analytic":
        photo, l_photo, l_ssim = FusedPhotometric.apply(x, opacity, target, m, w, ms)
    else:
        photo, l_photo, l_ssim = photometric_autograd(x, opacity, target, m, w, ms)
    return photo, l_photo, (l_ssim if target.cfg.ssim_term else None)


def warm_up(dtypes=("float32",)) -> None:
    """Compile (or load from numba's cache) every kernel signature of :class:`PhotometricKernel` for each dtype
    in ``dtypes``, before a timed loop (``runner.warm_up_kernels``). Loss type, bit depth, clamp, masks and the
    image size are data, not part of a signature, so one evaluation per dtype covers every run."""
    for name in dtypes:
        dtype = {"float32": torch.float32, "float64": torch.float64}[str(name).replace("torch.", "")]
        g = torch.Generator().manual_seed(0)
        gt = torch.rand(3, 12, 14, generator=g, dtype=dtype)
        render = (gt + 0.1 * torch.rand(3, 12, 14, generator=g, dtype=dtype)).requires_grad_()
        opacity = torch.rand(1, 12, 14, generator=g, dtype=dtype).requires_grad_()
        mask = torch.rand(1, 12, 14, generator=g) > 0.2
        cfg = PhotometricConfig(backward="kernel")
        target = photometric_target(gt, cfg, mask=mask, weight=torch.rand(1, 12, 14, generator=g, dtype=dtype),
                                    ssim_mask=mask)
        photo, _, _ = target.photometric_of_render(render, torch.zeros(1, dtype=dtype, requires_grad=True), 0.0,
                                                   opacity=opacity)
        photo.backward()
        depth = torch.rand(1, 12, 14, generator=g, dtype=dtype).requires_grad_()
        loss = target.tracking_loss_of_render(render, depth, opacity, torch.rand(12, 14, generator=g, dtype=dtype),
                                              0.0, 0.0)[0]
        loss.backward()
