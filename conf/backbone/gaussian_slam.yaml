# Gaussian-SLAM-style RGB-D SLAM with sub-maps (backbones/gaussian_slam.py). Values follow
# VladimirYugay/Gaussian-SLAM configs/TUM_RGBD/tum_rgbd.yaml and src/entities/arguments.py unless a comment says
# why they differ. Upstream sums L1 over pixels (colour also over 3 channels); we take per-pixel means, so the
# weights are written as alpha (photometric share) with the same ratio.
defaults:
  - gaussian_slam_schema

name: gaussian_slam
tracking:
  iters: 200              # tracking.iterations
  lr_rot: 0.004           # cam_rot_lr 0.002 on a quaternion ≈ 0.004 rad on our so(3) increment
  lr_trans: 0.01          # cam_trans_lr
  lr_exposure: 0.01       # only with exposure: true
  exposure: false         # Gaussian-SLAM has no exposure affine: a = b = 0
  const_velocity: true    # odometry_type: const_speed
  alpha: 0.8181818181818182  # w_color_loss 0.6 x 3 channels : 0.4 depth  ->  1.8 / 2.2
  alpha_power: 3.0        # soft_alpha: residuals x alpha^3
  init_err_ratio: 5.0     # initial loss > 5 x median of earlier frames: double the iterations
  monogs_masks: false     # weighting=none adds no image mask (Gaussian-SLAM has none); true: MonoGS's edge masks
mapping:
  every: 1                # map_every
  iters: 100              # mapping.iterations
  new_submap_iters: 100   # new_submap_iterations
  current_view_share: 0.4 # current_view_opt_iterations
  alpha: 0.5              # colour + depth, equal weights
  isotropy_weight: 0.5    # + isotropic regulariser (weight 1 against colour + depth = 2 x the 0.5 mix)
  alpha_thre: 0.6         # seed where rendered alpha < this
  depth_error_factor: 40.0  # ... or rendered depth behind GT by > 40 x median error
  prune_opacity: 0.5      # pruning_thre, halfway and at the end of each optimisation
  new_frame_sample_frac: 0.0977     # new_frame_sample_size 30000 of 640x480
  new_submap_uniform_frac: 0.3255   # new_submap_points_num 100000 of 640x480
  new_submap_gradient_frac: 0.1628  # new_submap_gradient_points_num 50000 of 640x480
  depth_push: 1.005       # seeds at 1.005 x depth
  lr_means: 0.0001        # position_lr_init (3DGS OptimizationParams)
  lr_log_scales: 0.005    # scaling_lr
  lr_quats: 0.001         # rotation_lr
  lr_opacity: 0.05        # opacity_lr; colour features: the param switch's rate (0.0025 = feature_lr)
submaps:
  rot_deg: 50.0           # exceeds_motion_thresholds rot_thre
  trans_m: 0.5            # trans_thre
map:
  init_opacity: 0.5
  max_gaussians: 200000   # per sub-map; beyond this the map has exploded: the run stops with that reason
