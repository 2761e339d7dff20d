"""The thread setup the package relies on: numba and torch on one OpenMP pool, children given their threads.

Leaving libgomp's spin-then-sleep wait on (``rawslam_exp.threads``) is only safe while numba's OpenMP layer and
torch share one pool: two pools would each keep an idle worker spinning on the cores the other computes on.
A torch or numba build that brought a libgomp with another soname (or Intel's OpenMP) would break that, and
these tests would say so.
"""
from __future__ import annotations

import os
import platform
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


#: the symbols that decide which pool a parallel region runs on and how many threads its team has
TEAM_SYMBOL = re.compile(r"GOMP_\w+|omp_(set|get)_num_threads|omp_get_thread_num")
BINDING = re.compile(r"binding file (.+?) \[\d+\] to (.+?) \[\d+\]: normal symbol `(\w+)'")


def _openmp_bindings(first: str, second: str, tmp_path: Path) -> dict[str, dict[str, str]]:
    """{library: {symbol: libgomp file}} for the team symbols of numba's ``omppool`` and of ``libtorch_cpu``,
    from glibc's ``LD_DEBUG=bindings`` log of a child that runs ``first`` and then ``second``."""
    log = tmp_path / "ld"
    env = {**os.environ, "LD_DEBUG": "bindings", "LD_DEBUG_OUTPUT": str(log), "NUMBA_NUM_THREADS": "2",
           "OMP_NUM_THREADS": "2", "NUMBA_THREADING_LAYER": "omp"}
    subprocess.run([sys.executable, "-c", textwrap.dedent(first) + textwrap.dedent(second)], env=env, check=True,
                   capture_output=True, timeout=600, cwd=ROOT)
    text = "".join(p.read_text(errors="replace") for p in tmp_path.glob("ld.*"))
    found: dict[str, dict[str, str]] = {"omppool": {}, "libtorch_cpu": {}}
    for lib, target, symbol in BINDING.findall(text):
        for name in found:
            if name in Path(lib).name and TEAM_SYMBOL.fullmatch(symbol):
                found[name][symbol] = str(Path(target).resolve())
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc",
                    reason="LD_DEBUG is glibc's dynamic linker")
@pytest.mark.parametrize("order", ["torch_first", "numba_first"])
def test_numba_and_torch_share_one_openmp_runtime_in_either_import_order(order, tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("numba")
    first, second = (TORCH_REGION, NUMBA_REGION) if order == "torch_first" else (NUMBA_REGION, TORCH_REGION)
    found = _openmp_bindings(first, second, tmp_path)
    assert "GOMP_parallel" in found["omppool"] and "GOMP_parallel" in found["libtorch_cpu"], found
    files = {*found["omppool"].values(), *found["libtorch_cpu"].values()}
    assert len(files) == 1, f"the team symbols bind to more than one libgomp: {found}"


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


def test_importing_the_package_leaves_the_openmp_wait_to_libgomp():
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    code = ("import os, rawslam_exp, rawslam_exp.app, rawslam_exp.bench.slam, rawslam_exp.bench.raster; "
            "print(repr(os.environ.get('OMP_WAIT_POLICY')), repr(os.environ.get('GOMP_SPINCOUNT')))")
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True,
                         timeout=600, cwd=ROOT).stdout.strip().splitlines()[-1]
    assert out == "None None"
