# @package _global_
# Synthetic study (issue 9): mapping with ground-truth poses, so PSNR-µ / psnr_mu_clean measure the map and
# its colours without tracking error. 7 configurations x 4 presets = 28 jobs x 3 seeds (reports/gt_mapping.yaml).
sweep_name: gt_mapping
backbone:
  tracking:
    use_gt_poses: true
hydra:
  sweeper:
    params:
      method: baseline_ldr,ours_ldr,vanilla_hdr,hdr_module,mlp_hdr,ablation_hdr_reinhard,ours_hdr
      scene: synthetic/standard,synthetic/sunlit_window,synthetic/dark_candles,synthetic/high_contrast
