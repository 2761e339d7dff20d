# @package _global_
# Vanilla HDR: MonoGS fed the 16-bit linear stream, nothing else changed (SSIM off)
defaults:
  - override /backbone: monogs
  - override /loss: l1
  - override /param: linear
  - override /weighting: none
  - override /bitdepth: "16"

method: vanilla_hdr
ssim_term: false
