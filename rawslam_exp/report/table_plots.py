"""``TABLE.png`` for specs with ``plot: [metric, …]``: one panel per metric, a group of bars per row (one bar
per block: the stressor table's methods), bar = the across-scene mean, dots = the per-scene means, so a knob
that matters on one preset only is still visible; where an entry has runs on one preset only, the dots are its
seeds instead (the spread its interval rests on). A row whose scenes all failed in a block gets an "F"."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rawslam_exp.report.aggregate import FAIL, OK, TableResult

BLOCK_COLOURS = ("#d62728", "#2ca02c", "#ff7f0e", "#1f77b4", "#9467bd", "#8c564b")


def plotted_blocks(res: TableResult, metric: str) -> list:
    """The blocks drawn in ``metric``'s panel: those with the metric and with runs (a method not run yet takes no
    bar slot)."""
    return [b for b in res.spec.blocks if metric in b.columns and any(e.block.name == b.name for e in res.entries)]


def plotted_scenes(res: TableResult) -> list[str]:
    """The table's scenes that some entry has runs on: what the title names (a stressor sweep run on one preset
    says so, not the spec's three)."""
    return [s for s in res.scenes
            if any(s in e.per_scene.index and int(e.per_scene.at[s, "n_runs"]) > 0 for e in res.entries)]


def plotted_dots(e, metric: str) -> list[float]:
    """The dots drawn on an entry's bar: its per-scene means, or its seeds' values when one scene has runs."""
    ok = e.per_scene[e.per_scene["state"] == OK][metric].dropna()
    if len(ok) == 1:
        seeds = e.seed_table(metric)
        if not seeds.empty and ok.index[0] in seeds.index:
            return [float(v) for v in seeds.loc[ok.index[0]].dropna().values]
    return [float(v) for v in ok.values]


def plot_table(res: TableResult, path: Path | str) -> Path | None:
    """Draw the spec's ``plot`` metrics; None (nothing written) when no entry has any of them."""
    metrics = [m for m in res.spec.plot if any(m in e.columns for e in res.entries)]
    if not metrics:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in res.spec.rows if any(e.row.key == r.key for e in res.entries)]
    fig, axes = plt.subplots(len(metrics), 1, figsize=(max(6.0, 1.1 * len(rows) + 2), 2.8 * len(metrics)),
                             squeeze=False)
    for ax, m in zip(axes[:, 0], metrics):
        blocks = plotted_blocks(res, m)
        width = 0.8 / max(len(blocks), 1)
        values = []
        for j, b in enumerate(blocks):
            # a block keeps its colour across panels
            colour = BLOCK_COLOURS[res.spec.blocks.index(b) % len(BLOCK_COLOURS)]
            for i, r in enumerate(rows):
                e = next((e for e in res.entries if e.row.key == r.key and e.block.name == b.name), None)
                if e is None:
                    continue
                x = i - 0.4 + width * (j + 0.5)
                v = e.summary.get(m)
                if v is not None and np.isfinite(v):
                    ax.bar(x, v, width * 0.9, color=colour, alpha=0.75, label=b.name if i == 0 else None)
                dots = plotted_dots(e, m)
                ax.plot([x] * len(dots), dots, "k.", ms=3)
                values += dots
                if (e.per_scene["state"] == FAIL).any():
                    ax.annotate("F", (x, 0), ha="center", va="bottom", color="red", fontsize=8, weight="bold")
        met = res.metrics[m]
        if met.better == "higher" and values:  # dB-like scores: the differences, not the distance from 0
            ax.set_ylim(max(0.0, min(values) - 2.0), max(values) + 1.0)
        ax.set_ylabel(f"{met.label} {met.arrow}")
        ax.set_xticks(range(len(rows)))
        ax.set_xticklabels([r.label for r in rows], rotation=20, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7, ncol=len(blocks))
    scenes = plotted_scenes(res)
    fig.suptitle(res.spec.title + (f"\n({', '.join(scenes)})" if scenes else ""), fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
