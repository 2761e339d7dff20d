"""Aggregation as the paper (DESIGN.md, Evaluation): mean over the surviving seeds per scene, then the mean over
the surviving scenes. A scene is FAIL only when every one of its seeds failed; a scene with no runs is missing
(neither FAIL nor counted). Beside each mean: the common-subset mean over the scenes every shown row completed.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from rawslam_exp.report.load import match_runs, with_current_names
from rawslam_exp.report.spec import Block, Metric, Row, TableSpec

OK, FAIL, MISSING = "ok", "FAIL", "missing"

#: Params whose non-default value makes a run a different experiment on the same scene name: a stressor
#: variant of a synthetic preset keeps the preset's name, and a GT-pose run has no tracking. A table includes
#: such runs only when its spec matches on the param (stressors.yaml, gt_mapping.yaml); runs that predate a
#: param (not recorded) count as its default.
DEFAULT_PARAMS = {"cfg.scene.synth": "defaults", "cfg.backbone.tracking.use_gt_poses": "false"}


@dataclass
class Entry:
    """One row of the spec in one block: the runs it matched, per scene and over scenes."""

    row: Row
    block: Block
    columns: list[str]
    bitdepth: str | None
    palette: str
    runs: pd.DataFrame
    per_scene: pd.DataFrame  # index: scenes; n_runs, n_failed_runs, state, <metric>, <metric>_std
    summary: dict[str, float] = field(default_factory=dict)
    common: dict[str, float] = field(default_factory=dict)
    ranks: dict[tuple[str, str], int] = field(default_factory=dict)  # (metric, scene | "mean") -> 1..3

    @property
    def key(self) -> tuple[str, str | None]:
        return self.row.key, self.bitdepth

    @property
    def n_runs(self) -> int:
        return int(self.per_scene["n_runs"].sum())

    @property
    def n_failed_runs(self) -> int:
        return int(self.per_scene["n_failed_runs"].sum())

    @property
    def n_failed_scenes(self) -> int:
        return int((self.per_scene["state"] == FAIL).sum())

    def ok_scenes(self) -> list[str]:
        return list(self.per_scene.index[self.per_scene["state"] == OK])

    def seed_table(self, metric: str) -> pd.DataFrame:
        """scene × seed values of ``metric`` over the ok runs (for standard deviations and the bootstrap)."""
        ok = self.runs[self.runs["status"] == "ok"]
        if metric not in ok.columns or ok.empty:
            return pd.DataFrame()
        return ok.pivot_table(index="scene", columns="seed", values=metric, aggfunc="mean")


@dataclass
class TableResult:
    spec: TableSpec
    metrics: dict[str, Metric]
    dataset: str | None
    scenes: list[str]
    entries: list[Entry]
    common_scenes: list[str]
    notes: list[str]
    sweep: str | None = None
    experiment: str | None = None
    published: pd.DataFrame | None = None
    kendall: pd.DataFrame | None = None


def _bitdepth(match: dict[str, str]) -> str | None:
    return match.get("bitdepth")


def choose_scenes(spec: TableSpec, runs: pd.DataFrame) -> tuple[str | None, list[str], list[str]]:
    """The dataset and scene columns: the spec's scenes (paper order) plus any other scene of that dataset that
    has runs; when the store holds none of the spec's dataset, one of the spec's ``fallback_datasets`` (default
    synthetic: a smoke sweep) that the matched runs have most of. Returns (dataset, scenes, notes)."""
    notes: list[str] = []
    datasets = Counter(runs["dataset"].dropna().astype(str)) if len(runs) else Counter()
    dataset = spec.dataset
    fallback = {d: n for d, n in datasets.items() if d in spec.fallback_datasets}
    if dataset not in datasets and fallback:
        dataset = sorted(fallback.items(), key=lambda kv: (-kv[1], kv[0]))[0][0]
        notes.append(f"no {spec.dataset} runs: showing the {dataset} scenes")
        scenes: list[str] = []
    else:
        scenes = [s for s in spec.scenes if s not in spec.exclude_scenes]
    if dataset is not None and len(runs):
        present = runs[runs["dataset"].astype(str) == dataset]["scene"].astype(str)
        extra = sorted(set(present) - set(scenes) - set(spec.exclude_scenes))
        scenes += extra
    return dataset, scenes, notes


def _per_scene(runs: pd.DataFrame, scenes: list[str], columns: list[str]) -> pd.DataFrame:
    rows = []
    for s in scenes:
        r = runs[runs["scene"] == s]
        ok = r[r["status"] == "ok"]
        rec: dict = {"scene": s, "n_runs": len(r), "n_failed_runs": len(r) - len(ok),
                     "state": MISSING if r.empty else (FAIL if ok.empty else OK)}
        for m in columns:
            vals = ok[m].dropna().astype(float) if m in ok.columns else pd.Series(dtype=float)
            rec[m] = float(vals.mean()) if len(vals) else np.nan
            rec[f"{m}_std"] = float(vals.std(ddof=1)) if len(vals) > 1 else np.nan
        rows.append(rec)
    return pd.DataFrame.from_records(rows, columns=["scene", "n_runs", "n_failed_runs", "state"]
                                     + [c for m in columns for c in (m, f"{m}_std")]).set_index("scene")


def _mean_over(ps: pd.DataFrame, metric: str, scenes: list[str]) -> float:
    sub = ps.loc[[s for s in scenes if s in ps.index]]
    sub = sub[sub["state"] == OK]
    vals = sub[metric].dropna() if metric in sub.columns else pd.Series(dtype=float)
    return float(vals.mean()) if len(vals) else np.nan


def dense_ranks(values: dict[int, float], better: str, digits: int, top: int = 3) -> dict[int, int]:
    """Rank 1..top by the printed (rounded) value; equal printed values share a rank, so a configuration that
    fills two rows (the ablation's duplicates) gets one rank in both."""
    # the printed string, not round(): round(0.5195, 3) and f"{0.5195:.3f}" disagree
    clean = {i: float(f"{v:.{digits}f}") for i, v in values.items() if v is not None and np.isfinite(v)}
    uniq = sorted(set(clean.values()), reverse=(better == "higher"))
    pos = {v: k + 1 for k, v in enumerate(uniq)}
    return {i: pos[v] for i, v in clean.items() if pos[v] <= top}


def _rank(entries: list[Entry], metrics: dict[str, Metric], scenes: list[str]) -> None:
    groups: dict[tuple, list[Entry]] = {}
    for e in entries:
        if e.row.rank:
            groups.setdefault((e.block.name, e.row.group, e.palette), []).append(e)
    for members in groups.values():
        configs = {h for e in members if "config_hash" in e.runs for h in e.runs["config_hash"].dropna()}
        if len(configs) <= 1:  # one configuration: nothing to rank it against (no lone bold "first")
            continue
        cols = sorted({c for e in members for c in e.columns})
        for m in cols:
            met = metrics[m]
            for where in ["mean", *scenes]:
                vals = {}
                for i, e in enumerate(members):
                    if m not in e.columns:
                        continue
                    vals[i] = e.summary.get(m) if where == "mean" else (
                        e.per_scene.at[where, m] if e.per_scene.at[where, "state"] == OK else np.nan)
                for i, rk in dense_ranks(vals, met.better, met.digits).items():
                    members[i].ranks[(m, where)] = rk


def _spec_params(spec: TableSpec) -> set[str]:
    keys = {k for b in spec.blocks for k in b.match}
    for r in spec.rows:
        keys |= set(r.match) | {k for bm in r.block_match.values() for k in bm}
    return keys


def default_runs(spec: TableSpec, runs: pd.DataFrame) -> pd.DataFrame:
    """``runs`` without those whose ``DEFAULT_PARAMS`` differ from the default, unless the spec matches on them;
    with ``runs_from_sweeps``, only the runs of the spec's sweeps (runs without a sweep record are kept)."""
    named = _spec_params(spec)
    runs = with_current_names(runs)
    if spec.runs_from_sweeps and "sweep" in runs.columns:
        runs = runs[runs["sweep"].isna() | runs["sweep"].isin(spec.sweeps)]
    for param, default in DEFAULT_PARAMS.items():
        if param in named or param not in runs.columns:
            continue
        value = runs[param]
        runs = runs[value.isna() | (value.astype(str).str.lower() == default)]
    return runs


def latest_per_scene_seed(runs: pd.DataFrame) -> tuple[pd.DataFrame, int]:
    """One run per (scene, seed) of a cell: the latest. Runs of other configurations can match one row (an edited
    preset, another frame count); averaging them would mix different scene data under one name. Returns the
    kept runs and how many were left out."""
    if runs.empty or "seed" not in runs.columns:
        return runs, 0
    order = runs.sort_values("start_time", kind="stable") if "start_time" in runs.columns else runs
    kept = order.drop_duplicates(["scene", "seed"], keep="last")
    return runs[runs.index.isin(kept.index)], len(runs) - len(kept)


def aggregate(spec: TableSpec, runs: pd.DataFrame, metrics: dict[str, Metric]) -> TableResult:
    """Every (row, block) of ``spec`` filled from ``runs``; entries with no runs on the table's scenes are left
    out (rows with no runs are omitted, not an error)."""
    runs = default_runs(spec, runs)
    matched = []
    for row in spec.rows:
        for block in spec.blocks:
            m = {**row.match, **block.match, **row.block_match.get(block.name, {})}
            matched.append((row, block, m, match_runs(runs, m)))
    pool = pd.concat([r for *_, r in matched]) if matched else runs.iloc[0:0]
    dataset, scenes, notes = choose_scenes(spec, pool)
    entries = []
    superseded = 0
    for row, block, m, r in matched:
        if dataset is not None:
            r = r[(r["dataset"].astype(str) == dataset) & r["scene"].isin(scenes)]
        if r.empty:
            continue
        r, dropped = latest_per_scene_seed(r)
        superseded += dropped
        cols = [c for c in block.columns if row.columns is None or c in row.columns]
        ps = _per_scene(r, scenes, cols)
        e = Entry(row=row, block=block, columns=cols, bitdepth=_bitdepth(m), palette=spec.palette(block, row),
                  runs=r, per_scene=ps)
        e.summary = {c: _mean_over(ps, c, scenes) for c in cols}
        entries.append(e)
    common = [s for s in scenes if entries and all(e.per_scene.at[s, "state"] == OK for e in entries)]
    for e in entries:
        e.common = {c: _mean_over(e.per_scene, c, common) for c in e.columns}
    _rank(entries, metrics, scenes)
    if superseded:
        notes.append(f"{superseded} older run(s) of a cell's scene and seed left out (the latest kept)")
    if entries:
        no_runs = [s for s in scenes if all(e.per_scene.at[s, "state"] == MISSING for e in entries)]
        if no_runs:
            notes.append("no runs for " + ", ".join(no_runs))
        # a study in progress: a row's mean over its own scenes is not comparable with a mean over others
        partial = {f"{e.row.label} ({e.block.name})" if len(spec.blocks) > 1 else e.row.label:
                   [s for s in scenes if s not in no_runs and e.per_scene.at[s, "state"] == MISSING]
                   for e in entries}
        partial = {k: v for k, v in partial.items() if v}
        if partial:
            notes.append("means over different scenes: " + "; ".join(f"{k} has no runs on {', '.join(v)}"
                                                                     for k, v in partial.items())
                         + " (compare rows within a scene)")
    return TableResult(spec=spec, metrics=metrics, dataset=dataset, scenes=scenes, entries=entries,
                       common_scenes=common, notes=notes)
