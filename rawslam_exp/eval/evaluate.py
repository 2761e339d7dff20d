"""Turn one backbone result into the contract's metrics and the failure verdict.

Glue only: each metric is its own function in ``trajectory``, ``image``, ``depth``; the rule is in
``failure``. Metrics that cannot be computed are absent, with the reason in ``EvalOutcome.reasons``.

A run with finite poses whose ATE cannot be computed (a degenerate alignment, fewer than 3 poses) is
``failed`` with the reason ``no ATE: …``: an ``ok`` run always carries its headline metric, and the failure
rule's ATE test is never skipped silently (issue 15, item 10). ``ate_paper_cm`` follows the run's backbone's
own upstream protocol (``trajectory.ate_paper``); it needs ``backbone``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from backbones import BackboneResult
from rawslam_exp.eval.depth import depth_metrics, fps
from rawslam_exp.eval.failure import classify_run, failure_threshold_m
from rawslam_exp.eval.image import eval_frame_indices, rendering_metrics
from rawslam_exp.eval.trajectory import ate_metrics, ate_paper, rpe


@dataclass
class EvalOutcome:
    metrics: dict[str, float]
    status: str
    reason: str | None
    reasons: dict[str, str] = field(default_factory=dict)  # metric → why it is absent
    eval_indices: list[int] = field(default_factory=list)


def render_indices_for(n_frames: int, every: int) -> Callable[[list[int]], list[int]]:
    """The frames to render once keyframes are known (every ``every``-th non-keyframe, MonoGS)."""
    return lambda keyframes: eval_frame_indices(n_frames, keyframes, every)


def evaluate_result(result: BackboneResult, scene, *, fail_ate_m: float | None, eval_every: int,
                    lpips: Callable | None = None, crashed_reason: str | None = None,
                    n_expected: int | None = None, backbone: str | None = None) -> EvalOutcome:
    """Metrics of one seed run and its status under the failure rule (DESIGN.md, "Evaluation").

    ``backbone``: the run's backbone name (``cfg.backbone.name``), which picks ``ate_paper_cm``'s protocol;
    None leaves ``ate_paper_cm`` absent, with the reason.
    """
    reasons: dict[str, str] = {}
    metrics: dict[str, float] = {"n_frames": float(result.n_frames), "n_keyframes": float(len(result.keyframes)),
                                 "n_gaussians": float(result.n_gaussians)}
    metrics.update(result.metrics)  # the backbone's own run means (mean_pixel_weight, kept_fraction)
    if result.n_frames:
        metrics["fps"] = fps(result.n_frames, result.tracking_s, result.mapping_s)
    idx = list(result.frame_indices)
    gt = np.asarray(scene.gt_c2w)[idx]
    est = np.asarray(result.est_c2w)
    finite = result.finite and bool(np.isfinite(est).all())
    ate_m = None
    if len(idx) >= 3 and finite:
        pos = {f: k for k, f in enumerate(idx)}
        kf_rows = [pos[k] for k in result.keyframes if k in pos]
        try:
            metrics.update(ate_metrics(gt, est, kf_rows, reasons=reasons))
            metrics["rpe_rmse_cm"] = rpe(gt, est).rmse_cm
            ate_m = metrics["ate_rmse_cm"] / 100.0
        except ValueError as exc:
            reasons["ate_rmse_cm"] = str(exc)
        if ate_m is not None and backbone is None:
            reasons["ate_paper_cm"] = "backbone not given to the evaluation"
        elif ate_m is not None:
            try:
                metrics["ate_paper_cm"] = ate_paper(gt, est, kf_rows, backbone)
            except ValueError as exc:
                reasons["ate_paper_cm"] = str(exc)
    else:
        reasons["ate_rmse_cm"] = "fewer than 3 finite poses" if finite else "non-finite state"
    if result.renders and finite:
        ids = sorted(result.renders)
        frames = [scene.frames[i] for i in ids]
        radiance = None
        if scene.bitdepth == 16 and all(f.radiance is not None for f in frames):
            radiance = [f.radiance for f in frames]
        metrics.update(rendering_metrics([result.renders[i]["color"] for i in ids], [f.image for f in frames],
                                         scene.bitdepth, radiance, lpips=lpips))
        metrics.update(depth_metrics([result.renders[i]["depth"] for i in ids], [f.depth for f in frames]))
    else:
        reasons["psnr"] = ("non-finite state" if not finite else "backbone renders no map" if not result.renders_map
                           else "no frame rendered: no non-keyframe fell on the eval interval")
    expected = n_expected if n_expected is not None else len(scene.frames)
    early = result.early_stop_reason
    if early is None and crashed_reason is None and result.n_frames < expected:
        early = f"processed {result.n_frames} of {expected} frames"
    threshold = failure_threshold_m(scene.dataset, scene.gt_path_length_m, fail_ate_m)
    status, reason = classify_run(crashed_reason=crashed_reason, early_termination=early, finite=finite,
                                  ate_rmse_m=ate_m, threshold_m=threshold)
    if status == "ok" and ate_m is None:  # GT and finite poses, yet no ATE: not a success without its metric
        status, reason = "failed", f"no ATE: {reasons.get('ate_rmse_cm', 'not computed')}"
    return EvalOutcome(metrics=metrics, status=status, reason=reason, reasons=reasons,
                       eval_indices=sorted(result.renders))
