"""Scene loaders: TUM RGB-D on the bundled test sequence, RawSLAM format on hand-made folders, the cache."""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from rawslam_exp import paths
from rawslam_exp.data import scene as scene_mod
from rawslam_exp.data.poses import euler_to_c2w, read_tum_trajectory, write_rawslam_groundtruth
from rawslam_exp.data.scene import open_scene, output_size, resize_depth, scale_intrinsics
from rawslam_exp.data.tum import CAMERAS, TumScene, associate, read_file_list

TUM_FOLDER = "tum_fr1_rpy_100"


def tum_dir() -> Path:
    d = paths.testdata_root() / TUM_FOLDER
    if not d.is_dir():
        pytest.skip(f"test data not found at {d} (set RAWSLAM_TESTDATA)")
    return d


def tum_cfg(**kw):
    cfg = dict(dataset="tum", name="fr1_rpy_test", root=str(paths.testdata_root()), folder=TUM_FOLDER, camera="fr1")
    cfg.update(kw)
    return OmegaConf.create(cfg)  # the loaders take DictConfig (what Hydra hands over) as well as dicts


# --- TUM -------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tum_stream():
    tum_dir()
    return open_scene(tum_cfg(), bitdepth=8, width=160, height=None, use_cache=False)


def test_tum_loads_100_associated_frames_on_a_160x120_grid(tum_stream):
    s = tum_stream
    assert (s.dataset, s.name, s.bitdepth) == ("tum", "fr1_rpy_test", 8)
    assert (s.width, s.height) == (160, 120) and len(s.frames) == 100 and len(s) == 100
    (fx, fy, cx, cy), _ = CAMERAS["fr1"]
    f = 160 / 640
    np.testing.assert_allclose(s.K, [[fx * f, 0, (cx + 0.5) * f - 0.5], [0, fy * f, (cy + 0.5) * f - 0.5], [0, 0, 1]])
    fr = s.frames[0]
    assert fr.image.shape == (3, 120, 160) and fr.image.dtype == torch.float32
    assert fr.depth.shape == (120, 160) and fr.depth.dtype == torch.float32
    assert fr.pose_c2w.shape == (4, 4) and fr.pose_c2w.dtype == torch.float64
    torch.testing.assert_close(fr.K, torch.from_numpy(s.K.astype(np.float32)))
    assert 0.0 <= fr.image.min() and fr.image.max() <= 1.0 and fr.image.mean() > 0.05
    assert fr.frame_id == "1305031229.528748" and fr.timestamp == pytest.approx(1305031229.528748)
    assert s.gt_c2w.shape == (100, 4, 4) and np.all(np.isfinite(s.gt_c2w))
    assert np.all(np.diff(s.timestamps) > 0)
    assert 0.0 < s.gt_path_length_m < 5.0


def test_tum_depth_is_metres_and_plausible(tum_stream):
    for i in (0, 50, 99):
        d = tum_stream.frames[i].depth.numpy()
        valid = d[d > 0]
        assert valid.size > 0.4 * d.size
        lo, med, hi = np.percentile(valid, [5, 50, 95])
        assert 0.3 < lo and hi < 5.0 and 0.5 < med < 4.0, (lo, med, hi)  # an office seen from ~1-3 m
        assert valid.min() > 0.3 and valid.max() < 10.0  # within the Kinect's range


def test_tum_first_gt_pose_is_the_nearest_groundtruth_row(tum_stream):
    gt_t, gt_T = read_tum_trajectory(tum_dir() / "groundtruth.txt")
    for i in (0, 37, 99):
        k = int(np.argmin(np.abs(gt_t - tum_stream.timestamps[i])))
        assert abs(gt_t[k] - tum_stream.timestamps[i]) < 0.02
        np.testing.assert_allclose(tum_stream.gt_c2w[i], gt_T[k], atol=1e-12)
        if i == 0:
            np.testing.assert_allclose(tum_stream.frames[0].pose_c2w.numpy(), gt_T[k], atol=1e-12)


def test_tum_association_file_and_computed_association_agree():
    d = tum_dir()
    a = TumScene(d, camera="fr1", use_associations=True)
    b = TumScene(d, camera="fr1", use_associations=False)
    assert a.association_source == "associations.txt" and b.association_source.startswith("associate")
    assert len(a.frame_ids) == len(b.frame_ids) == 100
    assert a.frame_ids == b.frame_ids
    assert a.depth_files == b.depth_files and a.rgb_files == b.rgb_files
    assert np.all(np.abs(a.timestamps - a.depth_timestamps) < 0.02)
    np.testing.assert_array_equal(a.gt_c2w, b.gt_c2w)
    assert TumScene(d, camera="fr1").association_source == "associations.txt"  # the file wins when present


def test_associate_is_greedy_one_to_one_by_smallest_dt():
    rgb = [(t, str(t), f"rgb/{t}.png") for t in (0.0, 0.010, 0.100, 0.500)]
    depth = [(t, str(t), f"depth/{t}.png") for t in (0.004, 0.011, 0.125, 0.60)]
    pairs = associate(rgb, depth, 0.02)
    # 0.010↔0.011 (dt 1 ms) is taken first, so 0.0 gets 0.004; 0.100↔0.125 is 25 ms > 20 ms; 0.5 has none.
    assert pairs == [(0, 0), (1, 1)]


def test_tum_bitdepth_16_is_refused():
    tum_dir()
    with pytest.raises(ValueError, match="8-bit images only; use bitdepth=8"):
        open_scene(tum_cfg(), bitdepth=16, width=160, use_cache=False)


def test_tum_camera_is_inferred_from_folder_name_and_unknown_camera_is_an_error(tmp_path):
    d = tum_dir()
    assert TumScene(d).camera == "fr1"  # tum_fr1_rpy_100
    other = tmp_path / "sequence"
    shutil.copytree(d, other, ignore=shutil.ignore_patterns("*.png"))
    with pytest.raises(ValueError, match="unknown TUM camera"):
        TumScene(other)


def test_tum_frames_without_gt_are_dropped(tmp_path, caplog):
    d = tum_dir()
    seq = tmp_path / "rgbd_dataset_freiburg1_rpy"
    seq.mkdir()
    for name in ("rgb", "depth"):
        (seq / name).symlink_to(d / name)
    for name in ("rgb.txt", "depth.txt", "associations.txt"):
        shutil.copy(d / name, seq / name)
    lines = (d / "groundtruth.txt").read_text().splitlines()
    header = [ln for ln in lines if ln.startswith("#")]
    rows = [ln for ln in lines if ln and not ln.startswith("#")]
    t_mid = read_file_list(d / "rgb.txt")[49][0]
    keep = [r for r in rows if float(r.split()[0]) < t_mid]  # GT stops half way
    (seq / "groundtruth.txt").write_text("\n".join(header + keep) + "\n")
    with caplog.at_level("WARNING"):
        s = TumScene(seq)
    assert 45 <= len(s.frame_ids) < 100 and len(s.dropped_no_gt) == 100 - len(s.frame_ids)
    assert "without a ground-truth pose" in caplog.text


def test_tum_missing_folder_says_where_it_goes(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found") as exc:
        open_scene(tum_cfg(root=str(tmp_path)), bitdepth=8, width=160, use_cache=False)
    assert str(tmp_path / TUM_FOLDER) in str(exc.value)


def test_tum_undistortion_keeps_depth_values_unblended():
    s = TumScene(tum_dir(), camera="fr1")
    raw = cv2.imread(str(s.depth_files[0]), cv2.IMREAD_UNCHANGED)
    _, depth = s.decode(0)
    codes = np.unique(np.round(depth[depth > 0] * 5000).astype(np.int64))
    assert np.isin(codes, np.unique(raw)).all()  # nearest-neighbour: only values present in the raw map
    assert not np.array_equal(depth, raw / 5000.0)  # but the image did move (fr1 is distorted)


# --- RawSLAM format -------------------------------------------------------------------------------------
W0, H0 = 48, 27  # 16:9, three times the test grid 16×9
DEPTH_SCALE = 1000.0


def make_rawslam_scene(root: Path, name: str = "tiny", n: int = 5, *, imu: bool = True, exposure: bool = False,
                       radiance: bool = False, seed: int = 0) -> Path:
    """A RawSLAM-format folder written with cv2 directly (no raw/ or DNGs needed)."""
    rng = np.random.default_rng(seed)
    d = root / name
    for sub in ("hdr", "ldr", "depth") + (("imu",) if imu else ()) + (("radiance",) if radiance else ()):
        (d / sub).mkdir(parents=True, exist_ok=True)
    (d / "my_dataset.yaml").write_text(f"fx: 40.0\nfy: 41.0\ncx: 23.5\ncy: 13.0\nwidth: {W0}\nheight: {H0}\n"
                                       f"depth_scale: {DEPTH_SCALE}\n")
    eul = np.column_stack([np.linspace(0, 30, n), np.linspace(0, -20, n), np.linspace(0, 170, n)])
    xyz = np.column_stack([np.linspace(0, 0.4, n), np.zeros(n), np.zeros(n)])
    write_rawslam_groundtruth(d / "groundtruth.txt", list(range(n)), np.arange(n) / 30.0, euler_to_c2w(xyz, eul))
    for i in range(n):
        fid = f"{i:06d}"
        rad = rng.uniform(0.0, 1.0, (H0, W0, 3)).astype(np.float32)
        hdr = np.round(rad * 65535).astype(np.uint16)
        ldr = np.round((rad ** (1 / 2.2)) * 255).astype(np.uint8)
        cv2.imwrite(str(d / "hdr" / f"{fid}.png"), hdr[..., ::-1])  # stored BGR like OpenCV writes it
        cv2.imwrite(str(d / "ldr" / f"{fid}.png"), ldr[..., ::-1])
        depth = np.full((H0, W0), 2000, np.uint16)
        depth[:, W0 // 2:] = 3000
        depth[3:9, 3:9] = 0  # a hole aligned with the 3×3 blocks of the 16×9 grid
        cv2.imwrite(str(d / "depth" / f"{fid}.png"), depth)
        if imu:
            np.save(d / "imu" / f"{fid}.npy", np.array([1 / 30, 0, 9.81, 0, 0.01 * i, 0, 0]))
        if radiance:
            np.save(d / "radiance" / f"{fid}.npy", rad)
    if exposure:
        (d / "exposure.txt").write_text("".join(f"{i} {0.01 * (i + 1)}\n" for i in range(n)))
    return d


def rs_cfg(root: Path, name: str = "tiny", **kw):
    cfg = dict(dataset="rawslam", name=name, root=str(root), folder=None, camera=None, preset=None, stride=1,
               max_frames=None)
    cfg.update(kw)
    return cfg


@pytest.mark.parametrize("bitdepth, stream, scale", [(16, "hdr", 65535.0), (8, "ldr", 255.0)])
def test_rawslam_native_resolution_matches_the_png_stream(tmp_path, bitdepth, stream, scale):
    d = make_rawslam_scene(tmp_path)
    s = open_scene(rs_cfg(tmp_path), bitdepth=bitdepth, width=W0, height=H0, use_cache=False)
    assert (s.width, s.height, len(s.frames), s.bitdepth) == (W0, H0, 5, bitdepth)
    np.testing.assert_allclose(s.K, [[40, 0, 23.5], [0, 41, 13.0], [0, 0, 1]])
    for i, fr in enumerate(s.frames):
        png = cv2.imread(str(d / stream / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)[..., ::-1]
        np.testing.assert_array_equal(fr.image.numpy(), (png.astype(np.float32) / np.float32(scale)).transpose(2, 0, 1))
        assert fr.depth[0, W0 - 1] == pytest.approx(3.0) and fr.depth[4, 4] == 0
        assert fr.bitdepth == bitdepth and fr.index == i and fr.frame_id == f"{i:06d}"
        assert fr.timestamp == pytest.approx(i / 30.0, abs=1e-6)  # groundtruth.txt holds µs
    assert s.imu.shape == (5, 7) and s.imu[3, 4] == pytest.approx(0.03)
    assert s.exposure is None and not s.has_radiance


@pytest.mark.parametrize("bitdepth", [16, 8])
def test_rawslam_downsampling_scales_K_and_keeps_depth_holes(tmp_path, bitdepth):
    make_rawslam_scene(tmp_path)
    s = open_scene(rs_cfg(tmp_path), bitdepth=bitdepth, width=16, height=None, use_cache=False)
    assert (s.width, s.height) == (16, 9)  # height from the 16:9 aspect ratio
    np.testing.assert_allclose(s.K, [[40 / 3, 0, 24 / 3 - 0.5], [0, 41 / 3, 13.5 / 3 - 0.5], [0, 0, 1]])
    fr = s.frames[0]
    assert fr.image.shape == (3, 9, 16) and fr.depth.shape == (9, 16)
    d = fr.depth.numpy()
    assert np.all(d[1:3, 1:3] == 0)  # the 6×6 hole → a 2×2 hole
    assert set(np.unique(d)) <= {0.0, 2.0, 3.0}  # never a blend of 2 m and 3 m or of a surface and a hole
    assert (d == 0).sum() == 4


def test_resize_depth_never_blends_and_follows_the_majority_rule():
    d = np.zeros((4, 8), np.float32)
    d[:, :4] = 1.0
    d[:, 4:] = 2.0
    d[0, 0] = 0.0  # one hole pixel in a 2×2 block: the block stays valid
    d[2:4, 4:6] = 0.0  # a full block hole stays a hole
    d[0:2, 6] = 0.0  # half the block invalid: valid (≥ half valid), value from the valid half
    d[2, 2], d[2, 3], d[3, 3] = 5.0, 6.0, 7.0  # mixed values: lower median of actual values, not their mean
    out = resize_depth(d, 4, 2)
    np.testing.assert_array_equal(out, [[1.0, 1.0, 2.0, 2.0], [1.0, 5.0, 0.0, 2.0]])
    # Non-integer factor: every output value is one of the inputs.
    rng = np.random.default_rng(0)
    big = rng.choice([0.0, 1.5, 2.5, 4.0], size=(37, 53)).astype(np.float32)
    small = resize_depth(big, 10, 7)
    assert small.shape == (7, 10) and set(np.unique(small)) <= {0.0, 1.5, 2.5, 4.0}
    assert np.all(resize_depth(np.zeros((30, 40), np.float32), 8, 6) == 0)


def test_scale_intrinsics_pixel_centre_convention_and_output_size():
    K = np.array([[517.3, 0, 318.6], [0, 516.5, 255.3], [0, 0, 1]])
    K2 = scale_intrinsics(K, 640, 480, 160, 120)
    # The image's centre (W0-1)/2 maps to the small image's centre (W-1)/2.
    K3 = scale_intrinsics(np.array([[1.0, 0, 319.5], [0, 1.0, 239.5], [0, 0, 1]]), 640, 480, 160, 120)
    assert K3[0, 2] == pytest.approx(79.5) and K3[1, 2] == pytest.approx(59.5)
    assert K2[0, 0] == pytest.approx(517.3 / 4) and K2[1, 1] == pytest.approx(516.5 / 4)
    assert output_size(480, 270, 160, None) == (160, 90)
    assert output_size(640, 480, 160, None) == (160, 120)
    assert output_size(640, 480, 160, 100) == (160, 100)
    with pytest.raises(ValueError, match="engine.width"):
        output_size(640, 480, 0, None)


def test_rawslam_wrong_dtype_in_hdr_names_the_file(tmp_path):
    d = make_rawslam_scene(tmp_path)
    bad = d / "hdr" / "000000.png"
    cv2.imwrite(str(bad), np.zeros((H0, W0, 3), np.uint8))
    with pytest.raises(ValueError, match=r"expected uint16 \(16-bit HDR stream\), got uint8") as exc:
        open_scene(rs_cfg(tmp_path), bitdepth=16, width=16, use_cache=False)
    assert str(bad) in str(exc.value)
    # A later frame is checked when it is decoded.
    d2 = make_rawslam_scene(tmp_path, "tiny2")
    bad2 = d2 / "hdr" / "000003.png"
    cv2.imwrite(str(bad2), np.zeros((H0, W0, 3), np.uint8))
    s = open_scene(rs_cfg(tmp_path, "tiny2"), bitdepth=16, width=16, use_cache=False)
    s.frames[2]
    with pytest.raises(ValueError, match="expected uint16") as exc:
        s.frames[3]
    assert str(bad2) in str(exc.value)


def test_rawslam_16_bit_file_in_ldr_is_refused(tmp_path):
    d = make_rawslam_scene(tmp_path)
    cv2.imwrite(str(d / "ldr" / "000000.png"), np.zeros((H0, W0, 3), np.uint16))
    with pytest.raises(ValueError, match=r"expected uint8 \(8-bit LDR stream\), got uint16"):
        open_scene(rs_cfg(tmp_path), bitdepth=8, width=16, use_cache=False)


def test_rawslam_missing_frame_names_the_file(tmp_path):
    d = make_rawslam_scene(tmp_path)
    (d / "ldr" / "000003.png").unlink()
    with pytest.raises(FileNotFoundError, match="missing") as exc:
        open_scene(rs_cfg(tmp_path), bitdepth=8, width=16, use_cache=False)
    assert str(d / "ldr" / "000003.png") in str(exc.value)
    # The 16-bit stream is complete, so a 16-bit run opens; max_frames below the gap also opens at 8 bit.
    assert len(open_scene(rs_cfg(tmp_path), bitdepth=16, width=16, use_cache=False)) == 5
    assert len(open_scene(rs_cfg(tmp_path, max_frames=3), bitdepth=8, width=16, use_cache=False)) == 3


def test_rawslam_wrong_size_depth_names_the_file(tmp_path):
    d = make_rawslam_scene(tmp_path)
    bad = d / "depth" / "000000.png"
    cv2.imwrite(str(bad), np.zeros((H0 - 1, W0), np.uint16))
    with pytest.raises(ValueError, match="differs from the image size") as exc:
        open_scene(rs_cfg(tmp_path), bitdepth=16, width=16, use_cache=False)
    assert str(bad) in str(exc.value)


def test_rawslam_empty_groundtruth_is_an_error(tmp_path):
    d = make_rawslam_scene(tmp_path)
    (d / "groundtruth.txt").write_text("")
    with pytest.raises(ValueError, match="no poses") as exc:
        open_scene(rs_cfg(tmp_path), bitdepth=16, width=16, use_cache=False)
    assert str(d / "groundtruth.txt") in str(exc.value)


def test_rawslam_yaml_missing_key_names_file_and_key(tmp_path):
    d = make_rawslam_scene(tmp_path)
    (d / "my_dataset.yaml").write_text("fx: 1\nfy: 1\ncx: 1\ncy: 1\nwidth: 48\nheight: 27\n")
    with pytest.raises(ValueError, match="missing key 'depth_scale'") as exc:
        open_scene(rs_cfg(tmp_path), bitdepth=16, width=16, use_cache=False)
    assert "my_dataset.yaml" in str(exc.value)


def test_rawslam_missing_scene_says_where_data_goes_and_how_to_extract(tmp_path):
    with pytest.raises(FileNotFoundError) as exc:
        open_scene(rs_cfg(tmp_path, "bottles"), bitdepth=16, width=160, use_cache=False)
    msg = str(exc.value)
    assert str(tmp_path / "bottles") in msg and "python -m rawslam_exp.data extract" in msg


def test_rawslam_not_extracted_yet_says_how_to_extract(tmp_path):
    d = make_rawslam_scene(tmp_path)
    shutil.rmtree(d / "hdr")
    (d / "raw").mkdir()
    with pytest.raises(FileNotFoundError, match="python -m rawslam_exp.data extract"):
        open_scene(rs_cfg(tmp_path), bitdepth=16, width=16, use_cache=False)


def test_stride_and_max_frames_select_frames(tmp_path):
    make_rawslam_scene(tmp_path, n=7)
    s = open_scene(rs_cfg(tmp_path, stride=2, max_frames=3), bitdepth=8, width=16, use_cache=False)
    assert s.frame_ids == ["000000", "000002", "000004"] and len(s.frames) == 3
    assert [f.frame_id for f in s.frames] == s.frame_ids and [f.index for f in s.frames] == [0, 1, 2]
    assert s.frames[-1].frame_id == "000004" and s.gt_c2w.shape == (3, 4, 4)
    full = open_scene(rs_cfg(tmp_path), bitdepth=8, width=16, use_cache=False)
    np.testing.assert_array_equal(s.gt_c2w, full.gt_c2w[[0, 2, 4]])
    assert full.gt_path_length_m == pytest.approx(0.4)
    with pytest.raises(IndexError):
        s.frames[3]


def test_digest_is_stable_and_independent_of_bitdepth(tmp_path):
    d = make_rawslam_scene(tmp_path)
    a = open_scene(rs_cfg(tmp_path), bitdepth=16, width=16, use_cache=False)
    b = open_scene(rs_cfg(tmp_path), bitdepth=8, width=16, use_cache=False)
    assert a.digest == b.digest and len(a.digest) == 64
    copy = tmp_path / "copy"
    shutil.copytree(d, copy / "tiny")  # a copy elsewhere (new mtimes) has the same content digest
    assert open_scene(rs_cfg(copy), bitdepth=16, width=16, use_cache=False).digest == a.digest
    (d / "groundtruth.txt").write_text((d / "groundtruth.txt").read_text().replace("0.4", "0.5"))
    assert open_scene(rs_cfg(tmp_path), bitdepth=16, width=16, use_cache=False).digest != a.digest


def test_cache_second_open_reads_no_png(tmp_path, monkeypatch):
    make_rawslam_scene(tmp_path / "data")
    cache = tmp_path / "cache"
    s1 = open_scene(rs_cfg(tmp_path / "data"), bitdepth=16, width=16, cache_dir=cache)
    first = [(f.image.clone(), f.depth.clone()) for f in s1.frames]
    assert len(list(cache.glob("*/*.image.npy"))) == 5

    def no_imread(*a, **k):
        raise AssertionError("cv2.imread called although the frames are cached")

    monkeypatch.setattr(cv2, "imread", no_imread)
    s2 = open_scene(rs_cfg(tmp_path / "data"), bitdepth=16, width=16, cache_dir=cache)
    for (img, dep), f in zip(first, s2.frames):
        torch.testing.assert_close(f.image, img, rtol=0, atol=0)  # bit-faithful float32
        torch.testing.assert_close(f.depth, dep, rtol=0, atol=0)
    # Another bit depth or grid is another cache entry, so it decodes (and here hits the patched imread).
    with pytest.raises(AssertionError, match="cv2.imread called"):
        open_scene(rs_cfg(tmp_path / "data"), bitdepth=8, width=16, cache_dir=cache)


def test_cache_is_filled_lazily_and_stride_reuses_it(tmp_path, monkeypatch):
    make_rawslam_scene(tmp_path / "data", n=6)
    cache = tmp_path / "cache"
    s = open_scene(rs_cfg(tmp_path / "data", max_frames=2), bitdepth=8, width=16, cache_dir=cache)
    assert len(list(cache.glob("*/*.image.npy"))) == 1  # only the first frame, checked at open
    list(s.frames)
    assert len(list(cache.glob("*/*.image.npy"))) == 2
    monkeypatch.setenv("RAWSLAM_CACHE", str(cache))  # the default cache dir follows the environment
    s2 = open_scene(rs_cfg(tmp_path / "data", stride=2), bitdepth=8, width=16)
    list(s2.frames)
    assert sorted(p.name.split(".")[0] for p in cache.glob("*/*.image.npy")) == ["000000", "000001", "000002",
                                                                                 "000004"]


def test_rescaled_scene_gets_a_new_cache_entry(tmp_path):
    d = make_rawslam_scene(tmp_path / "data")
    cache = tmp_path / "cache"
    a = open_scene(rs_cfg(tmp_path / "data"), bitdepth=16, width=16, cache_dir=cache).frames[0].image.clone()
    # Re-extraction (same sizes, new content and mtimes) must not be served from the stale cache.
    img = cv2.imread(str(d / "hdr" / "000000.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(d / "hdr" / "000000.png"), (img // 2).astype(np.uint16))
    import os
    st = os.stat(d / "hdr" / "000000.png")
    os.utime(d / "hdr" / "000000.png", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    b = open_scene(rs_cfg(tmp_path / "data"), bitdepth=16, width=16, cache_dir=cache).frames[0].image
    assert not torch.equal(a, b)


def test_synthetic_scene_loads_exposure_and_radiance(tmp_path, monkeypatch):
    calls = []

    def fake_ensure_scene(preset, root, *, frames=None, width=None, height=None, seed=0, **overrides):
        calls.append((preset, Path(root), frames, width, height, seed))
        return make_rawslam_scene(Path(root), preset, n=4, exposure=True, radiance=True, imu=False)

    import rawslam_exp.data.synth as synth
    monkeypatch.setattr(synth, "ensure_scene", fake_ensure_scene, raising=False)
    cfg = dict(dataset="synthetic", name="standard", preset="standard", root=str(tmp_path), synth_seed=3,
               synth_frames=4, synth_width=None, synth_height=None)
    s = open_scene(cfg, bitdepth=16, width=16, cache_dir=tmp_path / "cache")
    assert calls == [("standard", tmp_path, 4, None, None, 3)]
    assert s.dataset == "synthetic" and s.has_radiance and s.imu is None
    np.testing.assert_allclose(s.exposure, [0.01, 0.02, 0.03, 0.04])
    fr = s.frames[1]
    assert fr.exposure == pytest.approx(0.02) and fr.radiance.shape == (3, 9, 16)
    rad = np.load(tmp_path / "standard" / "radiance" / "000001.npy")
    expected = cv2.resize(rad, (16, 9), interpolation=cv2.INTER_AREA).transpose(2, 0, 1)
    np.testing.assert_allclose(fr.radiance.numpy(), expected, atol=1e-6)
    # HDR image ≈ radiance (quantisation only), both on the /65535 scale.
    assert float((fr.image - fr.radiance).abs().max()) < 1e-4
    s8 = open_scene(cfg, bitdepth=8, width=16, cache_dir=tmp_path / "cache")
    assert not s8.has_radiance and s8.frames[0].radiance is None and s8.frames[0].exposure == pytest.approx(0.01)


def test_resolve_data_root(monkeypatch, tmp_path):
    monkeypatch.setenv("RAWSLAM_TESTDATA", str(tmp_path))
    assert paths.resolve_data_root("testdata:", "tum") == tmp_path
    assert paths.resolve_data_root("testdata:/tum", "tum") == tmp_path / "tum"
    monkeypatch.setenv("RAWSLAM_TUM", str(tmp_path / "tumroot"))
    assert paths.resolve_data_root(None, "tum") == tmp_path / "tumroot"
    assert paths.resolve_data_root(str(tmp_path / "x"), "rawslam") == tmp_path / "x"
    monkeypatch.delenv("RAWSLAM_TESTDATA")
    assert paths.testdata_root() == paths.REPO_ROOT.parent / "shared" / "testdata"
    # The configs' relative default finds the test data from any working directory.
    monkeypatch.chdir(tmp_path)
    if (paths.REPO_ROOT / "../shared/testdata").is_dir():
        assert paths.resolve_data_root("../shared/testdata", "tum") == (paths.REPO_ROOT / "../shared/testdata").resolve()


def test_scene_config_with_enum_dataset_and_plain_strings_out(tmp_path):
    from enum import Enum

    class Dataset(str, Enum):  # what the Hydra schema hands over
        rawslam = "rawslam"

    make_rawslam_scene(tmp_path)
    s = open_scene(rs_cfg(tmp_path, dataset=Dataset.rawslam), bitdepth=8, width=16, use_cache=False)
    assert type(s.dataset) is str and s.dataset == "rawslam"
    with pytest.raises(ValueError, match="scene.dataset must be one of"):
        open_scene(rs_cfg(tmp_path, dataset="kitti"), bitdepth=8, width=16, use_cache=False)
    with pytest.raises(ValueError, match="bitdepth must be 8 or 16"):
        open_scene(rs_cfg(tmp_path), bitdepth=12, width=16, use_cache=False)


_FILL = """
import sys, numpy as np
from rawslam_exp.data.scene import open_scene
cfg = dict(dataset="rawslam", name="tiny", root=sys.argv[1])
s = open_scene(cfg, bitdepth=16, width=16, cache_dir=sys.argv[2])
np.save(sys.argv[3], np.stack([f.image.numpy() for f in s.frames]))
"""


def test_two_processes_fill_one_cache(tmp_path):
    import subprocess
    import sys

    make_rawslam_scene(tmp_path / "data", n=8)
    cache = tmp_path / "cache"
    procs = [subprocess.Popen([sys.executable, "-c", _FILL, str(tmp_path / "data"), str(cache),
                               str(tmp_path / f"out{k}.npy")]) for k in range(2)]
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    a, b = np.load(tmp_path / "out0.npy"), np.load(tmp_path / "out1.npy")
    np.testing.assert_array_equal(a, b)
    assert len(list(cache.glob("*/*.image.npy"))) == 8 and not list(cache.glob("*/*.tmp"))
    s = open_scene(rs_cfg(tmp_path / "data"), bitdepth=16, width=16, cache_dir=cache)
    np.testing.assert_array_equal(np.stack([f.image.numpy() for f in s.frames]), a)


# --- issue 15, item 5: bit depth at the engine's resolution ---------------------------------------------
@pytest.mark.parametrize("bitdepth, levels", [(8, 255.0), (16, 65535.0)])
def test_frames_on_the_engine_grid_keep_the_streams_bit_depth(tmp_path, bitdepth, levels):
    """Area averaging to the engine grid, then rounding: an 8-bit frame takes only 256 values per channel."""
    make_rawslam_scene(tmp_path)
    img = open_scene(rs_cfg(tmp_path), bitdepth=bitdepth, width=16, use_cache=False).frames[0].image.numpy()
    codes = img.astype(np.float64) * levels
    np.testing.assert_allclose(codes, np.rint(codes), atol=1e-3 * (levels / 255.0))
    if bitdepth == 8:
        assert all(len(np.unique(img[c])) <= 256 for c in range(3))
    # the knob off: the float area average, between the grid's levels
    raw = open_scene(rs_cfg(tmp_path, requantize=False), bitdepth=bitdepth, width=16, use_cache=False)
    avg = raw.frames[0].image.numpy().astype(np.float64) * levels
    assert np.abs(avg - np.rint(avg)).max() > 0.01
    np.testing.assert_allclose(img * levels, avg, atol=0.5 + 1e-3 * (levels / 255.0))


def test_requantize_enters_the_cache_key(tmp_path):
    make_rawslam_scene(tmp_path / "data")
    cache = tmp_path / "cache"
    a = open_scene(rs_cfg(tmp_path / "data"), bitdepth=8, width=16, cache_dir=cache)
    b = open_scene(rs_cfg(tmp_path / "data", requantize=False), bitdepth=8, width=16, cache_dir=cache)
    assert a.cache.dir != b.cache.dir
    assert not np.array_equal(a.frames[0].image.numpy(), b.frames[0].image.numpy())


# --- issue 15, item 10: a missing mandatory key is an error naming the file and the key -------------------
def test_missing_mandatory_scene_key_names_the_file_and_key():
    cfg = OmegaConf.create({"dataset": "tum", "name": "fr1_rpy_test", "root": "???", "folder": TUM_FOLDER,
                            "camera": "fr1"})
    with pytest.raises(ValueError) as exc:
        open_scene(cfg, bitdepth=8, width=160, use_cache=False)
    msg = str(exc.value)
    assert "conf/scene/tum/fr1_rpy_test.yaml" in msg and "scene.root" in msg and "'???'" in msg


def test_extraction_and_requantize_knobs_at_both_values_under_smoke(tmp_path):
    """scene.ldr_extraction and scene.requantize at their non-default values drive a smoke run to the end, and
    change what the 8-bit run sees."""
    from conftest import run_smoke_seed

    default, _ = run_smoke_seed(tmp_path, ["method=baseline_ldr"], "default")
    other, _ = run_smoke_seed(tmp_path, ["method=baseline_ldr", "scene.ldr_extraction=same_scaling",
                                         "scene.requantize=false"], "other")
    assert "ate_rmse_cm" in default.metrics and "ate_rmse_cm" in other.metrics
    assert default.metrics["psnr"] != other.metrics["psnr"]
