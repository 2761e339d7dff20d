"""``python -m rawslam_exp.sync log`` records an outside trajectory as a seed run in the contract's form."""
import os
from pathlib import Path

import mlflow
import pytest

from rawslam_exp.eval.__main__ import main as eval_main
from rawslam_exp.sync import main

EVO = Path(os.environ.get("RAWSLAM_TESTDATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "testdata")) / "evo_tum"


def test_sync_log_records_a_seed_run(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the outside run's seed dir goes under ./outputs
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    est, gt = EVO / "freiburg1_xyz-rgbdslam.txt", EVO / "freiburg1_xyz-groundtruth.txt"
    rc = main(["log", "--est", str(est), "--gt", str(gt), "--scene", "fr1_xyz", "--backbone", "rgbdslam",
               "--dataset", "tum", "--bitdepth", "8", "--uri", uri, "--experiment", "outside", "method=rgbdslam"])
    assert rc == 0
    assert eval_main(["ate", "--gt", str(gt), "--est", str(est)]) == 0
    out = capsys.readouterr().out
    ate = float(out.split("ate_rmse_cm: ")[-1].split()[0])
    client = mlflow.MlflowClient(uri)
    exp = client.get_experiment_by_name("outside")
    runs = client.search_runs([exp.experiment_id], "tags.`rawslam.role` = 'seed'")
    assert len(runs) == 1
    run = runs[0]
    assert run.data.params["backbone"] == "rgbdslam" and run.data.params["scene"] == "fr1_xyz"
    assert run.data.params["method"] == "rgbdslam" and run.data.params["bitdepth"] == "8"
    assert run.data.tags["rawslam.status"] == "ok"
    assert run.data.metrics["ate_rmse_cm"] == round(ate, 4)  # logged at the precision that matters (1 µm)
    import json

    seed_dir = next(tmp_path.glob("outputs/outside/*/seed_0"))  # the run dir keeps every digit
    assert json.loads((seed_dir / "metrics.json").read_text())["ate_rmse_cm"] == pytest.approx(ate, rel=1e-12)


def test_sync_log_bad_param_is_one_line(tmp_path, capsys):
    rc = main(["log", "--est", str(tmp_path / "missing.txt"), "--scene", "s", "--backbone", "b", "--dataset", "tum",
               "--bitdepth", "8", "--uri", f"sqlite:///{tmp_path}/m.db"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.txt" in err[0]


def test_sync_takes_tracking_uri_like_report_and_keeps_uri_as_an_alias():
    from rawslam_exp.sync import build_log_parser, build_parser

    for flag in ("--tracking-uri", "--uri"):
        assert build_parser().parse_args(["runs", flag, "sqlite:///x.db"]).tracking_uri == "sqlite:///x.db"
        args = build_log_parser().parse_args(["--est", "e", "--scene", "s", "--backbone", "b", "--dataset", "tum",
                                              "--bitdepth", "8", flag, "sqlite:///y.db"])
        assert args.tracking_uri == "sqlite:///y.db"
