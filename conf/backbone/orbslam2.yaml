# ORB-SLAM2-style sparse RGB-D tracker on OpenCV (backbones/orbslam2.py): the tables' sparse reference.
# It has no Gaussian map and renders nothing, so rendering metrics are absent. Of the HDR-module switches only
# `bitdepth` acts (a 16-bit stream is mapped linearly by white_level to 8-bit grey: "Vanilla HDR" for a sparse
# system); `loss`, `param`, `weighting` and `ssim_term` are recorded with the run but inert.
# Values follow ORB-SLAM2's TUM RGB-D settings at 640 px unless a comment says why they differ.
defaults:
  - orbslam2_schema

name: orbslam2
white_level: 1.0            # 16-bit input: grey = clip(x / white_level, 0, 1) * 255 (linear, NOT the LDR curve)
max_depth_m: 4.0            # keypoints farther than this get no 3D point (TUM depth is unreliable beyond)
depth_edge_rel: 0.1          # no 3D point where the 3x3 depth spans more than this fraction (depth edges)
stereo_baseline_m: 0.08     # ORB-SLAM2 RGB-D virtual stereo: bf = fx * baseline (TUM mbf 40 at fx 517)
local_keyframes: 5          # tracking matches the map points of the last N keyframes (the local map)
search_radius_px: 12.0      # guided matching around the constant-velocity prediction (160 px: ~6 px/frame on fr1_rpy)
refine_radius_px: 3.0       # second search by projection at the estimated pose
max_descriptor_distance: 64 # Hamming; ORB-SLAM2 TH_HIGH 100, tighter since our search windows are large
ratio_test: 0.8             # brute-force fallback and relocalisation (ORB-SLAM2 nnratio 0.75-0.9)
ransac_iters: 100
ransac_px: 2.0              # reprojection threshold in px at the stream's width
min_inliers: 12             # fewer → lost (ORB-SLAM2: 30 at 640 px, ~4x the features of a 160-px frame)
max_lost_frames: 30         # lost this many frames in a row → early termination (BackboneStopped)
orb:
  ref_width: 640
  n_features: 1000          # ORB-SLAM2 TUM nFeatures at 640 px; scaled by width (features follow edges)
  min_features: 150
  min_features_retry: 100   # fewer keypoints → detect again with min_fast_threshold
  scale_factor: 1.2         # ORB-SLAM2 scaleFactor
  n_levels: 3               # ORB-SLAM2: 8 at 640 px; at 160 px the 4th level is too small for a patch
  min_patch_size: 15        # 31 px at 640 scaled by width, but not below this (descriptor stability)
  ini_fast_threshold: 20    # ORB-SLAM2 iniThFAST
  min_fast_threshold: 7     # ORB-SLAM2 minThFAST
keyframes:
  ratio: 0.75               # ORB-SLAM2 RGB-D thRefRatio: KF when inliers on the ref KF's points < ratio x its points seen by >= 2 KFs
  min_interval: 1
  max_interval: 30          # ORB-SLAM2 mMaxFrames = fps
local_ba:
  window: 5                 # keyframes in the local bundle adjustment (oldest fixed)
  iters: 20                 # max function evaluations of least_squares (scaled by engine.iteration_scale)
  huber_px: 2.0             # ORB-SLAM2 sqrt(7.815) ~ 2.8 for the 3-dof stereo residual
