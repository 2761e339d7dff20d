"""Synthetic HDR RawSLAM scenes: a procedural room ray-cast in numba, a handheld trajectory, a RAW sensor model
writing real DNGs, a depth-camera model, then the same RAW → HDR/LDR extraction as real captures.

Public interface::

    PRESETS: dict[str, SynthParams]          # "standard", "sunlit_window", "dark_candles", "high_contrast"
    generate_scene(preset, out_dir, *, frames=None, width=None, height=None, seed=0, extract=True,
                   progress=True, **overrides) -> Path          # out_dir is the scene folder itself
    ensure_scene(preset, root, *, frames=None, width=None, height=None, seed=0, **overrides) -> Path
    scene_digest(scene_dir) -> str
    dark_decile_stats(scene_dir) -> dict     # the hard-preset property, measured on hdr/ and ldr/

Modules: ``params`` (every knob, presets), ``layout`` (room, objects, lights), ``render`` (numba ray casting and
shading), ``trajectory`` (handheld walk, IMU), ``sensor`` (noise, ADC, AE, depth camera), ``generate`` (the
scene folder; its docstring lists every file and the radiance scale), ``stats`` (dark-decile measurement).

What is simulated, each a ``SynthParams`` field (issue 9 switches them off one at a time):

- content: a 6 × 5 × 2.8 m room with large uniform walls (``textureless_walls``), a planked floor, a table
  with textured boxes, a glossy checkered ball, a glass-like box and a black box (``glass_objects``,
  ``dark_objects``), crates, a shelf, a cabinet, posters (``posters``), glossy materials (``specular``),
  a window in the +x wall, ceiling panels, bulbs or candles; emitters are visible (``lights_in_view``);
- light: hemispherical indirect term (``ambient``), Lambert-exact unshadowed area lights (window sky,
  ceiling panels), point lights with hard shadows (bulbs, candles), the sun through the window aperture with
  hard shadows; all deterministic (no Monte-Carlo noise);
- camera: pinhole, 60° hfov, 480 × 270, 30 fps, elliptic walk at ~1.1 cm and ~0.4° per frame (3.3 m over 300
  frames) looking at the table;
- sensor: 5000 e⁻ full well, 1 e⁻ read noise, Poisson shot noise, 1 % PRNU (``sensor_noise``, ``prnu``),
  12-bit ADC with black level 256 in a 16-bit DNG (WhiteLevel = black + 4095; ``adc_bits``, ``black_level``),
  clipping at the white level; AE metering the clipped mean luminance, 25 % of the log error per frame with one
  frame of delay, exposure ≤ 0.9 / fps (``auto_exposure``, ``ae_*``); motion blur from up to 6 sub-frames over
  the exposure, adaptively ≥ 1 px of image motion apart (``motion_blur_subframes``, ``motion_blur_adaptive``);
- depth: σ = 0.006·z² (1.2 % at 2 m; ``depth_noise``), holes on windows, emitters, glass-like and very dark
  surfaces and out of range (``depth_holes``), flying pixels at depth edges (``flying_pixels``), 1 mm steps.

Presets (defaults in ``params.PRESETS``; why each default is what it is: comments there). Measured with
``dark_decile_stats`` on the full default scenes (480 × 270, 300 frames, seed 0; green channel):

=============== ============ ================ =============== =============== ==================
preset          fill light   textured span    dark-decile LDR HDR values      texture / noise
=============== ============ ================ =============== =============== ==================
standard        1.5 + panels 8.6·10¹          44 codes        1774            2.95
sunlit_window   0.006        7.8·10⁵          12 codes        69 (5.8×)       1.21
dark_candles    0.05         1.9·10⁴          13 codes        81 (6.2×)       1.07
high_contrast   0.03         2.0·10⁴          14 codes        91 (6.5×)       1.03
=============== ============ ================ =============== =============== ==================

With a 5000 e⁻ well the window is narrow: ≤ 16 LDR codes puts the decile below ~2·10⁻³ of white (≤ 10 e⁻),
where shot and read noise are comparable to the texture — the margins above are physics, not tuning slack.
"""
from .generate import ensure_scene, generate_scene, scene_digest, scene_name
from .params import PRESETS, SYNTH_VERSION, SynthParams, resolve_params
from .stats import dark_decile_stats, textured_mask

__all__ = ["PRESETS", "SYNTH_VERSION", "SynthParams", "dark_decile_stats", "ensure_scene", "generate_scene",
           "resolve_params", "scene_digest", "scene_name", "textured_mask"]
