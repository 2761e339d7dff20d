# Generated on first use under ${scene.root} (a file lock keeps parallel jobs from racing).
defaults:
  - scene_schema

dataset: synthetic
name: dark_candles
preset: dark_candles
root: ${oc.env:RAWSLAM_SYNTH_ROOT,data/synthetic}
