# @package _global_
# + HDR GS module: log colours on the 16-bit stream (any backbone)
defaults:
  - override /loss: l1
  - override /param: log
  - override /weighting: none
  - override /bitdepth: "16"

method: hdr_module
ssim_term: false
