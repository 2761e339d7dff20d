"""SE(3) helpers for camera poses (torch, differentiable).

Convention (MonoGS): a pose increment ``tau = (rho, phi)`` (translation part first, then rotation, both
3-vectors) is applied by left-multiplying the world-to-camera matrix: ``w2c' = exp(tau^) @ w2c``.
"""
from __future__ import annotations

import torch

__all__ = ["skew", "so3_exp", "se3_exp", "apply_pose_delta", "c2w_to_w2c", "w2c_to_c2w"]

# Below these squared angles the Rodrigues coefficients use their Taylor series (to θ⁶): that avoids 0/0
# at θ = 0 and the cancellation in 1 − cos θ and θ − sin θ, which in float32 is large for small θ. The
# truncation error at the switch is < 1e-15 (float64, θ² = 1e-2) and < 1e-9 (float32, θ² = 0.1).
_SMALL_THETA2 = {torch.float64: 1e-2, torch.float32: 0.1}


def skew(v: torch.Tensor) -> torch.Tensor:
    """(3,) → (3, 3) cross-product matrix ``[v]_x``."""
    z = v.new_zeros(())
    return torch.stack([
        torch.stack([z, -v[2], v[1]]),
        torch.stack([v[2], z, -v[0]]),
        torch.stack([-v[1], v[0], z]),
    ])


def _rodrigues_coeffs(theta2: torch.Tensor):
    """A = sin θ/θ, B = (1 − cos θ)/θ², C = (θ − sin θ)/θ³ with a Taylor branch near θ = 0.

    The large-angle branch is evaluated on a safe θ² so that its (discarded) gradient stays finite.
    """
    small = theta2 < _SMALL_THETA2.get(theta2.dtype, 0.1)
    t2 = torch.where(small, torch.ones_like(theta2), theta2)
    t = torch.sqrt(t2)
    s, c = torch.sin(t), torch.cos(t)
    a_big, b_big, c_big = s / t, (1 - c) / t2, (t - s) / (t2 * t)
    x = theta2
    a_small = 1 - x / 6 * (1 - x / 20 * (1 - x / 42))
    b_small = 0.5 * (1 - x / 12 * (1 - x / 30 * (1 - x / 56)))
    c_small = (1 - x / 20 * (1 - x / 42 * (1 - x / 72))) / 6
    return (torch.where(small, a_small, a_big), torch.where(small, b_small, b_big),
            torch.where(small, c_small, c_big))


def so3_exp(phi: torch.Tensor) -> torch.Tensor:
    """(3,) axis-angle → (3, 3) rotation, ``R = I + A[φ]x + B[φ]x²``."""
    W = skew(phi)
    A, B, _ = _rodrigues_coeffs((phi * phi).sum())
    eye = torch.eye(3, dtype=phi.dtype, device=phi.device)
    return eye + A * W + B * (W @ W)


def se3_exp(tau: torch.Tensor) -> torch.Tensor:
    """(6,) twist ``(rho, phi)`` → (4, 4) SE(3) matrix, equal to ``matrix_exp([[φ]x, ρ], [0, 0]])``.

    ``R = I + A W + B W²``, ``t = V ρ`` with ``V = I + B W + C W²``; differentiable and finite at tau = 0.
    """
    if tau.shape != (6,):
        raise ValueError(f"se3_exp: tau must have shape (6,), got {tuple(tau.shape)}")
    rho, phi = tau[:3], tau[3:]
    W = skew(phi)
    W2 = W @ W
    A, B, C = _rodrigues_coeffs((phi * phi).sum())
    eye = torch.eye(3, dtype=tau.dtype, device=tau.device)
    R = eye + A * W + B * W2
    V = eye + B * W + C * W2
    t = V @ rho
    top = torch.cat([R, t[:, None]], dim=1)
    bottom = torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=tau.dtype, device=tau.device)
    return torch.cat([top, bottom], dim=0)


def apply_pose_delta(w2c: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """MonoGS update: ``se3_exp(tau) @ w2c`` (increment left-multiplied on world-to-camera)."""
    return se3_exp(tau.to(w2c.dtype)) @ w2c


def c2w_to_w2c(c2w: torch.Tensor) -> torch.Tensor:
    """Invert a rigid (…, 4, 4) camera-to-world matrix without a general inverse: ``[Rᵀ, −Rᵀt]``."""
    R = c2w[..., :3, :3]
    t = c2w[..., :3, 3:]
    Rt = R.transpose(-1, -2)
    out = torch.zeros_like(c2w)
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -Rt @ t
    out[..., 3, 3] = 1
    return out


def w2c_to_c2w(w2c: torch.Tensor) -> torch.Tensor:
    """Invert a rigid (…, 4, 4) world-to-camera matrix (same formula: the rigid inverse)."""
    return c2w_to_w2c(w2c)
