"""End to end (slow, ~4 min on 2 CPU cores): the smoke sweep, then its ablation table (issue 6, "Done when")."""
from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.slow
def test_smoke_sweep_then_ablation_table(tmp_path):
    run = lambda *args: subprocess.run([sys.executable, *args], cwd=tmp_path, capture_output=True, text=True,  # noqa: E731
                                       timeout=1800)
    sweep = run("-m", "rawslam_exp", "-m", "+sweep=smoke")
    assert sweep.returncode == 0, sweep.stdout[-3000:] + sweep.stderr[-3000:]
    # the multirun callback rebuilt the sweep's tables
    assert (tmp_path / "reports" / "out" / "smoke" / "ablation.tex").is_file()
    rep = run("-m", "rawslam_exp.report", "ablation", "--experiment", "rawslam-debug")
    assert rep.returncode == 0, rep.stderr
    out = tmp_path / "reports" / "out"
    tex = (out / "ablation.tex").read_text()
    assert r"\cellcolor[HTML]{99E4B0}" in tex and r"\cellcolor[HTML]{FF9999}" in tex
    assert "**" in (out / "ablation.md").read_text()
    csv = (out / "ablation.csv").read_text().splitlines()
    assert csv[0].startswith("method,bitdepth,ate_rmse_cm") and len(csv) == 1 + 8  # 4 rows per bit depth
