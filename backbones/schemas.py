"""Config schemas of the in-repo backbones (registered with Hydra so a misspelt backbone key fails at
compose time). Kept free of torch so composing a config stays cheap."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class MonoGSTracking:
    iters: int = 100
    lr_rot: float = 0.003
    lr_trans: float = 0.001
    lr_exposure: float = 0.01
    converged_threshold: float = 1e-4
    alpha: float = 0.9
    use_gt_poses: bool = False


@dataclass
class MonoGSMapping:
    schedule: str = "interleaved"  # per_keyframe | interleaved (checked by the backbone)
    iters: int = 150
    keyframe_iters: int = 10
    interleaved_iters: int = 3
    init_iters: int = 300
    random_keyframes: int = 2
    pose_window: int = 3
    pose_lr_scale: float = 0.5
    isotropy_weight: float = 10.0
    alpha: float = 0.9
    prune_every: int = 150
    prune_offset: int = 50
    prune_opacity: float = 0.7
    prune_extent: float = 0.1


@dataclass
class MonoGSKeyframes:
    window: int = 8
    overlap: float = 0.9
    translation: float = 0.08
    min_translation: float = 0.05
    cutoff: float = 0.3
    interval: int = 5


@dataclass
class MonoGSMap:
    downsample_init: int = 2
    downsample: int = 8
    init_opacity: float = 0.5
    max_gaussians: int = 60000


@dataclass
class MonoGSConfig:
    name: str = "monogs"
    tracking: MonoGSTracking = field(default_factory=MonoGSTracking)
    mapping: MonoGSMapping = field(default_factory=MonoGSMapping)
    keyframes: MonoGSKeyframes = field(default_factory=MonoGSKeyframes)
    map: MonoGSMap = field(default_factory=MonoGSMap)


@dataclass
class StaticConfig:
    name: str = "static"


@dataclass
class PlaceholderConfig:
    name: str = "placeholder"


#: schema name in the ``backbone`` group → dataclass
SCHEMAS = {"monogs_schema": MonoGSConfig, "static_schema": StaticConfig, "placeholder_schema": PlaceholderConfig}
