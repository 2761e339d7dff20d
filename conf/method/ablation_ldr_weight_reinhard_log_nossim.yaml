# @package _global_
# Ablation (paper Table "Ablation study"): LDR row 6 (+Weight +Reinhard +log, SSIM off)
defaults:
  - override /backbone: monogs
  - override /loss: reinhard
  - override /param: log
  - override /weighting: scharr
  - override /bitdepth: "8"

method: ablation_ldr_weight_reinhard_log_nossim
ssim_term: false
