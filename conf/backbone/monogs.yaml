# MonoGS-style RGB-D SLAM (single process). Hyperparameters follow MonoGS configs/rgbd/base_config.yaml.
name: monogs
tracking:
  iters: 100
