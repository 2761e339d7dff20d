# @package _global_
# Paper Table "Ablation study" (reports/ablation.yaml, ablation_per_scene.yaml). The table has 8 rows per bit
# depth, but with the paper's asterisk (SSIM on at 8 bit, off at 16 bit in the first four rows) row 4 is the
# same configuration as row 7 at 8 bit and as row 5 at 16 bit, so 7 distinct configurations per bit depth run,
# 14 jobs per scene (140 in all); the report fills every row from the runs whose params match it.
#   8 bit:  baseline_ldr (row 1), ablation_ldr_log (2), ablation_ldr_reinhard (3),
#           ablation_ldr_reinhard_log (4 and 7), ablation_ldr_reinhard_log_nossim (5),
#           ablation_ldr_weight_reinhard_log_nossim (6), ours_ldr (8)
#   16 bit: vanilla_hdr (1), hdr_module (2), ablation_hdr_reinhard (3), ablation_hdr_reinhard_log (4 and 5),
#           ablation_hdr_weight_reinhard_log (6), ablation_hdr_reinhard_log_ssim (7), ours_hdr (8)
sweep_name: ablation
hydra:
  sweeper:
    params:
      method: >-
        baseline_ldr,ablation_ldr_log,ablation_ldr_reinhard,ablation_ldr_reinhard_log,ablation_ldr_reinhard_log_nossim,ablation_ldr_weight_reinhard_log_nossim,ours_ldr,vanilla_hdr,hdr_module,ablation_hdr_reinhard,ablation_hdr_reinhard_log,ablation_hdr_weight_reinhard_log,ablation_hdr_reinhard_log_ssim,ours_hdr
      scene: rawslam/bottles,rawslam/boxes,rawslam/cabin,rawslam/candles,rawslam/christmas,rawslam/coat_rack,rawslam/coffee,rawslam/kitchen,rawslam/nerdy_robot,rawslam/small_city
