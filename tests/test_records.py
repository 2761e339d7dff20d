"""Run directory, MLflow records, config_hash and the Hydra callback (issue 5, points 3-5 and 7).

Every test uses its own SQLite store under tmp_path (a copy of one migrated empty database: creating the
MLflow schema costs ~6 s, copying it nothing). The seed dirs are written with the same rundir helpers the
orchestrator uses, in the contract's form.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from rawslam_exp.records import rundir
from rawslam_exp.records.hashing import code_version, config_hash

FRAMES = 12


# --- shared helpers (test_sync.py imports these) --------------------------------------------------------

@pytest.fixture(scope="session")
def template_db(tmp_path_factory) -> Path:
    path = tmp_path_factory.getbasetemp() / "template_mlflow.db"
    if not path.exists():
        import mlflow

        mlflow.MlflowClient(f"sqlite:///{path}").search_experiments()  # runs the migrations once
    return path


@pytest.fixture()
def store(tmp_path, template_db) -> str:
    db = tmp_path / "mlflow.db"
    shutil.copyfile(template_db, db)
    return f"sqlite:///{db}"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_seed_dir(job_dir: Path, seed: int, *, uri: str | None, experiment: str = "rawslam-test",
                  chash: str = "a1b2c3d4e5f6", status: str = "ok", reason: str | None = None,
                  metrics: dict | None = None, loss: str = "reinhard") -> Path:
    """A seed dir as the orchestrator writes it (contract files, realistic values)."""
    d = rundir.seed_dir(job_dir, seed)
    rundir.write_status(d, status="running", seed=seed, config_hash=chash, mlflow_uri=uri,
                        experiment=experiment, parent_key=chash, started="2026-12-13T09:00:00+00:00")
    params = {"backbone": "monogs", "dataset": "synthetic", "scene": "standard", "bitdepth": "16",
              "loss": loss, "param": "log", "weighting": "scharr", "ssim_term": "true", "seed": str(seed),
              "method": "ours_hdr", "config_hash": chash, "backbone.tracking.iters": "100",
              "backbone.keyframes.window": "8"}
    tags = {"rawslam.role": "seed", "rawslam.status": status, "rawslam.config_hash": chash,
            "rawslam.sweep": "adhoc", "rawslam.code_version": "0" * 40, "rawslam.scene_digest": "deadbeef",
            "rawslam.choice.loss": loss, "rawslam.choice.method": "ours_hdr",
            "rawslam.lpips_unavailable": "no AlexNet weights at eval.lpips_weights or in the torch hub cache"}
    if status == "failed":
        tags["rawslam.failure_reason"] = reason
    rundir.write_json(d, "params.json", params)
    rundir.write_json(d, "tags.json", tags)
    if metrics is None:
        metrics = {"ate_rmse_cm": 1.0 + seed, "ate_rmse_kf_cm": 0.9 + seed, "ate_mean_cm": 0.8 + seed,
                   "psnr": 30.0 - seed, "ssim": 0.9, "psnr_mu": 35.0, "psnr_mu_clean": 36.0,
                   "depth_l1_cm": 2.0, "depth_l1_all_cm": 2.5, "fps": 4.0, "n_frames": FRAMES,
                   "n_keyframes": 4, "n_gaussians": 5000}
    rundir.write_json(d, "metrics.json", metrics)
    rundir.write_frames(d, [{"frame": i, "iters": 100 - i, "loss": 0.1 / (i + 1), "loss_photo": 0.09,
                             "loss_depth": 0.01, "masked_fraction": 0.95, "mean_weight": 0.4,
                             "exposure_a": 0.0, "exposure_b": 0.0, "n_gaussians": 1000 + 100 * i, "ms": 50.0}
                            for i in range(FRAMES)])
    traj = "".join(f"{i * 0.1:.6f} {i * 0.01:.4f} 0 0 0 0 0 1\n" for i in range(FRAMES))
    rundir.write_text(d, "traj_est.txt", traj)
    rundir.write_text(d, "traj_gt.txt", traj)
    rundir.write_text(d, "keyframes.txt", "0\n3\n6\n9\n")
    rundir.write_text(d, "config.yaml", f"loss:\n  name: {loss}\nseeds: [0, 1, 2]\n")
    (d / "renders").mkdir(exist_ok=True)
    (d / "renders" / "000005.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 32)
    if status == "failed":
        rundir.write_text(d, "traceback.txt", f"Traceback (most recent call last):\n  {reason}\n")
    rundir.write_status(d, status=status, reason=reason, finished="2026-12-13T09:05:00+00:00")
    return d


def client(uri: str):
    import mlflow

    return mlflow.MlflowClient(uri)


def snapshot(d: Path) -> dict:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


# --- run directory -------------------------------------------------------------------------------------

def test_write_status_merges_atomically_and_rejects_typos(tmp_path):
    d = tmp_path / "seed_0"
    rundir.write_status(d, status="running", seed="0", config_hash="h", experiment="e")
    rundir.write_status(d, status="ok", finished="x")
    st = rundir.read_status(d)
    assert st["status"] == "ok" and st["seed"] == 0 and st["config_hash"] == "h" and st["finished"] == "x"
    assert st["mlflow_run_id"] is None and set(st) == set(rundir.STATUS_FIELDS)
    with pytest.raises(ValueError, match="statsu"):
        rundir.write_status(d, statsu="ok")
    with pytest.raises(ValueError, match="status.json"):
        rundir.write_status(d, status="done")
    assert [p.name for p in d.iterdir()] == ["status.json"]  # no temp files left behind
    rundir.write_status(d, status="failed", reason="r", mlflow_run_id="abc")
    st = rundir.write_status(d, status="running")  # a new attempt in the same dir
    assert (st["reason"], st["finished"], st["mlflow_run_id"], st["config_hash"]) == (None, None, None, "h")
    with pytest.raises(FileNotFoundError, match="status.json"):
        rundir.read_status(tmp_path / "nowhere")


def test_seed_dirs_in_seed_order(tmp_path):
    for s in (10, 2, 0):
        rundir.seed_dir(tmp_path, s)
    (tmp_path / "seed_x").mkdir()
    (tmp_path / "other").mkdir()
    assert [p.name for p in rundir.seed_dirs(tmp_path)] == ["seed_0", "seed_2", "seed_10"]
    assert rundir.read_json(tmp_path, "missing.json", default={}) == {}


# --- seed runs -----------------------------------------------------------------------------------------

def test_log_seed_dir_writes_the_contract_record_once(tmp_path, store):
    from rawslam_exp.records.seed_log import log_seed_dir

    d = make_seed_dir(tmp_path / "job", 0, uri=store)
    with rundir.system_metrics(d, enabled=True, interval_s=0.05):
        time.sleep(0.25)
    run_id = log_seed_dir(d, retries=0)
    assert rundir.read_status(d)["mlflow_run_id"] == run_id
    c = client(store)
    run = c.get_run(run_id)
    assert run.info.status == "FINISHED" and run.info.run_name == "ours_hdr · standard · seed 0"
    assert "mlflow.note.content" not in run.data.tags  # an ok run has no failure description
    params = json.loads((d / "params.json").read_text())
    assert run.data.params == params
    for key in ("backbone", "dataset", "scene", "bitdepth", "loss", "param", "weighting", "ssim_term", "seed",
                "method", "config_hash"):
        assert key in run.data.params
    tags = run.data.tags
    assert tags["rawslam.role"] == "seed" and tags["rawslam.status"] == "ok"
    assert tags["rawslam.config_hash"] == "a1b2c3d4e5f6" and tags["rawslam.choice.loss"] == "reinhard"
    assert "rawslam.failure_reason" not in tags and "rawslam.lpips_unavailable" in tags
    metrics = json.loads((d / "metrics.json").read_text())
    assert {k: v for k, v in run.data.metrics.items() if "/" not in k} == pytest.approx(metrics)
    assert "lpips" not in run.data.metrics  # absent, never a placeholder
    history = c.get_metric_history(run_id, "frame/loss")
    assert sorted(m.step for m in history) == list(range(FRAMES))
    assert {m.step: m.value for m in history}[3] == pytest.approx(0.1 / 4)
    assert len(c.get_metric_history(run_id, "frame/n_gaussians")) == FRAMES
    assert "frame/frame" not in run.data.metrics
    assert len(c.get_metric_history(run_id, "system/cpu_utilization_percentage")) >= 2
    logged = {a.path for a in c.list_artifacts(run_id)}
    on_disk = {p.name for p in d.iterdir()}
    assert logged == on_disk and {"status.json", "frames.csv", "traj_est.txt", "renders"} <= logged
    assert [a.path for a in c.list_artifacts(run_id, "renders")] == ["renders/000005.png"]
    status_artifact = json.loads(Path(c.download_artifacts(run_id, "status.json", str(tmp_path))).read_text())
    assert status_artifact["mlflow_run_id"] == run_id

    assert log_seed_dir(d, retries=0) == run_id  # idempotent: nothing new
    exp = c.get_experiment_by_name("rawslam-test")
    assert len(c.search_runs([exp.experiment_id])) == 1


def test_interrupted_log_is_superseded(tmp_path, store):
    from rawslam_exp.records.mlflow_client import get_or_create_experiment
    from rawslam_exp.records.seed_log import log_seed_dir

    d = make_seed_dir(tmp_path / "job", 1, uri=store)
    c = client(store)
    partial = c.create_run(get_or_create_experiment(store, "rawslam-test")).info.run_id
    rundir.write_status(d, mlflow_run_id=partial)  # as if the process died mid-log
    run_id = log_seed_dir(d, retries=0)
    assert run_id != partial and c.get_run(run_id).info.status == "FINISHED"
    old = c.get_run(partial)
    assert old.info.status == "KILLED" and old.data.tags["rawslam.superseded_by"] == run_id


def test_nonfinite_metric_is_absent_and_tagged(tmp_path, store):
    from rawslam_exp.records.seed_log import log_seed_dir

    d = make_seed_dir(tmp_path / "job", 0, uri=store, status="failed", reason="non-finite map",
                      metrics={"ate_rmse_cm": float("nan"), "n_frames": 7})
    run = client(store).get_run(log_seed_dir(d, retries=0))
    assert run.info.status == "FAILED"  # a complete record of a failed verdict (not KILLED: no rerun)
    assert run.data.tags["rawslam.status"] == "failed"
    assert run.data.tags["mlflow.note.content"] == "failed: non-finite map"
    assert run.data.tags["rawslam.failure_reason"] == "non-finite map"
    assert "ate_rmse_cm" not in run.data.metrics and run.data.metrics["n_frames"] == 7
    assert run.data.tags["rawslam.nonfinite_metrics"] == "ate_rmse_cm"


def test_running_seed_dir_is_not_logged(tmp_path, store):
    from rawslam_exp.records.mlflow_client import SeedDirIncomplete
    from rawslam_exp.records.seed_log import log_seed_dir

    d = make_seed_dir(tmp_path / "job", 0, uri=store)
    rundir.write_status(d, status="running")
    with pytest.raises(SeedDirIncomplete, match="running"):
        log_seed_dir(d, retries=0)


# --- parents and resume --------------------------------------------------------------------------------

def _log_job(tmp_path, store, statuses, chash="a1b2c3d4e5f6", job="job"):
    from rawslam_exp.records.parent_runs import get_or_create_parent, parent_params, parent_tags
    from rawslam_exp.records.seed_log import log_seed_dir

    dirs = [make_seed_dir(tmp_path / job, s, uri=store, chash=chash, status=st,
                          reason="ATE 3.1 m above the 2.5 m threshold" if st == "failed" else None)
            for s, st in enumerate(statuses)]
    params = parent_params(rundir.read_json(dirs[0], "params.json"))
    tags = parent_tags(rundir.read_json(dirs[0], "tags.json"))
    parent = get_or_create_parent(store, "rawslam-test", chash, params, tags, retries=0)
    ids = [log_seed_dir(d, parent_run_id=parent, retries=0) for d in dirs]
    return parent, ids


def test_parent_means_over_surviving_seeds(tmp_path, store):
    from rawslam_exp.records.parent_runs import get_or_create_parent, update_parent

    parent, ids = _log_job(tmp_path, store, ["ok", "failed", "ok"])
    summary = update_parent(store, parent, retries=0)
    assert (summary["n_seeds"], summary["n_failed"], summary["n_ok"]) == (3, 1, 2)
    assert summary["status"] == "ok" and summary["failed_seeds"] == ["1"]
    run = client(store).get_run(parent)
    assert run.info.status == "FINISHED"
    assert run.data.tags["rawslam.role"] == "config" and run.data.tags["rawslam.status"] == "ok"
    assert run.data.metrics["ate_rmse_cm"] == pytest.approx((1.0 + 3.0) / 2)  # seeds 0 and 2 only
    assert run.data.metrics["psnr"] == pytest.approx((30.0 + 28.0) / 2)
    # spread of seeds 0 and 2, logged at display precision (1e-4 cm, 1e-3 dB)
    assert run.data.metrics["ate_rmse_cm_std"] == pytest.approx(np.std([1.0, 3.0], ddof=1), abs=1e-4)
    assert run.data.metrics["psnr_std"] == pytest.approx(np.std([30.0, 28.0], ddof=1), abs=1e-3)
    assert run.info.run_name == "ours_hdr · standard"
    assert run.data.metrics["n_failed"] == 1 and run.data.metrics["n_seeds"] == 3
    assert not any(k.startswith("frame/") for k in run.data.metrics)
    assert "seed" not in run.data.params and run.data.params["config_hash"] == "a1b2c3d4e5f6"
    assert run.data.tags["rawslam.sweep"] == "adhoc" and run.data.tags["rawslam.choice.loss"] == "reinhard"
    assert "rawslam.failure_reason" not in run.data.tags
    # reused, not duplicated
    assert get_or_create_parent(store, "rawslam-test", "a1b2c3d4e5f6", {}, {}, retries=0) == parent


def test_parent_fails_only_when_every_seed_failed(tmp_path, store):
    from rawslam_exp.records.parent_runs import update_parent

    parent, _ = _log_job(tmp_path, store, ["failed", "failed"], chash="ffff00001111")
    summary = update_parent(store, parent, retries=0)
    assert summary["status"] == "failed" and summary["n_failed"] == 2 and summary["metrics"] == {}
    run = client(store).get_run(parent)
    tags = run.data.tags
    assert tags["rawslam.status"] == "failed" and "ATE 3.1 m" in tags["rawslam.failure_reason"]
    assert run.info.status == "FAILED" and "ATE 3.1 m" in tags["mlflow.note.content"]


def test_find_finished_seed_ignores_running_and_other_hashes(tmp_path, store):
    from rawslam_exp.records.mlflow_client import get_or_create_experiment
    from rawslam_exp.records.seed_log import find_finished_seed

    assert find_finished_seed(store, "no-such-experiment", "a1b2c3d4e5f6", 0, retries=0) is None
    _, ids = _log_job(tmp_path, store, ["ok", "failed"])
    _log_job(tmp_path, store, ["ok"], chash="999999999999", job="other")
    c = client(store)
    exp = get_or_create_experiment(store, "rawslam-test")
    interrupted = c.create_run(exp, tags={"rawslam.role": "seed", "rawslam.config_hash": "a1b2c3d4e5f6"})
    c.log_param(interrupted.info.run_id, "seed", "2")  # left RUNNING
    killed = c.create_run(exp, tags={"rawslam.role": "seed", "rawslam.config_hash": "a1b2c3d4e5f6"})
    c.log_param(killed.info.run_id, "seed", "3")
    c.set_terminated(killed.info.run_id, "KILLED")
    assert find_finished_seed(store, "rawslam-test", "a1b2c3d4e5f6", 0, retries=0) == ids[0]
    assert find_finished_seed(store, "rawslam-test", "a1b2c3d4e5f6", 1, retries=0) == ids[1]  # failed counts
    assert client(store).get_run(ids[1]).info.status == "FAILED"  # read by rawslam.status, not only FINISHED
    assert find_finished_seed(store, "rawslam-test", "a1b2c3d4e5f6", 1, retries=0, with_status=True) == (
        ids[1], "failed")
    assert find_finished_seed(store, "rawslam-test", "a1b2c3d4e5f6", 2, retries=0) is None
    assert find_finished_seed(store, "rawslam-test", "a1b2c3d4e5f6", 3, retries=0) is None
    assert find_finished_seed(store, "rawslam-test", "bbbbbbbbbbbb", 0, retries=0) is None


def test_resume_false_rerun_keeps_one_record_per_seed(tmp_path, store):
    from rawslam_exp.records.parent_runs import update_parent
    from rawslam_exp.records.seed_log import find_finished_seed, log_seed_dir

    parent, ids = _log_job(tmp_path, store, ["ok"])
    rerun = make_seed_dir(tmp_path / "job2", 0, uri=store, metrics={"ate_rmse_cm": 5.0})
    rundir.write_status(rerun, started="2026-12-13T10:00:00+00:00", finished="2026-12-13T10:05:00+00:00")
    new_id = log_seed_dir(rerun, parent_run_id=parent, retries=0)
    summary = update_parent(store, parent, retries=0)
    assert summary["n_seeds"] == 1 and summary["metrics"]["ate_rmse_cm"] == pytest.approx(5.0)
    assert client(store).get_run(ids[0]).data.tags["rawslam.superseded_by"] == new_id
    assert find_finished_seed(store, "rawslam-test", "a1b2c3d4e5f6", 0, retries=0) == new_id
    # syncing the old job dir again must not turn its stale record into the newest one
    assert log_seed_dir(tmp_path / "job" / "seed_0", parent_run_id=parent, retries=0) == ids[0]
    assert update_parent(store, parent, retries=0)["seeds"]["0"] == new_id


# --- outside runs --------------------------------------------------------------------------------------

def test_log_outside_run_records_a_contract_seed_run(tmp_path, store):
    from rawslam_exp.records.outside_runs import log_outside_run

    est, gt = tmp_path / "est.txt", tmp_path / "gt.txt"
    est.write_text("0.0 0 0 0 0 0 0 1\n0.1 0.01 0 0 0 0 0 1\n")
    gt.write_text("0.0 0 0 0 0 0 0 1\n0.1 0.0 0 0 0 0 0 1\n")
    params = {"dataset": "tum", "bitdepth": 8, "loss": "l1", "param": "linear", "weighting": "none",
              "ssim_term": False}
    with pytest.raises(ValueError, match="weighting"):
        log_outside_run(est, uri=store, experiment="rawslam-test", scene="fr1_desk", backbone="droid_w",
                        params={"dataset": "tum"})
    run_id = log_outside_run(est, uri=store, experiment="rawslam-test", scene="fr1_desk", backbone="droid_w",
                             params=params, gt_path=gt, metrics={"ate_rmse_cm": 1.25}, code_version="v1",
                             out_root=tmp_path / "outside", retries=0)
    c = client(store)
    run = c.get_run(run_id)
    p = run.data.params
    assert (p["backbone"], p["scene"], p["dataset"], p["ssim_term"], p["seed"], p["method"]) == \
        ("droid_w", "fr1_desk", "tum", "false", "0", "custom")
    assert run.data.tags["rawslam.role"] == "seed" and run.data.tags["rawslam.status"] == "ok"
    assert run.data.tags["rawslam.config_hash"] == p["config_hash"] and run.data.metrics == {"ate_rmse_cm": 1.25}
    assert {"traj_est.txt", "traj_gt.txt", "status.json"} <= {a.path for a in c.list_artifacts(run_id)}
    parent = c.get_run(run.data.tags["mlflow.parentRunId"])
    assert parent.data.tags["rawslam.role"] == "config" and parent.data.metrics["n_seeds"] == 1


# --- unreachable server --------------------------------------------------------------------------------

def test_unreachable_server_fails_fast_and_leaves_the_dir_for_sync(tmp_path, store):
    from rawslam_exp.records.mlflow_client import TrackingUnavailable
    from rawslam_exp.records.seed_log import log_seed_dir

    dead = f"http://127.0.0.1:{free_port()}"
    d = make_seed_dir(tmp_path / "job", 0, uri=dead)
    before = snapshot(d)
    start = time.monotonic()
    with pytest.raises(TrackingUnavailable) as info:
        log_seed_dir(d, retries=3, retry_wait_s=0.5)
    elapsed = time.monotonic() - start
    assert elapsed < 10, elapsed
    assert dead in str(info.value) and f"python -m rawslam_exp.sync {d}" in str(info.value)
    assert info.value.uri == dead
    assert snapshot(d) == before  # untouched
    run_id = log_seed_dir(d, uri=store, retries=0)  # the server is "back": a reachable store
    assert client(store).get_run(run_id).info.status == "FINISHED"
    assert rundir.read_status(d)["mlflow_uri"] == store


def test_relative_sqlite_uri_is_recorded_absolute(tmp_path, template_db, monkeypatch):
    from rawslam_exp.records.mlflow_client import normalize_uri
    from rawslam_exp.records.seed_log import log_seed_dir

    monkeypatch.chdir(tmp_path)
    shutil.copyfile(template_db, tmp_path / "mlflow.db")
    assert normalize_uri("sqlite:///mlflow.db") == f"sqlite:///{tmp_path / 'mlflow.db'}"
    d = make_seed_dir(tmp_path / "job", 0, uri="sqlite:///mlflow.db")
    log_seed_dir(d, retries=0)
    assert rundir.read_status(d)["mlflow_uri"] == f"sqlite:///{tmp_path / 'mlflow.db'}"
    assert (tmp_path / "mlartifacts" / "rawslam-test").is_dir()  # artifacts beside the database


# --- experiment race -----------------------------------------------------------------------------------

def _create_experiment(uri, name, barrier, out):
    from rawslam_exp.records.mlflow_client import get_or_create_experiment

    barrier.wait()
    out.put(get_or_create_experiment(uri, name, retries=5, retry_wait_s=0.5))


def test_two_processes_create_one_experiment(tmp_path):
    uri = f"sqlite:///{tmp_path / 'fresh.db'}"  # a fresh file: schema creation races too
    ctx = multiprocessing.get_context("spawn")
    barrier, out = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_create_experiment, args=(uri, "race", barrier, out)) for _ in range(2)]
    for p in procs:
        p.start()
    ids = [out.get(timeout=60) for _ in procs]
    for p in procs:
        p.join(timeout=30)
        assert p.exitcode == 0
    assert ids[0] == ids[1]
    assert [e.name for e in client(uri).search_experiments()].count("race") == 1


# --- config_hash and code_version ----------------------------------------------------------------------

def test_config_hash_ignores_run_control_and_paths():
    from rawslam_exp.compose import compose

    base = config_hash(compose(), scene_digest="s1", code_version="c1")
    assert len(base) == 12 and all(ch in "0123456789abcdef" for ch in base)
    same = ["seeds=[7]", "resume=false", "fault=kill", "mlflow.uri=sqlite:////elsewhere/x.db",
            "mlflow.experiment=other", "mlflow.retries=9", "scene.root=/abs/data/synthetic",
            "engine.cache_dir=/abs/cache", "eval.lpips_weights=/abs/alex.pth"]
    assert config_hash(compose(same), scene_digest="s1", code_version="c1") == base
    assert config_hash(compose(return_hydra_config=True), scene_digest="s1", code_version="c1") == base
    assert config_hash(compose(["loss=l1"]), scene_digest="s1", code_version="c1") != base
    assert config_hash(compose(), scene_digest="s2", code_version="c1") != base
    assert config_hash(compose(), scene_digest="s1", code_version="c2") != base
    assert config_hash(compose(["engine.width=96"]), scene_digest="s1", code_version="c1") != base


def _git(repo, *args):
    subprocess.run(["git", "-C", str(repo), "-c", "user.email=t@t", "-c", "user.name=t", *args],
                   check=True, capture_output=True)


def test_code_version_commit_dirty_and_outside_git(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    (repo / "a.py").write_text("x = 1\n")
    _git(repo, "add", "a.py")
    _git(repo, "commit", "-q", "-m", "init")
    head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    assert code_version(repo) == head
    (repo / "untracked.py").write_text("y = 2\n")
    assert code_version(repo) == head  # untracked files are ignored
    (repo / "a.py").write_text("x = 2\n")
    first = code_version(repo)
    assert first.startswith(head + "-dirty")
    (repo / "a.py").write_text("x = 3\n")
    assert code_version(repo) != first  # another uncommitted state, another version
    outside = tmp_path / "plain"
    outside.mkdir()
    assert code_version(outside) == "unknown"


# --- Hydra callback ------------------------------------------------------------------------------------

def test_callback_creates_the_experiment_and_never_fails_the_sweep(store, monkeypatch, capsys):
    import rawslam_exp.report as report
    from omegaconf import OmegaConf

    from rawslam_exp.report.callback import RawslamCallback

    cfg = OmegaConf.create({"mlflow": {"uri": store, "experiment": "from-callback", "retries": 0,
                                       "retry_wait_s": 0.1}})
    cb = RawslamCallback()
    cb.on_multirun_start(cfg)
    assert client(store).get_experiment_by_name("from-callback") is not None
    dead = OmegaConf.create({"mlflow": {"uri": f"http://127.0.0.1:{free_port()}", "experiment": "x",
                                        "retries": 0, "retry_wait_s": 0.1}})
    cb.on_multirun_start(dead)  # prints, does not raise
    seen = []
    monkeypatch.setattr(report, "rebuild_for_sweep", lambda c: seen.append(c), raising=False)
    cb.on_multirun_end(cfg)
    assert seen == [cfg]

    def boom(_):
        raise RuntimeError("report broke")

    monkeypatch.setattr(report, "rebuild_for_sweep", boom, raising=False)
    cb.on_multirun_end(cfg)  # caught and printed
    err = capsys.readouterr().err
    assert "could not create experiment" in err and "report broke" in err


def test_killed_seed_is_recorded_failed_and_rerun_on_resume(tmp_path, store):
    from rawslam_exp.records.parent_runs import get_or_create_parent, update_parent
    from rawslam_exp.records.seed_log import find_finished_seed, log_seed_dir

    parent = get_or_create_parent(store, "rawslam-test", "a1b2c3d4e5f6", {"loss": "reinhard"}, {}, retries=0)
    ok = make_seed_dir(tmp_path / "job", 0, uri=store)
    killed = make_seed_dir(tmp_path / "job", 1, uri=store, status="failed",
                           reason="killed by signal 9 (SIGKILL)", metrics={})
    log_seed_dir(ok, parent_run_id=parent, retries=0)
    killed_id = log_seed_dir(killed, parent_run_id=parent, retries=0)
    c = client(store)
    assert c.get_run(killed_id).info.status == "KILLED"
    assert log_seed_dir(killed, parent_run_id=parent, retries=0) == killed_id  # complete: not re-logged
    assert find_finished_seed(store, "rawslam-test", "a1b2c3d4e5f6", 1, retries=0) is None  # resume reruns it
    summary = update_parent(store, parent, retries=0)
    assert (summary["n_seeds"], summary["n_failed"], summary["status"]) == (2, 1, "ok")
    rerun = make_seed_dir(tmp_path / "job_resumed", 1, uri=store)
    rundir.write_status(rerun, started="2026-12-13T10:00:00+00:00")
    rerun_id = log_seed_dir(rerun, parent_run_id=parent, retries=0)
    summary = update_parent(store, parent, retries=0)
    assert (summary["n_seeds"], summary["n_failed"], summary["seeds"]["1"]) == (2, 0, rerun_id)
    assert find_finished_seed(store, "rawslam-test", "a1b2c3d4e5f6", 1, retries=0) == rerun_id
    with pytest.raises(ValueError, match="mlflow_status"):
        log_seed_dir(ok, mlflow_status="DONE", retries=0)


def test_claim_seed_dir_keeps_two_runs_apart(tmp_path):
    """Two single runs launched in the same second used to share ``outputs/<date>/<time>/seed_0`` and log one's
    results under the other's MLflow run: the claim lets one in and names the directory to the other."""
    sd = tmp_path / "seed_0"
    rundir.claim_seed_dir(sd, config_hash="aaa")
    rundir.claim_seed_dir(sd, config_hash="aaa")                       # the same process again: fine
    with pytest.raises(rundir.SeedDirInUse, match="another configuration.*hydra.run.dir"):
        rundir.claim_seed_dir(sd, config_hash="bbb")
    sleeper = subprocess.Popen(["sleep", "30"])
    try:
        with pytest.raises(rundir.SeedDirInUse, match=f"{sd}.*in use by process"):
            rundir.claim_seed_dir(sd, config_hash="aaa", pid=sleeper.pid)   # a live other process, same config
    finally:
        sleeper.kill()
        sleeper.wait()
    # a rerun of the same configuration after its process is gone takes the dir over
    gone = subprocess.Popen(["true"])
    gone.wait()
    other = tmp_path / "seed_1"
    rundir.claim_seed_dir(other, config_hash="aaa", pid=gone.pid)
    rundir.claim_seed_dir(other, config_hash="aaa")
    assert json.loads((other / rundir.CLAIM_FILE).read_text()) == {"pid": os.getpid(), "config_hash": "aaa"}
    with pytest.raises(rundir.SeedDirInUse, match="another configuration"):  # not so for another configuration
        rundir.claim_seed_dir(other, config_hash="bbb", pid=gone.pid)


def test_default_run_dirs_resolve_to_the_microsecond():
    """Hydra's ``now`` resolver on the configured run and sweep dirs gives microseconds, so two launches in one
    second get different dirs."""
    import yaml
    from hydra.core.utils import setup_globals
    from omegaconf import OmegaConf

    setup_globals()  # registers ${now:...}
    conf = yaml.safe_load((Path(__file__).resolve().parents[1] / "conf" / "config.yaml").read_text())["hydra"]
    for key in ("run", "sweep"):
        resolved = OmegaConf.create({"d": conf[key]["dir"]}).d
        assert re.fullmatch(r"(outputs|multirun)/\d{4}-\d{2}-\d{2}/\d{2}-\d{2}-\d{2}-\d{6}", resolved), resolved
