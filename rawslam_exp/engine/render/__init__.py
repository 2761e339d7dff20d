"""Differentiable Gaussian rasterizer: one interface, two implementations.

``impl="fast"``: fused numba CPU kernel with a hand-written backward (``fast.py``);
``impl="reference"``: readable pure-PyTorch version, any device, autograd backward (``reference.py``).
``profile.profiling()``: per-phase timing of the iterations around it (``bench slam --profile``).
Both follow the same conventions (documented in ``reference.py``) and agree to float rounding.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import torch

from . import profile as render_profile

__all__ = ["rasterize", "RenderOutput", "IMPLS"]

log = logging.getLogger(__name__)
IMPLS = ("fast", "reference")
_warned_cuda = False


@dataclass
class RenderOutput:
    """Result of one render.

    color (3, H, W) linear radiance ``Σ w_i c_i + T_N·background``; depth (1, H, W) ``Σ w_i z_i``
    (MonoGS style, not normalised by alpha); alpha (1, H, W) accumulated opacity ``1 − T_N``;
    visible (N,) bool, the Gaussians that passed culling ("radii > 0"), for densification and pruning;
    n_rendered: number of visible Gaussians.
    """

    color: torch.Tensor
    depth: torch.Tensor
    alpha: torch.Tensor
    visible: torch.Tensor

    @property
    def n_rendered(self) -> int:
        return int(self.visible.sum())


def rasterize(means: torch.Tensor, quats: torch.Tensor, scales: torch.Tensor, opacities: torch.Tensor,
              colors: torch.Tensor, w2c: torch.Tensor, K: torch.Tensor, width: int, height: int, *,
              alpha_threshold: float, impl: str = "fast",
              background: torch.Tensor | None = None) -> RenderOutput:
    """Render N Gaussians into a ``width``×``height`` image.

    means (N, 3) world; quats (N, 4) wxyz, any norm (normalised inside); scales (N, 3) positive;
    opacities (N,) in (0, 1); colors (N, 3) linear, any real values (no clamp); w2c (4, 4) world-to-camera,
    differentiable (gradients reach a pose increment applied with ``camera.apply_pose_delta``);
    K (3, 3) pinhole, not differentiated. ``alpha_threshold`` (required: 1/255 for 8-bit, 1/65535 for
    16-bit runs) skips (pixel, Gaussian) pairs with alpha below it. ``background`` (3,) is composited as
    ``+ T_N·background`` (default black). float32 and float64 are supported.

    ``impl="fast"`` needs CPU tensors; with CUDA tensors it falls back to ``"reference"`` (warned once).
    """
    global _warned_cuda
    if impl not in IMPLS:
        raise ValueError(f"rasterize: impl must be one of {IMPLS}, got {impl!r}")
    n = means.shape[0]
    for name, t, shape in (("means", means, (n, 3)), ("quats", quats, (n, 4)), ("scales", scales, (n, 3)),
                           ("opacities", opacities, (n,)), ("colors", colors, (n, 3)),
                           ("w2c", w2c, (4, 4)), ("K", K, (3, 3))):
        if tuple(t.shape) != shape:
            raise ValueError(f"rasterize: {name} must have shape {shape}, got {tuple(t.shape)}")
    if impl == "fast" and means.device.type != "cpu":
        if not _warned_cuda:
            log.warning("rasterize: impl='fast' is CPU-only; using impl='reference' on %s", means.device)
            _warned_cuda = True
        impl = "reference"
    prof = render_profile.active()
    if prof is not None:
        phase = prof.phase_of((means, quats, scales, opacities, colors), w2c)
        t0 = prof.render_start(phase)
    if impl == "fast":
        from .fast import rasterize_fast
        color, depth, alpha, visible = rasterize_fast(means, quats, scales, opacities, colors, w2c, K,
                                                      int(width), int(height), float(alpha_threshold),
                                                      background)
    else:
        from .reference import rasterize_reference
        color, depth, alpha, visible = rasterize_reference(means, quats, scales, opacities, colors, w2c, K,
                                                           int(width), int(height), float(alpha_threshold),
                                                           background)
    if prof is not None:
        prof.render_end(phase, t0)
    return RenderOutput(color=color, depth=depth, alpha=alpha, visible=visible)
