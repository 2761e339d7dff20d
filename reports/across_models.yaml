# Paper Table "across SLAM frameworks" (tab:across_models): each backbone's LDR baseline and the same backbone
# with the HDR GS module (l1, log colours, 16 bit). ORB-SLAM2 is in the paper's text only (4.00 -> 4.40 cm);
# it has no colour model, so its HDR row takes any 16-bit orbslam2 run.
title: Tracking and rendering across SLAM frameworks, LDR baselines vs the HDR GS module
paper_label: tab:across_models
layout: summary
dataset: rawslam
scenes: [bottles, boxes, cabin, candles, christmas, coat_rack, coffee, kitchen, nerdy_robot, small_city]
sweeps: [across_models]
published: published/across_models.csv
reference: monogs_ldr
columns: [ate_rmse_cm, psnr, ssim, lpips, psnr_mu]
common_subset: [ate_rmse_cm]
groups:
  LDR: {palette: ldr}
  HDR: {palette: hdr}
rows:
  - {key: droid_w_ldr, label: DROID-W LDR, group: LDR,
     match: {backbone: droid_w, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: droid_w_hdr, label: DROID-W HDR, group: HDR,
     match: {backbone: droid_w, bitdepth: "16", loss: l1, param: log, weighting: none, ssim_term: "false"}}
  - {key: gaussian_slam_ldr, label: Gaussian SLAM LDR, group: LDR, section: true,
     match: {backbone: gaussian_slam, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: gaussian_slam_hdr, label: Gaussian SLAM HDR, group: HDR,
     match: {backbone: gaussian_slam, bitdepth: "16", loss: l1, param: log, weighting: none, ssim_term: "false"}}
  - {key: splatam_ldr, label: SplaTAM LDR, group: LDR, section: true,
     match: {backbone: splatam, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: splatam_hdr, label: SplaTAM HDR, group: HDR,
     match: {backbone: splatam, bitdepth: "16", loss: l1, param: log, weighting: none, ssim_term: "false"}}
  - {key: monogs_ldr, label: MonoGS LDR, group: LDR, section: true,
     match: {backbone: monogs, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: monogs_hdr, label: MonoGS HDR, group: HDR,
     match: {backbone: monogs, bitdepth: "16", loss: l1, param: log, weighting: none, ssim_term: "false"}}
  - {key: orbslam2_ldr, label: ORB-SLAM2 LDR, group: LDR, section: true,
     match: {backbone: orbslam2, bitdepth: "8"}}
  - {key: orbslam2_hdr, label: ORB-SLAM2 HDR, group: HDR,
     match: {backbone: orbslam2, bitdepth: "16"}}
