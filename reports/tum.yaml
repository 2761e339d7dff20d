# Paper Table "ATE RMSE on the LDR TUM dataset" (tab:tum_results): per sequence and mean, 8-bit TUM RGB-D.
# Only fr1_desk can be downloaded here; missing sequences show "–" and are named in the caption.
title: ATE RMSE (cm) on the LDR TUM dataset
paper_label: tab:tum_results
layout: per_scene
dataset: tum
scenes: [fr1_desk, fr2_xyz, fr3_office]
sweeps: [tum]
published: published/tum.csv
reference: baseline_ldr
columns: [ate_rmse_cm]
groups:
  all: {palette: hdr}   # the paper colours this table green
rows:
  - {key: baseline_ldr, label: Baseline, group: all,
     match: {backbone: monogs, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {key: ours_ldr, label: Ours, group: all,
     match: {backbone: monogs, bitdepth: "8", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
