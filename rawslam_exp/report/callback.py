"""Hydra callback: per-multirun setup and teardown (issue 5, point 7).

End-of-pipeline code (it rebuilds tables), so it lives beside the report builders. Registered in
``conf/config.yaml``::

    hydra:
      callbacks:
        rawslam:
          _target_: rawslam_exp.report.callback.RawslamCallback

``on_multirun_start`` gives the launch its sweep id (``<multirun dir>/sweep_id.txt``, read by every job and
recorded as ``rawslam.sweep_id``), creates the MLflow experiment once, before any job starts (parallel jobs
creating it themselves race on SQLite), and warms the numba kernel cache so jobs load compiled kernels instead
of each compiling them. ``on_multirun_end`` writes the launch's sweep table (``<multirun dir>/sweep.{md,csv,tex,
png}``, printed as Markdown), rebuilds the tables whose spec lists the sweep, and then exits non-zero if any
seed crashed (an exception or a killed process), listing them. Neither may fail the sweep before every job ran:
problems are printed and the jobs go on (each job retries on its own).
"""
from __future__ import annotations

import time
import json
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from rawslam_exp.console import console


def _warm_numba() -> str:
    """The numba kernels compiled into the cache once, in a child, before the jobs start; the jobs and their
    seeds load them (``runner.prepare_kernel_cache``: cache-loaded code, never a fresh compile, runs)."""
    from rawslam_exp.runner import prepare_kernel_cache

    start = time.perf_counter()
    if not prepare_kernel_cache():
        raise RuntimeError("the kernel-cache child process failed")
    return f"numba kernels cached in {time.perf_counter() - start:.1f} s"


class RawslamCallback(Callback):
    def __init__(self, warm_numba: bool = True, create_experiment: bool = True, rebuild_reports: bool = True):
        self.warm_numba = warm_numba
        self.create_experiment = create_experiment
        self.rebuild_reports = rebuild_reports

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = _sweep_dir(config)
        if sweep_dir is not None:
            from rawslam_exp.app import SWEEP_ID_FILE, new_sweep_id

            sweep_dir.mkdir(parents=True, exist_ok=True)
            sweep_id = new_sweep_id()
            (sweep_dir / SWEEP_ID_FILE).write_text(sweep_id + "\n")
            console.print(f"[dim]sweep id {sweep_id} (tag rawslam.sweep_id; {sweep_dir})[/dim]")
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
        sweep_dir = _sweep_dir(config)
        if self.rebuild_reports:
            if sweep_dir is not None:
                write_sweep_table(config, sweep_dir)
            try:
                from rawslam_exp import report  # looked up at call time: tests replace rebuild_for_sweep

                report.rebuild_for_sweep(config)
            except Exception as exc:  # noqa: BLE001 - the runs are recorded; reports can be rebuilt by hand
                console.print(f"[yellow]report rebuild failed: {type(exc).__name__}: {exc}[/yellow]")
        if sweep_dir is not None:
            crashed = crashed_seeds(sweep_dir)
            if crashed:
                console.print(f"[red]{len(crashed)} seed(s) crashed:[/red]")
                for line in crashed:
                    console.print(f"  {line}", markup=False, highlight=False)
                raise SystemExit(1)  # after every job ran: Hydra's own exit status for the launch


def _sweep_dir(config: DictConfig) -> Path | None:
    """The multirun folder (None outside a Hydra multirun, e.g. a callback called by a test)."""
    try:
        return Path(str(config.hydra.sweep.dir)).resolve()
    except Exception:  # noqa: BLE001 - no hydra node
        return None


def write_sweep_table(config: DictConfig, sweep_dir: Path) -> list[Path]:
    """``<sweep_dir>/sweep.{md,csv,tex,png}`` of this launch from MLflow; prints the Markdown. Never raises."""
    from rawslam_exp.app import sweep_id_for

    sweep_id = sweep_id_for(sweep_dir)
    uri = experiment = None
    try:
        from rawslam_exp.records.mlflow_client import normalize_uri
        from rawslam_exp.report.sweep import sweep_from_store, to_markdown

        uri, experiment = normalize_uri(str(config.mlflow.uri)), str(config.mlflow.experiment)
        table, written = sweep_from_store(uri, experiment, sweep_id, out=sweep_dir)
        console.print(to_markdown(table), markup=False, highlight=False, soft_wrap=True)  # a table: never re-wrapped
        console.print(f"sweep table: {', '.join(str(p) for p in written)}")
        return written
    except Exception as exc:  # noqa: BLE001 - the runs are recorded; the table can be rebuilt by hand
        console.print(f"[yellow]sweep table not written ({type(exc).__name__}: {exc}); rebuild it with "
                      f"`python -m rawslam_exp.report sweep --sweep-id {sweep_id} --experiment {experiment} "
                      f"--tracking-uri {uri} --out {sweep_dir}`[/yellow]")
        return []


def crashed_seeds(sweep_dir: Path) -> list[str]:
    """``<job dir>: seed <s>: <reason>`` for every seed of the launch that crashed (from the job summaries)."""
    from rawslam_exp.app import JOB_SUMMARY_FILE, is_crash

    out = []
    for path in sorted(Path(sweep_dir).glob(f"*/{JOB_SUMMARY_FILE}")):
        try:
            job = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        for row in job.get("seeds", []):
            if is_crash(row):
                out.append(f"{path.parent}: seed {row['seed']} ({job.get('method', '?')}): {row.get('reason')}")
    return out
