"""SE(3) helpers for camera poses (torch, differentiable).

Convention (MonoGS): a pose increment ``tau = (rho, phi)`` (translation part first, then rotation, both
3-vectors) is applied by left-multiplying the world-to-camera matrix: ``w2c' = exp(tau^) @ w2c``.
"""
from __future__ import annotations

import math

import numpy as np
import torch

__all__ = ["skew", "so3_exp", "se3_exp", "se3_exp_analytic", "se3_exp_and_jacobian", "apply_pose_delta", "c2w_to_w2c",
           "w2c_to_c2w"]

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


# so(3) generators: [e_k]x
_GEN = np.zeros((3, 3, 3))
_GEN[0, 2, 1], _GEN[0, 1, 2] = 1.0, -1.0
_GEN[1, 0, 2], _GEN[1, 2, 0] = 1.0, -1.0
_GEN[2, 1, 0], _GEN[2, 0, 1] = 1.0, -1.0


def _coeffs_and_slopes(x: float) -> tuple[float, float, float, float, float, float]:
    """:func:`_rodrigues_coeffs` A, B, C at θ² = x (float64, the same Taylor switch) and their x-derivatives."""
    if x < _SMALL_THETA2[torch.float64]:
        a = 1 - x / 6 * (1 - x / 20 * (1 - x / 42))
        b = 0.5 * (1 - x / 12 * (1 - x / 30 * (1 - x / 56)))
        c = (1 - x / 20 * (1 - x / 42 * (1 - x / 72))) / 6
        da = -1 / 6 + x / 60 - x * x / 1680
        db = -1 / 24 + x / 360 - x * x / 13440
        dc = -1 / 120 + x / 2520 - x * x / 120960
        return a, b, c, da, db, dc
    t = math.sqrt(x)
    s, co = math.sin(t), math.cos(t)
    a, b, c = s / t, (1 - co) / x, (t - s) / (x * t)
    da = (t * co - s) / (2 * x * t)
    db = (t * s - 2 * (1 - co)) / (2 * x * x)
    dc = ((1 - co) * t - 3 * (t - s)) / (2 * x * x * t)
    return a, b, c, da, db, dc


def _se3_exp_f64(v: np.ndarray, jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """exp of the twist ``v`` (6,) = (ρ, φ) in float64 NumPy (:func:`se3_exp`'s coefficients and Taylor switch),
    and with ``jacobian`` its (6, 16) Jacobian. At v = 0 (where the backbones evaluate: they fold the increment
    after every step) both are constants, I and the generators, returned without computing them — the same
    numbers the general formula gives there (A = 1, W = 0, ρ = 0)."""
    if not v.any():
        return _EYE4, (_JAC0 if jacobian else None)
    rho, phi = v[:3], v[3:]
    W = _skew_f64(phi)
    W2 = W @ W
    a, b, c, da, db, dc = _coeffs_and_slopes(float(phi @ phi))
    eye = np.eye(3)
    R = eye + a * W + b * W2
    V = eye + b * W + c * W2
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, V @ rho
    if not jacobian:
        return T, None
    J = np.zeros((6, 4, 4))
    J[:3, :3, 3] = V.T  # ∂t/∂ρ_k = V e_k
    for k in range(3):
        E = _GEN[k]
        dx = 2.0 * phi[k]
        dW2 = E @ W + W @ E
        J[3 + k, :3, :3] = da * dx * W + a * E + db * dx * W2 + b * dW2
        J[3 + k, :3, 3] = (db * dx * W + b * E + dc * dx * W2 + c * dW2) @ rho
    return T, J.reshape(6, 16)


_EYE4 = np.eye(4)
_JAC0 = np.zeros((6, 4, 4))
_JAC0[:3, :3, 3] = np.eye(3)
_JAC0[3:, :3, :3] = _GEN
_JAC0 = _JAC0.reshape(6, 16)
_EYE4.flags.writeable = _JAC0.flags.writeable = False


def _skew_f64(phi: np.ndarray) -> np.ndarray:
    """``[φ]x`` (3, 3) in float64 NumPy: ``Σ_k φ_k [e_k]x`` (the generators ``_GEN``) written out. Each entry
    of that sum has one non-zero term, so the entries are the same numbers (a zero's sign aside, which no
    product with the matrix keeps)."""
    p0, p1, p2 = float(phi[0]), float(phi[1]), float(phi[2])
    return np.array([[0.0, -p2, p1], [p2, 0.0, -p0], [-p1, p0, 0.0]])


_NUMPY_OF = {torch.float32: np.float32, torch.float64: np.float64}


def _se3_exp_in_dtype(tau: torch.Tensor, jacobian: bool) -> tuple[torch.Tensor, np.ndarray | None]:
    """:func:`_se3_exp_f64` of ``tau``, the matrix cast back to ``tau``'s dtype and device (one rounding).

    A float32 / float64 CPU ``tau`` is converted by NumPy (both casts exact or round-to-nearest, as torch's
    ``.to`` does): two fewer torch ops per pose fold, which run once per tracking iteration (issue 14)."""
    t = tau.detach()
    np_dtype = _NUMPY_OF.get(t.dtype) if t.device.type == "cpu" else None
    if np_dtype is None:
        T, jac = _se3_exp_f64(t.to("cpu", torch.float64).numpy(), jacobian=jacobian)
        return torch.from_numpy(T.copy()).to(device=tau.device, dtype=tau.dtype), jac
    T, jac = _se3_exp_f64(t.numpy().astype(np.float64), jacobian=jacobian)
    return torch.from_numpy(T.astype(np_dtype)), jac


class _SE3ExpAnalytic(torch.autograd.Function):
    """:func:`se3_exp` with its 4×4×6 Jacobian written out (float64 NumPy on six numbers): the autograd graph of
    the Rodrigues formula is ~300 tiny torch ops per pose per iteration, more than 1 ms on a CPU."""

    @staticmethod
    def forward(ctx, tau: torch.Tensor) -> torch.Tensor:
        # no Jacobian when nothing will differentiate it
        T, ctx.jac = _se3_exp_in_dtype(tau, jacobian=ctx.needs_input_grad[0])
        return T

    @staticmethod
    def backward(ctx, g: torch.Tensor) -> torch.Tensor:
        gt = ctx.jac @ g.detach().to("cpu", torch.float64).numpy().reshape(16)
        return torch.from_numpy(gt).to(device=g.device, dtype=g.dtype)


def se3_exp_and_jacobian(tau: torch.Tensor) -> tuple[torch.Tensor, np.ndarray]:
    """exp of the increment ``tau`` (6,) in its dtype and the (6, 16) float64 Jacobian, computed as
    :func:`se3_exp_analytic`'s forward computes them (for a caller that applies the chain rule itself: the
    MonoGS tracking step without autograd, ``backbones.base.FusedTrackingStep``)."""
    return _se3_exp_in_dtype(tau, jacobian=True)


def se3_exp_analytic(tau: torch.Tensor) -> torch.Tensor:
    """:func:`se3_exp` (same Rodrigues coefficients and Taylor switch, evaluated in float64 and cast back), one
    autograd node with the analytic Jacobian; equal to :func:`se3_exp` to float rounding (``tests/test_camera.py``)."""
    if tau.shape != (6,):
        raise ValueError(f"se3_exp: tau must have shape (6,), got {tuple(tau.shape)}")
    if not (tau.requires_grad and torch.is_grad_enabled()):
        # nothing to differentiate (folding an increment into a pose): the node's forward without the node, whose
        # ``Function.apply`` costs ~65 µs of Python per call, more than the exponential itself (issue 14)
        return _se3_exp_in_dtype(tau, jacobian=False)[0]
    return _SE3ExpAnalytic.apply(tau)


def apply_pose_delta(w2c: torch.Tensor, tau: torch.Tensor, *, analytic: bool = False) -> torch.Tensor:
    """MonoGS update: ``se3_exp(tau) @ w2c`` (increment left-multiplied on world-to-camera).

    ``analytic=True``: through :func:`se3_exp_analytic` (one autograd node, for a pose evaluated in every
    optimiser iteration, and for folding an increment into a pose: float64 NumPy instead of ~300 torch ops). At
    tau = 0 — where the backbones evaluate, folding the increment after every step — its value and gradient
    equal :func:`se3_exp`'s bit for bit; elsewhere to float rounding (it computes in float64)."""
    return (se3_exp_analytic if analytic else se3_exp)(tau.to(w2c.dtype)) @ w2c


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
