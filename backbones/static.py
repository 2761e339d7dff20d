"""``backbone=static``: zero motion, every estimated pose equals the first frame's pose.

The trivial reference every table can show: a tracker that scores no better than this has tracked nothing.
It keeps no map, so rendering metrics are absent for it.
"""
from __future__ import annotations

import time
from typing import Any, Iterable

import numpy as np

from backbones import Backbone, BackboneResult
from rawslam_exp.data.frame import Frame


class StaticBackbone(Backbone):
    name = "static"
    renders_map = False

    def __init__(self, cfg, scene_info, seed):
        super().__init__(cfg, scene_info, seed)
        self._first: np.ndarray | None = None
        self._indices: list[int] = []
        self._log: list[dict[str, Any]] = []
        self._tracking_s = 0.0

    def process(self, frame: Frame) -> dict[str, Any]:
        t0 = time.perf_counter()
        if self._first is None:
            self._first = frame.pose_c2w.detach().cpu().numpy().astype(np.float64)  # anchored like MonoGS
        self._indices.append(frame.index)
        dt = time.perf_counter() - t0
        self._tracking_s += dt
        row = {"frame": frame.index, "iters": 0, "keyframe": int(frame.index == self._indices[0]),
               "n_gaussians": 0, "ms": dt * 1e3}
        self._log.append(row)
        return row

    def result(self, render_indices: Iterable[int] = ()) -> BackboneResult:
        n = len(self._indices)
        est = np.repeat(self._first[None], n, axis=0) if n else np.zeros((0, 4, 4))
        return BackboneResult(est_c2w=est, frame_indices=list(self._indices), keyframes=self._indices[:1],
                              renders={}, n_gaussians=0, tracking_s=self._tracking_s, mapping_s=0.0,
                              frame_log=self._log, renders_map=False)
