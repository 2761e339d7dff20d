"""``python -m rawslam_exp.report TABLE [--tracking-uri URI] [--experiment NAME] [--sweep NAME] [--out DIR]
[--format tex,md,csv] [--ate ate_rmse_cm|ate_rmse_kf_cm|ate_mean_cm|ate_paper_cm] [--compare-published]
[--data-root DIR]`` (``--compare-published`` shows ``ate_paper_cm`` unless ``--ate`` says otherwise)

``python -m rawslam_exp.report sweep [--sweep-id ID | --latest] [--experiment NAME] [--out DIR]
[--tracking-uri URI]``: the sweep table of one multirun launch (``DIR/sweep.{csv,md,tex,png}``, default
``reports/out/sweeps/<sweep id>/``), the same files the multirun wrote at its end.

TABLE: main, tum, across_models, ablation, ate_per_scene, render_per_scene, ablation_per_scene, mlp, dataset,
stressors, stressors_per_scene, synthetic_ablation, synthetic_ablation_per_scene, gt_mapping, all (every table),
figures (trajectory overlays, exposure-sweep grid, LDR/HDR histograms as PNG), synthetic_study (issue 9: the
synthetic tables, basin curves, paired intervals against vanilla_hdr and Kendall tau in one folder).
``--runs FILE`` builds any of them from a ``report export`` CSV instead of MLflow.

``python -m rawslam_exp.report export --experiment NAME [--experiment NAME …] --out FILE [--tracking-uri URI]``
writes that CSV (``report/export.py``); ``python -m rawslam_exp.report import --runs FILE [--tracking-uri URI]``
logs it back into a store, so a resumed sweep on a new machine skips the runs it holds (``report/import_runs.py``).
"""
from __future__ import annotations

import argparse
import sys

from rawslam_exp.report.build import DEFAULT_EXPERIMENT, DEFAULT_OUT, DEFAULT_URI, FORMATS, run_tables
from rawslam_exp.report.load import ReportError
from rawslam_exp.report.spec import ATE_METRICS, TABLES, SpecError


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m rawslam_exp.report",
                                description="Regenerate the paper's tables (and figures) from MLflow seed runs.")
    p.add_argument("table", choices=[*TABLES, "all", "figures", "synthetic_study", "sweep"], metavar="TABLE",
                   help=f"one of {', '.join(TABLES)}, all, figures, synthetic_study, sweep")
    p.add_argument("--tracking-uri", default=DEFAULT_URI, help=f"MLflow tracking URI (default {DEFAULT_URI})")
    p.add_argument("--runs", default=None, metavar="FILE",
                   help="read the runs from a `report export` CSV instead of --tracking-uri")
    p.add_argument("--experiment", default=None,
                   help=f"experiment name (default {DEFAULT_EXPERIMENT}; with --runs: every experiment in the file)")
    p.add_argument("--sweep", default=None, help="only seed runs tagged rawslam.sweep = NAME (default: every one)")
    p.add_argument("--out", default=None, help=f"output folder (default {DEFAULT_OUT}/; sweep: "
                                                f"{DEFAULT_OUT}/sweeps/<sweep id>/)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--sweep-id", default=None, help="sweep: the launch's rawslam.sweep_id")
    which.add_argument("--latest", action="store_true", help="sweep: the latest launch in the experiment (default)")
    p.add_argument("--format", default=",".join(FORMATS), help="comma-separated subset of tex,md,csv")
    p.add_argument("--ate", default=None, choices=ATE_METRICS,
                   help="which ATE the ATE columns show (default ate_rmse_cm; with --compare-published "
                        "ate_paper_cm, each backbone's own upstream protocol)")
    p.add_argument("--compare-published", action="store_true",
                   help="add the paper's values, deltas and Kendall tau of the row order per metric")
    p.add_argument("--diagnose-experiment", default=None,
                   help="synthetic_study: the experiment of the `diagnose basin` runs (default rawslam-diagnose; "
                        "with --runs: every experiment in the file)")
    p.add_argument("--data-root", default=None,
                   help="scene folders for `dataset` and the histograms of `figures` (default $RAWSLAM_DATA or "
                        "data/rawslam)")
    return p


def main(argv: list[str] | None = None) -> int:
    from rawslam_exp.console import console

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["export"]:
        from rawslam_exp.report.export import main as export_main

        return export_main(argv[1:])
    if argv[:1] == ["import"]:
        from rawslam_exp.report.import_runs import main as import_main

        return import_main(argv[1:])
    args = parser().parse_args(argv)
    if args.runs is None:  # MLflow's defaults; a runs file takes every experiment it holds unless told
        args.experiment = args.experiment or DEFAULT_EXPERIMENT
        args.diagnose_experiment = args.diagnose_experiment or "rawslam-diagnose"
    formats = [f.strip() for f in args.format.split(",") if f.strip()]
    if args.ate is None:  # like with like against published numbers: the backbone's own protocol
        args.ate = "ate_paper_cm" if args.compare_published else "ate_rmse_cm"
    if args.table != "sweep" and (args.sweep_id or args.latest):
        print(f"report {args.table}: --sweep-id/--latest belong to `report sweep`", file=sys.stderr)
        return 2
    try:
        if args.table == "sweep":
            from rawslam_exp.report.sweep import sweep_from_store, to_markdown, write_sweep

            table, _ = sweep_from_store(args.tracking_uri, args.experiment or DEFAULT_EXPERIMENT if args.runs is None
                                        else args.experiment, args.sweep_id, runs_file=args.runs)
            out = args.out or str(DEFAULT_OUT / "sweeps" / table.sweep_id)
            written = {"sweep": write_sweep(table, out)}
            print(to_markdown(table))
        elif args.table == "synthetic_study":
            from rawslam_exp.report.study import build_synthetic_study

            written = {"synthetic_study": build_synthetic_study(
                uri=args.tracking_uri, experiment=args.experiment, diagnose_experiment=args.diagnose_experiment,
                out=args.out or str(DEFAULT_OUT), formats=formats, runs_file=args.runs)}
        elif args.table == "figures" and args.runs is not None:
            raise ReportError("figures read each run's artifacts (trajectories, renders) from MLflow; --runs "
                              "holds params and metrics only: use --tracking-uri")
        elif args.table == "figures":
            from rawslam_exp.report.report_figures import build_figures

            written = {"figures": build_figures(uri=args.tracking_uri, experiment=args.experiment, sweep=args.sweep,
                                                out=args.out or str(DEFAULT_OUT),
                                                data_root=args.data_root)}
        else:
            written = run_tables([args.table], uri=args.tracking_uri, experiment=args.experiment, sweep=args.sweep,
                                 out=args.out or str(DEFAULT_OUT), formats=formats, ate=args.ate,
                                 compare=args.compare_published,
                                 data_root=args.data_root, runs_file=args.runs)
    except (ReportError, SpecError) as exc:
        print(f"report {args.table}: {exc}", file=sys.stderr)  # plain: one unwrapped line
        return 2
    for table, paths in written.items():
        console.print(f"{table}: " + (", ".join(str(p) for p in paths) if paths else "nothing written"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
