"""``python -m rawslam_exp.report import --runs FILE [--tracking-uri URI]``: a ``report export`` CSV back into
an MLflow store, so a study continues on a machine that has only the repository (issue 16: "the next session may
start on a new machine").

Each row becomes one run in the experiment of its ``experiment_name``, with its status, start and end time,
params, tags, and metrics (``history.<key>`` logged step by step, the rest at step 0). What resume looks up
(``rawslam.config_hash``, ``rawslam.role``, ``rawslam.status``, ``params.seed``) comes back unchanged, so a
resumed sweep skips the seeds the file holds. MLflow gives every new run its own id: the row's ``run_id`` and
``artifact_uri`` are kept in the tags ``rawslam.imported_run_id`` / ``rawslam.imported_artifact_uri``, which
:mod:`rawslam_exp.report.export` maps back, so export after import writes the same rows as the file. The
artifacts themselves are not in the file and stay where the first store kept them.

Idempotent: a row whose run id is already in the store (as a run, or as an earlier import) is skipped. MLflow's
own client has no CSV import (``mlflow.search_runs`` only goes the other way), hence this module.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from rawslam_exp.report.load import ReportError, read_runs_file

TAG_IMPORTED_RUN_ID = "rawslam.imported_run_id"
TAG_IMPORTED_ARTIFACT_URI = "rawslam.imported_artifact_uri"
#: MLflow's run statuses; a row with another one is refused (the file is not an export)
RUN_STATUSES = ("RUNNING", "SCHEDULED", "FINISHED", "FAILED", "KILLED")


def _present(value) -> bool:
    return not (value is None or (isinstance(value, float) and math.isnan(value)))


def _known_run_ids(client, exp_id: str) -> set[str]:
    from rawslam_exp.report.load import search_all_runs

    known = set()
    for run in search_all_runs(client, exp_id, ""):
        known.add(run.info.run_id)
        if TAG_IMPORTED_RUN_ID in run.data.tags:
            known.add(run.data.tags[TAG_IMPORTED_RUN_ID])
    return known


def _row_entities(row: pd.Series, stamp: int, path: Path):
    """(params, metrics, tags) of one row as MLflow entities; ``history.<key>`` JSON becomes one metric per step."""
    from mlflow.entities import Metric, Param, RunTag

    params, metrics, tags = [], [], []
    history_keys = set()
    for col, value in row.items():
        if not _present(value) or not col.startswith("history."):
            continue
        key = col[len("history."):]
        try:
            steps = json.loads(value)
            metrics += [Metric(key, float(v), stamp, int(s)) for s, v in steps.items()]
        except (ValueError, TypeError, AttributeError) as exc:
            raise ReportError(f"{path}: run {row['run_id']}: column {col} is not a JSON object "
                              f"{{step: value}} ({exc})") from None
        history_keys.add(key)
    for col, value in row.items():
        if not _present(value):
            continue
        if col.startswith("params."):
            params.append(Param(col[len("params."):], str(value)))
        elif col.startswith("tags."):
            tags.append(RunTag(col[len("tags."):], str(value)))
        elif col.startswith("metrics.") and col[len("metrics."):] not in history_keys:
            metrics.append(Metric(col[len("metrics."):], float(value), stamp, 0))
    return params, metrics, tags


def import_runs(path: str | Path, uri: str) -> dict[str, int]:
    """Log every row of the runs file ``path`` to the store at ``uri`` (created if missing). Returns
    ``{"imported": n, "skipped": m}``; raises ``ReportError`` naming the file for a bad row."""
    from mlflow import MlflowClient

    from rawslam_exp.records.mlflow_client import chunks, get_or_create_experiment, normalize_uri
    from rawslam_exp.records.tags import MAX_METRICS_PER_BATCH, MAX_PARAMS_TAGS_PER_BATCH

    path = Path(path)
    df = read_runs_file(path)
    if "experiment_name" not in df.columns or df["experiment_name"].isna().any():
        raise ReportError(f"{path}: every row needs an experiment_name to import it into")
    bad = sorted(set(df["status"].dropna()) - set(RUN_STATUSES)) + (["(empty)"] if df["status"].isna().any()
                                                                    else [])
    if bad:
        raise ReportError(f"{path}: unknown run status(es) {', '.join(bad)} (MLflow's are {', '.join(RUN_STATUSES)})")
    uri = normalize_uri(uri)
    client = MlflowClient(tracking_uri=uri)
    counts = {"imported": 0, "skipped": 0}
    for name, rows in df.groupby("experiment_name", sort=True):
        exp_id = get_or_create_experiment(uri, str(name))
        known = _known_run_ids(client, exp_id)
        for _, row in rows.iterrows():
            if row["run_id"] in known:
                counts["skipped"] += 1
                continue
            start = int(row["start_time"])
            # pandas writes a column with gaps as floats ("1798042954006.0"); milliseconds are exact in a float
            end = int(float(row["end_time"])) if _present(row.get("end_time")) else None
            params, metrics, tags = _row_entities(row, end or start, path)
            tags = [t for t in tags if t.key not in (TAG_IMPORTED_RUN_ID, TAG_IMPORTED_ARTIFACT_URI)]
            origin = {TAG_IMPORTED_RUN_ID: str(row["run_id"])}
            if _present(row.get("artifact_uri")):
                origin[TAG_IMPORTED_ARTIFACT_URI] = str(row["artifact_uri"])
            run = client.create_run(exp_id, start_time=start, tags=origin)
            rid = run.info.run_id
            for batch in chunks(params, MAX_PARAMS_TAGS_PER_BATCH):
                client.log_batch(rid, params=batch)
            for batch in chunks(tags, MAX_PARAMS_TAGS_PER_BATCH):
                client.log_batch(rid, tags=batch)
            for batch in chunks(metrics, MAX_METRICS_PER_BATCH):
                client.log_batch(rid, metrics=batch)
            if row["status"] != "RUNNING":  # an interrupted record stays RUNNING, as resume and reports expect
                client.set_terminated(rid, str(row["status"]), end_time=end)
            known.add(str(row["run_id"]))
            counts["imported"] += 1
    return counts


def main(argv: list[str]) -> int:
    import argparse
    import sys

    from rawslam_exp.report.build import DEFAULT_URI

    p = argparse.ArgumentParser(prog="python -m rawslam_exp.report import",
                                description="Log the runs of a `report export` CSV into an MLflow store (so a "
                                            "resumed sweep skips them); rows already there are skipped.")
    p.add_argument("--runs", required=True, metavar="FILE", help="the `report export` CSV")
    p.add_argument("--tracking-uri", default=DEFAULT_URI, help=f"MLflow tracking URI (default {DEFAULT_URI})")
    args = p.parse_args(argv)
    try:
        counts = import_runs(args.runs, args.tracking_uri)
    except ReportError as exc:
        print(f"report import: {exc}", file=sys.stderr)
        return 2
    print(f"import: {counts['imported']} runs from {args.runs} → {args.tracking_uri} "
          f"({counts['skipped']} already there)")
    return 0
