"""The failure rule (paper, supplementary "Evaluation details", "Failure criterion"; DESIGN.md).

A run fails when the front-end crashes, terminates early, leaves a non-finite state, or its final ATE RMSE
exceeds the scene's threshold: 2.5 m on RawSLAM and TUM scenes (the paper's rule; it reports TUM without
failures), 10 % of the GT path length on the synthetic scenes. An earlier version gave TUM the 10 % rule: on the
rotation-dominated fr1/rpy excerpt (28 cm of path, 2.8 cm threshold) it failed every tracker — the LDR baseline
at 2.87 cm, ORB-SLAM2 at 3.34 cm — while zero motion scores 4.05 cm (issue 15, item 8).

A run with no ATE although it has ground truth and finite poses (a degenerate alignment) is failed by
``eval/evaluate.py`` with the reason, never left ``ok`` without its headline metric (issue 15, item 10).
"""
from __future__ import annotations

import math

RAWSLAM_FAIL_ATE_M = 2.5  # the paper's threshold, on RawSLAM and TUM
PATH_FRACTION = 0.10  # synthetic scenes
DATASETS = ("rawslam", "synthetic", "tum")


def failure_threshold_m(dataset: str, gt_path_length_m: float | None, fail_ate_m: float | None = None) -> float:
    """ATE threshold (m) above which a run counts as failed; an explicit ``fail_ate_m`` wins.

    ``rawslam`` / ``tum``: 2.5 m (paper); ``synthetic``: ``0.1 · gt_path_length_m``.
    """
    if fail_ate_m is not None:
        if not (fail_ate_m > 0 and math.isfinite(fail_ate_m)):
            raise ValueError(f"fail_ate_m: expected a positive finite value, got {fail_ate_m!r}")
        return float(fail_ate_m)
    if dataset in ("rawslam", "tum"):
        return RAWSLAM_FAIL_ATE_M
    if dataset == "synthetic":
        if gt_path_length_m is None or not (gt_path_length_m > 0 and math.isfinite(gt_path_length_m)):
            raise ValueError(f"gt_path_length_m: a positive path length is needed for dataset {dataset!r}, "
                             f"got {gt_path_length_m!r}")
        return PATH_FRACTION * float(gt_path_length_m)
    raise ValueError(f"dataset: expected one of {DATASETS}, got {dataset!r}")


def classify_run(*, crashed_reason: str | None = None, early_termination: str | bool | None = None,
                 finite: bool = True, ate_rmse_m: float | None = None,
                 threshold_m: float | None = None) -> tuple[str, str | None]:
    """Apply the failure rule → ``("ok", None)`` or ``("failed", reason)``; the first rule that fires wins:
    crash, early termination, non-finite state (``finite=False`` or a non-finite ATE), ATE > ``threshold_m``.

    ``ate_rmse_m=None`` means no ATE was computed (no ground truth); then only the other rules apply.
    """
    if crashed_reason:
        return "failed", f"crashed: {crashed_reason}"
    if early_termination:
        why = early_termination if isinstance(early_termination, str) else "stopped before the last frame"
        return "failed", f"early termination: {why}"
    if not finite:
        return "failed", "non-finite state"
    if ate_rmse_m is not None:
        if not math.isfinite(ate_rmse_m):
            return "failed", f"non-finite state: ATE RMSE is {ate_rmse_m}"
        if threshold_m is None:
            raise ValueError("classify_run: threshold_m is required when ate_rmse_m is given "
                             "(see failure_threshold_m)")
        if ate_rmse_m > threshold_m:
            return "failed", f"ATE RMSE {ate_rmse_m:.4g} m above the failure threshold {threshold_m:.4g} m"
    return "ok", None
