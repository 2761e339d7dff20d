# @package _global_
# Ablation (paper Table "Ablation study"): HDR row 7 (+SSIM +Reinhard +log)
defaults:
  - override /backbone: monogs
  - override /loss: reinhard
  - override /param: log
  - override /weighting: none
  - override /bitdepth: "16"

method: ablation_hdr_reinhard_log_ssim
ssim_term: true
