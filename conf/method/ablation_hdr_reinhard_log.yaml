# @package _global_
# Ablation (paper Table "Ablation study"): HDR rows 4 and 5 (+Reinhard +log without SSIM: the asterisk row 4 equals row 5 at 16 bit)
defaults:
  - override /backbone: monogs
  - override /loss: reinhard
  - override /param: log
  - override /weighting: none
  - override /bitdepth: "16"

method: ablation_hdr_reinhard_log
ssim_term: false
