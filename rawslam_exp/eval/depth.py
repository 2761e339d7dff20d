"""Depth and speed metrics (``../shared/DESIGN.md``, "Evaluation"; paper, Experiments "Metrics")."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch


def _t(x) -> torch.Tensor:
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x))
    return t.double()


def _check(render_depth, gt_depth) -> tuple[torch.Tensor, torch.Tensor]:
    r, g = _t(render_depth), _t(gt_depth)
    if r.shape != g.shape:
        raise ValueError(f"depth: shapes differ {tuple(r.shape)} vs {tuple(g.shape)}")
    if r.numel() == 0:
        raise ValueError("depth: empty depth maps")
    return r, g


def depth_l1_cm(render_depth, gt_depth) -> float:
    """``100 · mean_{p: D_GT(p) > 0} |D_R(p) − D_GT(p)|`` — L1 over valid GT depth, metres → cm.

    Raises ``ValueError`` when the GT has no valid pixel (the metric is then absent, not 0).
    """
    r, g = _check(render_depth, gt_depth)
    valid = g > 0
    if not bool(valid.any()):
        raise ValueError("depth_l1_cm: the ground-truth depth has no valid (> 0) pixel")
    return 100.0 * float((r[valid] - g[valid]).abs().mean())


def depth_l1_all_cm(render_depth, gt_depth) -> float:
    """``100 · mean_p |D_R(p) − D_GT(p)|`` over all pixels, holes (GT 0) included, as the paper's numbers
    appear to be computed."""
    r, g = _check(render_depth, gt_depth)
    return 100.0 * float((r - g).abs().mean())


def depth_metrics(render_depths: Sequence, gt_depths: Sequence) -> dict[str, float]:
    """Per-frame ``depth_l1_cm`` and ``depth_l1_all_cm`` averaged over frames; frames without valid GT
    depth are skipped for ``depth_l1_cm`` (absent if no frame has any)."""
    if len(render_depths) != len(gt_depths) or not len(gt_depths):
        raise ValueError(f"depth_metrics: {len(render_depths)} renders vs {len(gt_depths)} depth maps")
    valid, all_ = [], []
    for r, g in zip(render_depths, gt_depths):
        all_.append(depth_l1_all_cm(r, g))
        if bool((_t(g) > 0).any()):
            valid.append(depth_l1_cm(r, g))
    out = {"depth_l1_all_cm": float(np.mean(all_))}
    if valid:
        out["depth_l1_cm"] = float(np.mean(valid))
    return out


def fps(n_frames: int, tracking_s: float, mapping_s: float) -> float:
    """``FPS = processed frames / (tracking + mapping wall time)``; JIT compilation is excluded by the caller.

    Raises ``ValueError`` for a non-positive total time or a negative frame count.
    """
    total = float(tracking_s) + float(mapping_s)
    if n_frames < 0:
        raise ValueError(f"fps: negative frame count {n_frames}")
    if not np.isfinite(total) or total <= 0:
        raise ValueError(f"fps: tracking + mapping time must be > 0 s, got {tracking_s} + {mapping_s}")
    return n_frames / total
