"""Trajectory metrics with evo: ATE (APE of the translation part) and translation RPE.

Paper, Experiments ("Metrics") and supplementary "Evaluation details"; ``../shared/DESIGN.md``, "Evaluation".
ATE is the RMSE of ``|t_gt,i − (S·T_est,i).t|`` after Umeyama alignment ``S`` of the estimate onto the
ground truth: SE(3) for RGB-D (no scale), Sim(3) for monocular estimates, or none. The file-level variant
reproduces ``evo_ape tum GT EST -a`` (nearest-timestamp association within 0.01 s, then SE(3) alignment).

Poses are camera-to-world ``(N, 4, 4)``; results are in centimetres except ``sse`` (m², as evo defines it).
"""
from __future__ import annotations

import copy
import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal, Sequence

import numpy as np

log = logging.getLogger(__name__)

Align = Literal["se3", "sim3", "none"]
ALIGN_CHOICES = ("se3", "sim3", "none")
TrajFormat = Literal["tum", "rawslam"]
FORMAT_CHOICES = ("tum", "rawslam")


@dataclass(frozen=True)
class AteResult:
    """evo's APE statistics of the translation part, in cm (``sse`` in m², as evo reports it)."""

    rmse_cm: float
    mean_cm: float
    median_cm: float
    std_cm: float
    min_cm: float
    max_cm: float
    sse: float
    n: int
    align: str
    correct_scale: bool

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class RpeResult:
    """evo's translation RPE statistics (frame delta ``delta``), in cm."""

    rmse_cm: float
    mean_cm: float
    median_cm: float
    std_cm: float
    min_cm: float
    max_cm: float
    n_pairs: int
    delta: int


def _align_flags(align: str) -> tuple[bool, bool]:
    """``align`` name → evo's ``(align, correct_scale)``."""
    if align not in ALIGN_CHOICES:
        raise ValueError(f"align: expected one of {ALIGN_CHOICES}, got {align!r}")
    return align != "none", align == "sim3"


def _as_poses(name: str, poses: np.ndarray) -> np.ndarray:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ValueError(f"{name}: expected (N, 4, 4) camera-to-world poses, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: poses contain non-finite values")
    return arr


def _to_evo(poses: np.ndarray, timestamps: np.ndarray | None):
    from evo.core.trajectory import PosePath3D, PoseTrajectory3D

    if timestamps is None:
        return PosePath3D(poses_se3=list(poses))
    return PoseTrajectory3D(poses_se3=list(poses), timestamps=np.asarray(timestamps, dtype=np.float64))


def _ape_on(traj_ref, traj_est, align: str) -> AteResult:
    """APE (translation part) of two already associated evo trajectories; neither is modified."""
    from evo import main_ape
    from evo.core.metrics import PoseRelation

    do_align, scale = _align_flags(align)
    if traj_ref.num_poses != traj_est.num_poses:
        raise ValueError(f"ATE needs associated trajectories: {traj_ref.num_poses} vs {traj_est.num_poses} poses")
    # evo aligns traj_est in place: work on copies so callers keep their trajectories.
    ref, est = copy.deepcopy(traj_ref), copy.deepcopy(traj_est)
    res = main_ape.ape(ref, est, PoseRelation.translation_part, align=do_align, correct_scale=scale)
    s = res.stats
    return AteResult(rmse_cm=100.0 * float(s["rmse"]), mean_cm=100.0 * float(s["mean"]),
                     median_cm=100.0 * float(s["median"]), std_cm=100.0 * float(s["std"]),
                     min_cm=100.0 * float(s["min"]), max_cm=100.0 * float(s["max"]), sse=float(s["sse"]),
                     n=int(ref.num_poses), align=align, correct_scale=scale)


def stationary_ate(gt_c2w: np.ndarray, align: Align = "se3") -> AteResult:
    """ATE of an estimate that never moves (``backbone=static``), where evo's Umeyama alignment is undefined
    (rank-deficient covariance). The same objective, min over R, t (and s) of Σ|g_i − (sR·e + t)|², is then
    minimised by putting the point at the GT centroid, so the errors are ``|g_i − mean(g)|``."""
    g = np.asarray(gt_c2w, dtype=np.float64)[:, :3, 3]
    e = np.linalg.norm(g - g.mean(axis=0), axis=1)
    return AteResult(rmse_cm=100.0 * float(np.sqrt(np.mean(e ** 2))), mean_cm=100.0 * float(e.mean()),
                     median_cm=100.0 * float(np.median(e)), std_cm=100.0 * float(e.std()),
                     min_cm=100.0 * float(e.min()), max_cm=100.0 * float(e.max()), sse=float(np.sum(e ** 2)),
                     n=int(len(g)), align=align, correct_scale=align == "sim3")


def ate(gt_c2w: np.ndarray, est_c2w: np.ndarray, timestamps: np.ndarray | None = None, *,
        align: Align = "se3") -> AteResult:
    """Absolute trajectory error of the translation part (evo APE), frames already in correspondence.

    ``ATE = sqrt(mean_i |t_gt,i − (S·T_est,i).t|²)`` with ``S`` the Umeyama alignment of ``est`` onto ``gt``
    (``align``: ``se3`` no scale, the RGB-D protocol; ``sim3`` with scale, monocular; ``none``).
    Paper, Experiments "Metrics". Raises ``ValueError`` for mismatched lengths, non-finite poses, or a
    degenerate alignment (e.g. fewer than 3 non-collinear positions).
    """
    gt = _as_poses("gt_c2w", gt_c2w)
    est = _as_poses("est_c2w", est_c2w)
    if len(gt) != len(est):
        raise ValueError(f"ate: gt has {len(gt)} poses, est has {len(est)}")
    if len(gt) == 0:
        raise ValueError("ate: no poses")
    if timestamps is not None and len(timestamps) != len(gt):
        raise ValueError(f"ate: {len(timestamps)} timestamps for {len(gt)} poses")
    from evo.core.geometry import GeometryException

    if align != "none" and len(gt) >= 2 and np.ptp(est[:, :3, 3], axis=0).max() < 1e-12:
        return stationary_ate(gt, align)
    try:
        return _ape_on(_to_evo(gt, timestamps), _to_evo(est, timestamps), align)
    except GeometryException as exc:
        raise ValueError(f"ate: {align} alignment impossible on {len(gt)} poses ({exc})") from None


def ate_metrics(gt_c2w: np.ndarray, est_c2w: np.ndarray, keyframe_indices: Sequence[int] | None, *,
                align: Align = "se3", reasons: dict[str, str] | None = None) -> dict[str, float]:
    """The contract's ATE metrics (cm): ``ate_rmse_cm`` and ``ate_mean_cm`` over all frames,
    ``ate_rmse_kf_cm`` over the keyframes alone, aligned on the keyframes alone (MonoGS's ``eval_ate``).

    A keyframe ATE that cannot be computed (no keyframes, or too few for the alignment) is absent, never a
    placeholder; its reason goes into ``reasons`` when a dict is passed. The all-frame ATE raises instead.
    """
    gt = _as_poses("gt_c2w", gt_c2w)
    est = _as_poses("est_c2w", est_c2w)
    full = ate(gt, est, align=align)
    out = {"ate_rmse_cm": full.rmse_cm, "ate_mean_cm": full.mean_cm}
    kf = sorted({int(i) for i in (keyframe_indices or [])})
    if kf and (kf[0] < 0 or kf[-1] >= len(gt)):
        raise ValueError(f"ate_metrics: keyframe index out of range [0, {len(gt)}): {kf[0]}..{kf[-1]}")
    if not kf:
        why = "no keyframes"
    else:
        try:
            out["ate_rmse_kf_cm"] = ate(gt[kf], est[kf], align=align).rmse_cm
            why = None
        except ValueError as exc:
            why = str(exc)
    if why is not None:
        log.warning("ate_rmse_kf_cm not computed: %s", why)
        if reasons is not None:
            reasons["ate_rmse_kf_cm"] = why
    return out


#: ``ate_paper_cm``: each tested system's own upstream ATE protocol → (frames scored, statistic). All align with
#: a rigid SE(3) fit of the estimate onto the GT (Horn's closed form / Umeyama without scale: the same least-
#: squares optimum; RGB-D, so no scale). See :func:`ate_paper`.
PAPER_ATE_PROTOCOLS: dict[str, tuple[str, str]] = {
    # muskie82/MonoGS utils/eval_utils.py::eval_ate → evaluate_evo: the keyframes' poses, evo
    # ``traj_est.align(traj_ref, correct_scale=monocular)``, APE translation part, statistic rmse.
    "monogs": ("keyframes", "rmse"),
    # spla-tam/SplaTAM utils/eval_helpers.py::eval → evaluate_ate: every frame with a finite GT pose, Horn
    # alignment (``align``), and ``trans_error.mean()`` — a mean, printed as "Final Average ATE RMSE".
    "splatam": ("all", "mean"),
    # VladimirYugay/Gaussian-SLAM src/evaluation/evaluate_trajectory.py::evaluate_trajectory: every frame with a
    # finite GT pose, Horn alignment (``align_trajectories``), ``pose_error(...)["rmse"]`` of the aligned poses.
    "gaussian_slam": ("all", "rmse"),
    # ORB-SLAM2 (raulmur/ORB_SLAM2): CameraTrajectory.txt (every frame) scored by the TUM benchmark's
    # evaluate_ate.py (Horn, RMSE); external systems and zero motion follow the same all-frame SE(3) RMSE.
    "orbslam2": ("all", "rmse"),
    "external": ("all", "rmse"),
    "static": ("all", "rmse"),
}
#: Protocol of a backbone not listed (an external system recorded under its own name, e.g. droid_w).
DEFAULT_PAPER_ATE_PROTOCOL = ("all", "rmse")


def ate_paper(gt_c2w: np.ndarray, est_c2w: np.ndarray, keyframe_indices: Sequence[int] | None,
              backbone: str) -> float:
    """``ate_paper_cm``: the ATE (cm) as the run's backbone's own upstream evaluation computes it
    (:data:`PAPER_ATE_PROTOCOLS`, each with its upstream file), so a comparison with published numbers compares
    like with like (the paper keeps "alignment procedures consistent with the tested baselines").

    ``monogs``: keyframes only, aligned on the keyframes, RMSE (= ``ate_rmse_kf_cm``); ``splatam``: all frames,
    mean error; ``gaussian_slam``, ``orbslam2``, ``external``, ``static`` and any other name: all frames, RMSE.
    Raises ``ValueError`` when the protocol's frames cannot be aligned (e.g. fewer than 3 keyframes).
    """
    frames, statistic = PAPER_ATE_PROTOCOLS.get(str(backbone), DEFAULT_PAPER_ATE_PROTOCOL)
    gt = _as_poses("gt_c2w", gt_c2w)
    est = _as_poses("est_c2w", est_c2w)
    if frames == "keyframes":
        kf = sorted({int(i) for i in (keyframe_indices or [])})
        if not kf:
            raise ValueError(f"ate_paper: the {backbone} protocol scores keyframes and there are none")
        if kf[0] < 0 or kf[-1] >= len(gt):
            raise ValueError(f"ate_paper: keyframe index out of range [0, {len(gt)}): {kf[0]}..{kf[-1]}")
        gt, est = gt[kf], est[kf]
    res = ate(gt, est, align="se3")
    return res.rmse_cm if statistic == "rmse" else res.mean_cm


def rpe(gt_c2w: np.ndarray, est_c2w: np.ndarray, *, delta: int = 1, align: Align = "none") -> RpeResult:
    """Relative pose error of the translation part between frames ``i`` and ``i + delta`` (evo RPE).

    ``RPE_i = |(T_gt,i⁻¹ T_gt,i+δ)⁻¹ (T_est,i⁻¹ T_est,i+δ)|.t``; an extra beside ATE (``rpe_rmse_cm``).
    Alignment does not change RPE under SE(3); ``sim3`` matters for monocular scale.
    """
    from evo import main_rpe
    from evo.core.metrics import PoseRelation, Unit

    gt = _as_poses("gt_c2w", gt_c2w)
    est = _as_poses("est_c2w", est_c2w)
    if len(gt) != len(est):
        raise ValueError(f"rpe: gt has {len(gt)} poses, est has {len(est)}")
    if len(gt) <= delta:
        raise ValueError(f"rpe: needs more than delta={delta} poses, got {len(gt)}")
    do_align, scale = _align_flags(align)
    res = main_rpe.rpe(_to_evo(gt, None), _to_evo(est, None), PoseRelation.translation_part, delta=delta,
                       delta_unit=Unit.frames, all_pairs=False, align=do_align, correct_scale=scale)
    s = res.stats
    return RpeResult(rmse_cm=100.0 * float(s["rmse"]), mean_cm=100.0 * float(s["mean"]),
                     median_cm=100.0 * float(s["median"]), std_cm=100.0 * float(s["std"]),
                     min_cm=100.0 * float(s["min"]), max_cm=100.0 * float(s["max"]),
                     n_pairs=len(res.np_arrays["error_array"]), delta=delta)


def path_length_m(c2w: np.ndarray) -> float:
    """Length of the camera path: sum of the distances between consecutive positions (m)."""
    t = _as_poses("c2w", c2w)[:, :3, 3]
    return float(np.linalg.norm(np.diff(t, axis=0), axis=1).sum()) if len(t) > 1 else 0.0


def read_trajectory(path: str | Path, fmt: TrajFormat = "tum"):
    """Read a trajectory file into an evo ``PoseTrajectory3D`` (timestamps in s).

    ``tum``: evo's own reader (so results match ``evo_ape tum`` bit for bit). ``rawslam``: the scene's
    ``groundtruth.txt`` (``frame_id timestamp_ms x y z rot_x rot_y rot_z``). Raises ``FileNotFoundError`` /
    ``ValueError`` whose message names the file (and the line where known).
    """
    from evo.core.trajectory import PoseTrajectory3D

    path = Path(path)
    if fmt not in FORMAT_CHOICES:
        raise ValueError(f"format: expected one of {FORMAT_CHOICES}, got {fmt!r}")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: trajectory file not found")
    if fmt == "rawslam":
        from rawslam_exp.data.poses import read_rawslam_groundtruth

        _, ts, c2w = read_rawslam_groundtruth(path)
        return PoseTrajectory3D(poses_se3=list(c2w), timestamps=ts)
    from evo.tools.file_interface import FileInterfaceException, read_tum_trajectory_file

    try:
        traj = read_tum_trajectory_file(str(path))
    except (FileInterfaceException, ValueError, IndexError) as exc:
        # evo's message names neither file nor line; our strict reader does.
        from rawslam_exp.data.poses import read_tum_trajectory

        try:
            read_tum_trajectory(path)
        except ValueError as exc2:
            msg = str(exc2)
            raise ValueError(msg if str(path) in msg else f"{path}: {msg}") from None
        raise ValueError(f"{path}: {exc}") from None
    if not np.isfinite(traj.poses_se3).all() or not np.isfinite(traj.timestamps).all():
        raise ValueError(f"{path}: non-finite values in the trajectory")
    return traj


def ate_from_files(gt_path: str | Path, est_path: str | Path, *, gt_format: TrajFormat = "tum",
                   est_format: TrajFormat | None = None, align: Align = "se3",
                   t_max_diff: float = 0.01) -> AteResult:
    """ATE between two trajectory files; with the defaults it equals ``evo_ape tum GT EST -a``.

    Poses are associated by nearest timestamp within ``t_max_diff`` seconds
    (``evo.core.sync.associate_trajectories``, evo_ape's default 0.01 s), then aligned and scored by ``ate``'s
    rule. ``est_format`` defaults to ``gt_format``.
    """
    from evo.core import sync
    from evo.core.geometry import GeometryException

    _align_flags(align)
    ref = read_trajectory(gt_path, gt_format)
    est = read_trajectory(est_path, est_format or gt_format)
    try:
        ref, est = sync.associate_trajectories(ref, est, max_diff=t_max_diff)
    except sync.SyncException as exc:
        raise ValueError(f"{gt_path} / {est_path}: no timestamps associate within {t_max_diff} s ({exc})") from None
    try:
        return _ape_on(ref, est, align)
    except GeometryException as exc:
        raise ValueError(f"{gt_path} / {est_path}: {align} alignment impossible on {ref.num_poses} "
                         f"associated poses ({exc})") from None
