"""Everything MLflow: seed and parent runs in the form of the MLflow record contract (DESIGN.md).

Rules this module keeps:

- Only ``mlflow.MlflowClient(uri)``, never the fluent global state, so two jobs in one process cannot cross.
- Every call goes through bounded retries (``retries`` extra tries, ``retry_wait_s`` apart). HTTP calls run
  with ``MLFLOW_HTTP_REQUEST_MAX_RETRIES=0`` and ``MLFLOW_HTTP_REQUEST_TIMEOUT=5`` unless the user set them
  (mlflow 3.18 reads both at every request; its own default is 7 retries with exponential backoff and a 120 s
  timeout, i.e. minutes before an unreachable server is reported). A server that stays unreachable raises
  ``TrackingUnavailable``; the run directory is then intact and ``python -m rawslam_exp.sync DIR`` logs it.
- On a SQLite store every call holds a file lock beside the database (``<db>.lock``): parallel jobs would
  otherwise race on schema creation and on "database is locked".
- A seed run is FINISHED once its record is complete, for ``rawslam.status`` ok *and* failed; a run left
  RUNNING was interrupted while being logged and does not count.
"""
from __future__ import annotations

import contextlib
import math
import os
import random
import re
import shutil
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from rawslam_exp.records import rundir
from rawslam_exp.records.hashing import code_version as _code_version
from rawslam_exp.records.hashing import params_hash

# --- contract tag names ---------------------------------------------------------------------------------
TAG_ROLE = "rawslam.role"
TAG_STATUS = "rawslam.status"
TAG_REASON = "rawslam.failure_reason"
TAG_HASH = "rawslam.config_hash"
TAG_SWEEP = "rawslam.sweep"
TAG_CODE = "rawslam.code_version"
TAG_SCENE_DIGEST = "rawslam.scene_digest"
TAG_LPIPS_UNAVAILABLE = "rawslam.lpips_unavailable"
TAG_CHOICE_PREFIX = "rawslam.choice."
# Extra tags (not read by the report builders, there for people and for sync):
TAG_FAILED_SEEDS = "rawslam.failed_seeds"  # parent: comma-separated failed seeds
TAG_SUPERSEDED_BY = "rawslam.superseded_by"  # seed: a later record of the same seed replaced this one
TAG_NONFINITE = "rawslam.nonfinite_metrics"  # seed: metrics.json keys dropped as NaN/inf (absent, not faked)
TAG_TRUNCATED = "rawslam.truncated"  # params/tags shortened to MLflow's length limits
TAG_SOURCE = "rawslam.source"  # "outside" for log_outside_run
TAG_PARENT = "mlflow.parentRunId"

ROLE_SEED = "seed"
ROLE_CONFIG = "config"
STEP_PREFIX = "frame/"
SYSTEM_PREFIX = "system/"

# MLflow's request limits (mlflow.utils.validation), kept here so a long value never loses a record.
_MAX_PARAMS_TAGS_PER_BATCH = 100
_MAX_METRICS_PER_BATCH = 1000
_MAX_PARAM_LEN = 6000
_MAX_TAG_LEN = 8000

# Error codes that retrying cannot fix (anything else from MLflow counts as transient).
_NON_TRANSIENT = {"RESOURCE_DOES_NOT_EXIST", "RESOURCE_ALREADY_EXISTS", "INVALID_PARAMETER_VALUE",
                  "INVALID_STATE", "BAD_REQUEST", "PERMISSION_DENIED", "UNAUTHENTICATED",
                  "ENDPOINT_NOT_FOUND", "NOT_FOUND", "ALREADY_EXISTS", "FEATURE_DISABLED"}

_HTTP_ENV_DEFAULTS = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "0", "MLFLOW_HTTP_REQUEST_TIMEOUT": "5"}


class RecordError(RuntimeError):
    """A run directory could not be recorded in MLflow (the directory itself is untouched)."""


class TrackingUnavailable(RecordError):
    """The tracking store stayed unreachable through every retry."""

    def __init__(self, message: str, *, uri: str, run_dir: str | Path | None = None):
        super().__init__(message)
        self.uri = uri
        self.run_dir = Path(run_dir) if run_dir is not None else None


class SeedDirIncomplete(RecordError):
    """The seed dir still says ``running``: the seed is live or was interrupted (resume reruns it)."""


def sync_hint(run_dir: str | Path | None) -> str:
    target = str(run_dir) if run_dir is not None else "<run dir>"
    return f"log it later with `python -m rawslam_exp.sync {target}`"


# --- URIs and the retrying client ----------------------------------------------------------------------

def normalize_uri(uri: str) -> str:
    """Make a relative ``sqlite:///file.db`` absolute (against the cwd), so status.json stays valid for a
    sync run from elsewhere; other URIs unchanged."""
    uri = str(uri)
    if uri.startswith("sqlite:///"):
        path = uri[len("sqlite:///"):]
        if path and path != ":memory:" and not path.startswith("/"):
            return "sqlite:///" + str(Path(path).resolve())
    return uri


def _sqlite_path(uri: str) -> Path | None:
    if uri.startswith("sqlite:///"):
        path = uri[len("sqlite:///"):]
        if path and path != ":memory:":
            return Path(path)
    return None


_LOCKS: dict[str, Any] = {}
_LOCKS_GUARD = threading.Lock()


def _store_lock(uri: str):
    """One reentrant file lock per SQLite database (shared within the process: two lock objects on one file
    in one process would deadlock each other)."""
    db = _sqlite_path(uri)
    if db is None:
        return contextlib.nullcontext()
    from filelock import FileLock

    key = str(db)
    with _LOCKS_GUARD:
        lock = _LOCKS.get(key)
        if lock is None:
            lock = _LOCKS[key] = FileLock(key + ".lock", timeout=120)
    return lock


@contextlib.contextmanager
def _http_env():
    """MLflow's HTTP client retries and timeouts, bounded for the duration of one call (user values win)."""
    added = [k for k in _HTTP_ENV_DEFAULTS if k not in os.environ]
    for key in added:
        os.environ[key] = _HTTP_ENV_DEFAULTS[key]
    try:
        yield
    finally:
        for key in added:
            os.environ.pop(key, None)


def _is_transient(exc: BaseException) -> bool:
    from mlflow.exceptions import MlflowException

    if isinstance(exc, MlflowException):
        return exc.error_code not in _NON_TRANSIENT
    if isinstance(exc, (OSError, TimeoutError)):
        return True
    try:
        import requests
        import sqlalchemy.exc

        return isinstance(exc, (requests.RequestException, sqlalchemy.exc.OperationalError,
                                sqlalchemy.exc.DBAPIError))
    except ImportError:  # pragma: no cover
        return False


def _short_error(exc: BaseException | None) -> str:
    """The gist of a client error: MLflow wraps urllib3's whole retry story into one long line."""
    text = " ".join(str(exc).split())
    for marker in ("Connection refused", "Name or service not known", "timed out", "Temporary failure",
                   "database is locked", "unable to open database file"):
        if marker in text:
            return f"{type(exc).__name__}: {marker}"
    return f"{type(exc).__name__}: {text[:200]}"


def error_code(exc: BaseException) -> str | None:
    return getattr(exc, "error_code", None)


class Tracker:
    """An ``MlflowClient`` for one URI whose every call is retried a bounded number of times."""

    def __init__(self, uri: str, *, retries: int = 3, retry_wait_s: float = 1.0,
                 run_dir: str | Path | None = None):
        self.uri = normalize_uri(uri)
        self.retries = max(0, int(retries))
        self.retry_wait_s = max(0.0, float(retry_wait_s))
        self.run_dir = run_dir
        self._client = None

    def _make_client(self):
        import mlflow

        return mlflow.MlflowClient(tracking_uri=self.uri)

    def call(self, method: str, *args, **kwargs):
        """``client.<method>(*args, **kwargs)`` with retries; non-transient MLflow errors raise at once."""
        last: BaseException | None = None
        for attempt in range(self.retries + 1):
            if attempt:
                # Jitter keeps parallel jobs that failed together from retrying in lockstep.
                time.sleep(self.retry_wait_s * (0.75 + 0.5 * random.random()))
            try:
                with _http_env(), _store_lock(self.uri):
                    if self._client is None:
                        self._client = self._make_client()
                    return getattr(self._client, method)(*args, **kwargs)
            except Exception as exc:  # noqa: BLE001 - classified just below
                if not _is_transient(exc):
                    raise
                last = exc
        where = f"; the run directory {self.run_dir} is intact: {sync_hint(self.run_dir)}" if self.run_dir else ""
        raise TrackingUnavailable(
            f"MLflow tracking at {self.uri} unreachable after {self.retries + 1} tries "
            f"{self.retry_wait_s:g} s apart{where} (last error: {_short_error(last)})",
            uri=self.uri, run_dir=self.run_dir) from last

    def locked(self):
        """Hold the store lock across several calls (search-then-create must not interleave)."""
        return _store_lock(self.uri)


def _tracker(uri: str, retries: int, retry_wait_s: float, run_dir=None) -> Tracker:
    return uri if isinstance(uri, Tracker) else Tracker(uri, retries=retries, retry_wait_s=retry_wait_s,
                                                         run_dir=run_dir)


def _q(value: Any) -> str:
    """A value quoted for an MLflow search filter."""
    return "'" + str(value).replace("\\", "\\\\").replace("'", "\\'") + "'"


# --- experiments ---------------------------------------------------------------------------------------

def _default_artifact_location(uri: str, name: str) -> str | None:
    """For a SQLite store: ``<db dir>/mlartifacts/<name>``, so the database and its artifacts stay together
    whatever the cwd (MLflow's default is ``./mlruns`` of whichever process created the experiment)."""
    db = _sqlite_path(uri)
    if db is None:
        return None
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "experiment"
    return str(db.resolve().parent / "mlartifacts" / safe)


def get_or_create_experiment(uri: str | Tracker, name: str, *, artifact_location: str | None = None,
                             retries: int = 3, retry_wait_s: float = 1.0) -> str:
    """The id of experiment ``name``, created if missing. A concurrent creator is tolerated: "already
    exists" (unique-constraint race) re-reads the winner's id."""
    tr = _tracker(uri, retries, retry_wait_s)
    with tr.locked():
        found = tr.call("get_experiment_by_name", name)
        if found is not None:
            if found.lifecycle_stage == "deleted":
                raise RecordError(f"{tr.uri}: experiment {name!r} is deleted; restore it "
                                  f"(`mlflow experiments restore --experiment-id {found.experiment_id}`) "
                                  f"or choose another mlflow.experiment")
            return found.experiment_id
        location = artifact_location or _default_artifact_location(tr.uri, name)
        try:
            return tr.call("create_experiment", name, artifact_location=location)
        except Exception as exc:  # noqa: BLE001
            text = str(exc)
            if error_code(exc) != "RESOURCE_ALREADY_EXISTS" and "IntegrityError" not in text \
                    and "already exists" not in text.lower():
                raise
            found = tr.call("get_experiment_by_name", name)
            if found is None:
                raise
            return found.experiment_id


def _find_experiment(tr: Tracker, name: str) -> str | None:
    found = tr.call("get_experiment_by_name", name)
    return found.experiment_id if found is not None and found.lifecycle_stage != "deleted" else None


def _search_all(tr: Tracker, experiment_ids: list[str], filter_string: str,
                order_by: list[str] | None = None) -> list:
    runs, token = [], None
    while True:
        page = tr.call("search_runs", experiment_ids, filter_string, max_results=1000,
                       order_by=order_by, page_token=token)
        runs.extend(page)
        token = page.token
        if not token:
            return runs


# --- seed runs -----------------------------------------------------------------------------------------

def _ms(iso: str | None) -> int | None:
    if not iso:
        return None
    try:
        return int(datetime.fromisoformat(str(iso)).timestamp() * 1000)
    except ValueError:
        return None


def _clip(value: Any, limit: int) -> tuple[str, bool]:
    text = "" if value is None else str(value)
    if len(text) <= limit:
        return text, False
    return text[: limit - 20] + " …[truncated]", True


def _chunks(items: list, size: int) -> Iterable[list]:
    for i in range(0, len(items), size):
        yield items[i:i + size]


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
    """FINISHED for a complete verdict (ok, or failed by the rule); KILLED for a seed process that died."""
    if status.get("status") == "failed" and KILLED_REASON.match(str(status.get("reason") or "")):
        return "KILLED"
    return "FINISHED"


def _complete(run) -> bool:
    """A record whose logging ran to the end (terminal status) and that no later record replaced."""
    return run.info.status != "RUNNING" and TAG_SUPERSEDED_BY not in run.data.tags


def log_seed_dir(seed_dir: str | Path, *, uri: str | None = None, experiment: str | None = None,
                 parent_run_id: str | None = None, mlflow_status: str | None = None, retries: int = 3,
                 retry_wait_s: float = 1.0) -> str:
    """Log one seed dir as a seed run (idempotent) and return its run id.

    Already logged (status.json's ``mlflow_run_id`` is in this store and terminal): nothing is sent. A run left RUNNING by an interrupted earlier attempt is marked KILLED and tagged
    ``rawslam.superseded_by``; a new run is logged. ``uri`` / ``experiment`` default to status.json's.
    ``mlflow_status`` (the status the finished record gets): FINISHED for ok and failed-by-the-rule seeds,
    KILLED for a seed process that died (resume reruns it); default ``infer_mlflow_status``.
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
            metrics[key] = float(value)
        else:  # absent rather than a NaN placeholder (contract); the tag says which
            nonfinite.append(key)
    if nonfinite:
        tags[TAG_NONFINITE] = ",".join(sorted(nonfinite))
    truncated = []
    for key in list(params):
        params[key], cut = _clip(params[key], _MAX_PARAM_LEN)
        truncated += [f"params.{key}"] if cut else []
    for key in list(tags):
        tags[key], cut = _clip(tags[key], _MAX_TAG_LEN)
        truncated += [f"tags.{key}"] if cut else []
    if truncated:
        tags[TAG_TRUNCATED] = ",".join(truncated)[:_MAX_TAG_LEN]

    exp_id = get_or_create_experiment(tr, experiment)
    seed = status.get("seed")
    run = tr.call("create_run", exp_id, start_time=_ms(status.get("started")),
                  tags={TAG_ROLE: ROLE_SEED, TAG_HASH: tags.get(TAG_HASH, "")},
                  run_name=f"seed_{seed}" if seed is not None else seed_dir.name)
    run_id = run.info.run_id
    if old is not None:  # an interrupted earlier attempt: keep it, but out of the way
        tr.call("set_tag", old_id, TAG_SUPERSEDED_BY, run_id)
        if old.info.status == "RUNNING":
            tr.call("set_terminated", old_id, "KILLED")
    # Written now, before the data, so an interrupted log is recognised (and superseded) next time, and the
    # status.json artifact carries the id.
    rundir.write_status(seed_dir, mlflow_run_id=run_id, mlflow_uri=tr.uri, experiment=experiment)

    now = int(time.time() * 1000)
    for chunk in _chunks([Param(k, v) for k, v in sorted(params.items())], _MAX_PARAMS_TAGS_PER_BATCH):
        tr.call("log_batch", run_id, params=chunk)
    for chunk in _chunks([RunTag(k, v) for k, v in sorted(tags.items())], _MAX_PARAMS_TAGS_PER_BATCH):
        tr.call("log_batch", run_id, tags=chunk)
    for chunk in _chunks([Metric(k, v, now, 0) for k, v in sorted(metrics.items())], _MAX_METRICS_PER_BATCH):
        tr.call("log_batch", run_id, metrics=chunk)
    for chunk in _chunks(_step_metrics(seed_dir, now), _MAX_METRICS_PER_BATCH):
        tr.call("log_batch", run_id, metrics=chunk)
    tr.call("log_artifacts", run_id, str(seed_dir))
    tr.call("set_terminated", run_id, mlflow_status, end_time=_ms(status.get("finished")))
    return run_id


def find_finished_seed(uri: str, experiment: str, config_hash: str, seed: int, *, retries: int = 3,
                       retry_wait_s: float = 1.0) -> str | None:
    """Resume lookup: the latest FINISHED seed run with this hash and seed (``rawslam.status`` ok or failed
    both count), or None. RUNNING, KILLED and FAILED MLflow runs never count."""
    tr = _tracker(uri, retries, retry_wait_s)
    exp_id = _find_experiment(tr, experiment)
    if exp_id is None:
        return None
    runs = tr.call("search_runs", [exp_id],
                   f"tags.`{TAG_HASH}` = {_q(config_hash)} and tags.`{TAG_ROLE}` = {_q(ROLE_SEED)} "
                   f"and params.seed = {_q(int(seed))} and attributes.status = 'FINISHED'",
                   max_results=50, order_by=["attributes.start_time DESC"])
    runs = [r for r in runs if TAG_SUPERSEDED_BY not in r.data.tags]
    return runs[0].info.run_id if runs else None


# --- parent runs ---------------------------------------------------------------------------------------

#: Seed-only entries a parent does not carry.
_SEED_ONLY_PARAMS = ("seed",)
_SEED_ONLY_TAGS = (TAG_ROLE, TAG_STATUS, TAG_REASON, TAG_LPIPS_UNAVAILABLE, TAG_NONFINITE, TAG_SUPERSEDED_BY,
                   TAG_TRUNCATED, TAG_PARENT, "mlflow.runName")


def parent_params(params: Mapping[str, Any]) -> dict[str, str]:
    """A seed's params as its configuration's parent carries them (all but ``seed``)."""
    return {str(k): str(v) for k, v in params.items() if k not in _SEED_ONLY_PARAMS}


def parent_tags(tags: Mapping[str, Any]) -> dict[str, str]:
    """A seed's tags as its parent carries them (sweep, code version, scene digest, choices …)."""
    return {str(k): str(v) for k, v in tags.items() if k not in _SEED_ONLY_TAGS}


def get_or_create_parent(uri: str, experiment: str, config_hash: str, params: Mapping[str, Any],
                         tags: Mapping[str, Any], *, retries: int = 3, retry_wait_s: float = 1.0) -> str:
    """The configuration's parent run (``rawslam.role = config``), reused when one with this hash exists
    (the oldest, so concurrent callers converge), else created RUNNING; ``update_parent`` finishes it."""
    from mlflow.entities import Param, RunTag

    tr = _tracker(uri, retries, retry_wait_s)
    exp_id = get_or_create_experiment(tr, experiment)
    clean_tags = {k: _clip(v, _MAX_TAG_LEN)[0] for k, v in parent_tags(tags).items()}
    with tr.locked():
        found = tr.call("search_runs", [exp_id],
                        f"tags.`{TAG_HASH}` = {_q(config_hash)} and tags.`{TAG_ROLE}` = {_q(ROLE_CONFIG)}",
                        max_results=10, order_by=["attributes.start_time ASC"])
        if found:
            run_id = found[0].info.run_id
            refresh = [RunTag(k, v) for k, v in clean_tags.items() if k not in (TAG_ROLE, TAG_HASH, TAG_STATUS)]
            for chunk in _chunks(refresh, _MAX_PARAMS_TAGS_PER_BATCH):
                tr.call("log_batch", run_id, tags=chunk)
            return run_id
        name = f"{params.get('method', 'config')}-{params.get('scene', '')}-{config_hash}".replace("--", "-")
        run = tr.call("create_run", exp_id, run_name=name,
                      tags={TAG_ROLE: ROLE_CONFIG, TAG_HASH: str(config_hash)})
    run_id = run.info.run_id
    plist = [Param(k, _clip(v, _MAX_PARAM_LEN)[0]) for k, v in sorted(parent_params(params).items())]
    plist = [p for p in plist if p.key != "config_hash"] + [Param("config_hash", str(config_hash))]
    for chunk in _chunks(plist, _MAX_PARAMS_TAGS_PER_BATCH):
        tr.call("log_batch", run_id, params=chunk)
    tag_list = [RunTag(k, v) for k, v in sorted(clean_tags.items()) if k not in (TAG_ROLE, TAG_HASH)]
    for chunk in _chunks(tag_list, _MAX_PARAMS_TAGS_PER_BATCH):
        tr.call("log_batch", run_id, tags=chunk)
    return run_id


def _is_summary_metric(key: str) -> bool:
    return not key.startswith((STEP_PREFIX, SYSTEM_PREFIX))


def update_parent(uri: str, parent_run_id: str, *, retries: int = 3, retry_wait_s: float = 1.0) -> dict:
    """Recompute a parent from its complete seed children and return the summary.

    Complete: terminal (FINISHED, or KILLED for a seed process that died) and not superseded. One record
    per seed, the latest (older duplicates, e.g. from ``resume=false`` reruns or the rerun of a killed
    seed, are tagged ``rawslam.superseded_by``); a KILLED seed counts as failed. Means over the surviving (``rawslam.status = ok``) seeds of every numeric
    summary metric, ``n_seeds``, ``n_failed``, ``n_ok``; parent ``rawslam.status`` is ``failed`` only when
    every seed failed. The parent is set FINISHED. (MLflow cannot delete a metric: a mean that no longer
    has a surviving seed keeps its earlier value; ``n_ok`` tells.)
    """
    from mlflow.entities import Metric, RunTag

    tr = _tracker(uri, retries, retry_wait_s)
    parent = tr.call("get_run", parent_run_id)
    children = _search_all(tr, [parent.info.experiment_id],
                           f"tags.`{TAG_PARENT}` = {_q(parent_run_id)} and tags.`{TAG_ROLE}` = {_q(ROLE_SEED)} "
                           f"and attributes.status != 'RUNNING'", order_by=["attributes.start_time DESC"])
    children = [r for r in children if _complete(r)]  # interrupted attempts and replaced records drop out
    latest: dict[str, Any] = {}
    for run in children:  # newest first
        seed = run.data.params.get("seed", run.info.run_id)
        if seed not in latest:
            latest[seed] = run
        elif run.data.tags.get(TAG_SUPERSEDED_BY) != latest[seed].info.run_id:
            tr.call("set_tag", run.info.run_id, TAG_SUPERSEDED_BY, latest[seed].info.run_id)

    def seed_key(s):
        return (0, int(s)) if str(s).lstrip("-").isdigit() else (1, str(s))

    ok = {s: r for s, r in latest.items() if r.data.tags.get(TAG_STATUS) == "ok"}
    failed = {s: r for s, r in latest.items() if s not in ok}
    sums: dict[str, list[float]] = {}
    for run in ok.values():
        for key, value in run.data.metrics.items():
            if _is_summary_metric(key) and value is not None and math.isfinite(value):
                sums.setdefault(key, []).append(float(value))
    means = {k: sum(v) / len(v) for k, v in sums.items()}
    summary = {"parent_run_id": parent_run_id, "n_seeds": len(latest), "n_failed": len(failed),
               "n_ok": len(ok), "metrics": means,
               "seeds": {s: latest[s].info.run_id for s in sorted(latest, key=seed_key)},
               "failed_seeds": sorted(failed, key=seed_key), "status": None}
    if not latest:
        return summary
    summary["status"] = "failed" if not ok else "ok"

    now = int(time.time() * 1000)
    metrics = [Metric(k, v, now, 0) for k, v in sorted(means.items())]
    metrics += [Metric(k, float(summary[k]), now, 0) for k in ("n_seeds", "n_failed", "n_ok")]
    for chunk in _chunks(metrics, _MAX_METRICS_PER_BATCH):
        tr.call("log_batch", parent_run_id, metrics=chunk)
    tags = {TAG_STATUS: summary["status"], TAG_FAILED_SEEDS: ",".join(map(str, summary["failed_seeds"]))}
    if not ok:
        reasons = "; ".join(f"seed {s}: {failed[s].data.tags.get(TAG_REASON, 'unknown')}"
                            for s in summary["failed_seeds"])
        tags[TAG_REASON] = _clip(f"all {len(failed)} seeds failed: {reasons}", _MAX_TAG_LEN)[0]
    elif TAG_REASON in parent.data.tags:  # an earlier update saw every seed fail; no longer true
        tr.call("delete_tag", parent_run_id, TAG_REASON)
    lpips = {r.data.tags.get(TAG_LPIPS_UNAVAILABLE) for r in ok.values()}
    if len(lpips) == 1 and None not in lpips:
        tags[TAG_LPIPS_UNAVAILABLE] = lpips.pop()
    tr.call("log_batch", parent_run_id, tags=[RunTag(k, v) for k, v in tags.items()])
    tr.call("set_terminated", parent_run_id, "FINISHED")
    return summary


# --- outside trajectories (`python -m rawslam_exp.eval log`) ------------------------------------------

#: Params an outside run must be given (the rest of CONTRACT_PARAMS is filled in).
OUTSIDE_REQUIRED = ("dataset", "bitdepth", "loss", "param", "weighting", "ssim_term")


def log_outside_run(est_path: str | Path, *, uri: str, experiment: str, scene: str, backbone: str,
                    params: Mapping[str, Any], gt_path: str | Path | None = None,
                    metrics: Mapping[str, float] | None = None, seed: int = 0, status: str = "ok",
                    reason: str | None = None, sweep: str = "adhoc", scene_digest: str = "unknown",
                    code_version: str | None = None, tags: Mapping[str, Any] | None = None,
                    extra_files: Iterable[str | Path] = (), run_dir: str | Path | None = None,
                    out_root: str | Path = "outputs/outside", parent: bool = True,
                    retries: int = 3, retry_wait_s: float = 1.0) -> str:
    """Record an outside trajectory (files + a ready metrics dict) as a seed run in the contract's form.

    ``params`` must hold ``OUTSIDE_REQUIRED`` (``method`` defaults to ``custom``); ``backbone``, ``scene`` and
    ``seed`` come from the arguments. The seed dir is written first (``run_dir``, default
    ``<out_root>/<backbone>-<scene>-<hash>/seed_<s>``), so a server that is down loses nothing:
    ``TrackingUnavailable`` names the dir to sync. ``est_path`` / ``gt_path`` are copied as
    ``traj_est.txt`` / ``traj_gt.txt`` (pass TUM files; the eval CLI converts other formats). With
    ``parent``, the configuration's parent run is created or reused and its means recomputed.
    """
    est_path = Path(est_path)
    if not est_path.is_file():
        raise FileNotFoundError(f"{est_path}: estimated trajectory not found")
    if gt_path is not None and not Path(gt_path).is_file():
        raise FileNotFoundError(f"{gt_path}: ground-truth trajectory not found")
    missing = [k for k in OUTSIDE_REQUIRED if k not in params]
    if missing:
        raise ValueError(f"log_outside_run: params {missing} missing; the report builders select runs by "
                         f"{list(OUTSIDE_REQUIRED)} (e.g. dataset=tum bitdepth=8 loss=l1 param=linear "
                         f"weighting=none ssim_term=false)")
    if status not in ("ok", "failed"):
        raise ValueError(f"log_outside_run: status: expected 'ok' or 'failed', got {status!r}")
    plain = {k: str(v).lower() if isinstance(v, bool) else str(v) for k, v in params.items()}
    plain.update(backbone=str(backbone), scene=str(scene))
    plain.setdefault("method", "custom")
    version = code_version if code_version is not None else _code_version()
    chash = params_hash(plain, scene_digest=scene_digest, code_version=version)
    plain.update(seed=str(int(seed)), config_hash=chash)

    uri = normalize_uri(uri)
    if run_dir is None:
        run_dir = Path(out_root) / f"{backbone}-{scene}-{chash}" / f"seed_{int(seed)}"
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(est_path, run_dir / "traj_est.txt")
    if gt_path is not None:
        shutil.copyfile(gt_path, run_dir / "traj_gt.txt")
    for extra in extra_files:
        extra = Path(extra)
        shutil.copyfile(extra, run_dir / extra.name)
    all_tags = {**{str(k): str(v) for k, v in (tags or {}).items()},
                TAG_ROLE: ROLE_SEED, TAG_STATUS: status, TAG_HASH: chash, TAG_SWEEP: sweep,
                TAG_CODE: version, TAG_SCENE_DIGEST: scene_digest, TAG_SOURCE: "outside",
                "rawslam.est_file": str(est_path.resolve())}
    rundir.write_json(run_dir, rundir.PARAMS_FILE, plain)
    rundir.write_json(run_dir, rundir.TAGS_FILE, all_tags)
    rundir.write_json(run_dir, rundir.METRICS_FILE, {k: float(v) for k, v in (metrics or {}).items()})
    now = rundir.utc_now()
    rundir.write_status(run_dir, status=status, reason=reason if status == "failed" else None,
                        seed=int(seed), config_hash=chash, mlflow_run_id=None, mlflow_uri=uri,
                        experiment=experiment, parent_key=chash, started=now, finished=now)
    parent_id = None
    if parent:
        tr = Tracker(uri, retries=retries, retry_wait_s=retry_wait_s, run_dir=run_dir)
        parent_id = get_or_create_parent(tr, experiment, chash, plain, all_tags)
    run_id = log_seed_dir(run_dir, uri=uri, experiment=experiment, parent_run_id=parent_id,
                          retries=retries, retry_wait_s=retry_wait_s)
    if parent_id:
        update_parent(uri, parent_id, retries=retries, retry_wait_s=retry_wait_s)
    return run_id


# --- whole job dirs (sync, and an orchestrator that logs at the end) -----------------------------------

def _skip_note(uri: str) -> str:
    return f"MLflow tracking at {uri} unreachable (not retried again in this pass)"


def log_job_seeds(seed_dirs: Iterable[str | Path], *, uri: str | None = None, experiment: str | None = None,
                  retries: int = 3, retry_wait_s: float = 1.0,
                  report: Callable[[Path, str, str], None] | None = None) -> dict[Path, str]:
    """Log seed dirs of one configuration under their parent, then update the parent.

    ``report(seed_dir, outcome, detail)`` is called per dir with outcome ``logged`` / ``already logged`` /
    ``skipped`` / ``failed``. Returns ``{seed_dir: outcome}``. Never raises for one bad dir.
    """
    outcomes: dict[Path, str] = {}
    groups: dict[tuple, list[tuple[Path, dict]]] = {}
    note = report or (lambda *_: None)
    for d in map(Path, seed_dirs):
        try:
            st = rundir.read_status(d)
        except (OSError, ValueError) as exc:
            outcomes[d] = "failed"
            note(d, "failed", str(exc))
            continue
        if st["status"] == "running":
            outcomes[d] = "skipped"
            note(d, "skipped", "status running (live or interrupted; a resumed sweep reruns it)")
            continue
        d_uri, d_exp = uri or st.get("mlflow_uri"), experiment or st.get("experiment")
        if not d_uri or not d_exp:
            outcomes[d] = "failed"
            note(d, "failed", "no mlflow_uri/experiment in status.json; pass --uri/--experiment")
            continue
        key = (normalize_uri(d_uri), d_exp, st.get("parent_key") or st.get("config_hash"))
        groups.setdefault(key, []).append((d, st))

    unreachable: dict[str, str] = {}  # one wait per dead URI, not one per job
    for (g_uri, g_exp, g_hash), members in groups.items():
        if g_uri in unreachable:
            for d, _ in members:
                outcomes[d] = "failed"
                note(d, "failed", f"{unreachable[g_uri]}; {sync_hint(d)}")
            continue
        tr = Tracker(g_uri, retries=retries, retry_wait_s=retry_wait_s)
        parent_id = None
        try:
            if g_hash:
                first = members[0][0]
                params = seed_params(members[0][1], rundir.read_json(first, rundir.PARAMS_FILE, default={}))
                tags = rundir.read_json(first, rundir.TAGS_FILE, default={})
                parent_id = get_or_create_parent(tr, g_exp, g_hash, params, tags)
        except RecordError as exc:
            if isinstance(exc, TrackingUnavailable):
                unreachable[g_uri] = _skip_note(g_uri)
            for d, _ in members:
                outcomes[d] = "failed"
                note(d, "failed", f"parent run: {exc}; {sync_hint(d)}")
            continue
        any_logged = False
        for d, st in members:
            if g_uri in unreachable:
                outcomes[d] = "failed"
                note(d, "failed", f"{unreachable[g_uri]}; {sync_hint(d)}")
                continue
            before = st.get("mlflow_run_id")
            try:
                run_id = log_seed_dir(d, uri=g_uri, experiment=g_exp, parent_run_id=parent_id,
                                      retries=retries, retry_wait_s=retry_wait_s)
            except RecordError as exc:
                outcomes[d] = "failed"
                note(d, "failed", str(exc))
                if isinstance(exc, TrackingUnavailable):
                    unreachable[g_uri] = _skip_note(g_uri)
                continue
            any_logged = True
            outcome = "already logged" if run_id == before else "logged"
            outcomes[d] = outcome
            note(d, outcome, f"run {run_id} at {g_uri} ({g_exp})")
        if parent_id and any_logged:
            try:
                update_parent(tr, parent_id)
            except RecordError as exc:
                for d, _ in members:
                    note(d, "failed", f"parent {parent_id} not updated: {exc}")
                    outcomes[d] = "failed"
    return outcomes
