"""Log run directories that were not logged (tracking server down, interrupted log) — idempotently.

    python -m rawslam_exp.sync RUN_DIR… [--uri URI] [--experiment NAME] [--retries N] [--retry-wait S]

Each RUN_DIR is a seed dir, a job dir (``seed_*`` inside) or a multirun dir (searched recursively). The URI
and experiment default to each ``status.json``. Seeds are logged under their configuration's parent run,
which is then recomputed; already logged seeds are left alone. One line per seed dir; the exit status is 1
if any dir could not be logged (2 for bad arguments).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rawslam_exp.records.rundir import find_seed_dirs


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m rawslam_exp.sync", description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", type=Path,
                        help="seed dir, job dir or multirun dir")
    parser.add_argument("--uri", default=None, help="tracking URI (default: each status.json's mlflow_uri)")
    parser.add_argument("--experiment", default=None, help="experiment (default: each status.json's)")
    parser.add_argument("--retries", type=int, default=3, help="retries per MLflow call (default 3)")
    parser.add_argument("--retry-wait", type=float, default=1.0, help="seconds between retries (default 1)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    seed_dirs: list[Path] = []
    bad = 0
    for root in args.run_dirs:
        if not root.exists():
            print(f"{root}: failed: no such directory")
            bad += 1
            continue
        found = find_seed_dirs(root)
        if not found:
            print(f"{root}: failed: no seed_<s>/status.json at or below it")
            bad += 1
        seed_dirs.extend(d for d in found if d not in seed_dirs)
    if not seed_dirs:
        return 1

    from rawslam_exp.records.mlflow_store import log_job_seeds

    def report(seed_dir: Path, outcome: str, detail: str) -> None:
        print(f"{seed_dir}: {outcome}: {detail}", flush=True)

    outcomes = log_job_seeds(seed_dirs, uri=args.uri, experiment=args.experiment, retries=args.retries,
                             retry_wait_s=args.retry_wait, report=report)
    failed = sum(1 for o in outcomes.values() if o == "failed") + bad
    counts = {k: sum(1 for o in outcomes.values() if o == k)
              for k in ("logged", "already logged", "skipped", "failed")}
    print("sync: " + ", ".join(f"{v} {k}" for k, v in counts.items()), flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
