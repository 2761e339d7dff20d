"""``python -m rawslam_exp.data {extract,verify,synth}``: scene-folder tools.

Exit codes: 0 done / verified; 1 some frame failed or verification found problems (each listed by file);
2 the scene folder, ``groundtruth.txt`` or an argument is wrong (one line naming it).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_OK, EXIT_PROBLEMS, EXIT_USAGE = 0, 1, 2


def _err(msg: str) -> None:
    print(f"error: {msg}", file=sys.stderr)


def _list_problems(problems: list[str]) -> None:
    for p in problems:
        print(f"  {p}", file=sys.stderr)


def _cmd_extract(args) -> int:
    from rawslam_exp.data.raw import extract_scene

    if args.workers is not None and args.workers < 1:
        _err(f"--workers: expected ≥ 1, got {args.workers}")
        return EXIT_USAGE
    try:
        report = extract_scene(args.scene_dir, force=args.force, workers=args.workers,
                               ldr_extraction=args.ldr_extraction, progress=not args.no_progress)
    except (FileNotFoundError, ValueError) as exc:
        _err(str(exc))
        return EXIT_USAGE
    print(report.summary())
    if report.errors:
        print(f"{len(report.errors)} frame(s) failed:", file=sys.stderr)
        _list_problems(report.errors)
    if report.problems:
        print(f"verification: {len(report.problems)} problem(s):", file=sys.stderr)
        _list_problems(report.problems)
    if report.ok:
        print(f"verified: {report.n_frames} frames in hdr/ (uint16) and ldr/ (uint8)")
        return EXIT_OK
    return EXIT_PROBLEMS


def _cmd_verify(args) -> int:
    from rawslam_exp.data.raw import verify_scene

    try:
        problems = verify_scene(args.scene_dir)
    except (FileNotFoundError, ValueError) as exc:
        _err(str(exc))
        return EXIT_USAGE
    if problems:
        print(f"{args.scene_dir}: verification failed, {len(problems)} problem(s):", file=sys.stderr)
        _list_problems(problems)
        return EXIT_PROBLEMS
    print(f"{args.scene_dir}: verified (every frame in groundtruth.txt is in hdr/ as uint16 and ldr/ as uint8, "
          f"same size)")
    return EXIT_OK


def _cmd_synth(args) -> int:
    try:  # imported only when asked for: the generator is heavier than extract/verify
        from rawslam_exp.data.synth import generate_scene
    except ImportError as exc:
        _err(f"synthetic scene generator unavailable: {exc}")
        return EXIT_USAGE

    kw = {k: v for k, v in dict(frames=args.frames, width=args.width, height=args.height, seed=args.seed).items()
          if v is not None}
    try:
        generate_scene(args.preset, Path(args.out), **kw)
    except (KeyError, ValueError, FileExistsError) as exc:
        _err(str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc))
        return EXIT_USAGE
    print(f"{args.out}: synthetic scene '{args.preset}' written")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m rawslam_exp.data", description="Scene-folder tools (RawSLAM release format).",
        epilog="exit codes: 0 ok; 1 frames failed or verification problems (each listed by file); "
               "2 missing scene folder / groundtruth.txt or a bad argument")
    sub = ap.add_subparsers(dest="command", required=True)

    ex = sub.add_parser("extract", help="decode raw/*.dng into hdr/ (16-bit linear) and ldr/ (8-bit), then verify")
    ex.add_argument("scene_dir", type=Path)
    ex.add_argument("--force", action="store_true", help="rewrite frames that are already extracted")
    ex.add_argument("--workers", type=int, default=None, help="worker processes (default: all CPU cores)")
    ex.add_argument("--ldr-extraction", choices=["paper_isp", "same_scaling"], default="paper_isp",
                    help="LDR stream: paper_isp (default; rawpy's auto-brightness on, as a camera ISP) or "
                         "same_scaling (the HDR stream's scaling; only curve and quantisation differ). Recorded "
                         "in extraction.json; a folder extracted otherwise is decoded again")
    ex.add_argument("--no-progress", action="store_true", help="no progress bar")
    ex.set_defaults(func=_cmd_extract)

    ve = sub.add_parser("verify", help="check hdr/ and ldr/ against groundtruth.txt and my_dataset.yaml")
    ve.add_argument("scene_dir", type=Path)
    ve.set_defaults(func=_cmd_verify)

    sy = sub.add_parser("synth", help="generate a synthetic scene folder (RawSLAM format) at --out")
    sy.add_argument("preset", help="standard | sunlit_window | dark_candles | high_contrast")
    sy.add_argument("--out", required=True, help="the scene folder to create (DIR/raw/…, DIR/groundtruth.txt)")
    sy.add_argument("--frames", type=int)
    sy.add_argument("--width", type=int)
    sy.add_argument("--height", type=int)
    sy.add_argument("--seed", type=int)
    sy.set_defaults(func=_cmd_synth)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
