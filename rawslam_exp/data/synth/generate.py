"""Write a synthetic scene in the RawSLAM release format, then extract it with the same RAW pipeline as real
captures (``rawslam_exp.data.raw``): HDR and LDR are never treated differently here — only the scene is hard.

Scene folder (``out_dir`` is the scene folder itself)::

    raw/000000.dng …        12-bit RGGB Bayer (default) in a 16-bit DNG; WhiteLevel = black + 2**adc_bits − 1
    depth/000000.png …      uint16, metres = value / depth_scale (depth_scale = 1000 → 1 mm), 0 = no depth
    imu/000000.npy …        float64 7-vector: dt (s), accelerometer xyz (m/s², camera frame, gravity
                            included), gyroscope xyz (rad/s, camera frame) — ideal, from the trajectory
    groundtruth.txt         frame_id timestamp_ms x y z rot_x rot_y rot_z (mid-exposure pose)
    my_dataset.yaml         fx fy cx cy width height depth_scale + generator keys (preset, seed, adc_bits, …)
    exposure.txt            frame_id exposure_s (the DNG ExposureTime of that frame)
    radiance/000000.npy …   float16 (H, W, 3): noise-free sensor signal on the hdr/65535 scale (see below)
    labels/000000.png …     uint8 material id per pixel at the mid-exposure pose (legend: materials.json)
    materials.json          material legend (name, kind, textured, glass, …)
    synth_params.json       every SynthParams field, the seed and the generator version
    hdr/ ldr/               written by ``extract_scene`` (the same extraction as real captures)
    extraction.json         which LDR extraction wrote ldr/ (``paper_isp`` by default, ``data/raw.py``)

``radiance/``: the expected value of ``hdr/65535`` before noise — ``radiance · exposure · sensitivity``
averaged over the motion-blur sub-frames, per channel at every pixel (no mosaic, no PRNU, no noise, no
quantisation), *not* clipped (emitters exceed 1; PSNR-µ clamps to [0, 1] as the HDR stream is). It is thus
like-for-like with the extracted HDR stream: ``hdr/65535 ≈ clip(radiance, 0, 1)`` up to noise and demosaicing.
"""
from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import math
import os
import shutil
import time
import uuid
from pathlib import Path

import cv2
import numpy as np

from rawslam_exp.data.poses import write_rawslam_groundtruth

from . import sensor as S
from .layout import Scene, build_scene
from .params import SYNTH_VERSION, SynthParams, resolve_params
from .render import render_frame
from .trajectory import HandheldTrajectory, frame_times, imu_samples

# independent random streams: np.random.default_rng([seed, stream, frame])
_RNG_LAYOUT, _RNG_TRAJ, _RNG_PRNU, _RNG_NOISE, _RNG_DEPTH = 0, 1, 2, 3, 4


def _rng(seed: int, *keys: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), *keys])


class _Renderer:
    """Renders views of one scene (numba kernel) into reusable buffers."""

    def __init__(self, p: SynthParams, scene: Scene):
        self.p, self.sc = p, scene
        self.rad = np.zeros((p.height, p.width, 3), np.float32)
        self.depth = np.zeros((p.height, p.width), np.float64)
        self.mat = np.zeros((p.height, p.width), np.int32)

    def _call(self, c2w, weight, shade, geom):
        p, sc = self.p, self.sc
        render_frame(np.ascontiguousarray(c2w[:3, :3]), np.ascontiguousarray(c2w[:3, 3]), p.fx, p.fy, p.cx, p.cy,
                     p.width, p.height, sc.lo, sc.hi, sc.face_mat, sc.decals,
                     sc.boxes_in_view(c2w, p.fx, p.fy, p.width, p.height), sc.boxes, sc.spheres, sc.materials,
                     sc.points, sc.sun, sc.areas, sc.ambient, bool(p.specular), bool(p.lights_in_view),
                     float(weight), bool(shade), bool(geom), self.rad, self.depth, self.mat)

    def geometry(self, c2w) -> tuple[np.ndarray, np.ndarray]:
        """z-depth (m) and material id at one pose."""
        self._call(c2w, 1.0, False, True)
        return self.depth.copy(), self.mat.copy()

    def radiance(self, poses, geom_index: int | None = None) -> np.ndarray:
        """Mean linear radiance over the given poses (motion-blur sub-frames); the geometry (``self.depth``,
        ``self.mat``) of sub-frame ``geom_index`` is written on the way."""
        self.rad[:] = 0.0
        for k, T in enumerate(poses):
            self._call(T, 1.0 / len(poses), True, k == geom_index)
        return self.rad.copy()


def blur_extent_px(T0: np.ndarray, T1: np.ndarray, fx: float, z_near: float) -> float:
    """Image motion (px) between two poses: rotation angle · f + translation · f / z_near (an upper bound)."""
    R = T0[:3, :3].T @ T1[:3, :3]
    ang = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))
    return fx * (ang + float(np.linalg.norm(T1[:3, 3] - T0[:3, 3])) / max(z_near, 0.05))


def n_subframes(p: SynthParams, blur_px: float) -> int:
    """Sub-frames for one exposure: ``motion_blur_subframes``, or (adaptive) just enough that consecutive
    sub-frames are ≤ ``blur_step_px`` apart in the image — short exposures need fewer. Adaptive counts are
    odd, so that the middle sub-frame is the mid-exposure (GT) pose and gives the frame's depth and labels."""
    n = int(p.motion_blur_subframes)
    if n <= 1 or not p.motion_blur_adaptive:
        return n
    if blur_px <= 0.25:
        return 1
    k = int(min(n, max(3, math.ceil(blur_px / p.blur_step_px) + 1)))
    return k if k % 2 else (k + 1 if k + 1 <= max(n, 3) else k - 1)


def subframe_times(t_mid: float, exposure_s: float, n: int) -> np.ndarray:
    """Sub-frame instants evenly spread over the exposure window centred on ``t_mid``."""
    if n <= 1:
        return np.array([t_mid])
    return t_mid + exposure_s * ((np.arange(n) + 0.5) / n - 0.5)


def sensor_capture(signal: np.ndarray, p: SynthParams, prnu: np.ndarray | None,
                   rng: np.random.Generator) -> np.ndarray:
    """Noise-free full-well-unit signal (H, W, 3) → uint16 RGGB ADC codes (the DNG payload)."""
    e_mean = S.bayer_mosaic(signal) * np.float32(p.full_well_e)
    if p.sensor_noise:
        if prnu is not None:
            e_mean = e_mean * prnu
        e = S.poisson_gaussian_noise(e_mean, p.read_noise_e, p.full_well_e, rng)
    else:
        e = np.minimum(np.maximum(e_mean, 0.0), np.float32(p.full_well_e))
    return S.adc_quantize(e, p.full_well_e, p.adc_max, p.black)


def depth_sensor(z: np.ndarray, material: np.ndarray, p: SynthParams, hole_ids: np.ndarray,
                 rng: np.random.Generator) -> np.ndarray:
    """Exact z-depth → the depth camera's uint16 map: z²-noise, flying pixels, holes, 1 mm quantisation."""
    d = z.astype(np.float64).copy()
    if p.flying_pixels:
        d = S.flying_pixels(d, p.flying_threshold_m, p.flying_prob, rng)
    if p.depth_noise:
        d = d + S.depth_noise_sigma(d, p.depth_noise_k) * rng.standard_normal(d.shape)
    if p.depth_holes:
        d[S.depth_holes_mask(material, z, hole_ids, p.depth_min_m, p.depth_max_m)] = 0.0
    return S.quantize_depth(np.maximum(d, 0.0), p.depth_quant_m)


def _write_yaml(path: Path, p: SynthParams, seed: int) -> None:
    keys = {"fx": p.fx, "fy": p.fy, "cx": p.cx, "cy": p.cy, "width": p.width, "height": p.height,
            "depth_scale": p.depth_scale, "preset": p.preset, "seed": seed, "synthetic": True,
            "adc_bits": p.adc_bits, "black_level": p.black, "white_level": p.white_level,
            "full_well_e": p.full_well_e, "sensor_sensitivity": p.sensor_sensitivity, "fps": p.fps,
            "radiance_scale": "hdr/65535", "params_digest": p.digest(), "generator_version": SYNTH_VERSION}
    lines = []
    for k, v in keys.items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, float):
            v = repr(float(v))
        lines.append(f"{k}: {v}")
    path.write_text("\n".join(lines) + "\n")


def _progress(enabled: bool, total: int, label: str):
    if not enabled:
        return None
    from rawslam_exp.console import progress_bar

    bar = progress_bar()
    bar.start()
    bar.add_task(label, total=total)
    return bar


def write_scene_files(p: SynthParams, out: Path, seed: int, *, progress: bool = False) -> dict:
    """Render and write every file of the scene folder except hdr/ and ldr/; returns timing stats."""
    from rawslam_exp.data.raw import write_dng

    t_start = time.perf_counter()
    out = Path(out)
    for d in ("raw", "depth", "imu", "radiance", "labels"):
        (out / d).mkdir(parents=True, exist_ok=True)
    scene = build_scene(p, _rng(seed, _RNG_LAYOUT))
    traj = HandheldTrajectory(p, _rng(seed, _RNG_TRAJ), scene.table_center)
    times = frame_times(p)
    c2w = traj(times)
    ids = [f"{i:06d}" for i in range(p.n_frames)]
    write_rawslam_groundtruth(out / "groundtruth.txt", list(range(p.n_frames)), times, c2w)
    imu = imu_samples(traj, times, p.fps)
    for fid, row in zip(ids, imu):
        np.save(out / "imu" / f"{fid}.npy", row.astype(np.float64))
    _write_yaml(out / "my_dataset.yaml", p, seed)
    (out / "materials.json").write_text(json.dumps(scene.legend, indent=1) + "\n")
    (out / "synth_params.json").write_text(json.dumps({"seed": seed, "generator_version": SYNTH_VERSION,
                                                       "params": p.to_dict()}, indent=1, default=list) + "\n")

    r = _Renderer(p, scene)
    hole_ids = scene.hole_ids(p.dark_albedo_hole)
    prnu = S.prnu_map((p.height, p.width), p.prnu, _rng(seed, _RNG_PRNU)) if p.prnu > 0 else None
    lo, hi = p.exposure_min_s, p.exposure_max

    # exposure of frame 0: the AE has settled on the opening view before recording starts
    if p.exposure_s is not None:
        e0 = float(p.exposure_s)
    else:
        e0 = S.converged_exposure(r.radiance([c2w[0]]), p.sensor_sensitivity, p.ae_target, lo, hi)
    exposures = [e0] * p.ae_delay_frames
    z_near = float(np.percentile(r.geometry(c2w[0])[0], 5))
    exposure_log, nsub_log = [], []

    bar = _progress(progress, p.n_frames, f"synth {p.preset} {p.width}×{p.height}")
    pool = cf.ThreadPoolExecutor(max_workers=2)
    futures = []
    t_render = 0.0
    try:
        for i, fid in enumerate(ids):
            e = exposures[i]
            t0 = time.perf_counter()
            ends = traj(np.array([times[i] - e / 2, times[i] + e / 2]))
            blur = blur_extent_px(ends[0], ends[1], p.fx, z_near)
            n = n_subframes(p, blur)
            if n % 2:  # the middle sub-frame is the GT pose: its geometry is the frame's depth and labels
                poses = traj(subframe_times(times[i], e, n)) if n > 1 else c2w[i:i + 1]
                rad = r.radiance(poses, geom_index=n // 2)
                z, mat = r.depth.copy(), r.mat.copy()
            else:
                z, mat = r.geometry(c2w[i])
                rad = r.radiance(traj(subframe_times(times[i], e, n)))
            z_near = float(np.percentile(z, 5))  # for the next frame's blur estimate
            t_render += time.perf_counter() - t0
            signal = S.exposure_signal(rad, e, p.sensor_sensitivity)
            # sensor and depth models run in the writer threads (per-frame RNG streams keep them deterministic)
            futures.append(pool.submit(_capture_and_write, out, fid, i, seed, z, mat, signal, p, e, prnu, hole_ids,
                                       write_dng))
            exposure_log.append(e)
            nsub_log.append(n)
            if p.auto_exposure:
                exposures.append(S.auto_exposure_step(exposures[-1], S.metered_luminance(signal), p.ae_target,
                                                      p.ae_speed, lo, hi))
            else:
                exposures.append(exposures[-1])
            if len(futures) > 8:  # bound memory; surface write errors early
                futures.pop(0).result()
            if bar is not None:
                bar.advance(0)
        for f in futures:
            f.result()
    finally:
        pool.shutdown(wait=True)
        if bar is not None:
            bar.stop()
    (out / "exposure.txt").write_text("".join(f"{i} {e:.9g}\n" for i, e in enumerate(exposure_log)))
    return {"seconds": time.perf_counter() - t_start, "render_seconds": t_render,
            "mean_subframes": float(np.mean(nsub_log)), "exposure_min_s": float(min(exposure_log)),
            "exposure_max_s": float(max(exposure_log))}


def _capture_and_write(out: Path, fid: str, i: int, seed: int, z, mat, signal, p: SynthParams, exposure_s: float,
                       prnu, hole_ids, write_dng) -> None:
    bayer = sensor_capture(signal, p, prnu, _rng(seed, _RNG_NOISE, i))
    depth = depth_sensor(z, mat, p, hole_ids, _rng(seed, _RNG_DEPTH, i))
    _write_frame(out, fid, bayer, depth, mat, signal, p, exposure_s, write_dng)


def _write_frame(out: Path, fid: str, bayer, depth, mat, signal, p: SynthParams, exposure_s: float, write_dng):
    write_dng(out / "raw" / f"{fid}.dng", bayer, black_level=p.black, white_level=p.white_level,
              exposure_time=float(exposure_s), iso=int(p.iso))
    if not cv2.imwrite(str(out / "depth" / f"{fid}.png"), depth):
        raise OSError(f"{out / 'depth' / (fid + '.png')}: cv2.imwrite failed")
    cv2.imwrite(str(out / "labels" / f"{fid}.png"), np.clip(mat, 0, 255).astype(np.uint8))
    np.save(out / "radiance" / f"{fid}.npy", np.minimum(signal, 60000.0).astype(np.float16))


def _install(tmp: Path, out_dir: Path) -> None:
    """Move the finished temp folder into place atomically (an existing folder is replaced)."""
    if out_dir.exists():
        old = out_dir.parent / f".{out_dir.name}.old-{uuid.uuid4().hex[:8]}"
        os.replace(out_dir, old)
        os.replace(tmp, out_dir)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out_dir)


def generate_scene(preset: "str | SynthParams", out_dir, *, frames: int | None = None, width: int | None = None,
                   height: int | None = None, seed: int = 0, extract: bool = True, progress: bool = True,
                   workers: int | None = None, ldr_extraction: str = "paper_isp", **overrides) -> Path:
    """Generate a synthetic scene at ``out_dir`` (the scene folder itself) and return its path.

    ``preset``: a name in ``PRESETS`` or a ``SynthParams``; ``frames``/``width``/``height`` and any
    ``SynthParams`` field (``**overrides``) override it. Built in a temp folder beside ``out_dir`` (extracted
    there too when ``extract``, with ``ldr_extraction``) and renamed into place at the end, so ``out_dir`` is
    either absent or complete. Deterministic for a seed. Raises ``KeyError`` for an unknown preset, ``ValueError`` for a bad field.
    """
    p = resolve_params(preset, frames=frames, width=width, height=height, **overrides)
    out_dir = Path(out_dir).absolute()
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_dir.parent / f".{out_dir.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        stats = write_scene_files(p, tmp, seed, progress=progress)
        if extract:
            from rawslam_exp.data.raw import extract_scene
            import multiprocessing
            if multiprocessing.current_process().daemon:
                workers = 1  # a daemonic worker (e.g. a multiprocessing.Pool job) may not start processes
            t0 = time.perf_counter()
            report = extract_scene(tmp, workers=workers, progress=progress, ldr_extraction=ldr_extraction,
                                   label=out_dir.name)  # not the tmp name
            if not report.ok:
                problems = (report.errors + report.problems)[:5]
                raise RuntimeError(f"{out_dir}: extraction of the generated scene failed: " + "; ".join(problems))
            stats["extract_seconds"] = time.perf_counter() - t0
        (tmp / "synth_stats.json").write_text(json.dumps(stats, indent=1) + "\n")
        _install(tmp, out_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return out_dir


def scene_name(p: SynthParams, seed: int, ldr_extraction: str = "paper_isp") -> str:
    """Cache folder name: preset, size, frames, seed and a digest of every field + the generator version; a
    non-default LDR extraction gets its own folder (``…_ldr-same_scaling``), so both can be read at once."""
    base = f"{p.preset}_{p.width}x{p.height}_n{p.n_frames}_seed{seed}_{p.digest()[:8]}"
    return base if ldr_extraction == "paper_isp" else f"{base}_ldr-{ldr_extraction}"


def ensure_scene(preset: "str | SynthParams", root, *, frames: int | None = None, width: int | None = None,
                 height: int | None = None, seed: int = 0, progress: bool = True, ldr_extraction: str = "paper_isp",
                 **overrides) -> Path:
    """``<root>/<scene_name>``, generated on first use under ``filelock.FileLock(<dir>.lock)``: a second process
    waits for the first and reuses its scene. Stale temp folders of that scene (a crashed run) are removed.

    A complete folder whose ``extraction.json`` is missing or names another extraction (written before the
    record existed) is re-extracted in place under the same lock; nothing else of it is rendered again."""
    from filelock import FileLock

    from rawslam_exp.data.raw import check_ldr_extraction, extract_scene, extraction_matches

    ldr_extraction = check_ldr_extraction(ldr_extraction)
    p = resolve_params(preset, frames=frames, width=width, height=height, **overrides)
    root = Path(root).absolute()
    root.mkdir(parents=True, exist_ok=True)
    path = root / scene_name(p, seed, ldr_extraction)
    if _complete(path) and extraction_matches(path, ldr_extraction):
        return path
    with FileLock(str(path) + ".lock"):
        if _complete(path):
            if not extraction_matches(path, ldr_extraction):
                import multiprocessing

                workers = 1 if multiprocessing.current_process().daemon else None
                report = extract_scene(path, workers=workers, progress=progress, ldr_extraction=ldr_extraction)
                if not report.ok:
                    raise RuntimeError(f"{path}: re-extraction with ldr_extraction={ldr_extraction} failed: "
                                       + "; ".join((report.errors + report.problems)[:5]))
            return path
        for stale in root.glob(f".{path.name}.tmp-*"):
            shutil.rmtree(stale, ignore_errors=True)
        generate_scene(p, path, seed=seed, extract=True, progress=progress, ldr_extraction=ldr_extraction)
    return path


def _complete(path: Path) -> bool:
    return (path / "synth_stats.json").is_file() and (path / "my_dataset.yaml").is_file()


def scene_digest(scene_dir) -> str:
    """Cheap content digest: sha256 of my_dataset.yaml, groundtruth.txt, exposure.txt, synth_params.json and
    extraction.json."""
    h = hashlib.sha256()
    for name in ("my_dataset.yaml", "groundtruth.txt", "exposure.txt", "synth_params.json", "extraction.json"):
        f = Path(scene_dir) / name
        if f.is_file():
            h.update(name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]
