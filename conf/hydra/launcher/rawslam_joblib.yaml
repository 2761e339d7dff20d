# @package hydra
# Local parallel sweep: one job per core (joblib's n_jobs=-1 counts the usable CPUs, cgroup and affinity
# limits included), one torch/numba thread per job so N jobs keep N cores busy instead of N² threads fighting.
#   python -m rawslam_exp -m hydra/launcher=rawslam_joblib +sweep=smoke
# Fewer, wider jobs: hydra.launcher.n_jobs=4 hydra.job.env_set.RAWSLAM_THREADS=4 (n_jobs × threads ≈ cores).
# Named rawslam_joblib, not joblib: a file named like the plugin's schema cannot list it in its defaults
# (it would include itself) and is otherwise schema-matched with a deprecation warning on every launch.
defaults:
  - joblib@launcher

launcher:
  n_jobs: -1
  # A job never needs a pre-dispatched queue longer than the workers: a killed sweep leaves fewer
  # half-started jobs behind.
  pre_dispatch: n_jobs

job:
  # Set by Hydra around each job (hydra.job.env_set); the seed process each job spawns inherits them and
  # torch (OMP_NUM_THREADS) and numba (NUMBA_NUM_THREADS) read them when they start. engine.threads stays
  # unset, so config_hash and resume do not depend on the launcher.
  env_set:
    RAWSLAM_THREADS: "1"
    OMP_NUM_THREADS: ${.RAWSLAM_THREADS}
    MKL_NUM_THREADS: ${.RAWSLAM_THREADS}
    NUMBA_NUM_THREADS: ${.RAWSLAM_THREADS}
    # Idle OpenMP threads of torch and numba otherwise spin on the cores the other jobs need.
    OMP_WAIT_POLICY: PASSIVE
