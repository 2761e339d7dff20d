# TUM RGB-D freiburg1_desk: download the sequence into ${scene.root}/rgbd_dataset_freiburg1_desk
defaults:
  - scene_schema

dataset: tum
name: fr1_desk
root: ${oc.env:RAWSLAM_TUM,data/tum}
folder: rgbd_dataset_freiburg1_desk
camera: fr1
