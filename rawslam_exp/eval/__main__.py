"""``python -m rawslam_exp.eval ate --gt FILE --est FILE [...]``: standalone ATE; ``… log``: record an outside run.

Defaults equal ``evo_ape tum GT EST -a``: TUM files, nearest-timestamp association within 0.01 s, SE(3)
Umeyama alignment without scale, translation part. Prints ``ate_rmse_cm: <value>`` first, then the other
evo statistics. Bad input (missing file, malformed line, nothing associates) → one line on stderr naming the
file, exit status 2.
"""
from __future__ import annotations

import argparse

import numpy as np
import sys

from rawslam_exp.eval.trajectory import ALIGN_CHOICES, FORMAT_CHOICES


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m rawslam_exp.eval", description="Standalone evaluation.")
    sub = p.add_subparsers(dest="command", required=True)
    a = sub.add_parser("ate", help="ATE RMSE between a ground-truth and an estimated trajectory (evo)",
                       description="Defaults match `evo_ape tum GT EST -a`.")
    a.add_argument("--gt", required=True, help="ground-truth trajectory file")
    a.add_argument("--est", required=True, help="estimated trajectory file")
    a.add_argument("--format", choices=FORMAT_CHOICES, default="tum",
                   help="format of both files (tum: 'timestamp tx ty tz qx qy qz qw'; rawslam: groundtruth.txt)")
    a.add_argument("--gt-format", choices=FORMAT_CHOICES, default=None, help="overrides --format for --gt")
    a.add_argument("--est-format", choices=FORMAT_CHOICES, default=None, help="overrides --format for --est")
    a.add_argument("--align", choices=ALIGN_CHOICES, default="se3",
                   help="Umeyama alignment: se3 (RGB-D, default), sim3 (monocular, with scale), none")
    a.add_argument("--t-max-diff", type=float, default=0.01,
                   help="max timestamp difference (s) for associating poses (evo_ape default 0.01)")
    g = sub.add_parser("log", help="record an outside system's trajectory as a seed run (MLflow record contract)",
                       description="Computes the ATE against --gt (when given) and logs the run so the report "
                                   "builders put it into the tables. Extra params as KEY=VALUE.")
    g.add_argument("--est", required=True, help="estimated trajectory (TUM format)")
    g.add_argument("--gt", default=None, help="ground-truth trajectory (TUM format), for the ATE")
    g.add_argument("--scene", required=True, help="scene short name, e.g. bottles, fr1_desk")
    g.add_argument("--backbone", required=True, help="recorded system name, e.g. droid_w")
    g.add_argument("--dataset", required=True, choices=("rawslam", "tum", "synthetic"))
    g.add_argument("--bitdepth", required=True, choices=("8", "16"))
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--status", choices=("ok", "failed"), default=None,
                   help="default: the failure rule on the ATE (10 %% of the GT path; 2.5 m for rawslam)")
    g.add_argument("--uri", default="sqlite:///mlflow.db")
    g.add_argument("--experiment", default="rawslam")
    g.add_argument("--sweep", default="adhoc")
    g.add_argument("--t-max-diff", type=float, default=0.01)
    g.add_argument("params", nargs="*", metavar="KEY=VALUE",
                   help="more params (loss, param, weighting, ssim_term, method …); defaults: loss=l1 "
                        "param=linear weighting=none ssim_term=false method=custom")
    return p


def _log(args) -> int:
    from rawslam_exp.eval.failure import classify_run, failure_threshold_m
    from rawslam_exp.eval.trajectory import ate_from_files, path_length_m, read_trajectory
    from rawslam_exp.records.mlflow_store import RecordError, log_outside_run  # the CLI layer may record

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
        run_id = log_outside_run(args.est, uri=args.uri, experiment=args.experiment, scene=args.scene,
                                 backbone=args.backbone, params=params, gt_path=args.gt, metrics=metrics,
                                 seed=args.seed, status=status, reason=reason, sweep=args.sweep)
    except (OSError, ValueError, RecordError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(f"logged run {run_id}: status {status}" + (f" ({reason})" if reason else "")
          + "".join(f"\n{k}: {v!r}" for k, v in metrics.items()))
    return 0


def _ate(args) -> int:
    from rawslam_exp.eval.trajectory import ate_from_files

    try:
        r = ate_from_files(args.gt, args.est, gt_format=args.gt_format or args.format,
                           est_format=args.est_format or args.format, align=args.align, t_max_diff=args.t_max_diff)
    except (OSError, ValueError) as exc:
        # One line: messages from the readers already name the file.
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    # repr keeps every digit, so the value compares exactly with evo's.
    print(f"ate_rmse_cm: {r.rmse_cm!r}")
    print(f"ate_mean_cm: {r.mean_cm!r}")
    print(f"ate_median_cm: {r.median_cm!r}")
    print(f"ate_std_cm: {r.std_cm!r}")
    print(f"ate_min_cm: {r.min_cm!r}")
    print(f"ate_max_cm: {r.max_cm!r}")
    print(f"ate_sse_m2: {r.sse!r}")
    print(f"n: {r.n}")
    print(f"align: {r.align}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "ate":
        return _ate(args)
    if args.command == "log":
        return _log(args)
    return 2  # unreachable: argparse rejects unknown commands


if __name__ == "__main__":
    sys.exit(main())
