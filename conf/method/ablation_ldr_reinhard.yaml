# @package _global_
# Ablation (paper Table "Ablation study"): LDR row 3 (+Reinhard, SSIM* on at 8 bit)
defaults:
  - override /backbone: monogs
  - override /loss: reinhard
  - override /param: linear
  - override /weighting: none
  - override /bitdepth: "8"

method: ablation_ldr_reinhard
ssim_term: true
