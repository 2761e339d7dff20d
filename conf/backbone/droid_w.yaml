# DROID-W (an outside checkout, usually on a GPU machine) through the external adapter (backbones/external.py);
# recorded as backbone=droid_w. Configure the checkout: backbone.checkout=/path/to/DROID-W (and, if it has
# its own environment, backbone.python=/path/to/its/python). The command below assumes the checkout's
# run script takes the scene folder, stream and output folder and writes a TUM trajectory to
# {out_dir}/traj_est.txt; adapt `command` to the checkout's actual entry point (keep the output paths).
defaults:
  - external_schema

name: droid_w
command: "{python} {checkout}/run_rawslam.py --scene {scene_dir} --stream {stream} --bitdepth {bitdepth} --seed {seed} --out {out_dir}"
checkout: null
requires_checkout: true     # unset or missing → the run fails saying how to set backbone.checkout
python: null
timeout_s: 7200.0
trajectory: traj_est.txt
keyframes: keyframes.txt
render_color: renders/{frame_id}.png
render_depth: renders/{frame_id}_depth.png
render_depth_scale: null    # depth PNG units per metre; null: the scene's own (TUM 5000, RawSLAM my_dataset.yaml)
match_tolerance_s: 0.02
anchor_first: true
