# Synthetic calibration (issue 9, sweeps/stressors.yaml): on the three hard presets, each realism knob of the
# generator switched off in turn from the preset's defaults, for the four methods that separate LDR from HDR.
# Rows are knob sets (the `cfg.scene.synth` param: sorted key=value pairs, "defaults" = every knob on); blocks are
# methods; a cell is the mean over seeds per preset, then over the presets. A knob whose row beats the
# "defaults" row is one that makes the preset hard for that method. PSNR-µ exists only for 16-bit runs, so the
# 8-bit blocks show PSNR instead. Reference for the .stats.csv intervals: the all-on row.
title: Stressor sweep on the hard synthetic presets (one realism knob off at a time)
layout: summary
dataset: synthetic
scenes: [sunlit_window, dark_candles, high_contrast]
exclude_scenes: [standard]
fallback_datasets: []
sweeps: [stressors]
runs_from_sweeps: true   # only these sweeps' runs: the study's sweeps share one experiment, at different lengths
reference: defaults
plot: [ate_rmse_cm, psnr_mu, psnr]
# a row whose runs cover fewer presets than another (a partial sweep) gets its mean over the presets all have
common_subset: [ate_rmse_cm, psnr_mu]
blocks:
  - {name: MonoGS LDR, palette: ldr, columns: [ate_rmse_cm, psnr],
     match: {backbone: monogs, bitdepth: "8", loss: l1, param: linear, weighting: none, ssim_term: "true"}}
  - {name: Vanilla HDR, palette: hdr, columns: [ate_rmse_cm, psnr_mu],
     match: {backbone: monogs, bitdepth: "16", loss: l1, param: linear, weighting: none, ssim_term: "false"}}
  - {name: Ours LDR, palette: ldr, columns: [ate_rmse_cm, psnr],
     match: {backbone: monogs, bitdepth: "8", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
  - {name: Ours HDR, palette: hdr, columns: [ate_rmse_cm, psnr_mu],
     match: {backbone: monogs, bitdepth: "16", loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}}
rows:
  - {key: defaults, label: "all on (preset defaults)", match: {cfg.scene.synth: defaults}}
  - {key: no_sensor_noise, label: "- sensor noise", section: true, match: {cfg.scene.synth: "sensor_noise=false"}}
  - {key: adc_16bit, label: "- 12-bit ADC (16-bit)", match: {cfg.scene.synth: "adc_bits=16"}}
  - {key: no_auto_exposure, label: "- auto-exposure", match: {cfg.scene.synth: "auto_exposure=false"}}
  - {key: no_motion_blur, label: "- motion blur", match: {cfg.scene.synth: "motion_blur_subframes=1"}}
  - {key: no_depth_artifacts, label: "- depth noise, holes, flying pixels",
     match: {cfg.scene.synth: "depth_holes=false,depth_noise=false,flying_pixels=false"}}
  - {key: no_lights_in_view, label: "- lights in view", match: {cfg.scene.synth: "lights_in_view=false"}}
  - {key: no_textureless_walls, label: "- textureless walls", match: {cfg.scene.synth: "textureless_walls=false"}}
  - {key: gentle_motion, label: "- fast handheld motion (standard's)", section: true,
     match: {cfg.scene.synth: "jitter_pos_m=0.004,jitter_rot_deg=0.35,look_wander_m=0.45,speed_mps=0.33"}}
