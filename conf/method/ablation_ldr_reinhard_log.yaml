# @package _global_
# Ablation (paper Table "Ablation study"): LDR rows 4 and 7 (+Reinhard +log with SSIM: the asterisk row 4 equals row 7 at 8 bit)
defaults:
  - override /backbone: monogs
  - override /loss: reinhard
  - override /param: log
  - override /weighting: none
  - override /bitdepth: "8"

method: ablation_ldr_reinhard_log
ssim_term: true
