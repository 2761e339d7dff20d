"""Typed config schemas, registered in Hydra's ConfigStore.

The YAML files under ``conf/`` fill these schemas, so a misspelt key or an invalid value (an unknown loss, a
bit depth of 12, a rasterizer that does not exist) fails at compose time with OmegaConf's message naming the
full key and the allowed values. Enums hold the closed vocabularies; records store their ``.value`` strings.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Dict, List, Optional

from hydra.core.config_store import ConfigStore


class LossName(str, Enum):
    l1 = "l1"
    reinhard = "reinhard"


class ParamName(str, Enum):
    linear = "linear"
    log = "log"
    mlp = "mlp"


class NormalizeName(str, Enum):
    all_pixels = "all_pixels"
    kept_pixels = "kept_pixels"


class WeightingName(str, Enum):
    none = "none"
    scharr = "scharr"


class Dataset(str, Enum):
    rawslam = "rawslam"
    tum = "tum"
    synthetic = "synthetic"


class LdrExtraction(str, Enum):
    paper_isp = "paper_isp"
    same_scaling = "same_scaling"


class Rasterizer(str, Enum):
    fast = "fast"
    reference = "reference"


class PhotometricBackward(str, Enum):
    """``engine.photometric_backward``: how the cached photometric term is differentiated (``hdr.fused``)."""
    kernel = "kernel"
    analytic = "analytic"
    autograd = "autograd"


class Device(str, Enum):
    cpu = "cpu"
    cuda = "cuda"


class DType(str, Enum):
    float32 = "float32"
    float64 = "float64"


class Fault(str, Enum):
    """Faults injected on demand inside a seed process (evaluation and scale-out tests)."""

    none = "none"
    backbone_exception = "backbone_exception"
    nan_map = "nan_map"
    kill = "kill"
    server_down = "server_down"


@dataclass
class LossConfig:
    name: LossName = LossName.l1
    # true: clamp exp(a)·I + b to [0, 1] before the L1 / Reinhard residual (the old behaviour); MonoGS does not
    # (the SSIM term's tonemap clips either way)
    clamp_render: bool = False
    # masked sums divided by all pixels (MonoGS) or by the kept pixels (the old behaviour); photometric and depth
    normalize: NormalizeName = NormalizeName.all_pixels


@dataclass
class MlpConfig:
    latent_dim: int = 8
    hidden: int = 32
    lr: float = 0.001
    # false: the paper's colour MLP, c = exp(mlp(f)); true: the old residual form c = exp(f[:3] + mlp(f))
    residual: bool = False


@dataclass
class ParamConfig:
    name: ParamName = ParamName.log
    # Adam rate of the per-Gaussian colour features (every param, every Gaussian-map backbone): MonoGS's
    # feature_lr, the same for linear and log (DESIGN.md)
    feature_lr: float = 0.0025
    mlp: MlpConfig = field(default_factory=MlpConfig)


@dataclass
class WeightingConfig:
    name: WeightingName = WeightingName.none
    floor: float = 0.1  # paper: delta_floor, w in [0.1, 1.1]
    eps: float = 1e-6
    rgb_boundary_threshold: float = 0.01  # MonoGS: channel sum must exceed this (kept under both weightings)
    edge_threshold: float = 1.1  # MonoGS (TUM config): binary Scharr edge mask, grad > 1.1 × median grad (weighting=none only)


@dataclass
class BitdepthConfig:
    bits: int = 16
    # Recorded so a table can show it; the engine derives the threshold from ``bits`` (1/255 or 1/65535)
    # and refuses a mismatch.
    alpha_threshold: float = 1.0 / 65535.0
    # true: on the 16-bit stream, MonoGS's RGB boundary threshold and edge-mask eps (8-bit-gamma values) are
    # converted to the same radiance (rawslam_exp.hdr.bitdepth.radiance_matched_threshold); false: 0.01 as MonoGS
    radiance_matched_masks: bool = False


@dataclass
class SceneConfig:
    dataset: Dataset = Dataset.synthetic
    name: str = "standard"
    root: str = "data/synthetic"
    folder: Optional[str] = None  # sub-folder of root; default: name
    camera: Optional[str] = None  # TUM camera fr1|fr2|fr3
    preset: Optional[str] = None  # synthetic preset
    synth_seed: int = 0  # the scene seed, separate from the run seed
    synth_frames: Optional[int] = None
    synth_width: Optional[int] = None
    synth_height: Optional[int] = None
    # generator knobs (SynthParams fields) on top of the preset, e.g. {sensor_noise: false} (stressor sweep);
    # they name a different scene folder, so each variant is generated once
    synth: Dict[str, Any] = field(default_factory=dict)
    stride: int = 1
    max_frames: Optional[int] = None
    fail_ate_m: Optional[float] = None  # None: 10 % of the GT path length on synthetic scenes, 2.5 m otherwise
    # RAW → LDR extraction of RawSLAM-format scenes (data/raw.py): paper_isp (rawpy's auto-brightness on the
    # LDR stream, as a camera ISP) | same_scaling (the HDR stream's scaling). Issue 15, item 4.
    ldr_extraction: LdrExtraction = LdrExtraction.paper_isp
    # Round each resized frame to its bit-depth grid (1/255, 1/65535) as a camera at the engine's size would;
    # false keeps the float area average (data/scene.py). Issue 15, item 5.
    requantize: bool = True


@dataclass
class EngineConfig:
    device: Device = Device.cpu
    width: int = 160
    height: Optional[int] = None  # None: from the scene's aspect ratio
    rasterizer: Rasterizer = Rasterizer.fast
    dtype: DType = DType.float32
    threads: Optional[int] = None  # torch/numba threads; None: leave the library defaults
    cache_dir: Optional[str] = None  # decoded-frame cache; None: $RAWSLAM_CACHE or <repo>/.rawslam_cache
    # Multiplies every iteration count of every backbone (at least 1 is kept): debug=smoke shrinks a run
    # without knowing which backbone it drives.
    iteration_scale: float = 1.0
    # The longest gap between keyframes, in frames, for backbones whose keyframe rule can leave one alone for
    # a short run (monogs); None: the backbone's own rule. debug=smoke sets it so every metric exists.
    max_keyframe_gap: Optional[int] = None
    # How the photometric term against a frame's cached GT half is differentiated (rawslam_exp.hdr.fused):
    # kernel (numba, value and gradients in one pass), analytic (one torch node), autograd (the readable ops).
    # Same term; the three differ in float rounding only (tests/test_fused_loss.py).
    photometric_backward: PhotometricBackward = PhotometricBackward.kernel


@dataclass
class MlflowConfig:
    uri: str = "sqlite:///mlflow.db"
    experiment: str = "rawslam"
    retries: int = 3  # bounded, so a run with the server down still completes quickly
    retry_wait_s: float = 1.0
    system_metrics: bool = False


@dataclass
class EvalConfig:
    every: int = 5  # every 5th non-keyframe, as MonoGS
    # MonoGS's colour refinement before the evaluation renders (BackEnd.color_refinement, 26000 there);
    # scaled by engine.iteration_scale; 0: off
    color_refinement_iters: int = 0
    lpips_weights: Optional[str] = None


@dataclass
class RawSlamConfig:
    loss: LossConfig = field(default_factory=LossConfig)
    param: ParamConfig = field(default_factory=ParamConfig)
    weighting: WeightingConfig = field(default_factory=WeightingConfig)
    bitdepth: BitdepthConfig = field(default_factory=BitdepthConfig)
    backbone: Any = None  # each backbone's own schema (conf/backbone/<name>.yaml)
    scene: SceneConfig = field(default_factory=SceneConfig)
    engine: EngineConfig = field(default_factory=EngineConfig)
    mlflow: MlflowConfig = field(default_factory=MlflowConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    method: str = "custom"  # preset name; set by conf/method/*.yaml
    ssim_term: bool = True
    seeds: List[int] = field(default_factory=lambda: [0, 1, 2])
    resume: bool = True
    # seeds of one job run at once (how, not what: not in config_hash); null: on CPU one per thread of the job's
    # budget plus the seeds that would not fill a last round, at one thread each (app.seed_workers_for); one at a
    # time on CUDA
    seed_workers: Optional[int] = None
    fault: Fault = Fault.none
    sweep_name: str = "adhoc"  # the rawslam.sweep tag; set by sweeps/


def register_configs() -> None:
    """Register this module's schemas; the YAML groups extend them through their defaults lists. The
    backbones' schemas come on top in ``rawslam_exp.compose.register_configs`` (the app layer: this module
    comes before the backbones and never imports them)."""
    cs = ConfigStore.instance()
    cs.store(name="rawslam_schema", node=RawSlamConfig)
    cs.store(group="loss", name="loss_schema", node=LossConfig)
    cs.store(group="param", name="param_schema", node=ParamConfig)
    cs.store(group="weighting", name="weighting_schema", node=WeightingConfig)
    cs.store(group="bitdepth", name="bitdepth_schema", node=BitdepthConfig)
    cs.store(group="scene", name="scene_schema", node=SceneConfig)


# Config groups whose option names are numbers. Hydra's override parser reads ``bitdepth=8`` as the int 8 and
# then refuses it as a group choice, so the command line is normalised to the quoted form it accepts.
_NUMERIC_GROUPS = ("bitdepth",)
_NUMERIC_CHOICE = re.compile(r"^(?P<key>(?:\+\+|\+|~)?(?:%s))=(?P<value>\d+(?:,\d+)*)$" % "|".join(_NUMERIC_GROUPS))


def normalize_overrides(overrides: list[str]) -> list[str]:
    """Quote numeric group choices: ``bitdepth=8,16`` → ``bitdepth='8','16'`` (anything else unchanged)."""
    out = []
    for item in overrides:
        match = _NUMERIC_CHOICE.match(item)
        if match:
            item = match["key"] + "=" + ",".join(f"'{v}'" for v in match["value"].split(","))
        out.append(item)
    return out


CONF_DIR = Path(__file__).resolve().parent.parent / "conf"


def choice_str(value) -> str:
    """A config value as recorded: an Enum's value, a bool as ``true``/``false``, anything else ``str``."""
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)

