# @package _global_
# Paper Table "across SLAM frameworks" (reports/across_models.yaml) and the backbone rows of the per-scene
# tables: every backbone as an LDR baseline (backbone_ldr: the switches of its <backbone>_ldr preset) and with
# the HDR GS module (hdr_module). The basic sweeper forms products, so backbone x method; a command-line group
# choice wins over a preset's default, so backbone=<b> holds for both methods. 5 x 2 x 10 scenes = 100 jobs.
# droid_w runs an outside checkout (backbone.checkout=/path/to/DROID-W); without one its runs fail with that message.
sweep_name: across_models
hydra:
  sweeper:
    params:
      backbone: monogs,splatam,gaussian_slam,orbslam2,droid_w
      method: backbone_ldr,hdr_module
      scene: rawslam/bottles,rawslam/boxes,rawslam/cabin,rawslam/candles,rawslam/christmas,rawslam/coat_rack,rawslam/coffee,rawslam/kitchen,rawslam/nerdy_robot,rawslam/small_city
