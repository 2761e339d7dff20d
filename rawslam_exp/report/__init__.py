"""Report builders: every paper table regenerated from MLflow seed runs (issue 6).

``python -m rawslam_exp.report TABLE …`` (see ``__main__``) builds a table; ``rebuild_for_sweep(config)`` is what
the Hydra ``on_multirun_end`` callback (``callback.py``) calls to rebuild the tables a sweep feeds, after it wrote
the launch's own sweep table (``sweep.py``). Table specifications are data
in ``reports/*.yaml``; the paper's values in ``reports/published/*.csv``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from rawslam_exp.report.build import (DEFAULT_EXPERIMENT, DEFAULT_OUT, DEFAULT_URI, FORMATS, build_table,
                                      run_tables, tables_for_sweep, write_table)
from rawslam_exp.report.load import ReportError, load_seed_runs
from rawslam_exp.report.spec import TABLES, load_spec

__all__ = ["TABLES", "ReportError", "build_table", "load_seed_runs", "load_spec", "rebuild_for_sweep",
           "run_tables", "tables_for_sweep", "write_table"]


def _get(cfg: Any, dotted: str, default: Any = None) -> Any:
    cur = cfg
    for part in dotted.split("."):
        try:
            cur = cur[part] if isinstance(cur, dict) else getattr(cur, part)
        except Exception:  # noqa: BLE001 - DictConfig raises several kinds on a missing key
            return default
        if cur is None:
            return default
    return cur


def rebuild_for_sweep(config: Any, out_root: Path | str = DEFAULT_OUT) -> dict[str, list[Path]]:
    """Rebuild the tables whose spec lists this sweep (``sweeps:``), from the sweep's own seed runs, into
    ``<out_root>/<sweep>/``. Never raises: the runs are recorded and the CLI can rebuild any time."""
    from rawslam_exp.console import console

    sweep = str(_get(config, "sweep_name", "adhoc"))
    uri = str(_get(config, "mlflow.uri", DEFAULT_URI))
    experiment = str(_get(config, "mlflow.experiment", DEFAULT_EXPERIMENT))
    try:
        tables = tables_for_sweep(sweep)
        if not tables:
            console.print(f"[dim]reports: no table lists sweep {sweep!r}; nothing to rebuild[/dim]")
            return {}
        out = Path(out_root) / sweep
        written = run_tables(tables, uri=uri, experiment=experiment, sweep=sweep, out=out)
        console.print(f"reports: rebuilt {', '.join(written)} for sweep {sweep!r} from experiment {experiment!r} "
                      f"at {uri} into {out}/")
        return written
    except Exception as exc:  # noqa: BLE001 - a report problem never fails the sweep
        console.print(f"[yellow]reports: could not rebuild the tables of sweep {sweep!r} (experiment {experiment!r} "
                      f"at {uri}): {type(exc).__name__}: {exc}; rebuild with `python -m rawslam_exp.report all "
                      f"--experiment {experiment} --sweep {sweep}`[/yellow]")
        return {}
