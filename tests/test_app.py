"""The job level: seeds in child processes, MLflow records in the contract's form, faults, resume, sync."""
import json

import mlflow
import pytest

from rawslam_exp.app import recorded_method, run_job
from rawslam_exp.compose import compose

BASE = ["scene=tum/fr1_rpy_test", "bitdepth=8", "debug=smoke", "scene.max_frames=8"]  # frame 5 is evaluated
CONTRACT_PARAMS = {"backbone", "dataset", "scene", "bitdepth", "loss", "param", "weighting", "ssim_term", "seed",
                   "method", "config_hash"}
CONTRACT_TAGS = {"rawslam.role", "rawslam.status", "rawslam.config_hash", "rawslam.sweep", "rawslam.code_version",
                 "rawslam.scene_digest"}


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return f"sqlite:///{tmp_path_factory.mktemp('mlflow')}/mlflow.db"


def job(store, tmp_path, overrides, name):
    cfg = compose(BASE + [f"mlflow.uri={store}", f"mlflow.experiment={name}", "mlflow.retries=1",
                          "mlflow.retry_wait_s=0.1"] + overrides)
    return run_job(cfg, job_dir=tmp_path / name, progress=False)


def seed_runs(store, name):
    client = mlflow.MlflowClient(store)
    exp = client.get_experiment_by_name(name)
    return client, client.search_runs([exp.experiment_id], "tags.`rawslam.role` = 'seed'")


def test_recorded_method_labels_the_switches_that_differ_from_the_preset():
    # issue 18: no longer "custom"; the label names the preset and what the command line changed
    assert recorded_method(compose(["method=ours_hdr"])) == "ours_hdr"
    assert recorded_method(compose(["method=ours_hdr", "loss=l1"])) == "ours_hdr+loss=l1"
    assert recorded_method(compose(["method=ours_hdr", "ssim_term=false"])) == "ours_hdr+ssim_term=false"


def test_monogs_seed_record_follows_the_contract(store, tmp_path):
    summary = job(store, tmp_path, ["method=ours_ldr", "seeds=[0]"], "contract")
    assert [s["status"] for s in summary] == ["ok"]
    client, runs = seed_runs(store, "contract")
    assert len(runs) == 1
    run = runs[0]
    assert CONTRACT_PARAMS <= set(run.data.params)
    assert CONTRACT_TAGS <= set(run.data.tags)
    assert run.data.params["method"] == "ours_ldr" and run.data.params["ssim_term"] == "true"
    for metric in ("ate_rmse_cm", "ate_mean_cm", "psnr", "ssim", "depth_l1_cm", "depth_l1_all_cm", "fps",
                   "n_frames", "n_keyframes", "n_gaussians"):
        assert metric in run.data.metrics, metric
    assert "lpips" not in run.data.metrics and "rawslam.lpips_unavailable" in run.data.tags
    assert "psnr_mu" not in run.data.metrics  # 8-bit run
    parent_id = run.data.tags["mlflow.parentRunId"]
    parent = client.get_run(parent_id)
    assert parent.data.tags["rawslam.role"] == "config"
    assert parent.data.metrics["n_seeds"] == 1 and parent.data.metrics["n_failed"] == 0
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"traj_est.txt", "traj_gt.txt", "keyframes.txt", "frames.csv", "config.yaml", "status.json"} <= artifacts
    history = client.get_metric_history(run.info.run_id, "frame/iters")
    assert len(history) == 8  # one step per frame


def test_faults_become_failed_records_and_the_job_goes_on(store, tmp_path):
    summary = job(store, tmp_path, ["backbone=static", "seeds=[0]", "fault=backbone_exception"], "faults")
    assert summary[0]["status"] == "failed" and "injected fault" in summary[0]["reason"]
    summary = job(store, tmp_path, ["backbone=static", "seeds=[1]", "fault=kill"], "faults")
    assert summary[0]["status"] == "failed" and "killed by signal 9" in summary[0]["reason"]
    summary = job(store, tmp_path, ["backbone=static", "seeds=[2]"], "faults")
    assert summary[0]["status"] == "ok"
    _, runs = seed_runs(store, "faults")
    by_seed = {r.data.params["seed"]: r for r in runs}
    assert set(by_seed) == {"0", "1", "2"}
    assert by_seed["0"].data.tags["rawslam.status"] == "failed"
    assert by_seed["1"].info.status == "KILLED"  # so resume reruns it
    assert by_seed["2"].data.tags["rawslam.status"] == "ok"
    assert (tmp_path / "faults" / "seed_0" / "traceback.txt").is_file()
    from rawslam_exp.report.load import load_seed_runs

    table_runs = load_seed_runs(store, "faults")  # the killed seed counts as a failure in the tables
    assert sorted(table_runs["status"]) == ["failed", "failed", "ok"]


def test_resume_skips_finished_seeds_and_reruns_killed_ones(store, tmp_path):
    first = job(store, tmp_path, ["backbone=static", "seeds=[0,1]"], "resume")
    assert [s["status"] for s in first] == ["ok", "ok"]
    again = job(store, tmp_path, ["backbone=static", "seeds=[0,1,2]"], "resume")
    assert [s["status"] for s in again] == ["skipped", "skipped", "ok"]
    forced = job(store, tmp_path, ["backbone=static", "seeds=[0]", "resume=false"], "resume")
    assert forced[0]["status"] == "ok" and forced[0]["run_id"] not in {s["run_id"] for s in first}


def test_server_down_completes_and_syncs_later(store, tmp_path):
    from rawslam_exp.sync import main as sync_main

    summary = job(store, tmp_path, ["backbone=static", "seeds=[0]", "fault=server_down"], "down")
    assert summary[0]["status"] == "ok" and summary[0]["run_id"] is None
    seed_dir = tmp_path / "down" / "seed_0"
    status = json.loads((seed_dir / "status.json").read_text())
    assert status["mlflow_run_id"] is None and (seed_dir / "metrics.json").is_file()
    assert sync_main([str(tmp_path / "down")]) == 0
    _, runs = seed_runs(store, "down")
    assert len(runs) == 1 and json.loads((seed_dir / "status.json").read_text())["mlflow_run_id"]
    assert sync_main([str(tmp_path / "down")]) == 0  # idempotent
    assert len(seed_runs(store, "down")[1]) == 1


def test_seed_workers_split_the_thread_budget():
    from rawslam_exp.app import seed_thread_plan, seed_workers_for

    cpu, gpu = compose(["debug=smoke"]), compose(["debug=smoke", "engine.device=cuda"])
    assert seed_workers_for(cpu, 2, budget=2) == 2 and seed_workers_for(cpu, 1, budget=2) == 1
    # seeds that would not fill a last round run in the first one: the cores stay busy to the end
    assert seed_workers_for(cpu, 3, budget=2) == 3 and seed_workers_for(cpu, 4, budget=2) == 2
    assert seed_workers_for(cpu, 5, budget=2) == 3 and seed_workers_for(cpu, 7, budget=4) == 7
    assert seed_thread_plan(3, seed_workers_for(cpu, 3, budget=2), 2) == [1, 1, 1]
    assert seed_thread_plan(5, seed_workers_for(cpu, 5, budget=2), 2) == [1] * 5
    assert seed_workers_for(cpu, 3, budget=1) == 1  # a launcher that gave this job one thread: one at a time
    assert seed_workers_for(gpu, 3, budget=8) == 1  # seeds would share the GPU
    assert seed_workers_for(compose(["debug=smoke", "seed_workers=3"]), 3, budget=2) == 3
    # 3 seeds on 2 threads: the odd one first at both, then two side by side at one each
    assert seed_thread_plan(3, 2, 2) == [2, 1, 1]
    assert seed_thread_plan(2, 2, 2) == [1, 1] and seed_thread_plan(4, 2, 2) == [1, 1, 1, 1]
    assert seed_thread_plan(3, 1, 2) == [2, 2, 2]  # one at a time: the whole budget each
    assert seed_thread_plan(5, 2, 8) == [8, 4, 4, 4, 4] and seed_thread_plan(3, 3, 2) == [1, 1, 1]
    with pytest.raises(ValueError, match="seed_workers"):
        from rawslam_exp.app import validate_config

        validate_config(compose(["debug=smoke", "seed_workers=0"]))


#: seed metrics that are results (not timings or machine load)
RESULT_METRICS = ("ate_rmse_cm", "ate_mean_cm", "ate_rmse_kf_cm", "depth_l1_cm", "depth_l1_all_cm", "n_frames",
                  "n_keyframes", "n_gaussians", "psnr", "ssim")


def _torch_threads(seed_dir):
    line = next(ln for ln in (seed_dir / "env.txt").read_text().splitlines() if ln.startswith("torch_threads"))
    return int(line.split()[1])


def test_seeds_side_by_side_record_what_one_at_a_time_records(store, tmp_path, monkeypatch):
    monkeypatch.setenv("RAWSLAM_THREADS", "2")  # the job's budget, as a launcher sets it
    seeds = ["backbone=static", "seeds=[0,1,2]"]
    side = job(store, tmp_path, [*seeds, "seed_workers=2"], "side_by_side")
    for var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "1")  # the same threads one at a time, so the numbers must agree exactly
    one = job(store, tmp_path, [*seeds, "seed_workers=1"], "one_at_a_time")
    assert [s["seed"] for s in side] == [0, 1, 2] and {s["status"] for s in side + one} == {"ok"}
    assert [_torch_threads(tmp_path / "side_by_side" / f"seed_{k}") for k in range(3)] == [2, 1, 1]
    assert not list((tmp_path / "side_by_side").glob("seed_*/progress.json"))  # removed when each seed ends
    metrics = {name: {r.data.params["seed"]: r.data.metrics for r in seed_runs(store, name)[1]}
               for name in ("side_by_side", "one_at_a_time")}
    for seed in ("0", "1", "2"):  # the static backbone's numbers do not depend on threads or timing
        a, b = metrics["side_by_side"][seed], metrics["one_at_a_time"][seed]
        assert {"ate_rmse_cm", "n_frames"} <= set(a)
        assert {k: a[k] for k in RESULT_METRICS if k in a} == {k: b[k] for k in RESULT_METRICS if k in b}
    killed = job(store, tmp_path, ["backbone=static", "seeds=[5,6]", "fault=kill", "seed_workers=2"], "side_killed")
    assert [s["status"] for s in killed] == ["failed", "failed"]
    assert all("killed by signal 9" in s["reason"] for s in killed)
    assert {r.info.status for r in seed_runs(store, "side_killed")[1]} == {"KILLED"}
