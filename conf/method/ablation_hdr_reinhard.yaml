# @package _global_
# Ablation (paper Table "Ablation study"): HDR row 3 (+Reinhard, SSIM* off at 16 bit)
defaults:
  - override /backbone: monogs
  - override /loss: reinhard
  - override /param: linear
  - override /weighting: none
  - override /bitdepth: "16"

method: ablation_hdr_reinhard
ssim_term: false
