"""Synthetic HDR RawSLAM scenes: a procedural room ray-cast in numba, a handheld trajectory, a RAW sensor model
writing real DNGs, a depth-camera model, then the same RAW → HDR/LDR extraction as real captures.

Public interface::

    PRESETS: dict[str, SynthParams]          # "standard", "sunlit_window", "dark_candles", "high_contrast"
    generate_scene(preset, out_dir, *, frames=None, width=None, height=None, seed=0, extract=True,
                   progress=True, **overrides) -> Path
    ensure_scene(preset, root, *, frames=None, width=None, height=None, seed=0, **overrides) -> Path
    scene_digest(scene_dir) -> str
    dark_decile_stats(scene_dir) -> dict     # the hard-preset property, measured on hdr/ and ldr/
"""
from .generate import ensure_scene, generate_scene, scene_digest, scene_name
from .params import PRESETS, SYNTH_VERSION, SynthParams, resolve_params
from .stats import dark_decile_stats, textured_mask

__all__ = ["PRESETS", "SYNTH_VERSION", "SynthParams", "dark_decile_stats", "ensure_scene", "generate_scene",
           "resolve_params", "scene_digest", "scene_name", "textured_mask"]
