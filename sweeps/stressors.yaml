# @package _global_
# Synthetic calibration (issue 9): on each hard preset, each realism knob of the generator switched off one at
# a time from the preset's defaults ({} = all on), for the four methods that separate LDR from HDR. A knob set
# names its own scene folder, so every variant is generated once and shared by the methods and seeds.
# The last knob set gives the hard presets standard's gentle camera motion instead of their fast handheld walk
# (params.FAST_HANDHELD), to show how much of their difficulty is motion.
# 3 presets x 9 knob sets x 4 methods = 108 jobs x 3 seeds. Add debug=smoke for a quick pass.
sweep_name: stressors
hydra:
  sweeper:
    params:
      scene: synthetic/sunlit_window,synthetic/dark_candles,synthetic/high_contrast
      method: baseline_ldr,vanilla_hdr,ours_ldr,ours_hdr
      ++scene.synth: "{},{sensor_noise:false},{adc_bits:16},{auto_exposure:false},{motion_blur_subframes:1},{depth_noise:false,depth_holes:false,flying_pixels:false},{lights_in_view:false},{textureless_walls:false},{speed_mps:0.33,jitter_rot_deg:0.35,jitter_pos_m:0.004,look_wander_m:0.45}"
