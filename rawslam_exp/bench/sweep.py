"""``python -m rawslam_exp.bench sweep``: sweep throughput, basic launcher vs joblib, in one invocation.

    python -m rawslam_exp.bench sweep [--backbone static|monogs] [--jobs 2] [--repeats 1] [--json OUT]

The same 8-job smoke sweep (``debug=smoke seeds=[0] loss=l1,reinhard param=linear,log
weighting=none,scharr``, one seed each) runs as ``python -m rawslam_exp -m …`` subprocesses: once with
Hydra's basic launcher (jobs one after another, each seed with the libraries' default thread count, i.e. all
cores) and once with ``hydra/launcher=rawslam_joblib hydra.launcher.n_jobs=N`` (one thread per job). Each
sweep gets its own temporary directory and SQLite store (a copy of one pre-migrated database: schema creation
is a one-off cost of a new store, not of a sweep). The scene is generated and decoded once beforehand, so
neither sweep pays for it. ``--repeats`` alternates the order (basic first, then joblib first, …) so a change
in the machine's load hits both; the ratio uses the median walls.

``backbone=static`` (default) is dominated by what every run pays regardless of the SLAM work (interpreter
and library start-up of the seed process, evaluation, figures, MLflow logging); ``--backbone monogs`` adds the
tracking and mapping work (about 30 s per run here; 8 runs take several minutes per launcher).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SWEEP = ["debug=smoke", "seeds=[0]", "loss=l1,reinhard", "param=linear,log", "weighting=none,scharr"]
N_RUNS = 8
GOAL_RATIO = 1.7


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m rawslam_exp.bench sweep", description=__doc__.split("\n")[0])
    p.add_argument("--backbone", default="static", choices=["static", "monogs"],
                   help="backbone of the 8 runs (default static: seconds per run; monogs: ~30 s per run)")
    p.add_argument("--jobs", type=int, default=2, help="joblib workers (default 2)")
    p.add_argument("--repeats", type=int, default=1, help="measure each launcher this many times (default 1)")
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds per sweep before it is killed")
    p.add_argument("--json", type=Path, default=None, help="also write the results as JSON here")
    p.add_argument("--keep", action="store_true", help="keep the temporary sweep directories")
    return p


def _template_db(root: Path) -> Path:
    """One migrated empty MLflow database, copied for each sweep."""
    import mlflow

    path = root / "template_mlflow.db"
    mlflow.MlflowClient(f"sqlite:///{path}").search_experiments()
    return path


def _warm_scene(backbone: str) -> str:
    """Generate and decode the smoke scene in this process, so the first sweep does not pay for it."""
    from rawslam_exp.compose import compose
    from rawslam_exp.runner import open_configured_scene

    scene = open_configured_scene(compose(["debug=smoke", f"backbone={backbone}"]))
    return f"{scene.dataset}/{scene.name} {len(scene.frames)} frames {scene.width}x{scene.height}"


def _count_records(db: Path, experiment: str) -> int:
    import mlflow

    client = mlflow.MlflowClient(f"sqlite:///{db}")
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        return 0
    return len(client.search_runs([exp.experiment_id], "tags.`rawslam.role` = 'seed'", max_results=1000))


def run_sweep(launcher: str, *, backbone: str, jobs: int, root: Path, template: Path, timeout: float) -> dict:
    """One sweep as a subprocess in its own directory; wall time and what it recorded."""
    work = Path(tempfile.mkdtemp(prefix=f"{launcher}-", dir=root))
    db = work / "mlflow.db"
    shutil.copyfile(template, db)
    experiment = "bench-sweep"
    launch = (["hydra/launcher=basic"] if launcher == "basic"
              else ["hydra/launcher=rawslam_joblib", f"hydra.launcher.n_jobs={jobs}"])
    cmd = [sys.executable, "-m", "rawslam_exp", "-m", *launch, *SWEEP, f"backbone={backbone}",
           f"mlflow.uri=sqlite:///{db}", f"mlflow.experiment={experiment}", f"hydra.sweep.dir={work / 'multirun'}"]
    log = work / "sweep.log"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    with log.open("w") as out:
        proc = subprocess.run(cmd, cwd=work, stdout=out, stderr=subprocess.STDOUT, timeout=timeout)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    # CPU seconds of the sweep's reaped process tree: cpu/wall is how many cores it actually got (on a machine
    # shared with other work, joblib can only be faster if the second core is really there).
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        tail = log.read_text(errors="replace")[-3000:]
        raise RuntimeError(f"{launcher} sweep exited with {proc.returncode}; log {log}:\n{tail}")
    statuses, threads = [], set()
    for status in sorted((work / "multirun").glob("*/seed_*/status.json")):
        statuses.append(json.loads(status.read_text())["status"])
        metrics = status.with_name("metrics.json")
        if metrics.is_file():
            t = json.loads(metrics.read_text()).get("torch_threads")
            if t is not None:
                threads.add(int(t))
    return {"launcher": launcher, "workers": 1 if launcher == "basic" else jobs, "wall_s": wall, "cpu_s": cpu,
            "seed_dirs": len(statuses), "ok": statuses.count("ok"), "recorded": _count_records(db, experiment),
            "threads_per_run": sorted(threads), "dir": str(work)}


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from rich.table import Table

    from rawslam_exp.console import console

    root = Path(tempfile.mkdtemp(prefix="rawslam-bench-sweep-"))
    try:
        template = _template_db(root)
        console.print(f"scene: {_warm_scene(args.backbone)}; {N_RUNS} runs, backbone={args.backbone}, "
                      f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} before")
        results: dict[str, list[dict]] = {"basic": [], "joblib": []}
        for rep in range(args.repeats):
            order = ["basic", "joblib"] if rep % 2 == 0 else ["joblib", "basic"]
            for launcher in order:
                r = run_sweep(launcher, backbone=args.backbone, jobs=args.jobs, root=root, template=template,
                              timeout=args.timeout)
                results[launcher].append(r)
                console.print(f"[dim]repeat {rep + 1}: {launcher} {r['wall_s']:.1f} s, {r['ok']}/{N_RUNS} ok, "
                              f"{r['recorded']} recorded[/dim]")
        load_after = os.getloadavg()[0]
        table = Table(title=f"{N_RUNS}-run smoke sweep (backbone={args.backbone})")
        for col in ("launcher", "workers", "threads/run", "wall s (median)", "runs/min", "cores used", "seed dirs",
                    "recorded"):
            table.add_column(col, justify="left" if col == "launcher" else "right")
        summary = {}
        for launcher, rows in results.items():
            wall = statistics.median(r["wall_s"] for r in rows)
            cores = statistics.median(r["cpu_s"] / r["wall_s"] for r in rows)
            summary[launcher] = {"wall_s": wall, "walls_s": [r["wall_s"] for r in rows],
                                 "runs_per_min": 60.0 * N_RUNS / wall, "workers": rows[0]["workers"],
                                 "cores_used": cores, "cpu_s": [r["cpu_s"] for r in rows],
                                 "threads_per_run": sorted({t for r in rows for t in r["threads_per_run"]}),
                                 "seed_dirs": min(r["seed_dirs"] for r in rows),
                                 "recorded": min(r["recorded"] for r in rows),
                                 "ok": min(r["ok"] for r in rows)}
            s = summary[launcher]
            table.add_row(launcher, str(s["workers"]), ",".join(map(str, s["threads_per_run"])) or "?",
                          f"{wall:.1f}", f"{s['runs_per_min']:.2f}", f"{cores:.2f}", f"{s['seed_dirs']}/{N_RUNS}",
                          f"{s['recorded']}/{N_RUNS}")
        ratio = summary["basic"]["wall_s"] / summary["joblib"]["wall_s"]
        console.print(table)
        lost = any(s["recorded"] < N_RUNS or s["seed_dirs"] < N_RUNS for s in summary.values())
        verdict = "meets" if ratio >= GOAL_RATIO else "misses"
        console.print(f"throughput ratio joblib({args.jobs}) / basic: {ratio:.2f}x ({verdict} the {GOAL_RATIO}x goal); "
                      f"load average {load_after:.2f} after" + ("; RUNS LOST" if lost else ""))
        if args.json:
            args.json.write_text(json.dumps({"backbone": args.backbone, "runs": N_RUNS, "jobs": args.jobs,
                                             "repeats": args.repeats, "cpus": os.cpu_count(), "ratio": ratio,
                                             "goal_ratio": GOAL_RATIO, "summary": summary,
                                             "results": results}, indent=2) + "\n")
        return 1 if lost else 0
    finally:
        if args.keep:
            console.print(f"sweep directories kept under {root}")
        else:
            shutil.rmtree(root, ignore_errors=True)
