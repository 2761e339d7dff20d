# SplaTAM-style RGB-D SLAM (backbones/splatam.py). Values follow spla-tam/SplaTAM configs/tum/splatam.py unless a
# comment says why they differ. Loss weights: upstream sums L1 over pixels (colour also over 3 channels) with
# weights im 0.5, depth 1.0; we take per-pixel means, so the same ratio is written as alpha (photometric share).
defaults:
  - splatam_schema

name: splatam
tracking:
  iters: 200              # tracking_iters (TUM)
  lr_rot: 0.004           # cam_unnorm_rots 0.002 on a quaternion ≈ 0.004 rad on our so(3) increment
  lr_trans: 0.002         # cam_trans
  lr_exposure: 0.01       # only with exposure: true
  exposure: false         # SplaTAM has no exposure affine: a = b = 0
  const_velocity: true    # forward_prop
  sil_thres: 0.99         # use_sil_for_loss: pixels with silhouette > this only
  alpha: 0.6              # 0.5 x 3 channels : 1.0 depth  ->  1.5 / 2.5
  monogs_masks: false     # weighting=none adds no image mask (SplaTAM has none); true: MonoGS's edge masks
mapping:
  iters: 30               # mapping_iters (TUM); also the first frame's
  alpha: 0.3333333333333333  # 0.5 colour (already a channel mean) : 1.0 depth
  isotropy_weight: 0.0    # isotropic Gaussians: no regulariser
  sil_thres: 0.5          # densify where silhouette < this (mapping.sil_thres)
  depth_error_factor: 50.0  # ... or where rendered depth is behind GT by > 50 x median error
  prune: true             # prune_gaussians
  prune_every: 20         # pruning_dict.prune_every
  prune_stop_after: 20    # pruning_dict.stop_after
  prune_opacity: 0.005    # removal_opacity_threshold
  prune_big: 0.1          # radius > 0.1 x scene radius (remove_big_after 0)
  scene_radius_depth_ratio: 2.0  # scene radius = max first-frame depth / 2
  lr_means: 0.0001        # mapping lrs (no spatial scaling upstream)
  lr_log_scales: 0.001
  lr_quats: 0.001
  lr_opacity: 0.05        # colour features: the param switch's rate (0.0025 = SplaTAM rgb_colors)
keyframes:
  every: 5                # keyframe_every
  window: 20              # mapping_window_size: window - 2 overlap-selected + last keyframe + current frame
  pixels: 1600            # keyframe_selection_overlap sample
  edge_frac: 0.03125      # 20 px border at 640 px width, as a fraction of the width
map:
  downsample: 1           # every valid depth pixel (<= 14.4k per frame at 160x90)
  init_opacity: 0.5       # logit 0
  max_gaussians: 200000   # a map beyond this has exploded: the run stops with that reason
