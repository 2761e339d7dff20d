# @package hydra
# Each job its own process through submitit on this machine (what a SLURM sweep does, without SLURM):
# the way to test a cluster launch locally. submitit starts every job of the sweep at once, so each gets
# one thread; its logs and pickles land in <sweep dir>/.submitit/<job id>/.
#   python -m rawslam_exp -m hydra/launcher=rawslam_submitit_local +sweep=smoke
# submitit exports CUDA_AVAILABLE_DEVICES (not CUDA_VISIBLE_DEVICES) for gpus_per_node.
defaults:
  - submitit_local@launcher

launcher:
  # The plugin's 60 min kills a full-length SLAM run; a killed job leaves its seed dir "running" and a
  # resumed sweep reruns it, but it is wasted time.
  timeout_min: 720
  cpus_per_task: 1
  name: rawslam
  gpus_per_node: 0

job:
  env_set:  # see rawslam_joblib.yaml: the seed processes inherit these
    RAWSLAM_THREADS: "1"
    OMP_NUM_THREADS: ${.RAWSLAM_THREADS}
    MKL_NUM_THREADS: ${.RAWSLAM_THREADS}
    NUMBA_NUM_THREADS: ${.RAWSLAM_THREADS}
    OMP_WAIT_POLICY: PASSIVE
