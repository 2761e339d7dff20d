"""``python -m rawslam_exp.bench slam [--json FILE]``: end-to-end SLAM throughput of ours-HDR vs vanilla-HDR.

FPS = frames / (tracking + mapping wall time), JIT excluded (the kernels are compiled or loaded from numba's
cache before the clock starts), measured for both methods in one invocation so their ratio is fair.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from rich.table import Table

from rawslam_exp.console import console

METHODS = ("ours_hdr", "vanilla_hdr")
SIZES = {"smoke": ["debug=smoke"], "default": []}


def measure(method: str, size: str, *, scene: str, frames: int | None, seed: int = 0) -> dict:
    from backbones import make_backbone
    from rawslam_exp.compose import compose
    from rawslam_exp.eval.trajectory import ate
    from rawslam_exp.runner import open_configured_scene, run_frames, scene_info, set_threads, warm_up_kernels

    overrides = [f"method={method}", f"scene={scene}", *SIZES[size]]
    if frames:
        overrides.append(f"scene.max_frames={frames}")
    cfg = compose(overrides)
    set_threads(cfg)
    sc = open_configured_scene(cfg)
    if hasattr(sc, "preload"):
        sc.preload()  # decode (or map the cache) outside the timed loop
    warm_up_kernels(cfg)
    backbone = make_backbone(str(cfg.backbone.name), cfg, scene_info(sc), seed)
    t0 = time.perf_counter()
    early = run_frames(cfg, sc, backbone, progress=True, label=f"{method}/{size}")
    wall = time.perf_counter() - t0
    res = backbone.result()
    n = res.n_frames
    err = ate(np.asarray(sc.gt_c2w)[res.frame_indices], res.est_c2w).rmse_cm if n >= 3 and res.finite else None
    return {"method": method, "scene": scene, "size": size, "width": sc.width, "height": sc.height, "n_frames": n,
            "fps": n / max(1e-9, res.tracking_s + res.mapping_s), "wall_fps": n / wall,
            "tracking_ms_per_frame": 1e3 * res.tracking_s / max(1, n),
            "mapping_ms_per_frame": 1e3 * res.mapping_s / max(1, n), "ate_rmse_cm": err,
            "n_gaussians": res.n_gaussians, "n_keyframes": len(res.keyframes), "early_stop": early}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rawslam_exp.bench slam", description=__doc__)
    ap.add_argument("--json", help="write the results as JSON here")
    ap.add_argument("--scene", default="synthetic/standard")
    ap.add_argument("--sizes", default="smoke,default", help="comma list of: smoke, default")
    ap.add_argument("--frames", type=int, default=None,
                    help="cap the default-size run at this many frames (default: the whole scene)")
    args = ap.parse_args(argv)
    cases = []
    for size in args.sizes.split(","):
        for method in METHODS:
            cases.append(measure(method, size, scene=args.scene, frames=args.frames if size == "default" else None))
    table = Table(title=f"SLAM throughput ({torch.get_num_threads()} threads)")
    for col in ("method", "size", "WxH", "frames", "fps", "track ms/f", "map ms/f", "ATE cm"):
        table.add_column(col)
    for c in cases:
        table.add_row(c["method"], c["size"], f"{c['width']}x{c['height']}", str(c["n_frames"]), f"{c['fps']:.2f}",
                      f"{c['tracking_ms_per_frame']:.0f}", f"{c['mapping_ms_per_frame']:.0f}",
                      "-" if c["ate_rmse_cm"] is None else f"{c['ate_rmse_cm']:.2f}")
    console.print(table)
    for size in args.sizes.split(","):
        by = {c["method"]: c for c in cases if c["size"] == size}
        if len(by) == 2:
            console.print(f"{size}: FPS ours_hdr / vanilla_hdr = "
                          f"{by['ours_hdr']['fps'] / by['vanilla_hdr']['fps']:.2f} (paper: 1.22 / 1.08 = 1.13)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"threads": torch.get_num_threads(), "cases": cases}, fh, indent=2)
    return 0
