"""``python -m rawslam_exp.bench <name> [args]``: benchmark dispatcher.

Each entry maps a subcommand to a module with ``main(argv) -> int``; modules are imported lazily so a
missing or broken one only affects its own subcommand.
"""
from __future__ import annotations

import importlib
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
    sys.exit(main())
