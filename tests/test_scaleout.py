"""Scale-out (issue 8): faults on smoke sweeps under the joblib and submitit_local launchers, and a multirun
against a real ``mlflow server`` over HTTP. Every sweep is the real CLI (``python -m rawslam_exp -m …``).

One sweep per launcher carries every fault at once, one case per job (``+case=<name>``, configs written to a
tmp search path so each case has its own seed and fault): ok, an exception inside the backbone, a NaN in
the map, a seed killed mid-run, the tracking server gone while the job logs. It runs on a fresh SQLite file
with the callback's experiment creation switched off, so the first two jobs start together and both create
the experiment (and the schema), and on a fresh ``RAWSLAM_SYNTH_ROOT``, so the same two jobs generate the
same synthetic scene at once. Each test below checks one of those on the sweep's outcome; "nothing lost" is
counted every time: one seed dir per case and, once synced, one MLflow seed record per case.
"""
from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from conftest import clean_env, run_cli

from rawslam_exp.records import rundir

EXPERIMENT = "rawslam-scaleout"
# case → (seed, fault, backbone, extra YAML). Seeds differ so cases sharing a config_hash (fault is not part
# of it) never claim the same seed record.
CASES = {  # the slow monogs case first: it overlaps the four static ones on the other worker
    "nan_map": (4, "nan_map", "monogs", "scene:\n  max_frames: 5\n"),  # a map to poison; frame 3 of 5
    "ok": (0, "none", "static", ""),
    "exception": (1, "backbone_exception", "static", ""),
    "killed": (2, "kill", "static", ""),
    "server_down": (3, "server_down", "static", ""),
}
# Each fault sweep takes 1-3 min on 2 cores: the joblib one runs in the default suite (the faults are tested in CI),
# the submitit_local one is slow.
LAUNCHERS = [pytest.param("rawslam_joblib"),  # in the default suite: the issue wants the fault tests in CI
             pytest.param("rawslam_submitit_local", marks=pytest.mark.slow)]


def write_cases(conf: Path) -> None:
    (conf / "case").mkdir(parents=True, exist_ok=True)
    for name, (seed, fault, backbone, extra) in CASES.items():
        (conf / "case" / f"{name}.yaml").write_text(
            f"# @package _global_\ndefaults:\n  - override /backbone: {backbone}\n"
            f"seeds: [{seed}]\nfault: {fault}\n{extra}")


def sweep_args(tmp: Path, launcher: str, cases: list[str], *extra: str) -> list[str]:
    args = ["-m", f"hydra/launcher={launcher}", f"hydra.searchpath=[file://{tmp / 'conf'}]",
            f"+case={','.join(cases)}", "debug=smoke", f"mlflow.uri=sqlite:///{tmp / 'mlflow.db'}",
            f"mlflow.experiment={EXPERIMENT}", "mlflow.retries=1", "mlflow.retry_wait_s=0.2",
            f"hydra.sweep.dir={tmp / 'multirun' / '${now:%H-%M-%S-%f}'}"]
    if launcher == "rawslam_joblib":
        args.append("hydra.launcher.n_jobs=2")
    return args + list(extra)


def seed_records(db: Path) -> list[dict]:
    """Every seed run of the experiment, straight from the SQLite file (no MLflow client needed)."""
    with sqlite3.connect(db) as con:
        rows = con.execute(
            "SELECT r.run_uuid, r.status FROM runs r JOIN experiments e ON r.experiment_id = e.experiment_id "
            "JOIN tags t ON t.run_uuid = r.run_uuid AND t.key = 'rawslam.role' AND t.value = 'seed' "
            "WHERE e.name = ?", (EXPERIMENT,)).fetchall()
        out = []
        for run_id, status in rows:
            params = dict(con.execute("SELECT key, value FROM params WHERE run_uuid = ?", (run_id,)).fetchall())
            tags = dict(con.execute("SELECT key, value FROM tags WHERE run_uuid = ?", (run_id,)).fetchall())
            out.append({"run_id": run_id, "status": status, "seed": int(params["seed"]),
                        "rawslam.status": tags.get("rawslam.status"), "reason": tags.get("rawslam.failure_reason"),
                        "digest": tags.get("rawslam.scene_digest"), "superseded": tags.get("rawslam.superseded_by")})
    return sorted(out, key=lambda r: (r["seed"], r["run_id"]))


def seed_dirs(root: Path) -> dict[int, list[Path]]:
    out: dict[int, list[Path]] = {}
    for d in sorted(root.glob("multirun/*/*/seed_*")):
        assert (d / "status.json").is_file(), f"{d}: seed dir without status.json"
        out.setdefault(rundir.read_status(d)["seed"], []).append(d)
    return out


def _check(proc, what, expected_rc=0):
    out = proc.stdout + proc.stderr
    assert proc.returncode == expected_rc, f"{what} exited {proc.returncode}:\n{out[-4000:]}"
    return out


@pytest.fixture(scope="module", params=LAUNCHERS)
def fault_sweep(request, tmp_path_factory):
    """The fault sweep, then sync, then a resumed sweep with the faults off. Snapshots after each stage."""
    launcher = request.param
    tmp = tmp_path_factory.mktemp(launcher)
    write_cases(tmp / "conf")
    synth = tmp / "synthetic"  # fresh: the first jobs generate the scene together
    # GIT_DIR to nowhere pins code_version to "unknown": a commit landing in this checkout between the sweep
    # and its resume would change config_hash (by design) and resume would rightly rerun every seed.
    env = clean_env(RAWSLAM_SYNTH_ROOT=str(synth), GIT_DIR=str(tmp / "no-git"))
    first = run_cli(sweep_args(tmp, launcher, list(CASES), "+hydra.callbacks.rawslam.create_experiment=false"),
                    cwd=tmp, env=env, timeout=900)
    # issue 18: every job runs, then the launch exits 1 because seeds crashed (the exception and the kill)
    state = {"tmp": tmp, "launcher": launcher, "synth": synth, "first_out": _check(first, "fault sweep", 1),
             "after_sweep": seed_records(tmp / "mlflow.db"), "dirs_after_sweep": seed_dirs(tmp)}
    sync = run_cli([str(tmp / "multirun"), "--retries", "1", "--retry-wait", "0.2"], cwd=tmp, env=env,
                   module="rawslam_exp.sync", timeout=300)
    state["sync_out"], state["sync_rc"] = sync.stdout + sync.stderr, sync.returncode
    state["after_sync"] = seed_records(tmp / "mlflow.db")
    resumed = run_cli(sweep_args(tmp, launcher, list(CASES), "fault=none"), cwd=tmp, env=env, timeout=900)
    state["resume_out"] = _check(resumed, "resumed sweep")
    state["after_resume"] = seed_records(tmp / "mlflow.db")
    state["dirs_after_resume"] = seed_dirs(tmp)
    return state


def _by_seed(records):
    return {r["seed"]: r for r in records if not r["superseded"]}


def test_sweep_finishes_with_one_seed_dir_per_case_and_nothing_lost(fault_sweep):
    dirs = fault_sweep["dirs_after_sweep"]
    assert sorted(dirs) == sorted(seed for seed, *_ in CASES.values())
    assert all(len(v) == 1 for v in dirs.values())
    assert all(rundir.read_status(d[0])["status"] in ("ok", "failed") for d in dirs.values())  # none "running"
    # all but the server_down seed logged during the sweep; after sync, every case has its record
    assert sorted(r["seed"] for r in fault_sweep["after_sweep"]) == [0, 1, 2, 4]
    ok = json.loads((dirs[0][0] / "metrics.json").read_text())
    assert ok["torch_threads"] == 1  # the preset's env_set reached the seed process
    assert fault_sweep["sync_rc"] == 0, fault_sweep["sync_out"]
    assert sorted(r["seed"] for r in fault_sweep["after_sync"]) == [0, 1, 2, 3, 4]


def test_the_fault_sweep_lists_its_crashed_seeds_and_writes_its_table(fault_sweep):
    out = fault_sweep["first_out"]
    assert "2 seed(s) crashed" in out and "injected fault" in out and "killed by signal 9" in out
    import pandas as pd

    # the first launch's table (the resumed launch wrote its own, later folder); every job agreed on the sweep id
    table = sorted((fault_sweep["tmp"] / "multirun").glob("*/sweep.csv"))[0]
    rows = pd.read_csv(table)
    assert len(rows) == len(CASES) - 1  # one row per job; server_down's seed was not logged during the sweep
    assert "case" in rows.columns and int(rows["n_failed"].sum()) == 3  # exception, kill, nan_map


def test_backbone_exception_is_a_failed_record(fault_sweep):
    rec = _by_seed(fault_sweep["after_sweep"])[1]
    assert (rec["status"], rec["rawslam.status"]) == ("FAILED", "failed")
    assert "injected fault: exception inside the backbone" in rec["reason"]
    d = fault_sweep["dirs_after_sweep"][1][0]
    assert "injected fault" in (d / "traceback.txt").read_text()
    assert (d / "metrics.json").is_file()


def test_nan_in_the_map_is_a_failed_record(fault_sweep):
    rec = _by_seed(fault_sweep["after_sweep"])[4]
    assert (rec["status"], rec["rawslam.status"]) == ("FAILED", "failed")
    assert "non-finite" in rec["reason"]
    metrics = json.loads((fault_sweep["dirs_after_sweep"][4][0] / "metrics.json").read_text())
    assert all(v == v for v in metrics.values())  # NaN is absent, never recorded as a value


def test_killed_seed_is_recorded_then_rerun_on_resume_and_the_others_stay(fault_sweep):
    killed = _by_seed(fault_sweep["after_sweep"])[2]
    assert killed["status"] == "KILLED" and "killed by signal 9" in killed["reason"]
    before, after = _by_seed(fault_sweep["after_sync"]), _by_seed(fault_sweep["after_resume"])
    attempts = [r for r in fault_sweep["after_resume"] if r["seed"] == 2]
    assert len(attempts) == 2 and killed in [{**r, "superseded": None} for r in attempts]
    rerun = next(r for r in attempts if r["run_id"] != killed["run_id"])
    assert (rerun["status"], rerun["rawslam.status"]) == ("FINISHED", "ok")
    for seed in (0, 1, 3, 4):  # finished records (ok and failed) are skipped on resume, not redone
        assert after[seed] == before[seed], seed
    assert len(fault_sweep["dirs_after_resume"][2]) == 2  # the killed attempt's dir is kept beside the rerun
    assert sum(len(v) for v in fault_sweep["dirs_after_resume"].values()) == len(CASES) + 1


def test_server_gone_run_completes_to_its_dir_and_syncs_afterwards(fault_sweep):
    d = fault_sweep["dirs_after_sweep"][3][0]
    status = rundir.read_status(d)
    assert status["status"] == "ok" and (d / "metrics.json").is_file() and (d / "traj_est.txt").is_file()
    assert f"{d}: logged:" in fault_sweep["sync_out"]
    synced = _by_seed(fault_sweep["after_sync"])[3]
    assert (synced["status"], synced["rawslam.status"]) == ("FINISHED", "ok")
    assert rundir.read_status(d)["mlflow_run_id"] == synced["run_id"]


def test_parallel_jobs_create_one_experiment_on_a_fresh_sqlite_file(fault_sweep):
    with sqlite3.connect(fault_sweep["tmp"] / "mlflow.db") as con:
        names = [n for (n,) in con.execute("SELECT name FROM experiments")]
    assert names.count(EXPERIMENT) == 1
    assert len(fault_sweep["after_sync"]) == len(CASES)  # every record landed in that one experiment


def test_parallel_jobs_generate_the_synthetic_scene_once(fault_sweep):
    scenes = [p for p in fault_sweep["synth"].iterdir() if p.is_dir()]
    assert len(scenes) == 1 and scenes[0].name.startswith("standard"), scenes
    scene = scenes[0]
    n = len((scene / "groundtruth.txt").read_text().splitlines())
    assert n > 0 and len(list((scene / "raw").glob("*.dng"))) == n
    assert len(list((scene / "hdr").glob("*.png"))) == n
    # no half-written leftovers of the losing writer
    assert not [p for p in scene.rglob("*") if p.is_file() and (".tmp" in p.name or p.name.startswith("."))]
    digests = {r["digest"] for r in fault_sweep["after_sync"] if r["seed"] != 4}  # 4: max_frames=5
    assert len(digests) == 1


@pytest.mark.slow
def test_submitit_local_multirun_against_a_real_mlflow_server(tmp_path, mlflow_server):
    """Point 2: jobs in submitit processes log over HTTP to a shared server; every seed is recorded."""
    import mlflow

    proc = run_cli(["-m", "hydra/launcher=rawslam_submitit_local", "debug=smoke", "backbone=static",
                    "loss=l1,reinhard", "seeds=[0,1]", f"mlflow.uri={mlflow_server.uri}",
                    f"mlflow.experiment={EXPERIMENT}", f"hydra.sweep.dir={tmp_path / 'multirun'}"],
                   cwd=tmp_path, timeout=900)
    _check(proc, "submitit_local sweep")
    client = mlflow.MlflowClient(mlflow_server.uri)
    exp = client.get_experiment_by_name(EXPERIMENT)
    seeds = client.search_runs([exp.experiment_id], "tags.`rawslam.role` = 'seed'")
    got = sorted((r.data.params["loss"], r.data.params["seed"], r.info.status) for r in seeds)
    assert got == [(loss, s, "FINISHED") for loss in ("l1", "reinhard") for s in ("0", "1")]
    parents = client.search_runs([exp.experiment_id], "tags.`rawslam.role` = 'config'")
    assert sorted(p.data.metrics["n_seeds"] for p in parents) == [2, 2]
    assert len(list((tmp_path / "multirun").glob("*/seed_*/status.json"))) == 4
    assert list((tmp_path / "multirun" / ".submitit").iterdir())  # the jobs really went through submitit
    assert not (tmp_path / "mlflow.db").exists()  # nothing fell back to a local store


# --- default suite: the presets compose as documented, and a job runs inside a joblib (loky) worker ------

def test_launcher_presets_compose(monkeypatch):
    from rawslam_exp.compose import compose

    monkeypatch.delenv("SLURM_CPUS_PER_TASK", raising=False)
    default = compose([], return_hydra_config=True).hydra  # the sweep launcher unless -m names another
    assert default.launcher._target_.endswith("RawslamJoblibLauncher") and default.launcher.n_jobs == -1
    assert default.launcher.threads_per_job is None  # chosen per batch (test_rawslam_joblib_*)
    assert "OMP_NUM_THREADS" not in default.job.env_set  # single runs keep the libraries' default
    basic = compose(["hydra/launcher=basic"], return_hydra_config=True).hydra
    assert basic.launcher._target_.endswith("BasicLauncher")

    local = compose(["hydra/launcher=rawslam_submitit_local"], return_hydra_config=True).hydra
    assert local.launcher._target_.endswith("LocalLauncher") and local.launcher.timeout_min > 60
    assert local.job.env_set.NUMBA_NUM_THREADS == "1"

    slurm = compose(["hydra/launcher=rawslam_submitit_slurm"], return_hydra_config=True).hydra
    la = slurm.launcher
    assert la._target_.endswith("SlurmLauncher")
    assert la.timeout_min >= 12 * 60 and la.gpus_per_node == 1 and la.cpus_per_task >= 1
    assert la.array_parallelism >= 1 and la.max_num_timeout >= 1 and la.signal_delay_s > 0
    assert la.additional_parameters.requeue is True
    assert slurm.job.env_set.OMP_NUM_THREADS == str(la.cpus_per_task)  # threads = allocated CPUs
    monkeypatch.setenv("SLURM_CPUS_PER_TASK", "6")  # what SLURM exports on the node
    assert compose(["hydra/launcher=rawslam_submitit_slurm"],
                   return_hydra_config=True).hydra.job.env_set.NUMBA_NUM_THREADS == "6"


def test_a_job_inside_a_loky_worker_runs_its_seed(tmp_path):
    """joblib's workers report the start method "loky", which a spawned seed process cannot set up: the job
    must spawn its seeds anyway (before the fix every seed under joblib failed with exit code 1)."""
    from joblib import Parallel, delayed

    from rawslam_exp.app import run_job
    from rawslam_exp.compose import compose

    cfg = compose(["debug=smoke", "backbone=static", "seeds=[0]", f"mlflow.uri=sqlite:///{tmp_path / 'm.db'}",
                   "mlflow.retries=1", "mlflow.retry_wait_s=0.2"])
    [summary] = Parallel(n_jobs=2, backend="loky")(
        delayed(run_job)(cfg, job_dir=tmp_path / "job", progress=False) for _ in range(1))
    assert [(s["seed"], s["status"]) for s in summary] == [(0, "ok")], summary
    assert summary[0]["run_id"]
