"""RAW → HDR / LDR extraction (paper, supplementary "Raw to HDR/LDR pipeline").

One rawpy open per frame, two ``postprocess`` calls that share demosaicing (LibRaw default, AHD), the camera
white balance, the camera→sRGB matrix and ``adjust_maximum_thr=0`` (:func:`_postprocess_params`):

- HDR: gamma (1, 1), 16 bit, ``no_auto_bright=True`` → linear sRGB-primaries ``uint16``;
- LDR: gamma (2.2, 0), 8 bit → ``uint8``, with the brightness set by the scene's *LDR extraction*
  (:data:`LDR_EXTRACTIONS`):

  - ``paper_isp`` (default): rawpy's default auto-brightness left on (LibRaw scales the frame so that the
    brightest ``auto_bright_thr`` = 1 % of pixels clip), as a conventional camera ISP exposes its output;
  - ``same_scaling``: no auto-brightness, the HDR stream's scaling; the two streams then differ only in curve
    and quantisation (the extraction before issue 15).

Why ``paper_isp`` is the default — our reading of the paper, stated so that the other reading stays one option
away (``python -m rawslam_exp.data extract --ldr-extraction same_scaling`` / ``scene.ldr_extraction``): the
supplement names ``no_auto_bright=True`` only in the HDR bullet, and describes the LDR stream as rawpy's 8-bit
sRGB output with gamma (2.2, 0) "reproducing what a conventional camera ISP would output". An ISP brightens and
clips its highlights — the premise of the paper's HDR-vs-LDR comparison; same-scaling LDR would keep every
highlight the HDR stream keeps (up to the 8-bit curve). Every other rawpy setting stays shared.

The extraction used is recorded in the scene folder (``extraction.json``, :func:`extraction_record`); it is one
of the metadata files of the scene digest, so frame caches of the other extraction are never reused, and
``extract_scene`` re-decodes a folder whose record is missing or differs.

Curves, measured with LibRaw 0.22.2 (rawpy 0.28.0): gamma (1, 1) is the identity curve (``curve[i] = i``), and
rawpy's gamma (2.2, 0) is a *pure power curve without a linear toe* (slope 0 disables LibRaw's toe segment);
LibRaw then keeps the high byte, so with ``same_scaling``, exactly, pixel for pixel,
``ldr = floor(256 · (hdr / 65536) ** (1 / 2.2))`` (see :func:`ldr_from_hdr`; at most one code from
``round(255 · (hdr / 65535) ** (1 / 2.2))``). It is not the piecewise sRGB curve. The paper's HDR setting
gamma (1.0, 0.0) decodes bit-identically to (1, 1) (power 1; the toe is then irrelevant).

Scene folder (DESIGN.md, contract): ``raw/<id>.dng`` → ``hdr/<id>.png`` (uint16) and ``ldr/<id>.png``
(uint8), for every ``frame_id`` in ``groundtruth.txt``, plus ``extraction.json``; PNGs written with OpenCV
(BGR order on disk).

Synthetic DNGs (:func:`write_dng`) are uncompressed pidng CFA files whose ColorMatrix1 is XYZ → linear sRGB,
so the "camera" is linear sRGB and LibRaw's camera→sRGB matrix is the identity. Synthetic scenes go through
the same extraction (``data/synth/generate.py``).
"""
from __future__ import annotations

import concurrent.futures as cf
import math
import os
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from rawslam_exp.data.poses import read_rawslam_groundtruth

# rawpy is imported lazily (inside functions): extraction workers limit LibRaw's OpenMP threads before the
# library loads, and the CLI starts faster.

#: XYZ (D65) → linear sRGB (IEC 61966-2-1). As a DNG ColorMatrix1 (XYZ → camera) it makes camera = sRGB.
XYZ_TO_LINEAR_SRGB = np.array([[3.2404542, -1.5371385, -0.4985314],
                               [-0.9692660, 1.8760108, 0.0415560],
                               [0.0556434, -0.2040259, 1.0572252]])

#: LibRaw's identify() rejects frames narrower or shorter than this ("not RAW file").
MIN_DNG_SIDE = 22

HDR_GAMMA = (1.0, 1.0)
LDR_GAMMA = (2.2, 0.0)

#: LDR extraction → whether LibRaw's auto-brightness is on for the LDR stream (see the module docstring).
LDR_EXTRACTIONS = {"paper_isp": True, "same_scaling": False}
DEFAULT_LDR_EXTRACTION = "paper_isp"
#: The scene folder's record of its extraction (part of the scene digest).
EXTRACTION_FILE = "extraction.json"
#: Bump when the extraction's output changes for the same record, so scenes are re-extracted.
EXTRACTION_VERSION = 1

#: What LibRaw prints for a few error classes, in words a user can act on.
_LIBRAW_HINTS = {
    "LibRawFileUnsupportedError": "unsupported file format or codec",
    "LibRawIOError": "truncated or unreadable file",
    "LibRawDataError": "corrupt image data",
    "LibRawTooBigError": "image too large",
}


class RawDecodeError(Exception):
    """A RAW file that cannot be decoded; the message is one line, ``"<file>: <problem>"``."""


# ----------------------------------------------------------------------------------------------------------
# writing DNGs

def _rational(x: float, *, unsigned: bool) -> list[int]:
    """Best TIFF (S)RATIONAL for ``x`` whose numerator and denominator fit 32 bits."""
    limit = 2**32 - 1 if unsigned else 2**31 - 1
    max_den = max(1, min(10**9, int(limit / max(abs(x), 1e-12))))
    f = Fraction(float(x)).limit_denominator(max_den)
    return [f.numerator, f.denominator]


def _exif_ifd_tag(tags: list):
    """An EXIF sub-IFD tag; pidng 4.0.9's own IFD tag fails on Python 3 (str + bytes), so patch setValue."""
    from pidng.dng import Tag, Type, dngIFD, dngTag

    class _IFDTag(dngTag):
        def setValue(self, value):  # noqa: N802 (pidng's name)
            if self.DataType == Type.IFD:
                self.Value, self.subIFD = b"\0\0\0\0", value[0]
                return
            super().setValue(value)

    ifd = dngIFD()
    ifd.tags.extend(tags)
    return _IFDTag(Tag.EXIF_IFD, [ifd])


def dng_bytes(bayer: np.ndarray, *, black_level: int, white_level: int, exposure_time: float,
              iso: int = 100, as_shot_neutral=(1.0, 1.0, 1.0)) -> bytes:
    """The DNG file :func:`write_dng` writes, as bytes (validated; see there)."""
    from pidng.core import RAW2DNG, DNGTags, Tag
    from pidng.defs import CalibrationIlluminant, CFAPattern, Orientation, PhotometricInterpretation
    from pidng.dng import dngTag

    bayer = np.asarray(bayer)
    if bayer.ndim != 2:
        raise ValueError(f"bayer: expected a 2-D (H, W) RGGB mosaic, got shape {bayer.shape}")
    if bayer.dtype != np.uint16:
        raise ValueError(f"bayer: expected dtype uint16 (ADC codes incl. black level), got {bayer.dtype}")
    h, w = bayer.shape
    if h < MIN_DNG_SIDE or w < MIN_DNG_SIDE:
        raise ValueError(f"bayer: expected height and width ≥ {MIN_DNG_SIDE} (LibRaw rejects smaller frames as "
                         f"'not RAW file'), got {h}×{w}")
    if not (0 <= int(black_level) < int(white_level) <= 65535):
        raise ValueError(f"black_level/white_level: expected 0 ≤ black < white ≤ 65535, got "
                         f"{black_level}/{white_level}")
    if int(bayer.max()) > int(white_level):
        raise ValueError(f"bayer: values must be ≤ white_level {white_level}, max is {int(bayer.max())}")
    if not (math.isfinite(exposure_time) and exposure_time > 0):
        raise ValueError(f"exposure_time: expected a positive number of seconds, got {exposure_time}")
    if not (1 <= int(iso) <= 65535):
        raise ValueError(f"iso: expected 1…65535, got {iso}")
    neutral = [float(v) for v in as_shot_neutral]
    if len(neutral) != 3 or not all(math.isfinite(v) and v > 0 for v in neutral):
        raise ValueError(f"as_shot_neutral: expected three positive numbers, got {as_shot_neutral}")

    exposure = _rational(exposure_time, unsigned=True)
    t = DNGTags()
    t.set(Tag.ImageWidth, w)
    t.set(Tag.ImageLength, h)
    t.set(Tag.TileWidth, w)  # pidng writes one tile holding the whole frame
    t.set(Tag.TileLength, h)
    t.set(Tag.Orientation, Orientation.Horizontal)
    t.set(Tag.PhotometricInterpretation, PhotometricInterpretation.Color_Filter_Array)  # else LibRaw rejects
    t.set(Tag.SamplesPerPixel, 1)
    t.set(Tag.BitsPerSample, 16)
    t.set(Tag.CFARepeatPatternDim, [2, 2])
    t.set(Tag.CFAPattern, CFAPattern.RGGB)
    t.set(Tag.BlackLevel, int(black_level))
    t.set(Tag.WhiteLevel, int(white_level))
    t.set(Tag.ColorMatrix1, [_rational(v, unsigned=False) for v in XYZ_TO_LINEAR_SRGB.ravel()])
    t.set(Tag.CalibrationIlluminant1, CalibrationIlluminant.D65)
    t.set(Tag.AsShotNeutral, [_rational(v, unsigned=True) for v in neutral])  # else WB reads [0, 1, 0, 0]
    t.set(Tag.ExposureTime, [exposure])  # LibRaw reads ExposureTime from IFD0 …
    t.set(Tag.Make, "rawslam-exp")
    t.set(Tag.Model, "synthetic linear-sRGB sensor")
    t.set(Tag.UniqueCameraModel, "rawslam-exp synthetic linear-sRGB sensor")
    # … but ISO only from the EXIF IFD; ExposureTime goes there too, as cameras write it.
    t.__tags__[Tag.EXIF_IFD] = _exif_ifd_tag([dngTag(Tag.ExposureTime, [exposure]),
                                              dngTag(Tag.PhotographicSensitivity, [int(iso)])])
    # DNGVersion 1.4 / DNGBackwardVersion 1.0 are added by pidng itself (setting them here would duplicate).
    conv = RAW2DNG()
    conv.options(t, path="", compress=False)  # compress=True fails on this Python (PY_SSIZE_T_CLEAN)
    return bytes(conv.convert(np.ascontiguousarray(bayer)))


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write via a temp file in the same folder + ``os.replace``: readers never see a partial file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        _unlink_quietly(tmp)
        raise


def _unlink_quietly(path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def write_dng(path, bayer: np.ndarray, *, black_level: int, white_level: int, exposure_time: float,
              iso: int = 100, as_shot_neutral=(1.0, 1.0, 1.0)) -> None:
    """Write an RGGB Bayer mosaic as an uncompressed 16-bit CFA DNG, atomically.

    ``bayer``: (H, W) uint16 ADC codes including the black level (≤ ``white_level``; H, W ≥ 22, odd sizes
    decode fine).
    Tags: CFA photometric interpretation, CFARepeatPatternDim [2, 2], CFAPattern RGGB, BlackLevel,
    WhiteLevel, ColorMatrix1 = XYZ → linear sRGB (camera = linear sRGB), CalibrationIlluminant1 D65,
    AsShotNeutral, DNGVersion 1.4, ExposureTime (rational, IFD0 and EXIF), ISO (EXIF).
    A 12-bit sensor is ``white_level=4095`` in the same 16-bit container.
    """
    path = Path(path)
    data = dng_bytes(bayer, black_level=black_level, white_level=white_level, exposure_time=exposure_time,
                     iso=iso, as_shot_neutral=as_shot_neutral)
    _atomic_write_bytes(path, data)


def mosaic_rggb(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) → (H, W) RGGB mosaic (R at (0, 0), B at (1, 1)); same dtype."""
    rgb = np.asarray(rgb)
    out = np.empty(rgb.shape[:2], dtype=rgb.dtype)
    out[0::2, 0::2] = rgb[0::2, 0::2, 0]
    out[0::2, 1::2] = rgb[0::2, 1::2, 1]
    out[1::2, 0::2] = rgb[1::2, 0::2, 1]
    out[1::2, 1::2] = rgb[1::2, 1::2, 2]
    return out


# ----------------------------------------------------------------------------------------------------------
# decoding

def _postprocess_params(*, gamma, output_bps: int, no_auto_bright: bool) -> dict:
    """rawpy settings of one stream; everything but gamma, bit depth and auto-brightness is shared."""
    import rawpy

    return dict(gamma=gamma, no_auto_bright=no_auto_bright, output_bps=output_bps, use_camera_wb=True,
                output_color=rawpy.ColorSpace.sRGB, adjust_maximum_thr=0.0)


def ldr_from_hdr(hdr: np.ndarray) -> np.ndarray:
    """The LDR frame LibRaw makes from the same decode as ``hdr``: ``floor(256 · (hdr/65536)^(1/2.2))``.

    LibRaw's gamma (2.2, 0) curve is ``curve[i] = int(65536 · (i/65536)^(1/2.2))`` and 8-bit output keeps
    ``curve >> 8``. Exact for the default (no auto-brightness) decode; used by tests to show the two
    streams differ only in curve and quantisation.
    """
    x = np.asarray(hdr, dtype=np.float64) / 65536.0
    return np.floor(256.0 * x ** (1.0 / LDR_GAMMA[0])).clip(0, 255).astype(np.uint8)


def _libraw_message(exc: BaseException) -> str:
    arg = exc.args[0] if exc.args else ""
    msg = arg.decode("utf-8", "replace") if isinstance(arg, bytes) else str(arg)
    hint = _LIBRAW_HINTS.get(type(exc).__name__)
    return f"{hint} (LibRaw: {msg})" if hint else f"LibRaw {type(exc).__name__}: {msg}"


def check_ldr_extraction(name: str) -> str:
    """``name`` if it is one of :data:`LDR_EXTRACTIONS`, else ``ValueError`` listing them."""
    name = getattr(name, "value", name)
    if name not in LDR_EXTRACTIONS:
        raise ValueError(f"ldr_extraction: expected one of {', '.join(LDR_EXTRACTIONS)}, got {name!r}")
    return str(name)


def extraction_record(ldr_extraction: str = DEFAULT_LDR_EXTRACTION) -> dict:
    """What ``extraction.json`` holds: the LDR extraction, both streams' rawpy settings, the versions."""
    import rawpy

    name = check_ldr_extraction(ldr_extraction)

    def plain(params: dict) -> dict:
        return {k: (v.name if hasattr(v, "name") else list(v) if isinstance(v, tuple) else v)
                for k, v in params.items()}

    return {"ldr_extraction": name, "extraction_version": EXTRACTION_VERSION,
            "hdr": plain(_postprocess_params(gamma=HDR_GAMMA, output_bps=16, no_auto_bright=True)),
            "ldr": plain(_postprocess_params(gamma=LDR_GAMMA, output_bps=8,
                                             no_auto_bright=not LDR_EXTRACTIONS[name])),
            "rawpy": rawpy.__version__, "libraw": ".".join(str(v) for v in rawpy.libraw_version)}


def read_extraction(scene_dir) -> dict | None:
    """The scene folder's ``extraction.json``, or None when absent; a malformed one raises naming the file."""
    import json

    path = Path(scene_dir) / EXTRACTION_FILE
    if not path.is_file():
        return None
    try:
        rec = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(rec, dict) or "ldr_extraction" not in rec:
        raise ValueError(f"{path}: expected an object with key 'ldr_extraction'")
    return rec


def extraction_matches(scene_dir, ldr_extraction: str) -> bool:
    """Whether the scene folder was extracted with ``ldr_extraction`` by this extraction version."""
    rec = read_extraction(scene_dir)
    return (rec is not None and rec.get("ldr_extraction") == check_ldr_extraction(ldr_extraction)
            and rec.get("extraction_version") == EXTRACTION_VERSION)


def decode_raw(path, *, ldr_extraction: str = DEFAULT_LDR_EXTRACTION) -> tuple[np.ndarray, np.ndarray]:
    """Decode one RAW file → (hdr ``uint16`` (H, W, 3) linear RGB, ldr ``uint8`` (H, W, 3) RGB).

    Both come from one open, sharing demosaicing, camera white balance and the camera→sRGB matrix; the LDR's
    brightness follows ``ldr_extraction`` (``paper_isp``: LibRaw's auto-brightness, 1 % of pixels clip;
    ``same_scaling``: the HDR scaling, so the streams differ only in curve and quantisation).
    Raises :class:`RawDecodeError` ("<file>: <problem>"), ``ValueError`` for an unknown extraction.
    """
    import rawpy

    ldr_auto_bright = LDR_EXTRACTIONS[check_ldr_extraction(ldr_extraction)]
    path = Path(path)
    try:
        with rawpy.imread(str(path)) as raw:
            hdr = raw.postprocess(**_postprocess_params(gamma=HDR_GAMMA, output_bps=16, no_auto_bright=True))
            ldr = raw.postprocess(**_postprocess_params(gamma=LDR_GAMMA, output_bps=8,
                                                        no_auto_bright=not ldr_auto_bright))
    except rawpy.LibRawError as exc:
        raise RawDecodeError(f"{path}: cannot decode: {_libraw_message(exc)}") from None
    except OSError as exc:
        raise RawDecodeError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if hdr.ndim != 3 or hdr.shape[2] != 3 or hdr.dtype != np.uint16:
        raise RawDecodeError(f"{path}: decoded HDR has shape {hdr.shape} {hdr.dtype}, expected (H, W, 3) uint16")
    if ldr.shape != hdr.shape or ldr.dtype != np.uint8:
        raise RawDecodeError(f"{path}: decoded LDR has shape {ldr.shape} {ldr.dtype}, expected {hdr.shape} uint8")
    return hdr, ldr


def raw_metadata(path) -> dict[str, float]:
    """``{"exposure_time": seconds, "iso": ISO}`` as LibRaw reads them (float32 inside LibRaw: ~1e-7 rel.)."""
    import rawpy

    path = Path(path)
    try:
        with rawpy.imread(str(path)) as r:
            other = r.other
    except rawpy.LibRawError as exc:
        raise RawDecodeError(f"{path}: cannot decode: {_libraw_message(exc)}") from None
    except OSError as exc:
        raise RawDecodeError(f"{path}: cannot read: {exc.strerror or exc}") from None
    return {"exposure_time": float(other.shutter_speed), "iso": float(other.iso_speed)}


def _atomic_imwrite(path: Path, rgb: np.ndarray) -> None:
    """cv2 PNG (RGB → BGR) via temp file + rename in the same folder."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp.png")
    os.close(fd)
    try:
        if not cv2.imwrite(tmp, np.ascontiguousarray(rgb[..., ::-1])):
            raise OSError(f"{path}: cv2.imwrite failed")
        os.replace(tmp, path)
    except BaseException:
        _unlink_quietly(tmp)
        raise


# ----------------------------------------------------------------------------------------------------------
# scene extraction and verification

@dataclass
class ExtractReport:
    """Outcome of :func:`extract_scene`. ``ok`` when no frame failed and verification found nothing."""

    scene_dir: Path
    n_frames: int = 0
    decoded: list[str] = field(default_factory=list)  # frame ids written this run
    skipped: list[str] = field(default_factory=list)  # frame ids whose outputs already existed
    errors: list[str] = field(default_factory=list)  # per-frame decode / write errors, "<file>: <problem>"
    problems: list[str] = field(default_factory=list)  # verify_scene's findings
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.errors and not self.problems

    def summary(self) -> str:
        return (f"{self.scene_dir}: {self.n_frames} frames — {len(self.decoded)} extracted, {len(self.skipped)} "
                f"skipped (already extracted), {len(self.errors)} failed; {len(self.problems)} verification "
                f"problems ({self.seconds:.1f} s)")


def _frame_paths(scene: Path, frame_id: str) -> tuple[Path, Path, Path]:
    return scene / "raw" / f"{frame_id}.dng", scene / "hdr" / f"{frame_id}.png", scene / "ldr" / f"{frame_id}.png"


def _extract_frame(frame_id: str, raw_path: str, hdr_path: str, ldr_path: str,
                   ldr_extraction: str) -> tuple[str, str | None]:
    """Decode and write one frame → (frame id, error message or None). Never raises (runs in workers)."""
    raw_path, hdr_path, ldr_path = Path(raw_path), Path(hdr_path), Path(ldr_path)
    if not raw_path.is_file():
        return frame_id, f"{raw_path}: missing (frame {frame_id} is listed in groundtruth.txt)"
    try:
        hdr, ldr = decode_raw(raw_path, ldr_extraction=ldr_extraction)
        _atomic_imwrite(hdr_path, hdr)
        _atomic_imwrite(ldr_path, ldr)
    except RawDecodeError as exc:
        return frame_id, str(exc)
    except Exception as exc:  # a worker must report, not kill the pool
        return frame_id, f"{raw_path}: {type(exc).__name__}: {exc}"
    return frame_id, None


def _worker_init() -> None:
    # Process-level parallelism already fills the cores: one OpenMP thread per LibRaw (set before rawpy
    # loads in this fresh spawn process) and one OpenCV thread per worker.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    cv2.setNumThreads(1)


def _scene_frame_ids(scene: Path) -> list[str]:
    """Frame ids from ``groundtruth.txt`` (order kept, duplicates dropped); raises naming the missing path."""
    if not scene.is_dir():
        raise FileNotFoundError(f"{scene}: scene folder not found")
    ids, _, _ = read_rawslam_groundtruth(scene / "groundtruth.txt")
    return list(dict.fromkeys(ids))


def _progress(enabled: bool):
    """Rich progress bar on stderr: frames done / total, frames/s, elapsed and remaining time."""
    from rawslam_exp.console import FrameRateColumn, progress_bar

    return progress_bar(FrameRateColumn(), enabled=enabled, elapsed=True)


def _extract_in_pool(todo: list[tuple], workers: int, results: dict, advance) -> None:
    """Run :func:`_extract_frame` over ``todo`` in spawned worker processes, filling ``results``.

    spawn, not fork: LibRaw inside rawpy uses OpenMP, which can deadlock in forked children. Like any spawn
    pool it re-imports the caller's ``__main__``: scripts must keep their work under ``if __name__ ==
    "__main__":``. If the pool breaks anyway (that, or a worker killed), the remaining frames run here.
    """
    from rawslam_exp.threads import spawn_context

    ctx = spawn_context()
    try:
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init) as pool:
            futures = {pool.submit(_extract_frame, *args): args for args in todo}
            for fut in cf.as_completed(futures):
                try:
                    fid, err = fut.result()
                except cf.process.BrokenProcessPool:
                    continue  # redone below
                results[fid] = err
                advance()
    except cf.process.BrokenProcessPool:
        pass
    left = [args for args in todo if args[0] not in results]
    if left:
        warnings.warn(f"extraction worker pool broke; decoding the remaining {len(left)} frame(s) in this "
                      f"process", RuntimeWarning, stacklevel=3)
    for args in left:
        fid, err = _extract_frame(*args)
        results[fid] = err
        advance()


def extract_scene(scene_dir, *, force: bool = False, workers: int | None = None,
                  ldr_extraction: str = DEFAULT_LDR_EXTRACTION, progress: bool = True,
                  label: str | None = None) -> ExtractReport:
    """Decode every frame listed in ``groundtruth.txt`` into ``hdr/`` and ``ldr/``, then verify the scene.

    ``ldr_extraction``: ``paper_isp`` | ``same_scaling`` (module docstring); recorded in ``extraction.json``
    once every frame decoded. Skips frames whose two PNGs exist unless ``force`` or the folder's record is
    missing or names another extraction (then every frame is decoded again); parallel over frames (``workers`` processes, default
    ``os.cpu_count()``; 1 = in this process); per-frame errors are collected in the report, never raised.
    Raises ``FileNotFoundError`` / ``ValueError`` (naming the path) for a missing scene folder or a missing or
    malformed ``groundtruth.txt``. ``label``: the scene's name on the progress bar (default: the folder's).
    """
    t0 = time.perf_counter()
    ldr_extraction = check_ldr_extraction(ldr_extraction)
    scene = Path(scene_dir)
    ids = _scene_frame_ids(scene)
    report = ExtractReport(scene_dir=scene, n_frames=len(ids))
    record_path = scene / EXTRACTION_FILE
    if not extraction_matches(scene, ldr_extraction):
        force = True  # frames on disk (if any) may be of another extraction: none is kept
        _unlink_quietly(record_path)  # an interrupted re-extraction must not look finished
    (scene / "hdr").mkdir(exist_ok=True)
    (scene / "ldr").mkdir(exist_ok=True)

    todo = []
    for fid in ids:
        raw_p, hdr_p, ldr_p = _frame_paths(scene, fid)
        if not force and hdr_p.is_file() and ldr_p.is_file():
            report.skipped.append(fid)
        else:
            todo.append((fid, str(raw_p), str(hdr_p), str(ldr_p), ldr_extraction))

    workers = max(1, int(workers or os.cpu_count() or 1))
    workers = min(workers, max(1, len(todo)))
    results: dict[str, str | None] = {}
    with _progress(progress and bool(todo)) as bar:
        task = bar.add_task(f"extract {label or scene.name}", total=len(todo))
        if workers == 1:
            for args in todo:
                fid, err = _extract_frame(*args)
                results[fid] = err
                bar.advance(task)
        else:
            _extract_in_pool(todo, workers, results, lambda: bar.advance(task))
    for fid, *_ in todo:  # report in groundtruth order
        err = results.get(fid)
        (report.errors.append(err) if err else report.decoded.append(fid))
    if not report.errors:
        import json

        _atomic_write_bytes(record_path, (json.dumps(extraction_record(ldr_extraction), indent=1,
                                                     sort_keys=True) + "\n").encode())
    report.problems = verify_scene(scene)
    report.seconds = time.perf_counter() - t0
    return report


def _read_dataset_size(scene: Path, problems: list[str]) -> tuple[int, int] | None:
    """(width, height) from ``my_dataset.yaml``, or None with the problem appended."""
    import yaml

    path = scene / "my_dataset.yaml"
    if not path.is_file():
        problems.append(f"{path}: missing (needs width and height)")
        return None
    try:
        meta = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        problems.append(f"{path}: not valid YAML ({str(exc).splitlines()[0]})")
        return None
    size = []
    for key in ("width", "height"):
        value = meta.get(key) if isinstance(meta, dict) else None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0 or value != int(value):
            problems.append(f"{path}: key '{key}' must be a positive integer, got {value!r}")
            return None
        size.append(int(value))
    return size[0], size[1]


def _check_png(path: Path, dtype, label: str) -> tuple[tuple[int, int] | None, str | None]:
    """Read one stream PNG unchanged → ((width, height) or None, problem or None)."""
    if not path.is_file():
        return None, f"{path}: missing in {label}/"
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        return None, f"{path}: unreadable PNG"
    size = (img.shape[1], img.shape[0])
    if img.dtype != dtype:
        return size, f"{path}: dtype {img.dtype}, expected {np.dtype(dtype).name} in {label}/"
    if img.ndim != 3 or img.shape[2] != 3:
        channels = 1 if img.ndim == 2 else img.shape[2]
        return size, f"{path}: {channels} channel(s), expected 3 (RGB) in {label}/"
    return size, None


def verify_scene(scene_dir) -> list[str]:
    """Problems of an extracted scene, each naming its file; an empty list means verified.

    Every frame in ``groundtruth.txt`` must have ``hdr/<id>.png`` (uint16, 3 channels) and ``ldr/<id>.png``
    (uint8, 3 channels), both readable with ``cv2.IMREAD_UNCHANGED``, of the same size, matching
    ``my_dataset.yaml`` width × height. Raises ``FileNotFoundError`` / ``ValueError`` for a missing scene
    folder or a missing or malformed ``groundtruth.txt``.
    """
    scene = Path(scene_dir)
    ids = _scene_frame_ids(scene)
    problems: list[str] = []
    expected = _read_dataset_size(scene, problems)

    def check(fid: str) -> list[str]:
        _, hdr_p, ldr_p = _frame_paths(scene, fid)
        out = []
        hdr_size, p = _check_png(hdr_p, np.uint16, "hdr")
        out += [p] if p else []
        ldr_size, p = _check_png(ldr_p, np.uint8, "ldr")
        out += [p] if p else []
        if hdr_size and ldr_size and hdr_size != ldr_size:
            out.append(f"{ldr_p}: size {ldr_size[0]}×{ldr_size[1]} differs from {hdr_p} "
                       f"({hdr_size[0]}×{hdr_size[1]})")
        for pth, size in ((hdr_p, hdr_size), (ldr_p, ldr_size)):
            if expected and size and size != expected:
                out.append(f"{pth}: size {size[0]}×{size[1]}, expected {expected[0]}×{expected[1]} "
                           f"(my_dataset.yaml width × height)")
        return out

    # PNG decoding releases the GIL: threads are enough to use the cores.
    with cf.ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 1)) as pool:
        for found in pool.map(check, ids):
            problems.extend(found)
    return problems
