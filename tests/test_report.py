"""Report builders (issue 6): tables from seed runs logged in the MLflow record contract's form into a temporary
SQLite store with ``mlflow.MlflowClient`` directly, as an outside script would.

Golden files under ``tests/golden/``; regenerate them with ``RAWSLAM_UPDATE_GOLDEN=1 pytest tests/test_report.py``
after a deliberate change (and read the diff).
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rawslam_exp.report import build_table, load_seed_runs, rebuild_for_sweep, run_tables
from rawslam_exp.report import render
from rawslam_exp.report.__main__ import main as cli_main
from rawslam_exp.report.aggregate import dense_ranks
from rawslam_exp.report.spec import PAPER_TABLES, TABLES, load_spec
from rawslam_exp.report.stats import kendall_tau, paired_bootstrap, stats_frame

from test_report_store import log_seed, make_store

GOLDEN = Path(__file__).parent / "golden"
SCENES = ["bottles", "boxes", "cabin"]
ATE_BASE = {"baseline_ldr": 50.0, "ours_ldr": 25.0, "vanilla_hdr": 45.0, "ours_hdr": 22.0, "splatam_ldr": 80.0,
            "ablation_ldr_reinhard_log": 30.0, "ablation_hdr_reinhard_log": 27.0}
PSNR_BASE = {"baseline_ldr": 18.0, "ours_ldr": 20.0, "vanilla_hdr": 17.0, "ours_hdr": 19.0, "splatam_ldr": 19.5,
             "ablation_ldr_reinhard_log": 19.6, "ablation_hdr_reinhard_log": 18.9}
SCENE_OFFSET = {"bottles": 0.0, "boxes": 4.0, "cabin": 8.0, "kitchen": 1.0, "standard": 0.0}


def metrics_for(method: str, scene: str, seed: int) -> dict:
    m = {"ate_rmse_cm": ATE_BASE[method] + SCENE_OFFSET[scene] + 0.5 * seed,
         "ate_rmse_kf_cm": ATE_BASE[method] + SCENE_OFFSET[scene] + 0.25 * seed,
         "psnr": PSNR_BASE[method] + 0.1 * seed, "ssim": 0.5 + PSNR_BASE[method] / 1000.0,
         "lpips": 0.6 - PSNR_BASE[method] / 100.0, "depth_l1_all_cm": 100.0 + ATE_BASE[method],
         "depth_l1_cm": 90.0 + ATE_BASE[method], "fps": 1.0 + ATE_BASE[method] / 100.0}
    if "hdr" in method:
        m["psnr_mu"] = 20.0 + PSNR_BASE[method] / 10.0
    return m


def failed(method: str, scene: str, seed: int) -> bool:
    # splatam loses boxes in every seed (a FAIL scene); baseline loses cabin in seed 0 only (not FAIL)
    return (method == "splatam_ldr" and scene == "boxes") or (method == "baseline_ldr" and scene == "cabin" and seed == 0)


@pytest.fixture(scope="session")
def template_db(tmp_path_factory) -> Path:
    import mlflow

    path = tmp_path_factory.getbasetemp() / "report_template.db"
    if not path.exists():
        mlflow.MlflowClient(f"sqlite:///{path}").search_experiments()  # the schema migrations, once
    return path


@pytest.fixture(scope="module")
def main_store(tmp_path_factory, template_db) -> str:
    tmp = tmp_path_factory.mktemp("main_store")
    uri, client, exp = make_store(tmp, "rawslam", template_db)
    for method in ("splatam_ldr", "baseline_ldr", "ours_ldr", "vanilla_hdr", "ours_hdr"):
        for scene in SCENES:
            for seed in (0, 1):
                bad = failed(method, scene, seed)
                met = metrics_for(method, scene, seed)
                if bad:
                    met = {"ate_rmse_cm": 400.0}  # a failed run may carry metrics: never averaged
                log_seed(client, exp, method=method, scene=scene, seed=seed, metrics=met,
                         status="failed" if bad else "ok", sweep="main")
    for method in ("ablation_ldr_reinhard_log", "ablation_hdr_reinhard_log"):
        for scene in SCENES:
            for seed in (0, 1):
                log_seed(client, exp, method=method, scene=scene, seed=seed, metrics=metrics_for(method, scene, seed),
                         sweep="ablation")
    # another sweep's run on a further scene: in the tables without --sweep, not with --sweep main
    log_seed(client, exp, method="ours_hdr", scene="kitchen", seed=0, metrics=metrics_for("ours_hdr", "kitchen", 0),
             sweep="other")
    # an interrupted record (left RUNNING) and a superseded one: neither counts
    run = client.create_run(exp, tags={"rawslam.role": "seed", "rawslam.status": "ok", "rawslam.sweep": "main"})
    for k, v in {"backbone": "monogs", "dataset": "rawslam", "scene": "bottles", "bitdepth": "16", "loss": "reinhard",
                 "param": "log", "weighting": "scharr", "ssim_term": "true", "seed": "7", "method": "ours_hdr",
                 "config_hash": "x"}.items():
        client.log_param(run.info.run_id, k, v)
    client.log_metric(run.info.run_id, "ate_rmse_cm", 999.0)
    old = log_seed(client, exp, method="ours_ldr", scene="bottles", seed=9, metrics={"ate_rmse_cm": 999.0}, sweep="main")
    client.set_tag(old, "rawslam.superseded_by", "newer")
    # a parent (config) run: not a seed run
    parent = client.create_run(exp, tags={"rawslam.role": "config", "rawslam.sweep": "main"})
    client.log_metric(parent.info.run_id, "ate_rmse_cm", 999.0)
    client.set_terminated(parent.info.run_id, "FINISHED")
    return uri


@pytest.fixture(scope="module")
def smoke_store(tmp_path_factory, template_db) -> str:
    """What `+sweep=smoke` logs: one seed per configuration on synthetic/standard, experiment rawslam-debug."""
    tmp = tmp_path_factory.mktemp("smoke_store")
    uri, client, exp = make_store(tmp, "rawslam-debug", template_db)
    for method in ("baseline_ldr", "ablation_ldr_reinhard_log", "ours_ldr", "vanilla_hdr", "ablation_hdr_reinhard_log",
                   "ours_hdr"):
        log_seed(client, exp, method=method, scene="standard", dataset="synthetic", seed=0,
                 metrics=metrics_for(method, "standard", 0), sweep="smoke")
    return uri


def check_golden(name: str, text: str) -> None:
    path = GOLDEN / name
    if os.environ.get("RAWSLAM_UPDATE_GOLDEN"):
        path.write_text(text)
    assert path.is_file(), f"missing golden file {path}; create it with RAWSLAM_UPDATE_GOLDEN=1"
    assert text == path.read_text(), f"{name} differs from {path} (RAWSLAM_UPDATE_GOLDEN=1 rewrites it)"


def entry(res, key, bitdepth=None):
    found = [e for e in res.entries if e.row.key == key and (bitdepth is None or e.bitdepth == bitdepth)]
    assert len(found) == 1, (key, bitdepth, [(e.row.key, e.bitdepth) for e in res.entries])
    return found[0]


# --- loading ---------------------------------------------------------------------------------------------

def test_loader_reads_finished_seed_runs_only(main_store):
    runs = load_seed_runs(main_store, "rawslam")
    assert len(runs) == 5 * 3 * 2 + 2 * 3 * 2 + 1  # no RUNNING, superseded or parent run
    assert (runs["ate_rmse_cm"] < 999).all()
    assert set(runs["status"]) == {"ok", "failed"}
    assert runs["bitdepth"].map(type).eq(str).all()  # params stay strings
    only = load_seed_runs(main_store, "rawslam", sweep="main")
    assert len(only) == 30 and set(only["sweep"]) == {"main"}


def test_missing_experiment_and_store_name_the_uri(main_store, tmp_path, capsys):
    with pytest.raises(Exception) as err:
        load_seed_runs(main_store, "nope")
    assert "nope" in str(err.value) and main_store in str(err.value)
    absent = f"sqlite:///{tmp_path}/absent.db"
    assert cli_main(["main", "--tracking-uri", absent, "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "absent.db").exists()  # reading never creates a store
    assert "absent.db" in capsys.readouterr().err


# --- aggregation -------------------------------------------------------------------------------------------

def test_failure_counting_fail_cells_and_common_subset(main_store):
    runs = load_seed_runs(main_store, "rawslam", sweep="main")
    res = build_table("main", runs, experiment="rawslam", sweep="main")
    sp = entry(res, "splatam_ldr")
    assert (sp.n_runs, sp.n_failed_runs, sp.n_failed_scenes) == (6, 2, 1)
    assert sp.per_scene.at["boxes", "state"] == "FAIL"
    assert sp.summary["ate_rmse_cm"] == pytest.approx((80.25 + 88.25) / 2)  # surviving scenes only
    base = entry(res, "baseline_ldr")
    assert base.per_scene.at["cabin", "state"] == "ok"  # one of two seeds failed: not FAIL
    assert base.per_scene.at["cabin", "ate_rmse_cm"] == pytest.approx(58.5)  # the surviving seed
    assert (base.n_failed_runs, base.n_failed_scenes) == (1, 0)
    assert base.summary["ate_rmse_cm"] == pytest.approx((50.25 + 54.25 + 58.5) / 3)
    assert res.common_scenes == ["bottles", "cabin"]
    assert base.common["ate_rmse_cm"] == pytest.approx((50.25 + 58.5) / 2)
    assert "no runs for" in " ".join(res.notes) and "kitchen" in " ".join(res.notes)
    # psnr_mu is absent for 8-bit runs: no value, never a placeholder
    assert np.isnan(base.summary["psnr_mu"])


def test_rows_without_runs_are_omitted_and_sweep_filter(main_store):
    runs = load_seed_runs(main_store, "rawslam")
    res = build_table("main", runs)
    assert {e.row.key for e in res.entries} == {"splatam_ldr", "baseline_ldr", "ours_ldr", "vanilla_hdr", "ours_hdr"}
    assert "kitchen" in res.scenes  # the other sweep's scene
    assert entry(res, "ours_hdr").per_scene.at["kitchen", "state"] == "ok"
    # only ours_hdr ran kitchen: the other rows' means cover other scenes, and the table says so
    note = next(n for n in res.notes if n.startswith("means over different scenes"))
    assert note.count("has no runs on kitchen") == 4 and "Ours (HDR)" not in note.split(":", 1)[1]
    assert note[0].upper() + note[1:] + "." in render.to_markdown(res)   # the caption says it too
    res = build_table("main", load_seed_runs(main_store, "rawslam", sweep="main"))
    assert entry(res, "ours_hdr").per_scene.at["kitchen", "state"] == "missing"
    assert not any(n.startswith("means over different scenes") for n in res.notes)  # kitchen: no runs at all
    empty = build_table("tum", runs)
    assert empty.entries == [] and "No runs match" in render.to_markdown(empty)


def test_ranks_within_groups_and_palettes(main_store):
    res = build_table("main", load_seed_runs(main_store, "rawslam", sweep="main"))
    # LDR rows: ours_ldr lowest ATE, then baseline, then splatam; HDR rows ranked separately
    assert entry(res, "ours_ldr").ranks[("ate_rmse_cm", "mean")] == 1
    assert entry(res, "baseline_ldr").ranks[("ate_rmse_cm", "mean")] == 2
    assert entry(res, "splatam_ldr").ranks[("ate_rmse_cm", "mean")] == 3
    assert entry(res, "ours_hdr").ranks[("ate_rmse_cm", "mean")] == 1
    assert entry(res, "vanilla_hdr").ranks[("ate_rmse_cm", "mean")] == 2
    assert entry(res, "ours_ldr").ranks[("psnr", "mean")] == 1  # higher is better
    tex = render.to_latex(res)
    assert r"\cellcolor[HTML]{FF9999}\textbf{" in tex and r"\cellcolor[HTML]{99E4B0}\textbf{" in tex
    assert r"\cellcolor[HTML]{FCDFD8}\underline{" in tex and r"\cellcolor[HTML]{d8fcdb}\underline{" in tex
    assert r"SplaTAM (\textcolor{red}{\textbf{1}})" in tex


def test_dense_ranks_share_printed_ties():
    assert dense_ranks({0: 1.004, 1: 1.001, 2: 2.0, 3: 3.0, 4: np.nan}, "lower", 2) == {0: 1, 1: 1, 2: 2, 3: 3}
    assert dense_ranks({0: 1.0, 1: 2.0, 2: 3.0, 3: 4.0}, "higher", 2) == {3: 1, 2: 2, 1: 3}


def test_ate_per_scene_excludes_reference_rows_from_ranks(main_store, tmp_path, template_db):
    uri, client, exp = make_store(tmp_path, "rawslam", template_db)
    for scene in ("bottles", "boxes"):
        log_seed(client, exp, method="orbslam2", scene=scene, seed=0, params={"backbone": "orbslam2", "bitdepth": "8"},
                 metrics={"ate_rmse_cm": 1.0})
        log_seed(client, exp, method="ours_ldr", scene=scene, seed=0, metrics=metrics_for("ours_ldr", scene, 0))
    res = build_table("ate_per_scene", load_seed_runs(uri, "rawslam"))
    assert entry(res, "orbslam2_ldr").ranks == {}  # printed, not ranked (paper)
    assert entry(res, "ours_ldr").ranks[("ate_rmse_cm", "bottles")] == 1


def test_duplicate_ablation_rows_filled_from_one_configuration(smoke_store):
    res = build_table("ablation", load_seed_runs(smoke_store, "rawslam-debug"))
    assert res.dataset == "synthetic" and res.scenes == ["standard"]
    r4, r7 = entry(res, "r4_reinhard_log", "8"), entry(res, "r7_ssim", "8")
    assert r4.runs["run_id"].tolist() == r7.runs["run_id"].tolist()  # one configuration, two rows
    assert r4.summary == r7.summary and r4.ranks == r7.ranks
    r4h, r5h = entry(res, "r4_reinhard_log", "16"), entry(res, "r5_no_ssim", "16")
    assert r4h.runs["run_id"].tolist() == r5h.runs["run_id"].tolist()
    assert {(e.row.key, e.bitdepth) for e in res.entries} == {
        ("r1_base", "8"), ("r4_reinhard_log", "8"), ("r7_ssim", "8"), ("r8_full", "8"),
        ("r1_base", "16"), ("r4_reinhard_log", "16"), ("r5_no_ssim", "16"), ("r8_full", "16")}
    md = render.to_markdown(res)
    assert "✓" in md and "✗" in md and "*" in md


# --- golden files --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("table", ["main", "ate_per_scene", "render_per_scene"])
def test_golden_main_store(main_store, table):
    res = build_table(table, load_seed_runs(main_store, "rawslam", sweep="main"), experiment="rawslam", sweep="main")
    check_golden(f"{table}.tex", render.to_latex(res))
    check_golden(f"{table}.md", render.to_markdown(res))
    check_golden(f"{table}.csv", render.to_csv(res))


@pytest.mark.parametrize("table", ["ablation", "ablation_per_scene"])
def test_golden_smoke_ablation(smoke_store, table):
    res = build_table(table, load_seed_runs(smoke_store, "rawslam-debug"), experiment="rawslam-debug")
    check_golden(f"{table}.tex", render.to_latex(res))
    check_golden(f"{table}.md", render.to_markdown(res))
    check_golden(f"{table}.csv", render.to_csv(res))


def test_csv_columns_and_mean_rows(main_store):
    res = build_table("ate_per_scene", load_seed_runs(main_store, "rawslam", sweep="main"))
    df = pd.read_csv(pd.io.common.StringIO(render.to_csv(res)))
    assert list(df.columns) == ["method", "bitdepth", "scene", "ate_rmse_cm", "n_runs", "n_failed_runs",
                                "n_failed_scenes"]
    mean = df[(df["method"] == "splatam_ldr") & (df["scene"] == "mean")].iloc[0]
    assert mean["n_failed_scenes"] == 1 and mean["ate_rmse_cm"] == pytest.approx(84.25)
    boxes = df[(df["method"] == "splatam_ldr") & (df["scene"] == "boxes")].iloc[0]
    assert np.isnan(boxes["ate_rmse_cm"]) and boxes["n_failed_runs"] == boxes["n_runs"] == 2
    main = pd.read_csv(pd.io.common.StringIO(render.to_csv(build_table("main", load_seed_runs(main_store, "rawslam")))))
    assert list(main.columns)[:2] == ["method", "bitdepth"] and list(main.columns)[-3:] == [
        "n_runs", "n_failed_runs", "n_failed_scenes"]
    # unrounded
    assert main[main["method"] == "baseline_ldr"]["ate_rmse_cm"].iloc[0] == pytest.approx(163 / 3, abs=1e-8)


def test_ate_choice(main_store):
    res = build_table("main", load_seed_runs(main_store, "rawslam", sweep="main"), ate="ate_rmse_kf_cm")
    assert "ate_rmse_kf_cm" in res.entries[0].columns and "ate_rmse_cm" not in res.entries[0].columns
    assert entry(res, "ours_ldr").summary["ate_rmse_kf_cm"] == pytest.approx(25.0 + 4.0 + 0.125)


# --- against the paper -----------------------------------------------------------------------------------------

def test_compare_published_columns_deltas_and_kendall(main_store, tmp_path):
    runs = load_seed_runs(main_store, "rawslam", sweep="main")
    res = build_table("main", runs, compare=True)
    df = pd.read_csv(pd.io.common.StringIO(render.to_csv(res, compare=True)))
    row = df[df["method"] == "ours_hdr"].iloc[0]
    assert row["ate_rmse_cm_paper"] == pytest.approx(24.15)  # rawslam_paper.tex:378
    assert row["ate_rmse_cm_delta"] == pytest.approx(row["ate_rmse_cm"] - 24.15)
    k = res.kendall.set_index("metric")
    # our LDR+HDR ATE order (ours_hdr 26.25 < ours_ldr 29.25 < vanilla 49.25 < baseline 54.3 < splatam 84.25)
    # against the paper's (24.15 < 25.97 < 49.43 < 56.84 < 89.29): the same order
    assert k.loc["ate_rmse_cm", "kendall_tau"] == pytest.approx(1.0)
    assert k.loc["ate_rmse_cm", "n_rows"] == 5
    md = render.to_markdown(res, compare=True)
    assert "| paper | Δ |" in md and "Kendall τ" in md
    written = run_tables(["main"], uri=main_store, experiment="rawslam", sweep="main", out=tmp_path, compare=True)
    assert (tmp_path / "main.kendall.csv") in written["main"]


def test_published_values_match_spec_rows():
    for t in PAPER_TABLES:
        spec = load_spec(t)
        assert spec.published is not None and spec.published.is_file(), t
        if spec.layout == "dataset":
            continue
        pub = pd.read_csv(spec.published, dtype={"bitdepth": str})
        keys = {r.key for r in spec.rows}
        assert set(pub["method"]) <= keys, (t, set(pub["method"]) - keys)
        assert pub["source"].str.startswith("rawslam_paper.tex:").all()


def test_published_smoke_sweep_not_compared_against_paper(smoke_store):
    res = build_table("ablation", load_seed_runs(smoke_store, "rawslam-debug"), compare=True)
    assert res.published is None and any("not compared" in n for n in res.notes)


def test_kendall_and_bootstrap():
    assert kendall_tau([1, 2, 3], [10, 20, 30]) == pytest.approx(1.0)
    assert kendall_tau([1, 2, 3], [30, 20, 10]) == pytest.approx(-1.0)
    assert np.isnan(kendall_tau([1], [1]))
    lo, hi = paired_bootstrap(np.array([2.0, 2.0, 2.0]))
    assert lo == hi == 2.0
    lo, hi = paired_bootstrap(np.array([-1.0, 0.0, 1.0, 2.0]))
    assert lo < 0.5 < hi


def test_stats_std_ci_and_wins(main_store):
    res = build_table("main", load_seed_runs(main_store, "rawslam", sweep="main"))
    st = stats_frame(res).set_index(["method", "metric"])
    ours = st.loc[("ours_ldr", "ate_rmse_cm")]
    assert ours["reference"] == "baseline_ldr"
    assert ours["n_paired_scenes"] == 3 and ours["wins"] == 3 and ours["losses"] == 0
    assert ours["ci_low"] <= ours["diff_to_reference"] <= ours["ci_high"] < 0
    assert ours["std_seeds"] == pytest.approx(np.std([29.0, 29.5], ddof=1))  # per-seed means over scenes
    # one block: every row pairs with the table's reference (the paper compares Vanilla HDR with MonoGS too)
    assert st.loc[("vanilla_hdr", "ate_rmse_cm")]["diff_to_reference"] == pytest.approx((-5 - 5 - 5.25) / 3)


# --- CLI, callback, LaTeX ---------------------------------------------------------------------------------------

def test_cli_writes_all_formats(main_store, tmp_path):
    out = tmp_path / "out"
    assert cli_main(["all", "--tracking-uri", main_store, "--out", str(out), "--compare-published",
                     "--data-root", str(tmp_path / "none")]) == 0
    runs = load_seed_runs(main_store, "rawslam")
    for t in TABLES:
        # issue 18: a table no run matches is not written (dataset reads scene folders, not runs: as before)
        matched = t == "dataset" or any(e.n_runs for e in build_table(t, runs).entries)
        for f in ("tex", "md", "csv"):
            assert (out / f"{t}.{f}").is_file() == matched, (t, f, matched)
    assert (out / "main.md").is_file() and not (out / "tum.md").exists()  # the store has no TUM runs
    assert cli_main(["ablation", "--tracking-uri", main_store, "--out", str(out / "md"), "--format", "md"]) == 0
    assert sorted(p.name for p in (out / "md").iterdir()) == ["ablation.md"]


def test_rebuild_for_sweep_writes_its_tables_and_never_raises(smoke_store, tmp_path):
    from omegaconf import OmegaConf

    cfg = OmegaConf.create({"sweep_name": "smoke", "mlflow": {"uri": smoke_store, "experiment": "rawslam-debug"}})
    written = rebuild_for_sweep(cfg, out_root=tmp_path)
    assert set(written) == {"ablation", "ablation_per_scene"}
    tex = (tmp_path / "smoke" / "ablation.tex").read_text()
    assert r"\cellcolor[HTML]{99E4B0}" in tex and r"\cellcolor[HTML]{FF9999}" in tex
    bad = OmegaConf.create({"sweep_name": "smoke", "mlflow": {"uri": f"sqlite:///{tmp_path}/no.db", "experiment": "x"}})
    assert rebuild_for_sweep(bad, out_root=tmp_path) == {}
    assert rebuild_for_sweep(OmegaConf.create({}), out_root=tmp_path) == {}


def test_latex_compiles(main_store, smoke_store, tmp_path):
    if shutil.which("pdflatex") is None:
        pytest.skip("pdflatex not installed")
    res = [build_table("main", load_seed_runs(main_store, "rawslam"), compare=True),
           build_table("render_per_scene", load_seed_runs(main_store, "rawslam")),
           build_table("ablation", load_seed_runs(smoke_store, "rawslam-debug"))]
    body = "\n".join(render.to_latex(r, compare=True) for r in res)
    doc = ("\\documentclass{article}\n" + render.LATEX_PREAMBLE + "\\usepackage[margin=0.5cm,landscape]{geometry}\n"
           "\\begin{document}\n" + body + "\n\\end{document}\n")
    (tmp_path / "t.tex").write_text(doc)
    proc = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "t.tex"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:]


def test_tum_caption_names_missing_sequences_and_per_scene_paper_lines(tmp_path, template_db):
    uri, client, exp = make_store(tmp_path, "rawslam", template_db)
    for method, ate in (("baseline_ldr", 2.5), ("ours_ldr", 2.0)):
        for seed in (0, 1):
            log_seed(client, exp, method=method, scene="fr1_desk", dataset="tum", seed=seed, sweep="tum",
                     metrics={"ate_rmse_cm": ate + 0.1 * seed})
    res = build_table("tum", load_seed_runs(uri, "rawslam"), compare=True)
    assert res.dataset == "tum" and res.scenes == ["fr1_desk", "fr2_xyz", "fr3_office"]
    md = render.to_markdown(res, compare=True)
    assert "no runs for fr2_xyz, fr3_office" in md.lower()
    assert "| paper | 2.09 | 1.29 | 2.13 | 1.84 |" in md  # rawslam_paper.tex:402
    assert "| Δ | +0.46 | – | – | +0.71 |" in md  # ours 2.55 on fr1_desk, mean over the one sequence run
    df = pd.read_csv(pd.io.common.StringIO(render.to_csv(res, compare=True)))
    mean = df[(df["method"] == "ours_ldr") & (df["scene"] == "mean")].iloc[0]
    assert mean["ate_rmse_cm_paper"] == pytest.approx(1.64) and mean["ate_rmse_cm_delta"] == pytest.approx(2.05 - 1.64)


def test_compare_published_reads_ate_paper_cm_by_default(main_store, tmp_path, monkeypatch):
    """--compare-published compares each backbone's own ATE protocol (ate_paper_cm) unless --ate says otherwise."""
    import rawslam_exp.report.__main__ as cli

    seen = []
    monkeypatch.setattr(cli, "run_tables", lambda tables, **kw: seen.append(kw["ate"]) or {})
    assert cli.main(["main", "--tracking-uri", main_store, "--out", str(tmp_path), "--compare-published"]) == 0
    assert cli.main(["main", "--tracking-uri", main_store, "--out", str(tmp_path)]) == 0
    assert cli.main(["main", "--tracking-uri", main_store, "--out", str(tmp_path), "--compare-published",
                     "--ate", "ate_rmse_cm"]) == 0
    assert seen == ["ate_paper_cm", "ate_rmse_cm", "ate_rmse_cm"]
    res = build_table("main", load_seed_runs(main_store, "rawslam", sweep="main"), ate="ate_paper_cm", compare=True)
    assert "ate_paper_cm" in res.entries[0].columns and any("ate_paper_cm" in n for n in res.notes)
