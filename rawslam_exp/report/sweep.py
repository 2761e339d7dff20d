"""The sweep table: one row per configuration (job) of one multirun launch (``rawslam.sweep_id``), a column per
override key the launch varied, the headline metrics as mean ± std over the surviving seeds.

``python -m rawslam_exp.report sweep [--sweep-id ID | --latest]`` and the Hydra callback at the end of a
multirun both call :func:`build_sweep` and :func:`write_sweep`, so both write the same
``sweep.{csv,md,tex,png}``. The input is a pandas DataFrame in ``mlflow.search_runs`` layout (``run_id``,
``status``, ``start_time``, ``params.<k>``, ``metrics.<k>``, ``tags.<k>``), so a CSV export of the runs serves
as well as the store.

Columns: the varied override keys (``loss``, ``param`` …, each job's ``rawslam.overrides``; the contract
params that differ when a record has none; a varied ``method`` is the next column), ``method`` (the recorded
label), ``n_ok``, ``n_failed``, ``n_reused`` (seeds an earlier launch recorded and this one resumed over, tag
``rawslam.reused_in``: a resumed multirun's table covers every configuration it launched, not only the seeds it
ran), then per headline metric ``<key>`` (mean over ok seeds) and ``<key>_std`` (sample std; empty for one
seed). The best
value per metric column is bold in Markdown and LaTeX and listed in the CSV's ``best`` column.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from rawslam_exp.report.spec import load_metrics

#: the metrics a sweep table shows, in this order, when any surviving seed recorded them
HEADLINE_METRICS = ("ate_rmse_cm", "psnr", "ssim", "lpips", "psnr_mu", "depth_l1_all_cm", "fps")
#: contract params compared when a record carries no overrides (outside runs, older records)
FALLBACK_KEYS = ("backbone", "dataset", "scene", "bitdepth", "loss", "param", "weighting", "ssim_term")
SWEEP_FILES = ("csv", "md", "tex", "png")


@dataclass
class SweepTable:
    sweep_id: str
    frame: pd.DataFrame  # the CSV: one row per configuration
    keys: list[str]  # varied override keys (the first columns)
    metrics: list[str]  # headline metrics present
    best: dict[str, int] = field(default_factory=dict)  # metric -> row position of the best mean
    seed_values: dict[str, list[list[float]]] = field(default_factory=dict)  # metric -> per row, ok seeds' values

    @property
    def n_configurations(self) -> int:
        return len(self.frame)


def _col(df: pd.DataFrame, name: str) -> pd.Series:
    return df[name] if name in df.columns else pd.Series([None] * len(df), index=df.index, dtype=object)


def _job_key(df: pd.DataFrame) -> pd.Series:
    """A job: its configuration and its overrides (jobs that differ only in what config_hash leaves out, e.g.
    ``fault=…``, stay apart)."""
    return _col(df, "params.config_hash").astype(str) + "|" + _col(df, "tags.rawslam.overrides").fillna("").astype(str)


def reused_in(df: pd.DataFrame, sweep_id: str) -> pd.Series:
    """Records an earlier launch made that launch ``sweep_id`` resumed over (tag ``rawslam.reused_in``)."""
    lists = _col(df, "tags.rawslam.reused_in").fillna("").astype(str).str.split(",")
    return lists.apply(lambda ids: str(sweep_id) in ids).astype(bool)


def in_sweep(df: pd.DataFrame, sweep_id: str) -> pd.Series:
    """The records of launch ``sweep_id``: the seeds it ran, and those it skipped as already recorded."""
    return (_col(df, "tags.rawslam.sweep_id").astype(str) == str(sweep_id)) | reused_in(df, sweep_id)


def seed_records(runs: pd.DataFrame, sweep_id: str | None = None) -> pd.DataFrame:
    """Complete seed records (not RUNNING), the latest per (job, seed): of one sweep id, or (None) every
    record not superseded."""
    if runs.empty:
        return runs
    df = runs[_col(runs, "tags.rawslam.role").astype(str) == "seed"]
    df = df[_col(df, "status").astype(str) != "RUNNING"]
    if sweep_id is not None:
        # Within one launch every job ran each seed once; "superseded" there only means that another job of the
        # same config_hash (e.g. fault=… differs) logged the seed later, so it does not drop a record here.
        df = df[in_sweep(df, sweep_id)]
    else:
        df = df[_col(df, "tags.rawslam.superseded_by").isna() | (_col(df, "tags.rawslam.superseded_by") == "")]
    if df.empty:
        return df
    key = _job_key(df) + "/" + _col(df, "params.seed").astype(str)
    return df.assign(_key=key).sort_values("start_time").drop_duplicates("_key", keep="last").drop(columns="_key")


def latest_sweep_id(runs: pd.DataFrame) -> str | None:
    """The sweep id of the most recently started seed run that has one."""
    df = seed_records(runs)
    if df.empty or "tags.rawslam.sweep_id" not in df.columns:
        return None
    df = df[df["tags.rawslam.sweep_id"].notna() & (df["tags.rawslam.sweep_id"] != "")]
    return None if df.empty else str(df.sort_values("start_time")["tags.rawslam.sweep_id"].iloc[-1])


def _overrides(value) -> dict[str, str]:
    """``rawslam.overrides`` (a JSON list of ``key=value``) → {key: value}; ``+``/``++``/``~`` dropped."""
    if not isinstance(value, str) or not value:
        return {}
    try:
        items = json.loads(value)
    except ValueError:
        return {}
    out = {}
    for item in items:
        key, _, val = str(item).partition("=")
        out[key.lstrip("+~")] = val
    return out


def build_sweep(runs: pd.DataFrame, sweep_id: str, metrics_spec: dict | None = None) -> SweepTable:
    """The sweep table of ``sweep_id`` from runs in ``mlflow.search_runs`` layout."""
    metrics_spec = metrics_spec if metrics_spec is not None else load_metrics()
    df = seed_records(runs, sweep_id)
    if df.empty:
        return SweepTable(sweep_id, pd.DataFrame(), [], [])
    groups = [g for _, g in df.groupby(_job_key(df), sort=False)]
    choices = []
    for g in groups:
        first = g.sort_values("start_time").iloc[0]
        ov = _overrides(first.get("tags.rawslam.overrides"))
        choices.append(ov if ov else {k: str(first.get(f"params.{k}")) for k in FALLBACK_KEYS})
    all_keys = list(dict.fromkeys(k for c in choices for k in c))
    # a varied `method=` needs no column of its own: the `method` column shows the recorded label, preset first
    keys = [k for k in all_keys if k != "method" and len({c.get(k, "") for c in choices}) > 1]
    ok_mask = [(_col(g, "tags.rawslam.status").astype(str) == "ok") for g in groups]
    present = [m for m in HEADLINE_METRICS
               if any(f"metrics.{m}" in g.columns and g.loc[ok, f"metrics.{m}"].notna().any()
                      for g, ok in zip(groups, ok_mask))]
    rows, seed_values = [], {m: [] for m in present}
    for g, ok, c in zip(groups, ok_mask, choices):
        row = {k: c.get(k, "") for k in keys}
        row["method"] = str(g["params.method"].iloc[0]) if "params.method" in g.columns else ""
        row["n_ok"], row["n_failed"] = int(ok.sum()), int((~ok).sum())
        row["n_reused"] = int(reused_in(g, sweep_id).sum())
        for m in present:
            vals = pd.to_numeric(g.loc[ok, f"metrics.{m}"], errors="coerce").dropna() if f"metrics.{m}" in g else []
            vals = [float(v) for v in vals]
            seed_values[m].append(vals)
            row[m] = float(np.mean(vals)) if vals else np.nan
            row[f"{m}_std"] = float(np.std(vals, ddof=1)) if len(vals) > 1 else np.nan
        row["config_hash"] = str(g["params.config_hash"].iloc[0]) if "params.config_hash" in g.columns else ""
        rows.append(row)
    frame = pd.DataFrame(rows)
    order = frame.sort_values(keys or ["method"], kind="stable").index
    frame = frame.loc[order].reset_index(drop=True)
    seed_values = {m: [v[i] for i in order] for m, v in seed_values.items()}
    best = {}
    for m in present:
        col = frame[m]
        if col.notna().sum() >= 2:  # one value is not "best" of anything
            higher = metrics_spec[m].better == "higher" if m in metrics_spec else False
            best[m] = int(col.idxmax() if higher else col.idxmin())
    frame["best"] = [",".join(m for m in present if best.get(m) == i) for i in range(len(frame))]
    return SweepTable(sweep_id, frame, keys, present, best, seed_values)


def _digits(m: str, metrics_spec: dict) -> int:
    return metrics_spec[m].digits if m in metrics_spec else 3


def display_frame(table: SweepTable, *, bold: tuple[str, str], metrics_spec: dict | None = None) -> pd.DataFrame:
    """The table as text cells: ``mean ± std`` per metric (rounded as the paper tables), the best in ``bold``."""
    metrics_spec = metrics_spec if metrics_spec is not None else load_metrics()
    counts = ["n_ok", "n_failed"] + (["n_reused"] if table.frame["n_reused"].any() else [])
    out = table.frame[[*table.keys, "method", *counts]].copy()
    for m in table.metrics:
        d = _digits(m, metrics_spec)
        cells = []
        for i, (mean, std) in enumerate(zip(table.frame[m], table.frame[f"{m}_std"])):
            if not np.isfinite(mean):
                cells.append("–")
                continue
            text = f"{mean:.{d}f}" + (f" ± {std:.{d}f}" if np.isfinite(std) else "")
            cells.append(f"{bold[0]}{text}{bold[1]}" if table.best.get(m) == i else text)
        out[m] = cells
    return out


def to_markdown(table: SweepTable) -> str:
    if table.frame.empty:
        return f"**sweep {table.sweep_id}**: no seed runs\n"
    body = display_frame(table, bold=("**", "**")).to_markdown(index=False, disable_numparse=True)
    reused = (" n_reused of them were recorded by an earlier launch and resumed over (not rerun)."
              if table.frame["n_reused"].any() else "")
    return (f"**sweep {table.sweep_id}**: {table.n_configurations} configuration(s); mean ± std over the surviving "
            f"seeds (n_ok); best per column in bold.{reused}\n\n{body}\n")


def to_latex(table: SweepTable) -> str:
    shown = display_frame(table, bold=("\\textbf{", "}"))
    shown = shown.rename(columns=lambda c: str(c).replace("_", "\\_"))
    for col in shown.columns:
        shown[col] = [str(v).replace("_", "\\_").replace("±", "$\\pm$").replace("–", "--") for v in shown[col]]
    return shown.to_latex(index=False, escape=False, caption=f"Sweep {table.sweep_id}: mean $\\pm$ std over the "
                          "surviving seeds; best per column in bold.", label=f"tab:sweep:{table.sweep_id}")


def plot_sweep(table: SweepTable, path: Path) -> Path | None:
    """One panel per headline metric: each configuration's mean (bar) and its seeds (dots)."""
    if table.frame.empty or not table.metrics:
        return None
    from matplotlib.figure import Figure

    labels = [" ".join(f"{k}={table.frame.at[i, k]}" for k in table.keys) or table.frame.at[i, "method"]
              for i in range(len(table.frame))]
    n = len(table.metrics)
    fig = Figure(figsize=(min(4.0 * n, 16), 3.6), dpi=110)
    x = np.arange(len(labels))
    for j, m in enumerate(table.metrics):
        ax = fig.add_subplot(1, n, j + 1)
        ax.bar(x, table.frame[m].fillna(0.0), color="#9ecae1")
        for i, vals in enumerate(table.seed_values[m]):
            ax.plot([i] * len(vals), vals, "o", color="#08519c", ms=4)
        ax.set_title(m, fontsize=9)
        ax.set_xticks(x)
        ax.set_xticklabels(labels, rotation=45, ha="right", fontsize=7)
    fig.suptitle(f"sweep {table.sweep_id}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    return path


def write_sweep(table: SweepTable, out_dir: Path | str) -> list[Path]:
    """``out_dir/sweep.{csv,md,tex,png}`` (nothing for a sweep without seed runs)."""
    if table.frame.empty:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    csv = out_dir / "sweep.csv"
    table.frame.to_csv(csv, index=False, float_format="%.10g")
    (out_dir / "sweep.md").write_text(to_markdown(table))
    (out_dir / "sweep.tex").write_text(to_latex(table))
    written += [csv, out_dir / "sweep.md", out_dir / "sweep.tex"]
    png = plot_sweep(table, out_dir / "sweep.png")
    if png is not None:
        written.append(png)
    return written


def _launch_runs(uri: str, experiment: str, sweep_id: str) -> pd.DataFrame:
    """The seed runs launch ``sweep_id`` ran or resumed over, from MLflow."""
    from rawslam_exp.report.load import search_seed_runs

    ran = search_seed_runs(uri, experiment, f"tags.`rawslam.sweep_id` = '{sweep_id}'")
    reused = search_seed_runs(uri, experiment, f"tags.`rawslam.reused_in` LIKE '%{sweep_id}%'")
    if reused.empty:
        return ran
    both = pd.concat([ran, reused[reused_in(reused, sweep_id)]], ignore_index=True)
    return both.drop_duplicates("run_id").reset_index(drop=True)


def sweep_from_store(uri: str | None, experiment: str | None, sweep_id: str | None = None, *,
                     out: Path | str | None = None, runs_file: Path | str | None = None) -> tuple[SweepTable, list[Path]]:
    """Build (and with ``out``, write) the sweep table of ``sweep_id`` (None: the latest) from MLflow alone, or
    from a ``report export`` CSV (``runs_file``, MLflow's search_runs layout) instead of ``uri``."""
    from rawslam_exp.report.load import ReportError, read_runs_file, search_seed_runs

    if runs_file is not None:
        runs = read_runs_file(runs_file)
        keep = runs.get("tags.rawslam.role", pd.Series(index=runs.index, dtype=object)) == "seed"
        if experiment is not None and "experiment_name" in runs.columns:
            keep &= runs["experiment_name"] == experiment
        runs = runs[keep].reset_index(drop=True)
        where = f"runs file {runs_file}"
        if sweep_id is not None:
            runs = runs[in_sweep(runs, sweep_id)].reset_index(drop=True)
    else:
        where = f"experiment {experiment!r} at {uri}"
        runs = search_seed_runs(uri, experiment) if sweep_id is None else _launch_runs(uri, experiment, sweep_id)
    if sweep_id is None:
        sweep_id = latest_sweep_id(runs)
        if sweep_id is None:
            raise ReportError(f"no seed run in {where} carries a rawslam.sweep_id "
                              f"(a multirun, `python -m rawslam_exp -m …`, records one)")
        if runs_file is None:
            runs = _launch_runs(uri, experiment, sweep_id)
    table = build_sweep(runs, sweep_id)
    if table.frame.empty:
        raise ReportError(f"no seed runs of sweep {sweep_id!r} in {where}")
    return table, (write_sweep(table, out) if out is not None else [])
