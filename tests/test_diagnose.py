"""Tracking-basin diagnostic: its geometry helpers, and an end-to-end run under debug=smoke."""
import numpy as np
import pandas as pd
import pytest

from rawslam_exp.diagnose import basin


def test_perturbation_has_the_requested_size():
    rng = np.random.default_rng(0)
    T = basin.perturbation(4.0, 2.0, rng)
    e_cm, e_deg = basin.pose_error(T, np.eye(4))
    assert e_cm == pytest.approx(4.0) and e_deg == pytest.approx(2.0)


def test_pose_error_is_zero_for_equal_poses_and_symmetric():
    rng = np.random.default_rng(1)
    A = basin.perturbation(3.0, 1.0, rng)
    B = A @ basin.perturbation(1.0, 0.5, rng)
    assert basin.pose_error(A, A) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert basin.pose_error(A, B)[1] == pytest.approx(basin.pose_error(B, A)[1])


def test_basin_width_stops_at_the_first_failing_size():
    s = pd.DataFrame({"setting": ["a"] * 4, "t_cm": [1, 2, 4, 7], "success_rate": [1.0, 0.6, 0.2, 0.8]})
    assert basin.basin_width(s, "a") == 2


def test_full_grid_is_48_settings():
    assert len(basin.settings("full")) == 48 and len(basin.settings("quick")) == 4
    with pytest.raises(ValueError, match="--grid"):
        basin.settings("huge")


def test_basin_runs_end_to_end_under_smoke(tmp_path):
    out = tmp_path / "basin"
    rc = basin.main(["synthetic/standard", "--trials", "1", "--magnitudes", "1", "--map-frames", "2", "--out",
                     str(out), "--uri", f"sqlite:///{tmp_path}/m.db", "debug=smoke"])
    assert rc == 0
    summary = pd.read_csv(out / "basin.csv")
    assert set(summary.setting) == {basin.setting_name(s) for s in basin.QUICK}
    assert summary.success_rate.between(0, 1).all() and (summary.iters >= 1).all()
    assert (out / "basin.png").stat().st_size > 1000
    import mlflow

    client = mlflow.MlflowClient(f"sqlite:///{tmp_path}/m.db")
    exp = client.get_experiment_by_name("rawslam-diagnose")
    runs = client.search_runs([exp.experiment_id], "tags.`rawslam.diagnostic` = 'basin'")
    assert len(runs) == 4 and all("basin_width_cm" in r.data.metrics for r in runs)


def _basin_runs(uri):
    import mlflow

    client = mlflow.MlflowClient(uri)
    exp = client.get_experiment_by_name("rawslam-diagnose")
    return client.search_runs([exp.experiment_id], "tags.`rawslam.diagnostic` = 'basin'")


def test_basin_records_each_setting_and_resumes_from_an_export_on_another_store(tmp_path):
    """An interrupted grid keeps its finished settings; a rerun measures only the rest, also on a store that has
    only the exported file (a new machine), and its table equals the uninterrupted one."""
    from rawslam_exp.report.export import export_runs
    from rawslam_exp.report.import_runs import import_runs

    uri = f"sqlite:///{tmp_path}/a.db"
    overrides = ["scene=synthetic/standard", "debug=smoke"]
    first_two = basin.QUICK[:2]
    rec = basin.Record(uri, "rawslam-diagnose", "synthetic/standard", tmp_path / "a")
    part = basin.measure_grid(overrides, first_two, map_frames=2, trials=1, magnitudes=basin.MAGNITUDES[:2],
                              record_to=rec)
    assert len(_basin_runs(uri)) == 2  # recorded setting by setting, before the grid ends
    export_runs(uri, ["rawslam-diagnose"], tmp_path / "runs.csv")
    uri_b = f"sqlite:///{tmp_path}/b.db"
    import_runs(tmp_path / "runs.csv", uri_b)
    said = []
    rec_b = basin.Record(uri_b, "rawslam-diagnose", "synthetic/standard", tmp_path / "b")
    full = basin.measure_grid(overrides, basin.QUICK, map_frames=2, trials=1, magnitudes=basin.MAGNITUDES[:2],
                              record_to=rec_b, say=said.append)
    assert sum("skipped" in s for s in said) == 2 and sum("measured" in s for s in said) == 2
    assert len(_basin_runs(uri_b)) == 4
    pd.testing.assert_frame_equal(full.iloc[: len(part)].reset_index(drop=True), part, check_dtype=False)
    fresh = basin.measure_grid(overrides, basin.QUICK[2:], map_frames=2, trials=1, magnitudes=basin.MAGNITUDES[:2])
    pd.testing.assert_frame_equal(full.iloc[len(part):].reset_index(drop=True), fresh, check_dtype=False)
    # another trial count is another measurement: nothing is skipped
    said.clear()
    basin.measure_grid(overrides, first_two[:1], map_frames=2, trials=2, magnitudes=basin.MAGNITUDES[:1],
                       record_to=rec_b, say=said.append)
    assert "measured" in said[0]


def test_basin_jobs_measure_what_one_process_measures(tmp_path, monkeypatch):
    from rawslam_exp import runner

    monkeypatch.delenv(runner.KERNEL_CACHE_ENV, raising=False)  # the workers' kernel cache is prepared here
    said = []
    kw = dict(map_frames=2, trials=1, magnitudes=basin.MAGNITUDES[:2])
    two = basin.measure_grid(["scene=synthetic/standard", "debug=smoke"], basin.QUICK, jobs=2, say=said.append, **kw)
    assert not any("kernel-cache child failed" in s for s in said), said
    one = basin.measure_grid(["scene=synthetic/standard", "debug=smoke"], basin.QUICK, **kw)
    pd.testing.assert_frame_equal(two, one)


def test_basin_refuses_a_job_count_below_one(capsys):
    with pytest.raises(SystemExit):
        basin.main(["synthetic/standard", "--jobs", "0", "--no-record"])
    assert "--jobs" in capsys.readouterr().err
