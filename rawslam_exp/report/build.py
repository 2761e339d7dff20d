"""Build and write tables: spec + seed runs → ``TableResult`` → ``DIR/TABLE.tex|.md|.csv`` (+ ``.stats.csv``,
and ``.kendall.csv`` with ``--compare-published``)."""
from __future__ import annotations

from pathlib import Path
from typing import Iterable

import pandas as pd

from rawslam_exp.report import render
from rawslam_exp.report.aggregate import TableResult, aggregate
from rawslam_exp.report.load import ReportError, load_seed_runs
from rawslam_exp.report.published import kendall_frame, load_published
from rawslam_exp.report.spec import REPORTS_DIR, TABLES, load_metrics, load_spec
from rawslam_exp.report.stats import stats_frame

FORMATS = ("tex", "md", "csv")
DEFAULT_URI = "sqlite:///mlflow.db"
DEFAULT_EXPERIMENT = "rawslam"
DEFAULT_OUT = Path("reports/out")


def build_table(name: str, runs: pd.DataFrame, *, ate: str = "ate_rmse_cm", compare: bool = False,
                reports_dir: Path | str = REPORTS_DIR, experiment: str | None = None,
                sweep: str | None = None) -> TableResult:
    spec = load_spec(name, reports_dir).with_ate(ate)
    if spec.layout == "dataset":
        raise ReportError(f"table {name!r} reads scene folders (--data-root), not MLflow runs")
    res = aggregate(spec, runs, load_metrics(Path(reports_dir)))
    res.experiment, res.sweep = experiment, sweep
    res.published = load_published(spec)
    if res.published is not None and res.dataset != spec.dataset:
        # the paper's values are for its own scenes; a smoke sweep on a synthetic scene is not compared
        res.published = None
        if compare:
            res.notes.append(f"the paper's values are for {spec.dataset} scenes: not compared")
    if compare and ate == "ate_paper_cm" and res.published is not None:
        res.notes.append("ATE columns show ate_paper_cm (each backbone's own upstream protocol, as the paper keeps "
                         "the tested baselines' alignment), compared with the paper's ATE")
    elif compare and ate != "ate_rmse_cm" and res.published is not None:
        res.notes.append(f"paper columns for {ate} show the paper's ATE RMSE (the only ATE it reports)")
    if compare:
        if res.published is None and spec.published is not None and not spec.published.is_file():
            res.notes.append(f"no published values for this table ({spec.published})")
        res.kendall = kendall_frame(res)
    return res


def write_table(res: TableResult, out_dir: Path | str, formats: Iterable[str] = FORMATS,
                compare: bool = False) -> list[Path]:
    out_dir = Path(out_dir)
    if not any(e.n_runs for e in res.entries):  # no run matches any row: an empty table is not written
        return []
    out_dir.mkdir(parents=True, exist_ok=True)
    name, written = res.spec.name, []
    writers = {"tex": render.to_latex, "md": render.to_markdown, "csv": render.to_csv}
    for f in formats:
        if f not in writers:
            raise ReportError(f"--format: unknown format {f!r} (expected {', '.join(FORMATS)})")
        p = out_dir / f"{name}.{f}"
        p.write_text(writers[f](res, compare))
        written.append(p)
    if "csv" in formats:
        p = out_dir / f"{name}.stats.csv"
        stats_frame(res).to_csv(p, index=False, float_format="%.10g")
        written.append(p)
        if compare and res.kendall is not None:
            p = out_dir / f"{name}.kendall.csv"
            res.kendall.to_csv(p, index=False, float_format="%.10g")
            written.append(p)
    if res.spec.plot:
        from rawslam_exp.report.table_plots import plot_table

        p = plot_table(res, out_dir / f"{name}.png")
        if p is not None:
            written.append(p)
    return written


def run_tables(tables: list[str], *, uri: str = DEFAULT_URI, experiment: str = DEFAULT_EXPERIMENT,
               sweep: str | None = None, out: Path | str = DEFAULT_OUT, formats: Iterable[str] = FORMATS,
               ate: str = "ate_rmse_cm", compare: bool = False, data_root: Path | str | None = None,
               reports_dir: Path | str = REPORTS_DIR, runs_file: Path | str | None = None) -> dict[str, list[Path]]:
    """Build ``tables`` (names; ``all`` expands) reading the store once; returns the files written per table.
    ``runs_file``: read the runs from a ``report export`` CSV instead of MLflow at ``uri``."""
    if "all" in tables:
        tables = list(TABLES)
    unknown = [t for t in tables if t not in TABLES]
    if unknown:
        raise ReportError(f"unknown table(s) {unknown} (tables: {', '.join(TABLES)}, all, figures)")
    formats = list(formats)
    written: dict[str, list[Path]] = {}
    runs = None
    for t in tables:
        if t == "dataset":
            from rawslam_exp.report.dataset import build_dataset_table

            written[t] = build_dataset_table(data_root, out, formats, compare=compare, reports_dir=reports_dir)
            continue
        if runs is None:
            runs = load_seed_runs(uri, experiment, sweep, runs_file=runs_file)
        try:
            res = build_table(t, runs, ate=ate, compare=compare, reports_dir=reports_dir, experiment=experiment,
                              sweep=sweep)
        except ReportError:
            raise
        except Exception as exc:  # name the table and the store in whatever went wrong
            raise ReportError(f"table {t!r} from experiment {experiment!r} at {runs_file or uri}: "
                              f"{type(exc).__name__}: {exc}") from exc
        written[t] = write_table(res, out, formats, compare)
    return written


def tables_for_sweep(sweep: str, reports_dir: Path | str = REPORTS_DIR) -> list[str]:
    out = []
    for t in TABLES:
        spec = load_spec(t, reports_dir)
        if sweep in spec.sweeps:
            out.append(t)
    return out
