# @package _global_
# splatam's LDR baseline: its own colour and loss on the 8-bit stream
defaults:
  - override /backbone: splatam
  - override /loss: l1
  - override /param: linear
  - override /weighting: none
  - override /bitdepth: "8"

method: splatam_ldr
ssim_term: true
