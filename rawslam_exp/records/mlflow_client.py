"""The retrying MLflow client, tracking URIs, the SQLite store lock and experiment lookup.

Rules this module keeps (and every record module goes through it):

- Only ``mlflow.MlflowClient(uri)``, never the fluent global state, so two jobs in one process cannot cross.
- Every call goes through bounded retries (``retries`` extra tries, ``retry_wait_s`` apart). HTTP calls run
  with ``MLFLOW_HTTP_REQUEST_MAX_RETRIES=0`` and ``MLFLOW_HTTP_REQUEST_TIMEOUT=5`` unless the user set them
  (mlflow 3.18 reads both at every request; its own default is 7 retries with exponential backoff and a 120 s
  timeout, i.e. minutes before an unreachable server is reported). A server that stays unreachable raises
  ``TrackingUnavailable``; the run directory is then intact and ``python -m rawslam_exp.sync DIR`` logs it.
- On a SQLite store every call holds a file lock beside the database (``<db>.lock``): parallel jobs would
  otherwise race on schema creation and on "database is locked".
"""
from __future__ import annotations

import contextlib
import os
import random
import threading
import time
from pathlib import Path
from typing import Any, Iterable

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


def tracker_for(uri: str, retries: int, retry_wait_s: float, run_dir=None) -> Tracker:
    return uri if isinstance(uri, Tracker) else Tracker(uri, retries=retries, retry_wait_s=retry_wait_s,
                                                         run_dir=run_dir)


def quote(value: Any) -> str:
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
    tr = tracker_for(uri, retries, retry_wait_s)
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


def find_experiment(tr: Tracker, name: str) -> str | None:
    found = tr.call("get_experiment_by_name", name)
    return found.experiment_id if found is not None and found.lifecycle_stage != "deleted" else None


def search_all_runs(tr: Tracker, experiment_ids: list[str], filter_string: str,
                    order_by: list[str] | None = None) -> list:
    runs, token = [], None
    while True:
        page = tr.call("search_runs", experiment_ids, filter_string, max_results=1000,
                       order_by=order_by, page_token=token)
        runs.extend(page)
        token = page.token
        if not token:
            return runs


def clip_text(value: Any, limit: int) -> tuple[str, bool]:
    text = "" if value is None else str(value)
    if len(text) <= limit:
        return text, False
    return text[: limit - 20] + " …[truncated]", True


def chunks(items: list, size: int) -> Iterable[list]:
    for i in range(0, len(items), size):
        yield items[i:i + size]
