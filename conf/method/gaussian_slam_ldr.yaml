# @package _global_
# gaussian_slam's LDR baseline: its own colour and loss on the 8-bit stream
defaults:
  - override /backbone: gaussian_slam
  - override /loss: l1
  - override /param: linear
  - override /weighting: none
  - override /bitdepth: "8"

method: gaussian_slam_ldr
ssim_term: true
