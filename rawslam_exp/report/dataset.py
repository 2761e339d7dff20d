"""The dataset table (paper, supplementary "Overview of our RawSLAM dataset"), measured from scene folders.

A scene folder is any directory under ``--data-root`` (or the root itself) holding ``groundtruth.txt`` (the
release format, DESIGN.md "Scene folder"). Per scene: frames, resolution (``my_dataset.yaml``), duration and GT
path length (``groundtruth.txt``), and the dynamic range of the ``hdr/`` stream in stops (log2 of the 99.9th over
the 0.1st percentile of the positive luminance of up to 8 evenly spaced frames).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd

from rawslam_exp.report.render import MD_DASH, fmt, tex_escape
from rawslam_exp.report.spec import REPORTS_DIR, load_spec

COLUMNS = ["scene", "n_frames", "width", "height", "duration_s", "path_length_m", "dynamic_range_stops",
           "description"]
N_SAMPLE_FRAMES = 8


def default_data_root() -> Path:
    return Path(os.environ.get("RAWSLAM_DATA", "data/rawslam"))


def scene_folders(root: Path | str) -> list[Path]:
    root = Path(root)
    if (root / "groundtruth.txt").is_file():
        return [root]
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / "groundtruth.txt").is_file())


def _frames(folder: Path) -> list[Path]:
    for sub, ext in (("raw", "*.dng"), ("hdr", "*.png"), ("ldr", "*.png")):
        files = sorted((folder / sub).glob(ext))
        if files:
            return files
    return []


def dynamic_range_stops(hdr_files: list[Path], n: int = N_SAMPLE_FRAMES) -> float:
    import cv2

    if not hdr_files:
        return float("nan")
    pick = [hdr_files[i] for i in np.unique(np.linspace(0, len(hdr_files) - 1, min(n, len(hdr_files))).astype(int))]
    lum = []
    for f in pick:
        img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"{f}: not a readable image")
        img = img.astype(np.float64)
        y = img.mean(axis=2) if img.ndim == 3 else img
        lum.append(y[y > 0].ravel())
    vals = np.concatenate(lum) if lum else np.array([])
    if vals.size == 0:
        return float("nan")
    lo, hi = np.percentile(vals, [0.1, 99.9])
    return float(np.log2(hi / lo)) if lo > 0 else float("nan")


def measure_scene(folder: Path) -> dict:
    from rawslam_exp.data.poses import read_rawslam_groundtruth
    from rawslam_exp.data.rawslam import read_dataset_yaml

    _, ts, c2w = read_rawslam_groundtruth(folder / "groundtruth.txt")
    xyz = c2w[:, :3, 3]
    rec = {"scene": folder.name, "n_frames": len(_frames(folder)) or len(ts),
           "duration_s": float(ts[-1] - ts[0]) if len(ts) > 1 else 0.0,
           "path_length_m": float(np.linalg.norm(np.diff(xyz, axis=0), axis=1).sum()) if len(xyz) > 1 else 0.0,
           "dynamic_range_stops": dynamic_range_stops(sorted((folder / "hdr").glob("*.png")))}
    try:
        cam = read_dataset_yaml(folder / "my_dataset.yaml")
        rec["width"], rec["height"] = cam["width"], cam["height"]
    except (FileNotFoundError, ValueError):
        rec["width"] = rec["height"] = np.nan
    return rec


def dataset_frame(data_root: Path | str | None, reports_dir: Path | str = REPORTS_DIR,
                  compare: bool = False) -> tuple[pd.DataFrame, list[str]]:
    spec = load_spec("dataset", reports_dir)
    root = Path(data_root) if data_root else default_data_root()
    folders = scene_folders(root)
    notes = [] if folders else [f"no scene folders (with groundtruth.txt) under {root}"]
    pub = pd.read_csv(spec.published) if spec.published and spec.published.is_file() else None
    order = {s: i for i, s in enumerate(spec.scenes)}
    recs = []
    for f in sorted(folders, key=lambda p: (order.get(p.name, len(order)), p.name)):
        rec = measure_scene(f)
        desc = pub[pub["scene"] == f.name]["description"] if pub is not None else []
        rec["description"] = desc.iloc[0] if len(desc) else ""
        if compare and pub is not None:
            sel = pub[pub["scene"] == f.name]
            rec["n_frames_paper"] = float(sel["n_frames"].iloc[0]) if len(sel) else np.nan
            rec["path_length_m_paper"] = float(sel["path_length_m"].iloc[0]) if len(sel) else np.nan
        recs.append(rec)
    cols = COLUMNS + (["n_frames_paper", "path_length_m_paper"] if compare else [])
    return pd.DataFrame.from_records(recs, columns=cols), notes


_HEAD = {"scene": ("Scene", "Scene"), "n_frames": ("Frames", "Num. of frames"),
         "width": ("Width", "Width"), "height": ("Height", "Height"), "duration_s": ("Duration (s)", "Duration (s)"),
         "path_length_m": ("Traj. length (m)", "Traj. length (m)"),
         "dynamic_range_stops": ("Dynamic range (stops)", "Dynamic range (stops)"),
         "description": ("Description", "Scene description"), "n_frames_paper": ("Frames (paper)", "Frames (paper)"),
         "path_length_m_paper": ("Traj. length (paper)", "Traj. length (paper)")}
_DIGITS = {"duration_s": 1, "path_length_m": 2, "dynamic_range_stops": 1, "path_length_m_paper": 2}


def _cell(col: str, v) -> str:
    if col in ("scene", "description"):
        return str(v)
    if isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v):
        return fmt(float(v), _DIGITS.get(col, 0))
    return ""


def build_dataset_table(data_root, out: Path | str, formats: Iterable[str], *, compare: bool = False,
                        reports_dir: Path | str = REPORTS_DIR) -> list[Path]:
    df, notes = dataset_frame(data_root, reports_dir, compare)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    title = load_spec("dataset", reports_dir).title
    caption = title + "." + "".join(f" {n[0].upper() + n[1:]}." for n in notes)
    written = []
    cols = list(df.columns)
    for f in formats:
        p = out / f"dataset.{f}"
        if f == "csv":
            p.write_text(df.to_csv(index=False, float_format="%.10g"))
        elif f == "md":
            lines = [f"**{title}**", "", "| " + " | ".join(_HEAD[c][0] for c in cols) + " |",
                     "|" + "|".join(":---" if c in ("scene", "description") else "---:" for c in cols) + "|"]
            lines += ["| " + " | ".join(_cell(c, r[c]) or MD_DASH for c in cols) + " |" for _, r in df.iterrows()]
            p.write_text("\n".join(lines + ["", caption, ""]))
        elif f == "tex":
            lines = [r"\begin{table}[t]", r"\centering", r"\footnotesize", r"\caption{" + tex_escape(caption) + "}",
                     r"\label{tab:repro:dataset}", r"\begin{tabular}{l" + "c" * (len(cols) - 2) + "l}", r"\toprule",
                     " & ".join(r"\textbf{" + tex_escape(_HEAD[c][1]) + "}" for c in cols) + r" \\", r"\midrule"]
            lines += [" & ".join(tex_escape(_cell(c, r[c])) or "-" for c in cols) + r" \\" for _, r in df.iterrows()]
            if df.empty:
                lines.append(r"\multicolumn{" + str(len(cols)) + r"}{c}{no scene folders} \\")
            lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}", ""]
            p.write_text("\n".join(lines))
        else:
            continue
        written.append(p)
    return written
