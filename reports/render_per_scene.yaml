# Supplementary Table "Rendering metrics per scene" (tab:results_rend_per_scene): one line per method and
# metric, scenes as columns plus the mean. Ranks per metric and scene within the LDR rows and within the HDR
# rows; DROID-W is printed but not ranked (as in the paper). LDR rows have no PSNR-µ.
title: Rendering metrics per scene, averaged over runs
paper_label: tab:results_rend_per_scene
layout: per_scene
dataset: rawslam
scenes: [bottles, boxes, cabin, candles, christmas, coat_rack, coffee, kitchen, nerdy_robot, small_city]
sweeps: [main, across_models]
published: published/render_per_scene.csv
reference: baseline_ldr
columns: [psnr, ssim, lpips, depth_l1_all_cm, psnr_mu]
groups:
  LDR: {palette: ldr}
  HDR: {palette: hdr}
rows:
  - {key: droid_w_ldr, label: DROID-W, group: LDR, rank: false, columns: [psnr, ssim, lpips, depth_l1_all_cm],
     match: {backbone: droid_w, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: splatam_ldr, label: SplaTAM, group: LDR, columns: [psnr, ssim, lpips, depth_l1_all_cm],
     match: {backbone: splatam, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: gaussian_slam_ldr, label: Gaussian SLAM, group: LDR, columns: [psnr, ssim, lpips, depth_l1_all_cm],
     match: {backbone: gaussian_slam, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: baseline_ldr, label: MonoGS, group: LDR, columns: [psnr, ssim, lpips, depth_l1_all_cm],
     match: {backbone: monogs, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: ours_ldr, label: Ours (LDR), group: LDR, columns: [psnr, ssim, lpips, depth_l1_all_cm],
     match: {backbone: monogs, bitdepth: "8", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
  - {key: droid_w_hdr, label: DROID-W (HDR), group: HDR, rank: false, section: true,
     match: {backbone: droid_w, bitdepth: "16", loss: l1, param: log, weighting: none, ssim_term: "false"}}
  - {key: splatam_hdr, label: SplaTAM (HDR), group: HDR,
     match: {backbone: splatam, bitdepth: "16", loss: l1, param: log, weighting: none, ssim_term: "false"}}
  - {key: gaussian_slam_hdr, label: Gaussian SLAM (HDR), group: HDR,
     match: {backbone: gaussian_slam, bitdepth: "16", loss: l1, param: log, weighting: none, ssim_term: "false"}}
  - {key: monogs_hdr, label: MonoGS (HDR), group: HDR,
     match: {backbone: monogs, bitdepth: "16", loss: l1, param: log, weighting: none, ssim_term: "false"}}
  - {key: ours_hdr, label: Ours (HDR), group: HDR,
     match: {backbone: monogs, bitdepth: "16", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
