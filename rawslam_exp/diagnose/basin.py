"""Tracking-basin diagnostic: how far from the truth can tracking start and still converge?

For each loss setting (loss × param × weighting × SSIM term × bit depth) a map is built from GT poses on the
first ``map_frames`` frames (``backbone.tracking.use_gt_poses``), then the next frame is tracked from its GT
pose perturbed by random SE(3) offsets of growing size (fixed seeds, the same offsets for every setting).
A trial succeeds when tracking ends within ``success_cm`` and ``success_deg`` of the GT pose. The success rate
per offset size is the basin curve: the paper's claim is that log colours, Reinhard compression and gradient
weighting widen it on HDR input.

Each setting is one MLflow run (``tags.rawslam.diagnostic = basin``), recorded as soon as it is measured and
keyed by :func:`measurement_key`; a rerun resumes (``--resume``, the default) by reading finished settings back
instead of measuring them again, also from a ``report import`` of an export on another machine. ``--jobs N``
measures N settings at once, each in its own process with its share of the cores.
"""
from __future__ import annotations

import itertools
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

#: offset sizes: translation (cm) and rotation (degrees) grow together
MAGNITUDES = ((1.0, 0.5), (2.0, 1.0), (4.0, 2.0), (7.0, 3.5), (10.0, 5.0))
SUCCESS_CM = 1.0
SUCCESS_DEG = 0.5

#: the full grid of loss settings (issue: loss × param × weighting × SSIM term × bitdepth)
GRID = {"loss": ("l1", "reinhard"), "param": ("linear", "log", "mlp"), "weighting": ("none", "scharr"),
        "ssim_term": ("false", "true"), "bitdepth": ("8", "16")}
#: a small grid: the ablation's endpoints at both bit depths
QUICK = [{"loss": "l1", "param": "linear", "weighting": "none", "ssim_term": "false", "bitdepth": b}
         for b in ("8", "16")] + [
        {"loss": "reinhard", "param": "log", "weighting": "scharr", "ssim_term": "true", "bitdepth": b}
        for b in ("8", "16")]


def settings(grid: str) -> list[dict[str, str]]:
    if grid == "quick":
        return list(QUICK)
    if grid == "full":
        return [dict(zip(GRID, v)) for v in itertools.product(*GRID.values())]
    raise ValueError(f"--grid: expected quick or full, got {grid!r}")


def setting_name(s: dict[str, str]) -> str:
    return f"{s['loss']}-{s['param']}-{s['weighting']}-ssim_{s['ssim_term']}-{s['bitdepth']}bit"


def perturbation(t_cm: float, r_deg: float, rng: np.random.Generator) -> np.ndarray:
    """A rigid offset of exactly ``t_cm`` translation and ``r_deg`` rotation about random axes (4×4)."""
    axis_t = rng.normal(size=3)
    axis_r = rng.normal(size=3)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.deg2rad(r_deg) * axis_r / np.linalg.norm(axis_r)).as_matrix()
    T[:3, 3] = t_cm / 100.0 * axis_t / np.linalg.norm(axis_t)
    return T


def pose_error(c2w_est: np.ndarray, c2w_gt: np.ndarray) -> tuple[float, float]:
    """(translation error in cm, rotation error in degrees) between two camera-to-world poses."""
    d = np.linalg.inv(c2w_gt) @ c2w_est
    angle = np.rad2deg(np.linalg.norm(Rotation.from_matrix(d[:3, :3]).as_rotvec()))
    return 100.0 * float(np.linalg.norm(c2w_est[:3, 3] - c2w_gt[:3, 3])), float(angle)


@dataclass
class Trial:
    setting: str
    t_cm: float
    r_deg: float
    trial: int
    err_cm: float
    err_deg: float
    iters: int
    success: bool


def setting_config(overrides: list[str], setting: dict[str, str], *, map_frames: int):
    """The composed config of one setting: mapping with GT poses on ``map_frames`` frames, then one more frame."""
    from rawslam_exp.compose import compose

    return compose(list(overrides) + [f"{k}={v}" for k, v in setting.items()] +
                   ["backbone=monogs", "backbone.tracking.use_gt_poses=true", f"scene.max_frames={map_frames + 1}"])


def measurement_key(cfg, scene_digest: str, *, trials: int, magnitudes, seed: int) -> str:
    """What identifies one setting's measurement, for resume: the composed config's ``config_hash`` (setting,
    map frames, overrides and the code version, which ``RAWSLAM_CODE_VERSION`` pins for a long study), the scene's
    content, the trial count, the offset sizes, the seed and the success thresholds."""
    from rawslam_exp.records.hashing import code_version, config_hash, digest

    return digest({"config_hash": config_hash(cfg, scene_digest=scene_digest, code_version=code_version()),
                   "trials": int(trials), "magnitudes": [[float(t), float(r)] for t, r in magnitudes],
                   "seed": int(seed), "success": [SUCCESS_CM, SUCCESS_DEG]})


def run_setting(overrides: list[str], setting: dict[str, str], *, map_frames: int, trials: int,
                magnitudes=MAGNITUDES, seed: int = 0, cfg=None, scene=None) -> list[Trial]:
    """Map with GT poses under ``setting``, then track the next frame from perturbed starts. ``cfg`` and
    ``scene``: already composed and opened (:func:`setting_config`)."""
    from backbones import make_backbone
    from rawslam_exp.engine.camera import c2w_to_w2c
    from rawslam_exp.runner import open_configured_scene, scene_info, warm_up_kernels

    cfg = cfg if cfg is not None else setting_config(overrides, setting, map_frames=map_frames)
    scene = scene if scene is not None else open_configured_scene(cfg)
    if len(scene.frames) < map_frames + 1:
        raise ValueError(f"scene {scene.name}: needs {map_frames + 1} frames, has {len(scene.frames)}")
    warm_up_kernels(cfg)
    bb = make_backbone("monogs", cfg, scene_info(scene), seed)
    for i in range(map_frames):
        bb.process(scene.frames[i])
    target = scene.frames[map_frames]
    gt = target.pose_c2w.numpy().astype(np.float64)
    out = []
    for t_cm, r_deg in magnitudes:
        for k in range(trials):
            rng = np.random.default_rng([seed, int(t_cm * 100), k])  # same offsets for every setting
            start = gt @ perturbation(t_cm, r_deg, rng)
            est, stats = bb.track_from(target, c2w_to_w2c(torch.as_tensor(start)))
            e_cm, e_deg = pose_error(est, gt)
            out.append(Trial(setting_name(setting), t_cm, r_deg, k, e_cm, e_deg, int(stats["iters"]),
                             bool(e_cm < SUCCESS_CM and e_deg < SUCCESS_DEG)))
    return out


@dataclass
class Record:
    """Where one setting's measurements go: the MLflow store and experiment, the scene config name, the folder
    of the per-setting trial tables; ``resume`` skips a setting that has a finished record of the same
    :func:`measurement_key`."""
    uri: str
    experiment: str
    scene: str
    out_dir: Path
    resume: bool = True


def measure_setting(overrides: list[str], setting: dict[str, str], *, map_frames: int, trials: int,
                    magnitudes=MAGNITUDES, seed: int = 0, record_to: Record | None = None):
    """One setting, measured or resumed: → (its summary rows, run id or None, whether it was skipped).

    With ``record_to`` the setting is recorded as soon as it is measured, so an interrupted grid keeps every
    finished setting, and with ``record_to.resume`` a setting recorded before under the same key is read back
    instead of measured again."""
    from rawslam_exp.runner import open_configured_scene

    cfg = setting_config(overrides, setting, map_frames=map_frames)
    scene = open_configured_scene(cfg)
    key = measurement_key(cfg, scene.digest, trials=trials, magnitudes=magnitudes, seed=seed)
    if record_to is not None and record_to.resume:
        found = find_recorded_setting(record_to.uri, record_to.experiment, key)
        if found is not None:
            return found[1], found[0], True
    got = run_setting(overrides, setting, map_frames=map_frames, trials=trials, magnitudes=magnitudes, seed=seed,
                      cfg=cfg, scene=scene)
    summary = summarise(got)
    if record_to is None:
        return summary, None, False
    rid = record_setting(summary, got, record_to, key=key, scene_digest=scene.digest,
                         params={"trials": trials, "map_frames": map_frames, "seed": seed,
                                 "magnitudes": json.dumps([[float(t), float(r)] for t, r in magnitudes])})
    return summary, rid, False


def summarise(trials: list[Trial]):
    """Success rate and mean iterations per setting and offset size (pandas)."""
    import pandas as pd

    df = pd.DataFrame([t.__dict__ for t in trials])
    return (df.groupby(["setting", "t_cm", "r_deg"])
              .agg(success_rate=("success", "mean"), iters=("iters", "mean"), err_cm=("err_cm", "median"))
              .reset_index())


def basin_width(summary, setting: str) -> float:
    """Largest offset (cm) up to which every smaller size still succeeds in at least half the trials."""
    rows = summary[summary.setting == setting].sort_values("t_cm")
    width = 0.0
    for _, r in rows.iterrows():
        if r.success_rate < 0.5:
            break
        width = float(r.t_cm)
    return width


def plot_curves(summary, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if summary.setting.nunique() > 8:  # the full grid: 48 curves are unreadable, a table of colours is not
        grid = summary.pivot_table(index="setting", columns="t_cm", values="success_rate")
        fig, ax = plt.subplots(figsize=(7, 0.18 * len(grid) + 1.5))
        im = ax.imshow(100 * grid.values, aspect="auto", cmap="viridis", vmin=0, vmax=100)
        ax.set_yticks(range(len(grid)), grid.index, fontsize=6)
        ax.set_xticks(range(grid.shape[1]), [f"{t:g}" for t in grid.columns])
        ax.set_xlabel("start offset (cm; rotation = cm / 2 degrees)")
        fig.colorbar(im, ax=ax, label="success rate (%)")
        ax.set_title(f"success: < {SUCCESS_CM:g} cm and < {SUCCESS_DEG:g}° after tracking", fontsize=9)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, rows in summary.groupby("setting"):
        rows = rows.sort_values("t_cm")
        ax.plot(rows.t_cm, rows.success_rate, marker="o", label=name)
    ax.set_xlabel("start offset (cm; rotation = cm / 2 degrees)")
    ax.set_ylabel(f"success rate (< {SUCCESS_CM:g} cm and < {SUCCESS_DEG:g}°)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


TAG_KEY = "rawslam.basin_key"


def record_setting(summary, trials: list[Trial], to: Record, *, key: str, scene_digest: str,
                   params: dict) -> str:
    """One finished MLflow run for one setting (tag ``rawslam.role = diagnostic``, ``rawslam.diagnostic =
    basin``): the success rate, mean iterations and median end error per offset size (step = offset in mm), the
    basin width, and the setting's trials as an artifact."""
    from rawslam_exp.records.hashing import code_version
    from rawslam_exp.records.mlflow_client import Tracker, get_or_create_experiment

    tr = Tracker(to.uri)
    exp_id = get_or_create_experiment(tr, to.experiment)
    name = summary.setting.iloc[0]
    setting = parse_setting_name(name)
    run = tr.call("create_run", exp_id, run_name=f"basin {to.scene} {name}",
                  tags={"rawslam.role": "diagnostic", "rawslam.diagnostic": "basin", "rawslam.scene": to.scene,
                        TAG_KEY: key, "rawslam.code_version": code_version(), "rawslam.scene_digest": scene_digest})
    rid = run.info.run_id
    for k, v in {**setting, "scene": to.scene, **params}.items():
        tr.call("log_param", rid, k, str(v))
    for _, r in summary.iterrows():
        step = int(round(r.t_cm * 10))
        tr.call("log_metric", rid, "success_rate", float(r.success_rate), step=step)
        tr.call("log_metric", rid, "iters_mean", float(r.iters), step=step)
        tr.call("log_metric", rid, "err_cm_median", float(r.err_cm), step=step)
    tr.call("log_metric", rid, "basin_width_cm", basin_width(summary, name))
    import pandas as pd

    to.out_dir.mkdir(parents=True, exist_ok=True)
    table = to.out_dir / f"trials_{name}.csv"
    pd.DataFrame([t.__dict__ for t in trials]).to_csv(table, index=False)
    tr.call("log_artifact", rid, str(table))
    tr.call("set_terminated", rid, "FINISHED")
    return rid


def parse_setting_name(name: str) -> dict[str, str]:
    """The inverse of :func:`setting_name`."""
    loss, param, weighting, ssim, bits = name.replace("ssim_", "").replace("bit", "").split("-")
    return {"loss": loss, "param": param, "weighting": weighting, "ssim_term": ssim, "bitdepth": bits}


def find_recorded_setting(uri: str, experiment: str, key: str):
    """The latest finished record of measurement ``key``: (run id, its summary rows as :func:`summarise` gives
    them), or None."""
    import pandas as pd

    from rawslam_exp.records.mlflow_client import Tracker, find_experiment, quote

    tr = Tracker(uri)
    exp_id = find_experiment(tr, experiment)
    if exp_id is None:
        return None
    runs = tr.call("search_runs", [exp_id], f"tags.`{TAG_KEY}` = {quote(key)} and attributes.status = 'FINISHED'",
                   max_results=10, order_by=["attributes.start_time DESC"])
    if not runs:
        return None
    run = runs[0]
    name = setting_name(run.data.params)
    curves = {m: {h.step: h.value for h in tr.call("get_metric_history", run.info.run_id, m)}
              for m in ("success_rate", "iters_mean", "err_cm_median")}
    offsets = json.loads(run.data.params["magnitudes"])
    rows = [{"setting": name, "t_cm": t, "r_deg": r, "success_rate": curves["success_rate"][int(round(t * 10))],
             "iters": curves["iters_mean"][int(round(t * 10))], "err_cm": curves["err_cm_median"][int(round(t * 10))]}
            for t, r in offsets]
    return run.info.run_id, pd.DataFrame(rows)


def measure_grid(overrides: list[str], grid: list[dict[str, str]], *, map_frames: int, trials: int,
                 magnitudes=MAGNITUDES, seed: int = 0, record_to: Record | None = None, jobs: int = 1,
                 say=print):
    """Every setting of ``grid`` (:func:`measure_setting`), ``jobs`` at a time in their own processes (each with
    its share of the threads), in the grid's order otherwise → the summary rows of all, in grid order."""
    import pandas as pd

    results: dict[int, object] = {}

    def done(i, res):
        summary, rid, skipped = res
        results[i] = summary
        what = f"skipped, already recorded as run {rid}" if skipped else (f"measured, recorded as run {rid}" if rid else "measured")
        say(f"basin {i + 1}/{len(grid)}: {setting_name(grid[i])}: {what}")

    kw = dict(map_frames=map_frames, trials=trials, magnitudes=magnitudes, seed=seed, record_to=record_to)
    if jobs <= 1:
        for i, s in enumerate(grid):
            done(i, measure_setting(overrides, s, **kw))
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        from rawslam_exp.config import choice_str
        from rawslam_exp.runner import prepare_kernel_cache
        from rawslam_exp.threads import spawn_context, thread_env, usable_cores

        threads = max(1, usable_cores() // jobs)
        # compiled once, in a child, so every worker loads the same cached kernels (as the seeds of a job do)
        dtype = choice_str(setting_config(overrides, grid[0], map_frames=map_frames).engine.dtype)
        if not prepare_kernel_cache((dtype,)):
            say(f"basin: the kernel-cache child failed for {dtype}; each worker prepares the cache itself")
        with thread_env(threads), ProcessPoolExecutor(jobs, mp_context=spawn_context()) as pool:
            futures = {pool.submit(measure_setting, overrides, s, **kw): i
                       for i, s in enumerate(grid)}
            for fut in as_completed(futures):
                done(futures[fut], fut.result())
    return pd.concat([results[i] for i in sorted(results)], ignore_index=True)


def main(argv: list[str] | None = None) -> int:
    import argparse

    from rich.table import Table

    from rawslam_exp.console import console

    ap = argparse.ArgumentParser(prog="python -m rawslam_exp.diagnose basin", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", help="scene config name, e.g. synthetic/high_contrast")
    ap.add_argument("--grid", default="quick", help="quick (4 settings) or full (48 settings)")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--map-frames", type=int, default=10)
    ap.add_argument("--magnitudes", type=int, default=len(MAGNITUDES), help="use the first N offset sizes")
    ap.add_argument("--out", default="reports/out/basin")
    ap.add_argument("--uri", default="sqlite:///mlflow.db")
    ap.add_argument("--experiment", default="rawslam-diagnose")
    ap.add_argument("--no-record", action="store_true", help="skip MLflow (and so resume)")
    ap.add_argument("--resume", action=argparse.BooleanOptionalAction, default=True,
                    help="skip a setting already recorded with the same scene, config, code version, trials and "
                         "offsets (default); each setting is recorded as soon as it is measured")
    ap.add_argument("--jobs", type=int, default=1,
                    help="settings measured at once, each in its own process with its share of the cores")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. debug=smoke engine.width=80")
    args = ap.parse_intermixed_args(argv)  # overrides may follow the options
    if args.jobs < 1:
        ap.error(f"--jobs: expected 1 or more settings at once, got {args.jobs}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = [f"scene={args.scene}", *args.overrides]
    t0 = time.perf_counter()
    record_to = None if args.no_record else Record(args.uri, args.experiment, args.scene, out, resume=args.resume)
    summary = measure_grid(overrides, settings(args.grid), map_frames=args.map_frames, trials=args.trials,
                           magnitudes=MAGNITUDES[: args.magnitudes], record_to=record_to, jobs=args.jobs,
                           say=console.print)
    summary.to_csv(out / "basin.csv", index=False)
    plot_curves(summary, out / "basin.png")
    table = Table(title=f"tracking basin on {args.scene} ({time.perf_counter() - t0:.0f} s)")
    table.add_column("setting")
    sizes = sorted(summary.t_cm.unique())
    for t in sizes:
        table.add_column(f"{t:g} cm", justify="right")
    table.add_column("width cm", justify="right")
    for name in summary.setting.unique():
        rows = summary[summary.setting == name].set_index("t_cm")
        table.add_row(name, *[f"{rows.loc[t, 'success_rate']:.0%}" for t in sizes], f"{basin_width(summary, name):g}")
    console.print(table)
    console.print(f"wrote {out / 'basin.csv'} and {out / 'basin.png'}")
    return 0
