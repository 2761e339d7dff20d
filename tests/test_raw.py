"""RAW → HDR / LDR pipeline: linearity, the LDR curve, DNG tags, extraction, verification, real files."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from rawslam_exp.data import raw
from rawslam_exp.data.__main__ import main
from rawslam_exp.data.poses import write_rawslam_groundtruth
from rawslam_exp.data.raw import (RawDecodeError, decode_raw, extract_scene, ldr_from_hdr, mosaic_rggb,
                                  verify_scene, write_dng)

ROOT = Path(__file__).resolve().parent.parent
TESTDATA = Path(os.environ.get("RAWSLAM_TESTDATA", ROOT.parent / "shared" / "testdata"))
REAL_RAW = TESTDATA / "raw"
BLACK, WHITE = 512, 65535


def _real(name: str) -> Path:
    path = REAL_RAW / name
    if not path.is_file():
        pytest.skip(f"{path}: real test file not found (set RAWSLAM_TESTDATA)")
    return path


def make_scene(root: Path, n: int = 3, width: int = 64, height: int = 48, seed: int = 0) -> Path:
    """A tiny RawSLAM-format scene: groundtruth.txt, my_dataset.yaml and smooth random raw/*.dng."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "raw").mkdir(exist_ok=True)
    c2w = np.tile(np.eye(4), (n, 1, 1))
    c2w[:, 0, 3] = np.arange(n) * 0.01
    write_rawslam_groundtruth(root / "groundtruth.txt", list(range(n)), np.arange(n) / 30.0, c2w)
    (root / "my_dataset.yaml").write_text(f"fx: 60.0\nfy: 60.0\ncx: {width / 2}\ncy: {height / 2}\n"
                                          f"width: {width}\nheight: {height}\ndepth_scale: 1000.0\n")
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width] / max(width, height)
    for i in range(n):
        phase = rng.uniform(0, 2 * np.pi, 3)
        rgb = np.stack([0.3 + 0.25 * np.sin(6 * xx + 4 * yy + p) for p in phase], axis=-1)
        codes = BLACK + np.round(rgb * (WHITE - BLACK)).astype(np.uint16)
        write_dng(root / "raw" / f"{i:06d}.dng", mosaic_rggb(codes), black_level=BLACK, white_level=WHITE,
                  exposure_time=0.01 * (i + 1))
    return root


def _no_temp_files(scene: Path) -> list[Path]:
    return [p for p in scene.rglob("*") if p.name.startswith(".") or ".tmp" in p.name]


# ----------------------------------------------------------------------------------------------------------
# decoding: linearity, colour, the LDR curve

@pytest.fixture(scope="module")
def ramp(tmp_path_factory):
    """A horizontal log ramp over 3.2 decades in three bands: grey, coloured (1, 0.5, 0.25), grey."""
    h, w = 96, 256
    radiance_1d = np.logspace(np.log10(6e-4), np.log10(0.95), w)  # fraction of the white level
    colours = np.array([[1, 1, 1], [1.0, 0.5, 0.25], [1, 1, 1]], dtype=np.float64)
    band = np.repeat(np.arange(3), h // 3)
    radiance = radiance_1d[None, :, None] * colours[band][:, None, :]  # (h, w, 3)
    codes = BLACK + np.round(radiance * (WHITE - BLACK)).astype(np.uint16)
    path = tmp_path_factory.mktemp("ramp") / "ramp.dng"
    write_dng(path, mosaic_rggb(codes), black_level=BLACK, white_level=WHITE, exposure_time=1 / 120, iso=400)
    hdr, ldr = decode_raw(path, ldr_extraction="same_scaling")  # the curve-only LDR the tests below check
    return dict(path=path, radiance=radiance, band=band, hdr=hdr, ldr=ldr)


def _inner(a: np.ndarray, band: np.ndarray, which: int) -> np.ndarray:
    """Rows of one band, 4 px away from band edges and image borders (demosaicing mixes across edges)."""
    rows = np.flatnonzero(band == which)
    return a[rows[4]:rows[-1] - 3, 4:-4]


def test_hdr_is_linear_in_radiance(ramp):
    hdr, radiance = ramp["hdr"].astype(np.float64), ramp["radiance"]
    assert ramp["hdr"].dtype == np.uint16 and hdr.shape == radiance.shape
    for which in (0, 1):
        h, r = _inner(hdr, ramp["band"], which), _inner(radiance, ramp["band"], which)
        ok = (h > 0) & (h < 65000)  # unclipped
        assert np.log10(r[ok].max() / r[ok].min()) >= 3.0
        slope = np.polyfit(np.log(r[ok]), np.log(h[ok]), 1)[0]
        assert abs(slope - 1.0) <= 0.01, f"log-log slope {slope:.4f}"
        # no auto-brightness: the black-subtracted code range maps onto 0…65535
        assert np.median(h[ok] / (r[ok] * 65535)) == pytest.approx(1.0, abs=0.01)


def test_neutral_stays_neutral_and_colour_keeps_its_ratios(ramp):
    hdr = ramp["hdr"].astype(np.float64)
    for which in (0, 2):  # grey: R = G = B up to LibRaw's integer rounding and demosaicing of the steep ramp
        grey = _inner(hdr, ramp["band"], which)
        tol = 2 + 1e-3 * grey[..., 1]
        assert (np.abs(grey[..., 0] - grey[..., 1]) <= tol).all()
        assert (np.abs(grey[..., 2] - grey[..., 1]) <= tol).all()
    col = _inner(hdr, ramp["band"], 1)[:, 100:]
    assert np.median(col[..., 0] / col[..., 1]) == pytest.approx(2.0, rel=0.01)
    assert np.median(col[..., 2] / col[..., 1]) == pytest.approx(0.5, rel=0.01)


def test_ldr_is_the_gamma_curve_of_the_same_decode(ramp):
    hdr, ldr = ramp["hdr"], ramp["ldr"]
    assert ldr.dtype == np.uint8 and ldr.shape == hdr.shape
    # the two streams differ only in curve and quantisation: LibRaw's gamma (2.2, 0), exactly …
    assert np.array_equal(ldr, ldr_from_hdr(hdr))
    # … which is within one code of the textbook 255·(x/65535)^(1/2.2)
    textbook = np.round(255 * (hdr / 65535.0) ** (1 / 2.2))
    assert np.abs(ldr.astype(int) - textbook).max() <= 1
    # slope 0 means a pure power curve without the sRGB linear toe: dark pixels are far from 12.92·x
    dark = (hdr > 50) & (hdr < 150)
    assert dark.any()
    srgb_toe = 255 * 12.92 * hdr[dark] / 65535.0
    assert (ldr[dark] > srgb_toe + 4).all()


def test_papers_gamma_1_0_is_the_same_linear_decode(ramp):
    """The paper writes gamma (1.0, 0.0) for HDR; LibRaw gives bit-identical output to our (1, 1)."""
    import rawpy

    with rawpy.imread(str(ramp["path"])) as r:
        paper = r.postprocess(**raw._postprocess_params(gamma=(1.0, 0.0), output_bps=16, no_auto_bright=True))
    assert np.array_equal(paper, ramp["hdr"])


def test_auto_bright_only_brightens_the_ldr(ramp):
    hdr, ldr_bright = decode_raw(ramp["path"])  # default: paper_isp, auto-brightness on the LDR stream
    assert np.array_equal(hdr, ramp["hdr"])
    mid = (ramp["ldr"] > 40) & (ramp["ldr"] < 200)
    assert (ldr_bright[mid].astype(int) >= ramp["ldr"][mid]).all()
    assert ldr_bright[mid].mean() > ramp["ldr"][mid].mean()


def test_dng_tags_round_trip(ramp, tmp_path):
    import rawpy

    with rawpy.imread(str(ramp["path"])) as r:
        assert r.other.shutter_speed == pytest.approx(1 / 120, rel=1e-6)  # float32 in LibRaw
        assert r.other.iso_speed == 400
        assert r.black_level_per_channel == [BLACK] * 4 and r.white_level == WHITE
        assert r.camera_whitebalance[:3] == [1.0, 1.0, 1.0]
        np.testing.assert_allclose(r.color_matrix[:, :3], np.eye(3), atol=1e-5)  # camera = linear sRGB
        assert r.raw_image.shape == (96, 256) and r.color_desc == b"RGBG"
        assert r.raw_pattern.tolist() == [[0, 1], [3, 2]]  # R G / G B
    odd = tmp_path / "odd.dng"
    write_dng(odd, np.full((48, 64), BLACK, np.uint16), black_level=BLACK, white_level=4095,
              exposure_time=0.0123457, iso=1600)
    with rawpy.imread(str(odd)) as r:
        assert r.other.shutter_speed == pytest.approx(0.0123457, rel=1e-6)
        assert r.other.iso_speed == 1600 and r.white_level == 4095
    assert raw.raw_metadata(odd) == pytest.approx({"exposure_time": 0.0123457, "iso": 1600.0}, rel=1e-6)


def test_write_dng_rejects_bad_input_by_name(tmp_path):
    good = np.full((48, 64), 1000, np.uint16)
    kw = dict(black_level=BLACK, white_level=WHITE, exposure_time=0.01)
    for bayer, word in [(good.astype(np.float32), "uint16"), (np.full((20, 64), 1000, np.uint16), "22"),
                        (good[..., None], "2-D")]:
        with pytest.raises(ValueError, match=word):
            write_dng(tmp_path / "x.dng", bayer, **kw)
    with pytest.raises(ValueError, match="white_level"):
        write_dng(tmp_path / "x.dng", good, black_level=BLACK, white_level=500, exposure_time=0.01)
    with pytest.raises(ValueError, match="≤ white_level 4095"):
        write_dng(tmp_path / "x.dng", good + 4000, black_level=64, white_level=4095, exposure_time=0.01)
    with pytest.raises(ValueError, match="exposure_time"):
        write_dng(tmp_path / "x.dng", good, black_level=BLACK, white_level=WHITE, exposure_time=0)
    assert not list(tmp_path.iterdir())


def test_small_and_odd_sizes_decode(tmp_path):
    """80×45 (16:9 at the smoke width) and 23×23: LibRaw's minimum is 22 px a side, odd sizes are fine."""
    level = np.array([30000, 20000, 10000])
    for h, w in ((45, 80), (23, 23)):
        path = tmp_path / f"{w}x{h}.dng"
        write_dng(path, mosaic_rggb(np.broadcast_to(level.astype(np.uint16), (h, w, 3))), black_level=BLACK,
                  white_level=WHITE, exposure_time=0.01)
        hdr, ldr = decode_raw(path)
        assert hdr.shape == ldr.shape == (h, w, 3)
        np.testing.assert_allclose(hdr.reshape(-1, 3), np.broadcast_to((level - BLACK) * 65535 / (WHITE - BLACK),
                                                                      (h * w, 3)), atol=2)


def test_write_dng_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "a.dng"
    write_dng(path, np.full((48, 64), 1000, np.uint16), black_level=BLACK, white_level=WHITE, exposure_time=0.01)
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError("simulated crash before rename")

    monkeypatch.setattr(raw.os, "replace", boom)
    with pytest.raises(OSError, match="simulated"):
        write_dng(path, np.full((48, 64), 2000, np.uint16), black_level=BLACK, white_level=WHITE,
                  exposure_time=0.01)
    assert path.read_bytes() == before  # the old file is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.dng"]  # no temp file left


# ----------------------------------------------------------------------------------------------------------
# extraction and verification

def test_extract_writes_verified_streams_and_is_idempotent(tmp_path):
    scene = make_scene(tmp_path / "s")
    rep = extract_scene(scene, workers=1, progress=False)
    assert rep.ok, rep.errors + rep.problems
    assert rep.decoded == ["000000", "000001", "000002"] and rep.skipped == []
    hdr = cv2.imread(str(scene / "hdr" / "000001.png"), cv2.IMREAD_UNCHANGED)
    ldr = cv2.imread(str(scene / "ldr" / "000001.png"), cv2.IMREAD_UNCHANGED)
    assert hdr.dtype == np.uint16 and ldr.dtype == np.uint8 and hdr.shape == ldr.shape == (48, 64, 3)
    want_hdr, want_ldr = decode_raw(scene / "raw" / "000001.dng")  # extract_scene's default: paper_isp
    assert np.array_equal(hdr[..., ::-1], want_hdr) and np.array_equal(ldr[..., ::-1], want_ldr)  # BGR on disk
    outputs = sorted(scene.glob("[hl]dr/*.png"))
    for p in outputs:
        os.utime(p, ns=(0, 0))  # mark: a rewrite gives a fresh mtime

    rep = extract_scene(scene, workers=1, progress=False)
    assert rep.ok and rep.decoded == [] and len(rep.skipped) == 3
    assert all(p.stat().st_mtime_ns == 0 for p in outputs)  # untouched

    (scene / "ldr" / "000002.png").unlink()  # half-extracted frame: redone, others skipped
    rep = extract_scene(scene, workers=1, progress=False)
    assert rep.ok and rep.decoded == ["000002"] and rep.skipped == ["000000", "000001"]

    rep = extract_scene(scene, workers=1, progress=False, force=True)
    assert rep.ok and len(rep.decoded) == 3
    assert all(p.stat().st_mtime_ns > 0 for p in outputs)  # rewritten
    assert _no_temp_files(scene) == []


def test_parallel_extraction_matches_serial(tmp_path):
    a, b = make_scene(tmp_path / "a", n=4), make_scene(tmp_path / "b", n=4)
    assert extract_scene(a, workers=1, progress=False).ok
    rep = extract_scene(b, workers=2, progress=False)
    assert rep.ok and len(rep.decoded) == 4
    for p in sorted(a.glob("[hl]dr/*.png")):
        assert p.read_bytes() == (b / p.relative_to(a)).read_bytes()


def test_extract_write_failure_leaves_no_partial_file(tmp_path, monkeypatch):
    scene = make_scene(tmp_path / "s", n=2)
    assert extract_scene(scene, workers=1, progress=False).ok
    good = (scene / "hdr" / "000001.png").read_bytes()
    real_imwrite = cv2.imwrite

    def crash_mid_write(path, img, *a):
        if "000001" in path:
            real_imwrite(path, img)
            with open(path, "r+b") as f:
                f.truncate(os.path.getsize(path) // 2)  # half a PNG on disk …
            raise RuntimeError("simulated disk full")  # … and the writer dies
        return real_imwrite(path, img, *a)

    monkeypatch.setattr(raw.cv2, "imwrite", crash_mid_write)
    rep = extract_scene(scene, workers=1, progress=False, force=True)
    assert not rep.ok and rep.decoded == ["000000"]
    assert len(rep.errors) == 1 and "000001.dng" in rep.errors[0] and "disk full" in rep.errors[0]
    assert (scene / "hdr" / "000001.png").read_bytes() == good  # the old frame survives intact
    assert _no_temp_files(scene) == []

    shutil.rmtree(scene / "hdr")  # fresh extraction that fails: no file at all rather than a partial one
    rep = extract_scene(scene, workers=1, progress=False)
    assert not (scene / "hdr" / "000001.png").exists() and _no_temp_files(scene) == []
    assert any("000001.png: missing in hdr/" in p for p in rep.problems)


def test_cli_lists_truncated_missing_and_undecodable_frames(tmp_path):
    scene = make_scene(tmp_path / "s", n=4)
    trunc = scene / "raw" / "000001.dng"
    data = trunc.read_bytes()
    trunc.write_bytes(data[: len(data) // 2])
    (scene / "raw" / "000002.dng").unlink()  # listed in groundtruth.txt, no raw file
    gpr = REAL_RAW / "GOPR0024_gopro_hero6.GPR"
    if gpr.is_file():
        shutil.copy(gpr, scene / "raw" / "000003.dng")  # a real file LibRaw cannot decode
    proc = subprocess.run([sys.executable, "-m", "rawslam_exp.data", "extract", str(scene), "--workers", "1",
                           "--no-progress"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    assert "Traceback" not in out
    assert any("000001.dng" in line and "truncated" in line for line in out.splitlines()), out
    assert any("000002.dng" in line and "missing" in line for line in out.splitlines()), out
    if gpr.is_file():
        assert any("000003.dng" in line and "unsupported" in line.lower() for line in out.splitlines()), out
    assert "000000.dng" not in out and "/000000.png" not in out  # the good frame is not listed
    assert (scene / "hdr" / "000000.png").is_file()


def test_verify_names_an_8_bit_file_in_hdr(tmp_path, capsys):
    scene = make_scene(tmp_path / "s", n=2)
    assert main(["extract", str(scene), "--workers", "1", "--no-progress"]) == 0
    assert main(["verify", str(scene)]) == 0
    shutil.copy(scene / "ldr" / "000001.png", scene / "hdr" / "000001.png")
    capsys.readouterr()
    assert main(["verify", str(scene)]) == 1
    err = capsys.readouterr().err
    line = next(line for line in err.splitlines() if "hdr/000001.png" in line)
    assert "uint8" in line and "expected uint16" in line


def test_verify_finds_size_and_readability_problems(tmp_path):
    scene = make_scene(tmp_path / "s", n=2)
    assert extract_scene(scene, workers=1, progress=False).ok
    (scene / "ldr" / "000000.png").write_bytes(b"\x89PNG not really")
    small = cv2.imread(str(scene / "ldr" / "000001.png"), cv2.IMREAD_UNCHANGED)[:40]
    cv2.imwrite(str(scene / "ldr" / "000001.png"), small)
    problems = verify_scene(scene)
    assert any("ldr/000000.png: unreadable PNG" in p for p in problems)
    assert any("ldr/000001.png" in p and "differs" in p for p in problems)
    assert any("ldr/000001.png" in p and "my_dataset.yaml" in p for p in problems)
    (scene / "my_dataset.yaml").write_text("fx: 1\n")
    assert any("my_dataset.yaml" in p and "'width'" in p for p in verify_scene(scene))


def test_cli_missing_scene_or_groundtruth_exits_2(tmp_path, capsys):
    assert main(["verify", str(tmp_path / "nope")]) == 2
    assert main(["extract", str(tmp_path / "nope"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("nope" in line and "not found" in line for line in err)
    (tmp_path / "empty").mkdir()
    assert main(["extract", str(tmp_path / "empty"), "--no-progress"]) == 2
    assert "groundtruth.txt" in capsys.readouterr().err


def test_cli_synth_calls_generate_scene(tmp_path, monkeypatch, capsys):
    import rawslam_exp.data.synth as synth

    calls = []
    monkeypatch.setattr(synth, "generate_scene", lambda *a, **k: calls.append((a, k)), raising=False)
    out = tmp_path / "scene"
    assert main(["synth", "standard", "--out", str(out), "--frames", "5", "--width", "96", "--seed", "3"]) == 0
    assert calls == [(("standard", out), dict(frames=5, width=96, seed=3))]


# ----------------------------------------------------------------------------------------------------------
# real files

def test_real_kdc_decodes_to_both_streams():
    hdr, ldr = decode_raw(_real("RAW_KODAK_DC50_rawpy.KDC"), ldr_extraction="same_scaling")
    assert hdr.shape == ldr.shape == (512, 768, 3)
    assert hdr.dtype == np.uint16 and ldr.dtype == np.uint8
    assert 0 < hdr.mean() < 65535 and hdr.std() > 0
    assert np.array_equal(ldr, ldr_from_hdr(hdr))  # one decode scaling on real data too


def test_real_linear_dng_decodes():
    hdr, ldr = decode_raw(_real("canon_eos_6d_photoprism.dng"))
    assert hdr.shape == ldr.shape == (816, 1224, 3)
    assert hdr.dtype == np.uint16 and ldr.dtype == np.uint8 and hdr.std() > 0


def test_real_gpr_is_rejected_naming_the_file():
    path = _real("GOPR0024_gopro_hero6.GPR")
    with pytest.raises(RawDecodeError) as exc:
        decode_raw(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg and "unsupported" in msg.lower()


# ----------------------------------------------------------------------------------------------------------
# issue 15, item 4: the paper's LDR extraction, recorded in the scene folder

def _direct_postprocess(path: Path, **kw) -> np.ndarray:
    """rawpy.postprocess with the settings both streams share, plus ``kw``."""
    import rawpy

    with rawpy.imread(str(path)) as r:
        return r.postprocess(use_camera_wb=True, output_color=rawpy.ColorSpace.sRGB, adjust_maximum_thr=0.0, **kw)


def test_paper_ldr_is_rawpys_isp_output_and_hdr_is_unchanged():
    """The LDR stream of the real linear Canon DNG is rawpy's 8-bit gamma (2.2, 0) output with auto-brightness
    left on (within one code on ≥ 99 % of pixels); the HDR stream is the no-auto-bright linear decode."""
    path = _real("canon_eos_6d_photoprism.dng")
    hdr, ldr = decode_raw(path)
    want_ldr = _direct_postprocess(path, gamma=(2.2, 0), output_bps=8)  # no_auto_bright left at False
    within_one = np.abs(ldr.astype(int) - want_ldr.astype(int)) <= 1
    assert within_one.mean() >= 0.99
    want_hdr = _direct_postprocess(path, gamma=(1, 1), output_bps=16, no_auto_bright=True)
    assert np.array_equal(hdr, want_hdr)
    hdr_same, ldr_same = decode_raw(path, ldr_extraction="same_scaling")
    assert np.array_equal(hdr_same, hdr)  # the HDR stream does not depend on the LDR extraction
    assert ldr.mean() > ldr_same.mean()  # auto-brightness brightened (and clipped) the ISP stream
    assert (ldr == 255).mean() > (ldr_same == 255).mean()


def test_unknown_ldr_extraction_is_refused(ramp):
    with pytest.raises(ValueError, match="paper_isp, same_scaling"):
        decode_raw(ramp["path"], ldr_extraction="camera")


def test_extraction_is_recorded_and_enters_the_digest(tmp_path):
    import json

    from rawslam_exp.data.rawslam import RawSlamScene

    scene = make_scene(tmp_path / "s", n=2)
    (scene / "depth").mkdir()
    for i in range(2):
        cv2.imwrite(str(scene / "depth" / f"{i:06d}.png"), np.full((48, 64), 1000, np.uint16))
    assert extract_scene(scene, workers=1, progress=False, ldr_extraction="same_scaling").ok
    rec = json.loads((scene / "extraction.json").read_text())
    assert rec["ldr_extraction"] == "same_scaling" and rec["ldr"]["no_auto_bright"] is True
    assert rec["hdr"]["no_auto_bright"] is True and rec["ldr"]["gamma"] == [2.2, 0.0]
    digest_same = RawSlamScene(scene).digest
    same_ldr = cv2.imread(str(scene / "ldr" / "000000.png"), cv2.IMREAD_UNCHANGED)
    # the run asks for the paper's extraction: an 8-bit read of this folder is refused, naming the record
    with pytest.raises(ValueError, match="extraction.json.*same_scaling"):
        RawSlamScene(scene, ldr_extraction="paper_isp").validate(8, [0])
    # another extraction re-decodes every frame (nothing skipped) and changes the digest
    rep = extract_scene(scene, workers=1, progress=False)
    assert rep.ok and rep.skipped == [] and len(rep.decoded) == 2
    assert json.loads((scene / "extraction.json").read_text())["ldr_extraction"] == "paper_isp"
    assert RawSlamScene(scene).digest != digest_same
    assert not np.array_equal(cv2.imread(str(scene / "ldr" / "000000.png"), cv2.IMREAD_UNCHANGED), same_ldr)
    RawSlamScene(scene, ldr_extraction="paper_isp").validate(8, [0])
    # the same extraction again: every frame skipped
    assert len(extract_scene(scene, workers=1, progress=False).skipped) == 2


def test_extract_cli_takes_the_ldr_extraction(tmp_path):
    import json

    from rawslam_exp.data.__main__ import main

    scene = make_scene(tmp_path / "s", n=1)
    assert main(["extract", str(scene), "--workers", "1", "--no-progress", "--ldr-extraction", "same_scaling"]) == 0
    assert json.loads((scene / "extraction.json").read_text())["ldr_extraction"] == "same_scaling"
