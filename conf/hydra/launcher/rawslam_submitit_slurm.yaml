# @package hydra
# SLURM through submitit: one array task per job, one GPU each; log to a shared `mlflow server`
# (docs/scale_out.md):
#   python -m rawslam_exp -m hydra/launcher=rawslam_submitit_slurm hydra.launcher.partition=gpu \
#     mlflow.uri=http://mlflow-host:5000 +sweep=main
defaults:
  - submitit_slurm@launcher

launcher:
  # A full RawSLAM sequence with three seeds runs for hours; the plugin's 60 min would time most out.
  timeout_min: 1440
  gpus_per_node: 1
  cpus_per_task: 8
  mem_gb: 32
  name: rawslam  # the SLURM job name (the default is the Python module, __main__)
  # Concurrent array tasks: keeps a 1000-job sweep from taking the whole partition (and the tracking
  # server from 1000 simultaneous clients).
  array_parallelism: 32
  # Requeue: SLURM sends USR2 signal_delay_s before the time limit and on preemption; submitit then
  # checkpoints the job (the launcher is checkpointable: it resubmits the same job) and requeues it.
  # Preemptions do not count against max_num_timeout, time-outs do. The requeued job resumes: seeds already
  # recorded in MLflow are skipped (resume=true), the interrupted seed is rerun.
  signal_delay_s: 120
  max_num_timeout: 3
  additional_parameters:
    requeue: true  # let SLURM itself requeue a preempted job, too

job:
  env_set:
    # One thread per allocated CPU: SLURM_CPUS_PER_TASK is set on the node; the fallback is cpus_per_task.
    RAWSLAM_THREADS: ${oc.env:SLURM_CPUS_PER_TASK,${...launcher.cpus_per_task}}
    OMP_NUM_THREADS: ${.RAWSLAM_THREADS}
    MKL_NUM_THREADS: ${.RAWSLAM_THREADS}
    NUMBA_NUM_THREADS: ${.RAWSLAM_THREADS}
    OMP_WAIT_POLICY: PASSIVE
