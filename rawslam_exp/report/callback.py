"""Hydra callback: per-multirun setup and teardown (issue 5, point 7).

End-of-pipeline code (it rebuilds tables), so it lives beside the report builders. Registered in
``conf/config.yaml``::

    hydra:
      callbacks:
        rawslam:
          _target_: rawslam_exp.report.callback.RawslamCallback

``on_multirun_start`` creates the MLflow experiment once, before any job starts (parallel jobs creating it
themselves race on SQLite), and warms the numba kernel cache so jobs load compiled kernels instead of each
compiling them. ``on_multirun_end`` rebuilds the sweep's reports. Neither
may fail the sweep: problems are printed and the jobs go on (each job retries on its own).
"""
from __future__ import annotations

import time
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from rawslam_exp.console import console


def _warm_numba() -> str:
    """The engine's own warm-up (compile or load the numba kernels once, before the jobs start)."""
    from rawslam_exp.engine.render import fast

    warm_up = getattr(fast, "warm_up", None)
    if not callable(warm_up):
        return "rawslam_exp.engine.render.fast has no warm_up(): nothing to warm"
    start = time.perf_counter()
    warm_up()
    return f"numba kernels warmed in {time.perf_counter() - start:.1f} s"


class RawslamCallback(Callback):
    def __init__(self, warm_numba: bool = True, create_experiment: bool = True, rebuild_reports: bool = True):
        self.warm_numba = warm_numba
        self.create_experiment = create_experiment
        self.rebuild_reports = rebuild_reports

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        if self.create_experiment:
            uri = experiment = None
            try:
                from rawslam_exp.records.mlflow_client import get_or_create_experiment, normalize_uri

                ml = config.mlflow
                uri, experiment = normalize_uri(ml.uri), str(ml.experiment)
                exp_id = get_or_create_experiment(uri, experiment, retries=int(ml.get("retries", 3)),
                                                  retry_wait_s=float(ml.get("retry_wait_s", 1.0)))
                console.print(f"[dim]mlflow: experiment {experiment!r} (id {exp_id}) at {uri}[/dim]")
            except Exception as exc:  # noqa: BLE001 - jobs retry themselves and keep their run dirs
                console.print(f"[yellow]mlflow: could not create experiment {experiment!r} at {uri}: "
                              f"{type(exc).__name__}: {exc}; jobs will try again and keep their run "
                              f"directories for `python -m rawslam_exp.sync`[/yellow]")
        if self.warm_numba:
            try:
                console.print(f"[dim]{_warm_numba()}[/dim]")
            except Exception as exc:  # noqa: BLE001 - a cold cache is slow, not wrong
                console.print(f"[yellow]numba warm-up failed ({type(exc).__name__}: {exc}); "
                              f"jobs compile their kernels themselves[/yellow]")

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        if not self.rebuild_reports:
            return
        try:
            from rawslam_exp import report  # looked up at call time: tests replace rebuild_for_sweep

            report.rebuild_for_sweep(config)
        except Exception as exc:  # noqa: BLE001 - the runs are recorded; reports can be rebuilt by hand
            console.print(f"[yellow]report rebuild failed: {type(exc).__name__}: {exc}[/yellow]")
