"""``python -m rawslam_exp.bench <name> [args]``: benchmark dispatcher.

Each entry maps a subcommand to a module with ``main(argv) -> int``; modules are imported lazily so a
missing or broken one only affects its own subcommand.
"""
from __future__ import annotations

import importlib
import os
import sys

BENCHMARKS = {
    "compile": "rawslam_exp.bench.compile",
    "kernels": "rawslam_exp.bench.kernels",
    "raster": "rawslam_exp.bench.raster",
    "slam": "rawslam_exp.bench.slam",
    "sweep": "rawslam_exp.bench.sweep",
}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in BENCHMARKS:
        print(f"usage: python -m rawslam_exp.bench {{{','.join(BENCHMARKS)}}} [args]", file=sys.stderr)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    try:
        mod = importlib.import_module(BENCHMARKS[argv[0]])
    except ModuleNotFoundError as exc:
        print(f"benchmark {argv[0]!r}: module {BENCHMARKS[argv[0]]} not available ({exc})", file=sys.stderr)
        return 2
    return int(mod.main(argv[1:]) or 0)


if __name__ == "__main__":
    # torch and numba each bring an OpenMP runtime; with the default (spinning) wait policy the idle
    # threads of one steal the two cores from the other, which doubles the rasterizer's time here.
    # Must be set before torch is imported; an explicit setting by the user wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    sys.exit(main())
