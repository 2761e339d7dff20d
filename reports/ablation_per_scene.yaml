# Supplementary Table "Ablation per scene" (tab:ablation_per_scene): the ablation's rows (see ablation.yaml for
# the toggles and the asterisk) with ATE RMSE per scene; the LDR and HDR blocks are stacked, ranks within each.
title: Ablation study per scene (ATE RMSE, cm)
paper_label: tab:ablation_per_scene
layout: per_scene
dataset: rawslam
scenes: [bottles, boxes, cabin, candles, christmas, coat_rack, coffee, kitchen, nerdy_robot, small_city]
sweeps: [ablation, smoke]
published: published/ablation_per_scene.csv
reference: r1_base
blocks:
  - {name: LDR, palette: ldr, match: {bitdepth: "8"}, columns: [ate_rmse_cm]}
  - {name: HDR, palette: hdr, match: {bitdepth: "16"}, columns: [ate_rmse_cm]}
rows_from: ablation   # the same eight rows, toggles and matches as ablation.yaml
