"""Write records to MLflow after the fact: run directories that were not logged, and outside trajectories.

    python -m rawslam_exp.sync RUN_DIR… [--tracking-uri URI] [--experiment NAME] [--retries N] [--retry-wait S]
    python -m rawslam_exp.sync log --est EST [--gt GT] --scene S --backbone NAME --dataset D --bitdepth B [...]

``RUN_DIR…`` logs run directories (tracking server down, interrupted log) — idempotently. Each RUN_DIR is a
seed dir, a job dir (``seed_*`` inside) or a multirun dir (searched recursively). The URI and experiment
default to each ``status.json``. Seeds are logged under their configuration's parent run, which is then
recomputed; already logged seeds are left alone. One line per seed dir; the exit status is 1 if any dir could
not be logged (2 for bad arguments).

``log`` records an outside system's trajectory as a seed run in the MLflow record contract's form (the ATE
against ``--gt`` when given, and the failure rule), so the report builders put it into the tables.

The tracking URI option is ``--tracking-uri`` as in ``python -m rawslam_exp.report``; ``--uri`` is kept as an
alias.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rawslam_exp.records.rundir import find_seed_dirs


def _add_tracking_uri(parser: argparse.ArgumentParser, default: str | None, help_text: str) -> None:
    parser.add_argument("--tracking-uri", "--uri", dest="tracking_uri", default=default, help=help_text)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m rawslam_exp.sync", description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", type=Path,
                        help="seed dir, job dir or multirun dir")
    _add_tracking_uri(parser, None, "tracking URI (default: each status.json's mlflow_uri; alias --uri)")
    parser.add_argument("--experiment", default=None, help="experiment (default: each status.json's)")
    parser.add_argument("--retries", type=int, default=3, help="retries per MLflow call (default 3)")
    parser.add_argument("--retry-wait", type=float, default=1.0, help="seconds between retries (default 1)")
    return parser


def build_log_parser() -> argparse.ArgumentParser:
    g = argparse.ArgumentParser(
        prog="python -m rawslam_exp.sync log",
        description="Record an outside system's trajectory as a seed run (MLflow record contract): computes the "
                    "ATE against --gt (when given) and logs the run so the report builders put it into the "
                    "tables. Extra params as KEY=VALUE.")
    g.add_argument("--est", required=True, help="estimated trajectory (TUM format)")
    g.add_argument("--gt", default=None, help="ground-truth trajectory (TUM format), for the ATE")
    g.add_argument("--scene", required=True, help="scene short name, e.g. bottles, fr1_desk")
    g.add_argument("--backbone", required=True, help="recorded system name, e.g. droid_w")
    g.add_argument("--dataset", required=True, choices=("rawslam", "tum", "synthetic"))
    g.add_argument("--bitdepth", required=True, choices=("8", "16"))
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--status", choices=("ok", "failed"), default=None,
                   help="default: the failure rule on the ATE (10 %% of the GT path; 2.5 m for rawslam)")
    _add_tracking_uri(g, "sqlite:///mlflow.db", "tracking URI (default sqlite:///mlflow.db; alias --uri)")
    g.add_argument("--experiment", default="rawslam")
    g.add_argument("--sweep", default="adhoc")
    g.add_argument("--t-max-diff", type=float, default=0.01)
    g.add_argument("params", nargs="*", metavar="KEY=VALUE",
                   help="more params (loss, param, weighting, ssim_term, method …); defaults: loss=l1 "
                        "param=linear weighting=none ssim_term=false method=custom")
    return g


def log_outside(argv: list[str]) -> int:
    """``sync log``: one outside trajectory → one seed run (and its parent)."""
    import numpy as np

    from rawslam_exp.eval.failure import classify_run, failure_threshold_m
    from rawslam_exp.eval.trajectory import ate_from_files, path_length_m, read_trajectory
    from rawslam_exp.records.mlflow_client import RecordError
    from rawslam_exp.records.outside_runs import log_outside_run

    args = build_log_parser().parse_args(argv)
    params = {"dataset": args.dataset, "bitdepth": args.bitdepth, "loss": "l1", "param": "linear",
              "weighting": "none", "ssim_term": "false"}
    for item in args.params:
        if "=" not in item:
            print(f"error: param {item!r}: expected KEY=VALUE", file=sys.stderr)
            return 2
        key, value = item.split("=", 1)
        params[key] = value
    metrics, status, reason = {}, args.status or "ok", None
    try:
        if args.gt:
            r = ate_from_files(args.gt, args.est, t_max_diff=args.t_max_diff)
            metrics.update(ate_rmse_cm=r.rmse_cm, ate_mean_cm=r.mean_cm, n_frames=float(r.n))
            if args.status is None:
                gt_c2w = np.asarray(read_trajectory(args.gt).poses_se3)
                status, reason = classify_run(ate_rmse_m=r.rmse_cm / 100.0, threshold_m=failure_threshold_m(
                    args.dataset, path_length_m(gt_c2w)))
        run_id = log_outside_run(args.est, uri=args.tracking_uri, experiment=args.experiment, scene=args.scene,
                                 backbone=args.backbone, params=params, gt_path=args.gt, metrics=metrics,
                                 seed=args.seed, status=status, reason=reason, sweep=args.sweep)
    except (OSError, ValueError, RecordError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(f"logged run {run_id}: status {status}" + (f" ({reason})" if reason else "")
          + "".join(f"\n{k}: {v!r}" for k, v in metrics.items()))
    return 0


def sync_dirs(argv: list[str]) -> int:
    """``sync RUN_DIR…``: log every seed dir at or below the given dirs that is not logged yet."""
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

    from rawslam_exp.records.job_sync import log_job_seeds

    def report(seed_dir: Path, outcome: str, detail: str) -> None:
        print(f"{seed_dir}: {outcome}: {detail}", flush=True)

    outcomes = log_job_seeds(seed_dirs, uri=args.tracking_uri, experiment=args.experiment, retries=args.retries,
                             retry_wait_s=args.retry_wait, report=report)
    failed = sum(1 for o in outcomes.values() if o == "failed") + bad
    counts = {k: sum(1 for o in outcomes.values() if o == k)
              for k in ("logged", "already logged", "skipped", "failed")}
    print("sync: " + ", ".join(f"{v} {k}" for k, v in counts.items()), flush=True)
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # ``log`` is a command; a run directory literally named ``log`` is passed as ``./log``.
    if argv and argv[0] == "log":
        return log_outside(argv[1:])
    return sync_dirs(argv)


if __name__ == "__main__":
    sys.exit(main())
