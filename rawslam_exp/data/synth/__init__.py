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

Presets (defaults in ``params.PRESETS``; numbers measured with ``dark_decile_stats`` at 480 × 270, seeds 0–1,
17 frames spread over the default walk): ``standard`` — panels + overcast window + strong fill, textured
radiance span ~10², 38–42 distinct LDR green codes in the dark decile; ``sunlit_window`` — sky window and sun,
fill 0.006; ``dark_candles`` — four candles on the table, fill 0.05; ``high_contrast`` — two bare bulbs on the
table, fill 0.03, AE target 0.3. In the three hard presets the textured radiance spans 1.4·10⁴–1.7·10⁶ and
the darkest decile holds 13–16 LDR green codes against 75–109 HDR values, texture/noise 1.05–1.7.
"""
from .generate import ensure_scene, generate_scene, scene_digest, scene_name
from .params import PRESETS, SYNTH_VERSION, SynthParams, resolve_params
from .stats import dark_decile_stats, textured_mask

__all__ = ["PRESETS", "SYNTH_VERSION", "SynthParams", "dark_decile_stats", "ensure_scene", "generate_scene",
           "resolve_params", "scene_digest", "scene_name", "textured_mask"]
