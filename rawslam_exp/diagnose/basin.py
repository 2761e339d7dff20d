"""Tracking-basin diagnostic: how far from the truth can tracking start and still converge?

For each loss setting (loss × param × weighting × SSIM term × bit depth) a map is built from GT poses on the
first ``map_frames`` frames (``backbone.tracking.use_gt_poses``), then the next frame is tracked from its GT
pose perturbed by random SE(3) offsets of growing size (fixed seeds, the same offsets for every setting).
A trial succeeds when tracking ends within ``success_cm`` and ``success_deg`` of the GT pose. The success rate
per offset size is the basin curve: the paper's claim is that log colours, Reinhard compression and gradient
weighting widen it on HDR input.
"""
from __future__ import annotations

import itertools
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


def run_setting(overrides: list[str], setting: dict[str, str], *, map_frames: int, trials: int,
                magnitudes=MAGNITUDES, seed: int = 0) -> list[Trial]:
    """Map with GT poses under ``setting``, then track the next frame from perturbed starts."""
    from backbones import make_backbone
    from rawslam_exp.compose import compose
    from rawslam_exp.engine.camera import c2w_to_w2c
    from rawslam_exp.runner import open_configured_scene, scene_info, warm_up_kernels

    cfg = compose(list(overrides) + [f"{k}={v}" for k, v in setting.items()] +
                  ["backbone=monogs", "backbone.tracking.use_gt_poses=true", f"scene.max_frames={map_frames + 1}"])
    scene = open_configured_scene(cfg)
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


def record(summary, trials, *, uri: str, experiment: str, scene: str, out_dir: Path) -> list[str]:
    """One MLflow run per setting (tag ``rawslam.role = diagnostic``), the curve and the table as artifacts."""
    from rawslam_exp.records.mlflow_client import get_or_create_experiment, normalize_uri

    uri = normalize_uri(uri)
    import mlflow

    exp_id = get_or_create_experiment(uri, experiment)
    client = mlflow.MlflowClient(uri)
    ids = []
    for name, rows in summary.groupby("setting"):
        loss, param, weighting, ssim, bits = name.replace("ssim_", "").replace("bit", "").split("-")
        run = client.create_run(exp_id, run_name=f"basin {scene} {name}",
                                tags={"rawslam.role": "diagnostic", "rawslam.diagnostic": "basin",
                                      "rawslam.scene": scene})
        rid = run.info.run_id
        for k, v in {"loss": loss, "param": param, "weighting": weighting, "ssim_term": ssim, "bitdepth": bits,
                     "scene": scene}.items():
            client.log_param(rid, k, v)
        for _, r in rows.iterrows():
            client.log_metric(rid, "success_rate", float(r.success_rate), step=int(round(r.t_cm * 10)))
            client.log_metric(rid, "iters_mean", float(r.iters), step=int(round(r.t_cm * 10)))
        client.log_metric(rid, "basin_width_cm", basin_width(summary, name))
        client.log_artifact(rid, str(out_dir / "basin.csv"))
        client.log_artifact(rid, str(out_dir / "basin.png"))
        client.set_terminated(rid, "FINISHED")
        ids.append(rid)
    return ids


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
    ap.add_argument("--no-record", action="store_true", help="skip MLflow")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. debug=smoke engine.width=80")
    args = ap.parse_intermixed_args(argv)  # overrides may follow the options
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = [f"scene={args.scene}", *args.overrides]
    trials: list[Trial] = []
    t0 = time.perf_counter()
    for s in settings(args.grid):
        console.print(f"basin: {setting_name(s)}")
        trials += run_setting(overrides, s, map_frames=args.map_frames, trials=args.trials,
                              magnitudes=MAGNITUDES[: args.magnitudes])
    summary = summarise(trials)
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
    if not args.no_record:
        record(summary, trials, uri=args.uri, experiment=args.experiment, scene=args.scene, out_dir=out)
    console.print(f"wrote {out / 'basin.csv'} and {out / 'basin.png'}")
    return 0
