# @package _global_
# Ours (HDR): the full HDR module on the 16-bit stream
defaults:
  - override /backbone: monogs
  - override /loss: reinhard
  - override /param: log
  - override /weighting: scharr
  - override /bitdepth: "16"

method: ours_hdr
ssim_term: true
