# @package _global_
# MonoGS as published: LDR stream, SH-DC colour, L1, SSIM on (the paper's asterisk)
defaults:
  - override /backbone: monogs
  - override /loss: l1
  - override /param: linear
  - override /weighting: none
  - override /bitdepth: "8"

method: baseline_ldr
ssim_term: true
