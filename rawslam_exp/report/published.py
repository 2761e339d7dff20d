"""The paper's published values (``reports/published/*.csv``, transcribed from ``paper/rawslam_paper.tex``; each
line names its source line) and the comparison with ours: paper values, deltas, Kendall's tau per metric.

The CSVs share our CSV's columns: ``method, bitdepth, [scene,] <contract metric names>, n_failed_scenes``;
an empty cell is a value the paper does not give ("-" or FAIL; FAIL scenes have ``n_failed_scenes`` = 1).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from rawslam_exp.report.aggregate import Entry, TableResult
from rawslam_exp.report.spec import ATE_METRICS, TableSpec
from rawslam_exp.report.stats import kendall_tau


def load_published(spec: TableSpec) -> pd.DataFrame | None:
    if spec.published is None or not spec.published.is_file():
        return None
    df = pd.read_csv(spec.published, dtype={"method": str, "bitdepth": str, "scene": str})
    return df


def _paper_column(metric: str) -> str:
    # the paper reports one ATE; --ate ate_mean_cm / ate_rmse_kf_cm are compared against it, as noted
    return "ate_rmse_cm" if metric in ATE_METRICS else metric


def paper_value(pub: pd.DataFrame | None, e: Entry, metric: str, scene: str | None = None) -> float:
    if pub is None:
        return float("nan")
    col = _paper_column(metric)
    if col not in pub.columns:
        return float("nan")
    sel = pub[(pub["method"] == e.row.key) & (pub["bitdepth"].astype(str) == str(e.bitdepth))]
    if "scene" in pub.columns:
        sel = sel[sel["scene"] == (scene or "mean")]
    elif scene not in (None, "mean"):
        return float("nan")
    vals = sel[col].dropna()
    return float(vals.iloc[0]) if len(vals) else float("nan")


def paper_failed_scenes(pub: pd.DataFrame | None, e: Entry) -> float:
    if pub is None or "n_failed_scenes" not in pub.columns:
        return float("nan")
    sel = pub[(pub["method"] == e.row.key) & (pub["bitdepth"].astype(str) == str(e.bitdepth))]
    if "scene" in pub.columns:
        sel = sel[sel["scene"] == "mean"]
    return float(sel["n_failed_scenes"].iloc[0]) if len(sel) else float("nan")


def kendall_frame(res: TableResult) -> pd.DataFrame:
    """Per block and metric: Kendall's tau between our across-scene means and the paper's, over the rows that
    have both (ties in either ordering handled by tau-b)."""
    out = []
    pub = res.published
    for block in res.spec.blocks:
        members = [e for e in res.entries if e.block.name == block.name]
        for m in block.columns:
            pairs = [(e.row.key, e.summary.get(m), paper_value(pub, e, m)) for e in members if m in e.columns]
            pairs = [(k, o, p) for k, o, p in pairs if o is not None and np.isfinite(o) and np.isfinite(p)]
            out.append({"block": block.name, "metric": m, "n_rows": len(pairs),
                        "kendall_tau": kendall_tau([o for _, o, _ in pairs], [p for *_, p in pairs]),
                        "rows": " ".join(k for k, *_ in pairs)})
    return pd.DataFrame.from_records(out, columns=["block", "metric", "n_rows", "kendall_tau", "rows"])
