# TUM RGB-D freiburg2_xyz: download the sequence into ${scene.root}/rgbd_dataset_freiburg2_xyz
defaults:
  - scene_schema

dataset: tum
name: fr2_xyz
root: ${oc.env:RAWSLAM_TUM,data/tum}
folder: rgbd_dataset_freiburg2_xyz
camera: fr2
fail_ate_m: 2.5  # paper: a run whose ATE exceeds 2.5 m has lost the scene (TUM reported without failures)
