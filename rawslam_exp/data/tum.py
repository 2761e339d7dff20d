"""TUM RGB-D sequences (``rgb.txt``, ``depth.txt``, ``groundtruth.txt``, optional ``associations.txt``).

Decisions (and why):

- **Association.** When the folder holds ``associations.txt`` (``t_rgb rgb/… t_depth depth/…`` per line) it
  wins: it is the pairing published with the sequence (and the one other methods' numbers rest on).
  Otherwise rgb ↔ depth are associated like TUM's ``associate.py``: every pair with ``|t_rgb − t_depth| <
  0.02 s`` is a candidate, candidates are taken greedily by smallest ``|dt|``, one-to-one, and the result is
  sorted by rgb time. On the bundled test sequence both give the same 100 pairs (tested).
- **Ground truth.** Each frame takes the GT pose with the nearest timestamp to its *rgb* timestamp, if that
  is within 0.02 s (the TUM tools' tolerance; GT runs at 100 Hz, so the nearest row is ≤ 5 ms away).
  Frames without GT in that window are dropped, with a warning giving the count, and ``dropped_no_gt``
  records them. Nearest, not interpolated, so a frame's GT equals a row of ``groundtruth.txt`` exactly,
  as evo's timestamp association does at evaluation.
- **Depth** is ``uint16 / 5000`` metres, 0 invalid; TUM depth is registered to the RGB camera, so both are
  undistorted with the same camera model: ``cv2.undistort`` (bilinear) for RGB, a nearest-neighbour
  remap for depth so depth values are never blended across edges or with holes. Pixels that fall outside
  the source image become 0 (black / invalid). The intrinsics stay those of the camera (the undistorted
  image uses the same K).
- **8-bit only.** TUM provides 8-bit colour; ``bitdepth=16`` raises.
"""
from __future__ import annotations

import logging
import re
from pathlib import Path

import cv2
import numpy as np

from .cache import mtime_stamp, scene_digest
from .poses import nearest_timestamps, read_tum_trajectory
from .rawslam import read_png

log = logging.getLogger(__name__)

#: fx fy cx cy and distortion k1 k2 p1 p2 k3 (TUM RGB-D "file formats" page, ROS default calibration).
CAMERAS = {
    "fr1": ((517.3, 516.5, 318.6, 255.3), (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    "fr2": ((520.9, 521.0, 325.1, 249.7), (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    "fr3": ((535.4, 539.2, 320.1, 247.6), (0.0, 0.0, 0.0, 0.0, 0.0)),
}
DEPTH_FACTOR = 5000.0
MAX_DT = 0.02  # s, TUM's associate.py default
WIDTH0, HEIGHT0 = 640, 480


def read_file_list(path: Path) -> list[tuple[float, str, str]]:
    """``rgb.txt`` / ``depth.txt`` → [(timestamp, timestamp string, relative file)] in file order."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: TUM file list not found")
    out = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) < 2:
            raise ValueError(f"{path}:{lineno}: expected 'timestamp filename', got {line!r}")
        try:
            out.append((float(parts[0]), parts[0], parts[1]))
        except ValueError:
            raise ValueError(f"{path}:{lineno}: non-numeric timestamp {parts[0]!r}") from None
    if not out:
        raise ValueError(f"{path}: no entries (the file is empty)")
    return out


def associate(rgb: list[tuple[float, str, str]], depth: list[tuple[float, str, str]],
              max_dt: float = MAX_DT) -> list[tuple[int, int]]:
    """Greedy one-to-one rgb↔depth association by smallest |dt| (< max_dt), like TUM's associate.py.

    Returns (rgb index, depth index) pairs sorted by rgb timestamp.
    """
    tr = np.array([r[0] for r in rgb])
    td = np.array([d[0] for d in depth])
    # Candidate pairs through a sorted search (O(N log N)) rather than the all-pairs product.
    order = np.argsort(td)
    tds = td[order]
    cand = []
    for i, t in enumerate(tr):
        lo, hi = np.searchsorted(tds, t - max_dt, "left"), np.searchsorted(tds, t + max_dt, "right")
        for k in range(lo, hi):
            dt = abs(t - tds[k])
            if dt < max_dt:
                cand.append((dt, i, int(order[k])))
    cand.sort()
    used_r, used_d, pairs = set(), set(), []
    for _, i, j in cand:
        if i not in used_r and j not in used_d:
            used_r.add(i)
            used_d.add(j)
            pairs.append((i, j))
    pairs.sort(key=lambda p: tr[p[0]])
    return pairs


def read_associations(path: Path) -> list[tuple[tuple[float, str, str], tuple[float, str, str]]]:
    """``associations.txt`` (``t_rgb rgb_file t_depth depth_file``) → [(rgb entry, depth entry)]."""
    out = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) < 4:
            raise ValueError(f"{path}:{lineno}: expected 't_rgb rgb_file t_depth depth_file', got {line!r}")
        try:
            out.append(((float(parts[0]), parts[0], parts[1]), (float(parts[2]), parts[2], parts[3])))
        except ValueError:
            raise ValueError(f"{path}:{lineno}: non-numeric timestamp in {line!r}") from None
    if not out:
        raise ValueError(f"{path}: no associations (the file is empty)")
    # associations.txt is usually sorted by rgb time already; sort so the stream is monotone regardless.
    out.sort(key=lambda p: p[0][0])
    return out


def infer_camera(folder: str) -> str | None:
    m = re.search(r"(?:freiburg|fr)([123])", folder)
    return f"fr{m.group(1)}" if m else None


class TumScene:
    """A TUM RGB-D sequence folder at native resolution (640×480), undistorted.

    ``decode(i, 8)`` → (image (H, W, 3) float32 RGB / 255, depth (H, W) float32 metres).
    """

    def __init__(self, path: str | Path, name: str | None = None, camera: str | None = None,
                 *, use_associations: bool | None = None, max_dt: float = MAX_DT):
        self.path = Path(path)
        self.name = name or self.path.name
        self.dataset = "tum"
        if not self.path.is_dir():
            raise FileNotFoundError(
                f"TUM sequence {self.name!r} not found: {self.path} does not exist. Download and unpack the "
                f"sequence (e.g. rgbd_dataset_freiburg1_desk) into the folder named by scene.root / RAWSLAM_TUM "
                f"(scene.folder names the sub-folder).")
        camera = camera or infer_camera(self.path.name) or infer_camera(self.name)
        if camera not in CAMERAS:
            raise ValueError(f"{self.path}: unknown TUM camera {camera!r}; set scene.camera to one of "
                             f"{', '.join(CAMERAS)}")
        self.camera = camera
        (fx, fy, cx, cy), dist = CAMERAS[camera]
        self.K0 = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)
        self.dist = np.asarray(dist, dtype=np.float64)
        self.width0, self.height0 = WIDTH0, HEIGHT0
        self.exposure = None
        self.imu = None
        self.has_radiance = False

        assoc_path = self.path / "associations.txt"
        if use_associations is None:
            use_associations = assoc_path.is_file()
        if use_associations:
            pairs = read_associations(assoc_path)
            self.association_source = "associations.txt"
        else:
            rgb = read_file_list(self.path / "rgb.txt")
            depth = read_file_list(self.path / "depth.txt")
            pairs = [(rgb[i], depth[j]) for i, j in associate(rgb, depth, max_dt)]
            self.association_source = f"associate(max_dt={max_dt})"
        if not pairs:
            raise ValueError(f"{self.path}: no rgb/depth pairs within {max_dt} s")

        gt_t, gt_T = read_tum_trajectory(self.path / "groundtruth.txt")
        order = np.argsort(gt_t)
        gt_t, gt_T = gt_t[order], gt_T[order]
        t_rgb = np.array([p[0][0] for p in pairs])
        k, dt = nearest_timestamps(t_rgb, gt_t)
        ok = dt < max_dt
        self.dropped_no_gt = [p[0][1] for p, good in zip(pairs, ok) if not good]
        if self.dropped_no_gt:
            log.warning("%s: dropped %d of %d frames without a ground-truth pose within %.3f s",
                        self.path, len(self.dropped_no_gt), len(pairs), max_dt)
        pairs = [p for p, good in zip(pairs, ok) if good]
        if not pairs:
            raise ValueError(f"{self.path}: no frame has a ground-truth pose within {max_dt} s "
                             f"(groundtruth.txt covers {gt_t[0]:.3f}–{gt_t[-1]:.3f} s)")
        self.gt_index = k[ok]
        self.gt_c2w = gt_T[self.gt_index]
        self.gt_timestamps = gt_t[self.gt_index]
        self.frame_ids = [p[0][1] for p in pairs]
        self.timestamps = np.array([p[0][0] for p in pairs])
        self.depth_timestamps = np.array([p[1][0] for p in pairs])
        self.rgb_files = [self.path / p[0][2] for p in pairs]
        self.depth_files = [self.path / p[1][2] for p in pairs]
        self._maps = None

    # --- files ---------------------------------------------------------------------------------------
    def image_path(self, i: int, bitdepth: int = 8) -> Path:
        return self.rgb_files[i]

    def depth_path(self, i: int) -> Path:
        return self.depth_files[i]

    def _meta_files(self) -> list[Path]:
        return [self.path / f for f in ("rgb.txt", "depth.txt", "groundtruth.txt", "associations.txt")]

    def _frame_dirs(self) -> list[Path]:
        return sorted({p.parent for p in self.rgb_files[:1] + self.depth_files[:1]})

    @property
    def digest(self) -> str:
        if not hasattr(self, "_digest"):
            self._digest = scene_digest(self._meta_files(), self._frame_dirs(), extra=f"tum:{self.camera}")
        return self._digest

    def mtimes(self) -> str:
        return mtime_stamp(self._frame_dirs(), self._meta_files())

    # --- validation and decoding ----------------------------------------------------------------------
    def check_bitdepth(self, bitdepth: int) -> None:
        if bitdepth != 8:
            raise ValueError(f"{self.path}: TUM RGB-D provides 8-bit images only; use bitdepth=8 (got {bitdepth})")

    def validate(self, bitdepth: int, indices: list[int], *, decode_first: bool = True,
                 radiance: bool = False) -> None:
        self.check_bitdepth(bitdepth)
        missing = [p for i in indices for p in (self.rgb_files[i], self.depth_files[i]) if not p.is_file()]
        if missing:
            raise FileNotFoundError(f"{self.path}: {len(missing)} associated frame file(s) are missing: "
                                    + ", ".join(str(p) for p in missing[:5]) + (" …" if len(missing) > 5 else ""))
        if decode_first and indices:
            self.decode(indices[0], bitdepth)

    def _undistort_maps(self) -> tuple[np.ndarray, np.ndarray]:
        if self._maps is None:
            self._maps = cv2.initUndistortRectifyMap(self.K0, self.dist, None, self.K0,
                                                     (self.width0, self.height0), cv2.CV_32FC1)
        return self._maps

    def decode(self, i: int, bitdepth: int = 8) -> tuple[np.ndarray, np.ndarray]:
        self.check_bitdepth(bitdepth)
        ipath, dpath = self.rgb_files[i], self.depth_files[i]
        img = read_png(ipath, np.uint8, "8-bit TUM colour")
        if img.ndim != 3 or img.shape[2] != 3 or img.shape[:2] != (self.height0, self.width0):
            raise ValueError(f"{ipath}: expected a {self.width0}x{self.height0} 3-channel image, got shape {img.shape}")
        d = read_png(dpath, np.uint16, "16-bit TUM depth")
        if d.shape != img.shape[:2]:
            raise ValueError(f"{dpath}: depth size {d.shape[1]}x{d.shape[0]} differs from the image size "
                             f"{img.shape[1]}x{img.shape[0]} of {ipath.name}")
        image = cv2.cvtColor(img, cv2.COLOR_BGR2RGB).astype(np.float32) / np.float32(255.0)
        depth = d.astype(np.float32) / np.float32(DEPTH_FACTOR)
        if np.any(self.dist != 0):
            # Same camera model and new K for both; depth through a nearest-neighbour remap so no value is
            # interpolated between a surface and a hole or between two surfaces.
            image = cv2.undistort(image, self.K0, self.dist)
            mx, my = self._undistort_maps()
            depth = cv2.remap(depth, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return image, depth
