# Supplementary Table "ATE RMSE per scene" (tab:results_ate_per_scene). Ranked across LDR and HDR together;
# DROID-W and ORB-SLAM2 are printed but not ranked (the paper: external feature-based tracking references).
title: ATE RMSE (cm) per scene, averaged across runs
paper_label: tab:results_ate_per_scene
layout: per_scene
dataset: rawslam
scenes: [bottles, boxes, cabin, candles, christmas, coat_rack, coffee, kitchen, nerdy_robot, small_city]
sweeps: [main, across_models]
published: published/ate_per_scene.csv
reference: baseline_ldr
columns: [ate_rmse_cm]
groups:
  all: {palette: hdr}
rows:
  - {key: droid_w_ldr, label: DROID-W, group: all, rank: false,
     match: {backbone: droid_w, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: orbslam2_ldr, label: ORB-SLAM2, group: all, rank: false, match: {backbone: orbslam2, bitdepth: "8"}}
  - {key: baseline_ldr, label: MonoGS, group: all, section: true,
     match: {backbone: monogs, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: splatam_ldr, label: SplaTAM, group: all,
     match: {backbone: splatam, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: gaussian_slam_ldr, label: Gaussian SLAM, group: all,
     match: {backbone: gaussian_slam, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: ours_ldr, label: Ours (LDR), group: all,
     match: {backbone: monogs, bitdepth: "8", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
  - {key: vanilla_hdr, label: Vanilla HDR, group: all, section: true,
     match: {backbone: monogs, bitdepth: "16", loss: l1, param: linear, weighting: none, ssim_term: "false"}}
  - {key: ours_hdr, label: Ours (HDR), group: all,
     match: {backbone: monogs, bitdepth: "16", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
