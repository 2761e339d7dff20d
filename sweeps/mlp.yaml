# @package _global_
# Supplementary Table "MLP-based colour parameterisation" (reports/mlp.yaml): the paper's 8 scenes (no kitchen,
# no coat_rack), its LDR row, Vanilla HDR, + MLP, + HDR GS module and the full pipeline: 5 x 8 = 40 jobs.
sweep_name: mlp
hydra:
  sweeper:
    params:
      method: baseline_ldr,vanilla_hdr,mlp_hdr,hdr_module,ours_hdr
      scene: rawslam/bottles,rawslam/boxes,rawslam/cabin,rawslam/candles,rawslam/christmas,rawslam/coffee,rawslam/nerdy_robot,rawslam/small_city
