"""Per-run figures: trajectory overlay and the virtual exposure sweep (paper, Figure 1b)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: runs write PNGs, never open windows
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rawslam_exp.data.poses import align_positions_se3  # noqa: E402

#: the paper's virtual exposures
EXPOSURES = (0.5, 1.0, 4.0)


def trajectory_figure(path: str | Path, gt_c2w: np.ndarray, est_c2w: np.ndarray, *, title: str = "") -> None:
    """Top view (x–z) and side view (x–y) of GT and SE(3)-aligned estimated camera centres."""
    gt = np.asarray(gt_c2w)[:, :3, 3]
    est = np.asarray(est_c2w)[:, :3, 3]
    est = align_positions_se3(est, gt)
    fig, axes = plt.subplots(1, 2, figsize=(9, 4))
    for ax, (i, j, name) in zip(axes, [(0, 2, "top (x–z)"), (0, 1, "side (x–y)")]):
        ax.plot(gt[:, i], gt[:, j], "k-", lw=1.5, label="ground truth")
        ax.plot(est[:, i], est[:, j], "r--", lw=1.2, label="estimate (SE(3)-aligned)")
        ax.set_title(name)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("m")
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _display(img: np.ndarray) -> np.ndarray:
    """Linear (3, H, W) → display sRGB (H, W, 3), clipped: what a camera at that exposure would show."""
    x = np.clip(np.asarray(img, dtype=np.float64).transpose(1, 2, 0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def exposure_sweep_figure(path: str | Path, render_linear: np.ndarray, gt_linear: np.ndarray | None = None,
                          exposures: tuple[float, ...] = EXPOSURES) -> None:
    """One HDR render re-exposed at ×0.5, ×1, ×4 (and the GT frame likewise): the linear map holds what
    an 8-bit capture clips or crushes."""
    rows = [("render", render_linear)] + ([("ground truth", gt_linear)] if gt_linear is not None else [])
    fig, axes = plt.subplots(len(rows), len(exposures), figsize=(3.2 * len(exposures), 2.2 * len(rows)),
                             squeeze=False)
    for r, (name, img) in enumerate(rows):
        for c, k in enumerate(exposures):
            axes[r, c].imshow(_display(np.asarray(img) * k))
            axes[r, c].set_title(f"{name} ×{k:g}", fontsize=9)
            axes[r, c].axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
