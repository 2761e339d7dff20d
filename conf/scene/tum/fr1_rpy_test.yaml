# The first 100 frames of TUM freiburg1_rpy shipped in ../shared/testdata (RAWSLAM_TESTDATA).
defaults:
  - scene_schema

dataset: tum
name: fr1_rpy_test
root: ${oc.env:RAWSLAM_TESTDATA,../shared/testdata}
folder: tum_fr1_rpy_100
camera: fr1
fail_ate_m: 2.5  # paper: a run whose ATE exceeds 2.5 m has lost the scene (TUM reported without failures)
