# @package _global_
# A run small enough for tests: few frames, width 80, few iterations, its own experiment.
scene:
  max_frames: 12
  # A 12-frame path is a few cm long: 10 % of it would fail any tracker on rounding, so smoke runs use a
  # fixed threshold (full runs keep the paper's rule).
  fail_ate_m: 0.05
  synth_frames: 24
  synth_width: 160
  synth_height: 90
engine:
  width: 80
  iteration_scale: 0.1
  # 12 frames of gentle motion leave MonoGS's covisibility rule at one keyframe: a keyframe at least every 4th
  # frame gives three or more, so the keyframe ATE exists (full runs keep the backbone's own rule)
  max_keyframe_gap: 4
mlflow:
  experiment: rawslam-debug
