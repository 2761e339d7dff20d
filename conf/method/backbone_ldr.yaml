# @package _global_
# A backbone's LDR baseline with the backbone left to the sweep/command line (across-models sweep): the same
# switches as baseline_ldr and every <backbone>_ldr preset (l1, linear, none, SSIM on, 8 bit). Hydra's basic
# sweeper only forms products, so `backbone: a,b × method: backbone_ldr,hdr_module` is how one sweep runs
# each backbone both ways.
defaults:
  - override /loss: l1
  - override /param: linear
  - override /weighting: none
  - override /bitdepth: "8"

method: backbone_ldr
ssim_term: true
