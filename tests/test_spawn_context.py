"""Our child processes start inside joblib's loky workers too (sweeps run on ``rawslam_joblib``): there the global
start method is ``loky``, which a spawned child is told to set and cannot, so ``threads.spawn_context`` resets it."""
from __future__ import annotations

from joblib.externals.loky import ProcessPoolExecutor


def _child() -> None:
    pass


def _start_a_child(use_spawn_context: bool) -> int:
    import multiprocessing as mp

    from rawslam_exp.threads import spawn_context

    ctx = spawn_context() if use_spawn_context else mp.get_context("spawn")
    proc = ctx.Process(target=_child)
    proc.start()
    proc.join(120)
    return proc.exitcode


def _in_a_fresh_loky_worker(use_spawn_context: bool) -> int:
    with ProcessPoolExecutor(max_workers=1) as pool:  # not the reusable executor: no worker another test reset
        return pool.submit(_start_a_child, use_spawn_context).result(timeout=300)


def test_a_child_spawned_inside_a_loky_worker_runs():
    assert _in_a_fresh_loky_worker(True) == 0
    # the plain spawn context: the child dies setting start method 'loky' (why the helper exists)
    assert _in_a_fresh_loky_worker(False) != 0
