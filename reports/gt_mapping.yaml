# Synthetic study (issue 9): mapping with ground-truth poses (`+sweep=gt_mapping`,
# backbone.tracking.use_gt_poses=true), so map and colour quality are measured without tracking error.
# psnr_mu_clean compares against the noise-free radiance. Mean over seeds per preset, then over the presets.
title: Mapping with ground-truth poses on the synthetic presets
layout: summary
dataset: synthetic
scenes: [standard, sunlit_window, dark_candles, high_contrast]
fallback_datasets: []
sweeps: [gt_mapping]
runs_from_sweeps: true   # only these sweeps' runs: the study's sweeps share one experiment, at different lengths
# each row is compared with its own stream's reference: the 8-bit rows' PSNR is measured against the LDR ground
# truth, so they are paired with the 8-bit baseline, the 16-bit rows with vanilla HDR
reference: vanilla_hdr
columns: [psnr_mu, psnr_mu_clean, psnr, ssim, depth_l1_cm]
groups:
  LDR: {palette: ldr, reference: baseline_ldr}
  HDR: {palette: hdr}
rows:
  - {key: baseline_ldr, label: MonoGS (LDR), group: LDR,
     match: {cfg.backbone.tracking.use_gt_poses: "true", backbone: monogs, bitdepth: "8", loss: l1, param: linear,
             weighting: none, ssim_term: "true"}}
  - {key: ours_ldr, label: Ours (LDR), group: LDR,
     match: {cfg.backbone.tracking.use_gt_poses: "true", backbone: monogs, bitdepth: "8", loss: reinhard, param: log,
             weighting: scharr, ssim_term: "true"}}
  - {key: vanilla_hdr, label: Vanilla HDR (linear), group: HDR, section: true,
     match: {cfg.backbone.tracking.use_gt_poses: "true", backbone: monogs, bitdepth: "16", loss: l1, param: linear,
             weighting: none, ssim_term: "false"}}
  - {key: hdr_module, label: + log, group: HDR,
     match: {cfg.backbone.tracking.use_gt_poses: "true", backbone: monogs, bitdepth: "16", loss: l1, param: log,
             weighting: none, ssim_term: "false"}}
  - {key: mlp_hdr, label: + MLP colour, group: HDR,
     match: {cfg.backbone.tracking.use_gt_poses: "true", backbone: monogs, bitdepth: "16", loss: l1, param: mlp,
             weighting: none, ssim_term: "false"}}
  - {key: reinhard_hdr, label: + Reinhard (linear), group: HDR,
     match: {cfg.backbone.tracking.use_gt_poses: "true", backbone: monogs, bitdepth: "16", loss: reinhard,
             param: linear, weighting: none, ssim_term: "false"}}
  - {key: ours_hdr, label: Ours (HDR), group: HDR,
     match: {cfg.backbone.tracking.use_gt_poses: "true", backbone: monogs, bitdepth: "16", loss: reinhard, param: log,
             weighting: scharr, ssim_term: "true"}}
