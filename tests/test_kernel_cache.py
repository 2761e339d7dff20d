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
    exitcode_to_give = 0

    def __init__(self, target, args, name):
        self.target, self.args, self.name, self.exitcode = target, args, name, None

    def start(self):
        _FakeProcess.started.append(self)

    def join(self):
        self.exitcode = _FakeProcess.exitcode_to_give


class _FakeContext:
    Process = _FakeProcess


@pytest.fixture
def fake_spawn(monkeypatch):
    import multiprocessing

    monkeypatch.setenv(runner.KERNEL_CACHE_ENV, "")  # nothing prepared; restored after the test
    monkeypatch.setattr(multiprocessing, "get_context", lambda method: _FakeContext)
    _FakeProcess.started, _FakeProcess.exitcode_to_give = [], 0
    return _FakeProcess


def test_the_cache_is_prepared_once_per_dtype_and_inherited_through_the_environment(fake_spawn):
    assert runner.prepare_kernel_cache(("float32",))
    assert [(p.target, p.args) for p in fake_spawn.started] == [(runner._compile_kernels_child, (("float32",),))]
    assert os.environ[runner.KERNEL_CACHE_ENV] == "float32"  # what spawned seeds inherit
    assert runner.prepare_kernel_cache(("torch.float32",))
    assert len(fake_spawn.started) == 1  # already prepared: no second child
    assert runner.prepare_kernel_cache(("float64", "float32"))
    assert fake_spawn.started[-1].args == (("float32", "float64"),) and len(fake_spawn.started) == 2
    assert os.environ[runner.KERNEL_CACHE_ENV] == "float32,float64"


def test_a_failed_child_leaves_the_kernels_to_compile_in_process(fake_spawn):
    fake_spawn.exitcode_to_give = 1
    assert not runner.prepare_kernel_cache(("float32",))
    assert os.environ[runner.KERNEL_CACHE_ENV] == ""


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
