"""Records: the run directory (``rundir``), ``config_hash`` (``hashing``) and MLflow, by job: the retrying
client and experiments (``mlflow_client``), the contract's tag names (``tags``), seed runs (``seed_log``),
parent runs (``parent_runs``), outside trajectories (``outside_runs``) and job dirs logged after the fact
(``job_sync``). DESIGN.md's MLflow record and Run directory contracts are the spec.

Importing this package does not import mlflow (the seed process writes its run dir first; MLflow is loaded
only when something is logged).
"""
from rawslam_exp.records.hashing import code_version, config_hash, params_hash
from rawslam_exp.records.rundir import (find_seed_dirs, read_json, read_status, seed_dir, seed_dirs,
                                        system_metrics, utc_now, write_frames, write_json, write_status,
                                        write_text)

#: public name → the module that defines it (loaded on first use: those modules import mlflow)
_LAZY = {
    **dict.fromkeys(("RecordError", "TrackingUnavailable", "SeedDirIncomplete", "Tracker",
                     "get_or_create_experiment", "normalize_uri"), "mlflow_client"),
    **dict.fromkeys(("log_seed_dir", "find_finished_seed"), "seed_log"),
    **dict.fromkeys(("get_or_create_parent", "update_parent", "parent_params", "parent_tags"), "parent_runs"),
    "log_outside_run": "outside_runs",
    "log_job_seeds": "job_sync",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"rawslam_exp.records.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'rawslam_exp.records' has no attribute {name!r}")


__all__ = sorted(set(_LAZY) | {"code_version", "config_hash", "params_hash", "find_seed_dirs", "read_json",
                          "read_status", "seed_dir", "seed_dirs", "system_metrics", "utc_now",
                          "write_frames", "write_json", "write_status", "write_text"})
