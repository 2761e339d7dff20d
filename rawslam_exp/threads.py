"""The thread variables and core count that the sweep launcher (``hydra_plugins/rawslam_launcher``) and the job
(``app.run_job``, seeds side by side) share: one definition, so the two always split the same cores; the
spawn context every child process of ours starts from; and :func:`thread_env`, which gives a child (a seed, a
``diagnose basin --jobs`` worker) its share of the threads."""
from __future__ import annotations

import os
from contextlib import contextmanager

#: the environment variables that fix a process's torch / numba / BLAS threads (read when the libraries start)
THREAD_VARS = ("RAWSLAM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def usable_cores() -> int:
    """The CPUs joblib's ``n_jobs=-1`` counts (cgroup and affinity limits included)."""
    from joblib import cpu_count

    return max(1, int(cpu_count()))


def spawn_context():
    """multiprocessing's ``spawn`` context, safe inside a joblib (loky) worker too.

    There the global start method is ``loky``, which a spawned child is told to set and cannot (``ValueError:
    cannot find context for 'loky'``): the child dies before it runs anything. So the global method is reset to
    ``spawn`` first, as ``app.run_job`` did for its seeds alone; the raw-decode pool and the kernel-cache child
    broke in sweeps without it."""
    import multiprocessing as mp

    if mp.get_start_method(allow_none=True) not in (None, *mp.get_all_start_methods()):
        mp.set_start_method("spawn", force=True)
    return mp.get_context("spawn")


@contextmanager
def thread_env(threads: int | None):
    """``THREAD_VARS`` (and a passive OpenMP wait) set to ``threads`` around a child's start; None: unchanged."""
    if threads is None:
        yield
        return
    keys = (*THREAD_VARS, "OMP_WAIT_POLICY")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update({k: str(threads) for k in THREAD_VARS}, OMP_WAIT_POLICY="PASSIVE")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
