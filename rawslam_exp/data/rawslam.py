"""RawSLAM release-format scenes (real captures after ``extract``, and the synthetic scenes).

Folder contract (DESIGN.md, "Scene folder"): ``groundtruth.txt`` (``frame_id timestamp_ms x y z rot_x rot_y
rot_z``), ``my_dataset.yaml`` (``fx fy cx cy width height depth_scale``), ``hdr/<id>.png`` (uint16, linear),
``ldr/<id>.png`` (uint8, gamma 2.2), ``depth/<id>.png`` (uint16, metres = value / depth_scale), optional
``imu/<id>.npy`` (7-vector ``dt ax ay az gx gy gz``), and for synthetic scenes ``exposure.txt``
(``frame_id exposure_s``) and ``radiance/<id>.npy`` (noise-free linear radiance H×W×3 on the hdr/65535 scale),
and ``extraction.json`` (the RAW → HDR/LDR extraction that wrote hdr/ and ldr/, ``data/raw.py``; part of the
digest).

This module reads a scene at its native resolution; ``scene.py`` downsamples and caches.
"""
from __future__ import annotations

from pathlib import Path

import logging

import cv2
import numpy as np

from .cache import mtime_stamp, scene_digest
from .poses import read_rawslam_groundtruth

YAML_KEYS = ("fx", "fy", "cx", "cy", "width", "height", "depth_scale")
STREAMS = {16: ("hdr", np.uint16, 65535.0, "16-bit HDR stream"), 8: ("ldr", np.uint8, 255.0, "8-bit LDR stream")}
EXTRACT_HINT = "python -m rawslam_exp.data extract {path}"

log = logging.getLogger(__name__)


def read_dataset_yaml(path: Path) -> dict:
    """``my_dataset.yaml`` → dict of floats (``width``/``height`` ints); errors name the file and key."""
    import yaml  # pyyaml ships with omegaconf

    if not path.is_file():
        raise FileNotFoundError(f"{path}: my_dataset.yaml not found (needs keys {', '.join(YAML_KEYS)})")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping with keys {', '.join(YAML_KEYS)}, got {type(data).__name__}")
    out = {}
    for k in YAML_KEYS:
        if k not in data:
            raise ValueError(f"{path}: missing key {k!r} (expected keys {', '.join(YAML_KEYS)})")
        try:
            out[k] = float(data[k])
        except (TypeError, ValueError):
            raise ValueError(f"{path}: key {k!r} must be a number, got {data[k]!r}") from None
    out["width"], out["height"] = int(out["width"]), int(out["height"])
    if out["depth_scale"] <= 0:
        raise ValueError(f"{path}: key 'depth_scale' must be > 0, got {out['depth_scale']}")
    return out


def read_exposure(path: Path, frame_ids: list[str]) -> np.ndarray | None:
    """``exposure.txt`` (``frame_id exposure_s`` per line) → exposures aligned with ``frame_ids``, or None."""
    if not path.is_file():
        return None
    table = {}
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 2:
            raise ValueError(f"{path}:{lineno}: expected 2 columns 'frame_id exposure_s', got {len(parts)}")
        try:
            table[f"{int(float(parts[0])):06d}"] = float(parts[1])
        except ValueError as exc:
            raise ValueError(f"{path}:{lineno}: non-numeric value ({exc})") from None
    missing = [f for f in frame_ids if f not in table]
    if missing:
        raise ValueError(f"{path}: no exposure for frame(s) {', '.join(missing[:5])}"
                         f"{' …' if len(missing) > 5 else ''} ({len(missing)} of {len(frame_ids)})")
    return np.asarray([table[f] for f in frame_ids], dtype=np.float64)


def read_png(path: Path, dtype: type, what: str) -> np.ndarray:
    """Read a PNG unchanged and check its dtype; errors name the file."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        if not path.is_file():
            raise FileNotFoundError(f"{path}: missing frame file")
        raise ValueError(f"{path}: unreadable image (truncated or not a PNG)")
    if img.dtype != dtype:
        raise ValueError(f"{path}: expected {np.dtype(dtype).name} ({what}), got {img.dtype.name}")
    return img


class RawSlamScene:
    """A RawSLAM-format scene folder at native resolution.

    ``decode(i, bitdepth)`` → (image (H, W, 3) float32 RGB normalised by 65535 or 255, depth (H, W) float32 m).
    """

    dataset = "rawslam"

    def __init__(self, path: str | Path, name: str | None = None, dataset: str = "rawslam",
                 ldr_extraction: str | None = None):
        self.path = Path(path)
        self.ldr_extraction = ldr_extraction  # the extraction the run asks for (None: whatever is on disk)
        self.name = name or self.path.name
        self.dataset = dataset
        if not self.path.is_dir():
            raise FileNotFoundError(
                f"RawSLAM scene {self.name!r} not found: {self.path} does not exist. Put the released scene "
                f"folder (raw/, depth/, groundtruth.txt, my_dataset.yaml) there, or point scene.root / "
                f"RAWSLAM_DATA at the folder holding it, then decode its RAW frames with "
                f"`{EXTRACT_HINT.format(path=self.path)}`.")
        self.meta = read_dataset_yaml(self.path / "my_dataset.yaml")
        self.frame_ids, self.timestamps, self.gt_c2w = read_rawslam_groundtruth(self.path / "groundtruth.txt")
        self.width0, self.height0 = self.meta["width"], self.meta["height"]
        self.depth_scale = self.meta["depth_scale"]
        self.K0 = np.array([[self.meta["fx"], 0.0, self.meta["cx"]],
                            [0.0, self.meta["fy"], self.meta["cy"]],
                            [0.0, 0.0, 1.0]], dtype=np.float64)
        self.exposure = read_exposure(self.path / "exposure.txt", self.frame_ids)
        self.has_radiance = (self.path / "radiance").is_dir()
        self.imu = self._read_imu()

    # --- files ---------------------------------------------------------------------------------------
    def image_path(self, i: int, bitdepth: int) -> Path:
        return self.path / STREAMS[bitdepth][0] / f"{self.frame_ids[i]}.png"

    def depth_path(self, i: int) -> Path:
        return self.path / "depth" / f"{self.frame_ids[i]}.png"

    def radiance_path(self, i: int) -> Path:
        return self.path / "radiance" / f"{self.frame_ids[i]}.npy"

    def _frame_dirs(self) -> list[Path]:
        return [self.path / d for d in ("hdr", "ldr", "depth", "imu", "radiance")]

    def _meta_files(self) -> list[Path]:
        return [self.path / f for f in ("groundtruth.txt", "my_dataset.yaml", "exposure.txt", "extraction.json")]

    @property
    def digest(self) -> str:
        if not hasattr(self, "_digest"):
            self._digest = scene_digest(self._meta_files(), self._frame_dirs(), extra="rawslam-format")
        return self._digest

    def mtimes(self) -> str:
        return mtime_stamp(self._frame_dirs(), self._meta_files())

    def _read_imu(self) -> np.ndarray | None:
        """(N, 7) per-frame IMU vectors when ``imu/`` holds one per frame; None without ``imu/``."""
        d = self.path / "imu"
        if not d.is_dir():
            return None
        rows = []
        for fid in self.frame_ids:
            p = d / f"{fid}.npy"
            if not p.is_file():
                raise FileNotFoundError(f"{p}: missing IMU sample (imu/ exists, so every frame needs one)")
            v = np.load(p, allow_pickle=False).astype(np.float64).reshape(-1)
            if v.size != 7:
                raise ValueError(f"{p}: expected a 7-vector 'dt ax ay az gx gy gz', got shape {v.shape}")
            rows.append(v)
        return np.stack(rows)

    # --- validation and decoding ----------------------------------------------------------------------
    def check_bitdepth(self, bitdepth: int) -> None:
        if bitdepth not in STREAMS:
            raise ValueError(f"bitdepth must be 8 or 16, got {bitdepth!r}")

    def validate(self, bitdepth: int, indices: list[int], *, decode_first: bool = True,
                 radiance: bool = False) -> None:
        """Every selected frame's files exist; the first frame decodes with the right dtype and size."""
        self.check_bitdepth(bitdepth)
        if bitdepth == 8:
            self.check_ldr_extraction()
        stream_dir = self.path / STREAMS[bitdepth][0]
        if not stream_dir.is_dir():
            raw = self.path / "raw"
            hint = (f"; its RAW frames are not extracted yet: run `{EXTRACT_HINT.format(path=self.path)}`"
                    if raw.is_dir() else "")
            raise FileNotFoundError(f"{stream_dir}: {STREAMS[bitdepth][3]} folder missing{hint}")
        missing = []
        for i in indices:
            paths = [self.image_path(i, bitdepth), self.depth_path(i)]
            if radiance:
                paths.append(self.radiance_path(i))
            missing += [p for p in paths if not p.is_file()]
        if missing:
            raise FileNotFoundError(
                f"{self.path}: {len(missing)} frame file(s) listed in groundtruth.txt are missing: "
                + ", ".join(str(p) for p in missing[:5]) + (" …" if len(missing) > 5 else ""))
        if decode_first and indices:
            self.decode(indices[0], bitdepth)

    def check_ldr_extraction(self) -> None:
        """The folder's ``extraction.json`` names the LDR extraction the run asks for; a folder without one
        (extracted before the record existed, or made by hand) is read with a warning."""
        from .raw import EXTRACTION_FILE, read_extraction

        if self.ldr_extraction is None or not (self.path / "ldr").is_dir():
            return
        rec = read_extraction(self.path)
        if rec is None:
            log.warning("%s: no %s: the LDR stream's extraction is unknown (assumed %s); re-extract with `%s "
                        "--ldr-extraction %s` to record it", self.path, EXTRACTION_FILE, self.ldr_extraction,
                        EXTRACT_HINT.format(path=self.path), self.ldr_extraction)
        elif rec["ldr_extraction"] != self.ldr_extraction:
            raise ValueError(f"{self.path / EXTRACTION_FILE}: ldr/ was extracted with ldr_extraction="
                             f"{rec['ldr_extraction']!r}, the run asks for {self.ldr_extraction!r}; re-extract with "
                             f"`{EXTRACT_HINT.format(path=self.path)} --ldr-extraction {self.ldr_extraction}` or "
                             f"set scene.ldr_extraction={rec['ldr_extraction']}")

    def decode(self, i: int, bitdepth: int) -> tuple[np.ndarray, np.ndarray]:
        self.check_bitdepth(bitdepth)
        _, dtype, scale, what = STREAMS[bitdepth]
        ipath = self.image_path(i, bitdepth)
        img = read_png(ipath, dtype, what)
        if img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"{ipath}: expected a 3-channel colour image, got shape {img.shape}")
        if img.shape[:2] != (self.height0, self.width0):
            raise ValueError(f"{ipath}: size {img.shape[1]}x{img.shape[0]} differs from my_dataset.yaml "
                             f"width x height {self.width0}x{self.height0}")
        image = cv2.cvtColor(img, cv2.COLOR_BGR2RGB).astype(np.float32) / np.float32(scale)
        dpath = self.depth_path(i)
        d = read_png(dpath, np.uint16, "16-bit depth")
        if d.ndim != 2:
            raise ValueError(f"{dpath}: expected a single-channel depth image, got shape {d.shape}")
        if d.shape != img.shape[:2]:
            raise ValueError(f"{dpath}: depth size {d.shape[1]}x{d.shape[0]} differs from the image size "
                             f"{img.shape[1]}x{img.shape[0]} of {ipath.name}")
        depth = (d.astype(np.float32) / np.float32(self.depth_scale))
        return image, depth

    def decode_radiance(self, i: int) -> np.ndarray:
        """Noise-free linear radiance (H, W, 3) float32 on the hdr/65535 scale (synthetic scenes)."""
        p = self.radiance_path(i)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: missing radiance file")
        r = np.load(p, allow_pickle=False)
        if r.shape != (self.height0, self.width0, 3):
            raise ValueError(f"{p}: expected radiance of shape ({self.height0}, {self.width0}, 3), got {r.shape}")
        return np.asarray(r, dtype=np.float32)
