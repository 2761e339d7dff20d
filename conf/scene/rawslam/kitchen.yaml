# RawSLAM capture (not released yet): put the scene folder at ${scene.root}/kitchen and run
#   python -m rawslam_exp.data extract ${scene.root}/kitchen
defaults:
  - scene_schema

dataset: rawslam
name: kitchen
root: ${oc.env:RAWSLAM_DATA,data/rawslam}
fail_ate_m: 2.5  # paper: a run whose ATE exceeds 2.5 m has lost the scene
