"""The exports committed under reports/results/ rebuild their tables with today's report code (from the file
alone, as on a fresh clone): a change to the loaders or the table specs that breaks them fails here."""
from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from rawslam_exp.report.study import build_synthetic_study

RESULTS = Path(__file__).resolve().parents[1] / "reports" / "results"


def test_the_study_export_rebuilds_the_study_from_the_file_alone(tmp_path):
    runs = RESULTS / "synthetic_study.csv"
    seed_runs = pd.read_csv(runs)
    seed_runs = seed_runs[seed_runs["tags.rawslam.role"] == "seed"]
    assert len(seed_runs) > 0 and set(seed_runs["params.scene"]) >= {"standard"}
    written = build_synthetic_study(runs_file=runs, experiment=None, diagnose_experiment=None, out=tmp_path,
                                    formats=("md", "csv"))
    doc = (tmp_path / "synthetic_study" / "synthetic_study.md").read_text()
    assert any(p.name == "synthetic_study.md" for p in written)
    assert "calibration, standard (300 frames)" in doc  # the verdict the standard chunk exists for
    per_preset = pd.read_csv(tmp_path / "synthetic_study" / "synthetic_ablation_per_scene.csv")
    # the table's cell is the mean of the file's seed runs: the LDR baseline on standard
    cell = per_preset[(per_preset["method"] == "r1_base") & (per_preset["bitdepth"] == 8)
                      & (per_preset["scene"] == "standard")]["ate_rmse_cm"]
    runs_of = seed_runs[(seed_runs["params.method"] == "baseline_ldr") & (seed_runs["params.scene"] == "standard")]
    assert len(cell) == 1 and len(runs_of) > 0
    assert float(cell.iloc[0]) == pytest.approx(runs_of["metrics.ate_rmse_cm"].mean(), abs=1e-4)
