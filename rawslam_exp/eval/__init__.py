"""Evaluation: the paper's metrics as small pure functions (``../shared/DESIGN.md``, "Evaluation").

``trajectory`` (ATE/RPE with evo), ``image`` (tonemap for evaluation, PSNR, SSIM, PSNR-µ, evaluated frames),
``depth`` (depth L1, FPS), ``lpips`` (LPIPS-Alex from local weights only), ``failure`` (the failure rule).
CLI: ``python -m rawslam_exp.eval ate --gt FILE --est FILE``.
"""
from rawslam_exp.eval.depth import depth_l1_all_cm, depth_l1_cm, depth_metrics, fps
from rawslam_exp.eval.failure import classify_run, failure_threshold_m
from rawslam_exp.eval.image import (eval_frame_indices, mu_law, psnr, psnr_mu, rendering_metrics, srgb_oetf, ssim,
                                    tonemap_for_eval)
from rawslam_exp.eval.lpips import load_lpips
from rawslam_exp.eval.trajectory import (AteResult, RpeResult, ate, ate_from_files, ate_metrics, path_length_m,
                                         read_trajectory, rpe)

__all__ = [
    "AteResult", "RpeResult", "ate", "ate_from_files", "ate_metrics", "path_length_m", "read_trajectory", "rpe",
    "eval_frame_indices", "mu_law", "psnr", "psnr_mu", "rendering_metrics", "srgb_oetf", "ssim", "tonemap_for_eval",
    "depth_l1_all_cm", "depth_l1_cm", "depth_metrics", "fps", "load_lpips", "classify_run", "failure_threshold_m",
]
