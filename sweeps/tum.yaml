# @package _global_
# Paper Table "ATE RMSE on the LDR TUM dataset" (reports/tum.yaml): MonoGS baseline vs ours on 8-bit TUM.
sweep_name: tum
hydra:
  sweeper:
    params:
      method: baseline_ldr,ours_ldr
      scene: tum/fr1_desk,tum/fr2_xyz,tum/fr3_office
