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



@dataclass
class SplaTAMTracking:
    iters: int = 200
    lr_rot: float = 0.004
    lr_trans: float = 0.002
    lr_exposure: float = 0.01
    exposure: bool = False
    const_velocity: bool = True
    sil_thres: float = 0.99
    alpha: float = 0.6
    monogs_masks: bool = False


@dataclass
class SplaTAMMapping:
    iters: int = 30
    alpha: float = 0.3333333333333333
    isotropy_weight: float = 0.0
    sil_thres: float = 0.5
    depth_error_factor: float = 50.0
    prune: bool = True
    prune_every: int = 20
    prune_stop_after: int = 20
    prune_opacity: float = 0.005
    prune_big: float = 0.1
    scene_radius_depth_ratio: float = 2.0
    lr_means: float = 0.0001
    lr_log_scales: float = 0.001
    lr_quats: float = 0.001
    lr_opacity: float = 0.05


@dataclass
class SplaTAMKeyframes:
    every: int = 5
    window: int = 20
    pixels: int = 1600
    edge_frac: float = 0.03125


@dataclass
class SplaTAMMap:
    downsample: int = 1
    init_opacity: float = 0.5
    max_gaussians: int = 200000


@dataclass
class SplaTAMConfig:
    name: str = "splatam"
    tracking: SplaTAMTracking = field(default_factory=SplaTAMTracking)
    mapping: SplaTAMMapping = field(default_factory=SplaTAMMapping)
    keyframes: SplaTAMKeyframes = field(default_factory=SplaTAMKeyframes)
    map: SplaTAMMap = field(default_factory=SplaTAMMap)


@dataclass
class GaussianSLAMTracking:
    iters: int = 200
    lr_rot: float = 0.004
    lr_trans: float = 0.01
    lr_exposure: float = 0.01
    exposure: bool = False
    const_velocity: bool = True
    alpha: float = 0.8181818181818182
    alpha_power: float = 3.0
    init_err_ratio: float = 5.0
    monogs_masks: bool = False


@dataclass
class GaussianSLAMMapping:
    every: int = 1
    iters: int = 100
    new_submap_iters: int = 100
    current_view_share: float = 0.4
    alpha: float = 0.5
    isotropy_weight: float = 0.5
    alpha_thre: float = 0.6
    depth_error_factor: float = 40.0
    prune_opacity: float = 0.5
    new_frame_sample_frac: float = 0.0977
    new_submap_uniform_frac: float = 0.3255
    new_submap_gradient_frac: float = 0.1628
    depth_push: float = 1.005
    lr_means: float = 0.0001
    lr_log_scales: float = 0.005
    lr_quats: float = 0.001
    lr_opacity: float = 0.05


@dataclass
class GaussianSLAMSubmaps:
    rot_deg: float = 50.0
    trans_m: float = 0.5


@dataclass
class GaussianSLAMMap:
    init_opacity: float = 0.5
    max_gaussians: int = 200000


@dataclass
class GaussianSLAMConfig:
    name: str = "gaussian_slam"
    tracking: GaussianSLAMTracking = field(default_factory=GaussianSLAMTracking)
    mapping: GaussianSLAMMapping = field(default_factory=GaussianSLAMMapping)
    submaps: GaussianSLAMSubmaps = field(default_factory=GaussianSLAMSubmaps)
    map: GaussianSLAMMap = field(default_factory=GaussianSLAMMap)

#: schema name in the ``backbone`` group → dataclass
SCHEMAS = {"monogs_schema": MonoGSConfig, "static_schema": StaticConfig, "placeholder_schema": PlaceholderConfig,
           "splatam_schema": SplaTAMConfig, "gaussian_slam_schema": GaussianSLAMConfig}
