# TUM RGB-D freiburg3_long_office_household: download the sequence into ${scene.root}/rgbd_dataset_freiburg3_long_office_household
defaults:
  - scene_schema

dataset: tum
name: fr3_office
root: ${oc.env:RAWSLAM_TUM,data/tum}
folder: rgbd_dataset_freiburg3_long_office_household
camera: fr3
