"""The evaluation issue's acceptance run, end to end through the real CLI (slow: 12 seed runs)."""
import os
import subprocess
import sys
from pathlib import Path

import mlflow
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_four_configurations_three_seeds_each(tmp_path):
    env = {**os.environ, "RAWSLAM_SYNTH_ROOT": str(ROOT / "data" / "synthetic")}
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    cmd = [sys.executable, "-m", "rawslam_exp", "-m", "loss=l1,reinhard", "param=linear,log", "bitdepth=16",
           "debug=smoke", "mlflow.experiment=rawslam", f"mlflow.uri={uri}", f"hydra.sweep.dir={tmp_path}/multirun"]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=3600)
    assert done.returncode == 0, done.stderr[-3000:]
    client = mlflow.MlflowClient(uri)
    exp = client.get_experiment_by_name("rawslam")
    parents = client.search_runs([exp.experiment_id], "tags.`rawslam.role` = 'config'")
    assert len(parents) == 4
    for parent in parents:
        children = client.search_runs([exp.experiment_id], f"tags.`mlflow.parentRunId` = '{parent.info.run_id}'")
        assert len(children) == 3
        for run in children:
            assert {"backbone", "dataset", "scene", "bitdepth", "loss", "param", "weighting", "ssim_term", "seed",
                    "method", "config_hash"} <= set(run.data.params)
            if run.data.tags["rawslam.status"] == "ok":
                for m in ("ate_rmse_cm", "ate_rmse_kf_cm", "ate_mean_cm", "psnr", "ssim", "psnr_mu", "psnr_mu_clean",
                          "depth_l1_cm", "depth_l1_all_cm", "fps", "n_frames", "n_keyframes", "n_gaussians"):
                    if m == "ate_rmse_kf_cm" and run.data.metrics.get("n_keyframes", 0) < 3:
                        continue  # keyframe ATE needs 3 keyframes to align; absent with its reason otherwise
                    assert m in run.data.metrics, m
                assert "lpips" not in run.data.metrics and "rawslam.lpips_unavailable" in run.data.tags
