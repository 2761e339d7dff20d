# @package _global_
# Synthetic study (issue 9): the ablation's 14 configurations (see ablation.yaml) on the four synthetic presets,
# 56 jobs x 3 seeds. Tables: reports/synthetic_ablation*.yaml; `python -m rawslam_exp.report synthetic_study`.
sweep_name: synthetic_ablation
hydra:
  sweeper:
    params:
      method: >-
        baseline_ldr,ablation_ldr_log,ablation_ldr_reinhard,ablation_ldr_reinhard_log,ablation_ldr_reinhard_log_nossim,ablation_ldr_weight_reinhard_log_nossim,ours_ldr,vanilla_hdr,hdr_module,ablation_hdr_reinhard,ablation_hdr_reinhard_log,ablation_hdr_weight_reinhard_log,ablation_hdr_reinhard_log_ssim,ours_hdr
      scene: synthetic/standard,synthetic/sunlit_window,synthetic/dark_candles,synthetic/high_contrast
