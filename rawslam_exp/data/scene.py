"""Open a scene from the composed config as a stream of ``Frame`` s on the engine's grid.

``open_scene(cfg.scene, bitdepth=…, width=…, height=…, cache_dir=…)`` → ``SceneStream``.

Validation happens up front (every selected frame's files exist; the first frame decodes with the dtype of
the requested bit depth and the expected size); frames are decoded lazily on first access, downsampled,
and — with a cache directory — stored once on disk (``cache.py``), so later opens and other sweep jobs read
memory-mapped arrays instead of PNGs.

Downsampling (``resize_image``, ``resize_depth``, ``scale_intrinsics``):

- Images are resized in float32 with ``cv2.INTER_AREA`` (box filter), then rounded to the stream's bit-depth
  grid (``k/255`` or ``k/65535``, :func:`quantize_to_bitdepth`), as a camera delivering frames at the engine's
  size would: area averaging alone dithers the 8-bit quantisation away (9 codes averaged per pixel on the
  synthetic 480 × 270 → 160 × 90 scenes), so the LDR stream would carry more levels than an 8-bit camera.
  ``scene.requantize=false`` keeps the float average (issue 15, item 5; the knob enters the cache key).
- Intrinsics use the pixel-centre convention (pixel ``u`` covers ``[u − ½, u + ½]``, centre at ``u``):
  ``fx' = fx·W'/W0``, ``cx' = (cx + ½)·W'/W0 − ½`` (same for y with H'/H0). Scaling ``cx`` alone would
  shift the principal point by ``½(1 − W'/W0)`` pixels.
- Depth is never averaged: each target pixel covers a block of source pixels (source pixel ``x`` belongs to
  target ``⌊x·W'/W0⌋``); the target is valid only when at least half of its block is valid (> 0), and then
  takes the *lower median of the valid values* — an actual measurement, never a blend of two surfaces or
  of a surface with a hole. So holes stay holes, and a single missing pixel in a block does not make one.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import cv2
import numpy as np
import torch

from ..paths import cache_root, resolve_data_root
from .cache import LOADER_VERSION, FrameCache, cache_key
from .frame import Frame

log = logging.getLogger(__name__)

DATASETS = ("rawslam", "tum", "synthetic")


# --- downsampling ------------------------------------------------------------------------------------
def scale_intrinsics(K: np.ndarray, w0: int, h0: int, w: int, h: int) -> np.ndarray:
    """Scale a (3, 3) K from a w0×h0 to a w×h grid (pixel-centre convention, see module docstring)."""
    sx, sy = w / w0, h / h0
    K2 = np.array(K, dtype=np.float64, copy=True)
    K2[0, 0] *= sx
    K2[1, 1] *= sy
    K2[0, 1] *= sx
    K2[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K2[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return K2


def resize_image(img: np.ndarray, w: int, h: int) -> np.ndarray:
    """(H0, W0[, C]) float → (h, w[, C]) float32 by area averaging (INTER_LINEAR when enlarging)."""
    img = np.ascontiguousarray(img, dtype=np.float32)
    if img.shape[1] == w and img.shape[0] == h:
        return img
    interp = cv2.INTER_AREA if (w <= img.shape[1] and h <= img.shape[0]) else cv2.INTER_LINEAR
    return cv2.resize(img, (w, h), interpolation=interp)


def quantize_to_bitdepth(img: np.ndarray, bitdepth: int) -> np.ndarray:
    """Round a [0, 1] float image to the ``bitdepth`` grid: ``round(x · (2^b − 1)) / (2^b − 1)``, float32."""
    levels = np.float32({8: 255.0, 16: 65535.0}[int(bitdepth)])
    return (np.rint(np.asarray(img, dtype=np.float32) * levels) / levels).astype(np.float32)


def _block_index(n0: int, n: int) -> tuple[np.ndarray, int]:
    """(n, kmax) source indices of each target block along one axis, -1 padded; kmax = largest block."""
    owner = (np.arange(n0) * n) // n0  # target index of each source pixel
    counts = np.bincount(owner, minlength=n)
    kmax = int(counts.max())
    idx = np.full((n, kmax), -1, dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    for k in range(kmax):
        has = counts > k
        idx[has, k] = start[has] + k
    return idx, kmax


def resize_depth(depth: np.ndarray, w: int, h: int) -> np.ndarray:
    """(H0, W0) metres, 0 invalid → (h, w): lower median of the valid pixels of each block, 0 unless at
    least half of the block is valid (see module docstring). Enlarging uses nearest neighbour."""
    depth = np.asarray(depth, dtype=np.float32)
    h0, w0 = depth.shape
    if (w0, h0) == (w, h):
        return depth.copy()
    if w > w0 or h > h0:
        return cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST)
    ri, kr = _block_index(h0, h)
    ci, kc = _block_index(w0, w)
    d = np.where(depth > 0, depth, np.nan)
    d = np.concatenate([d, np.full((h0, 1), np.nan, np.float32)], axis=1)  # index -1 → NaN column
    d = np.concatenate([d, np.full((1, w0 + 1), np.nan, np.float32)], axis=0)  # index -1 → NaN row
    blocks = d[ri[:, :, None, None], ci[None, None, :, :]]  # (h, kr, w, kc)
    blocks = blocks.transpose(0, 2, 1, 3).reshape(h, w, kr * kc)
    size = ((ri >= 0).sum(1)[:, None] * (ci >= 0).sum(1)[None, :])  # real block sizes (h, w)
    n_valid = np.isfinite(blocks).sum(-1)
    blocks = np.sort(blocks, axis=-1)  # NaNs sort last
    pick = np.take_along_axis(blocks, np.maximum(n_valid - 1, 0)[..., None] // 2, axis=-1)[..., 0]
    keep = (n_valid > 0) & (2 * n_valid >= size)
    return np.where(keep, pick, 0.0).astype(np.float32)


# --- config access -----------------------------------------------------------------------------------
def _scene_file(cfg: Any) -> str:
    """Where a scene config comes from, for error messages: ``conf/scene/<dataset>/<name>.yaml``."""
    parts = []
    for key in ("dataset", "name"):
        try:
            v = cfg.get(key) if isinstance(cfg, dict) else getattr(cfg, key, None)
        except Exception:  # noqa: BLE001 - only for the message
            v = None
        parts.append(str(getattr(v, "value", v)) if v is not None else None)
    return f"conf/scene/{parts[0]}/{parts[1]}.yaml" if all(parts) else "the scene config"


def _get(cfg: Any, key: str, default: Any = None) -> Any:
    """Read a field from a dataclass, DictConfig or dict scene config; an absent key gives ``default``.

    A key that is present but unusable — OmegaConf's mandatory ``???`` left unset, or an interpolation that
    does not resolve — raises ``ValueError`` naming the scene file and the key (never silently ``default``).
    """
    if isinstance(cfg, dict):
        return cfg.get(key, default)
    from omegaconf.errors import MissingMandatoryValue

    try:
        val = getattr(cfg, key)
    except MissingMandatoryValue:
        raise ValueError(f"{_scene_file(cfg)}: mandatory key scene.{key} is not set ('???'); set it there or "
                         f"pass scene.{key}=… on the command line") from None
    except (AttributeError, KeyError):
        return default
    except Exception as exc:  # an interpolation that does not resolve, …
        raise ValueError(f"{_scene_file(cfg)}: key scene.{key} cannot be read: {type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
    return default if val is None and default is not None else val


def output_size(w0: int, h0: int, width: int, height: int | None) -> tuple[int, int]:
    """Engine grid: ``height`` None → round(width·H0/W0) (16:9 → 160×90, TUM 4:3 → 160×120)."""
    if width is None or int(width) <= 0:
        raise ValueError(f"engine.width must be a positive integer, got {width!r}")
    width = int(width)
    if height is None:
        height = max(1, int(round(width * h0 / w0)))
    elif int(height) <= 0:
        raise ValueError(f"engine.height must be positive or null, got {height!r}")
    return width, int(height)


# --- the stream --------------------------------------------------------------------------------------
class _Frames:
    """Sequence view of a stream's frames: ``len``, indexing (negative too), iteration."""

    def __init__(self, stream: "SceneStream"):
        self._s = stream

    def __len__(self) -> int:
        return len(self._s.indices)

    def __getitem__(self, i: int) -> Frame:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"frame index {i} out of range for {n} frames")
        return self._s._frame(i % n)

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self._s._frame(i)


@dataclass
class SceneStream:
    """A scene opened at one bit depth on one grid. ``frames[i]`` → ``Frame`` (decoded on first access).

    Arrays are over the *selected* frames (after stride / max-frames): ``gt_c2w`` (N, 4, 4) float64,
    ``timestamps`` (N,) s, ``frame_ids``, ``exposure`` (N,) or None, ``imu`` (N, 7) or None (per-frame samples
    as stored; with stride > 1 the skipped frames' samples are not summed). ``gt_path_length_m`` is the sum
    of consecutive GT translation distances over the selected frames.
    """

    name: str
    dataset: str
    path: Path
    digest: str
    bitdepth: int
    width: int
    height: int
    K: np.ndarray
    source: Any = field(repr=False)
    indices: list[int] = field(repr=False)
    cache: FrameCache | None = field(default=None, repr=False)
    has_radiance: bool = False
    requantize: bool = True  # round the resized image to the bit-depth grid (module docstring)

    def __post_init__(self):
        self.frames = _Frames(self)
        idx = self.indices
        self.gt_c2w = np.asarray(self.source.gt_c2w)[idx]
        self.timestamps = np.asarray(self.source.timestamps, dtype=np.float64)[idx]
        self.frame_ids = [self.source.frame_ids[i] for i in idx]
        ex = getattr(self.source, "exposure", None)
        self.exposure = None if ex is None else np.asarray(ex)[idx]
        imu = getattr(self.source, "imu", None)
        self.imu = None if imu is None else np.asarray(imu)[idx]
        t = self.gt_c2w[:, :3, 3]
        self.gt_path_length_m = float(np.linalg.norm(np.diff(t, axis=0), axis=1).sum()) if len(t) > 1 else 0.0
        self._K_t = torch.from_numpy(self.K.astype(np.float32))

    def __len__(self) -> int:
        return len(self.indices)

    def __iter__(self) -> Iterator[Frame]:
        return iter(self.frames)

    def __getitem__(self, i: int) -> Frame:
        return self.frames[i]

    def _arrays(self, j: int) -> dict[str, np.ndarray]:
        """Downsampled arrays of source frame j: from the cache, or decoded (and then cached)."""
        fid = self.source.frame_ids[j]
        names = ("image", "depth", "radiance") if self.has_radiance else ("image", "depth")
        if self.cache is not None:
            hit = self.cache.get(fid, names)
            if hit is not None:
                return hit
        image, depth = self.source.decode(j, self.bitdepth)
        image = resize_image(image, self.width, self.height)
        if self.requantize:
            image = quantize_to_bitdepth(image, self.bitdepth)
        out = {"image": image.transpose(2, 0, 1),
               "depth": resize_depth(depth, self.width, self.height)}
        if self.has_radiance:
            out["radiance"] = resize_image(self.source.decode_radiance(j), self.width, self.height).transpose(2, 0, 1)
        out = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in out.items()}
        if self.cache is not None:
            self.cache.put(fid, out)
        return out

    def _frame(self, i: int) -> Frame:
        j = self.indices[i]
        a = self._arrays(j)
        ex = None if self.exposure is None else float(self.exposure[i])
        rad = torch.from_numpy(np.array(a["radiance"])) if "radiance" in a else None
        return Frame(index=i, frame_id=self.frame_ids[i], timestamp=float(self.timestamps[i]),
                     image=torch.from_numpy(np.array(a["image"])), depth=torch.from_numpy(np.array(a["depth"])),
                     K=self._K_t.clone(), pose_c2w=torch.from_numpy(self.gt_c2w[i].copy()),
                     bitdepth=self.bitdepth, exposure=ex, radiance=rad)

    def preload(self) -> None:
        """Decode (and cache) every selected frame now, e.g. before timing a run."""
        for i in range(len(self)):
            self._arrays(self.indices[i])


def _select(n: int, stride: int, max_frames: int | None) -> list[int]:
    if int(stride) < 1:
        raise ValueError(f"scene.stride must be >= 1, got {stride!r}")
    idx = list(range(0, n, int(stride)))
    if max_frames is not None:
        if int(max_frames) < 1:
            raise ValueError(f"scene.max_frames must be >= 1 or null, got {max_frames!r}")
        idx = idx[: int(max_frames)]
    return idx


def open_source(scene_cfg: Any):
    """Build the native-resolution loader (``RawSlamScene`` or ``TumScene``) of a scene config.

    RawSLAM-format scenes (real and synthetic) are read with the config's ``ldr_extraction`` (default
    ``paper_isp``, ``data/raw.py``): a synthetic scene is (re-)extracted with it, a real one must have been.
    """
    dataset = _get(scene_cfg, "dataset")
    dataset = getattr(dataset, "value", dataset)  # the Hydra schema uses an Enum; streams carry the plain string
    name = _get(scene_cfg, "name")
    if dataset not in DATASETS:
        raise ValueError(f"scene.dataset must be one of {', '.join(DATASETS)}, got {dataset!r}")
    root = resolve_data_root(_get(scene_cfg, "root"), dataset)
    folder = _get(scene_cfg, "folder") or name
    from .raw import DEFAULT_LDR_EXTRACTION, check_ldr_extraction

    ldr_extraction = check_ldr_extraction(_get(scene_cfg, "ldr_extraction", DEFAULT_LDR_EXTRACTION))
    if dataset == "rawslam":
        from .rawslam import RawSlamScene

        return RawSlamScene(root / folder, name=name, dataset="rawslam", ldr_extraction=ldr_extraction)
    if dataset == "tum":
        from .tum import TumScene

        return TumScene(root / folder, name=name, camera=_get(scene_cfg, "camera"))
    # synthetic: generate on first use (the generator locks and renames atomically), then read as RawSLAM.
    from .rawslam import RawSlamScene
    from .synth import ensure_scene

    preset = _get(scene_cfg, "preset") or name
    knobs = _get(scene_cfg, "synth") or {}  # realism knobs of the generator (SynthParams fields), e.g. stressors
    if hasattr(knobs, "items"):
        knobs = {str(k): v for k, v in knobs.items()}
    path = ensure_scene(preset, root, frames=_get(scene_cfg, "synth_frames"), width=_get(scene_cfg, "synth_width"),
                        height=_get(scene_cfg, "synth_height"), seed=int(_get(scene_cfg, "synth_seed", 0) or 0),
                        ldr_extraction=ldr_extraction, **knobs)
    return RawSlamScene(Path(path), name=name or preset, dataset="synthetic", ldr_extraction=ldr_extraction)


def open_scene(scene_cfg: Any, *, bitdepth: int, width: int, height: int | None = None,
               cache_dir: str | Path | None = None, use_cache: bool = True) -> SceneStream:
    """Open ``cfg.scene`` at ``bitdepth`` on a ``width`` × ``height`` grid (height None → aspect ratio).

    ``cache_dir`` None → ``$RAWSLAM_CACHE`` or ``<repo>/.rawslam_cache``; ``use_cache=False`` decodes
    every access and writes nothing. ``scene.requantize`` (default true) rounds the resized image to the
    bit-depth grid.
    """
    bitdepth = int(bitdepth)
    if bitdepth not in (8, 16):
        raise ValueError(f"bitdepth must be 8 or 16, got {bitdepth!r}")
    src = open_source(scene_cfg)
    src.check_bitdepth(bitdepth)
    w, h = output_size(src.width0, src.height0, width, height)
    indices = _select(len(src.frame_ids), _get(scene_cfg, "stride", 1) or 1, _get(scene_cfg, "max_frames"))
    # Radiance is the 16-bit clean reference (psnr_mu_clean); an 8-bit run never needs it.
    has_radiance = bool(getattr(src, "has_radiance", False)) and bitdepth == 16
    K = scale_intrinsics(src.K0, src.width0, src.height0, w, h)
    requantize = _get(scene_cfg, "requantize", True)
    if not isinstance(requantize, bool):
        raise ValueError(f"{_scene_file(scene_cfg)}: scene.requantize must be true or false, got {requantize!r}")

    cache = None
    if use_cache:
        options = {"dataset": src.dataset, "radiance": has_radiance, "camera": getattr(src, "camera", None),
                   "association": getattr(src, "association_source", None), "requantize": requantize}
        key = cache_key(digest=src.digest, mtimes=src.mtimes(), bitdepth=bitdepth, width=w, height=h,
                        options=options)
        meta = {"scene": src.name, "dataset": src.dataset, "path": str(src.path), "digest": src.digest,
                "bitdepth": bitdepth, "width": w, "height": h, "K": K.tolist(), "loader_version": LOADER_VERSION,
                **options}
        cache = FrameCache(Path(cache_dir) if cache_dir is not None else cache_root(), key, meta)

    names = ("image", "depth", "radiance") if has_radiance else ("image", "depth")
    first_cached = cache is not None and bool(indices) and cache.has(src.frame_ids[indices[0]], names)
    src.validate(bitdepth, indices, decode_first=False, radiance=has_radiance)
    stream = SceneStream(name=src.name, dataset=src.dataset, path=src.path, digest=src.digest, bitdepth=bitdepth,
                         width=w, height=h, K=K, source=src, indices=indices, cache=cache, has_radiance=has_radiance,
                         requantize=requantize)
    # Decode the first frame now, so a wrong dtype or size fails at open; a cached first frame was decoded
    # and checked when it was stored, so its PNG is not read again.
    if indices and not first_cached:
        stream._arrays(indices[0])
    if getattr(src, "dropped_no_gt", None):
        log.info("%s: %d frames without GT were dropped", src.name, len(src.dropped_no_gt))
    return stream
