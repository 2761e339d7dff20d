# MonoGS-style RGB-D SLAM, single process. Values follow MonoGS configs/rgbd/tum/base_config.yaml unless a
# comment says why they differ (mostly: our frames are 160 px wide instead of 640, so pixel-count knobs shrink).
defaults:
  - monogs_schema

name: monogs
tracking:
  iters: 100              # MonoGS tracking_itr_num
  lr_rot: 0.003           # MonoGS lr.cam_rot_delta
  lr_trans: 0.001         # MonoGS lr.cam_trans_delta
  lr_exposure: 0.01       # MonoGS exposure a, b
  converged_threshold: 1.0e-4  # stop when the SE(3) increment norm is below this
  alpha: 0.9              # 0.9 photometric + 0.1 depth (MonoGS Training.alpha)
  use_gt_poses: false     # map with GT poses (isolates map quality from tracking)
mapping:
  schedule: interleaved   # per_keyframe (MonoGS single_thread) | interleaved (stands in for its concurrent backend)
  iters: 150              # per_keyframe: iterations after each keyframe (MonoGS mapping_itr_num)
  keyframe_iters: 10      # interleaved: iterations when a keyframe arrives (MonoGS backend: 10)
  interleaved_iters: 3    # interleaved: iterations after every tracked frame
  init_iters: 300         # initial map optimisation on frame 0 (MonoGS init_itr_num 1050 at 640x480)
  random_keyframes: 2     # older keyframes added to each mapping iteration (MonoGS: 2)
  pose_window: 3          # window keyframes whose poses mapping refines (MonoGS pose_window)
  pose_lr_scale: 0.5      # mapping refines poses at half the tracking rate
  isotropy_weight: 10.0   # MonoGS backend
  alpha: 0.9
  prune_every: 150        # MonoGS gaussian_update_every
  prune_offset: 50        # MonoGS gaussian_update_offset
  prune_opacity: 0.7      # MonoGS gaussian_th
  prune_extent: 0.1       # prune Gaussians larger than this fraction of the scene extent (3DGS)
keyframes:
  window: 8               # MonoGS window_size
  overlap: 0.9            # MonoGS kf_overlap
  translation: 0.08       # MonoGS kf_translation (× median depth)
  min_translation: 0.05   # MonoGS kf_min_translation (× median depth)
  cutoff: 0.3             # MonoGS kf_cutoff: drop window keyframes with overlap <= this
  interval: 5             # MonoGS kf_interval (used by per_keyframe, and while the window fills)
map:
  downsample_init: 2      # MonoGS pcd_downsample_init 32 at 640x480; 160x90 has 21x fewer pixels
  downsample: 8           # MonoGS pcd_downsample 128 at 640x480
  init_opacity: 0.5
  max_gaussians: 60000    # a map beyond this has exploded: the run stops with that reason
