"""Seed runs: one seed dir logged as one MLflow seed run (idempotent), and the resume lookup.

A seed run is complete once logged to the end: FINISHED for ``rawslam.status`` ok, FAILED for failed (its
reason in the run description), KILLED for a seed process that died (rerun on resume); a run left RUNNING was
interrupted while being logged and does not count.
"""
from __future__ import annotations

import math
import re
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Mapping

from rawslam_exp.records import rundir
from rawslam_exp.records.mlflow_client import (RecordError, SeedDirIncomplete, Tracker, chunks, clip_text,
                                               error_code, find_experiment, get_or_create_experiment, quote,
                                               sync_hint, tracker_for)
from rawslam_exp.records.tags import (TAG_ROLE, TAG_STATUS, TAG_REASON, TAG_HASH, TAG_SUPERSEDED_BY, TAG_NONFINITE,
                                      TAG_TRUNCATED, TAG_PARENT, TAG_DESCRIPTION, ROLE_SEED, STEP_PREFIX, SYSTEM_PREFIX,
                                      MAX_PARAMS_TAGS_PER_BATCH, MAX_METRICS_PER_BATCH, MAX_PARAM_LEN, MAX_TAG_LEN,
                                      TAG_REUSED_IN, TAG_SWEEP_ID)


#: decimals a summary metric is logged with, by name (what its measurement can resolve): 1e-4 cm of ATE or
#: depth error, 1e-3 dB of PSNR, 1e-5 of SSIM/LPIPS, 1e-3 fps or s. Others keep 6 significant digits.
_DECIMALS = (("_cm", 4), ("_cm_std", 4), ("psnr", 3), ("ssim", 5), ("lpips", 5), ("fps", 3), ("_s", 3))


def natural_precision(key: str, value: float) -> float:
    """``value`` rounded for display in the MLflow UI (no 16-digit ATE); the run dir's metrics.json keeps
    every digit."""
    value = float(value)
    if not math.isfinite(value) or value == 0.0:
        return value
    base = key[:-4] if key.endswith("_std") else key
    for marker, decimals in _DECIMALS:
        if base.endswith(marker) or base.startswith(marker):
            return round(value, decimals)
    return float(f"{value:.6g}")


def _ms(iso: str | None) -> int | None:
    if not iso:
        return None
    try:
        return int(datetime.fromisoformat(str(iso)).timestamp() * 1000)
    except ValueError:
        return None


def seed_tags(status: Mapping[str, Any], tags: Mapping[str, Any]) -> dict[str, str]:
    """tags.json completed from status.json (status.json is the authority on status and reason)."""
    out = {str(k): "" if v is None else str(v) for k, v in tags.items()}
    out[TAG_ROLE] = ROLE_SEED
    out[TAG_STATUS] = str(status["status"])
    if status["status"] == "failed":
        out[TAG_REASON] = str(status.get("reason") or out.get(TAG_REASON) or "unknown")
    else:
        out.pop(TAG_REASON, None)
    if status.get("config_hash"):
        out[TAG_HASH] = str(status["config_hash"])
    return out


def seed_params(status: Mapping[str, Any], params: Mapping[str, Any]) -> dict[str, str]:
    out = {str(k): str(v).lower() if isinstance(v, bool) else str(v) for k, v in params.items()}
    if status.get("seed") is not None:
        out.setdefault("seed", str(status["seed"]))
    if status.get("config_hash"):
        out.setdefault("config_hash", str(status["config_hash"]))
    return out


def _step_metrics(run_dir: Path, now_ms: int):
    from mlflow.entities import Metric

    columns, rows = rundir.read_frames(run_dir)
    metrics = []
    for index, row in enumerate(rows):
        frame = rundir.to_float(row.get("frame"))
        step = int(frame) if frame is not None and math.isfinite(frame) else index
        for col in columns:
            if col == "frame":
                continue
            value = rundir.to_float(row.get(col))
            if value is not None:  # NaN stays: a per-frame NaN is what the log recorded
                metrics.append(Metric(STEP_PREFIX + col, value, now_ms, step))
    columns, rows = rundir.read_frames(run_dir, rundir.SYSTEM_METRICS_FILE)
    for index, row in enumerate(rows):
        stamp = rundir.to_float(row.get("timestamp"))
        ts = int(stamp * 1000) if stamp is not None else now_ms
        for col in columns:
            if col in ("timestamp", "step"):
                continue
            value = rundir.to_float(row.get(col))
            if value is not None:
                metrics.append(Metric(SYSTEM_PREFIX + col, value, ts, index))
    return metrics


def _existing_record(tr: Tracker, run_id: str):
    """The run ``run_id`` in this store, or None if it is not there."""
    try:
        return tr.call("get_run", run_id)
    except Exception as exc:  # noqa: BLE001
        if error_code(exc) in ("RESOURCE_DOES_NOT_EXIST", "NOT_FOUND", "INVALID_PARAMETER_VALUE"):
            return None
        raise


#: Reasons (the orchestrator's wording) of a seed process that died without writing its verdict: such a
#: record is logged with MLflow status KILLED, so resume reruns it (issue 5: "killed … are rerun").
KILLED_REASON = re.compile(r"^(killed by signal|seed process (exited|did not finish))")
_MLFLOW_STATUSES = ("FINISHED", "KILLED", "FAILED")


def infer_mlflow_status(status: Mapping[str, Any]) -> str:
    """FINISHED for an ok verdict; FAILED for a failed one (a crash, an early stop, failure by the rule): a
    complete record all the same; KILLED for a seed process that died (resume reruns it)."""
    if status.get("status") == "failed":
        return "KILLED" if KILLED_REASON.match(str(status.get("reason") or "")) else "FAILED"
    return "FINISHED"


def run_label(params: Mapping[str, Any]) -> str:
    """``<method label> · <scene>``: the name of a configuration's parent run (seed runs add `` · seed <s>``)."""
    return " · ".join(str(params[k]) for k in ("method", "scene") if params.get(k)) or "config"


def run_description(status: Mapping[str, Any]) -> str | None:
    """The run's description in the MLflow UI: why it failed (None for an ok run)."""
    if status.get("status") != "failed":
        return None
    return f"failed: {status.get('reason') or 'unknown'}"


def is_complete_record(run) -> bool:
    """A record whose logging ran to the end (terminal status) and that no later record replaced."""
    return run.info.status != "RUNNING" and TAG_SUPERSEDED_BY not in run.data.tags


def log_seed_dir(seed_dir: str | Path, *, uri: str | None = None, experiment: str | None = None,
                 parent_run_id: str | None = None, mlflow_status: str | None = None, retries: int = 3,
                 retry_wait_s: float = 1.0) -> str:
    """Log one seed dir as a seed run (idempotent) and return its run id.

    Already logged (status.json's ``mlflow_run_id`` is in this store and terminal): nothing is sent. A run left
    RUNNING by an interrupted earlier attempt is marked KILLED and tagged
    ``rawslam.superseded_by``; a new run is logged. ``uri`` / ``experiment`` default to status.json's.
    ``mlflow_status`` (the status the finished record gets): FINISHED for ok seeds, FAILED for failed ones
    (crash, early stop, the rule), KILLED for a seed process that died (resume reruns it); default
    ``infer_mlflow_status``. A failed run's reason is its description.
    Raises ``TrackingUnavailable`` when the store stays unreachable, ``SeedDirIncomplete`` for a dir still
    ``running``, ``RecordError`` for anything else MLflow refuses.
    """
    seed_dir = Path(seed_dir)
    status = rundir.read_status(seed_dir)
    if status["status"] == "running":
        raise SeedDirIncomplete(f"{seed_dir / rundir.STATUS_FILE}: status is 'running' (the seed is live or "
                                f"was interrupted; a resumed sweep reruns it); not logged")
    uri = uri or status.get("mlflow_uri")
    experiment = experiment or status.get("experiment")
    if not uri or not experiment:
        raise RecordError(f"{seed_dir / rundir.STATUS_FILE}: no mlflow_uri/experiment recorded; "
                          f"pass --uri and --experiment")
    mlflow_status = mlflow_status or infer_mlflow_status(status)
    if mlflow_status not in _MLFLOW_STATUSES:
        raise ValueError(f"log_seed_dir: mlflow_status: expected one of {_MLFLOW_STATUSES}, got {mlflow_status!r}")
    tr = Tracker(uri, retries=retries, retry_wait_s=retry_wait_s, run_dir=seed_dir)
    try:
        return _log_seed_dir(tr, seed_dir, status, experiment, parent_run_id, mlflow_status)
    except RecordError:
        raise
    except Exception as exc:  # noqa: BLE001 - a non-transient MLflow error; the dir stays for a later sync
        raise RecordError(f"{tr.uri}: logging {seed_dir} failed ({type(exc).__name__}: {exc}); the run "
                          f"directory is intact: {sync_hint(seed_dir)}") from exc


def _log_seed_dir(tr: Tracker, seed_dir: Path, status: dict, experiment: str,
                  parent_run_id: str | None, mlflow_status: str) -> str:
    from mlflow.entities import Metric, Param, RunTag

    old_id = status.get("mlflow_run_id")
    old = _existing_record(tr, old_id) if old_id else None
    # Terminal = this dir's record is complete. (A record superseded by a later rerun is still this dir's
    # complete record: re-logging it would make stale results the newest.)
    if old is not None and old.info.status != "RUNNING":
        if parent_run_id and not old.data.tags.get(TAG_PARENT):  # logged before its parent existed
            tr.call("set_tag", old_id, TAG_PARENT, parent_run_id)
        return old_id

    params = seed_params(status, rundir.read_json(seed_dir, rundir.PARAMS_FILE, default={}))
    tags = seed_tags(status, rundir.read_json(seed_dir, rundir.TAGS_FILE, default={}))
    raw_metrics = rundir.read_json(seed_dir, rundir.METRICS_FILE, default={})
    if parent_run_id:
        tags[TAG_PARENT] = parent_run_id
    metrics, nonfinite = {}, []
    for key, value in raw_metrics.items():
        if rundir.is_finite_number(value):
            metrics[key] = natural_precision(key, value)
        else:  # absent rather than a NaN placeholder (contract); the tag says which
            nonfinite.append(key)
    if nonfinite:
        tags[TAG_NONFINITE] = ",".join(sorted(nonfinite))
    truncated = []
    for key in list(params):
        params[key], cut = clip_text(params[key], MAX_PARAM_LEN)
        truncated += [f"params.{key}"] if cut else []
    for key in list(tags):
        tags[key], cut = clip_text(tags[key], MAX_TAG_LEN)
        truncated += [f"tags.{key}"] if cut else []
    if truncated:
        tags[TAG_TRUNCATED] = ",".join(truncated)[:MAX_TAG_LEN]
    description = run_description(status)
    if description:
        tags[TAG_DESCRIPTION] = clip_text(description, MAX_TAG_LEN)[0]

    exp_id = get_or_create_experiment(tr, experiment)
    seed = status.get("seed")
    name = f"{run_label(params)} · seed {seed}" if seed is not None else f"{run_label(params)} · {seed_dir.name}"
    run = tr.call("create_run", exp_id, start_time=_ms(status.get("started")),
                  tags={TAG_ROLE: ROLE_SEED, TAG_HASH: tags.get(TAG_HASH, "")}, run_name=name)
    run_id = run.info.run_id
    if old is not None:  # an interrupted earlier attempt: keep it, but out of the way
        tr.call("set_tag", old_id, TAG_SUPERSEDED_BY, run_id)
        if old.info.status == "RUNNING":
            tr.call("set_terminated", old_id, "KILLED")
    # Written now, before the data, so an interrupted log is recognised (and superseded) next time, and the
    # status.json artifact carries the id.
    rundir.write_status(seed_dir, mlflow_run_id=run_id, mlflow_uri=tr.uri, experiment=experiment)

    now = int(time.time() * 1000)
    for chunk in chunks([Param(k, v) for k, v in sorted(params.items())], MAX_PARAMS_TAGS_PER_BATCH):
        tr.call("log_batch", run_id, params=chunk)
    for chunk in chunks([RunTag(k, v) for k, v in sorted(tags.items())], MAX_PARAMS_TAGS_PER_BATCH):
        tr.call("log_batch", run_id, tags=chunk)
    for chunk in chunks([Metric(k, v, now, 0) for k, v in sorted(metrics.items())], MAX_METRICS_PER_BATCH):
        tr.call("log_batch", run_id, metrics=chunk)
    for chunk in chunks(_step_metrics(seed_dir, now), MAX_METRICS_PER_BATCH):
        tr.call("log_batch", run_id, metrics=chunk)
    tr.call("log_artifacts", run_id, str(seed_dir))
    tr.call("set_terminated", run_id, mlflow_status, end_time=_ms(status.get("finished")))
    return run_id


def mark_reused(uri: str, run_id: str, sweep_id: str, *, retries: int = 3, retry_wait_s: float = 1.0) -> None:
    """Record that launch ``sweep_id`` resumed over seed run ``run_id`` (tag ``rawslam.reused_in``, a
    comma-separated list), so that launch's sweep table shows the seed: a resumed multirun answers for every
    configuration it covers, not only for the seeds it ran. The run keeps its own ``rawslam.sweep_id``."""
    tr = tracker_for(uri, retries, retry_wait_s)
    tags = tr.call("get_run", run_id).data.tags
    ids = [s for s in tags.get(TAG_REUSED_IN, "").split(",") if s]
    if sweep_id in ids or tags.get(TAG_SWEEP_ID) == sweep_id:
        return
    ids.append(sweep_id)
    while len(",".join(ids)) > MAX_TAG_LEN:  # MLflow's limit: the oldest launches give way, whole ids stay
        ids.pop(0)
    tr.call("set_tag", run_id, TAG_REUSED_IN, ",".join(ids))


def find_finished_seed(uri: str, experiment: str, config_hash: str, seed: int, *, retries: int = 3,
                       retry_wait_s: float = 1.0, with_status: bool = False):
    """Resume lookup: the latest complete record of this hash and seed, or None. Complete: MLflow status
    FINISHED or FAILED with ``rawslam.status`` ok or failed (a failed verdict is a result, so resume does not
    rerun it). RUNNING (interrupted while logging) and KILLED (the process died) never count. With
    ``with_status``: ``(run_id, rawslam.status)``."""
    tr = tracker_for(uri, retries, retry_wait_s)
    exp_id = find_experiment(tr, experiment)
    if exp_id is None:
        return None
    runs = tr.call("search_runs", [exp_id],
                   f"tags.`{TAG_HASH}` = {quote(config_hash)} and tags.`{TAG_ROLE}` = {quote(ROLE_SEED)} "
                   f"and params.seed = {quote(int(seed))} and attributes.status != 'RUNNING'",
                   max_results=50, order_by=["attributes.start_time DESC"])
    runs = [r for r in runs if TAG_SUPERSEDED_BY not in r.data.tags and r.info.status in ("FINISHED", "FAILED")
            and r.data.tags.get(TAG_STATUS) in ("ok", "failed")]
    if not runs:
        return None
    return (runs[0].info.run_id, runs[0].data.tags[TAG_STATUS]) if with_status else runs[0].info.run_id
