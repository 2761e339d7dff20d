"""Records: the run directory (``rundir``), MLflow (``mlflow_store``), ``config_hash`` (``hashing``) and the
Hydra callback (``callbacks``). DESIGN.md's MLflow record and Run directory contracts are the spec.

Importing this package does not import mlflow (the seed process writes its run dir first; MLflow is loaded
only when something is logged).
"""
from rawslam_exp.records.hashing import code_version, config_hash, params_hash
from rawslam_exp.records.rundir import (find_seed_dirs, read_json, read_status, seed_dir, seed_dirs,
                                        system_metrics, utc_now, write_frames, write_json, write_status,
                                        write_text)

_LAZY = {"RecordError", "TrackingUnavailable", "SeedDirIncomplete", "Tracker", "get_or_create_experiment",
         "log_seed_dir", "find_finished_seed", "get_or_create_parent", "update_parent", "log_outside_run",
         "log_job_seeds", "parent_params", "parent_tags", "normalize_uri"}


def __getattr__(name):
    if name in _LAZY:
        from rawslam_exp.records import mlflow_store

        return getattr(mlflow_store, name)
    raise AttributeError(f"module 'rawslam_exp.records' has no attribute {name!r}")


__all__ = sorted(_LAZY | {"code_version", "config_hash", "params_hash", "find_seed_dirs", "read_json",
                          "read_status", "seed_dir", "seed_dirs", "system_metrics", "utc_now",
                          "write_frames", "write_json", "write_status", "write_text"})
