# Paper Table "Ablation study" (tab:ablation). Eight rows, each filled in an LDR block (8 bit) and an HDR block
# (16 bit). Toggles: + Weight (weighting=scharr), + L_SSIM (ssim_term), + L1-Reinhard (loss=reinhard), + log
# (param=log). "*" is the paper's asterisk: SSIM on at 8 bit (MonoGS as published), off at 16 bit (Vanilla
# HDR), so row 4 and row 7 match the same runs at 8 bit and rows 4 and 5 at 16 bit (sweeps/ablation.yaml runs
# 7 distinct configurations per bit depth). Ranks: within each block over all rows.
title: Ablation study of the configuration components on LDR and HDR outputs
paper_label: tab:ablation
layout: summary
dataset: rawslam
scenes: [bottles, boxes, cabin, candles, christmas, coat_rack, coffee, kitchen, nerdy_robot, small_city]
sweeps: [ablation, smoke]
published: published/ablation.csv
reference: r1_base
toggles: ["+ Weight", "+ L_SSIM", "+ L1-Reinhard", "+ log reparam."]
toggles_tex: ["+ Weight", "+ $L_{\\mathrm{SSIM}}$", "+ L1-Reinhard", "+ log reparam."]
blocks:
  - {name: LDR, palette: ldr, match: {bitdepth: "8"}, columns: [ate_rmse_cm, psnr, ssim, lpips]}
  - {name: HDR, palette: hdr, match: {bitdepth: "16"}, columns: [ate_rmse_cm, psnr, ssim, lpips, psnr_mu]}
rows:
  - key: r1_base
    label: "MonoGS* / Vanilla HDR"
    toggles: [false, "*", false, false]
    match: {backbone: monogs, loss: l1, param: linear, weighting: none}
    block_match: {LDR: {ssim_term: "true"}, HDR: {ssim_term: "false"}}
  - key: r2_log
    label: "+ log"
    toggles: [false, "*", false, true]
    match: {backbone: monogs, loss: l1, param: log, weighting: none}
    block_match: {LDR: {ssim_term: "true"}, HDR: {ssim_term: "false"}}
  - key: r3_reinhard
    label: "+ Reinhard"
    toggles: [false, "*", true, false]
    match: {backbone: monogs, loss: reinhard, param: linear, weighting: none}
    block_match: {LDR: {ssim_term: "true"}, HDR: {ssim_term: "false"}}
  - key: r4_reinhard_log
    label: "+ Reinhard + log"
    toggles: [false, "*", true, true]
    match: {backbone: monogs, loss: reinhard, param: log, weighting: none}
    block_match: {LDR: {ssim_term: "true"}, HDR: {ssim_term: "false"}}
  - key: r5_no_ssim
    label: "+ Reinhard + log, no SSIM"
    section: true
    toggles: [false, false, true, true]
    match: {backbone: monogs, loss: reinhard, param: log, weighting: none, ssim_term: "false"}
  - key: r6_weight_no_ssim
    label: "+ Weight + Reinhard + log, no SSIM"
    toggles: [true, false, true, true]
    match: {backbone: monogs, loss: reinhard, param: log, weighting: scharr, ssim_term: "false"}
  - key: r7_ssim
    label: "+ SSIM + Reinhard + log"
    toggles: [false, true, true, true]
    match: {backbone: monogs, loss: reinhard, param: log, weighting: none, ssim_term: "true"}
  - key: r8_full
    label: "Full (Ours)"
    toggles: [true, true, true, true]
    match: {backbone: monogs, loss: reinhard, param: log, weighting: scharr, ssim_term: "true"}
