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
SCHEMAS = {"monogs_schema": MonoGSConfig, "static_schema": StaticConfig,
           "splatam_schema": SplaTAMConfig, "gaussian_slam_schema": GaussianSLAMConfig}


@dataclass
class OrbSlam2Orb:
    ref_width: int = 640  # the width ORB-SLAM2's TUM settings are for; counts and patch scale from it
    n_features: int = 1000  # ORB-SLAM2 TUM ORBextractor.nFeatures at ref_width (scaled by width)
    min_features: int = 150
    min_features_retry: int = 100  # fewer keypoints → detect again with min_fast_threshold
    scale_factor: float = 1.2
    n_levels: int = 3
    min_patch_size: int = 15
    ini_fast_threshold: int = 20
    min_fast_threshold: int = 7


@dataclass
class OrbSlam2Keyframes:
    ratio: float = 0.75
    min_interval: int = 1
    max_interval: int = 30


@dataclass
class OrbSlam2LocalBA:
    window: int = 5
    iters: int = 20
    huber_px: float = 2.0


@dataclass
class OrbSlam2Config:
    name: str = "orbslam2"
    white_level: float = 1.0
    max_depth_m: float = 4.0
    depth_edge_rel: float = 0.1
    stereo_baseline_m: float = 0.08
    local_keyframes: int = 5
    search_radius_px: float = 12.0
    refine_radius_px: float = 3.0
    max_descriptor_distance: int = 64
    ratio_test: float = 0.8
    ransac_iters: int = 100
    ransac_px: float = 2.0
    min_inliers: int = 12
    max_lost_frames: int = 30
    orb: OrbSlam2Orb = field(default_factory=OrbSlam2Orb)
    keyframes: OrbSlam2Keyframes = field(default_factory=OrbSlam2Keyframes)
    local_ba: OrbSlam2LocalBA = field(default_factory=OrbSlam2LocalBA)


SCHEMAS["orbslam2_schema"] = OrbSlam2Config


from typing import Dict, Optional  # noqa: E402  (appended with the external adapter's schema)


@dataclass
class ExternalConfig:
    name: str = "external"  # the recorded system name (droid_w, …), not the adapter's
    command: str = ""  # template; placeholders in backbones/external.py
    script: Optional[str] = None  # {script}
    checkout: Optional[str] = None  # {checkout}; also the command's working directory
    requires_checkout: bool = False
    python: Optional[str] = None  # {python}; None: this interpreter
    vars: Dict[str, str] = field(default_factory=dict)  # extra placeholders
    env: Dict[str, str] = field(default_factory=dict)  # extra environment variables of the subprocess
    scene_dir: Optional[str] = None  # None: the folder of cfg.scene
    stream: Optional[str] = None  # None: rgb (TUM) | hdr (16-bit) | ldr (8-bit)
    out_dir: Optional[str] = None  # None: a temporary folder
    keep_out_dir: bool = False
    timeout_s: float = 3600.0
    trajectory: str = "traj_est.txt"
    keyframes: Optional[str] = "keyframes.txt"
    render_color: Optional[str] = "renders/{frame_id}.png"
    render_depth: Optional[str] = "renders/{frame_id}_depth.png"
    render_depth_scale: Optional[float] = None  # None: the scene's own depth scale
    match_tolerance_s: float = 0.02
    anchor_first: bool = True


SCHEMAS["external_schema"] = ExternalConfig
