# @package hydra
# The default sweep launcher (conf/config.yaml): hydra-joblib-launcher, each batch's jobs in parallel, with
# usable cores // concurrent jobs torch / numba threads each (hydra_plugins/rawslam_launcher): 8 jobs on 2
# cores run 2 at a time at one thread each, a one-job sweep runs at 2 threads. Single runs (no -m) keep all
# cores. One job at a time instead: hydra/launcher=basic. Fewer, wider jobs: hydra.launcher.n_jobs=2
# hydra.launcher.threads_per_job=4. Named rawslam_joblib, not like its schema (rawslam_joblib_schema): a file
# named like the schema it lists in its defaults would include itself.
# engine.threads stays unset, so config_hash and resume do not depend on the launcher.
defaults:
  - rawslam_joblib_schema@launcher

launcher:
  n_jobs: -1
  # A job never needs a pre-dispatched queue longer than the workers: a killed sweep leaves fewer
  # half-started jobs behind.
  pre_dispatch: n_jobs
