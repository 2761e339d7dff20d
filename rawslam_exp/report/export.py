"""``python -m rawslam_exp.report export --experiment NAME [--experiment NAME …] --out FILE [--tracking-uri URI]``:
the runs a table reads, kept as data (issue 16).

One CSV in MLflow's ``search_runs`` layout — ``run_id``, ``experiment_id``, ``status`` (MLflow's run status),
``start_time`` / ``end_time`` (integer milliseconds, what the latest-run rule compares), ``artifact_uri``, then
``params.<key>``, ``metrics.<key>`` (the latest value) and ``tags.<key>`` — plus ``experiment_name`` and, for
metrics logged at several steps (the ``diagnose basin`` curves), ``history.<key>``: a JSON object
``{step: value}``. Exported: every seed run (``tags.rawslam.role = seed``, whatever its status; the readers
apply the same filters as on MLflow) and every ``diagnose basin`` record (``tags.rawslam.diagnostic = basin``);
per-frame step metrics (``frame/…``, ``system/…``) are left out, as no table reads them. A run that
``report import`` logged from such a file is written under the run id and artifact URI it had there, so an export
after an import reproduces the file's rows (``report/import_runs.py``).

Every report builds from such a file with ``--runs FILE`` instead of ``--tracking-uri``
(``report.load.load_seed_runs(..., runs_file=FILE)``).
"""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from rawslam_exp.report.import_runs import TAG_IMPORTED_ARTIFACT_URI, TAG_IMPORTED_RUN_ID
from rawslam_exp.report.load import RUNS_FILE_COLUMNS, ReportError, client_for, experiment_id, search_all_runs

#: The runs a table reads (MLflow filter strings, OR-ed).
EXPORT_FILTERS = ("tags.`rawslam.role` = 'seed'", "tags.`rawslam.diagnostic` = 'basin'")
SKIPPED_METRIC_PREFIXES = ("frame/", "system/")


def runs_frame(uri: str, experiments: list[str]) -> pd.DataFrame:
    """The export's rows for ``experiments`` at ``uri`` (sorted by experiment, start time, run id)."""
    if not experiments:
        raise ReportError("export: name at least one --experiment")
    client = client_for(uri)
    records, seen = [], set()
    for name in experiments:
        exp_id = experiment_id(client, uri, name)
        for filt in EXPORT_FILTERS:
            for run in search_all_runs(client, exp_id, filt):
                if run.info.run_id in seen:
                    continue
                seen.add(run.info.run_id)
                tags = run.data.tags  # an imported run is written under the id and artifacts it came with
                rec = {"run_id": tags.get(TAG_IMPORTED_RUN_ID, run.info.run_id), "experiment_id": exp_id,
                       "experiment_name": name, "status": run.info.status, "start_time": run.info.start_time,
                       "end_time": run.info.end_time,
                       "artifact_uri": tags.get(TAG_IMPORTED_ARTIFACT_URI, run.info.artifact_uri)}
                for k, v in run.data.params.items():
                    rec[f"params.{k}"] = v
                for k, v in run.data.metrics.items():
                    if k.startswith(SKIPPED_METRIC_PREFIXES):
                        continue
                    rec[f"metrics.{k}"] = float(v)
                    if run.data.tags.get("rawslam.diagnostic") == "basin":
                        hist = client.get_metric_history(run.info.run_id, k)
                        if len({m.step for m in hist}) > 1:  # a curve: keep every step
                            rec[f"history.{k}"] = json.dumps({str(m.step): m.value for m in
                                                              sorted(hist, key=lambda m: (m.step, m.timestamp))})
                for k, v in run.data.tags.items():
                    # MLflow's own bookkeeping (source, user, log-model history), and where an import came from
                    if not k.startswith("mlflow.") and k not in (TAG_IMPORTED_RUN_ID, TAG_IMPORTED_ARTIFACT_URI):
                        rec[f"tags.{k}"] = v
                records.append(rec)
    df = pd.DataFrame.from_records(records)
    for c in RUNS_FILE_COLUMNS:
        if c not in df.columns:
            df[c] = pd.Series(dtype=object)
    rest = sorted(c for c in df.columns if c not in RUNS_FILE_COLUMNS)
    order = {p: i for i, p in enumerate(("params.", "metrics.", "history.", "tags."))}
    rest.sort(key=lambda c: (order.get(c.split(".", 1)[0] + ".", 9), c))
    df = df[list(RUNS_FILE_COLUMNS) + rest]
    if len(df):
        df = df.sort_values(["experiment_name", "start_time", "run_id"], kind="stable")
    return df.reset_index(drop=True)


def export_runs(uri: str, experiments: list[str], out: str | Path) -> Path:
    """Write :func:`runs_frame` to ``out`` (CSV; floats round-trip exactly). Returns the path.

    The file is written beside ``out`` and moved over it only when complete, so an export that fails or is cut
    off (a session ending mid-write, a periodic export beside the final one) leaves the previous file whole."""
    import os
    import tempfile

    out = Path(out)
    df = runs_frame(uri, list(experiments))
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "w", newline="") as f:
            df.to_csv(f, index=False)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out


def main(argv: list[str]) -> int:
    import argparse
    import sys

    from rawslam_exp.report.build import DEFAULT_URI

    p = argparse.ArgumentParser(prog="python -m rawslam_exp.report export",
                                description="Write the seed runs and `diagnose basin` records of experiments as "
                                            "one CSV in MLflow's search_runs layout (rebuild tables with --runs).")
    p.add_argument("--experiment", action="append", required=True, help="experiment name (repeat for several)")
    p.add_argument("--out", required=True, help="the CSV to write")
    p.add_argument("--tracking-uri", default=DEFAULT_URI, help=f"MLflow tracking URI (default {DEFAULT_URI})")
    args = p.parse_args(argv)
    try:
        path = export_runs(args.tracking_uri, args.experiment, args.out)
    except ReportError as exc:
        print(f"report export: {exc}", file=sys.stderr)
        return 2
    n = len(pd.read_csv(path, usecols=["run_id"]))
    print(f"export: {n} runs of {', '.join(args.experiment)} → {path}")
    return 0
