"""The record behind the README's 2026-12-25 A/B (issue 14): two ``ours_hdr`` (or ``vanilla_hdr``) runs of
``bench slam``'s default case in one process, in lockstep (frame by frame, ABBA order), one with the Python of
``3816cd7`` (torch's ``Adam.step``, torch's casts around the pose exponential and the pose gradient), one with
this commit's (``engine.optim.GroupedFusedAdam``, NumPy's casts). Everything else is the same code. Prints
both runs' FPS and per-phase ms, checks the trajectories bit for bit and writes the JSON beside this file.

    .venv/bin/python reports/results/bench/ab_python_glue_2026-12-25.py [FRAMES] [METHOD]

A one-off script, not a benchmark of the package: it loads the old functions from git and swaps them in.
"""
import importlib.util
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))
BASE_REV = "3816cd7"

import backbones.base as B  # noqa: E402
import backbones.monogs as M  # noqa: E402
import rawslam_exp.engine.gaussians as G  # noqa: E402
from rawslam_exp.bench.slam import _case, _prepared, abba_order  # noqa: E402
from rawslam_exp.engine import camera as CAM  # noqa: E402
from rawslam_exp.engine import optim as O  # noqa: E402
from rawslam_exp.engine.render import fast as FAST  # noqa: E402
from rawslam_exp.engine.render.profile import PhaseProfile, profiling  # noqa: E402


def _old_module(name: str, path: str):
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{BASE_REV}:{path}"], check=True, capture_output=True,
                         text=True).stdout
    file = Path(tempfile.mkdtemp()) / Path(path).name
    file.write_text(src)
    spec = importlib.util.spec_from_file_location(name, file)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def main(frames: int, method: str) -> None:
    cam_old = _old_module("camera_old", "rawslam_exp/engine/camera.py")
    base_old = _old_module("base_old", "backbones/base.py")

    def torch_adam(params, **kw):
        return torch.optim.Adam(list(params), fused=True, **kw)

    def old_backward_w2c(self, g_color, g_depth, g_alpha):
        h, w = self.height, self.width
        gw = FAST.backward_arrays(self.state, np.ascontiguousarray(g_color.reshape(3, h, w)),
                                  np.ascontiguousarray(g_depth.reshape(h, w)),
                                  np.ascontiguousarray(g_alpha.reshape(h, w)), full=False)[0]
        return torch.from_numpy(gw).to(self.dtype)

    variants = {
        "old": dict(adam=torch_adam, exp=cam_old._se3_exp_in_dtype, bw=old_backward_w2c,
                    lag=base_old.FusedTrackingStep.loss_and_grads),
        "new": dict(adam=O.adam, exp=CAM._se3_exp_in_dtype, bw=FAST.FrozenMapRenderer.backward_w2c,
                    lag=B.FusedTrackingStep.loss_and_grads),
    }

    def use(name):
        v = variants[name]
        for mod in (B, M, G):
            mod.adam = v["adam"]
        CAM._se3_exp_in_dtype = v["exp"]
        FAST.FrozenMapRenderer.backward_w2c = v["bw"]
        B.FusedTrackingStep.loss_and_grads = v["lag"]

    runs = {}
    for name in variants:
        use(name)
        runs[name] = _prepared(method, "default", scene="synthetic/standard", frames=frames)
    profs = {name: PhaseProfile() for name in runs}
    wall = dict.fromkeys(runs, 0.0)
    for i in range(len(runs["old"][1].frames)):
        for name in abba_order(list(runs), i):
            use(name)
            _, sc, backbone = runs[name]
            with profiling(profs[name]):
                t0 = time.perf_counter()
                backbone.process(sc.frames[i])
                wall[name] += time.perf_counter() - t0
    out = {name: _case(method, "synthetic/standard", "default", sc, bb, wall[name], None, profs[name])
           for name, (_, sc, bb) in runs.items()}
    same = all(np.array_equal(runs["old"][2].est_w2c[k], runs["new"][2].est_w2c[k]) for k in runs["old"][2].est_w2c)
    ratio = out["new"]["fps"] / out["old"]["fps"]
    for name, case in out.items():
        print(name, f"fps {case['fps']:.3f}", f"ATE {case['ate_rmse_cm']:.8f} cm",
              {ph: case["profile"][ph]["total"] for ph in ("tracking", "mapping")})
    print(f"trajectories bit for bit: {same}; FPS new / old {ratio:.4f}")
    stamp = time.strftime("%Y%m%dT%H%M%S")
    (Path(__file__).parent / f"ab_python_glue_2026-12-25_{method}_{stamp}.json").write_text(
        json.dumps({"base_rev": BASE_REV, "method": method, "frames": frames, "bit_for_bit": same,
                    "fps_ratio_new_over_old": ratio, "cases": out}, indent=1, default=str))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 60, sys.argv[2] if len(sys.argv) > 2 else "ours_hdr")
