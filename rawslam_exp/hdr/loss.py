"""Photometric losses, pixel weighting and the tracking / mapping objectives (paper, Method: "Loss function",
"HDR-Aware Spatial Gradient Weighting", "Tracking and Mapping Photometric Objectives").

Images are channel-first ``(3, H, W)`` (or batched ``(B, 3, H, W)``) float tensors; masks are bool
``(H, W)`` / ``(1, H, W)`` (or ``(B, 1, H, W)``) and are broadcast over channels. Every masked "mean" is
:func:`masked_mean`: the masked sum divided by all pixels (MonoGS, ``loss.normalize=all_pixels``, default) or by
the kept pixels (``loss.normalize=kept_pixels``, the old behaviour).

Order inside the photometric term (``../shared/DESIGN.md``): render → exposure affine ``exp(a)·I + b`` →
(only with ``loss.clamp_render=true``, the old behaviour: clamp to [0, 1]; MonoGS takes it unclamped, so an
over-bright Gaussian keeps its gradient and Reinhard compresses above 1) → Reinhard (``loss=reinhard``) or
nothing (``loss=l1``) → residual against the GT with the same transform, ``|T(I_R) − T(I_GT)|`` → (tracking)
opacity, mask and weight → normalisation. The SSIM term sees the same exposure-corrected render through
:func:`tonemap_for_ssim`, which clips it to [0, 1] as the LDR extraction does.

One function per equation, and the tracking / mapping objectives call exactly these (the tests check the same
functions): :func:`exposure_corrected_render` (``exp(a)·I + b``, clamp), :func:`l1_loss` /
:func:`reinhard_l1_loss` (the L1 / L1-Reinhard residual with the opacity and weight factors, dispatched by
:data:`PHOTOMETRIC_LOSSES`), :func:`scharr_weight` (w(p)), :func:`rgb_boundary_mask` and
:func:`monogs_edge_mask` (MonoGS's masks), :func:`ssim_loss` (L_SSIM on the tonemapped images),
:func:`ssim_combination` (the λ mix) and :func:`depth_l1`.

MonoGS references (github.com/muskie82/MonoGS, ``utils/slam_utils.py``, ``utils/camera_utils.py``,
``configs/rgbd/tum/base_config.yaml``): ``rgb_boundary_threshold`` 0.01, ``edge_threshold`` 1.1 (TUM; 4 in
the Replica config, which also switches to a per-32×32-block median, not reproduced here), RGB-D
``alpha`` 0.9 for tracking and mapping (0.95 when the key is absent), colour residual multiplied by the
rendered opacity in tracking, depth residual masked by ``opacity > 0.95`` in tracking, isotropy weight 10
(``utils/slam_backend.py``). Deliberate differences, all documented at the function: the depth validity test
is ``gt > 0`` (MonoGS: ``> 0.01``), and mapping applies no RGB boundary mask unless the caller passes it as
``valid``. MonoGS's two mask thresholds are 8-bit-gamma values; ``bitdepth.radiance_matched_masks`` converts
them for the linear stream (``rawslam_exp.hdr.bitdepth``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import kornia
import torch
import torch.nn.functional as nn_f
from torch import Tensor

from .tonemap import exposure_affine, reinhard, tonemap_for_ssim

if TYPE_CHECKING:  # the fused path imports this module; only its type is needed here
    from .fused import PhotometricTarget

# --------------------------------------------------------------------------------------------------------
# helpers


def _as_mask(mask: Tensor | None, like: Tensor) -> Tensor | None:
    """(H, W) / (1, H, W) / (B, 1, H, W) mask → bool, broadcastable against ``like`` (…, C, H, W)."""
    if mask is None:
        return None
    mask = mask.to(device=like.device, dtype=torch.bool)
    if mask.ndim == 2:
        mask = mask[None]
    return mask


#: ``loss.normalize`` choices: what a masked sum is divided by.
NORMALIZATIONS = ("all_pixels", "kept_pixels")


def masked_mean(x: Tensor, mask: Tensor | None, normalize: str = "all_pixels") -> Tensor:
    """``Σ_p m(p)·x(p)`` over ``x`` (…, C, H, W) and the mask ``m`` (…, 1, H, W; all pixels when None), divided by

    - ``normalize="all_pixels"`` (MonoGS: ``(opacity * |I·m − I_GT·m|).mean()``): the number of entries of ``x``,
      so a term shrinks with the kept fraction (``masked_fraction`` in the stats) and the weighting's mean;
    - ``"kept_pixels"``: the kept entries only, a mean over the kept pixels (departure from MonoGS, the
      ``loss.normalize=kept_pixels`` knob). An empty mask gives 0 (not NaN), so a frame with no kept pixel
      cannot poison the optimiser.
    """
    if mask is None:
        return x.mean()
    m = mask.to(x.dtype)
    if normalize == "all_pixels":
        return (x * m).sum() / x.numel()
    if normalize != "kept_pixels":
        raise ValueError(f"loss.normalize: expected one of {NORMALIZATIONS}, got {normalize!r}")
    count = m.sum() * (x.numel() / m.numel())  # broadcasting replicates each mask entry equally
    return (x * m).sum() / count.clamp_min(1.0)


def _batched(img: Tensor) -> tuple[Tensor, bool]:
    """(C, H, W) → (1, C, H, W); returns whether a batch dim was added."""
    if img.ndim == 3:
        return img[None], True
    if img.ndim == 4:
        return img, False
    raise ValueError(f"expected an image (C, H, W) or batch (B, C, H, W), got shape {tuple(img.shape)}")


def _grey(img: Tensor) -> Tensor:
    """Channel mean (MonoGS's ``gray_img = original_image.mean(dim=0)``), keeping the channel dim."""
    return img.mean(dim=-3, keepdim=True)


# --------------------------------------------------------------------------------------------------------
# pixel losses


def _identity(x: Tensor) -> Tensor:
    return x


def exposure_corrected_render(render: Tensor, a, b, clamp: bool = False) -> Tensor:
    """The render the photometric terms compare: ``exp(a)·I_R + b`` (MonoGS ``get_loss_tracking_rgb``, unclamped:
    an over-bright Gaussian keeps its gradient and Reinhard compresses above 1); ``clamp=True``
    (``loss.clamp_render``, the old behaviour) clamps it to [0, 1]."""
    x = exposure_affine(render, a, b)
    return torch.clamp(x, 0.0, 1.0) if clamp else x


def _weighted_l1(render: Tensor, gt: Tensor, T: Callable[[Tensor], Tensor], valid: Tensor | None,
                 opacity: Tensor | None, weight: Tensor | None, normalize: str) -> Tensor:
    r = torch.abs(T(render) - T(gt))
    if opacity is not None:
        r = r * (opacity if opacity.ndim != 2 else opacity[None])
    if weight is not None:
        r = r * weight
    return masked_mean(r, _as_mask(valid, r), normalize)


def l1_loss(render: Tensor, gt: Tensor, valid: Tensor | None = None, *, opacity: Tensor | None = None,
            weight: Tensor | None = None, normalize: str = "all_pixels") -> Tensor:
    """``loss=l1`` (MonoGS's colour term): :func:`masked_mean` over valid pixels of ``o(p)·w(p)·|I_R − I_GT|``.

    ``opacity`` o (tracking: the rendered opacity, MonoGS ``get_loss_tracking_rgb``) and ``weight`` w (the
    ``weighting`` switch's, :func:`scharr_weight`) are 1 when None; (H, W), (1, H, W) or batched.
    """
    return _weighted_l1(render, gt, _identity, valid, opacity, weight, normalize)


def reinhard_l1_loss(render: Tensor, gt: Tensor, valid: Tensor | None = None, *, opacity: Tensor | None = None,
                     weight: Tensor | None = None, normalize: str = "all_pixels") -> Tensor:
    """``loss=reinhard`` (paper, Method, L_1-Reinhard): :func:`masked_mean` over valid pixels of
    ``o(p)·w(p)·|T(I_R) − T(I_GT)|``, T = :func:`~rawslam_exp.hdr.tonemap.reinhard` (``opacity``, ``weight`` as in
    :func:`l1_loss`).

    ∂/∂I_R = sign(T(I_R) − T(I_GT)) / (1 + I_R)² / N — the paper's gradient-shrinkage factor.
    """
    return _weighted_l1(render, gt, reinhard, valid, opacity, weight, normalize)


#: ``loss=<name>`` → the per-pixel photometric loss the tracking and mapping objectives call.
PHOTOMETRIC_LOSSES: dict[str, Callable[..., Tensor]] = {"l1": l1_loss, "reinhard": reinhard_l1_loss}

#: ``loss=<name>`` → the transform T that loss applies to both images (the fused path, ``hdr.fused``, uses it).
PHOTOMETRIC_TRANSFORMS: dict[str, Callable[[Tensor], Tensor]] = {"l1": _identity, "reinhard": reinhard}


# --------------------------------------------------------------------------------------------------------
# gradient weighting and MonoGS's masks

#: 3×3 Scharr kernels, cv2 orientation and scale (unnormalised; d/dx and d/dy).
SCHARR_X = torch.tensor([[-3.0, 0.0, 3.0], [-10.0, 0.0, 10.0], [-3.0, 0.0, 3.0]])
SCHARR_Y = SCHARR_X.t().contiguous()


def _scharr(img: Tensor, border_type: str) -> tuple[Tensor, Tensor]:
    """Horizontal and vertical Scharr responses of (B, C, H, W) via kornia ``filter2d`` (correlation)."""
    kx = SCHARR_X.to(img)[None]
    ky = SCHARR_Y.to(img)[None]
    g_h = kornia.filters.filter2d(img, kx, border_type=border_type)
    g_v = kornia.filters.filter2d(img, ky, border_type=border_type)
    return g_h, g_v


def scharr_gradient_magnitude(img: Tensor) -> Tensor:
    """Paper, Method (HDR-Aware Spatial Gradient Weighting): ``|∇I(p)| = sqrt(g_v(p)² + g_h(p)²)``.

    Computed on the channel mean of ``img`` (the grey image MonoGS's edge mask uses, so ``scharr``
    replaces that mask on the same signal), with the unnormalised 3×3 Scharr kernels of ``cv2.Scharr``
    through kornia ``filter2d``, border replicate. (C, H, W) → (1, H, W); (B, C, H, W) → (B, 1, H, W).
    The kernel scale does not matter downstream: :func:`scharr_weight` divides by the image maximum
    (only its ε = 1e-6 sees the scale; cv2's scale is used so the weight matches a cv2 computation).
    Filtered in float64 (cast back after), so a flat float32 region gives 0 and not rounding noise of
    the order of ε; the square root's argument is floored at 1e-30 so flat regions have a finite gradient.
    """
    x, squeeze = _batched(img)
    g_h, g_v = _scharr(_grey(x).double(), "replicate")
    mag = torch.sqrt((g_h * g_h + g_v * g_v).clamp_min(1e-30)).to(img.dtype)
    return mag[0] if squeeze else mag


def scharr_weight(gt: Tensor, eps: float = 1e-6, floor: float = 0.1) -> Tensor:
    """Paper, Method, w(p) = |∇I_GT(p)| / (max_q |∇I_GT(q)| + ε) + δ_floor, ε = 1e-6, δ_floor = 0.1.

    ``weighting=scharr`` (tracking only): a soft weight in [0.1, 1.1], computed on the GT at the run's bit
    depth (linear for 16-bit). The max is per image. A constant of the loss: no gradient flows into it.
    (C, H, W) → (1, H, W); (B, C, H, W) → (B, 1, H, W).
    """
    with torch.no_grad():
        mag = scharr_gradient_magnitude(gt.detach())
        peak = mag.amax(dim=(-2, -1), keepdim=True)
        return mag / (peak + eps) + floor


def rgb_boundary_mask(gt: Tensor, threshold: float = 0.01) -> Tensor:
    """MonoGS RGB boundary mask: pixels whose channel sum exceeds ``rgb_boundary_threshold`` (0.01).

    MonoGS ``get_loss_tracking_rgb``: ``gt_image.sum(dim=0) > rgb_boundary_threshold``.
    (C, H, W) → (1, H, W) bool; (B, C, H, W) → (B, 1, H, W).
    """
    return gt.sum(dim=-3, keepdim=True) > threshold


def monogs_edge_mask(gt: Tensor, edge_threshold: float = 1.1, eps: float = 0.01) -> Tensor:
    """MonoGS's binary Scharr edge mask (``Camera.compute_grad_mask``, non-Replica branch).

    Reproduces MonoGS (``utils/camera_utils.py`` + ``utils/slam_utils.py``):
    1. grey = channel mean of the GT;
    2. ``image_gradient``: Scharr responses normalised by 1/32, reflect padding;
    3. ``image_gradient_mask``: a gradient survives only where all nine pixels of its (reflect-padded)
       3×3 neighbourhood have ``|grey| > eps`` (eps = 0.01), i.e. gradients touching dark pixels are zeroed;
    4. magnitude ``sqrt(g_v² + g_h²)``; mask = magnitude > median(magnitude) · ``edge_threshold``
       (1.1 in MonoGS's TUM config). ``torch.median`` (lower median), over all pixels of each image.
    MonoGS's Replica config uses a per-32×32-block median instead; that branch is not reproduced.
    (C, H, W) → (1, H, W) bool; (B, C, H, W) → (B, 1, H, W).
    """
    with torch.no_grad():
        x, squeeze = _batched(gt.detach())
        grey = _grey(x)
        g_h, g_v = _scharr(grey, "reflect")
        g_h, g_v = g_h / 32.0, g_v / 32.0
        bright = (grey.abs() > eps).to(grey.dtype)
        box = torch.ones(1, 3, 3, dtype=grey.dtype, device=grey.device)
        all_bright = kornia.filters.filter2d(bright, box, border_type="reflect") > 8.5  # all nine
        mag = torch.sqrt(g_v * g_v * all_bright + g_h * g_h * all_bright)
        med = mag.flatten(1).median(dim=1).values.view(-1, 1, 1, 1)
        mask = mag > med * edge_threshold
        return mask[0] if squeeze else mask


# --------------------------------------------------------------------------------------------------------
# SSIM term

#: SSIM window (3DGS / kornia convention) and Gaussian sigma; constants C1 = (0.01·L)², C2 = (0.03·L)², L = 1.
SSIM_WINDOW = 11
SSIM_SIGMA = 1.5


def _gaussian_1d(window: int, sigma: float, like: Tensor) -> Tensor:
    x = torch.arange(window, dtype=torch.float64) - window // 2
    g = torch.exp(-x * x / (2.0 * sigma * sigma))
    return (g / g.sum()).to(dtype=like.dtype, device=like.device)


def ssim_map(x: Tensor, y: Tensor, window: int = SSIM_WINDOW, sigma: float = SSIM_SIGMA) -> Tensor:
    """Per-pixel SSIM of (B, C, H, W) images, identical to ``kornia.metrics.ssim(x, y, 11)`` (Gaussian
    window σ = 1.5, reflect border, max_val 1, eps 1e-12; equal to float64 round-off, tested).

    Why not call kornia: it filters the five local moments in five separate calls; stacking them into one
    grouped separable convolution is ~2× faster on CPU, and SSIM runs in every tracking iteration.
    """
    C = x.shape[1]
    k = _gaussian_1d(window, sigma, x)
    p = window // 2
    st = torch.cat([x, y, x * x, y * y, x * y], dim=1)
    n = st.shape[1]
    st = nn_f.pad(st, (p, p, p, p), mode="reflect")
    st = nn_f.conv2d(st, k.view(1, 1, 1, window).expand(n, 1, 1, window), groups=n)
    st = nn_f.conv2d(st, k.view(1, 1, window, 1).expand(n, 1, window, 1), groups=n)
    mx, my, mxx, myy, mxy = st.split(C, dim=1)
    mx2, my2, mxmy = mx * mx, my * my, mx * my
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    num = (2.0 * mxmy + c1) * (2.0 * (mxy - mxmy) + c2)
    den = (mx2 + my2 + c1) * ((mxx - mx2) + (myy - my2) + c2)
    return num / (den + 1e-12)


def ssim_dissimilarity(x: Tensor, y: Tensor, valid: Tensor | None = None, normalize: str = "all_pixels") -> Tensor:
    """``L_SSIM = ½(1 − SSIM(x, y))``, 11×11 Gaussian window, :func:`masked_mean` over valid pixels.

    The same map as kornia's ``ssim_loss`` (``clamp((1 − SSIM)/2, 0, 1)``): the ½ is applied once.
    """
    xb, squeeze = _batched(x)
    yb, _ = _batched(y)
    smap = torch.clamp((1.0 - ssim_map(xb, yb)) / 2.0, 0.0, 1.0)
    if squeeze:
        smap = smap[0]
    return masked_mean(smap, _as_mask(valid, smap), normalize)


def ssim_loss(render: Tensor, gt: Tensor, bitdepth: int, valid: Tensor | None = None,
              normalize: str = "all_pixels") -> Tensor:
    """Paper, Method: ``L_SSIM = ½(1 − SSIM(tonemap(I_R), tonemap(I_GT)))`` on the LDR-curve images.

    ``render`` is the exposure-corrected render (:func:`exposure_corrected_render`, unclamped by default);
    :func:`tonemap_for_ssim` clips it as the LDR extraction does: ``(clamp(x, 0, 1) + ε)^(1/2.2)`` for 16-bit,
    ``clamp(x, 0, 1)`` for 8-bit.
    """
    return ssim_dissimilarity(tonemap_for_ssim(render, bitdepth), tonemap_for_ssim(gt, bitdepth), valid, normalize)


def ssim_combination(l_photo: Tensor, l_ssim: Tensor, lam: float) -> Tensor:
    """Paper eqs. (totalloss), (mapping_loss): ``λ·L_SSIM + (1 − λ)·L_photo``, λ = 0.2."""
    return lam * l_ssim + (1.0 - lam) * l_photo


# --------------------------------------------------------------------------------------------------------
# photometric objectives


@dataclass
class PhotometricConfig:
    """Switches of the photometric term (the ``loss``, ``weighting``, ``ssim_term``, ``bitdepth`` groups).

    ``lam``: SSIM weight λ (paper 0.2). ``rgb_boundary_threshold`` (0.01), ``edge_threshold`` (1.1) and
    ``edge_eps`` (0.01, MonoGS ``image_gradient_mask`` eps): MonoGS's tracking masks. ``scharr_eps``,
    ``scharr_floor``: the paper's ε and δ_floor. ``tracking_alpha`` / ``mapping_alpha``: the RGB-D mix
    ``alpha·photo + (1 − alpha)·depth`` (MonoGS TUM/RGB-D config ``alpha: 0.9``, used by both
    ``get_loss_tracking_rgbd`` and ``get_loss_mapping_rgbd``). ``depth_opacity_threshold``: MonoGS tracking
    only scores depth where the rendered opacity > 0.95. ``isotropy_weight``: MonoGS backend, 10.
    ``clamp_render`` (``loss.clamp_render``, default off as MonoGS): clamp the exposure-corrected render to
    [0, 1] before the residual. ``normalize`` (``loss.normalize``): :func:`masked_mean`'s divisor,
    ``all_pixels`` (MonoGS) or ``kept_pixels``. The two thresholds arrive in the stream's units
    (``rawslam_exp.hdr.bitdepth.mask_thresholds``).
    """

    loss: str = "reinhard"
    weighting: str = "scharr"
    ssim_term: bool = True
    bitdepth: int = 16
    lam: float = 0.2
    rgb_boundary_threshold: float = 0.01
    edge_threshold: float = 1.1
    edge_eps: float = 0.01
    scharr_eps: float = 1e-6
    scharr_floor: float = 0.1
    tracking_alpha: float = 0.9
    mapping_alpha: float = 0.9
    depth_opacity_threshold: float = 0.95
    isotropy_weight: float = 10.0
    clamp_render: bool = False
    normalize: str = "all_pixels"
    #: how ``hdr.fused.photometric_target`` differentiates the cached term by default (``engine.photometric_backward``)
    backward: str = "kernel"

    def __post_init__(self):
        if self.loss not in PHOTOMETRIC_LOSSES:
            raise ValueError(f"loss: expected one of {sorted(PHOTOMETRIC_LOSSES)}, got {self.loss!r}")
        if self.weighting not in TRACKING_WEIGHTINGS:
            raise ValueError(f"weighting: expected one of {sorted(TRACKING_WEIGHTINGS)}, got {self.weighting!r}")
        if self.bitdepth not in (8, 16):
            raise ValueError(f"bitdepth: expected 8 or 16, got {self.bitdepth!r}")
        if self.normalize not in NORMALIZATIONS:
            raise ValueError(f"loss.normalize: expected one of {NORMALIZATIONS}, got {self.normalize!r}")
        self.ssim_term = bool(self.ssim_term)
        self.clamp_render = bool(self.clamp_render)


def _weighting_none(gt: Tensor, cfg: PhotometricConfig) -> tuple[Tensor, Tensor | None]:
    """``weighting=none``: MonoGS's masks only — RGB boundary mask ∧ binary Scharr edge mask, w = 1."""
    mask = rgb_boundary_mask(gt, cfg.rgb_boundary_threshold) & monogs_edge_mask(gt, cfg.edge_threshold, cfg.edge_eps)
    return mask, None


def _weighting_scharr(gt: Tensor, cfg: PhotometricConfig) -> tuple[Tensor, Tensor | None]:
    """``weighting=scharr``: the boundary mask stays; the paper's soft w(p) replaces the binary edge mask."""
    return rgb_boundary_mask(gt, cfg.rgb_boundary_threshold), scharr_weight(gt, cfg.scharr_eps, cfg.scharr_floor)


#: ``weighting=<name>`` → (gt, cfg) ↦ (bool mask (…, 1, H, W), weight (…, 1, H, W) or None for 1).
TRACKING_WEIGHTINGS: dict[str, Callable[[Tensor, PhotometricConfig], tuple[Tensor, Tensor | None]]] = {
    "none": _weighting_none,
    "scharr": _weighting_scharr,
}


def tracking_pixel_weights(gt: Tensor, cfg: PhotometricConfig, valid: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
    """Mask and weight of the tracking term for one GT frame: compute once per frame and pass them to
    :func:`tracking_photometric_loss` as ``pixel_weights`` (MonoGS computes its mask once per frame too)."""
    mask, w = TRACKING_WEIGHTINGS[cfg.weighting](gt, cfg)
    v = _as_mask(valid, mask)
    if v is not None:
        mask = mask & v
    return mask, w


def pixel_weight_stats(mask: Tensor, weight: Tensor | None) -> tuple[float, float]:
    """The tracking stats of a mask and weight: ``masked_fraction`` (kept pixels / all pixels) and
    ``mean_weight`` (mean w over the kept pixels; 1 when w is None)."""
    with torch.no_grad():
        n_kept = mask.sum()
        mean_w = (weight * mask).sum() / n_kept.clamp_min(1) if weight is not None else torch.ones(())
        return float(n_kept) / float(mask[..., 0:1, :, :].numel()), float(mean_w)


def _with_ssim(l_photo: Tensor, x: Tensor, gt: Tensor, cfg: PhotometricConfig, valid) -> tuple[Tensor, Tensor | None]:
    """:func:`ssim_combination` with the SSIM term on; plain L_photo with it off (no (1 − λ) factor,
    so ``ssim_term=false`` is exactly MonoGS's colour term — DESIGN.md weights the photometric part by
    (1 − λ) only together with the SSIM term)."""
    if not cfg.ssim_term:
        return l_photo, None
    l_ssim = ssim_loss(x, gt, cfg.bitdepth, valid, cfg.normalize)
    return ssim_combination(l_photo, l_ssim, cfg.lam), l_ssim


def tracking_photometric_loss(
    render: Tensor,
    gt: Tensor,
    *,
    cfg: PhotometricConfig,
    a,
    b,
    opacity: Tensor | None = None,
    valid: Tensor | None = None,
    pixel_weights: tuple[Tensor, Tensor | None] | None = None,
    target: PhotometricTarget | None = None,
) -> tuple[Tensor, dict]:
    """Paper eq. (totalloss): ``L_T^pho = λ·L_SSIM + (1 − λ)·Σ_p w(p)·L_1-Reinhard(p)``.

    Order: exposure affine → (clamp [0, 1] with ``cfg.clamp_render``) → T (``loss``) → ``|T(x) − T(I_GT)|`` →
    × rendered opacity (MonoGS ``get_loss_tracking_rgb``: ``opacity * |image·mask − gt·mask|``; opacity is not
    detached there either) → mask (``valid`` ∧ weighting mask) and weight → :func:`masked_mean`. The weighted
    sum Σ m·w·r is divided by all pixels (MonoGS) or by Σ m (``kept_pixels``), so the term scales with mean(w)
    — and, with all pixels, the kept fraction — against the depth term: ``stats`` logs both.

    ``pixel_weights``: precomputed :func:`tracking_pixel_weights` (else computed here from ``gt``); pass
    ``valid`` to that function then — here it only restricts the SSIM term when weights are given.
    Returns ``(loss, stats)``, stats = ``masked_fraction`` (kept pixels / all pixels), ``mean_weight``
    (mean w over kept pixels; 1 for ``weighting=none``), ``l_photo`` and ``l_ssim`` (½(1 − SSIM), NaN-free,
    None when the SSIM term is off), as floats.

    ``target`` (:func:`rawslam_exp.hdr.fused.photometric_target` of ``gt``, built once per frame with that
    frame's mask, weight and SSIM mask): the same term with the GT half computed once (``hdr.fused``; equal to
    this function's bit for bit with the default autograd backward, to float rounding with the analytic one —
    ``tests/test_fused_loss.py``); ``pixel_weights`` and ``valid``, when given, replace the target's mask and
    weight, and its SSIM mask.
    """
    if target is not None:
        loss, l_photo, l_ssim = target.photometric_of_render(render, a, b, opacity=opacity,
                                                             pixel_weights=pixel_weights, ssim_mask=valid)
        if pixel_weights is None:
            frac, mean_w = target.masked_fraction, target.mean_weight
        else:
            frac, mean_w = pixel_weight_stats(*pixel_weights)
    else:
        x = exposure_corrected_render(render, a, b, cfg.clamp_render)
        mask, w = pixel_weights if pixel_weights is not None else tracking_pixel_weights(gt, cfg, valid)
        l_photo = PHOTOMETRIC_LOSSES[cfg.loss](x, gt, mask, opacity=opacity, weight=w, normalize=cfg.normalize)
        loss, l_ssim = _with_ssim(l_photo, x, gt, cfg, valid)
        frac, mean_w = pixel_weight_stats(mask, w)
    stats = {"masked_fraction": frac, "mean_weight": mean_w, "l_photo": float(l_photo.detach()),
             "l_ssim": None if l_ssim is None else float(l_ssim.detach())}
    return loss, stats


def mapping_photometric_loss(
    render: Tensor, gt: Tensor, *, cfg: PhotometricConfig, a, b, valid: Tensor | None = None,
    target: PhotometricTarget | None = None,
) -> tuple[Tensor, dict]:
    """Paper eq. (mapping_loss): ``L_M^pho = λ·L_SSIM + (1 − λ)·L_1-Reinhard`` — no weighting, no opacity,
    no mask beyond ``valid`` (MonoGS's mapping also masks by the RGB boundary mask: pass
    ``valid=rgb_boundary_mask(gt)`` to reproduce it). Same order as tracking; exposure a, b as the
    keyframe's (MonoGS skips the affine in its initial map optimisation: pass a = b = 0).

    ``target``: the fused path (as :func:`tracking_photometric_loss`), built with ``mask = ssim_mask = valid``
    and no weight; ``valid`` is then the target's and must not be passed again.
    """
    if target is not None:
        if valid is not None:
            raise ValueError("mapping_photometric_loss: with a target, valid is the target's mask (pass one, not both)")
        if target.weight is not None:
            raise ValueError("mapping_photometric_loss: the mapping term has no pixel weight; the target has one")
        loss, l_photo, l_ssim = target.photometric_of_render(render, a, b)
        frac = target.masked_fraction
    else:
        x = exposure_corrected_render(render, a, b, cfg.clamp_render)
        v = _as_mask(valid, x)
        l_photo = PHOTOMETRIC_LOSSES[cfg.loss](x, gt, v, normalize=cfg.normalize)
        loss, l_ssim = _with_ssim(l_photo, x, gt, cfg, valid)
        with torch.no_grad():
            frac = 1.0 if v is None else float(v.sum()) / float(v[..., 0:1, :, :].numel())
    stats = {"masked_fraction": frac, "mean_weight": 1.0, "l_photo": float(l_photo.detach()),
             "l_ssim": None if l_ssim is None else float(l_ssim.detach())}
    return loss, stats


def depth_l1(render_depth: Tensor, gt_depth: Tensor, mask: Tensor | None = None,
             normalize: str = "all_pixels") -> Tensor:
    """``Σ m·|D_R − D_GT|`` over valid GT depth ``m`` (``gt > 0``, ∧ ``mask`` when given), divided by all pixels
    (``normalize="all_pixels"``: MonoGS multiplies both depths by its mask and averages over all pixels) or by
    the kept ones (``"kept_pixels"``). MonoGS tests ``gt > 0.01``, ours ``gt > 0``. Shapes (H, W) or (1, H, W).
    """
    rd = render_depth.reshape(gt_depth.shape) if render_depth.numel() == gt_depth.numel() else render_depth
    valid = gt_depth > 0
    if mask is not None:
        valid = valid & mask.to(torch.bool).reshape(valid.shape)
    diff = torch.abs(rd - gt_depth)
    return masked_mean(diff[None] if diff.ndim == 2 else diff, valid[None] if valid.ndim == 2 else valid, normalize)


def tracking_loss(
    render: Tensor,
    render_depth: Tensor,
    gt: Tensor,
    gt_depth: Tensor,
    *,
    cfg: PhotometricConfig,
    a,
    b,
    opacity: Tensor,
    valid: Tensor | None = None,
    pixel_weights: tuple[Tensor, Tensor | None] | None = None,
    target: PhotometricTarget | None = None,
) -> tuple[Tensor, dict]:
    """MonoGS ``get_loss_tracking_rgbd``: ``alpha·L_T^pho + (1 − alpha)·L1_depth``, alpha = 0.9.

    The depth residual is scored where GT depth is valid and the rendered opacity > 0.95 (MonoGS
    ``opacity_mask``). Stats add ``l_depth`` and ``loss``.

    With a ``target`` whose backward is ``kernel`` and neither ``valid`` nor ``pixel_weights`` (the MonoGS backbone's
    tracking loop) the whole objective is one autograd node (``hdr.fused.TrackingKernel``): the same values and
    gradients as the composition below, bit for bit in float32 (``tests/test_fused_loss.py``).
    """
    if (target is not None and valid is None and pixel_weights is None
            and target.fuses_tracking(cfg, render_depth, gt_depth)):
        loss, l_photo, l_ssim, l_depth = target.tracking_loss_of_render(render, render_depth, opacity, gt_depth, a, b)
        return loss, target.tracking_stats(loss.detach(), l_photo, l_ssim, l_depth)
    photo, stats = tracking_photometric_loss(render, gt, cfg=cfg, a=a, b=b, opacity=opacity, valid=valid,
                                             pixel_weights=pixel_weights, target=target)
    op_mask = opacity.detach().reshape(gt_depth.shape) > cfg.depth_opacity_threshold
    l_depth = depth_l1(render_depth, gt_depth, op_mask, cfg.normalize)
    loss = cfg.tracking_alpha * photo + (1.0 - cfg.tracking_alpha) * l_depth
    stats["l_depth"] = float(l_depth.detach())
    stats["loss"] = float(loss.detach())
    return loss, stats


def mapping_loss(
    render: Tensor,
    render_depth: Tensor,
    gt: Tensor,
    gt_depth: Tensor,
    *,
    cfg: PhotometricConfig,
    a,
    b,
    valid: Tensor | None = None,
    isotropy: Tensor | None = None,
    target: PhotometricTarget | None = None,
) -> tuple[Tensor, dict]:
    """MonoGS ``get_loss_mapping_rgbd``: ``alpha·L_M^pho + (1 − alpha)·L1_depth`` (alpha = 0.9), plus
    ``isotropy_weight · isotropy`` (10 × ``GaussianMap.isotropy_loss()``) when ``isotropy`` is given.

    MonoGS sums the per-view mapping losses of an iteration and adds the isotropy term once: pass
    ``isotropy`` for one view only, or add ``cfg.isotropy_weight * map.isotropy_loss()`` yourself.
    """
    photo, stats = mapping_photometric_loss(render, gt, cfg=cfg, a=a, b=b, valid=valid, target=target)
    l_depth = depth_l1(render_depth, gt_depth, normalize=cfg.normalize)
    loss = cfg.mapping_alpha * photo + (1.0 - cfg.mapping_alpha) * l_depth
    if isotropy is not None:
        loss = loss + cfg.isotropy_weight * isotropy
        stats["l_isotropy"] = float(isotropy.detach())
    stats["l_depth"] = float(l_depth.detach())
    stats["loss"] = float(loss.detach())
    return loss, stats
