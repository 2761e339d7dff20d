"""On-disk cache of decoded, downsampled frames, so a sweep decodes each scene once.

Layout: ``<cache root>/<key>/`` with one ``.npy`` file per frame and array
(``<frame_id>.image.npy`` (3, H, W) float32, ``<frame_id>.depth.npy`` (H, W) float32 metres, and
``<frame_id>.radiance.npy`` (3, H, W) float32 for synthetic 16-bit scenes) plus ``meta.json`` describing
what the key stands for. Arrays are the exact float32 values the loader would produce (bit-faithful, no
float16), read back memory-mapped.

Why one file per frame and not one big array: frames are filled lazily (a ``max_frames=10`` smoke run
must not decode 600 frames), several sweep jobs fill the same scene at once, and a file written to a
temporary name and renamed is atomic on every local and network file system, where concurrent writes
into a shared memory map are not. A ``filelock`` around each rename keeps two processes from
interleaving the per-frame files of one frame.

The key covers everything that changes the arrays: the scene digest, the files' modification times (a
re-extracted scene never hits a stale cache), bit depth, grid size, loader options and ``LOADER_VERSION``.
Stride and max-frames are not part of it: they only select which frames are read.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Iterable

import numpy as np
from filelock import FileLock

#: Bump when decoding/downsampling changes, so existing caches are not reused.
LOADER_VERSION = 1

ARRAYS = ("image", "depth", "radiance")


def _sha() -> "hashlib._Hash":
    return hashlib.sha256()


def scene_digest(meta_files: Iterable[Path], frame_dirs: Iterable[Path], extra: str = "") -> str:
    """Content digest of a scene: bytes of its metadata files plus names and sizes of its frame files.

    Portable (no absolute paths, no modification times), so a copy of a scene on another machine has the
    same digest and the MLflow ``rawslam.scene_digest`` tag compares across machines. Both image streams
    are listed, so the digest does not depend on the bit depth a run reads.
    """
    h = _sha()
    h.update(extra.encode())
    for f in sorted(Path(p) for p in meta_files):
        if f.is_file():
            h.update(f"\0meta:{f.name}\0".encode())
            h.update(f.read_bytes())
    for d in sorted(Path(p) for p in frame_dirs):
        if not d.is_dir():
            continue
        with os.scandir(d) as it:
            entries = sorted((e.name, e.stat().st_size) for e in it if e.is_file())
        h.update(f"\0dir:{d.name}\0".encode())
        for name, size in entries:
            h.update(f"{name}:{size}\n".encode())
    return h.hexdigest()


def mtime_stamp(frame_dirs: Iterable[Path], meta_files: Iterable[Path] = ()) -> str:
    """Hash of the modification times of a scene's files (part of the cache key, not of the digest)."""
    h = _sha()
    for f in sorted(Path(p) for p in meta_files):
        if f.is_file():
            h.update(f"{f.name}:{f.stat().st_mtime_ns}\n".encode())
    for d in sorted(Path(p) for p in frame_dirs):
        if not d.is_dir():
            continue
        with os.scandir(d) as it:
            entries = sorted((e.name, e.stat().st_mtime_ns) for e in it if e.is_file())
        h.update(f"\0{d.name}\0".encode())
        for name, mt in entries:
            h.update(f"{name}:{mt}\n".encode())
    return h.hexdigest()


def cache_key(*, digest: str, mtimes: str, bitdepth: int, width: int, height: int, options: dict | None = None) -> str:
    """Directory name of one scene × bit depth × grid in the cache (readable prefix + hash)."""
    payload = json.dumps({"digest": digest, "mtimes": mtimes, "bitdepth": int(bitdepth), "width": int(width),
                          "height": int(height), "options": options or {}, "version": LOADER_VERSION},
                         sort_keys=True)
    return f"{digest[:12]}_b{int(bitdepth)}_{int(width)}x{int(height)}_{hashlib.sha256(payload.encode()).hexdigest()[:12]}"


class FrameCache:
    """Per-frame ``.npy`` files under ``root/key``; ``get`` memory-maps, ``put`` writes atomically."""

    def __init__(self, root: str | Path, key: str, meta: dict | None = None):
        self.dir = Path(root) / key
        self.dir.mkdir(parents=True, exist_ok=True)
        self._lock = FileLock(str(self.dir) + ".lock")
        meta_path = self.dir / "meta.json"
        if meta is not None and not meta_path.is_file():
            self._atomic_write_bytes(meta_path, json.dumps(meta, indent=2, sort_keys=True, default=str).encode())

    def _path(self, frame_id: str, array: str) -> Path:
        return self.dir / f"{frame_id}.{array}.npy"

    def has(self, frame_id: str, arrays: Iterable[str] = ("image", "depth")) -> bool:
        return all(self._path(frame_id, a).is_file() for a in arrays)

    def get(self, frame_id: str, arrays: Iterable[str] = ("image", "depth")) -> dict[str, np.ndarray] | None:
        """The cached arrays of one frame (read-only memory maps), or ``None`` when any is missing."""
        out = {}
        for a in arrays:
            p = self._path(frame_id, a)
            try:
                out[a] = np.load(p, mmap_mode="r", allow_pickle=False)
            except FileNotFoundError:
                return None
            except (ValueError, OSError):
                # A damaged file (should not happen with atomic renames, but disks fill up): drop and refill.
                p.unlink(missing_ok=True)
                return None
        return out

    def put(self, frame_id: str, arrays: dict[str, np.ndarray]) -> None:
        """Store one frame's arrays; each file appears complete or not at all."""
        with self._lock:
            for a, arr in arrays.items():
                if a not in ARRAYS:
                    raise ValueError(f"unknown cache array {a!r}; expected one of {ARRAYS}")
                fd, tmp = tempfile.mkstemp(dir=self.dir, prefix=f".{frame_id}.{a}.", suffix=".tmp")
                try:
                    with os.fdopen(fd, "wb") as fh:
                        np.save(fh, np.ascontiguousarray(arr, dtype=np.float32), allow_pickle=False)
                    os.replace(tmp, self._path(frame_id, a))
                except BaseException:
                    Path(tmp).unlink(missing_ok=True)
                    raise

    def _atomic_write_bytes(self, path: Path, data: bytes) -> None:
        with self._lock:
            fd, tmp = tempfile.mkstemp(dir=self.dir, prefix=f".{path.name}.", suffix=".tmp")
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.replace(tmp, path)
