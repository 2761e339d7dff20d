"""``python -m rawslam_exp.report synthetic_study``: the synthetic evidence of issue 9 in one folder.

Sections (each also its own .tex / .md / .csv): the ablation on the four presets (``synthetic_ablation``,
``synthetic_ablation_per_scene``), the stressor sweep (``stressors``, ``stressors_per_scene`` + PNG), mapping
with GT poses (``gt_mapping``), the tracking-basin curves (diagnostic runs of ``diagnose basin``), and the
findings: run-paired bootstrap intervals against each table's reference row (``comparisons.csv``: over all
presets, over the hard ones and on each preset alone) and Kendall's tau of the ablation ordering against the
paper's; ``runs.csv`` / ``runs.md`` list the seed runs per sweep, preset and method. A section with no runs says
which command fills it; the study never invents a value.

Pairing and intervals (issue 15 item 10, issue 16 item 3). A row is paired with the reference row cell by cell:
(preset, seed) against the same (preset, seed). The seeds of one synthetic preset share its scene and vary only
the engine's randomness, so they are not independent units: the interval is a *nested* (two-stage) bootstrap
that resamples presets with replacement and, inside each drawn preset, its paired seeds
(:func:`nested_bootstrap`); the difference is the mean over presets of each preset's mean over seeds (every
preset weighs the same). Each comparison states how many presets and seeds it rests on, and how many cells had
a run on one side only (failed, missing or non-finite on the other): those are counted and reported, never
dropped silently. With one preset the interval reflects the seeds alone, and the verdict says so.

Kendall's τ of the ablation ordering against the paper's is computed with its p-value (``scipy.stats.kendalltau``)
and only over the rows that completed every preset in question (:func:`kendall_complete`): a row missing a preset
has a mean over other scenes and is not comparable.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from rawslam_exp.report.aggregate import OK, Entry, TableResult
from rawslam_exp.report.build import DEFAULT_EXPERIMENT, DEFAULT_URI, build_table, write_table
from rawslam_exp.report.load import ReportError, client_for, load_seed_runs
from rawslam_exp.report.published import paper_value

N_BOOT = 2000
CI = 0.95

HARD_PRESETS = ("sunlit_window", "dark_candles", "high_contrast")
STUDY_TABLES = ("synthetic_ablation", "synthetic_ablation_per_scene", "stressors", "stressors_per_scene", "gt_mapping")
FILL = {  # the command that fills each section
    "synthetic_ablation": "python -m rawslam_exp -m +sweep=synthetic_ablation",
    "synthetic_ablation_per_scene": "python -m rawslam_exp -m +sweep=synthetic_ablation",
    "stressors": "python -m rawslam_exp -m +sweep=stressors",
    "stressors_per_scene": "python -m rawslam_exp -m +sweep=stressors",
    "gt_mapping": "python -m rawslam_exp -m +sweep=gt_mapping",
    "basin": "python -m rawslam_exp.diagnose basin synthetic/high_contrast",
}
DEFAULT_DIAGNOSE_EXPERIMENT = "rawslam-diagnose"
CALIB_HARD_CM = 5.0  # issue 9: the LDR baseline's mean ATE above this (or a failure) on some hard preset
CALIB_STANDARD_CM = 2.0  # ... while every configuration stays below this on standard
#: Per table, rows that differ in one component only (row, the row without it or with the alternative): what
#: each component does on top of the others, beside every row against the reference row. (The rows next to the
#: reference are already against it.)
FACTOR_CONTRASTS = {
    "synthetic_ablation": (
        ("r4_reinhard_log", "r3_reinhard"),     # log colours, with Reinhard
        ("r4_reinhard_log", "r2_log"),          # Reinhard, with log colours
        ("r7_ssim", "r5_no_ssim"),              # the SSIM term, with Reinhard + log
        ("r8_full", "r6_weight_no_ssim"),       # the SSIM term, with Reinhard + log + the weighting
        ("r6_weight_no_ssim", "r5_no_ssim"),    # the Scharr weighting, without SSIM
        ("r8_full", "r7_ssim"),                 # the Scharr weighting, with SSIM
    ),
    # the MLP colours against the log parameterisation they are the alternative to (paper, supplementary
    # "MLP-based color parameterization": compared with the HDR GS module, not with the full method)
    "gt_mapping": (("mlp_hdr", "hdr_module"),),
}


@dataclass
class Comparison:
    """A row against the reference row on one metric, paired by (preset, seed); interval by presets, seeds
    nested (module docstring)."""

    table: str
    block: str
    row: str
    reference: str
    metric: str
    scenes: str
    n_pairs: int  # paired (preset, seed) cells
    diff: float  # mean over presets of the per-preset mean difference
    ci_low: float
    ci_high: float
    better: str
    n_presets: int = 0  # presets with at least one paired cell
    n_seeds: int = 0  # distinct seeds among the paired cells
    n_unpaired: int = 0  # cells with a run on one side only (failed / missing / non-finite on the other)

    @property
    def verdict(self) -> str:
        if self.n_pairs < 2 or not np.isfinite(self.ci_low):
            return "too few paired runs"
        lower_better = self.better == "lower"
        if self.ci_high < 0:
            v = "better" if lower_better else "worse"
        elif self.ci_low > 0:
            v = "worse" if lower_better else "better"
        else:
            v = "interval includes 0"
        return v + (" (one preset: the interval reflects its seeds only)" if self.n_presets == 1 else "")


@dataclass
class PairedCells:
    """The paired differences of two rows, grouped by preset, and the cells that had only one side."""

    by_scene: dict[str, np.ndarray]  # preset → differences over its paired seeds
    seeds: set
    unpaired: list[tuple[str, str]]  # (preset, seed) with a run on one side only

    @property
    def flat(self) -> np.ndarray:
        return np.concatenate(list(self.by_scene.values())) if self.by_scene else np.array([], dtype=float)


def _cells(e: Entry) -> set[tuple[str, str]]:
    """Every (scene, seed) the row has a run for, whatever its status."""
    if e.runs is None or e.runs.empty:
        return set()
    return {(str(a), str(b)) for a, b in zip(e.runs["scene"], e.runs["seed"])}


def paired_cells(e: Entry, ref: Entry, metric: str, scenes: list[str] | None = None) -> PairedCells:
    """Differences ``e − ref`` of ``metric`` over the (scene, seed) cells both completed (ok runs, finite
    values), grouped by scene; cells where only one of the two has a usable value are listed in ``unpaired``."""
    a, b = e.seed_table(metric), ref.seed_table(metric)
    keep = (lambda s: scenes is None or s in scenes)  # noqa: E731
    by_scene: dict[str, np.ndarray] = {}
    seeds: set = set()
    paired: set[tuple[str, str]] = set()
    if not a.empty and not b.empty:
        for s in a.index:
            if s not in b.index or not keep(s):
                continue
            vals = []
            for c in a.columns:
                if c in b.columns:
                    d = float(a.at[s, c]) - float(b.at[s, c])
                    if np.isfinite(d):
                        vals.append(d)
                        seeds.add(str(c))
                        paired.add((str(s), str(c)))
            if vals:
                by_scene[str(s)] = np.asarray(vals, dtype=float)
    either = {c for c in _cells(e) | _cells(ref) if keep(c[0])}
    return PairedCells(by_scene=by_scene, seeds=seeds, unpaired=sorted(either - paired))


def run_pairs(e: Entry, ref: Entry, metric: str, scenes: list[str] | None = None) -> np.ndarray:
    """Differences ``e - ref`` of ``metric`` over the (scene, seed) cells both completed (ok runs)."""
    return paired_cells(e, ref, metric, scenes).flat


def preset_mean(by_scene: dict[str, np.ndarray]) -> float:
    """The mean over presets of each preset's mean difference (each preset weighs the same)."""
    return float(np.mean([v.mean() for v in by_scene.values()])) if by_scene else float("nan")


def nested_bootstrap(by_scene: dict[str, np.ndarray], *, n_boot: int = N_BOOT, ci: float = CI,
                     seed: int = 0) -> tuple[float, float]:
    """Percentile interval of :func:`preset_mean` by a two-stage bootstrap: presets drawn with replacement, then
    each drawn preset's seeds drawn with replacement (seeds are nested in their preset's scene). NaN without
    data."""
    groups = [np.asarray(v, dtype=float) for v in by_scene.values() if len(v)]
    if not groups:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    k = len(groups)
    picks = rng.integers(0, k, size=(n_boot, k))  # stage 1: which preset fills each of the k slots
    # stage 2, independently for every (replicate, slot): that preset's seeds resampled, their mean
    inner = np.stack([g[rng.integers(0, g.size, size=(n_boot, k, g.size))].mean(axis=-1) for g in groups])
    means = np.take_along_axis(inner, picks[None], axis=0)[0].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - ci) / 2, 1 - (1 - ci) / 2])
    return float(lo), float(hi)


def compare(res: TableResult, row: str, reference: str, metric: str, scenes: list[str] | None = None,
            block: str | None = None) -> Comparison | None:
    """``row`` against ``reference`` in the same block (first block holding both when ``block`` is None)."""
    for b in res.spec.blocks:
        if block is not None and b.name != block:
            continue
        e = next((x for x in res.entries if x.row.key == row and x.block.name == b.name), None)
        r = next((x for x in res.entries if x.row.key == reference and x.block.name == b.name), None)
        if e is None or r is None or metric not in e.columns or metric not in r.columns:
            continue
        cells = paired_cells(e, r, metric, scenes)
        n = int(cells.flat.size)
        lo, hi = nested_bootstrap(cells.by_scene) if n >= 2 else (float("nan"), float("nan"))
        return Comparison(res.spec.name, b.name, row, reference, metric,
                          "+".join(scenes) if scenes else "all", n, preset_mean(cells.by_scene), lo, hi,
                          res.metrics[metric].better, n_presets=len(cells.by_scene), n_seeds=len(cells.seeds),
                          n_unpaired=len(cells.unpaired))
    return None


def kendall_complete(res: TableResult, scenes: list[str] | None = None) -> pd.DataFrame:
    """Kendall's τ-b (and its p-value, ``scipy.stats.kendalltau``) between our ordering of the rows and the
    paper's, per block and metric, over the rows that completed every one of ``scenes`` (default: every preset
    of the table) — a row's value is then its mean over exactly those presets. A row has completed a preset
    when it has a usable value there and as many runs (ok or failed) as the block's fullest row on that preset:
    a row still running its seeds does not enter the ordering with some of them. Rows left out are listed."""
    from scipy.stats import kendalltau

    scenes = list(scenes) if scenes is not None else list(res.scenes)
    out = []
    for block in res.spec.blocks:
        members = [e for e in res.entries if e.block.name == block.name]
        full = {s: max((int(e.per_scene.at[s, "n_runs"]) for e in members if s in e.per_scene.index), default=0)
                for s in scenes}
        for m in block.columns:
            used, left = [], []
            for e in members:
                if m not in e.columns:
                    continue
                ps = e.per_scene
                complete = bool(scenes) and all(s in ps.index and ps.at[s, "state"] == OK
                                                and int(ps.at[s, "n_runs"]) == full[s]
                                                and np.isfinite(ps.at[s, m]) for s in scenes)
                p = paper_value(res.published, e, m)
                if complete and np.isfinite(p):
                    used.append((e.row.key, float(np.mean([ps.at[s, m] for s in scenes])), p))
                else:
                    left.append(e.row.key)
            tau = pval = float("nan")
            if len(used) >= 2:
                with np.errstate(invalid="ignore", divide="ignore"):
                    r = kendalltau([u[1] for u in used], [u[2] for u in used])
                tau, pval = float(r.statistic), float(r.pvalue)
            out.append({"block": block.name, "metric": m, "n_rows": len(used), "n_presets": len(scenes),
                        "presets": "+".join(scenes), "kendall_tau": tau, "p_value": pval,
                        "rows": " ".join(u[0] for u in used), "rows_left_out": " ".join(left)})
    return pd.DataFrame.from_records(out, columns=["block", "metric", "n_rows", "n_presets", "presets", "kendall_tau",
                                                   "p_value", "rows", "rows_left_out"])


def all_comparisons(res: TableResult, scenes: list[str] | None = None) -> list[Comparison]:
    """Every row against its reference row (``TableSpec.reference_for``: the group's, else the table's), per block
    and metric."""
    out = []
    for e in res.entries:
        reference = res.spec.reference_for(e.row)
        if reference is None or e.row.key == reference:
            continue
        for m in e.columns:
            c = compare(res, e.row.key, reference, m, scenes, block=e.block.name)
            if c is not None:
                out.append(c)
    return out


def study_comparisons(tables: dict[str, TableResult]) -> list[Comparison]:
    """Every row against its table's reference, and each of the table's :data:`FACTOR_CONTRASTS`, in each
    scope a finding can quote: over all of the table's presets, over the hard presets (the ablation), and on
    each preset alone (when the table has several), so each interval a README states is one line of
    ``comparisons.csv``."""
    comps: list[Comparison] = []
    for t in ("synthetic_ablation", "gt_mapping", "stressors"):
        res = tables.get(t)
        if res is None:
            continue
        scopes: list[list[str] | None] = [None]
        if t == "synthetic_ablation":
            hard = [s for s in HARD_PRESETS if s in res.scenes]
            scopes += [hard] if hard else []
        scenes = [s for s in res.scenes if any(s in e.per_scene.index and e.per_scene.at[s, "state"] != "missing"
                                               for e in res.entries)]
        single = [[s] for s in scenes] if len(scenes) > 1 else []
        for scope in scopes + single:
            found = all_comparisons(res, scope) + factor_contrasts(res, scope)
            comps += [c for c in found if c.n_pairs or scope in scopes]
    return comps


def factor_contrasts(res: TableResult, scenes: list[str] | None = None) -> list[Comparison]:
    """The table's :data:`FACTOR_CONTRASTS`, per block and metric (pairs whose rows both exist)."""
    out = []
    for row, without in FACTOR_CONTRASTS.get(res.spec.name, ()):
        for b in res.spec.blocks:
            e = next((x for x in res.entries if x.row.key == row and x.block.name == b.name), None)
            if e is None:
                continue
            for m in e.columns:
                c = compare(res, row, without, m, scenes, block=b.name)
                if c is not None:
                    out.append(c)
    return out


def runs_summary(runs: pd.DataFrame) -> pd.DataFrame:
    """One line per (sweep, preset, method, generator knobs) of the seed runs: the seeds that finished ok, the
    failed ones, and ATE (mean, min, max over the ok seeds), PSNR and PSNR-µ (means): what ``runs.md`` lists,
    straight from the runs (no table spec in between)."""
    cols = ["sweep", "scene", "method", "knobs", "seeds", "n_failed", "ate_mean_cm", "ate_min_cm", "ate_max_cm",
            "psnr", "psnr_mu"]
    if runs.empty or "method" not in runs:
        return pd.DataFrame(columns=cols)
    d = runs.copy()
    knob_col = next((c for c in ("cfg.scene.synth", "scene.synth") if c in d), None)
    d["knobs"] = d[knob_col].fillna("defaults") if knob_col else "defaults"
    d["sweep"] = d["sweep"].fillna("–")
    out = []
    d["method"] = d["method"].fillna("–")
    for (sweep, scene, method, knobs), g in d.groupby(["sweep", "scene", "method", "knobs"], sort=True, dropna=False):
        ok = g[g["status"] == "ok"]
        num = lambda c: pd.to_numeric(ok[c], errors="coerce") if c in ok else pd.Series(dtype=float)  # noqa: E731
        ate = num("ate_rmse_cm")
        out.append({"sweep": sweep, "scene": scene, "method": method, "knobs": knobs,
                    "seeds": ",".join(sorted(ok["seed"].astype(str), key=lambda s: (len(s), s))),
                    "n_failed": int((g["status"] != "ok").sum()), "ate_mean_cm": ate.mean(),
                    "ate_min_cm": ate.min(), "ate_max_cm": ate.max(), "psnr": num("psnr").mean(),
                    "psnr_mu": num("psnr_mu").mean()})
    return pd.DataFrame.from_records(out, columns=cols)


def runs_summary_markdown(summary: pd.DataFrame) -> str:
    """:func:`runs_summary` as Markdown tables, one per sweep (the knobs column only where a sweep varies them)."""
    def num(v):
        return "—" if not np.isfinite(v) else f"{v:.2f}"

    parts = []
    for sweep, g in summary.groupby("sweep", sort=True):
        knobs = bool((g["knobs"] != "defaults").any())
        head = ["preset", "method"] + (["generator knobs"] if knobs else []) + \
            ["seeds", "ATE cm, mean (min–max)", "PSNR dB", "PSNR-µ dB"]
        lines = [f"**{sweep}**", "", "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
        for r in g.itertuples():
            seeds = (r.seeds or "none") + (f" ({r.n_failed} failed)" if r.n_failed else "")
            n_ok = len(r.seeds.split(",")) if r.seeds else 0
            ate = (f"{num(r.ate_mean_cm)} ({num(r.ate_min_cm)}–{num(r.ate_max_cm)})"
                   if n_ok > 1 and np.isfinite(r.ate_mean_cm) else num(r.ate_mean_cm))
            cells = [f"`{r.scene}`", f"`{r.method}`"] + ([f"`{r.knobs}`"] if knobs else []) + \
                [seeds, ate, num(r.psnr), num(r.psnr_mu)]
            lines.append("| " + " | ".join(cells) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def basin_frame(uri: str, experiment: str | None, runs_file: str | Path | None = None) -> pd.DataFrame:
    """The ``diagnose basin`` runs: one line per (scene, setting, offset) with the success rate and the mean
    iterations; the latest run of a (scene, setting) wins. Empty when the experiment has none. ``runs_file``:
    read them from a ``report export`` CSV instead (``experiment`` None: every experiment in it)."""
    from rawslam_exp.diagnose.basin import setting_name

    if runs_file is not None:
        from rawslam_exp.report.load import file_basin_runs

        records = [(params, metrics, history.get("success_rate", {}), history.get("iters_mean", {}))
                   for _, _, _, params, metrics, history in file_basin_runs(runs_file, experiment)]
    else:
        client = client_for(uri)
        exp = client.get_experiment_by_name(experiment)
        if exp is None:
            return pd.DataFrame()
        runs = client.search_runs([exp.experiment_id], "tags.`rawslam.diagnostic` = 'basin'", max_results=5000,
                                  order_by=["attributes.start_time DESC"])
        records = [(run.data.params, run.data.metrics,
                    {m.step: m.value for m in client.get_metric_history(run.info.run_id, "success_rate")},
                    {m.step: m.value for m in client.get_metric_history(run.info.run_id, "iters_mean")})
                   for run in runs]
    seen, rows = set(), []
    for p, metrics, success, iters in records:
        setting = setting_name(p)
        key = (p.get("scene"), setting)
        if key in seen:
            continue
        seen.add(key)
        for step, value in sorted(success.items()):
            rows.append({"scene": p.get("scene"), "setting": setting, "t_cm": step / 10.0,
                         "success_rate": value, "iters": iters.get(step, np.nan),
                         "basin_width_cm": metrics.get("basin_width_cm", np.nan)})
    return pd.DataFrame.from_records(rows)


#: the basin grid's comparisons that the paper's claim names: (factor, level, reference level)
BASIN_FACTORS = (("param", "log", "linear"), ("param", "mlp", "linear"), ("loss", "reinhard", "l1"),
                 ("weighting", "scharr", "none"), ("ssim_term", "true", "false"), ("bitdepth", "16", "8"))


def basin_factor_effects(basin: pd.DataFrame) -> pd.DataFrame:
    """What each factor of the loss grid does to the basin, per scene: the settings that differ only in that
    factor, paired, and the mean over the pairs of Δ success (the success rate averaged over the offset sizes,
    the area under the basin curve, in percentage points) and of Δ width (cm), with a paired bootstrap interval
    over the pairs. Every setting meets the same offsets (``diagnose.basin``), so a pair differs only by the
    factor; the interval treats the pairs of a scene as the units, so it says how consistent the effect is across
    the other factors' levels, not how it would vary with another scene or other offsets."""
    from rawslam_exp.diagnose.basin import parse_setting_name
    from rawslam_exp.report.stats import paired_bootstrap

    if not len(basin):
        return pd.DataFrame()
    per = (basin.groupby(["scene", "setting"])
                .agg(success=("success_rate", "mean"), width=("basin_width_cm", "first"), n_sizes=("t_cm", "size"))
                .reset_index())
    levels = pd.DataFrame([parse_setting_name(n) for n in per.setting])
    per = pd.concat([per, levels], axis=1)
    factors = list(levels.columns)
    rows = []
    for scene, g in per.groupby("scene", sort=True):
        for factor, level, ref in BASIN_FACTORS:
            others = [f for f in factors if f != factor]
            a = g[g[factor] == level].set_index(others)
            b = g[g[factor] == ref].set_index(others)
            common = a.index.intersection(b.index)
            common = [k for k in common if a.at[k, "n_sizes"] == b.at[k, "n_sizes"]]
            d_success = 100.0 * np.array([a.at[k, "success"] - b.at[k, "success"] for k in common], dtype=float)
            d_width = np.array([a.at[k, "width"] - b.at[k, "width"] for k in common], dtype=float)
            lo, hi = paired_bootstrap(d_success)
            wlo, whi = paired_bootstrap(d_width)
            rows.append({"scene": scene, "factor": factor, "level": level, "reference": ref, "n_pairs": len(common),
                         "d_success_pp": float(d_success.mean()) if len(common) else float("nan"),
                         "ci_low": lo, "ci_high": hi,
                         "d_width_cm": float(d_width.mean()) if len(common) else float("nan"),
                         "width_ci_low": wlo, "width_ci_high": whi,
                         "verdict": _basin_verdict(len(common), lo, hi)})
    return pd.DataFrame(rows)


def _basin_verdict(n_pairs: int, lo: float, hi: float) -> str:
    if n_pairs < 2 or not np.isfinite(lo):
        return "too few pairs"
    return "higher" if lo > 0 else "lower" if hi < 0 else "interval includes 0"


def basin_effects_markdown(effects: pd.DataFrame) -> str:
    lines = ["| scene | factor | level − reference | pairs | Δ success (pp) | 95 % interval | Δ width (cm) | "
             "95 % interval | verdict |", "|:---|:---|:---|---:|---:|:---|---:|:---|:---|"]
    for _, e in effects.iterrows():
        lines.append(f"| {e.scene} | {e.factor} | {e.level} − {e.reference} | {e.n_pairs} | {_fmt(e.d_success_pp, 1)} "
                     f"| [{_fmt(e.ci_low, 1)}, {_fmt(e.ci_high, 1)}] | {_fmt(e.d_width_cm)} | "
                     f"[{_fmt(e.width_ci_low)}, {_fmt(e.width_ci_high)}] | {e.verdict} |")
    return "\n".join(lines)


def plot_basin_factors(basin: pd.DataFrame, path: Path) -> None:
    """One panel per factor: the success rate per offset size averaged over the settings at each level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rawslam_exp.diagnose.basin import parse_setting_name

    levels = pd.DataFrame([parse_setting_name(n) for n in basin.setting], index=basin.index)
    df = pd.concat([basin, levels], axis=1)
    factors = list(levels.columns)
    fig, axes = plt.subplots(1, len(factors), figsize=(3 * len(factors), 3), sharey=True)
    for ax, factor in zip(np.atleast_1d(axes), factors):
        for level, g in df.groupby(factor, sort=True):
            curve = g.groupby("t_cm")["success_rate"].mean()
            ax.plot(curve.index, 100 * curve.values, marker="o", label=f"{level} ({g.setting.nunique()})")
        ax.set_title(factor)
        ax.set_xlabel("start offset (cm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    np.atleast_1d(axes)[0].set_ylabel("success rate (%), mean over settings")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


#: the ablation's forest plot: per block, tracking and the block's rendering metric (HDR rows: PSNR-µ, the paper's)
FOREST_PANELS = (("LDR", "ate_rmse_cm"), ("LDR", "psnr"), ("HDR", "ate_rmse_cm"), ("HDR", "psnr_mu"))
FOREST_LABELS = {"ate_rmse_cm": "ATE (cm)", "psnr": "PSNR (dB)", "psnr_mu": "PSNR-µ (dB)"}


def forest_lines(comps: list[Comparison]) -> pd.DataFrame:
    """The ablation comparisons :func:`plot_comparisons` draws: every row against the reference and every factor
    contrast, on each hard preset alone and over the hard presets, for :data:`FOREST_PANELS` (paired lines only).
    Column ``scope``: the preset's name, or ``"hard presets"`` for the pooled interval."""
    rows = []
    for c in comps:
        if c.table != "synthetic_ablation" or (c.block, c.metric) not in FOREST_PANELS or not c.n_pairs:
            continue
        pooled = "+" in c.scenes and set(c.scenes.split("+")) <= set(HARD_PRESETS)  # study_comparisons' hard scope
        if c.scenes in HARD_PRESETS or pooled:
            rows.append({"block": c.block, "metric": c.metric, "contrast": f"{c.row} − {c.reference}",
                         "scope": "hard presets" if pooled else c.scenes, "diff": c.diff, "ci_low": c.ci_low,
                         "ci_high": c.ci_high, "better": c.better, "n_pairs": c.n_pairs})
    return pd.DataFrame(rows)


def plot_comparisons(comps: list[Comparison], path: Path) -> pd.DataFrame:
    """Forest plot of the ablation (``comparisons.png``): one panel per :data:`FOREST_PANELS` entry, a line per
    contrast, each hard preset's interval (its seeds) beside the pooled one (presets resampled); the dashed line
    is no difference. Returns what it drew (:func:`forest_lines`); writes nothing when that is empty."""
    lines = forest_lines(comps)
    if not len(lines):
        return lines
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scopes = [s for s in HARD_PRESETS if s in set(lines.scope)] + ["hard presets"]
    colours = dict(zip(HARD_PRESETS, ("tab:orange", "tab:purple", "tab:red")), **{"hard presets": "black"})
    panels = [p for p in FOREST_PANELS if ((lines.block == p[0]) & (lines.metric == p[1])).any()]
    n_lines = max(lines.groupby(["block", "metric"]).contrast.nunique())
    order = {p: list(dict.fromkeys(lines[(lines.block == p[0]) & (lines.metric == p[1])].contrast)) for p in panels}
    same = all(v == order[panels[0]] for v in order.values())   # then the labels once, on the left
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels) + (1.5 if same else 0), 0.45 * n_lines + 1.6),
                             squeeze=False, sharey=same)
    for i, (ax, (block, metric)) in enumerate(zip(axes[0], panels)):
        sel = lines[(lines.block == block) & (lines.metric == metric)]
        contrasts = order[(block, metric)]
        for y, contrast in enumerate(contrasts):
            for k, scope in enumerate(scopes):
                r = sel[(sel.contrast == contrast) & (sel.scope == scope)]
                if not len(r):
                    continue
                r = r.iloc[0]
                yy = y + 0.18 * (k - (len(scopes) - 1) / 2)
                ax.errorbar(r["diff"], yy, xerr=[[r["diff"] - r.ci_low], [r.ci_high - r["diff"]]], fmt="o",
                            ms=3 if scope != "hard presets" else 5, lw=1 if scope != "hard presets" else 2,
                            color=colours[scope], label=scope if y == 0 else None)
        ax.axvline(0, color="grey", ls="--", lw=0.8)
        if not same or i == 0:
            ax.set_yticks(range(len(contrasts)), contrasts, fontsize=7)
            ax.invert_yaxis()
        else:
            ax.tick_params(labelleft=False)
        better = sel.better.iloc[0]
        ax.set_xlabel(f"Δ {FOREST_LABELS[metric]} ({better} is better)")
        ax.set_title(f"{block} block", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(scopes), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return lines


def _fmt(v: float, digits: int = 2) -> str:
    return f"{v:+.{digits}f}" if np.isfinite(v) else "–"


def comparisons_markdown(comps: list[Comparison]) -> str:
    lines = ["| table | block | row | metric | presets | n presets | n seeds | pairs | one side only | "
             "Δ vs reference | 95 % interval | verdict |",
             "|:---|:---|:---|:---|:---|---:|---:|---:|---:|---:|:---|:---|"]
    for c in comps:
        lines.append(f"| {c.table} | {c.block or '–'} | {c.row} − {c.reference} | {c.metric} | {c.scenes} | "
                     f"{c.n_presets} | {c.n_seeds} | {c.n_pairs} | {c.n_unpaired} | {_fmt(c.diff)} | "
                     f"[{_fmt(c.ci_low)}, {_fmt(c.ci_high)}] | {c.verdict} |")
    return "\n".join(lines)


def basin_markdown(basin: pd.DataFrame) -> str:
    sizes = sorted(basin.t_cm.unique())
    lines = ["| scene | setting | " + " | ".join(f"{t:g} cm" for t in sizes) + " | width (cm) | iterations |",
             "|:---|:---|" + "---:|" * (len(sizes) + 2)]
    for (scene, setting), g in basin.groupby(["scene", "setting"], sort=True):
        g = g.set_index("t_cm")
        cells = [f"{g.at[t, 'success_rate']:.0%}" if t in g.index else "–" for t in sizes]
        lines.append(f"| {scene} | {setting} | " + " | ".join(cells) +
                     f" | {g['basin_width_cm'].iloc[0]:g} | {g['iters'].mean():.0f} |")
    return "\n".join(lines)


def _entry(res: TableResult | None, row: str, block: str) -> Entry | None:
    if res is None:
        return None
    return next((e for e in res.entries if e.row.key == row and e.block.name == block), None)


def _frames(entries: list[Entry], scenes) -> str:
    """' (N frames)' from the ``n_frames`` metric of the runs on ``scenes``: a verdict on a 60-frame excerpt is
    not the calibration."""
    vals = [e.runs.loc[e.runs["scene"].isin(list(scenes)), "n_frames"] for e in entries if "n_frames" in e.runs]
    vals = pd.concat(vals).dropna() if vals else pd.Series(dtype=float)
    if vals.empty:
        return ""
    lo, hi = int(vals.min()), int(vals.max())
    return f" ({lo} frames)" if lo == hi else f" ({lo}–{hi} frames)"


def calibration(res: TableResult | None) -> list[str]:
    """Issue 9, point 2: the MonoGS LDR baseline must not trivially succeed on the hard presets (mean ATE > 5 cm
    or a failure on at least one), while every configuration stays < 2 cm on ``standard``."""
    if res is None:
        return ["calibration: no ablation runs on the synthetic presets."]
    out = []
    base = _entry(res, "r1_base", "LDR")
    if base is not None:
        ps = base.per_scene
        hard = {s: ps.loc[s] for s in HARD_PRESETS if s in ps.index and ps.at[s, "state"] != "missing"}
        if hard:
            hit = [s for s, r in hard.items() if r["state"] == "FAIL" or r["n_failed_runs"] > 0
                   or r["ate_rmse_cm"] > CALIB_HARD_CM]
            desc = ", ".join(f"{s} {'FAIL' if r['state'] == 'FAIL' else _fmt(r['ate_rmse_cm']).lstrip('+') + ' cm'}"
                             + (f" ({int(r['n_failed_runs'])} failed runs)" if r["n_failed_runs"] else "")
                             for s, r in hard.items())
            out.append(f"calibration, hard presets{_frames([base], hard)}: MonoGS LDR baseline {desc}: "
                       + (f"not trivial on {', '.join(hit)} (meets > {CALIB_HARD_CM:g} cm or a failure)." if hit
                          else f"succeeds everywhere (every mean ≤ {CALIB_HARD_CM:g} cm): NOT met."))
    on_standard = [e for e in res.entries
                   if "standard" in e.per_scene.index and e.per_scene.at["standard", "state"] != "missing"]
    std = [(e.row.key, e.block.name, e.per_scene.loc["standard"]) for e in on_standard]
    if std:
        worst = max(std, key=lambda t: (t[2]["state"] == "FAIL", t[2]["ate_rmse_cm"]))
        # a failed seed is not "< 2 cm" either, even when the other seeds' mean is
        bad = [f"{k} ({b})" for k, b, r in std
               if r["state"] == "FAIL" or r["n_failed_runs"] > 0 or not r["ate_rmse_cm"] < CALIB_STANDARD_CM]
        out.append(f"calibration, standard{_frames(on_standard, ['standard'])}: {len(std)} configurations, "
                   f"worst {worst[0]} ({worst[1]}) "
                   f"{_fmt(worst[2]['ate_rmse_cm']).lstrip('+')} cm: "
                   + (f"every one < {CALIB_STANDARD_CM:g} cm (met)." if not bad else
                      f"{', '.join(bad)} at or above {CALIB_STANDARD_CM:g} cm or with a failed seed: NOT met."))
    return out


def _basis(c: Comparison) -> str:
    """What a comparison rests on: presets, seeds, paired runs, and the cells with one side only."""
    one_side = f", {c.n_unpaired} run(s) without a partner left out" if c.n_unpaired else ""
    return (f"{c.n_presets} preset{'s' if c.n_presets != 1 else ''} × {c.n_seeds} seed"
            f"{'s' if c.n_seeds != 1 else ''} ({c.n_pairs} paired runs{one_side})")


def findings(tables: dict[str, TableResult], basin: pd.DataFrame) -> list[str]:
    """The questions of issue 9, answered from the records (or said to be unanswered)."""
    out = []
    abl = tables.get("synthetic_ablation")
    out += calibration(abl)
    hard = [s for s in HARD_PRESETS if abl is not None and s in abl.scenes]
    c = compare(abl, "r8_full", "r1_base", "ate_rmse_cm", hard, block="HDR") if abl and hard else None
    if c is not None and c.n_pairs:
        out.append(f"ours_hdr − vanilla_hdr ATE on the hard presets ({c.scenes}): {_fmt(c.diff)} cm, "
                   f"{_basis(c)}, 95 % interval [{_fmt(c.ci_low)}, {_fmt(c.ci_high)}]: {c.verdict}.")
    else:
        out.append("ours_hdr vs vanilla_hdr ATE on the hard presets: no paired runs "
                   f"(`{FILL['synthetic_ablation']}`).")
    for name, res, row, ref in (("tracked", abl, "r2_log", "r1_base"),
                                ("GT poses", tables.get("gt_mapping"), "hdr_module", "vanilla_hdr")):
        c = compare(res, row, ref, "psnr_mu") if res is not None else None
        if c is not None and c.n_pairs:
            out.append(f"log − linear PSNR-µ ({name}, {res.spec.name}): {_fmt(c.diff)} dB, {_basis(c)}, "
                       f"[{_fmt(c.ci_low)}, {_fmt(c.ci_high)}]: {c.verdict}.")
        else:
            out.append(f"log vs linear PSNR-µ ({name}): no paired runs.")
    if abl is not None and abl.kendall is not None and len(abl.kendall) and "p_value" in abl.kendall:
        for _, k in abl.kendall.iterrows():
            if k["metric"] == "ate_rmse_cm" and k["n_rows"] >= 3:  # over 2 rows tau is ±1 by construction
                left = f"; left out (a preset not completed): {k['rows_left_out']}" if k["rows_left_out"] else ""
                out.append(f"Kendall τ of the {k['block']} ablation ordering by ATE against the paper's: "
                           f"{k['kendall_tau']:.2f} (p = {k['p_value']:.2g}) over {int(k['n_rows'])} rows that "
                           f"completed all {int(k['n_presets'])} presets ({k['presets']}){left}.")
    if len(basin):
        widths = basin.groupby(["scene", "setting"])["basin_width_cm"].first()
        if len(widths) <= 8:
            out.append("basin widths (cm): " + "; ".join(f"{s} {st}: {w:g}" for (s, st), w in widths.items()) + ".")
        for _, e in basin_factor_effects(basin).iterrows():
            if e.n_pairs >= 2:
                out.append(f"basin on {e.scene}, {e.factor} {e.level} − {e.reference}: success {_fmt(e.d_success_pp, 1)} "
                           f"pp [{_fmt(e.ci_low, 1)}, {_fmt(e.ci_high, 1)}], width {_fmt(e.d_width_cm)} cm, over "
                           f"{e.n_pairs} pairs of settings that differ only in it: {e.verdict}.")
    else:
        out.append(f"basin widths: no diagnostic runs (`{FILL['basin']}`).")
    return out


def build_synthetic_study(*, uri: str = DEFAULT_URI, experiment: str | None = DEFAULT_EXPERIMENT,
                          diagnose_experiment: str | None = DEFAULT_DIAGNOSE_EXPERIMENT, out: Path | str = "reports/out",
                          formats=("tex", "md", "csv"), runs_file: str | Path | None = None) -> list[Path]:
    """Write ``<out>/synthetic_study/``: each section's tables, ``comparisons.csv``, ``basin.csv``/``.png``,
    ``kendall.csv`` and ``synthetic_study.md``. Raises ``ReportError`` only when no section has data.
    ``runs_file``: every run (seed runs and basin records) from a ``report export`` CSV instead of MLflow; an
    experiment of None then means every experiment in the file."""
    out = Path(out) / "synthetic_study"
    out.mkdir(parents=True, exist_ok=True)
    runs = load_seed_runs(uri, experiment, runs_file=runs_file)  # every sweep: the study spans four of them
    written: list[Path] = []
    tables: dict[str, TableResult] = {}
    for t in STUDY_TABLES:
        res = build_table(t, runs, experiment=experiment)
        if res.entries:
            tables[t] = res
            written += write_table(res, out, formats)
    basin = basin_frame(uri, diagnose_experiment, runs_file)
    effects = basin_factor_effects(basin)
    if len(basin):
        from rawslam_exp.diagnose.basin import plot_curves

        basin.to_csv(out / "basin.csv", index=False)
        for scene, g in basin.groupby("scene"):
            p = out / f"basin_{str(scene).replace('/', '_')}.png"
            plot_curves(g, p)
            written += [p]
        written.append(out / "basin.csv")
        if len(effects) and effects.n_pairs.max() >= 2:
            effects.to_csv(out / "basin_factors.csv", index=False, float_format="%.10g")
            plot_basin_factors(basin, out / "basin_factors.png")
            written += [out / "basin_factors.csv", out / "basin_factors.png"]
    if not tables and not len(basin):
        raise ReportError(f"synthetic_study: no study runs in experiment {experiment!r} and no basin runs in "
                          f"{diagnose_experiment!r} at {runs_file or uri}; run "
                          + "; ".join(sorted(set(FILL.values()))))
    summary = runs_summary(runs)
    if len(summary):
        summary.to_csv(out / "runs.csv", index=False, float_format="%.10g")
        (out / "runs.md").write_text(runs_summary_markdown(summary) + "\n")
        written += [out / "runs.csv", out / "runs.md"]
    comps = study_comparisons(tables)
    if comps:
        p = out / "comparisons.csv"
        pd.DataFrame([{**c.__dict__, "verdict": c.verdict} for c in comps]).to_csv(p, index=False,
                                                                                  float_format="%.10g")
        written.append(p)
        if len(plot_comparisons(comps, out / "comparisons.png")):
            written.append(out / "comparisons.png")
    if "synthetic_ablation" in tables:
        abl = tables["synthetic_ablation"]
        hard = [x for x in HARD_PRESETS if x in abl.scenes]
        # the ordering over the rows that completed every hard preset (the ablation's presets; issue 16)
        abl.kendall = kendall_complete(abl, hard or None)
        p = out / "kendall.csv"
        tables["synthetic_ablation"].kendall.to_csv(p, index=False, float_format="%.10g")
        written.append(p)
    doc = ["# Synthetic study", "",
           f"From experiment `{experiment or 'every experiment'}` (seed runs) and "
           f"`{diagnose_experiment or 'every experiment'}` (basin diagnostics) in `{runs_file or uri}`.",
           "Intervals: 95 % nested bootstrap against the table's reference row, paired by (preset, seed): presets "
           "resampled as the unit, seeds within each preset; each comparison gives its presets, seeds and the runs "
           "without a partner. Kendall τ with its p-value, over the rows that completed every preset.", "",
           "## Findings", ""] + [f"- {f}" for f in findings(tables, basin)] + [""]
    titles = {"synthetic_ablation": "Ablation on the four presets", "synthetic_ablation_per_scene": "Ablation per preset",
              "stressors": "Stressor sweep", "stressors_per_scene": "Stressor sweep per preset",
              "gt_mapping": "Mapping with ground-truth poses"}
    for t in STUDY_TABLES:
        doc += [f"## {titles[t]}", ""]
        if t in tables:
            doc += [(out / f"{t}.md").read_text() if "md" in formats else f"see {t}.csv"]
            if (out / f"{t}.png").is_file():
                doc += [f"![{t}]({t}.png)", ""]
        else:
            doc += [f"No runs yet: `{FILL[t]}`.", ""]
    doc += ["## Tracking basin", ""]
    if len(basin):
        doc += [basin_markdown(basin), ""] + [f"![basin {s}](basin_{str(s).replace('/', '_')}.png)"
                                             for s in sorted(basin.scene.unique())] + [""]
        if len(effects) and effects.n_pairs.max() >= 2:
            doc += ["What each factor does (settings paired by the other factors' levels; `basin_factors.csv`):", "",
                    basin_effects_markdown(effects), "", "![basin factors](basin_factors.png)", ""]
    else:
        doc += [f"No basin runs yet: `{FILL['basin']}`.", ""]
    if len(summary):
        doc += ["## Runs", "", "Seed runs per sweep, preset and method (`runs.csv`): the ok seeds, ATE over them.", "",
                runs_summary_markdown(summary), ""]
    if comps:
        doc += ["## Paired comparisons", ""]
        if (out / "comparisons.png").is_file():
            doc += ["Each hard preset alone (its seeds) and the hard presets pooled (presets resampled), for every "
                    "ablation row against the reference and each one-component contrast:", "",
                    "![comparisons](comparisons.png)", ""]
        doc += [comparisons_markdown(comps), ""]
    p = out / "synthetic_study.md"
    p.write_text("\n".join(doc))
    written.append(p)
    return written
