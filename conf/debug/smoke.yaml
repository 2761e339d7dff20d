# @package _global_
# A run small enough for tests: few frames, width 80, few iterations, its own experiment.
scene:
  max_frames: 12
  synth_frames: 24
  synth_width: 160
  synth_height: 90
engine:
  width: 80
  iteration_scale: 0.1
mlflow:
  experiment: rawslam-debug
