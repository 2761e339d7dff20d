# @package _global_
# Paper Table "Quantitative results across scenes" (reports/main.yaml) and the per-scene supplementary tables
# (reports/ate_per_scene.yaml, render_per_scene.yaml): 6 methods x 10 RawSLAM scenes = 60 jobs.
sweep_name: main
hydra:
  sweeper:
    params:
      method: splatam_ldr,gaussian_slam_ldr,baseline_ldr,ours_ldr,vanilla_hdr,ours_hdr
      scene: rawslam/bottles,rawslam/boxes,rawslam/cabin,rawslam/candles,rawslam/christmas,rawslam/coat_rack,rawslam/coffee,rawslam/kitchen,rawslam/nerdy_robot,rawslam/small_city
