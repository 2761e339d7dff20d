"""Bad input (issue 8, point 4): each gives an error naming the file or key and leaves earlier results alone.

The loaders' own checks are tested in test_loaders.py / test_raw.py; here the same faults go through the job
(``run_job`` on ``scene=rawslam/bottles scene.root=<tmp>``, and the real CLI for the config mistakes), next
to earlier results: an MLflow store holding a recorded run and that run's directory. After each bad input
both are byte-for-byte what they were, and no seed dir was started.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import clean_env, run_cli
from test_loaders import H0, W0, make_rawslam_scene
from test_records import make_seed_dir, snapshot, template_db  # noqa: F401 (fixture)

from rawslam_exp.app import run_job
from rawslam_exp.compose import compose


@pytest.fixture()
def earlier(tmp_path, template_db):
    """An MLflow store with one recorded seed run, its run dir, and a check that both stay unchanged."""
    from rawslam_exp.records.seed_log import log_seed_dir

    db = tmp_path / "mlflow.db"
    shutil.copyfile(template_db, db)
    uri = f"sqlite:///{db}"
    run_dir = make_seed_dir(tmp_path / "outputs" / "earlier", 0, uri=uri, experiment="rawslam-debug")
    log_seed_dir(run_dir, retries=0)
    before = {"db": db.read_bytes(), "run": snapshot(run_dir)}

    class Earlier:
        root, store = tmp_path, uri

        @staticmethod
        def assert_untouched():
            assert db.read_bytes() == before["db"], "mlflow.db changed"
            assert snapshot(run_dir) == before["run"], f"{run_dir} changed"

    return Earlier


def scene(root: Path) -> Path:
    """A 5-frame RawSLAM folder ``<root>/bottles`` (the name the ``scene=rawslam/bottles`` preset reads)."""
    return make_rawslam_scene(root, "bottles")


def job(earlier, overrides=()):
    """``run_job`` on the tmp bottles scene, expected to refuse it before any seed starts."""
    cfg = compose(["scene=rawslam/bottles", f"scene.root={earlier.root / 'data'}", "debug=smoke", "backbone=static",
                   "engine.width=16", f"engine.cache_dir={earlier.root / 'cache'}", f"mlflow.uri={earlier.store}",
                   "seeds=[0]", *overrides])
    job_dir = earlier.root / "outputs" / "bad"
    try:
        return run_job(cfg, job_dir=job_dir, progress=False)
    finally:
        assert not list(job_dir.glob("seed_*")), "a seed started on bad input"


def test_missing_frame_names_the_file(earlier):
    d = scene(earlier.root / "data")
    (d / "hdr" / "000002.png").unlink()
    with pytest.raises(FileNotFoundError) as exc:
        job(earlier)
    assert str(d / "hdr" / "000002.png") in str(exc.value)
    earlier.assert_untouched()


def test_8_bit_png_where_16_is_expected_names_the_file(earlier):
    d = scene(earlier.root / "data")
    bad = d / "hdr" / "000000.png"
    cv2.imwrite(str(bad), np.zeros((H0, W0, 3), np.uint8))
    with pytest.raises(ValueError, match="expected uint16") as exc:
        job(earlier)
    assert str(bad) in str(exc.value)
    earlier.assert_untouched()


def test_wrong_size_depth_names_the_file(earlier):
    d = scene(earlier.root / "data")
    bad = d / "depth" / "000000.png"
    cv2.imwrite(str(bad), np.zeros((H0 - 1, W0), np.uint16))
    with pytest.raises(ValueError, match="differs from the image size") as exc:
        job(earlier)
    assert str(bad) in str(exc.value)
    earlier.assert_untouched()


def test_empty_groundtruth_names_the_file(earlier):
    d = scene(earlier.root / "data")
    (d / "groundtruth.txt").write_text("")
    with pytest.raises(ValueError) as exc:
        job(earlier)
    assert str(d / "groundtruth.txt") in str(exc.value)
    earlier.assert_untouched()


def test_truncated_dng_names_the_file_and_keeps_the_earlier_extraction(earlier):
    from test_raw import make_scene

    from rawslam_exp.data.raw import extract_scene

    d = make_scene(earlier.root / "data" / "bottles", n=3)
    assert extract_scene(d, workers=1, progress=False).ok
    extracted = {p: p.read_bytes() for p in sorted((d / "hdr").glob("*.png")) + sorted((d / "ldr").glob("*.png"))}
    dng = d / "raw" / "000001.dng"
    dng.write_bytes(dng.read_bytes()[: dng.stat().st_size // 2])
    report = extract_scene(d, workers=1, progress=False, force=True)  # re-extract over the earlier output
    assert not report.ok and report.decoded == ["000000", "000002"]
    assert len(report.errors) == 1 and str(dng) in report.errors[0]
    assert {p: p.read_bytes() for p in extracted} == extracted  # frame 1's earlier PNGs survive intact
    earlier.assert_untouched()


def test_data_error_through_the_cli_is_one_line(earlier):
    d = scene(earlier.root / "data")
    (d / "hdr" / "000002.png").unlink()
    proc = run_cli(["scene=rawslam/bottles", f"scene.root={earlier.root / 'data'}", "debug=smoke",
                    "backbone=static", "engine.width=16", f"engine.cache_dir={earlier.root / 'cache'}",
                    f"mlflow.uri={earlier.store}", f"hydra.run.dir={earlier.root / 'outputs' / 'cli'}"],
                   cwd=earlier.root, env=clean_env(), timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out
    assert str(d / "hdr" / "000002.png") in out and "Traceback" not in out
    assert not list((earlier.root / "outputs" / "cli").glob("seed_*"))
    earlier.assert_untouched()


@pytest.mark.parametrize("override, named", [
    ("scene=rawslam/nowhere", "scene/rawslam/nowhere"),
    ("backbone=orbslam9", "backbone/orbslam9"),
    ("engine.width=wide", "engine.width"),   # not an integer: refused at compose
    ("engine.width=4", "engine.width"),      # an integer the app refuses (validate_config)
])
def test_bad_config_names_the_key_without_a_traceback(earlier, override, named):
    proc = run_cli([override, "debug=smoke", f"mlflow.uri={earlier.store}",
                    f"hydra.run.dir={earlier.root / 'outputs' / 'cli'}"], cwd=earlier.root, env=clean_env(),
                   timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0, out
    assert named in out and "Traceback" not in out, out
    assert not list((earlier.root / "outputs" / "cli").glob("seed_*"))
    earlier.assert_untouched()
