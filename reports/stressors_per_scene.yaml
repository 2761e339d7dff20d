# The stressor sweep per hard preset (ATE RMSE, cm): rows and blocks as stressors.yaml.
title: Stressor sweep per hard synthetic preset (ATE RMSE, cm)
layout: per_scene
dataset: synthetic
scenes: [sunlit_window, dark_candles, high_contrast]
exclude_scenes: [standard]
fallback_datasets: []
sweeps: [stressors]
runs_from_sweeps: true   # only these sweeps' runs: the study's sweeps share one experiment, at different lengths
reference: defaults
rows_from: stressors
blocks:
  - {name: MonoGS LDR, palette: ldr, columns: [ate_rmse_cm],
     match: {backbone: monogs, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {name: Vanilla HDR, palette: hdr, columns: [ate_rmse_cm],
     match: {backbone: monogs, bitdepth: "16", loss: l1, param: linear, weighting: none, ssim_term: "false"}}
  - {name: Ours LDR, palette: ldr, columns: [ate_rmse_cm],
     match: {backbone: monogs, bitdepth: "8", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
  - {name: Ours HDR, palette: hdr, columns: [ate_rmse_cm],
     match: {backbone: monogs, bitdepth: "16", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
