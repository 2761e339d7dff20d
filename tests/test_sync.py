"""``python -m rawslam_exp.sync`` on a multirun-shaped tree: logs what is missing, once."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_records import client, free_port, make_seed_dir, store, template_db  # noqa: F401 (fixtures)

from rawslam_exp import sync
from rawslam_exp.records import rundir


def _multirun(root: Path, uri: str) -> Path:
    """multirun/<date>/<time>/<job.num>/seed_<s>, two configurations, one failed seed, one live seed."""
    sweep = root / "multirun" / "2026-12-13" / "09-00-00"
    for s in range(3):
        make_seed_dir(sweep / "0", s, uri=uri, chash="aaaaaaaaaaaa", loss="l1")
    make_seed_dir(sweep / "1", 0, uri=uri, chash="bbbbbbbbbbbb")
    make_seed_dir(sweep / "1", 1, uri=uri, chash="bbbbbbbbbbbb", status="failed", reason="killed by signal 9")
    live = make_seed_dir(sweep / "1", 2, uri=uri, chash="bbbbbbbbbbbb")
    rundir.write_status(live, status="running", finished=None)
    (sweep / "multirun.yaml").write_text("hydra: {}\n")
    return root / "multirun"


def test_sync_multirun_tree_logs_once(tmp_path, store, capsys):
    tree = _multirun(tmp_path, store)
    assert sync.main([str(tree)]) == 0
    out = capsys.readouterr().out
    assert out.count(": logged:") == 5 and out.count(": skipped:") == 1
    c = client(store)
    exp = c.get_experiment_by_name("rawslam-test").experiment_id
    parents = c.search_runs([exp], "tags.`rawslam.role` = 'config'")
    assert len(parents) == 2
    by_hash = {p.data.tags["rawslam.config_hash"]: p for p in parents}
    assert by_hash["aaaaaaaaaaaa"].data.metrics["n_seeds"] == 3
    b = by_hash["bbbbbbbbbbbb"]
    assert (b.data.metrics["n_seeds"], b.data.metrics["n_failed"]) == (2, 1)
    assert b.data.metrics["ate_rmse_cm"] == 1.0  # the surviving seed 0 only
    seeds = c.search_runs([exp], "tags.`rawslam.role` = 'seed'")
    assert len(seeds) == 5
    assert all(s.data.tags["mlflow.parentRunId"] in {p.info.run_id for p in parents} for s in seeds)

    assert sync.main([str(tree)]) == 0  # idempotent
    out = capsys.readouterr().out
    assert out.count(": already logged:") == 5 and ": logged:" not in out
    assert len(c.search_runs([exp], "")) == 7


def test_sync_unreachable_server_exits_nonzero_within_bound(tmp_path, capsys):
    dead = f"http://127.0.0.1:{free_port()}"
    tree = _multirun(tmp_path, dead)
    start = time.monotonic()
    assert sync.main([str(tree), "--retries", "2", "--retry-wait", "0.5"]) == 1
    assert time.monotonic() - start < 10  # one wait per dead URI, not one per job
    out = capsys.readouterr().out
    assert out.count(": failed:") == 5 and dead in out and "python -m rawslam_exp.sync" in out
    assert all(rundir.read_status(d)["mlflow_run_id"] is None for d in rundir.find_seed_dirs(tree))


def test_sync_uri_override_and_module_entry(tmp_path, store):
    d = make_seed_dir(tmp_path / "job", 0, uri=f"http://127.0.0.1:{free_port()}")
    env = {k: v for k, v in os.environ.items() if not k.startswith("MLFLOW_")}
    res = subprocess.run([sys.executable, "-m", "rawslam_exp.sync", str(d.parent), "--uri", store,
                          "--experiment", "synced"], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert f"{d}: logged:" in res.stdout
    assert rundir.read_status(d)["experiment"] == "synced"
    assert client(store).get_experiment_by_name("synced") is not None


def test_sync_missing_dir_is_an_error(tmp_path, capsys):
    assert sync.main([str(tmp_path / "nope")]) == 1
    assert "no such directory" in capsys.readouterr().out


def _start_server(tmp_path: Path, port: int):
    import urllib.request

    env = {**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    mlflow_bin = Path(sys.executable).with_name("mlflow")
    proc = subprocess.Popen([str(mlflow_bin), "server", "--backend-store-uri", f"sqlite:///{tmp_path / 'srv.db'}",
                             "--default-artifact-root", str(tmp_path / "srv-artifacts"), "--host", "127.0.0.1",
                             "--port", str(port), "--workers", "1"], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=1):
                return proc
        except OSError:
            time.sleep(0.3)
    _stop_server(proc)
    raise RuntimeError("mlflow server did not answer /health within 60 s")


def _stop_server(proc) -> None:
    import signal

    os.killpg(proc.pid, signal.SIGTERM)  # the server's workers are in its session
    proc.wait(timeout=30)



@pytest.mark.slow
def test_http_server_down_then_synced(tmp_path):
    """Against a real `mlflow server`: a dead server fails fast, the dir syncs once it is back."""
    from rawslam_exp.records.mlflow_client import TrackingUnavailable
    from rawslam_exp.records.seed_log import log_seed_dir

    port = free_port()
    uri = f"http://127.0.0.1:{port}"
    d = make_seed_dir(tmp_path / "job", 0, uri=uri)
    start = time.monotonic()
    try:
        log_seed_dir(d, retries=2, retry_wait_s=0.5)
        raise AssertionError("logged to a server that is not running")
    except TrackingUnavailable:
        assert time.monotonic() - start < 10
    proc = _start_server(tmp_path, port)
    try:
        assert sync.main([str(tmp_path / "job")]) == 0
        run = client(uri).get_run(rundir.read_status(d)["mlflow_run_id"])
        assert run.info.status == "FINISHED" and run.data.params["loss"] == "reinhard"
        assert {"status.json", "renders", "frames.csv"} <= {a.path for a in client(uri).list_artifacts(run.info.run_id)}
        assert sync.main([str(tmp_path / "job")]) == 0
    finally:
        _stop_server(proc)
