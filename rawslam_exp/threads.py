"""The thread variables and core count that the sweep launcher (``hydra_plugins/rawslam_launcher``) and the job
(``app.run_job``, seeds side by side) share: one definition, so the two always split the same cores; the
spawn context every child process of ours starts from; and :func:`thread_env`, which gives a child (a seed, a
``diagnose basin --jobs`` worker) its share of the threads.

The OpenMP wait is libgomp's own default, unless the user sets ``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT``, the
joblib launcher's jobs at once would run more threads than cores (it sets ``PASSIVE`` then) or a submitit preset
sets ``PASSIVE``: an idle worker spins for about 300,000 polls (a few ms) before it sleeps, and only 100 when the
process has more OpenMP threads than usable cores. Until 2026-12-25 the package forced ``OMP_WAIT_POLICY=PASSIVE``
everywhere, on the belief that torch and numba each run their own OpenMP pool, whose spinning workers would take
the cores from each other. They share one (``tests/test_threads.py`` checks it, from glibc's
``LD_DEBUG=bindings``). Torch first, as in our processes: torch loads ``libtorch_global_deps.so`` with
``RTLD_GLOBAL``, which puts its bundled ``torch/lib/libgomp.so.1`` in the global scope, and numba's ``omppool``
(which asks for the system's ``libgomp.so.1.0.0`` by file name and so loads that copy too) resolves its GOMP and
thread-count symbols there first; the system copy is left serving a query torch's older copy lacks. Numba first:
torch's ``libgomp.so.1`` matches the soname of the system copy already loaded, so torch uses that one. With
passive waiting, every parallel region paid the sleeping worker's wake-up (48–67 µs in a microbenchmark on the
2-core VMs here), and a SLAM iteration opens about eight (four numba kernels, four torch ops). In ``bench slam``
and ``bench raster`` processes alternated on a quiet VM (``docs/benchmarks.md``, "The OpenMP wait") the spinning
wait was faster in 15 of 17 comparisons at the default size (one ABBA pair 0.99, one interleaved pair a tie) and
in 4 of 4 ABBA pairs at the smoke size (slower in that interleaved pair's smoke rounds), with the same ATE to the
last digit."""
from __future__ import annotations

import os
from contextlib import contextmanager

#: the environment variables that fix a process's torch / numba / BLAS threads (read when the libraries start)
THREAD_VARS = ("RAWSLAM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
#: the OpenMP wait settings (read by libgomp when it loads); unset means libgomp's default, see above
OPENMP_WAIT_VARS = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")


def openmp_wait() -> dict[str, str]:
    """The OpenMP wait settings of this process's environment, as benchmarks record them ("" for unset)."""
    return {key.lower(): os.environ.get(key, "") for key in OPENMP_WAIT_VARS}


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
    """``THREAD_VARS`` set to ``threads`` around a child's start; None: unchanged. The OpenMP wait settings pass
    through as they are: the plans that call this split the thread budget between their children, so a spinning
    worker takes no core another process needs (and a child at one thread has no worker). A user who raises the
    threads past the cores by other means (``engine.threads``, which sets torch's inside the run) should also set
    ``OMP_WAIT_POLICY=PASSIVE``."""
    if threads is None:
        yield
        return
    saved = {k: os.environ.get(k) for k in THREAD_VARS}
    os.environ.update({k: str(threads) for k in THREAD_VARS})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
