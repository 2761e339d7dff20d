"""The backbone interface and the registry of SLAM backbones by name.

A backbone is configured from the composed config, fed frames one at a time (``process``) and asked once for
its :class:`BackboneResult`. It uses the engine and the HDR module; it never imports evaluation or records
(data flow ``data → engine/hdr → backbones → eval → records``).

Register a new one by adding ``name: "module:Class"`` to :data:`REGISTRY` (imported lazily, so a backbone with
heavy or missing dependencies costs nothing until selected).
"""
from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np
import torch

from rawslam_exp.data.frame import Frame

#: backbone name → "module:Class". The recorded ``backbone`` param is the name, not the class.
REGISTRY: dict[str, str] = {
    "monogs": "backbones.monogs:MonoGSBackbone",
    "static": "backbones.static:StaticBackbone",
    "orbslam2": "backbones.orbslam2:OrbSlam2Backbone",
    "external": "backbones.external:ExternalBackbone",
    "droid_w": "backbones.external:ExternalBackbone",  # the external adapter, recorded as droid_w
    "splatam": "backbones.splatam:SplaTAMBackbone",
    "gaussian_slam": "backbones.gaussian_slam:GaussianSLAMBackbone",
}


class BackboneStopped(RuntimeError):
    """Raised by ``process`` when the run must end early (non-finite state, exploding map …)."""


@dataclass
class SceneInfo:
    """What a backbone may know about the stream before the first frame (never GT beyond frame 0)."""

    width: int
    height: int
    K: torch.Tensor
    bitdepth: int
    n_frames: int
    dataset: str
    name: str


@dataclass
class BackboneResult:
    """Everything evaluation needs from a finished (or stopped) run."""

    est_c2w: np.ndarray  # (N, 4, 4) estimated camera-to-world of every processed frame
    frame_indices: list[int]  # stream index of each row of est_c2w
    keyframes: list[int]  # stream indices of keyframes
    renders: dict[int, dict[str, np.ndarray]]  # index → {"color": (3,H,W) linear float32, "depth": (H,W)}
    n_gaussians: int
    tracking_s: float
    mapping_s: float
    frame_log: list[dict[str, Any]]
    early_stop_reason: str | None = None
    finite: bool = True
    renders_map: bool = True  # False for backbones without a renderable map: rendering metrics are absent
    extra: dict[str, Any] = field(default_factory=dict)
    #: run-level metrics the backbone computes itself, logged as they are (``mean_pixel_weight``, ``kept_fraction``)
    metrics: dict[str, float] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.frame_indices)


class Backbone(ABC):
    """Lifecycle: ``__init__(cfg, scene_info, seed)`` → ``process(frame)`` per frame → ``result(indices)``."""

    name: str = ""
    #: whether ``result`` can render the map (False for sparse systems: rendering metrics are absent)
    renders_map: bool = True

    def __init__(self, cfg, scene_info: SceneInfo, seed: int):
        self.cfg = cfg
        self.scene_info = scene_info
        self.seed = seed

    @abstractmethod
    def process(self, frame: Frame) -> dict[str, Any]:
        """Track (and map) one frame; returns its per-frame log row."""

    @abstractmethod
    def result(self, render_indices: Iterable[int] = ()) -> BackboneResult:
        """Trajectory, keyframes, renders of the requested frames at their estimated poses, timings."""

    def poison_map(self) -> None:
        """Fault injection (``fault=nan_map``): put a NaN into the map state. Backbones with a map override."""
        raise NotImplementedError(f"backbone {self.name!r} has no map to poison")


def backbone_names() -> list[str]:
    return sorted(REGISTRY)


def make_backbone(name: str, cfg, scene_info: SceneInfo, seed: int) -> Backbone:
    """Instantiate a registered backbone; an unknown name names the key and the choices."""
    if name not in REGISTRY:
        raise ValueError(f"backbone.name: unknown backbone {name!r}; expected one of {backbone_names()}")
    module_name, class_name = REGISTRY[name].split(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    return cls(cfg, scene_info, seed)
