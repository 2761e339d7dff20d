# TUM RGB-D freiburg1_desk: download the sequence into ${scene.root}/rgbd_dataset_freiburg1_desk
defaults:
  - scene_schema

dataset: tum
name: fr1_desk
root: ${oc.env:RAWSLAM_TUM,data/tum}
folder: rgbd_dataset_freiburg1_desk
camera: fr1
fail_ate_m: 2.5  # paper: a run whose ATE exceeds 2.5 m has lost the scene (TUM reported without failures)
