# Synthetic study (issue 9): the paper's ablation (rows, toggles and asterisk as ablation.yaml) on the four
# synthetic presets, from `+sweep=synthetic_ablation`. The paper's values (published/ablation.csv, RawSLAM
# scenes) are loaded only for Kendall's tau of the row ordering (`report synthetic_study`); the numbers
# themselves are not comparable. Stressor variants and GT-pose runs are left out (aggregate.DEFAULT_PARAMS).
title: Ablation study on the synthetic presets
layout: summary
dataset: synthetic
scenes: [standard, sunlit_window, dark_candles, high_contrast]
fallback_datasets: []
sweeps: [synthetic_ablation]
runs_from_sweeps: true   # only these sweeps' runs: the study's sweeps share one experiment, at different lengths
published: published/ablation.csv
reference: r1_base
rows_from: ablation
blocks:
  - {name: LDR, palette: ldr, match: {bitdepth: "8"}, columns: [ate_rmse_cm, psnr, ssim]}
  - {name: HDR, palette: hdr, match: {bitdepth: "16"}, columns: [ate_rmse_cm, psnr, ssim, psnr_mu, psnr_mu_clean]}
