"""The default sweep launcher (hydra_plugins/rawslam_launcher): jobs in parallel, the cores split between them."""
from __future__ import annotations

from pathlib import Path

import pytest
from conftest import clean_env, run_cli
from hydra_plugins.hydra_joblib_launcher.joblib_launcher import JoblibLauncher
from hydra_plugins.rawslam_launcher import rawslam_joblib_launcher as rl
from omegaconf import OmegaConf


def test_workers_follow_joblib_n_jobs_capped_by_the_batch():
    assert rl.workers_for(-1, 8, cores=2) == 2
    assert rl.workers_for(-1, 1, cores=2) == 1  # a one-job sweep: one worker
    assert rl.workers_for(-2, 8, cores=4) == 3  # joblib: all but one
    assert rl.workers_for(3, 8, cores=2) == 3  # an explicit n_jobs is kept (oversubscribing is the user's call)
    assert rl.workers_for(None, 8, cores=2) == 1
    assert [rl.threads_for(w, 2) for w in (1, 2, 3)] == [2, 1, 1]
    assert rl.threads_for(2, 16) == 8


def _launch(monkeypatch, n_batch: int, cores: int, env_set: dict | None = None, **launcher_kw):
    """Run the launcher's launch() with joblib's own launch replaced: what it hands joblib."""
    seen = {}

    def fake_launch(self, job_overrides, initial_job_idx):
        seen["overrides"] = [list(o) for o in job_overrides]
        seen["n_jobs"] = self.joblib["n_jobs"]
        return []

    monkeypatch.setattr(JoblibLauncher, "launch", fake_launch)
    monkeypatch.setattr(rl, "usable_cores", lambda: cores)
    launcher = rl.RawslamJoblibLauncher(n_jobs=-1, pre_dispatch="n_jobs", **launcher_kw)
    launcher.setup(hydra_context=None, task_function=None,
                   config=OmegaConf.create({"hydra": {"job": {"env_set": dict(env_set or {})}}}))
    launcher.launch([[f"loss=l{i}"] for i in range(n_batch)], 0)
    # every job keeps its own overrides and gets the same env_set overrides after them
    assert [o[0] for o in seen["overrides"]] == [f"loss=l{i}" for i in range(n_batch)]
    extras = {tuple(o[1:]) for o in seen["overrides"]}
    assert len(extras) == 1
    prefix = "++hydra.job.env_set."
    seen["env"] = {**(env_set or {}), **dict(e[len(prefix):].split("=", 1) for e in extras.pop())}
    return seen


def test_threads_are_the_cores_split_between_the_jobs_that_run_at_once(monkeypatch):
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)  # the shell's own setting would be left alone
    eight = _launch(monkeypatch, 8, cores=2)
    assert eight["n_jobs"] == 2
    assert {k: eight["env"][k] for k in rl.THREAD_VARS} == dict.fromkeys(rl.THREAD_VARS, "1")
    assert "OMP_WAIT_POLICY" not in eight["env"]   # two jobs at one thread: no worker to spin
    one = _launch(monkeypatch, 1, cores=2)
    assert one["n_jobs"] == 1 and one["env"]["NUMBA_NUM_THREADS"] == "2"  # one job keeps both cores
    wide = _launch(monkeypatch, 3, cores=16)
    assert wide["n_jobs"] == 3 and wide["env"]["OMP_NUM_THREADS"] == "5"


def test_threads_set_by_the_user_win(monkeypatch):
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)  # the shell's own setting would be left alone
    knob = _launch(monkeypatch, 8, cores=2, threads_per_job=3)
    assert knob["env"]["NUMBA_NUM_THREADS"] == "3" and knob["n_jobs"] == 2
    assert knob["env"]["OMP_WAIT_POLICY"] == "PASSIVE"   # 6 threads on 2 cores: idle workers must not spin
    fits = _launch(monkeypatch, 2, cores=4, threads_per_job=2)
    assert "OMP_WAIT_POLICY" not in fits["env"]           # 4 threads on 4 cores: libgomp's default wait
    own = _launch(monkeypatch, 8, cores=2, env_set={"OMP_NUM_THREADS": "2"})
    assert own["env"]["OMP_WAIT_POLICY"] == "PASSIVE"     # the user's 2 torch threads per job, 2 jobs, 2 cores
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")        # the shell's setting reaches the jobs: left alone
    assert "OMP_WAIT_POLICY" not in _launch(monkeypatch, 8, cores=2, threads_per_job=3)["env"]
    one_var = _launch(monkeypatch, 8, cores=2, env_set={"RAWSLAM_THREADS": "4"})
    assert {k: one_var["env"][k] for k in rl.THREAD_VARS} == dict.fromkeys(rl.THREAD_VARS, "4")
    kept = _launch(monkeypatch, 8, cores=2, env_set={"OMP_WAIT_POLICY": "ACTIVE", "MKL_NUM_THREADS": "2"})
    assert kept["env"]["OMP_WAIT_POLICY"] == "ACTIVE" and kept["env"]["MKL_NUM_THREADS"] == "2"
    assert kept["env"]["OMP_NUM_THREADS"] == "1"


def _seed_threads(sweep_dir: Path) -> list[int]:
    """torch_threads as each seed process recorded it (env.txt), job by job."""
    out = []
    for env_txt in sorted(sweep_dir.glob("*/seed_*/env.txt")):
        line = next(ln for ln in env_txt.read_text().splitlines() if ln.startswith("torch_threads"))
        out.append(int(line.split()[1]))
    return out


@pytest.mark.parametrize("losses,n_jobs", [("l1,reinhard", 2), ("l1", 1)])
def test_a_default_sweep_gives_each_job_its_share_of_the_cores(tmp_path, losses, n_jobs):
    """The real CLI with no launcher named: each job's config carries its thread share (loky limits its workers'
    threads on its own, so the seeds' thread count alone would not show that the share reached the job), and
    the job's two seeds run one after another when the share is one thread."""
    sweep_dir = tmp_path / "multirun"
    proc = run_cli(["-m", f"loss={losses}", "debug=smoke", "backbone=static", "seeds=[0,1]",
                    f"mlflow.uri=sqlite:///{tmp_path / 'mlflow.db'}", f"hydra.sweep.dir={sweep_dir}"],
                   cwd=tmp_path, env=clean_env(), timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    cores = rl.usable_cores()
    share = rl.threads_for(min(n_jobs, cores), cores)
    for job in sorted(sweep_dir.glob("[0-9]*")):
        env_set = OmegaConf.load(job / ".hydra" / "hydra.yaml").hydra.job.env_set
        assert {k: env_set[k] for k in rl.THREAD_VARS} == dict.fromkeys(rl.THREAD_VARS, str(share))
        side_by_side = "2 at a time" in (job / "__main__.log").read_text()
        assert side_by_side == (share >= 2)  # seed_workers follows the job's share
    assert _seed_threads(sweep_dir) == ([1, 1] if share >= 2 else [share] * 2) * n_jobs
