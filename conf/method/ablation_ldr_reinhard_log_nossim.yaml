# @package _global_
# Ablation (paper Table "Ablation study"): LDR row 5 (+Reinhard +log, SSIM off)
defaults:
  - override /backbone: monogs
  - override /loss: reinhard
  - override /param: log
  - override /weighting: none
  - override /bitdepth: "8"

method: ablation_ldr_reinhard_log_nossim
ssim_term: false
