"""Pose conventions and trajectory files.

RawSLAM ``groundtruth.txt``: ``frame_id timestamp_ms x y z rot_x rot_y rot_z`` (metres, Euler degrees,
``scipy Rotation.from_euler("xyz", …)``, i.e. extrinsic x, y, z). Poses are camera-to-world.
TUM files: ``timestamp tx ty tz qx qy qz qw`` (qw last).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation


def euler_to_c2w(xyz: np.ndarray, euler_deg: np.ndarray) -> np.ndarray:
    """(N, 3) positions and (N, 3) extrinsic-xyz Euler degrees → (N, 4, 4) camera-to-world."""
    xyz = np.atleast_2d(np.asarray(xyz, dtype=np.float64))
    euler_deg = np.atleast_2d(np.asarray(euler_deg, dtype=np.float64))
    T = np.tile(np.eye(4), (len(xyz), 1, 1))
    T[:, :3, :3] = Rotation.from_euler("xyz", euler_deg, degrees=True).as_matrix()
    T[:, :3, 3] = xyz
    return T


def c2w_to_euler(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 4) camera-to-world → positions (N, 3), extrinsic-xyz Euler degrees (N, 3)."""
    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    return T[:, :3, 3].copy(), Rotation.from_matrix(T[:, :3, :3]).as_euler("xyz", degrees=True)


def read_rawslam_groundtruth(path: str | Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Read a RawSLAM ``groundtruth.txt`` → (frame ids as 6-digit stems, timestamps in s, (N, 4, 4) c2w).

    Raises ``ValueError`` naming the file and line for a malformed row, and for a file with no poses.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: groundtruth.txt not found")
    ids, ts, xyz, eul = [], [], [], []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise ValueError(f"{path}:{lineno}: expected 8 columns "
                             f"'frame_id timestamp_ms x y z rot_x rot_y rot_z', got {len(parts)}")
        try:
            vals = [float(p) for p in parts[1:]]
            fid = int(float(parts[0]))
        except ValueError as exc:
            raise ValueError(f"{path}:{lineno}: non-numeric value ({exc})") from None
        ids.append(f"{fid:06d}")
        ts.append(vals[0] / 1000.0)
        xyz.append(vals[1:4])
        eul.append(vals[4:7])
    if not ids:
        raise ValueError(f"{path}: no poses (the file is empty)")
    return ids, np.asarray(ts), euler_to_c2w(np.asarray(xyz), np.asarray(eul))


def write_rawslam_groundtruth(path: str | Path, frame_ids: list[int] | list[str], timestamps_s: np.ndarray,
                              c2w: np.ndarray) -> None:
    """Write poses in the RawSLAM ``groundtruth.txt`` format (inverse of ``read_rawslam_groundtruth``)."""
    xyz, eul = c2w_to_euler(c2w)
    lines = [f"{int(fid)} {t * 1000.0:.3f} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} {e[0]:.9f} {e[1]:.9f} {e[2]:.9f}"
             for fid, t, p, e in zip(frame_ids, timestamps_s, xyz, eul)]
    Path(path).write_text("\n".join(lines) + "\n")


def c2w_to_tum(T: np.ndarray) -> np.ndarray:
    """(N, 4, 4) → (N, 7) ``tx ty tz qx qy qz qw``."""
    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    return np.hstack([T[:, :3, 3], Rotation.from_matrix(T[:, :3, :3]).as_quat()])


def tum_to_c2w(rows: np.ndarray) -> np.ndarray:
    """(N, 7) ``tx ty tz qx qy qz qw`` → (N, 4, 4)."""
    rows = np.atleast_2d(np.asarray(rows, dtype=np.float64))
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(rows[:, 3:7]).as_matrix()
    T[:, :3, 3] = rows[:, :3]
    return T


def write_tum_trajectory(path: str | Path, timestamps_s: np.ndarray, c2w: np.ndarray) -> None:
    """Write a TUM-format trajectory (``timestamp tx ty tz qx qy qz qw``)."""
    rows = c2w_to_tum(c2w)
    lines = [f"{t:.6f} " + " ".join(f"{v:.9f}" for v in r) for t, r in zip(timestamps_s, rows)]
    Path(path).write_text("\n".join(lines) + "\n")


def read_tum_trajectory(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM-format trajectory → (timestamps (N,), c2w (N, 4, 4)); ``#`` lines are comments."""
    path = Path(path)
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise ValueError(f"{path}:{lineno}: expected 8 columns 'timestamp tx ty tz qx qy qz qw', got {len(parts)}")
        rows.append([float(p) for p in parts])
    if not rows:
        raise ValueError(f"{path}: no poses (the file is empty)")
    arr = np.asarray(rows)
    return arr[:, 0], tum_to_c2w(arr[:, 1:])


def nearest_timestamps(query: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each ``query`` timestamp the index of the nearest ``ref`` timestamp (``ref`` in any order; the
    earlier one on a tie) and its distance in s. Callers apply their own tolerance. Empty ``ref``: index -1,
    distance inf."""
    ref = np.asarray(ref, dtype=np.float64)
    query = np.asarray(query, dtype=np.float64)
    if len(ref) == 0:
        return np.full(len(query), -1, dtype=np.int64), np.full(len(query), np.inf)
    order = np.argsort(ref, kind="stable")
    rs = ref[order]
    pos = np.clip(np.searchsorted(rs, query), 1, max(1, len(rs) - 1))
    cand = np.stack([pos - 1, np.minimum(pos, len(rs) - 1)], axis=1)
    dist = np.abs(rs[cand] - query[:, None])
    pick = np.argmin(dist, axis=1)  # first of equals: the earlier timestamp
    rows = np.arange(len(query))
    return order[cand[rows, pick]], dist[rows, pick]


def align_positions_se3(est_xyz: np.ndarray, gt_xyz: np.ndarray) -> np.ndarray:
    """(N, 3) estimated positions rigidly aligned onto (N, 3) GT positions with evo's Umeyama (SE(3), no
    scale), for display; the ATE itself comes from ``rawslam_exp.eval.trajectory``. Returned unchanged when the
    alignment is undefined (fewer than 3 points, or all on a line)."""
    from evo.core.geometry import GeometryException, umeyama_alignment

    est_xyz = np.asarray(est_xyz, dtype=np.float64)
    if len(est_xyz) < 3:
        return est_xyz
    try:
        r, t, _ = umeyama_alignment(est_xyz.T, np.asarray(gt_xyz, dtype=np.float64).T, with_scale=False)
    except GeometryException:
        return est_xyz
    return est_xyz @ r.T + t
