"""The default sweep launcher: hydra-joblib-launcher, with the thread count per job chosen from the batch.

Written here because the plugin fixes threads nowhere and a yaml ``env_set`` cannot know how many jobs a batch
has: N jobs at one thread each keep N cores busy (``bench sweep``: 1.5× the runs per minute of one job at a
time on 2 cores), but a one-job sweep at one thread would leave the other cores idle. So each batch runs
``workers = min(n_jobs, len(batch))`` jobs at once with ``cores // workers`` torch / numba threads each, set
through ``hydra.job.env_set`` overrides of each job (the seed processes a job spawns inherit the variables;
the job's ``app.run_job`` reads ``RAWSLAM_THREADS`` as its budget for running seeds side by side). Single runs
(no ``-m``) never reach a launcher and keep the libraries' default (all cores).

``hydra.launcher.threads_per_job`` (or ``hydra.job.env_set.RAWSLAM_THREADS``) overrides the choice; any other
``env_set`` key the user set on the command line is kept.
"""
# no `from __future__ import annotations`: Hydra's plugin scan imports this module without registering it in
# sys.modules, and a dataclass with string annotations then cannot resolve them
import logging
import os
from dataclasses import dataclass
from typing import Any, Optional, Sequence

from hydra.core.config_store import ConfigStore
from hydra.core.utils import JobReturn
from hydra_plugins.hydra_joblib_launcher.config import JobLibLauncherConf
from hydra_plugins.hydra_joblib_launcher.joblib_launcher import JoblibLauncher

from rawslam_exp.threads import THREAD_VARS, usable_cores

log = logging.getLogger(__name__)


def workers_for(n_jobs: Optional[int], n_batch: int, cores: int) -> int:
    """Concurrent jobs: joblib's meaning of ``n_jobs`` (−1 all cores, −2 all but one, None one), capped by the
    batch."""
    if n_jobs is None or n_jobs == 0:
        n = 1
    elif n_jobs < 0:
        n = max(1, cores + 1 + int(n_jobs))
    else:
        n = int(n_jobs)
    return max(1, min(n, n_batch))


def threads_for(workers: int, cores: int) -> int:
    return max(1, cores // workers)


@dataclass
class RawslamJoblibLauncherConf(JobLibLauncherConf):
    _target_: str = "hydra_plugins.rawslam_launcher.rawslam_joblib_launcher.RawslamJoblibLauncher"
    # torch / numba threads per job; null: usable cores // concurrent jobs of the batch
    threads_per_job: Optional[int] = None


# the schema's name differs from the yaml preset's (conf/hydra/launcher/rawslam_joblib.yaml lists it in its
# defaults, and a preset named like its schema would include itself)
ConfigStore.instance().store(group="hydra/launcher", name="rawslam_joblib_schema", node=RawslamJoblibLauncherConf,
                             provider="rawslam_exp")


class RawslamJoblibLauncher(JoblibLauncher):
    def __init__(self, threads_per_job: Optional[int] = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.threads_per_job = threads_per_job

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        assert self.config is not None
        cores = usable_cores()
        workers = workers_for(self.joblib.get("n_jobs", -1), len(job_overrides), cores)
        user_env = self.config.hydra.job.env_set  # the command line's hydra.job.env_set.* (each job gets them)
        if self.threads_per_job:
            threads = int(self.threads_per_job)
        elif "RAWSLAM_THREADS" in user_env:  # hydra.job.env_set.RAWSLAM_THREADS=4 sets them all
            threads = int(user_env["RAWSLAM_THREADS"])
        else:
            threads = threads_for(workers, cores)
        env = {key: str(threads) for key in THREAD_VARS if key not in user_env}
        # the most threads a job's libraries will start, a user's own OMP_/NUMBA_NUM_THREADS included
        job_threads = max([threads, *(int(user_env[k]) for k in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")
                                      if str(user_env.get(k, "")).isdigit())])
        if "OMP_WAIT_POLICY" not in user_env and "OMP_WAIT_POLICY" not in os.environ and workers * job_threads > cores:
            # more threads than cores across the jobs at once: an idle worker's spin would take a core another
            # job computes on (libgomp throttles its spin only against its own process's threads)
            env["OMP_WAIT_POLICY"] = "PASSIVE"
        # as overrides of each job: every job's config is composed anew from its overrides (the plugin's
        # load_sweep_config), so a change to this launcher's config would not reach it
        extra = [f"++hydra.job.env_set.{key}={value}" for key, value in env.items()]
        self.joblib["n_jobs"] = workers
        log.info("rawslam_joblib: %d jobs, %d at once, %d thread(s) each (%d usable cores)", len(job_overrides),
                 workers, threads, cores)
        return super().launch([[*overrides, *extra] for overrides in job_overrides], initial_job_idx)
