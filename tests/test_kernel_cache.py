"""Runs compute with numba kernels loaded from the cache, never freshly compiled (``runner.prepare_kernel_cache``):
a fresh compile rounds the rasterizer backward's float32 sums differently from the cached code, so a run on a
cold cache used to follow another trajectory than every later run of the same configuration."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from rawslam_exp import runner


class _FakeProcess:
    started: list = []
    exitcodes: dict = {}

    def __init__(self, target, args, name):
        self.target, self.args, self.name, self.exitcode = target, args, name, None

    def start(self):
        _FakeProcess.started.append(self)

    def join(self):
        self.exitcode = _FakeProcess.exitcodes.get(self.name, 0)


class _FakeEvent:
    def __init__(self):
        self.flag = False

    def set(self):
        self.flag = True

    def wait(self):
        assert self.flag, "waited on a forward that was never cached"

    def is_set(self):
        return self.flag


class _FakeContext:
    Process = _FakeProcess
    Event = _FakeEvent


@pytest.fixture
def fake_spawn(monkeypatch):
    import multiprocessing

    from rawslam_exp import threads

    monkeypatch.setenv(runner.KERNEL_CACHE_ENV, "")  # nothing prepared; restored after the test
    monkeypatch.setattr(multiprocessing, "get_context", lambda method: _FakeContext)
    monkeypatch.setattr(threads, "usable_cores", lambda: 2)
    _FakeProcess.started, _FakeProcess.exitcodes = [], {}
    return _FakeProcess


def test_the_cache_is_prepared_once_per_dtype_and_inherited_through_the_environment(fake_spawn):
    assert runner.prepare_kernel_cache(("float32",))
    assert [(p.target, p.args[0]) for p in fake_spawn.started] == [
        (runner._compile_forward_and_mapping_child, ("float32",)),
        (runner._compile_photometric_and_tracking_child, ("float32",))]
    assert fake_spawn.started[0].args[1] is fake_spawn.started[1].args[1]  # one set of "forward cached" events
    assert os.environ[runner.KERNEL_CACHE_ENV] == "float32"  # what spawned seeds inherit
    assert runner.prepare_kernel_cache(("torch.float32",))
    assert len(fake_spawn.started) == 2  # already prepared: no more children
    assert runner.prepare_kernel_cache(("float64", "float32"))
    assert [p.args[0] for p in fake_spawn.started[2:]] == [("float32", "float64")] * 2
    assert os.environ[runner.KERNEL_CACHE_ENV] == "float32,float64"


def test_one_core_compiles_in_one_child(fake_spawn, monkeypatch):
    from rawslam_exp import threads

    monkeypatch.setattr(threads, "usable_cores", lambda: 1)
    assert runner.prepare_kernel_cache(("float32",))
    assert [(p.target, p.args) for p in fake_spawn.started] == [(runner._compile_kernels_child, (("float32",),))]


@pytest.mark.parametrize("failing", ["kernel-cache-mapping", "kernel-cache-tracking"])
def test_a_failed_child_leaves_the_kernels_to_compile_in_process(fake_spawn, failing):
    fake_spawn.exitcodes = {failing: 1}
    assert not runner.prepare_kernel_cache(("float32",))
    assert os.environ[runner.KERNEL_CACHE_ENV] == ""


def test_a_dead_first_child_does_not_leave_the_second_waiting(fake_spawn):
    fake_spawn.exitcodes = {"kernel-cache-mapping": -9}
    assert not runner.prepare_kernel_cache(("float32", "float64"))
    assert all(ev.is_set() for ev in fake_spawn.started[1].args[1])


def _record_warm_ups(monkeypatch):
    """fast.warm_up / fused.warm_up replaced by a log of their calls."""
    from rawslam_exp.engine.render import fast
    from rawslam_exp.hdr import fused

    calls = []
    monkeypatch.setattr(fast, "warm_up", lambda dtypes, paths=fast.WARM_UP_PATHS: calls.append(
        ("fast", tuple(dtypes), tuple(paths))))
    monkeypatch.setattr(fused, "warm_up", lambda dtypes: calls.append(("fused", tuple(dtypes))))
    return calls


class _LoggedEvent(_FakeEvent):
    def __init__(self, name, calls):
        super().__init__()
        self.name, self.calls = name, calls

    def set(self):
        self.calls.append(("set", self.name))
        super().set()

    def wait(self):
        self.calls.append(("wait", self.name))
        super().wait()


def test_only_the_first_child_compiles_the_forward_and_the_second_waits_for_it(monkeypatch):
    """The split's invariant: the forward kernels are compiled by one process only (two processes adding
    signatures of one function to numba's cache index at once can lose one), each dtype's forward announced
    before the other child renders; the photometric kernels need no forward."""
    calls = _record_warm_ups(monkeypatch)
    dtypes = ("float32", "float64")
    events = [_LoggedEvent(d, calls) for d in dtypes]
    runner._compile_forward_and_mapping_child(dtypes, events)
    assert calls == [("fast", ("float32",), ("forward",)), ("set", "float32"),
                     ("fast", ("float64",), ("forward",)), ("set", "float64"),
                     ("fast", dtypes, ("mapping",))]
    calls.clear()
    runner._compile_photometric_and_tracking_child(dtypes, events)
    assert calls == [("fused", dtypes), ("wait", "float32"), ("fast", ("float32",), ("tracking",)),
                     ("wait", "float64"), ("fast", ("float64",), ("tracking",))]


def test_warm_up_names_an_unknown_path():
    from rawslam_exp.engine.render import fast

    with pytest.raises(ValueError, match="backward"):
        fast.warm_up(paths=("backward",))


_GRADS = """
import sys

import numpy as np
import torch
from numba.core import event
from omegaconf import OmegaConf

from rawslam_exp.bench.raster import make_scene
from rawslam_exp.engine.render import rasterize
from rawslam_exp.runner import warm_up_kernels


def main():
    cfg = OmegaConf.create({"engine": {"device": "cpu", "dtype": "float32", "photometric_backward": "kernel",
                                       "rasterizer": "fast"}})
    with event.install_recorder("numba:compile") as rec:
        warm_up_kernels(cfg)
    *inputs, K = make_scene(2000, 96, 64, torch.float32, seed=5)
    leaves = [t.clone().requires_grad_() for t in inputs]
    out = rasterize(*leaves, K, 96, 64, alpha_threshold=1 / 255)
    (out.color.square().sum() + out.depth.sum() + out.alpha.sum()).backward()
    np.savez(sys.argv[1], *[t.grad.numpy() for t in leaves])
    print("compiled in this process:", len(rec.buffer))


if __name__ == "__main__":  # the kernel-cache child is spawned, and spawning imports this file
    main()
"""


@pytest.mark.slow
def test_a_run_on_a_cold_cache_computes_what_a_later_run_computes(tmp_path):
    """Two processes on one cold numba cache: the first (which finds nothing cached) compiles nothing itself and
    gets the second's gradients bit for bit."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba_cache")}
    env.pop(runner.KERNEL_CACHE_ENV, None)
    script = tmp_path / "grads.py"
    script.write_text(_GRADS)
    outs = []
    for name in ("cold", "warm"):
        res = subprocess.run([sys.executable, str(script), str(tmp_path / f"{name}.npz")], env=env,
                             capture_output=True, text=True, timeout=1200)
        assert res.returncode == 0, res.stderr[-3000:]
        assert "compiled in this process: 0" in res.stdout, res.stdout
        outs.append(np.load(tmp_path / f"{name}.npz"))
    assert any((tmp_path / "numba_cache").rglob("*.nbi"))
    for key in outs[0].files:
        np.testing.assert_array_equal(outs[0][key], outs[1][key], err_msg=key)
