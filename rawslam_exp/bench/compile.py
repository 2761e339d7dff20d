"""``python -m rawslam_exp.bench compile``: how long a cold numba cache takes to fill (``runner.prepare_kernel_cache``),
in two children at once against one, and that nothing is left to compile afterwards.

What a fresh install, or a new numba or source version, waits for before its first run starts. Each measurement
is a new process on an empty ``NUMBA_CACHE_DIR`` (a temporary folder, removed after); the two ways alternate
within each round so that a slow spell of the VM falls on both. After each fill a second process warms up every
kernel of the dtypes (``fast.warm_up``, ``fused.warm_up``) and counts numba's compile events: a signature the
fill missed, or one lost between the two children, would be compiled there (and the benchmark says so).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from rawslam_exp.console import console

_FILL = ("import sys\nfrom rawslam_exp.runner import prepare_kernel_cache\n"
         "sys.exit(0 if prepare_kernel_cache(tuple(sys.argv[1].split(',')), split=sys.argv[2] == 'split') else 1)\n")
_CHECK = ("import sys\nfrom numba.core import event\nfrom rawslam_exp.engine.render import fast\n"
          "from rawslam_exp.hdr import fused\ndtypes = tuple(sys.argv[1].split(','))\n"
          "with event.install_recorder('numba:compile') as rec:\n"
          "    fast.warm_up(dtypes=dtypes)\n    fused.warm_up(dtypes=dtypes)\n"
          "print(sum(1 for _, e in rec.buffer if e.is_start))\n")
WAYS = ("split", "one")


def fill_once(dtypes: str, way: str) -> dict:
    """One fill of an empty cache for ``dtypes`` ("float32" or "float32,float64") the given way, then the check."""
    with tempfile.TemporaryDirectory(prefix="rawslam-numba-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        env.pop("RAWSLAM_KERNELS_CACHED", None)  # the variable says "already in the cache": not here
        t0 = time.perf_counter()
        fill = subprocess.run([sys.executable, "-c", _FILL, dtypes, way], env=env, capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        if fill.returncode != 0:
            raise SystemExit(f"bench compile: filling the cache ({dtypes}, {way}) failed:\n{fill.stderr[-3000:]}")
        check = subprocess.run([sys.executable, "-c", _CHECK, dtypes], env=env, capture_output=True, text=True)
        if check.returncode != 0:
            raise SystemExit(f"bench compile: the warm-up after the fill failed:\n{check.stderr[-3000:]}")
    return {"dtypes": dtypes, "way": way, "seconds": seconds, "compiled_after": int(check.stdout.split()[-1])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rawslam_exp.bench compile", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float32,float64"],
                    help="dtype sets to fill, each comma-separated (default: float32, then both)")
    ap.add_argument("--rounds", type=int, default=2, help="rounds, each way once per dtype set (default 2)")
    ap.add_argument("--json", help="write the results as JSON here")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    for d in args.dtypes:
        if not set(d.split(",")) <= {"float32", "float64"}:
            ap.error(f"--dtypes {d!r}: float32 and/or float64, comma-separated")
    rows = []
    for rnd in range(args.rounds):
        for way in WAYS if rnd % 2 == 0 else WAYS[::-1]:
            for dtypes in args.dtypes:
                rows.append({"round": rnd, **fill_once(dtypes, way)})
                r = rows[-1]
                console.print(f"round {rnd}: {dtypes:16s} {way:5s} {r['seconds']:6.1f} s, "
                              f"{r['compiled_after']} compiled afterwards")
    summary = {d: {w: statistics.median(r["seconds"] for r in rows if r["dtypes"] == d and r["way"] == w)
                   for w in WAYS} for d in args.dtypes}
    for d, s in summary.items():
        console.print(f"{d}: median {s['split']:.1f} s in two children, {s['one']:.1f} s in one")
    if args.json:
        from rawslam_exp.bench.slam import threads_info

        with open(args.json, "w") as fh:
            json.dump({**threads_info(), "rows": rows, "median_seconds": summary}, fh, indent=2)
    return 0 if all(r["compiled_after"] == 0 for r in rows) else 1
