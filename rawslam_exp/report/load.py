"""MLflow → pandas: the seed runs of one experiment, in the MLflow record contract's form (DESIGN.md); or the same
runs from a ``report export`` CSV (``runs_file``, :func:`read_runs_file`), so every table rebuilds from a file.

Only ``MlflowClient(tracking_uri)`` with an explicit URI (never the global tracking state). A seed run counts
when ``tags.rawslam.role = 'seed'``, it is not RUNNING (interrupted while being logged; a KILLED seed counts
as failed until its rerun supersedes it) and no later record superseded it. Params come back as strings and are kept so; booleans are compared lower case.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

CONTRACT_PARAMS = ("backbone", "dataset", "scene", "bitdepth", "loss", "param", "weighting", "ssim_term", "seed",
                   "method", "config_hash")
# FINISHED records, and KILLED ones (a seed killed by a signal is recorded failed and KILLED so resume reruns it;
# until then it counts as a failed run). A RUNNING record was interrupted while being logged.
#: params recorded under another name before the composed config moved under ``cfg.`` (older stores read alike)
LEGACY_PARAMS = {"scene.synth": "cfg.scene.synth",
                 "backbone.tracking.use_gt_poses": "cfg.backbone.tracking.use_gt_poses"}
SEED_FILTER = "tags.`rawslam.role` = 'seed' and attributes.status != 'RUNNING'"


class ReportError(RuntimeError):
    """The runs for a table could not be read; the message names the URI, experiment and table."""


def _sqlite_file(uri: str) -> Path | None:
    if uri.startswith("sqlite:///"):
        path = uri[len("sqlite:///"):]
        if path and path != ":memory:":
            return Path(path)
    return None


def client_for(uri: str):
    """An ``MlflowClient`` for ``uri``; a SQLite file must already exist (reading never creates a store)."""
    from mlflow import MlflowClient

    db = _sqlite_file(uri)
    if db is not None and not db.is_file():
        raise ReportError(f"no MLflow store at {uri} ({db.resolve()} does not exist); run a sweep first or "
                          f"pass --tracking-uri")
    return MlflowClient(tracking_uri=uri)


#: where ``debug=smoke`` runs are recorded (conf/debug/smoke.yaml)
DEBUG_EXPERIMENT = "rawslam-debug"


def experiment_id(client, uri: str, experiment: str) -> str:
    exp = client.get_experiment_by_name(experiment)
    if exp is None or exp.lifecycle_stage == "deleted":
        names = [e.name for e in client.search_experiments()]
        hint = ""
        if DEBUG_EXPERIMENT in names and experiment != DEBUG_EXPERIMENT:
            hint = (f"; debug=smoke runs are recorded in {DEBUG_EXPERIMENT!r}: pass "
                    f"--experiment {DEBUG_EXPERIMENT}")
        raise ReportError(f"experiment {experiment!r} not found at {uri} (experiments there: "
                          f"{', '.join(names) or 'none'}){hint}")
    return exp.experiment_id


def runs_frame(runs) -> pd.DataFrame:
    """MLflow runs → a DataFrame in ``mlflow.search_runs`` layout: ``run_id, experiment_id, status, start_time,
    end_time, artifact_uri, metrics.<k>, params.<k>, tags.<k>`` (so a CSV export of that layout reads alike)."""
    records = []
    for run in runs:
        rec = {"run_id": run.info.run_id, "experiment_id": run.info.experiment_id, "status": run.info.status,
               "start_time": run.info.start_time or 0, "end_time": run.info.end_time,
               "artifact_uri": run.info.artifact_uri}
        rec.update({f"metrics.{k}": float(v) for k, v in run.data.metrics.items()})
        rec.update({f"params.{k}": v for k, v in run.data.params.items()})
        rec.update({f"tags.{k}": v for k, v in run.data.tags.items()})
        records.append(rec)
    df = pd.DataFrame.from_records(records)
    for col in ("run_id", "status", "start_time"):
        if col not in df.columns:
            df[col] = pd.Series(dtype=object)
    return df


def search_seed_runs(uri: str, experiment: str, extra_filter: str = "") -> pd.DataFrame:
    """Every seed run of ``experiment`` (one extra filter clause optional) in ``mlflow.search_runs`` layout."""
    client = client_for(uri)
    exp_id = experiment_id(client, uri, experiment)
    filt = "tags.`rawslam.role` = 'seed'" + (f" and {extra_filter}" if extra_filter else "")
    return runs_frame(search_all_runs(client, exp_id, filt))


def search_all_runs(client, exp_id: str, filter_string: str) -> list:
    """Every run of one experiment that matches ``filter_string``, page by page."""
    runs, token = [], None
    while True:
        page = client.search_runs([exp_id], filter_string=filter_string, max_results=1000, page_token=token)
        runs.extend(page)
        token = page.token
        if not token:
            return runs


def _norm(value: str | None) -> str | None:
    if value is None:
        return None
    v = str(value)
    return v.lower() if v.lower() in ("true", "false") else v


def load_seed_runs(uri: str, experiment: str | None, sweep: str | None = None, *,
                   runs_file: str | Path | None = None) -> pd.DataFrame:
    """One row per seed run: ``run_id, status, sweep, failure_reason, artifact_uri, <params>, <metrics>``.

    ``status`` is the ``rawslam.status`` tag (``ok`` | ``failed``). Duplicate records of one (config_hash, seed)
    keep the latest. Empty frame (with the param columns) when the experiment has no seed runs.
    ``runs_file``: read the runs from a ``report export`` CSV (:func:`read_runs_file`) instead of MLflow at
    ``uri``; ``experiment`` None then takes every experiment in the file. Both sources give the same frame.
    """
    if runs_file is not None:
        return _seed_frame(_file_runs(runs_file, experiment, sweep))
    client = client_for(uri)
    exp_id = experiment_id(client, uri, experiment)
    filt = SEED_FILTER
    if sweep:
        filt += f" and tags.`rawslam.sweep` = '{sweep}'"
    runs, token = [], None
    while True:  # page through: search_runs returns at most max_results per call
        page = client.search_runs([exp_id], filter_string=filt, max_results=1000, page_token=token)
        runs.extend(page)
        token = page.token
        if not token:
            break
    return _seed_frame((r.info.run_id, r.info.start_time, r.info.artifact_uri, r.data.tags, r.data.params,
                        r.data.metrics) for r in runs)


def _seed_frame(runs) -> pd.DataFrame:
    """(run_id, start_time, artifact_uri, tags, params, metrics) of seed runs → the frame of ``load_seed_runs``."""
    records = []
    for run_id, start_time, artifact_uri, tags, params, metrics in runs:
        if tags.get("rawslam.superseded_by"):
            continue
        rec = {"run_id": run_id, "start_time": start_time or 0,
               "artifact_uri": artifact_uri, "sweep": tags.get("rawslam.sweep"),
               "status": (tags.get("rawslam.status") or "failed").lower(),
               "failure_reason": tags.get("rawslam.failure_reason")}
        for k, v in params.items():
            rec[k] = _norm(v)
        for k, v in metrics.items():
            if not k.startswith(("frame/", "system/")):
                rec[k] = float(v)
        records.append(rec)
    df = pd.DataFrame.from_records(records)
    df = with_current_names(df)
    for col in ("run_id", "status", "sweep", "start_time", *CONTRACT_PARAMS):
        if col not in df.columns:
            df[col] = pd.Series(dtype=object)
    if len(df):
        key = df["config_hash"].fillna(df["run_id"]).astype(str) + "/" + df["seed"].fillna("").astype(str)
        df = df.assign(_key=key).sort_values("start_time").drop_duplicates("_key", keep="last").drop(columns="_key")
        # short scene names (contract); tolerate "rawslam/bottles" from outside scripts
        df["scene"] = df["scene"].astype(str).str.split("/").str[-1]
    return df.reset_index(drop=True)


# --- runs kept as data: a ``report export`` CSV in MLflow's search_runs layout ---------------------------------
#: Columns every export has besides ``params.*``, ``metrics.*``, ``tags.*`` and ``history.*``.
RUNS_FILE_COLUMNS = ("run_id", "experiment_id", "experiment_name", "status", "start_time", "end_time",
                     "artifact_uri")


def read_runs_file(path: str | Path) -> pd.DataFrame:
    """A ``python -m rawslam_exp.report export`` CSV, with params and tags as strings (exactly as MLflow keeps
    them; an empty cell is an absent key), metrics as floats and ``start_time`` as integer milliseconds.
    Raises ``ReportError`` naming the file for a missing file or a missing column."""
    path = Path(path)
    if not path.is_file():
        raise ReportError(f"{path}: runs file not found (write one with `python -m rawslam_exp.report export`)")
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False, na_values=[""])
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: not a runs CSV ({exc})") from None
    missing = [c for c in ("run_id", "status", "start_time") if c not in df.columns]
    if missing:
        raise ReportError(f"{path}: missing column(s) {', '.join(missing)} (expected MLflow's search_runs layout: "
                          f"{', '.join(RUNS_FILE_COLUMNS)}, params.*, metrics.*, tags.*)")
    for c in df.columns:
        if c.startswith("metrics."):
            df[c] = pd.to_numeric(df[c], errors="raise")
    df["start_time"] = pd.to_numeric(df["start_time"]).fillna(0).astype("int64")
    return df


def _file_runs(path, experiment: str | None = None, sweep: str | None = None, *, role: str = "seed"):
    """The rows of a runs file as (run_id, start_time, artifact_uri, tags, params, metrics), filtered as
    ``SEED_FILTER`` filters MLflow (``role`` seed, not RUNNING) or, with ``role="basin"``, the basin records."""
    df = read_runs_file(path)
    if experiment is not None and "experiment_name" in df.columns:
        df = df[df["experiment_name"] == experiment]
    groups = {p: [c for c in df.columns if c.startswith(p)] for p in ("params.", "metrics.", "tags.", "history.")}
    for _, row in df.iterrows():
        tags = {c[len("tags."):]: row[c] for c in groups["tags."] if isinstance(row[c], str)}
        if role == "seed" and (tags.get("rawslam.role") != "seed" or row["status"] == "RUNNING"):
            continue
        if role == "basin" and tags.get("rawslam.diagnostic") != "basin":
            continue
        if sweep and tags.get("rawslam.sweep") != sweep:
            continue
        params = {c[len("params."):]: row[c] for c in groups["params."] if isinstance(row[c], str)}
        metrics = {c[len("metrics."):]: float(row[c]) for c in groups["metrics."] if pd.notna(row[c])}
        if role == "basin":
            import json

            history = {c[len("history."):]: {int(k): float(v) for k, v in json.loads(row[c]).items()}
                       for c in groups["history."] if isinstance(row[c], str)}
            yield row["run_id"], int(row["start_time"]), tags, params, metrics, history
        else:
            artifact_uri = row.get("artifact_uri")
            yield (row["run_id"], int(row["start_time"]), artifact_uri if isinstance(artifact_uri, str) else None,
                   tags, params, metrics)


def file_basin_runs(path: str | Path, experiment: str | None = None) -> list[tuple]:
    """The ``diagnose basin`` records of a runs file, latest first: (run_id, start_time, tags, params, metrics,
    history) with ``history[metric][step]`` the logged values (``history.<metric>`` columns)."""
    return sorted(_file_runs(path, experiment, role="basin"), key=lambda r: r[1], reverse=True)


def with_current_names(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with the params of ``LEGACY_PARAMS`` also under their current ``cfg.`` names."""
    missing = [(old, new) for old, new in LEGACY_PARAMS.items() if old in df.columns]
    if not missing:
        return df
    df = df.copy()
    for old, new in missing:
        df[new] = df[new].fillna(df[old]) if new in df.columns else df[old]
    return df


def match_runs(df: pd.DataFrame, match: dict[str, str]) -> pd.DataFrame:
    """Runs whose recorded params equal every ``match`` item (a missing param never matches)."""
    df = with_current_names(df)
    mask = pd.Series(True, index=df.index)
    for k, v in match.items():
        if k not in df.columns:
            return df.iloc[0:0]
        mask &= df[k].astype(str).str.lower() == str(v).lower()
    return df[mask]
