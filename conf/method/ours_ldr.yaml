# @package _global_
# Ours (LDR): the full HDR module on the 8-bit stream
defaults:
  - override /backbone: monogs
  - override /loss: reinhard
  - override /param: log
  - override /weighting: scharr
  - override /bitdepth: "8"

method: ours_ldr
ssim_term: true
