"""Measurements on a generated, extracted scene: the dark-decile property of the hard presets.

Definition (issue 2, point 5): over the textured-surface pixels of the scene's frames (pooled; the material
mask eroded by one pixel so that blurred object borders do not count), take the darkest 10 % by HDR luminance.
There the LDR stream must hold ≤ 16 distinct 8-bit codes, the HDR stream ≥ 4× as many distinct 16-bit
values, and the texture (std of the clean radiance luminance) must exceed the noise (std of HDR − clean
radiance luminance). Distinct values are counted in the green channel (full Bayer density, 72 % of the
luminance); R and B, sampled at a quarter of the sites, carry demosaicing colour fringes next to bright
edges, so their counts (reported beside, per channel and as the union) are higher. The radiance span is the ratio of the 99.9th to the 0.1th percentile of the
textured pixels' scene radiance luminance (exposure divided out), pooled over frames.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from .sensor import LUMA


def textured_mask(labels: np.ndarray, textured_ids: np.ndarray, erode: int = 1) -> np.ndarray:
    """Pixels on textured materials, eroded by ``erode`` px (object borders mix surfaces under motion blur)."""
    m = np.isin(labels, textured_ids).astype(np.uint8)
    if erode > 0:
        m = cv2.erode(m, np.ones((2 * erode + 1, 2 * erode + 1), np.uint8))
    return m.astype(bool)


def _read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"{path}: missing or unreadable")
    return img[..., ::-1]


def dark_decile_stats(scene_dir, frames: list[int] | None = None, decile: float = 10.0) -> dict:
    """Dark-decile and radiance-span statistics of an extracted synthetic scene (see the module docstring)."""
    scene = Path(scene_dir)
    legend = json.loads((scene / "materials.json").read_text())
    textured = np.array([m["id"] for m in legend if m["textured"]])
    meta = json.loads((scene / "synth_params.json").read_text())["params"]
    sens = float(meta["sensor_sensitivity"])
    exposures = {}
    for line in (scene / "exposure.txt").read_text().splitlines():
        if line.strip():
            a, b = line.split()
            exposures[int(a)] = float(b)
    ids = sorted(exposures) if frames is None else list(frames)
    hdr_px, ldr_px, clean_px, scene_lum = [], [], [], []
    for i in ids:
        fid = f"{i:06d}"
        labels = cv2.imread(str(scene / "labels" / f"{fid}.png"), cv2.IMREAD_UNCHANGED)
        mask = textured_mask(labels, textured)
        hdr = _read_rgb(scene / "hdr" / f"{fid}.png")
        ldr = _read_rgb(scene / "ldr" / f"{fid}.png")
        rad = np.load(scene / "radiance" / f"{fid}.npy").astype(np.float64)
        hdr_px.append(hdr[mask])
        ldr_px.append(ldr[mask])
        clean_px.append(rad[mask])
        scene_lum.append(rad[mask] @ LUMA / (exposures[i] * sens))
    hdr_px = np.concatenate(hdr_px)
    ldr_px = np.concatenate(ldr_px)
    clean = np.concatenate(clean_px)
    lum_scene = np.concatenate(scene_lum)
    y_hdr = (hdr_px / 65535.0) @ LUMA
    y_clean = np.clip(clean, 0.0, 1.0) @ LUMA
    thr = np.percentile(y_hdr, decile)
    sel = y_hdr <= thr
    ldr_d, hdr_d = ldr_px[sel], hdr_px[sel]
    ldr_codes = [int(np.unique(ldr_d[:, c]).size) for c in range(3)]
    hdr_codes = [int(np.unique(hdr_d[:, c]).size) for c in range(3)]
    pos = lum_scene[lum_scene > 0]
    lo, hi = np.percentile(pos, [0.1, 99.9]) if pos.size else (np.nan, np.nan)
    out = {
        "n_frames": len(ids),
        "n_textured_px": int(y_hdr.size),
        "n_decile_px": int(sel.sum()),
        "decile_hdr_lum_max": float(thr),
        "ldr_codes": ldr_codes[1],
        "ldr_codes_per_channel": ldr_codes,
        "ldr_codes_union": int(np.unique(ldr_d).size),
        "hdr_values": hdr_codes[1],
        "hdr_values_per_channel": hdr_codes,
        "hdr_values_union": int(np.unique(hdr_d).size),
        "texture_std": float(np.std(y_clean[sel])),
        "noise_std": float(np.std(y_hdr[sel] - y_clean[sel])),
        "hdr_std": float(np.std(y_hdr[sel])),
        "radiance_span": float(hi / lo) if pos.size else float("nan"),
        "radiance_span_minmax": float(pos.max() / pos.min()) if pos.size else float("nan"),
    }
    out["hdr_ldr_ratio"] = out["hdr_values"] / max(out["ldr_codes"], 1)
    out["texture_snr"] = out["texture_std"] / max(out["noise_std"], 1e-12)
    return out
