# Supplementary Table "MLP-based colour parameterisation" (tab:mlp): the paper's 8 scenes (no kitchen, no
# coat_rack). The paper ranks its LDR row together with the HDR rows (green), so one rank group.
title: MLP colour parameterisation vs log colours (8 RawSLAM scenes)
paper_label: tab:mlp
layout: summary
dataset: rawslam
scenes: [bottles, boxes, cabin, candles, christmas, coffee, nerdy_robot, small_city]
exclude_scenes: [kitchen, coat_rack]
sweeps: [mlp]
published: published/mlp.csv
reference: vanilla_hdr
columns: [ate_rmse_cm, psnr, ssim, lpips, fps]
groups:
  all: {palette: hdr}
rows:
  - {key: baseline_ldr, label: LDR, group: all,
     match: {backbone: monogs, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: vanilla_hdr, label: Vanilla HDR, group: all, section: true,
     match: {backbone: monogs, bitdepth: "16", loss: l1, param: linear, weighting: none, ssim_term: "false"}}
  - {key: mlp_hdr, label: + MLP, group: all,
     match: {backbone: monogs, bitdepth: "16", loss: l1, param: mlp, weighting: none, ssim_term: "false"}}
  - {key: hdr_module, label: + HDR GS Module, group: all,
     match: {backbone: monogs, bitdepth: "16", loss: l1, param: log, weighting: none, ssim_term: "false"}}
  - {key: ours_hdr, label: Full pipeline, group: all,
     match: {backbone: monogs, bitdepth: "16", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
