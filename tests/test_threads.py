"""The thread setup the package relies on: numba and torch on one OpenMP pool, children given their threads.

Leaving libgomp's spin-then-sleep wait on (``rawslam_exp.threads``) is only safe while numba's OpenMP layer and
torch share one pool: two pools would each keep an idle worker spinning on the cores the other computes on.
A torch or numba build that brought a libgomp with another soname (or Intel's OpenMP) would break that, and
these tests would say so.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rawslam_exp.threads import THREAD_VARS, openmp_wait, thread_env

ROOT = Path(__file__).resolve().parents[1]

NUMBA_REGION = """
import numpy as np
from numba import njit, prange

@njit(parallel=True)
def bump(a):
    for i in prange(a.shape[0]):
        a[i] += 1.0

bump(np.zeros(64))
"""
TORCH_REGION = """
import torch
torch.set_num_threads(2)
x = torch.randn(1 << 20)
(x * 2).sum()
"""


def _gomp_parallel_bindings(first: str, second: str, tmp_path: Path) -> dict[str, str]:
    """Which libgomp file each library's ``GOMP_parallel`` binds to, from glibc's ``LD_DEBUG=bindings`` log
    of a child that runs ``first`` and then ``second``."""
    log = tmp_path / "ld"
    env = {**os.environ, "LD_DEBUG": "bindings", "LD_DEBUG_OUTPUT": str(log), "NUMBA_NUM_THREADS": "2",
           "OMP_NUM_THREADS": "2", "NUMBA_THREADING_LAYER": "omp", "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-c", textwrap.dedent(first) + textwrap.dedent(second)], env=env, check=True,
                   capture_output=True, timeout=300)
    text = "".join(p.read_text(errors="replace") for p in tmp_path.glob("ld.*"))
    found = {}
    for lib, target in re.findall(r"binding file (\S+) \[\d+\] to (\S+) \[\d+\]: normal symbol `GOMP_parallel'",
                                  text):
        for name in ("omppool", "libtorch_cpu"):
            if name in Path(lib).name:
                found[name] = target
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="LD_DEBUG is glibc's dynamic linker")
@pytest.mark.parametrize("order", ["torch_first", "numba_first"])
def test_numba_and_torch_share_one_openmp_runtime_in_either_import_order(order, tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("numba")
    first, second = (TORCH_REGION, NUMBA_REGION) if order == "torch_first" else (NUMBA_REGION, TORCH_REGION)
    found = _gomp_parallel_bindings(first, second, tmp_path)
    assert set(found) == {"omppool", "libtorch_cpu"}, f"no GOMP_parallel binding logged for {found}"
    assert Path(found["omppool"]).resolve() == Path(found["libtorch_cpu"]).resolve(), found


def test_thread_env_sets_the_threads_and_leaves_the_openmp_wait_alone(monkeypatch):
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    monkeypatch.delenv("GOMP_SPINCOUNT", raising=False)
    monkeypatch.setenv("NUMBA_NUM_THREADS", "7")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    with thread_env(1):
        assert {k: os.environ[k] for k in THREAD_VARS} == dict.fromkeys(THREAD_VARS, "1")
        assert openmp_wait() == {"omp_wait_policy": "ACTIVE", "gomp_spincount": ""}
    assert os.environ["NUMBA_NUM_THREADS"] == "7" and "MKL_NUM_THREADS" not in os.environ
    with thread_env(None):
        assert os.environ["NUMBA_NUM_THREADS"] == "7"
