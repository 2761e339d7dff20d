# @package _global_
# droid_w's LDR baseline: its own colour and loss on the 8-bit stream
defaults:
  - override /backbone: droid_w
  - override /loss: l1
  - override /param: linear
  - override /weighting: none
  - override /bitdepth: "8"

method: droid_w_ldr
ssim_term: true
