"""Read and write the run directory (DESIGN.md, Run directory contract).

``<job dir>/seed_<s>/`` is written before anything goes to MLflow and is what ``python -m rawslam_exp.sync``
logs later, so every write here is atomic (temp file + ``os.replace``): a seed killed mid-write leaves the
previous version of a file, never half of one.

Files: ``status.json``, ``params.json``, ``tags.json``, ``metrics.json``, ``frames.csv``, ``traj_est.txt``,
``traj_gt.txt``, ``keyframes.txt``, ``config.yaml``, optional ``system_metrics.csv``, ``renders/``,
``figures/``, ``traceback.txt``, ``env.txt``. Every file is logged as an artifact.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import tempfile
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Mapping

STATUS_FILE = "status.json"
PARAMS_FILE = "params.json"
TAGS_FILE = "tags.json"
METRICS_FILE = "metrics.json"
FRAMES_FILE = "frames.csv"
SYSTEM_METRICS_FILE = "system_metrics.csv"
#: frames done / total while a seed runs beside others (app draws their bars); removed when the seed ends
PROGRESS_FILE = "progress.json"

STATUS_VALUES = ("running", "ok", "failed")
#: status.json fields and their defaults; ``write_status`` refuses any other key (typos lose records).
STATUS_FIELDS: dict[str, Any] = {
    "status": "running",
    "reason": None,
    "seed": None,
    "config_hash": None,
    "mlflow_run_id": None,
    "mlflow_uri": None,
    "experiment": None,
    "parent_key": None,
    "started": None,
    "finished": None,
}

#: Contract params every seed run carries (besides the backbone's flattened hyperparameters).
CONTRACT_PARAMS = ("backbone", "dataset", "scene", "bitdepth", "loss", "param", "weighting", "ssim_term",
                   "seed", "method", "config_hash")
#: Contract metric names (absent when not computed).
CONTRACT_METRICS = ("ate_rmse_cm", "ate_rmse_kf_cm", "ate_mean_cm", "psnr", "ssim", "lpips", "psnr_mu",
                    "psnr_mu_clean", "depth_l1_cm", "depth_l1_all_cm", "fps", "n_frames", "n_keyframes",
                    "n_gaussians")

_SEED_DIR = re.compile(r"^seed_(-?\d+)$")


def utc_now() -> str:
    """ISO-8601 UTC timestamp, second resolution (the form of ``started`` / ``finished``)."""
    return datetime.now(timezone.utc).replace(microsecond=0).isoformat()


def _atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_text(run_dir: str | Path, name: str, text: str) -> Path:
    """Write ``run_dir/name`` atomically (``traj_est.txt``, ``config.yaml``, ``traceback.txt`` …)."""
    path = Path(run_dir) / name
    _atomic_write_text(path, text)
    return path


def write_json(run_dir: str | Path, name: str, obj: Any) -> Path:
    """Write ``run_dir/name`` as indented, sorted JSON, atomically."""
    return write_text(run_dir, name, json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")


def read_json(run_dir: str | Path, name: str, default: Any = ...) -> Any:
    """Read ``run_dir/name``; ``default`` when the file is missing (without one, missing raises)."""
    path = Path(run_dir) / name
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        if default is ...:
            raise FileNotFoundError(f"{path}: missing (expected a run-directory JSON file)") from None
        return default
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from exc


CLAIM_FILE = "claim.json"


class SeedDirInUse(RuntimeError):
    """A seed directory already belongs to another run (another process, or another configuration)."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def claim_seed_dir(seed_dir: str | Path, *, config_hash: str, pid: int | None = None) -> None:
    """Make ``seed_dir`` this run's before anything is written into it, or raise :class:`SeedDirInUse`.

    Why: two single runs launched in the same second get the same Hydra run dir (``outputs/<date>/<time>``), and
    two processes writing one seed dir mix their files and log one run's results under the other's MLflow run.
    ``claim.json`` (pid, config hash) is created with ``O_EXCL``, so of two racing processes exactly one wins. A
    claim left by a process that is gone and ran the same configuration is taken over (a rerun in a fixed
    ``hydra.run.dir``); a live other process or another configuration is an error naming the directory.
    """
    seed_dir = Path(seed_dir)
    seed_dir.mkdir(parents=True, exist_ok=True)
    path = seed_dir / CLAIM_FILE
    pid = os.getpid() if pid is None else int(pid)
    mine = json.dumps({"pid": pid, "config_hash": config_hash})
    for _ in range(2):
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            try:
                held = json.loads(path.read_text() or "{}")
            except (OSError, json.JSONDecodeError):
                held = {}
            other_pid, other_hash = held.get("pid"), held.get("config_hash")
            if other_pid == pid and other_hash == config_hash:
                return
            if other_hash != config_hash:
                raise SeedDirInUse(
                    f"{seed_dir}: holds a run of another configuration (config_hash {other_hash}, pid {other_pid}); "
                    f"two runs share this run dir — give this one its own hydra.run.dir") from None
            if isinstance(other_pid, int) and _alive(other_pid):
                raise SeedDirInUse(
                    f"{seed_dir}: in use by process {other_pid} (same configuration); two runs share this run "
                    f"dir — give this one its own hydra.run.dir") from None
            path.unlink(missing_ok=True)  # the same configuration's earlier process is gone: take it over
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(mine)
        return
    raise SeedDirInUse(f"{seed_dir}: could not claim {CLAIM_FILE} (another process keeps taking it)")


def write_status(run_dir: str | Path, **fields: Any) -> dict:
    """Update ``status.json`` with ``fields`` (merged into the current file, defaults filled) atomically.

    ``status="running"`` starts a new attempt: ``reason``, ``finished`` and ``mlflow_run_id`` are reset
    unless given.
    Returns the status written. Unknown keys and a status outside running|ok|failed raise ``ValueError``.
    """
    unknown = sorted(set(fields) - set(STATUS_FIELDS))
    if unknown:
        raise ValueError(f"{Path(run_dir) / STATUS_FILE}: unknown status field(s) {unknown}; "
                         f"expected any of {sorted(STATUS_FIELDS)}")
    current = read_json(run_dir, STATUS_FILE, default={})
    if fields.get("status") == "running":
        # A new attempt in the same dir: the previous attempt's verdict and MLflow run no longer describe
        # it (keeping the old run id would make log_seed_dir think the new results are already logged).
        current = {k: v for k, v in current.items() if k not in ("reason", "finished", "mlflow_run_id")}
    status = {**STATUS_FIELDS, **current, **fields}
    if status["status"] not in STATUS_VALUES:
        raise ValueError(f"{Path(run_dir) / STATUS_FILE}: status: expected one of {STATUS_VALUES}, "
                         f"got {status['status']!r}")
    if status["seed"] is not None:
        status["seed"] = int(status["seed"])
    write_json(run_dir, STATUS_FILE, status)
    return status


def read_status(run_dir: str | Path) -> dict:
    """``status.json`` with defaults filled; missing file or a bad ``status`` raises naming the file."""
    path = Path(run_dir) / STATUS_FILE
    data = read_json(run_dir, STATUS_FILE)
    if not isinstance(data, dict) or data.get("status") not in STATUS_VALUES:
        raise ValueError(f"{path}: status: expected one of {STATUS_VALUES}, "
                         f"got {data.get('status') if isinstance(data, dict) else data!r}")
    return {**STATUS_FIELDS, **data}


def seed_dir(job_dir: str | Path, seed: int) -> Path:
    """``<job dir>/seed_<s>`` (created)."""
    path = Path(job_dir) / f"seed_{int(seed)}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def seed_of(path: str | Path) -> int | None:
    """The seed in a ``seed_<s>`` folder name, else None."""
    match = _SEED_DIR.match(Path(path).name)
    return int(match.group(1)) if match else None


def seed_dirs(job_dir: str | Path) -> list[Path]:
    """The ``seed_<s>`` folders of a job dir, in seed order."""
    job_dir = Path(job_dir)
    if not job_dir.is_dir():
        return []
    found = [p for p in job_dir.iterdir() if p.is_dir() and seed_of(p) is not None]
    return sorted(found, key=seed_of)


def find_seed_dirs(root: str | Path) -> list[Path]:
    """Every seed dir at or below ``root`` (a seed dir, a job dir or a multirun dir), sorted by path."""
    root = Path(root)
    if (root / STATUS_FILE).is_file():
        return [root]
    return sorted(p.parent for p in root.rglob(STATUS_FILE) if seed_of(p.parent) is not None)


# --- per-frame log -------------------------------------------------------------------------------------

def write_frames(run_dir: str | Path, rows: Iterable[Mapping[str, Any]], name: str = FRAMES_FILE) -> Path:
    """Write the per-frame log (one dict per frame; columns = union of keys, ``frame`` first)."""
    rows = list(rows)
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    if "frame" in columns:
        columns.remove("frame")
        columns.insert(0, "frame")
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _csv_value(row.get(k)) for k in columns})
    return write_text(run_dir, name, buf.getvalue())


def _csv_value(value: Any) -> Any:
    if value is None:
        return ""
    if hasattr(value, "item"):  # numpy / torch scalars
        value = value.item()
    return value


def read_frames(run_dir: str | Path, name: str = FRAMES_FILE) -> tuple[list[str], list[dict[str, str]]]:
    """Columns and rows (strings) of the per-frame log; empty when the file is missing."""
    path = Path(run_dir) / name
    if not path.is_file():
        return [], []
    with path.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        return list(reader.fieldnames or []), rows


def to_float(value: Any) -> float | None:
    """A CSV/JSON cell as float; None for empty or non-numeric cells."""
    if value is None or value == "":
        return None
    if isinstance(value, bool):
        return float(value)
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def is_finite_number(value: Any) -> bool:
    number = to_float(value)
    return number is not None and math.isfinite(number)


# --- system metrics (by option: mlflow.system_metrics) -------------------------------------------------

class SystemMetricsRecorder:
    """Sample CPU, memory and (CUDA) GPU memory every ``interval_s`` into ``system_metrics.csv``.

    A seed's MLflow run is created only after the seed finishes (the run directory comes first), so MLflow's
    own ``SystemMetricsMonitor`` has no run to write to while the seed runs; this writes the samples into the
    run dir and ``log_seed_dir`` logs them as ``system/<name>`` step metrics with their real timestamps
    (names as MLflow's monitors use). psutil when installed, else ``/proc`` (Linux). Use as a context manager.
    """

    def __init__(self, run_dir: str | Path, interval_s: float = 10.0):
        import threading

        self.run_dir = Path(run_dir)
        self.interval_s = max(0.05, float(interval_s))
        self.rows: list[dict[str, Any]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="rawslam-system-metrics", daemon=True)
        self._cpu_prev: tuple[float, float] | None = None

    def __enter__(self) -> "SystemMetricsRecorder":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sample()
        self.flush()

    def _loop(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.sample()
            self.flush()

    def _cpu_percent(self) -> float | None:
        try:
            fields = [float(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
        except (OSError, ValueError):
            return None
        idle, total = fields[3] + (fields[4] if len(fields) > 4 else 0.0), sum(fields)
        prev, self._cpu_prev = self._cpu_prev, (idle, total)
        if prev is None or total <= prev[1]:
            return None
        return 100.0 * (1.0 - (idle - prev[0]) / (total - prev[1]))

    def sample(self) -> dict[str, Any]:
        import time

        row: dict[str, Any] = {"timestamp": round(time.time(), 3)}
        try:
            import psutil  # type: ignore[import-not-found]

            row["cpu_utilization_percentage"] = psutil.cpu_percent()
            mem = psutil.virtual_memory()
            row["system_memory_usage_megabytes"] = round(mem.used / 1e6, 1)
            row["system_memory_usage_percentage"] = round(mem.used / mem.total * 100, 1)
            row["process_rss_megabytes"] = round(psutil.Process().memory_info().rss / 1e6, 1)
        except ImportError:
            cpu = self._cpu_percent()
            if cpu is not None:
                row["cpu_utilization_percentage"] = round(cpu, 1)
            try:
                info = {line.split(":")[0]: float(line.split()[1]) for line in
                        Path("/proc/meminfo").read_text().splitlines() if line.split()[1:2]}
                used_kb = info["MemTotal"] - info.get("MemAvailable", info.get("MemFree", 0.0))
                row["system_memory_usage_megabytes"] = round(used_kb * 1024 / 1e6, 1)
                row["system_memory_usage_percentage"] = round(100.0 * used_kb / info["MemTotal"], 1)
                for line in Path("/proc/self/status").read_text().splitlines():
                    if line.startswith("VmRSS:"):
                        row["process_rss_megabytes"] = round(float(line.split()[1]) * 1024 / 1e6, 1)
            except (OSError, KeyError, ValueError, IndexError):
                pass
        import sys

        torch = sys.modules.get("torch")  # only if the run already uses torch: never import it for this
        try:
            if torch is not None and torch.cuda.is_available() and torch.cuda.is_initialized():
                for i in range(torch.cuda.device_count()):
                    row[f"gpu_{i}_memory_usage_megabytes"] = round(torch.cuda.memory_allocated(i) / 1e6, 1)
        except Exception:  # noqa: BLE001 - metrics must never break a run
            pass
        self.rows.append(row)
        return row

    def flush(self) -> None:
        try:
            write_frames(self.run_dir, self.rows, name=SYSTEM_METRICS_FILE)
        except OSError:
            pass


def system_metrics(run_dir: str | Path, enabled: bool, interval_s: float = 10.0):
    """``SystemMetricsRecorder`` when ``enabled`` (``cfg.mlflow.system_metrics``), else a no-op context."""
    import contextlib

    return SystemMetricsRecorder(run_dir, interval_s) if enabled else contextlib.nullcontext()
