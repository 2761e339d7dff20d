"""Statistics beside the means: spread over seeds, a paired bootstrap CI of each row's difference to a
reference row, win counts over scenes, and Kendall's tau between our row ordering and the paper's."""
from __future__ import annotations

import numpy as np
import pandas as pd

from rawslam_exp.report.aggregate import OK, Entry, TableResult

N_BOOT = 2000
CI = 0.95


def seed_std(e: Entry, metric: str) -> float:
    """Standard deviation over seeds of the across-scene mean: each seed's mean over the scenes it completed."""
    t = e.seed_table(metric)
    if t.empty or t.shape[1] < 2:
        return float("nan")
    t = t.loc[[s for s in t.index if s in e.per_scene.index and e.per_scene.at[s, "state"] == OK]]
    per_seed = t.mean(axis=0, skipna=True).dropna()
    return float(per_seed.std(ddof=1)) if len(per_seed) > 1 else float("nan")


def paired_bootstrap(diff: np.ndarray, *, n_boot: int = N_BOOT, ci: float = CI, seed: int = 0) -> tuple[float, float]:
    """Percentile CI of the mean of the paired per-scene differences, resampling scenes with replacement."""
    diff = np.asarray(diff, dtype=float)
    if diff.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, diff.size, size=(n_boot, diff.size))
    means = diff[idx].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - ci) / 2, 1 - (1 - ci) / 2])
    return float(lo), float(hi)


def _paired(e: Entry, ref: Entry, metric: str) -> tuple[list[str], np.ndarray]:
    scenes = [s for s in e.per_scene.index
              if e.per_scene.at[s, "state"] == OK and s in ref.per_scene.index and ref.per_scene.at[s, "state"] == OK
              and np.isfinite(e.per_scene.at[s, metric]) and np.isfinite(ref.per_scene.at[s, metric])]
    diff = np.array([e.per_scene.at[s, metric] - ref.per_scene.at[s, metric] for s in scenes], dtype=float)
    return scenes, diff


def stats_frame(res: TableResult) -> pd.DataFrame:
    """One line per (row, bitdepth, metric): mean, seed std, common-subset mean, and against the reference row
    (same block; the row's group's reference where it names one, ``TableSpec.reference_for``): mean paired
    difference, its bootstrap CI, wins / losses over scenes (direction-aware)."""
    spec = res.spec
    by_key = {(e.row.key, e.block.name): e for e in res.entries}
    out = []
    for e in res.entries:
        reference = spec.reference_for(e.row)
        ref = by_key.get((reference, e.block.name))
        for m in e.columns:
            met = res.metrics[m]
            rec = {"method": e.row.key, "bitdepth": e.bitdepth, "metric": m, "mean": e.summary.get(m),
                   "std_seeds": seed_std(e, m), "mean_common": e.common.get(m),
                   "n_common_scenes": len(res.common_scenes), "reference": reference if ref else None,
                   "diff_to_reference": np.nan, "ci_low": np.nan, "ci_high": np.nan, "n_paired_scenes": 0,
                   "wins": np.nan, "losses": np.nan}
            if ref is not None and m in ref.columns:
                scenes, diff = _paired(e, ref, m)
                rec["n_paired_scenes"] = len(scenes)
                if len(scenes):
                    rec["diff_to_reference"] = float(diff.mean())
                    rec["ci_low"], rec["ci_high"] = paired_bootstrap(diff)
                    better = diff < 0 if met.better == "lower" else diff > 0
                    worse = diff > 0 if met.better == "lower" else diff < 0
                    rec["wins"], rec["losses"] = int(better.sum()), int(worse.sum())
            out.append(rec)
    return pd.DataFrame.from_records(out)


def kendall_tau(ours: list[float], paper: list[float]) -> float:
    """Kendall's tau-b between two orderings of the same rows (NaN with fewer than 2 rows or no spread)."""
    if len(ours) < 2:
        return float("nan")
    from scipy.stats import kendalltau

    with np.errstate(invalid="ignore", divide="ignore"):
        tau = kendalltau(ours, paper).statistic
    return float(tau) if tau is not None else float("nan")
