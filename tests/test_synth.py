"""Synthetic scenes (issue 2, points 5 and 6): trajectory, files, determinism, depth, exposure, the hard presets'
dark-decile property measured on the extracted streams, and concurrent ``ensure_scene``."""
from __future__ import annotations

import dataclasses
import multiprocessing as mp
from pathlib import Path

import cv2
import numpy as np
import pytest

from rawslam_exp.data.poses import read_rawslam_groundtruth
from rawslam_exp.data.raw import raw_metadata, verify_scene
from rawslam_exp.data.synth import PRESETS, SynthParams, dark_decile_stats, ensure_scene, generate_scene
from rawslam_exp.data.synth.layout import build_scene
from rawslam_exp.data.synth.params import FAST_HANDHELD, resolve_params
from rawslam_exp.data.synth.sensor import (adc_quantize, auto_exposure_step, depth_noise_sigma,
                                           poisson_gaussian_noise, quantize_depth)
from rawslam_exp.data.synth.trajectory import HandheldTrajectory, frame_times, imu_samples, motion_stats

SMALL = dict(width=96, height=54, frames=6)
HARD = ("sunlit_window", "dark_candles", "high_contrast")
# The dark-decile check samples the whole default walk sparsely: 17 frames 18 frame periods apart (the
# trajectory is a function of time) at the default exposure ceiling, so it sees the room as the full
# 300-frame scene does, at test cost.
SPARSE = dict(width=160, height=90, frames=17, fps=30.0 / 18, exposure_max_s=0.9 / 30)
# The lighting checks walk standard's gentle path: the hard presets' FAST_HANDHELD gaze sweeps over the
# sunlit window, the AE then darkens the shade below the noise (8 LDR codes, 25 HDR values measured), and
# what is measured here is the lighting design, not the motion.
GENTLE = {k: getattr(PRESETS["standard"], k) for k in FAST_HANDHELD}


def test_presets_and_knobs_are_explicit_fields():
    assert set(PRESETS) == {"standard", "sunlit_window", "dark_candles", "high_contrast"}
    names = {f.name for f in dataclasses.fields(SynthParams)}
    # the realism knobs issue 9 switches off one at a time
    for knob in ("sensor_noise", "adc_bits", "auto_exposure", "motion_blur_subframes", "depth_noise",
                 "depth_holes", "flying_pixels", "lights_in_view", "textureless_walls", "specular", "prnu",
                 "full_well_e", "read_noise_e", "black_level", "depth_quant_m"):
        assert knob in names
    p = PRESETS["standard"]
    assert (p.width, p.height) == (480, 270) and p.white_level == p.black + 2**12 - 1
    with pytest.raises(KeyError, match="unknown synthetic preset"):
        resolve_params("nope")
    with pytest.raises(ValueError, match="unknown field"):
        resolve_params("standard", not_a_knob=1)
    assert resolve_params("standard", width=160).height == 90


def test_default_trajectory_statistics():
    p = PRESETS["standard"]
    for seed in range(3):
        traj = HandheldTrajectory(p, np.random.default_rng([seed, 1]))
        s = motion_stats(traj(frame_times(p)))
        assert 0.6 <= s["trans_mean_cm"] <= 1.8, s
        assert s["rot_mean_deg"] < 1.0 and s["rot_max_deg"] < 2.0, s
        assert 2.0 <= s["path_m"] <= 6.0, s  # a path of a few metres over the default 300 frames
    short = dataclasses.replace(p, n_frames=40)
    s = motion_stats(HandheldTrajectory(short, np.random.default_rng([0, 1]))(frame_times(short)))
    assert 0.6 <= s["trans_mean_cm"] <= 1.8 and s["rot_mean_deg"] < 1.0


def test_hard_presets_walk_fast_handheld():
    """Issue 9 calibration: the hard presets share FAST_HANDHELD motion, about 2.4x standard's per frame."""
    for name in HARD:
        p = PRESETS[name]
        s = motion_stats(HandheldTrajectory(p, np.random.default_rng([0, 1]))(frame_times(p)))
        assert 2.2 <= s["trans_mean_cm"] <= 3.5 and 0.7 <= s["rot_mean_deg"] <= 1.5, (name, s)


def test_imu_is_the_trajectory_derivative():
    p = dataclasses.replace(PRESETS["standard"], n_frames=30)
    traj = HandheldTrajectory(p, np.random.default_rng(0))
    t = frame_times(p)
    imu = imu_samples(traj, t, p.fps)
    assert imu.shape == (30, 7) and np.allclose(imu[:, 0], 1 / 30)
    assert np.allclose(np.linalg.norm(imu[:, 1:4], axis=1), 9.81, atol=0.5)  # gravity dominates a slow walk
    # integrating the gyro reproduces the relative rotation between frames
    T = traj(t)
    rel = T[10, :3, :3].T @ T[11, :3, :3]
    from scipy.spatial.transform import Rotation
    rv = Rotation.from_matrix(rel).as_rotvec()
    assert np.allclose(rv, 0.5 * (imu[10, 4:] + imu[11, 4:]) / 30, atol=2e-4)


def test_sensor_models():
    rng = np.random.default_rng(0)
    e = poisson_gaussian_noise(np.full(200_000, 100.0, np.float32), 2.0, 5000.0, rng)
    assert abs(e.mean() - 100) < 0.2 and abs(e.var() - (100 + 4)) < 3  # Poisson + read variance
    assert poisson_gaussian_noise(np.full(10, 1e6, np.float32), 0.0, 5000.0, rng).max() == 5000  # full well
    codes = adc_quantize(np.array([-50.0, 0.0, 2500.0, 5000.0, 9000.0]), 5000.0, 4095, 256)
    assert codes.tolist() == [256 - 41, 256, 256 + 2048, 4351, 4351]  # black level, white level clip
    assert auto_exposure_step(0.01, 0.36, 0.18, 0.25, 1e-4, 0.03) == pytest.approx(0.01 * 0.5**0.25)
    assert auto_exposure_step(0.029, 0.01, 0.18, 1.0, 1e-4, 0.03) == 0.03
    assert depth_noise_sigma(np.array(2.0), 0.006) / 2.0 == pytest.approx(0.012)  # 1.2 % at 2 m
    assert quantize_depth(np.array([1.2344, 0.0, np.nan]), 0.001).tolist() == [1234, 0, 0]


def test_lights_in_view_knob_hides_emitters():
    from rawslam_exp.data.synth.generate import _Renderer
    p = resolve_params("high_contrast", width=96, height=54)
    sc = build_scene(p, np.random.default_rng([0, 0]))
    T = HandheldTrajectory(p, np.random.default_rng([0, 1]), sc.table_center)(np.array([0.0]))[0]
    emitters = [m["id"] for m in sc.legend if m["kind"] != "diffuse"]
    seen = set()
    for t in np.linspace(0, 10, 12):
        T = HandheldTrajectory(p, np.random.default_rng([0, 1]), sc.table_center)(np.array([t]))[0]
        seen |= set(np.unique(_Renderer(p, sc).geometry(T)[1]).tolist())
        seen_off = set(np.unique(_Renderer(dataclasses.replace(p, lights_in_view=False), sc).geometry(T)[1]))
        assert not seen_off & set(emitters)
    assert seen & set(emitters)  # with the knob on, the walk sees lights or the window


@pytest.fixture(scope="module")
def small_scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    return generate_scene("standard", root / "standard_small", seed=0, progress=False, **SMALL)


def test_scene_folder_contract(small_scene):
    d = small_scene
    assert verify_scene(d) == []
    ids, ts, c2w = read_rawslam_groundtruth(d / "groundtruth.txt")
    assert ids == [f"{i:06d}" for i in range(6)] and np.allclose(np.diff(ts), 1 / 30, atol=2e-6)
    for sub, ext in (("raw", "dng"), ("depth", "png"), ("imu", "npy"), ("radiance", "npy"), ("hdr", "png"),
                     ("ldr", "png"), ("labels", "png")):
        assert sorted(x.name for x in (d / sub).iterdir()) == [f"{i}.{ext}" for i in ids], sub
    import yaml
    meta = yaml.safe_load((d / "my_dataset.yaml").read_text())
    assert (meta["width"], meta["height"], meta["depth_scale"]) == (96, 54, 1000.0)
    assert meta["fx"] == pytest.approx(48 / np.tan(np.radians(30))) and meta["adc_bits"] == 12
    assert np.load(d / "imu" / "000000.npy").shape == (7,)
    rad = np.load(d / "radiance" / "000000.npy")
    assert rad.shape == (54, 96, 3) and rad.dtype == np.float16
    assert not list(d.parent.glob(".*tmp-*"))  # built beside, renamed into place


def test_exposure_txt_matches_dng(small_scene):
    rows = [line.split() for line in (small_scene / "exposure.txt").read_text().splitlines()]
    assert [int(r[0]) for r in rows] == list(range(6))
    for fid, exp_s in rows:
        meta = raw_metadata(small_scene / "raw" / f"{int(fid):06d}.dng")
        assert meta["exposure_time"] == pytest.approx(float(exp_s), rel=1e-5)
        assert 1e-4 <= float(exp_s) <= 0.9 / 30


def test_hdr_is_the_radiance_on_the_hdr_scale(small_scene):
    """radiance/ is the noise-free counterpart of hdr/65535 (same scale): slope ≈ 1 on well-exposed pixels."""
    hdr = cv2.imread(str(small_scene / "hdr" / "000003.png"), cv2.IMREAD_UNCHANGED)[..., ::-1] / 65535.0
    rad = np.load(small_scene / "radiance" / "000003.npy").astype(np.float64)
    ok = (rad > 0.05) & (rad < 0.8)
    ratio = np.median(hdr[ok] / rad[ok])
    assert 0.95 < ratio < 1.05, ratio


def test_depth_quantisation_and_holes(small_scene):
    import json
    legend = json.loads((small_scene / "materials.json").read_text())
    holes = [m["id"] for m in legend if m["kind"] != "diffuse" or m["glass"]]
    n_hole_px = 0
    for i in range(6):
        depth = cv2.imread(str(small_scene / "depth" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        labels = cv2.imread(str(small_scene / "labels" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert depth.dtype == np.uint16 and depth.shape == (54, 96)
        on_hole = np.isin(labels, holes)
        assert (depth[on_hole] == 0).all()  # windows, emitters, glass: no depth
        n_hole_px += on_hole.sum()
        valid = depth[depth > 0] / 1000.0  # 1 mm steps
        assert valid.min() > 0.1 and valid.max() < 7.0 and (depth > 0).mean() > 0.7
    assert n_hole_px > 0


def test_depth_noise_grows_with_z_squared(tmp_path):
    from rawslam_exp.data.synth.generate import depth_sensor
    p = resolve_params("standard", width=96, height=54, flying_pixels=False, depth_holes=False)
    rng = np.random.default_rng(0)
    for z0 in (1.0, 2.0, 4.0):
        z = np.full((200, 200), z0)
        d = depth_sensor(z, np.zeros(z.shape, np.int32), p, np.array([], np.int64), rng) / 1000.0
        assert np.std(d - z0) == pytest.approx(p.depth_noise_k * z0**2, rel=0.05)


def test_determinism(small_scene, tmp_path):
    again = generate_scene("standard", tmp_path / "again", seed=0, progress=False, **SMALL)
    other = generate_scene("standard", tmp_path / "other", seed=1, progress=False, extract=False, **SMALL)
    for rel in ("raw/000005.dng", "depth/000004.png", "radiance/000002.npy", "hdr/000005.png", "ldr/000001.png",
                "groundtruth.txt", "exposure.txt", "imu/000003.npy", "my_dataset.yaml"):
        assert (small_scene / rel).read_bytes() == (again / rel).read_bytes(), rel
    for rel in ("raw/000005.dng", "groundtruth.txt"):
        assert (small_scene / rel).read_bytes() != (other / rel).read_bytes(), rel


@pytest.mark.parametrize("preset", HARD)
def test_hard_preset_dark_decile(preset, tmp_path):
    """Darkest 10 % of textured pixels by HDR luminance: ≤ 16 LDR codes, ≥ 4× as many HDR values, HDR texture
    above the noise; textured radiance spans ≥ 1e4. Same DNGs for both streams: only the scene is hard.

    Measured on the same-scaling LDR extraction, as the presets were calibrated: it describes the light. With the
    paper's ISP extraction (auto-brightness; the default since issue 15) sunlit_window's decile spans 18 codes
    on this sparse excerpt (15 with same scaling); the other two presets, whose emitters already clip more than
    1 % of the frame, are unchanged (15 codes). Whether that preset needs recalibrating is the study's call."""
    scene = generate_scene(preset, tmp_path / preset, seed=0, progress=False, ldr_extraction="same_scaling",
                           **SPARSE, **GENTLE)
    s = dark_decile_stats(scene)
    assert s["ldr_codes"] <= 16, s
    assert s["hdr_values"] >= 4 * s["ldr_codes"], s
    assert s["texture_std"] > s["noise_std"], s
    assert s["radiance_span"] >= 1e4, s


def test_standard_is_not_hard(small_scene):
    s = dark_decile_stats(small_scene)
    assert s["ldr_codes"] > 16 and s["radiance_span"] < 1e4, s


def _ensure(root: str) -> str:
    return str(ensure_scene("standard", root, seed=3, width=96, height=54, frames=4, progress=False))


def _ensure_to_queue(root: str, q) -> None:
    q.put(_ensure(root))


def test_ensure_scene_two_processes(tmp_path):
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=_ensure_to_queue, args=(str(tmp_path), q)) for _ in range(2)]
    for p in procs:
        p.start()
    paths = [q.get(timeout=300) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    assert paths[0] == paths[1]
    scene = Path(paths[0])
    assert verify_scene(scene) == []
    assert [p.name for p in tmp_path.iterdir() if p.is_dir()] == [scene.name]  # no temp or old folders left
    assert _ensure(str(tmp_path)) == paths[0]  # reused, not regenerated


def test_synthetic_scenes_go_through_the_recorded_extraction(tmp_path):
    """ensure_scene extracts with the run's LDR extraction, records it, keeps each extraction in its own folder,
    and re-extracts (in place, nothing rendered again) a folder whose record is missing."""
    import json

    from rawslam_exp.data.raw import EXTRACTION_FILE, decode_raw

    kw = dict(seed=3, width=96, height=54, frames=2, progress=False)
    paper = ensure_scene("standard", tmp_path, **kw)
    same = ensure_scene("standard", tmp_path, ldr_extraction="same_scaling", **kw)
    assert paper != same and same.name == paper.name + "_ldr-same_scaling"
    for d, name in ((paper, "paper_isp"), (same, "same_scaling")):
        assert json.loads((d / EXTRACTION_FILE).read_text())["ldr_extraction"] == name
        _, want = decode_raw(d / "raw" / "000001.dng", ldr_extraction=name)
        assert np.array_equal(cv2.imread(str(d / "ldr" / "000001.png"))[..., ::-1], want)
    # a folder from before the record existed: re-extracted with the requested extraction, the DNGs untouched
    (paper / EXTRACTION_FILE).unlink()
    dng = (paper / "raw" / "000000.dng").stat().st_mtime_ns
    assert ensure_scene("standard", tmp_path, **kw) == paper
    assert json.loads((paper / EXTRACTION_FILE).read_text())["ldr_extraction"] == "paper_isp"
    assert (paper / "raw" / "000000.dng").stat().st_mtime_ns == dng
