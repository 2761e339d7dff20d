"""``python -m rawslam_exp.eval ate --gt FILE --est FILE [...]``: standalone ATE.

(Recording an outside trajectory in MLflow is ``python -m rawslam_exp.sync log``: the layer that writes records.)

Defaults equal ``evo_ape tum GT EST -a``: TUM files, nearest-timestamp association within 0.01 s, SE(3)
Umeyama alignment without scale, translation part. Prints ``ate_rmse_cm: <value>`` first, then the other
evo statistics. Bad input (missing file, malformed line, nothing associates) → one line on stderr naming the
file, exit status 2.
"""
from __future__ import annotations

import argparse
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
    return p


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
    return 2  # unreachable: argparse rejects unknown commands


if __name__ == "__main__":
    sys.exit(main())
