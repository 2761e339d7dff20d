# @package _global_
# + MLP: LE3D-style colour MLP instead of log colours (supplementary)
defaults:
  - override /backbone: monogs
  - override /loss: l1
  - override /param: mlp
  - override /weighting: none
  - override /bitdepth: "16"

method: mlp_hdr
ssim_term: false
