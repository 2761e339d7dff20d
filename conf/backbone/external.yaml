# An outside SLAM system run as a subprocess (backbones/external.py), recorded like any backbone under
# `name`. Offline: frames are collected, the command runs once after the last frame over the whole scene
# folder, and its TUM trajectory (and renders, if written) are read back from out_dir. Its wall time is the
# run's time. The HDR-module switches are recorded but only act if the command passes them on
# (e.g. {bitdepth}, {stream}).
defaults:
  - external_schema

name: external
# Placeholders: {python} {script} {checkout} {scene_dir} {stream} {stream_dir} {out_dir} {bitdepth} {seed}
# {width} {height} {n_frames} {dataset} {scene} and every key of `vars`. Split like a shell line, no shell.
command: "{python} {script} --scene {scene_dir} --stream {stream} --out {out_dir}"
script: null
checkout: null              # working directory of the command, when set
requires_checkout: false
python: null                # null: this interpreter
vars: {}                    # extra placeholders: +backbone.vars.NAME=value (new keys need the +)
env: {}                     # extra environment of the subprocess: +backbone.env.NAME=value
scene_dir: null             # null: the folder of cfg.scene (as the loader resolves it)
stream: null                # null: rgb for TUM, hdr for 16-bit, ldr for 8-bit
out_dir: null               # null: a temporary folder, removed after a success (kept after a failure)
keep_out_dir: false
timeout_s: 3600.0           # killed (its whole process group) and recorded as failed after this
trajectory: traj_est.txt    # in out_dir, TUM format, camera-to-world, seconds on the scene's clock
keyframes: keyframes.txt    # optional, one timestamp per line; absent: no keyframes
render_color: renders/{frame_id}.png        # optional 8/16-bit PNG, normalised by its dtype's maximum
render_depth: renders/{frame_id}_depth.png  # uint16 PNG / render_depth_scale metres (renders count with both)
render_depth_scale: null    # depth PNG units per metre; null: the scene's own (TUM 5000, RawSLAM my_dataset.yaml)
match_tolerance_s: 0.02     # nearest pose within this of each frame (TUM tools' tolerance)
anchor_first: true          # move the trajectory rigidly so the first frame sits at its GT pose (as in-repo backbones)
