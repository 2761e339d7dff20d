# Paper Table "Quantitative results across scenes" (tab:results): mean over seeds per scene, then over the
# surviving scenes; the failed-scene count is printed in red beside each method.
title: Quantitative results across scenes
paper_label: tab:results
layout: summary
dataset: rawslam
scenes: [bottles, boxes, cabin, candles, christmas, coat_rack, coffee, kitchen, nerdy_robot, small_city]
sweeps: [main]
published: published/main.csv
reference: baseline_ldr
columns: [ate_rmse_cm, psnr_mu, psnr, ssim, lpips, depth_l1_all_cm]
common_subset: [ate_rmse_cm]   # printed beside the mean when some row lacks scenes
groups:
  LDR: {palette: ldr}
  HDR: {palette: hdr}
rows:
  - {key: splatam_ldr, label: SplaTAM, group: LDR,
     match: {backbone: splatam, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: gaussian_slam_ldr, label: Gaussian SLAM, group: LDR,
     match: {backbone: gaussian_slam, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: baseline_ldr, label: MonoGS, group: LDR,
     match: {backbone: monogs, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: ours_ldr, label: Ours (LDR), group: LDR,
     match: {backbone: monogs, bitdepth: "8", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
  - {key: vanilla_hdr, label: Vanilla HDR, group: HDR, section: true,
     match: {backbone: monogs, bitdepth: "16", loss: l1, param: linear, weighting: none, ssim_term: "false"}}
  - {key: ours_hdr, label: Ours (HDR), group: HDR,
     match: {backbone: monogs, bitdepth: "16", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
