"""The exports committed under reports/results/ rebuild their tables with today's report code (from the file
alone, as on a fresh clone): a change to the loaders or the table specs that breaks them fails here."""
from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

from rawslam_exp.report.study import build_synthetic_study

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "reports" / "results"
# the parts of the READMEs that state the study's findings and its runs (issue 16: "number for number")
FINDINGS = re.compile(r"<!-- study-findings:begin -->(.*?)<!-- study-findings:end -->", re.S)
RUNS_TABLE = re.compile(r"<!-- study-runs:begin -->(.*?)<!-- study-runs:end -->", re.S)
NUM = r"([+-]?\d+(?:\.\d+)?)"
# "value unit [low, high]", the unit and the bracket maybe across a line break, "(…)" around the interval allowed
QUOTED = re.compile(NUM + r"\s+(cm|dB|pp)\)?,?\s+\(?\[" + NUM + r",\s*" + NUM + r"\]")
ANY_BRACKET_WITH_A_DIGIT = re.compile(r"\[[^\]]*\d[^\]]*\]")
UNIT = {"ate_rmse_cm": "cm", "depth_l1_cm": "cm", "psnr": "dB", "psnr_mu": "dB", "psnr_mu_clean": "dB"}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    written = build_synthetic_study(runs_file=RESULTS / "synthetic_study.csv", experiment=None,
                                    diagnose_experiment=None, out=out, formats=("md", "csv"))
    return out / "synthetic_study", written


def test_the_study_export_rebuilds_the_study_from_the_file_alone(study):
    folder, written = study
    seed_runs = pd.read_csv(RESULTS / "synthetic_study.csv")
    seed_runs = seed_runs[seed_runs["tags.rawslam.role"] == "seed"]
    assert len(seed_runs) > 0 and set(seed_runs["params.scene"]) >= {"standard"}
    tmp_path = folder.parent
    doc = (folder / "synthetic_study.md").read_text()
    assert any(p.name == "synthetic_study.md" for p in written)
    assert "calibration, standard (300 frames)" in doc  # the verdict the standard chunk exists for
    per_preset = pd.read_csv(tmp_path / "synthetic_study" / "synthetic_ablation_per_scene.csv")
    # the table's cell is the mean of the file's seed runs: the LDR baseline on standard
    cell = per_preset[(per_preset["method"] == "r1_base") & (per_preset["bitdepth"] == 8)
                      & (per_preset["scene"] == "standard")]["ate_rmse_cm"]
    # the table's own sweep: gt_mapping's baseline_ldr runs on standard (GT poses, ATE 0) are another table's
    runs_of = seed_runs[(seed_runs["params.method"] == "baseline_ldr") & (seed_runs["params.scene"] == "standard")
                        & (seed_runs["tags.rawslam.sweep"] == "synthetic_ablation")]
    assert len(cell) == 1 and len(runs_of) > 0
    assert float(cell.iloc[0]) == pytest.approx(runs_of["metrics.ate_rmse_cm"].mean(), abs=1e-4)


def _quoted_values(folder: Path) -> set[tuple[str, float, float, float]]:
    """(unit, value, low, high) of every interval the study's files hold, rounded as the READMEs print them."""
    comps = pd.read_csv(folder / "comparisons.csv")
    out = {(UNIT[c.metric], round(c.diff, 2), round(c.ci_low, 2), round(c.ci_high, 2))
           for c in comps.itertuples() if c.metric in UNIT}
    basin = folder / "basin_factors.csv"
    if basin.is_file():
        out |= {("pp", round(b.d_success_pp, 1), round(b.ci_low, 1), round(b.ci_high, 1))
                for b in pd.read_csv(basin).itertuples()}
    return out


@pytest.mark.parametrize("readme", ["README.md", "reports/results/README.md"])
def test_the_readmes_quote_every_interval_from_the_rebuilt_study(study, readme):
    """Each interval the findings state is "value unit [low, high]" and is one line of comparisons.csv (or of
    basin_factors.csv): a finding left from an older export, or copied wrongly, fails here. What it cannot see is
    the prose around the numbers (which row, preset or metric they are credited to): three 2-decimal numbers
    rarely repeat across the study's lines, so a wrong attribution shows as a wrong triple only when the prose
    and the numbers were copied from different lines."""
    text = (ROOT / readme).read_text().replace("\u2212", "-")
    for marker in ("<!-- study-findings:begin -->", "<!-- study-findings:end -->"):
        # a second end marker would leave the text after the first one unchecked
        assert text.count(marker) == 1, f"{readme}: {marker} appears {text.count(marker)} times, not once"
    blocks = FINDINGS.findall(text)
    assert blocks, f"{readme}: no <!-- study-findings:begin/end --> block"
    known = _quoted_values(study[0])
    for block in blocks:
        quoted = QUOTED.findall(block)
        # anything else in brackets with a digit in it (another minus sign, "[a,b]", whole numbers …) is an
        # interval this test would not read: it fails rather than passing unchecked
        unread = ANY_BRACKET_WITH_A_DIGIT.findall(QUOTED.sub("", block))
        assert not unread, f"{readme}: intervals not written as 'value unit [low, high]': {unread}"
        digits = {"cm": 2, "dB": 2, "pp": 1}
        badly_rounded = [q for q in quoted if any(len(x.split(".")[-1]) != digits[q[1]] or "." not in x
                                                  for x in (q[0], q[2], q[3]))]
        assert not badly_rounded, f"{readme}: write cm and dB with 2 decimals, pp with 1: {badly_rounded}"
        stale = [q for q in quoted if (q[1], float(q[0]), float(q[2]), float(q[3])) not in known]
        assert not stale, f"{readme}: intervals that the rebuilt study does not hold: {stale}"


def test_the_results_readme_lists_the_runs_of_the_file(study):
    """The runs table of reports/results/README.md is runs.md of the study rebuilt from the committed export."""
    text = (RESULTS / "README.md").read_text()
    for marker in ("<!-- study-runs:begin -->", "<!-- study-runs:end -->"):
        assert text.count(marker) == 1, f"reports/results/README.md: {marker} appears {text.count(marker)} times"
    block = RUNS_TABLE.search(text)
    assert block, "reports/results/README.md: no <!-- study-runs:begin/end --> block"
    assert block.group(1).strip() == (study[0] / "runs.md").read_text().strip()
