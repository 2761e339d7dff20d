"""Sensor, exposure and depth-camera models: each physical model one small function.

Signal chain of a frame (``generate.py``): linear radiance (scene units, averaged over the motion-blur
sub-frames) → ``exposure_signal`` (full-well units) → ``bayer_mosaic`` → ``prnu`` gain → ``poisson_gaussian_noise``
(electrons, saturating at the full well) → ``adc_quantize`` (12-bit codes + black level, clipped at the
white level) → DNG. The AE meters the noise-free clipped signal of frame i and moves the exposure of frame
i + delay part of the way to its target (``auto_exposure_step``).
"""
from __future__ import annotations

import numpy as np

#: Rec. 709 / sRGB luminance weights (linear sRGB primaries).
LUMA = np.array([0.2126, 0.7152, 0.0722])


def exposure_signal(radiance: np.ndarray, exposure_s: float, sensitivity: float) -> np.ndarray:
    """Noise-free sensor signal in full-well units: ``radiance · exposure · sensitivity`` (1.0 = white level)."""
    return radiance * np.float32(exposure_s * sensitivity)


def bayer_mosaic(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) → (H, W) RGGB mosaic: R at (0, 0), G at (0, 1) and (1, 0), B at (1, 1)."""
    out = np.empty(rgb.shape[:2], dtype=rgb.dtype)
    out[0::2, 0::2] = rgb[0::2, 0::2, 0]
    out[0::2, 1::2] = rgb[0::2, 1::2, 1]
    out[1::2, 0::2] = rgb[1::2, 0::2, 1]
    out[1::2, 1::2] = rgb[1::2, 1::2, 2]
    return out


def prnu_map(shape: tuple[int, int], sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Fixed per-pixel gain ``1 + N(0, σ²)`` (pixel-response non-uniformity), one draw per sensor."""
    return (1.0 + sigma * rng.standard_normal(shape)).astype(np.float32)


def poisson_gaussian_noise(electrons_mean: np.ndarray, read_noise_e: float, full_well_e: float,
                           rng: np.random.Generator) -> np.ndarray:
    """Photo-electrons: Poisson shot noise on the mean, saturation at the full well, plus Gaussian read noise."""
    lam = np.clip(electrons_mean, 0.0, 4.0 * full_well_e)  # beyond saturation the draw does not matter
    e = rng.poisson(lam).astype(np.float32)
    e = np.minimum(e, np.float32(full_well_e))
    return e + np.float32(read_noise_e) * rng.standard_normal(e.shape, dtype=np.float32)


def adc_quantize(electrons: np.ndarray, full_well_e: float, adc_max: int, black: int) -> np.ndarray:
    """Electrons → uint16 ADC codes: gain maps the full well to ``adc_max`` codes above ``black``; rounded,
    clipped to [0, black + adc_max] (the DNG WhiteLevel), so noise below black survives down to code 0."""
    codes = np.rint(electrons * np.float32(adc_max / full_well_e)) + black
    return np.clip(codes, 0, black + adc_max).astype(np.uint16)


def metered_luminance(signal: np.ndarray) -> float:
    """What the AE meters: mean linear luminance of the clipped (full-well-unit) signal."""
    return float((np.clip(signal, 0.0, 1.0) @ LUMA).mean())


_metered = metered_luminance


def auto_exposure_step(exposure_s: float, metered: float, target: float, speed: float, lo: float,
                       hi: float) -> float:
    """One AE update with lag: move log-exposure by ``speed`` × the log error to the target, clamp to [lo, hi]."""
    metered = max(metered, 1e-9)
    new = exposure_s * (target / metered) ** speed
    return float(min(max(new, lo), hi))


def converged_exposure(radiance: np.ndarray, sensitivity: float, target: float, lo: float, hi: float) -> float:
    """The exposure at which the AE is at rest on this radiance (bisection on log-exposure): the camera has
    settled before recording starts."""
    a, b = np.log(lo), np.log(hi)
    if _metered(exposure_signal(radiance, hi, sensitivity)) <= target:
        return hi
    if _metered(exposure_signal(radiance, lo, sensitivity)) >= target:
        return lo
    for _ in range(40):
        m = 0.5 * (a + b)
        if _metered(exposure_signal(radiance, float(np.exp(m)), sensitivity)) > target:
            b = m
        else:
            a = m
    return float(np.exp(0.5 * (a + b)))


# ----------------------------------------------------------------------------------------------------------
# depth camera

def depth_noise_sigma(z: np.ndarray, k: float) -> np.ndarray:
    """Axial noise of a structured-light / stereo depth camera: σ(z) = k · z² (m)."""
    return k * z * z


def flying_pixels(depth: np.ndarray, threshold_m: float, prob: float, rng: np.random.Generator) -> np.ndarray:
    """Mixed depth at discontinuities: where the 3×3 depth range exceeds ``threshold_m``, a pixel takes (with
    probability ``prob``) a value uniformly between the local foreground and background."""
    pad = np.pad(depth, 1, mode="edge")
    h, w = depth.shape
    stack = np.stack([pad[i:i + h, j:j + w] for i in range(3) for j in range(3)])
    zmin, zmax = stack.min(0), stack.max(0)
    edge = (zmax - zmin) > threshold_m
    pick = edge & (rng.uniform(size=depth.shape) < prob)
    out = depth.copy()
    out[pick] = (zmin + rng.uniform(size=depth.shape) * (zmax - zmin))[pick]
    return out


def depth_holes_mask(material: np.ndarray, depth: np.ndarray, hole_ids: np.ndarray, z_min: float,
                     z_max: float) -> np.ndarray:
    """True where the depth camera returns nothing: windows, emitters, glass-like and very dark surfaces
    (``hole_ids``), and out of range."""
    return np.isin(material, hole_ids) | (depth < z_min) | (depth > z_max)


def quantize_depth(depth_m: np.ndarray, quant_m: float) -> np.ndarray:
    """Metres → uint16 PNG codes (``value · quant_m`` = metres); 0 = invalid."""
    q = np.rint(np.nan_to_num(depth_m, nan=0.0) / quant_m)
    return np.clip(q, 0, 65535).astype(np.uint16)
