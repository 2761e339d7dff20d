"""The dataset table (scene folders) and the figures (run artifacts and scene folders)."""
from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest

from rawslam_exp.report.__main__ import main as cli_main
from rawslam_exp.report.dataset import dataset_frame
from rawslam_exp.report.report_figures import build_figures, exposure_images

from test_report_store import log_seed, make_store
from test_report import metrics_for, template_db  # noqa: F401 - the session fixture

N = 5


def write_scene(root, name="bottles"):
    d = root / name
    (d / "hdr").mkdir(parents=True)
    (d / "ldr").mkdir()
    lines = [f"{i} {i * 1000 / 30:.3f} {0.1 * i:.3f} 0 0 0 0 0" for i in range(N)]
    (d / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    (d / "my_dataset.yaml").write_text("fx: 50\nfy: 50\ncx: 16\ncy: 12\nwidth: 32\nheight: 24\ndepth_scale: 1000\n")
    rng = np.random.default_rng(0)
    for i in range(N):
        hdr = np.full((24, 32, 3), 32, np.uint16)
        hdr[:12] = 32 * 1024  # 10 stops above the dark half
        cv2.imwrite(str(d / "hdr" / f"{i:06d}.png"), hdr)
        cv2.imwrite(str(d / "ldr" / f"{i:06d}.png"), rng.integers(0, 256, (24, 32, 3), dtype=np.uint8))
    return d


def test_dataset_table_from_scene_folders(tmp_path):
    write_scene(tmp_path)
    df, notes = dataset_frame(tmp_path, compare=True)
    row = df.iloc[0]
    assert notes == [] and row["scene"] == "bottles" and row["n_frames"] == N
    assert (row["width"], row["height"]) == (32, 24)
    assert row["path_length_m"] == pytest.approx(0.4)
    assert row["duration_s"] == pytest.approx(4 / 30, abs=1e-6)
    assert row["dynamic_range_stops"] == pytest.approx(10.0)
    assert row["description"] == "Transparent objects" and row["n_frames_paper"] == 1937
    out = tmp_path / "out"
    assert cli_main(["dataset", "--data-root", str(tmp_path), "--out", str(out)]) == 0
    csv = pd.read_csv(out / "dataset.csv")
    assert list(csv.columns)[:6] == ["scene", "n_frames", "width", "height", "duration_s", "path_length_m"]
    assert "bottles" in (out / "dataset.tex").read_text()
    df, notes = dataset_frame(tmp_path / "missing")
    assert df.empty and "no scene folders" in notes[0]


def test_exposure_images_scale_linear_light():
    ldr = np.full((2, 2, 3), 200, np.uint8)
    hdr = np.full((2, 2, 3), 3000, np.uint16)
    g = exposure_images(ldr, hdr)
    assert g["LDR"][1] == pytest.approx(200 / 255)  # x1 is the render itself
    assert g["LDR"][2] == pytest.approx(1.0)  # x4 clips the 8-bit render
    assert g["HDR"][1] == pytest.approx((3000 / 65535) ** (1 / 2.2))
    assert g["HDR"][2] == pytest.approx((4 * 3000 / 65535) ** (1 / 2.2))  # x4 stays below clipping


def test_figures_from_runs_and_scene_folders(tmp_path, template_db):  # noqa: F811
    uri, client, exp = make_store(tmp_path, "rawslam", template_db)
    traj = "\n".join(f"{i / 30:.6f} {0.1 * i:.4f} {0.02 * i:.4f} 0 0 0 0 1" for i in range(N)) + "\n"
    ok, png8 = cv2.imencode(".png", np.full((12, 16, 3), 120, np.uint8))
    ok, png16 = cv2.imencode(".png", np.full((12, 16, 3), 9000, np.uint16))
    for method, png in (("ours_ldr", png8), ("ours_hdr", png16)):
        log_seed(client, exp, method=method, scene="bottles", seed=0, metrics=metrics_for(method, "bottles", 0),
                 artifacts={"traj_est.txt": traj, "traj_gt.txt": traj, "renders/000000.png": png.tobytes()})
    data = tmp_path / "data"
    write_scene(data)
    written = build_figures(uri=uri, experiment="rawslam", out=tmp_path / "out", data_root=data)
    names = sorted(p.name for p in written)
    assert names == ["exposure_rawslam_bottles.png", "histogram_bottles.png", "trajectory_rawslam_bottles.png"]
    for p in written:
        img = cv2.imread(str(p))
        assert img is not None and img.shape[0] > 50
    # no store: the histograms still come
    assert cli_main(["figures", "--tracking-uri", f"sqlite:///{tmp_path}/none.db", "--out", str(tmp_path / "o2"),
                     "--data-root", str(data)]) == 0
    assert (tmp_path / "o2" / "figures" / "histogram_bottles.png").is_file()
