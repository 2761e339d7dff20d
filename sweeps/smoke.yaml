# @package _global_
# A tiny ablation on one synthetic scene, small enough for tests: debug=smoke (few frames, 80 px, its own
# experiment rawslam-debug), one seed, 6 jobs. It fills ablation rows 1, 4, 7, 8 at 8 bit and 1, 4, 5, 8 at
# 16 bit (rows 4/7 and 4/5 from one configuration each), so
#   python -m rawslam_exp.report ablation --experiment rawslam-debug
# writes a ranked ablation table from it.
defaults:
  - override /debug: smoke
sweep_name: smoke
seeds: [0]
hydra:
  sweeper:
    params:
      method: baseline_ldr,ablation_ldr_reinhard_log,ours_ldr,vanilla_hdr,ablation_hdr_reinhard_log,ours_hdr
      scene: synthetic/standard
