# @package _global_
# Ablation (paper Table "Ablation study"): LDR row 2 (+log, SSIM* on at 8 bit)
defaults:
  - override /backbone: monogs
  - override /loss: l1
  - override /param: log
  - override /weighting: none
  - override /bitdepth: "8"

method: ablation_ldr_log
ssim_term: true
