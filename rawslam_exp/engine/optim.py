"""The optimiser every backbone uses: ``torch.optim.Adam``, with torch's fused implementation where it exists.

Why: tracking steps four tiny tensors (rotation, translation, exposure a, b) 50–100 times per frame; the default
per-tensor Adam spends ~0.3 ms of Python and small ops on that, the fused one about 40 % of it. Same algorithm,
hyper-parameters and state layout (``exp_avg``, ``exp_avg_sq``, ``step``: the map's prune / densify state moves
are unchanged); the update rounds differently in the last float bits.
"""
from __future__ import annotations

import torch


def adam(params, **kwargs) -> torch.optim.Adam:
    """``torch.optim.Adam(params, **kwargs)``, ``fused=True`` when every parameter is a floating CPU or CUDA
    tensor (torch's fused kernels cover both)."""
    groups = list(params)
    tensors = [p for g in groups for p in (g["params"] if isinstance(g, dict) else [g])]
    fusable = bool(tensors) and all(p.is_floating_point() and p.device.type in ("cpu", "cuda") for p in tensors)
    return torch.optim.Adam(groups, fused=fusable or None, **kwargs)
