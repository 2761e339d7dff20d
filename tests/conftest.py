"""Shared fixtures: a real ``mlflow server`` on 127.0.0.1 and the CLI as a subprocess."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session", autouse=True)
def kernels_in_numba_cache():
    """Every kernel signature of both dtypes in numba's cache before the first test, as a sweep's callback does
    before its jobs (``runner.prepare_kernel_cache``): tests then compute with the cache-loaded code runs use, and
    the CLI runs they start inherit ``RAWSLAM_KERNELS_CACHED`` and only load. On a fresh clone this is where the
    kernels compile, on both cores; tests of the preparation itself set or clear the variable."""
    from rawslam_exp.runner import prepare_kernel_cache

    prepare_kernel_cache(("float32", "float64"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def clean_env(**extra: str) -> dict[str, str]:
    """The test process's environment without MLflow settings (a run must use only its mlflow.uri)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("MLFLOW_")}
    env["COLUMNS"] = "400"  # rich wraps at 80 columns without a terminal, splitting the paths tests look for
    env.update(extra)
    return env


def run_cli(args: list[str], *, cwd: Path, env: dict[str, str] | None = None, timeout: float = 600,
            module: str = "rawslam_exp") -> subprocess.CompletedProcess:
    """``python -m <module> ARGS`` in ``cwd``; output captured as text."""
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, env=env or clean_env(),
                          capture_output=True, text=True, timeout=timeout)


class MlflowServer:
    """``mlflow server`` with a SQLite backend and a local artifact root, in its own session so that
    ``os.killpg`` stops its workers too (killing only the wrapper leaves the server running)."""

    def __init__(self, root: Path, port: int | None = None):
        self.root = Path(root)
        self.port = port or _free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None

    def start(self, timeout_s: float = 90.0) -> "MlflowServer":
        self.root.mkdir(parents=True, exist_ok=True)
        env = clean_env(MLFLOW_SERVER_ENABLE_JOB_EXECUTION="false")  # answers /health in ~5 s instead of 15
        self.log = (self.root / "server.log").open("ab")
        self.proc = subprocess.Popen(
            [str(Path(sys.executable).with_name("mlflow")), "server",
             "--backend-store-uri", f"sqlite:///{self.root / 'server.db'}",
             "--default-artifact-root", str(self.root / "artifacts"),
             "--host", "127.0.0.1", "--port", str(self.port), "--workers", "1"],
            env=env, start_new_session=True, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                break
            try:
                with urllib.request.urlopen(f"{self.uri}/health", timeout=1):
                    return self
            except OSError:
                time.sleep(0.3)
        self.stop()
        tail = (self.root / "server.log").read_text(errors="replace")[-2000:]
        raise RuntimeError(f"mlflow server on port {self.port} did not answer /health within {timeout_s:g} s:\n{tail}")

    def stop(self) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)
        self.log.close()
        self.proc = None


@pytest.fixture()
def mlflow_server(tmp_path):
    """A started server (``.uri``); stopped by its process group whatever the test does."""
    server = MlflowServer(tmp_path / "mlflow-server")
    try:
        yield server.start()
    finally:
        server.stop()


def run_smoke_seed(tmp_path: Path, overrides: list[str], name: str = "seed", n_frames: int = 8):
    """One seed through the real runner on a smoke-sized synthetic scene; asserts it finished ok with
    finite poses and returns ``(outcome, traj_est rows)``."""
    import numpy as np

    from rawslam_exp.compose import compose
    from rawslam_exp.runner import run_seed

    cfg = compose(["scene=synthetic/standard", "debug=smoke", f"scene.max_frames={n_frames}", "seeds=[0]",
                   *overrides])
    out = run_seed(cfg, 0, tmp_path / name, progress=False)
    assert out.status == "ok", (overrides, out.reason)
    traj = np.loadtxt(tmp_path / name / "traj_est.txt")
    assert traj.shape == (n_frames, 8) and np.isfinite(traj).all()
    return out, traj
