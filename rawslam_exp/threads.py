"""The thread variables and core count that the sweep launcher (``hydra_plugins/rawslam_launcher``) and the job
(``app.run_job``, seeds side by side) share: one definition, so the two always split the same cores; and the
spawn context every child process of ours starts from."""
from __future__ import annotations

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
