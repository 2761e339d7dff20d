"""Rendering metrics: tonemapping for evaluation, PSNR, SSIM, PSNR-µ, the evaluated frames.

Paper, supplementary "Evaluation details" (``sec:evaldetails``); ``../shared/DESIGN.md``, "Evaluation".
Images are channel-first ``(3, H, W)`` (or ``(B, 3, H, W)``) on the loader's fixed scale (8-bit / 255,
16-bit / 65535); numpy arrays are accepted and converted. Renders are evaluated WITHOUT the exposure affine
``exp(a)·I + b``: the caller passes the raw render, so the metric sees the map's radiance, not a per-frame
brightness fit.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np
import torch

PERCENTILE = 99.0  # the white level: this percentile of the image …
PERCENTILE_TARGET = 0.98  # … maps to this value before the sRGB curve
MU = 5000.0  # PSNR-µ compression (paper, Eq. mulaw)
#: Per-frame PSNR / PSNR-µ cap before averaging (dB): the MSE floored at 1e-10. A frame rendered identical
#: to its GT (MSE 0, PSNR inf) would otherwise make the run's mean infinite; 100 dB is far above any real
#: render (20–50 dB) yet finite, the usual way of keeping a mean of PSNRs defined (issue 15, item 10).
PSNR_MAX_DB = 100.0


def _t(x) -> torch.Tensor:
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x))
    return t if t.is_floating_point() else t.to(torch.float32)


def _percentile(x: torch.Tensor, q: float) -> torch.Tensor:
    """numpy's default (linear) percentile of all values; ``torch.quantile`` refuses > 16M elements."""
    flat = x.detach().reshape(-1)
    pos = (flat.numel() - 1) * q / 100.0
    lo, hi = math.floor(pos), math.ceil(pos)
    v_lo = torch.kthvalue(flat, lo + 1).values
    v_hi = v_lo if hi == lo else torch.kthvalue(flat, hi + 1).values
    return v_lo + (v_hi - v_lo) * (pos - lo)


def srgb_oetf(x: torch.Tensor) -> torch.Tensor:
    """Piecewise sRGB curve (IEC 61966-2-1): ``12.92·x`` for ``x ≤ 0.0031308``, else ``1.055·x^(1/2.4) − 0.055``."""
    x = _t(x)
    return torch.where(x <= 0.0031308, 12.92 * x, 1.055 * x.clamp_min(0.0031308) ** (1.0 / 2.4) - 0.055)


def tonemap_for_eval(img, bitdepth: int) -> torch.Tensor:
    """Display-referred image for PSNR / SSIM / LPIPS (paper, "Tonemapped metrics").

    16-bit (HDR): scale the image so its own 99th percentile (over all pixels and channels) maps to 0.98,
    clamp to [0, 1], apply ``srgb_oetf``. Each image uses its own percentile, render and GT alike. An image
    whose percentile is ≤ 0 (nearly black) is left unscaled rather than divided by zero.
    8-bit (LDR): identity — LDR runs are compared directly, already gamma-encoded.
    """
    x = _t(img)
    if bitdepth == 8:
        return x
    if bitdepth != 16:
        raise ValueError(f"bitdepth: expected 8 or 16, got {bitdepth!r}")
    if x.ndim == 4:  # a batch: each image its own white level
        return torch.stack([tonemap_for_eval(xi, bitdepth) for xi in x])
    p = _percentile(x, PERCENTILE)
    scale = PERCENTILE_TARGET / p if float(p) > 0 else torch.ones((), dtype=x.dtype)
    return srgb_oetf((x * scale).clamp(0.0, 1.0))


def psnr(a, b, valid=None) -> float:
    """``PSNR = 10·log10(1 / MSE)`` on [0, 1] images (data range 1), MSE over the ``valid`` elements.

    ``valid`` is a boolean mask broadcastable to the images (e.g. ``(H, W)`` or per channel); ``inf`` when
    identical. Raises ``ValueError`` when no element is valid.
    """
    a, b = _t(a).double(), _t(b).double()
    if a.shape != b.shape:
        raise ValueError(f"psnr: shapes differ {tuple(a.shape)} vs {tuple(b.shape)}")
    sq = (a - b) ** 2
    if valid is not None:
        m = valid if isinstance(valid, torch.Tensor) else torch.as_tensor(np.asarray(valid))
        sq = sq[torch.broadcast_to(m.bool(), sq.shape)]
    if sq.numel() == 0:
        raise ValueError("psnr: no valid pixels")
    mse = float(sq.mean())
    return math.inf if mse == 0.0 else 10.0 * math.log10(1.0 / mse)


def capped(db: float, max_db: float = PSNR_MAX_DB) -> float:
    """A per-frame PSNR capped at ``max_db`` (an identical frame's inf becomes ``max_db``), see ``PSNR_MAX_DB``."""
    return min(float(db), float(max_db))


def ssim(a, b) -> float:
    """Mean SSIM (Gaussian window 11, σ 1.5, data range 1) via ``kornia.metrics.ssim``.

    kornia pads with reflection; MonoGS's (3DGS) ``ssim`` zero-pads, so borders differ slightly.
    """
    import kornia

    a, b = _t(a).float(), _t(b).float()
    if a.shape != b.shape:
        raise ValueError(f"ssim: shapes differ {tuple(a.shape)} vs {tuple(b.shape)}")
    if a.ndim == 3:
        a, b = a[None], b[None]
    return float(kornia.metrics.ssim(a, b, window_size=11, max_val=1.0).mean())


def mu_law(x, mu: float = MU) -> torch.Tensor:
    """``T_µ(x) = log(1 + µx) / log(1 + µ)`` (paper, Eq. mulaw), µ = 5000."""
    x = _t(x)
    return torch.log1p(mu * x) / math.log1p(mu)


def psnr_mu(render_linear, gt_linear, mu: float = MU, valid=None) -> float:
    """PSNR-µ: ``psnr(T_µ(clamp(I_R)), T_µ(clamp(I_GT)))`` on linear radiance (paper, "PSNR-µ").

    Both inputs are on the fixed global scale set at loading (16-bit / 65535), clamped to [0, 1]; NO
    per-frame or per-scene rescaling, since ``T_µ`` is not scale invariant. Meaningful for 16-bit runs;
    the caller decides when to compute it.
    """
    r = mu_law(_t(render_linear).double().clamp(0.0, 1.0), mu)
    g = mu_law(_t(gt_linear).double().clamp(0.0, 1.0), mu)
    return psnr(r, g, valid)


def eval_frame_indices(n_frames: int, keyframe_indices: Sequence[int], every: int = 5) -> list[int]:
    """Frames whose renders are scored: every ``every``-th frame that is not a keyframe.

    Reproduces MonoGS ``utils/eval_utils.py::eval_rendering`` (muskie82/MonoGS): ``interval = 5``,
    ``for idx in range(0, end_idx, interval): if idx in kf_indices: continue`` with
    ``end_idx = len(frames) - 1`` (its ``iteration == "final" or "before_opt"`` is always true), so the last
    frame is never scored even when it falls on the interval.
    """
    if every < 1:
        raise ValueError(f"every: expected ≥ 1, got {every}")
    kf = {int(i) for i in keyframe_indices}
    return [i for i in range(0, n_frames - 1, every) if i not in kf]


def rendering_metrics(renders: Sequence, gts: Sequence, bitdepth: int, radiance: Sequence | None = None, *,
                      lpips: Callable | None = None, mask_zero_gt: bool = True) -> dict[str, float]:
    """Per-frame rendering metrics averaged over the given frames (MonoGS averages per-frame PSNR too,
    ``np.mean(psnr_array)``, rather than pooling the MSE).

    ``renders``/``gts``: linear images on the loader's scale, renders without the exposure affine, clamped to
    [0, 1] (as MonoGS clamps). ``psnr``, ``ssim`` (and ``lpips`` when a scorer is passed, see
    ``eval.lpips.load_lpips``) on ``tonemap_for_eval`` images; PSNR over GT elements > 0 when
    ``mask_zero_gt`` (MonoGS's ``mask = gt_image > 0``), SSIM and LPIPS over the full image.
    16-bit: ``psnr_mu`` on the linear images; ``psnr_mu_clean`` against ``radiance`` (noise-free radiance
    of synthetic scenes) when given. Each frame's PSNR and PSNR-µ is capped at ``PSNR_MAX_DB`` (100 dB) before
    the mean, so one frame identical to its GT (PSNR inf) cannot make the mean infinite.
    """
    if len(renders) != len(gts):
        raise ValueError(f"rendering_metrics: {len(renders)} renders vs {len(gts)} ground-truth images")
    if not len(renders):
        raise ValueError("rendering_metrics: no frames to evaluate")
    if radiance is not None and len(radiance) != len(gts):
        raise ValueError(f"rendering_metrics: {len(radiance)} radiance images vs {len(gts)} frames")
    acc: dict[str, list[float]] = {"psnr": [], "ssim": []}
    if lpips is not None:
        acc["lpips"] = []
    if bitdepth == 16:
        acc["psnr_mu"] = []
        if radiance is not None:
            acc["psnr_mu_clean"] = []
    with torch.no_grad():
        for i, (r, g) in enumerate(zip(renders, gts)):
            r, g = _t(r).clamp(0.0, 1.0), _t(g).clamp(0.0, 1.0)
            rt, gt_ = tonemap_for_eval(r, bitdepth), tonemap_for_eval(g, bitdepth)
            acc["psnr"].append(capped(psnr(rt, gt_, gt_ > 0 if mask_zero_gt else None)))
            acc["ssim"].append(ssim(rt, gt_))
            if lpips is not None:
                acc["lpips"].append(float(lpips(rt, gt_)))
            if bitdepth == 16:
                acc["psnr_mu"].append(capped(psnr_mu(r, g)))
                if radiance is not None:
                    acc["psnr_mu_clean"].append(capped(psnr_mu(r, radiance[i])))
    return {k: float(np.mean(v)) for k, v in acc.items()}
