# Generated on first use under ${scene.root} (a file lock keeps parallel jobs from racing).
defaults:
  - scene_schema

dataset: synthetic
name: sunlit_window
preset: sunlit_window
root: ${oc.env:RAWSLAM_SYNTH_ROOT,data/synthetic}
