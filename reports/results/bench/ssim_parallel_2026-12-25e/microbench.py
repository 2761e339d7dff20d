"""The SSIM window microbenchmark of README "A `znver3` VM at the current code": the serial 11-tap kernels of
e793d4e against the parallel ones of the working tree, 9 maps at 160x90 float32, 6 rounds alternating which ran
first, medians; outputs compared bit for bit. Run from the repository root:

    git show e793d4e:rawslam_exp/hdr/_photometric_kernels.py > /tmp/pk_serial.py
    PYTHONPATH=/tmp .venv/bin/python reports/results/bench/ssim_parallel_2026-12-25e/microbench.py
"""
import time

import numpy as np
import torch

import pk_serial as S  # e793d4e's serial kernels, written to /tmp as above
from rawslam_exp.hdr import _photometric_kernels as P

torch.set_num_threads(2)
H, W = 90, 160
n = 3 * H * W
rng = np.random.default_rng(0)
xs = rng.random(n).astype(np.float32)
ys = rng.random(n).astype(np.float32)
k = np.exp(-0.5 * ((np.arange(11) - 5) / 1.5) ** 2)
k = (k / k.sum()).astype(np.float32)
g = rng.standard_normal(3 * n).astype(np.float32)
outs = {}
for name, mod in (("serial", S), ("parallel", P)):
    a, b = np.empty(3 * n, np.float32), np.empty(3 * n, np.float32)
    mod.ssim_window_11(xs, ys, k, H, W, a)
    mod.window_filter_adjoint_11(g, k, H, W, b)
    outs[name] = (a, b)
print("bit for bit:", all(np.array_equal(u, v) for u, v in zip(outs["serial"], outs["parallel"])))


def ms_per_call(fn, calls=1000):
    for _ in range(50):
        fn()
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls * 1e3


out = np.empty(3 * n, np.float32)
res = {"serial": [], "parallel": []}
for r in range(6):
    order = (("serial", S), ("parallel", P)) if r % 2 == 0 else (("parallel", P), ("serial", S))
    for name, mod in order:
        res[name].append((ms_per_call(lambda: mod.ssim_window_11(xs, ys, k, H, W, out)),
                          ms_per_call(lambda: mod.window_filter_adjoint_11(g, k, H, W, out))))
for name, rows in res.items():
    f, b = sorted(x[0] for x in rows), sorted(x[1] for x in rows)
    print(f"{name}: ssim_window_11 {f[3]:.4f} ms ({f[0]:.4f}-{f[-1]:.4f}), "
          f"window_filter_adjoint_11 {b[3]:.4f} ms ({b[0]:.4f}-{b[-1]:.4f})")
