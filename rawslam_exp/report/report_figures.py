"""``python -m rawslam_exp.report figures``: PNG figures beside the tables, under ``<out>/figures/``.

- ``trajectory_<dataset>_<scene>.png``: GT and each configuration's estimate (its lowest ok seed, SE(3)-aligned
  to the GT as the ATE is), from the seed runs' ``traj_est.txt`` / ``traj_gt.txt`` artifacts, on the two axes
  along which the GT moves most.
- ``exposure_<dataset>_<scene>.png``: the exposure-sweep grid (paper, "Exposure Variation"): an LDR and an HDR
  render (``renders/*.png`` of an 8-bit and a 16-bit run, ours preferred) scaled by ×0.5, ×1, ×4 in linear light;
  the LDR render is linearised with the extraction curve (γ 2.2) first, so its clipping stays visible.
- ``histogram_<scene>.png``: pixel-value distributions of the LDR stream (top) and the linear HDR stream
  (bottom) of a scene folder's ``ldr/`` and ``hdr/`` frames (paper, "Pixel values distribution").
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from rawslam_exp.report.dataset import default_data_root, scene_folders
from rawslam_exp.report.load import ReportError, client_for, load_seed_runs

EXPOSURES = (0.5, 1.0, 4.0)
GAMMA = 2.2
N_HIST_FRAMES = 8


def _figure(w: float, h: float):
    from matplotlib.figure import Figure  # no pyplot: no global state, no display

    return Figure(figsize=(w, h), dpi=110)


def _label(run) -> str:
    return f"{run.get('method', '?')} ({run.get('backbone', '?')}, {run.get('bitdepth', '?')} bit)"


def _download(client, run_id: str, path: str, dst: Path) -> Path | None:
    try:
        return Path(client.download_artifacts(run_id, path, str(dst)))
    except Exception:  # noqa: BLE001 - a run without that artifact is skipped, not an error
        return None


def _aligned(t_est, p_est, t_gt, p_gt) -> np.ndarray:
    """The estimate aligned to the GT on the poses matched by nearest timestamp (unchanged if < 3 matches)."""
    from rawslam_exp.data.poses import align_positions_se3, nearest_timestamps

    idx, _ = nearest_timestamps(t_est, t_gt)
    return align_positions_se3(p_est, p_gt[idx])


def trajectory_figures(client, runs, out: Path) -> list[Path]:
    from rawslam_exp.data.poses import read_tum_trajectory

    written = []
    ok = runs[runs["status"] == "ok"]
    for (dataset, scene), group in ok.groupby(["dataset", "scene"]):
        fig = _figure(6, 5)
        ax = fig.add_subplot(111)
        gt_done, axes = False, (0, 1)
        picks = group.sort_values("seed").drop_duplicates("config_hash", keep="first")
        with tempfile.TemporaryDirectory() as tmp:
            for _, run in picks.iterrows():
                d = Path(tmp) / run["run_id"]
                d.mkdir()
                est, gt = _download(client, run["run_id"], "traj_est.txt", d), _download(client, run["run_id"], "traj_gt.txt", d)
                if est is None:
                    continue
                t_est, T = read_tum_trajectory(est)
                if not gt_done and gt is not None:
                    t_gt, G = read_tum_trajectory(gt)
                    xyz = G[:, :3, 3]
                    axes = tuple(int(i) for i in np.argsort(np.ptp(xyz, axis=0))[::-1][:2])
                    ax.plot(xyz[:, axes[0]], xyz[:, axes[1]], "k--", lw=1.5, label="ground truth")
                    gt_done = True
                p = T[:, :3, 3]
                if gt_done:
                    p = _aligned(np.asarray(t_est), p, np.asarray(t_gt), xyz)
                ax.plot(p[:, axes[0]], p[:, axes[1]], lw=1, label=_label(run))
        if not ax.lines:
            continue
        names = "xyz"
        ax.set_xlabel(f"{names[axes[0]]} (m)")
        ax.set_ylabel(f"{names[axes[1]]} (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{dataset}/{scene} (estimates SE(3)-aligned to the GT)")
        ax.legend(fontsize=6)
        path = out / f"trajectory_{dataset}_{scene}.png"
        fig.savefig(path, bbox_inches="tight")
        written.append(path)
    return written


def _first_render(client, run_id: str, dst: Path) -> np.ndarray | None:
    import cv2

    try:
        files = sorted(a.path for a in client.list_artifacts(run_id, "renders") if a.path.endswith(".png"))
    except Exception:  # noqa: BLE001
        return None
    if not files:
        return None
    p = _download(client, run_id, files[0], dst)
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED) if p else None
    if img is None:
        return None
    img = img[..., ::-1] if img.ndim == 3 else img  # BGR -> RGB
    return img


def exposure_images(ldr: np.ndarray | None, hdr: np.ndarray | None) -> dict[str, list[np.ndarray]]:
    """Display images (float in [0, 1]) of the LDR and HDR render at each exposure multiplier."""
    out: dict[str, list[np.ndarray]] = {}
    if ldr is not None:
        lin = (ldr.astype(np.float64) / 255.0) ** GAMMA
        out["LDR"] = [np.clip(lin * k, 0, 1) ** (1 / GAMMA) for k in EXPOSURES]
    if hdr is not None:
        lin = hdr.astype(np.float64) / 65535.0
        out["HDR"] = [np.clip(lin * k, 0, 1) ** (1 / GAMMA) for k in EXPOSURES]
    return out


def exposure_figures(client, runs, out: Path) -> list[Path]:
    written = []
    ok = runs[runs["status"] == "ok"]
    for (dataset, scene), group in ok.groupby(["dataset", "scene"]):
        imgs = {}
        with tempfile.TemporaryDirectory() as tmp:
            for bits, prefer in (("8", "ours_ldr"), ("16", "ours_hdr")):
                cand = group[group["bitdepth"].astype(str) == bits]
                cand = cand.assign(_p=(cand["method"] != prefer)).sort_values(["_p", "seed"])
                for _, run in cand.iterrows():
                    img = _first_render(client, run["run_id"], Path(tmp))
                    if img is not None:
                        imgs[bits] = img
                        break
        grid = exposure_images(imgs.get("8"), imgs.get("16"))
        if not grid:
            continue
        fig = _figure(3 * len(EXPOSURES), 2.2 * len(grid))
        for r, (name, row) in enumerate(grid.items()):
            for c, (k, im) in enumerate(zip(EXPOSURES, row)):
                ax = fig.add_subplot(len(grid), len(EXPOSURES), r * len(EXPOSURES) + c + 1)
                ax.imshow(im, cmap="gray" if im.ndim == 2 else None, vmin=0, vmax=1)
                ax.set_xticks([])
                ax.set_yticks([])
                ax.set_title(f"{name} ×{k:g}", fontsize=8)
        fig.suptitle(f"{dataset}/{scene}: exposure sweep", fontsize=9)
        path = out / f"exposure_{dataset}_{scene}.png"
        fig.savefig(path, bbox_inches="tight")
        written.append(path)
    return written


def _sample(files: list[Path], n: int) -> list[Path]:
    if not files:
        return []
    return [files[i] for i in np.unique(np.linspace(0, len(files) - 1, min(n, len(files))).astype(int))]


def stream_values(folder: Path, n: int = N_HIST_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """Normalised pixel values in [0, 1] of the ldr/ (/255) and hdr/ (/65535) streams of a scene folder."""
    import cv2

    vals = []
    for sub, scale in (("ldr", 255.0), ("hdr", 65535.0)):
        acc = []
        for f in _sample(sorted((folder / sub).glob("*.png")), n):
            img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise ValueError(f"{f}: not a readable image")
            acc.append(img.astype(np.float64).ravel() / scale)
        vals.append(np.concatenate(acc) if acc else np.array([]))
    return vals[0], vals[1]


def histogram_figures(data_root: Path, out: Path) -> list[Path]:
    written = []
    for folder in scene_folders(data_root):
        ldr, hdr = stream_values(folder)
        if ldr.size == 0 or hdr.size == 0:
            continue
        fig = _figure(6, 5)
        for i, (name, v, col) in enumerate((("LDR (tonemapped, 8 bit)", ldr, "tab:red"),
                                            ("HDR (linear, 16 bit)", hdr, "tab:green"))):
            ax = fig.add_subplot(2, 1, i + 1)
            ax.hist(v, bins=256, range=(0, 1), color=col)
            ax.set_yscale("log")
            ax.set_title(name, fontsize=9)
            ax.set_xlabel("pixel value (normalised)")
        fig.suptitle(f"{folder.name}: pixel values distribution", fontsize=10)
        fig.tight_layout()
        path = out / f"histogram_{folder.name}.png"
        fig.savefig(path, bbox_inches="tight")
        written.append(path)
    return written


def build_figures(*, uri: str, experiment: str, sweep: str | None = None, out: Path | str = "reports/out",
                  data_root: Path | str | None = None, include_runs: bool = True) -> list[Path]:
    out = Path(out) / "figures"
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if include_runs:
        try:
            runs = load_seed_runs(uri, experiment, sweep)
        except ReportError as exc:  # the histograms need only scene folders
            from rawslam_exp.console import console

            console.print(f"[yellow]figures: no run figures ({exc})[/yellow]")
            runs = []
        if len(runs):
            client = client_for(uri)
            written += trajectory_figures(client, runs, out)
            written += exposure_figures(client, runs, out)
    written += histogram_figures(Path(data_root) if data_root else default_data_root(), out)
    return written
