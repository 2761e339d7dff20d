loss:
  name: reinhard
param:
  name: linear
  feature_lr: 0.0025
  mlp:
    latent_dim: 8
    hidden: 32
    lr: 0.001
weighting:
  name: none
  floor: 0.1
  eps: 1.0e-06
  rgb_boundary_threshold: 0.01
  edge_threshold: 1.1
bitdepth:
  bits: 16
  alpha_threshold: 1.5259021896696422e-05
backbone:
  name: monogs
  tracking:
    iters: 100
    lr_rot: 0.003
    lr_trans: 0.001
    lr_exposure: 0.01
    converged_threshold: 0.0001
    alpha: 0.9
    use_gt_poses: false
  mapping:
    schedule: interleaved
    iters: 150
    keyframe_iters: 10
    interleaved_iters: 3
    init_iters: 300
    random_keyframes: 2
    pose_window: 3
    pose_lr_scale: 0.5
    isotropy_weight: 10.0
    alpha: 0.9
    prune_every: 150
    prune_offset: 50
    prune_opacity: 0.7
    prune_extent: 0.1
  keyframes:
    window: 8
    overlap: 0.9
    translation: 0.08
    min_translation: 0.05
    cutoff: 0.3
    interval: 5
  map:
    downsample_init: 2
    downsample: 8
    init_opacity: 0.5
    max_gaussians: 60000
scene:
  dataset: synthetic
  name: high_contrast
  root: data/synthetic
  folder: null
  camera: null
  preset: high_contrast
  synth_seed: 0
  synth_frames: 60
  synth_width: null
  synth_height: null
  synth: {}
  stride: 1
  max_frames: 60
  fail_ate_m: null
engine:
  device: cpu
  width: 160
  height: null
  rasterizer: fast
  dtype: float32
  threads: null
  cache_dir: null
  iteration_scale: 1.0
mlflow:
  uri: sqlite:///mlflow.db
  experiment: rawslam-study60
  retries: 3
  retry_wait_s: 1.0
  system_metrics: false
eval:
  every: 5
  color_refinement_iters: 0
  lpips_weights: null
method: ablation_hdr_reinhard
ssim_term: false
seeds:
- 0
resume: true
fault: none
sweep_name: synthetic_ablation
