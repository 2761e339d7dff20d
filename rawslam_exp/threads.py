"""The thread variables and core count that the sweep launcher (``hydra_plugins/rawslam_launcher``) and the job
(``app.run_job``, seeds side by side) share: one definition, so the two always split the same cores."""
from __future__ import annotations

#: the environment variables that fix a process's torch / numba / BLAS threads (read when the libraries start)
THREAD_VARS = ("RAWSLAM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def usable_cores() -> int:
    """The CPUs joblib's ``n_jobs=-1`` counts (cgroup and affinity limits included)."""
    from joblib import cpu_count

    return max(1, int(cpu_count()))
