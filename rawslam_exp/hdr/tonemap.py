"""Pixel-wise transforms of the photometric term (paper, Method: "Loss function" and "Tracking and Mapping
Photometric Objectives"): the per-frame exposure affine, the Reinhard operator and the SSIM tonemap."""
from __future__ import annotations

import torch
from torch import Tensor

#: Offset inside the SSIM tonemap so its derivative at 0, (1/2.2)·ε^(1/2.2 − 1), stays finite (≈ 1.9e3).
TONEMAP_EPS = 1e-6

#: Exponent of the LDR extraction curve the paper applies before SSIM (gamma 2.2).
SSIM_GAMMA = 2.2


def _per_channel(v: Tensor | float, like: Tensor) -> Tensor:
    """Scalar, (1,) or per-channel (C,) exposure parameter → broadcastable against (..., C, H, W)."""
    v = torch.as_tensor(v, dtype=like.dtype, device=like.device)
    if v.ndim == 1 and v.numel() > 1:
        v = v.view(-1, 1, 1)
    return v


def exposure_affine(img: Tensor, a: Tensor | float, b: Tensor | float) -> Tensor:
    """MonoGS per-frame affine brightness model: ``I_ab = exp(a)·I + b`` (MonoGS ``get_loss_tracking``).

    ``a``, ``b``: scalars, (1,) or per-channel (C,) tensors (the frame's trainable exposure parameters).
    """
    return torch.exp(_per_channel(a, img)) * img + _per_channel(b, img)


def reinhard(x: Tensor) -> Tensor:
    """Paper, Method (Loss function): Reinhard operator ``T(x) = x / (1 + x)``, ``T'(x) = 1 / (1 + x)²``."""
    return x / (1.0 + x)


def tonemap_for_ssim(x: Tensor, bitdepth: int, eps: float = TONEMAP_EPS) -> Tensor:
    """Paper, Method (Tracking and Mapping Photometric Objectives): the LDR curve applied before SSIM.

    16-bit (linear radiance): ``(clamp(x, 0, 1) + ε)^(1/2.2)``, ε = 1e-6 so the gradient at 0 is finite;
    8-bit (already gamma-encoded): ``clamp(x, 0, 1)``. Both clip as the LDR extraction does, so SSIM sees an
    LDR image even though the photometric residual takes the render unclamped (``loss.clamp_render=false``).
    """
    if bitdepth == 16:
        return (torch.clamp(x, 0.0, 1.0) + eps) ** (1.0 / SSIM_GAMMA)
    if bitdepth == 8:
        return torch.clamp(x, 0.0, 1.0)
    raise ValueError(f"bitdepth: expected 8 or 16, got {bitdepth!r}")
