# @package _global_
# Synthetic calibration (issue 9): on each hard preset, each realism knob of the generator switched off one at
# a time from the preset's defaults ({} = all on), for the four methods that separate LDR from HDR. A knob set
# names its own scene folder, so every variant is generated once and shared by the methods and seeds.
# 3 presets x 8 knob sets x 4 methods = 96 jobs x 3 seeds. Add debug=smoke for a quick pass.
sweep_name: stressors
hydra:
  sweeper:
    params:
      scene: synthetic/sunlit_window,synthetic/dark_candles,synthetic/high_contrast
      method: baseline_ldr,vanilla_hdr,ours_ldr,ours_hdr
      ++scene.synth: "{},{sensor_noise:false},{adc_bits:16},{auto_exposure:false},{motion_blur_subframes:1},{depth_noise:false,depth_holes:false,flying_pixels:false},{lights_in_view:false},{textureless_walls:false}"
