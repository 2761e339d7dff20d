# Generated on first use under ${scene.root} (a file lock keeps parallel jobs from racing).
defaults:
  - scene_schema

dataset: synthetic
name: high_contrast
preset: high_contrast
root: ${oc.env:RAWSLAM_SYNTH_ROOT,data/synthetic}
