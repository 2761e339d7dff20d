# @package _global_
# orbslam2's LDR baseline: its own colour and loss on the 8-bit stream
defaults:
  - override /backbone: orbslam2
  - override /loss: l1
  - override /param: linear
  - override /weighting: none
  - override /bitdepth: "8"

method: orbslam2_ldr
ssim_term: true
