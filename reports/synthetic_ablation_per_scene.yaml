# The synthetic ablation per preset (ATE RMSE, cm): rows as ablation.yaml, scenes the four presets.
title: Ablation study per synthetic preset (ATE RMSE, cm)
layout: per_scene
dataset: synthetic
scenes: [standard, sunlit_window, dark_candles, high_contrast]
fallback_datasets: []
sweeps: [synthetic_ablation]
runs_from_sweeps: true   # only these sweeps' runs: the study's sweeps share one experiment, at different lengths
published: published/ablation_per_scene.csv
reference: r1_base
rows_from: ablation
blocks:
  - {name: LDR, palette: ldr, match: {bitdepth: "8"}, columns: [ate_rmse_cm]}
  - {name: HDR, palette: hdr, match: {bitdepth: "16"}, columns: [ate_rmse_cm]}
