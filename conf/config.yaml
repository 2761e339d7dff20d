# Entry config. The defaults order sets precedence: the method preset comes after the switch groups so it
# can set them; command-line group choices (loss=l1 …) still win over the preset.
defaults:
  - rawslam_schema
  - loss: l1
  - param: linear
  - weighting: none
  - bitdepth: "16"
  - backbone: monogs
  - scene: synthetic/standard
  - method: ours_hdr
  - debug: null
  - override hydra/launcher: rawslam_joblib  # -m: jobs in parallel, threads split between them (bench sweep)
  - _self_

hydra:
  callbacks:
    rawslam:  # sweep id, MLflow experiment and kernel warm-up at the start; the sweep table and exit status at the end
      _target_: rawslam_exp.report.callback.RawslamCallback
  job_logging:
    root:
      handlers: [file]  # the run's messages go to <job dir>/__main__.log; the terminal shows the rich console
  job:
    chdir: false  # relative paths and sqlite:///mlflow.db resolve against the launch directory
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}  # to the microsecond: two runs launched in one second must not share a dir
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
    subdir: ${hydra.job.num}
