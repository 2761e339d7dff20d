"""Synthetic-scene parameters: every realism knob is one explicit field (issue 9 switches them off one by one).

Units. Scene radiance is in arbitrary linear units (linear sRGB primaries); what reaches the sensor is
``signal = radiance · exposure_s · sensor_sensitivity`` in *full-well units* (1.0 = a full pixel well = the
DNG WhiteLevel = hdr/65535 of 1.0 after extraction). ``radiance/<id>.npy`` stores exactly that noise-free
signal (see ``generate.py``).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field

#: Bumped whenever the generator's output for the same parameters changes (part of the cache name).
SYNTH_VERSION = 1


@dataclass
class SynthParams:
    """All knobs of the synthetic RawSLAM scene generator, with the defaults of the ``standard`` preset."""

    preset: str = "custom"

    # --- camera and sequence --------------------------------------------------------------------------
    width: int = 480  # 16:9, 3× the engine's default 160-wide grid
    height: int = 270
    hfov_deg: float = 60.0  # fx = fy = (width / 2) / tan(hfov / 2); cx, cy at the image centre
    n_frames: int = 300
    fps: float = 30.0

    # --- handheld trajectory (an elliptic walk around the room's centre, looking at the table) --------------
    path_radius_x_m: float = 1.9
    path_radius_y_m: float = 1.5
    path_height_m: float = 1.35
    speed_mps: float = 0.33  # ≈ 1.1 cm per frame at 30 fps
    speed_variation: float = 0.3  # relative, slow
    look_target_z_m: float = 0.85
    look_wander_m: float = 0.45  # how far the gaze point drifts over the content
    jitter_pos_m: float = 0.004  # hand tremor amplitude per axis
    jitter_rot_deg: float = 0.35
    path_start_deg: float | None = None  # None: drawn from the seed

    # --- content ------------------------------------------------------------------------------------------
    room_size_m: tuple[float, float, float] = (6.0, 5.0, 2.8)
    n_table_objects: int = 7
    n_floor_boxes: int = 5
    textureless_walls: bool = True  # large uniform walls and ceiling (a texture otherwise)
    specular: bool = True  # glossy view-dependent term on the glossy materials
    glass_objects: bool = True  # glass-like objects (depth holes)
    dark_objects: bool = True  # very dark objects (depth holes)
    posters: bool = True
    lights_in_view: bool = True  # False: emitters and windows invisible to camera rays (lighting unchanged)

    # --- lighting (scene radiance units) ------------------------------------------------------------------
    light_scale: float = 1.0  # multiplies every light
    ambient: float = 1.5  # irradiance of the uniform indirect term (hemispherical: brighter from above)
    ambient_rgb: tuple[float, float, float] = (1.0, 0.97, 0.92)
    ceiling_panels: int = 2
    panel_radiance: float = 12.0  # rectangular ceiling lights (unshadowed Lambert area lights)
    window_radiance: float = 6.0  # sky seen through the window (also an area light)
    window_rgb: tuple[float, float, float] = (0.85, 0.95, 1.1)
    sun_irradiance: float = 0.0  # 0: no sun; sunlight only enters through the window (hard shadows)
    sun_elevation_deg: float = 32.0
    sun_azimuth_deg: float = 15.0  # 0 = straight through the window (window in the +x wall)
    sun_rgb: tuple[float, float, float] = (1.1, 1.0, 0.85)
    n_lamps: int = 0  # bare bulbs (point lights with hard shadows, bulb visible)
    lamp_intensity: float = 8.0  # radiant intensity; irradiance = I·cos / r²
    lamp_rgb: tuple[float, float, float] = (1.1, 0.95, 0.75)
    n_candles: int = 0
    candle_intensity: float = 0.15
    candle_rgb: tuple[float, float, float] = (1.2, 0.8, 0.45)

    # --- sensor -------------------------------------------------------------------------------------------
    sensor_sensitivity: float = 100.0  # full-well fraction per (radiance unit · second)
    full_well_e: float = 5000.0
    read_noise_e: float = 1.0  # modern BSI CMOS
    prnu: float = 0.01  # pixel-response non-uniformity (relative std, fixed per sensor)
    sensor_noise: bool = True  # Poisson shot noise + Gaussian read noise + PRNU (False: quantisation only)
    adc_bits: int = 12
    black_level: int | None = None  # ADC codes; None → 2**(adc_bits - 4) (256 at 12 bits)
    iso: int = 100

    # --- exposure -----------------------------------------------------------------------------------------
    auto_exposure: bool = True  # False: fixed exposure (exposure_s, or the converged exposure of frame 0)
    ae_target: float = 0.18  # mean clipped linear luminance the AE aims for (18 % grey)
    ae_speed: float = 0.25  # fraction of the log-exposure error corrected per frame (lag)
    ae_delay_frames: int = 1  # metering of frame i drives frame i + delay
    exposure_min_s: float = 1e-4
    exposure_max_s: float | None = None  # None → 0.9 / fps
    exposure_s: float | None = None  # fixed exposure when auto_exposure is False
    motion_blur_subframes: int = 6  # sub-frames averaged over the exposure (1 = no motion blur)
    motion_blur_adaptive: bool = True  # fewer sub-frames when the image moves less than that during the exposure
    blur_step_px: float = 1.0  # adaptive: at most this image motion between consecutive sub-frames

    # --- depth --------------------------------------------------------------------------------------------
    depth_noise: bool = True
    depth_noise_k: float = 0.006  # σ = k · z² (m): 1.2 % at 2 m
    depth_holes: bool = True  # windows, emitters, glass-like and very dark surfaces, out of range
    dark_albedo_hole: float = 0.04  # surfaces darker than this return no depth
    depth_min_m: float = 0.15
    depth_max_m: float = 6.5
    flying_pixels: bool = True
    flying_threshold_m: float = 0.1  # depth jump inside a 3×3 window that makes an edge
    flying_prob: float = 0.5
    depth_quant_m: float = 0.001  # depth_scale = 1 / depth_quant_m

    # --- derived ------------------------------------------------------------------------------------------
    @property
    def fx(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fy(self) -> float:
        return self.fx

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0

    @property
    def black(self) -> int:
        return int(self.black_level if self.black_level is not None else 2 ** max(self.adc_bits - 4, 0))

    @property
    def adc_max(self) -> int:
        """ADC codes above black; capped so that the white level fits the 16-bit DNG."""
        return int(min(2 ** self.adc_bits - 1, 65535 - self.black))

    @property
    def white_level(self) -> int:
        return self.black + self.adc_max

    @property
    def exposure_max(self) -> float:
        return float(self.exposure_max_s if self.exposure_max_s is not None else 0.9 / self.fps)

    @property
    def depth_scale(self) -> float:
        return 1.0 / self.depth_quant_m

    def validate(self) -> "SynthParams":
        """Raise ``ValueError`` naming the field for values the generator cannot honour."""
        def bad(name, why):
            raise ValueError(f"SynthParams.{name}: {why}, got {getattr(self, name)!r}")
        if self.width < 22 or self.height < 22 or self.width % 2 or self.height % 2:
            bad("width" if self.width % 2 or self.width < 22 else "height",
                "width and height must be even and ≥ 22 (RGGB cells; LibRaw rejects smaller frames)")
        if self.n_frames < 1:
            bad("n_frames", "expected ≥ 1")
        if not 1 <= self.adc_bits <= 16:
            bad("adc_bits", "expected 1…16")
        if not 0 <= self.black < 65535 or self.adc_max < 1:
            bad("black_level", "expected 0 ≤ black_level < 65535 leaving room for the ADC range")
        if self.motion_blur_subframes < 1:
            bad("motion_blur_subframes", "expected ≥ 1 (1 = no motion blur)")
        if not 0 < self.ae_speed <= 1:
            bad("ae_speed", "expected 0 < ae_speed ≤ 1")
        if self.ae_delay_frames < 1:
            bad("ae_delay_frames", "expected ≥ 1")
        if self.depth_quant_m <= 0:
            bad("depth_quant_m", "expected > 0")
        if self.full_well_e <= 0 or self.sensor_sensitivity <= 0:
            bad("full_well_e" if self.full_well_e <= 0 else "sensor_sensitivity", "expected > 0")
        return self

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def digest(self) -> str:
        """sha256 over the sorted-key JSON of every field plus the generator version (12 hex digits)."""
        blob = json.dumps({"v": SYNTH_VERSION, **self.to_dict()}, sort_keys=True, default=list)
        return hashlib.sha256(blob.encode()).hexdigest()[:12]

    def replace(self, **overrides) -> "SynthParams":
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ValueError(f"SynthParams: unknown field(s) {', '.join(unknown)} "
                             f"(known: {', '.join(sorted(names))})")
        return dataclasses.replace(self, **overrides)


def _preset(name: str, **kw) -> SynthParams:
    return SynthParams(preset=name, **kw)


#: Camera motion of the hard presets (issue 9 calibration): a brisk handheld walk, ~2.7 cm and up to ~2° per
#: frame at 30 fps, with a gaze that sweeps off the table towards the walls and the window. The paper's RawSLAM
#: sequences are handheld with large inter-frame motion; with `standard`'s gentle 1.1 cm / 0.4° per frame the
#: MonoGS LDR baseline tracked every hard preset to < 0.7 cm over 100 frames even with a harsher sensor (read
#: noise 3 e⁻, 2000 e⁻ well, 10-bit ADC: 0.76 cm on dark_candles), i.e. the presets told no configuration apart.
#: Motion acts on the scene, before the sensor: the HDR and LDR streams still come from one decode.
#: Measured with it (300 frames, 160×90, seed 0): baseline_ldr 2.56 cm on sunlit_window, 0.87 on dark_candles,
#: 5.36 on high_contrast (> 5 cm); standard (gentle walk) stays < 1 cm for baseline_ldr / vanilla_hdr / ours_ldr /
#: ours_hdr (0.58 / 0.96 / 0.81 / 0.78). A stronger walk (1.0 m/s, 2° tremor) gave sunlit_window only 2.77 cm.
FAST_HANDHELD = dict(speed_mps=0.8, jitter_rot_deg=1.5, jitter_pos_m=0.01, look_wander_m=0.8)


#: The four presets (README dataset section documents why each default is what it is).
PRESETS: dict[str, SynthParams] = {
    # Even light: two ceiling panels, a moderate overcast window and a strong indirect term; nothing clips
    # much and shadows are shallow (textured radiance spans ~10²) — a sanity scene every configuration tracks.
    "standard": _preset("standard"),
    # A bright sky window with direct sun through it: sunlit patches on the floor, the table and objects
    # past the white level; the rest of the room is lit by the window only, with little indirect light
    # (ambient 0.006), so the AE (metering the clipped mean) leaves the shade deep.
    "sunlit_window": _preset(
        "sunlit_window", ambient=0.006, ceiling_panels=0, window_radiance=25.0, sun_irradiance=400.0,
        **FAST_HANDHELD),
    # A dark room lit by four candles on the table (small point lights, visible flames, inverse-square
    # fall-off, hard shadows) and a faint indirect term: the shade holds a few electrons per pixel, so shot
    # and read noise dominate the shadows.
    "dark_candles": _preset(
        "dark_candles", ambient=0.05, ceiling_panels=0, window_radiance=0.02, n_candles=4, candle_intensity=3.0,
        **FAST_HANDHELD),
    # Two bare bulbs on the table with hard shadows and little fill light (ambient 0.03); the camera
    # exposes for the scene a stop brighter than 18 % grey (ae_target 0.3), so lit faces clip while shadows
    # stay deep: hard light–shadow edges across textured objects.
    # The three hard presets also share FAST_HANDHELD camera motion (above).
    "high_contrast": _preset(
        "high_contrast", ambient=0.03, ceiling_panels=0, window_radiance=0.3, n_lamps=2, lamp_intensity=8.0,
        ae_target=0.3, **FAST_HANDHELD),
}


def resolve_params(preset: "str | SynthParams", *, frames=None, width=None, height=None,
                   **overrides) -> SynthParams:
    """A preset name or ``SynthParams`` plus size / frame / field overrides → validated ``SynthParams``.

    ``width`` alone keeps the preset's aspect ratio (height rounded to even).
    """
    if isinstance(preset, SynthParams):
        base = preset
    else:
        if preset not in PRESETS:
            raise KeyError(f"unknown synthetic preset {preset!r} (known: {', '.join(PRESETS)})")
        base = PRESETS[preset]
    kw = dict(overrides)
    if width is not None and height is None:
        height = max(22, int(round(width * base.height / base.width / 2.0)) * 2)
    if height is not None and width is None:
        width = max(22, int(round(height * base.width / base.height / 2.0)) * 2)
    if width is not None:
        kw["width"] = int(width)
    if height is not None:
        kw["height"] = int(height)
    if frames is not None:
        kw["n_frames"] = int(frames)
    return base.replace(**kw).validate() if kw else dataclasses.replace(base).validate()
