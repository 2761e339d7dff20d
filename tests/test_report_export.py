"""Issue 16, item 1: runs kept as data. ``report export`` writes the seed runs and ``diagnose basin`` records of a
store as one CSV in MLflow's search_runs layout; every report rebuilds from it (``--runs FILE``) exactly as from
MLflow."""
from __future__ import annotations

import pandas as pd
import pytest

from rawslam_exp.report import build_table, load_seed_runs, render
from rawslam_exp.report.__main__ import main as cli_main
from rawslam_exp.report.load import ReportError, read_runs_file
from rawslam_exp.report.study import basin_frame

from test_report_store import log_seed, make_store

PRESETS = ["dark_candles", "high_contrast"]


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    from mlflow.entities import Metric

    tmp = tmp_path_factory.mktemp("export_store")
    uri, client, exp = make_store(tmp, "study")
    base = {"baseline_ldr": 6.0, "vanilla_hdr": 5.0, "ours_hdr": 4.0}
    for method, ate in base.items():
        for k, scene in enumerate(PRESETS):
            for seed in (0, 1):
                m = {"ate_rmse_cm": ate + k + 0.1 * seed + 1e-9 / 3, "psnr": 20.0 + seed / 3, "ssim": 0.8}
                if method != "baseline_ldr":
                    m["psnr_mu"] = 25.0 + k
                status = "failed" if (method, scene, seed) == ("ours_hdr", "high_contrast", 1) else "ok"
                if (method, scene, seed) == ("vanilla_hdr", "dark_candles", 0):  # rerun: the latest one counts
                    log_seed(client, exp, method=method, scene=scene, seed=seed, dataset="synthetic",
                             metrics={**m, "ate_rmse_cm": 99.0}, sweep="synthetic_ablation")
                log_seed(client, exp, method=method, scene=scene, seed=seed, dataset="synthetic", metrics=m,
                         status=status, sweep="synthetic_ablation")
    # an interrupted record (RUNNING) is read by neither source
    run = client.create_run(exp, tags={"rawslam.role": "seed", "rawslam.status": "ok"})
    client.log_param(run.info.run_id, "method", "ours_hdr")
    diag = client.create_experiment("study-diagnose", artifact_location=str(tmp / "artifacts-diag"))
    for scene, width in (("synthetic/high_contrast", 2.0), ("synthetic/dark_candles", 1.0)):
        r = client.create_run(diag, tags={"rawslam.diagnostic": "basin"})
        for k, v in dict(scene=scene, loss="l1", param="linear", weighting="none", ssim_term="false",
                         bitdepth="16").items():
            client.log_param(r.info.run_id, k, v)
        client.log_batch(r.info.run_id, metrics=[Metric("success_rate", v, 0, s) for s, v in
                                                 ((10, 1.0), (20, 0.5), (40, 0.0))]
                         + [Metric("iters_mean", v, 0, s) for s, v in ((10, 30.0), (20, 55.5), (40, 100.0))]
                         + [Metric("basin_width_cm", width, 0, 0)])
        client.set_terminated(r.info.run_id, "FINISHED")
    path = tmp / "runs.csv"
    assert cli_main(["export", "--experiment", "study", "--experiment", "study-diagnose", "--out", str(path),
                     "--tracking-uri", uri]) == 0
    return uri, path


def test_export_is_mlflows_search_runs_layout(store):
    _, path = store
    df = read_runs_file(path)
    for col in ("run_id", "status", "start_time", "experiment_name", "params.method", "metrics.ate_rmse_cm",
                "tags.rawslam.role", "history.success_rate"):
        assert col in df.columns, col
    assert set(df["experiment_name"]) == {"study", "study-diagnose"}
    assert len(df) == 3 * 2 * 2 + 1 + 1 + 2  # seed runs, the superseded-by-time rerun, RUNNING, two basin records
    assert df["params.bitdepth"].dropna().isin(["8", "16"]).all()  # params stay strings


def test_tables_and_seed_runs_from_the_file_equal_mlflow(store):
    uri, path = store
    a = load_seed_runs(uri, "study")
    b = load_seed_runs(None, None, runs_file=path)
    key = lambda df: df.sort_values("run_id").reset_index(drop=True)[sorted(df.columns)]  # noqa: E731
    pd.testing.assert_frame_equal(key(a), key(b))
    assert len(a) == 12 and not (a["ate_rmse_cm"] == 99.0).any()
    ta, tb = build_table("synthetic_ablation", a), build_table("synthetic_ablation", b)
    assert render.to_csv(ta) == render.to_csv(tb) and render.to_markdown(ta) == render.to_markdown(tb)
    pd.testing.assert_frame_equal(basin_frame(uri, "study-diagnose"), basin_frame(None, None, path))
    assert len(basin_frame(None, None, path)) == 6


def test_report_cli_builds_the_study_from_the_file_alone(store, tmp_path):
    uri, path = store
    names = ["--experiment", "study", "--diagnose-experiment", "study-diagnose"]
    assert cli_main(["synthetic_study", "--runs", str(path), "--out", str(tmp_path / "alone")]) == 0
    assert cli_main(["synthetic_study", "--runs", str(path), *names, "--out", str(tmp_path / "file")]) == 0
    assert cli_main(["synthetic_study", "--tracking-uri", uri, *names, "--out", str(tmp_path / "mlflow")]) == 0
    a, b = tmp_path / "file" / "synthetic_study", tmp_path / "mlflow" / "synthetic_study"
    alone = tmp_path / "alone" / "synthetic_study"
    for name in ("synthetic_ablation.csv", "synthetic_ablation.md", "basin.csv", "comparisons.csv", "kendall.csv"):
        assert (a / name).read_text() == (b / name).read_text(), name
    for name in ("synthetic_ablation.csv", "basin.csv", "comparisons.csv", "kendall.csv"):  # every experiment
        assert (alone / name).read_text() == (b / name).read_text(), name
    strip = lambda p: [ln for ln in p.read_text().splitlines() if not ln.startswith("From ")]  # noqa: E731
    assert strip(a / "synthetic_study.md") == strip(b / "synthetic_study.md")
    assert cli_main(["synthetic_ablation", "--runs", str(path), "--out", str(tmp_path / "t1")]) == 0
    assert cli_main(["synthetic_ablation", "--tracking-uri", uri, "--experiment", "study",
                     "--out", str(tmp_path / "t2")]) == 0
    assert (tmp_path / "t1" / "synthetic_ablation.csv").read_text() == \
        (tmp_path / "t2" / "synthetic_ablation.csv").read_text()


def test_a_bad_runs_file_is_named(tmp_path):
    with pytest.raises(ReportError, match="not found"):
        read_runs_file(tmp_path / "none.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(ReportError, match=f"{bad}: missing column"):
        read_runs_file(bad)
    assert cli_main(["main", "--runs", str(bad), "--out", str(tmp_path)]) == 2


def test_import_brings_the_file_back_as_runs_that_resume_finds(store, tmp_path):
    """A new machine has only the repository: ``report import`` logs the export into a fresh store; exporting
    that store writes the file's rows again, a second import adds nothing, and resume's lookup finds a seed."""
    from rawslam_exp.records.seed_log import find_finished_seed

    _, path = store
    uri = f"sqlite:///{tmp_path / 'fresh.db'}"
    assert cli_main(["import", "--runs", str(path), "--tracking-uri", uri]) == 0
    again = tmp_path / "again.csv"
    assert cli_main(["export", "--experiment", "study", "--experiment", "study-diagnose", "--out", str(again),
                     "--tracking-uri", uri]) == 0
    a, b = read_runs_file(path), read_runs_file(again)
    assert len(a) == len(b) == 16
    key = lambda df: df.drop(columns=["experiment_id"]).sort_values("run_id").reset_index(drop=True)  # noqa: E731
    pd.testing.assert_frame_equal(key(a), key(b)[key(a).columns])
    assert set(b.columns) == set(a.columns)

    from rawslam_exp.report.import_runs import import_runs

    assert import_runs(path, uri) == {"imported": 0, "skipped": 16}
    row = a[(a["params.method"] == "ours_hdr") & (a["params.scene"] == "high_contrast") & (a["params.seed"] == "1")
            & (a["status"] == "FINISHED")].iloc[0]
    found = find_finished_seed(uri, "study", row["tags.rawslam.config_hash"], 1, with_status=True)
    assert found is not None and found[1] == "failed"  # a failed verdict is a result: resume keeps it
    assert find_finished_seed(uri, "study", row["tags.rawslam.config_hash"], 7) is None
    assert basin_frame(uri, "study-diagnose").equals(basin_frame(None, None, path))


def test_import_names_a_bad_file(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("run_id,status,start_time,experiment_name\nx,DONE,0,e\n")
    assert cli_main(["import", "--runs", str(bad), "--tracking-uri", f"sqlite:///{tmp_path / 'm.db'}"]) == 2
    from rawslam_exp.report.import_runs import import_runs

    with pytest.raises(ReportError, match=f"{bad}: unknown run status.*DONE"):
        import_runs(bad, f"sqlite:///{tmp_path / 'm.db'}")
    bad.write_text('run_id,status,start_time,experiment_name,history.x\nx,FINISHED,0,e,"[1,"\n')
    with pytest.raises(ReportError, match=f"{bad}: run x: column history.x"):
        import_runs(bad, f"sqlite:///{tmp_path / 'm.db'}")


def test_an_export_cut_off_mid_write_leaves_the_previous_file_whole(store, tmp_path, monkeypatch):
    from rawslam_exp.report.export import export_runs

    uri, path = store
    out = tmp_path / "runs.csv"
    out.write_bytes(path.read_bytes())
    before = out.read_bytes()

    def write_half_then_fail(self, f, **kwargs):
        f.write("run_id,status\nhalf")
        raise OSError("disk full")

    monkeypatch.setattr(pd.DataFrame, "to_csv", write_half_then_fail)
    with pytest.raises(OSError, match="disk full"):
        export_runs(uri, ["study"], out)
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["runs.csv"]  # no temp file left beside it
