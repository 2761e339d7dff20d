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
