# @package _global_
# Ablation (paper Table "Ablation study"): HDR row 6 (+Weight +Reinhard +log, SSIM off)
defaults:
  - override /backbone: monogs
  - override /loss: reinhard
  - override /param: log
  - override /weighting: scharr
  - override /bitdepth: "16"

method: ablation_hdr_weight_reinhard_log
ssim_term: false
