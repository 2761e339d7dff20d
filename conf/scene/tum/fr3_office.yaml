# TUM RGB-D freiburg3_long_office_household: download the sequence into ${scene.root}/rgbd_dataset_freiburg3_long_office_household
defaults:
  - scene_schema

dataset: tum
name: fr3_office
root: ${oc.env:RAWSLAM_TUM,data/tum}
folder: rgbd_dataset_freiburg3_long_office_household
camera: fr3
fail_ate_m: 2.5  # paper: a run whose ATE exceeds 2.5 m has lost the scene (TUM reported without failures)
