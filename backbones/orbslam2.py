"""``backbone=orbslam2``: an ORB-SLAM2-style sparse RGB-D tracker on OpenCV (the tables' sparse reference).

What it does, per frame (ORB-SLAM2 RGB-D, reduced to what a 160-px stream supports):

1. Grey 8-bit image (:func:`to_gray8`): an 8-bit stream as is; a 16-bit stream mapped *linearly* by a fixed
   white level, ``clip(x / white_level) · 255`` — "Vanilla HDR" for a sparse system. (The LDR gamma curve
   would reproduce the LDR stream exactly and measure nothing.)
2. ORB features (``cv2.ORB_create``); the feature count and patch size scale with the image width from
   ORB-SLAM2's TUM settings at 640 px; a second detection with the lower FAST threshold when too few are
   found (ORB-SLAM2's ``iniThFAST`` / ``minThFAST``). Keypoints with valid depth are back-projected.
3. Tracking against the local map (map points seen by the last ``local_keyframes`` keyframes): matches
   guided by the constant-velocity prediction (projection within ``search_radius_px``), falling back to
   brute-force matching with a ratio test; ``cv2.solvePnPRansac`` from the prediction, then a second,
   tighter search by projection and ``cv2.solvePnPRefineLM`` on the inliers.
4. A keyframe when the inliers on the reference keyframe's map points drop below ``ratio`` of the points
   that keyframe holds (or after ``max_interval`` frames); each keyframe triggers a small local bundle
   adjustment (``scipy.optimize.least_squares``, Huber) over the last ``window`` keyframes' poses and their
   map points, with ORB-SLAM2's RGB-D residual (reprojection + virtual-stereo disparity ``bf/z``).
5. Lost (fewer than ``min_inliers``) → the pose stays the last one; the next frames try relocalisation by
   matching against every keyframe. ``max_lost_frames`` lost frames in a row end the run (BackboneStopped).

Frame poses are stored relative to their reference keyframe and composed with the final keyframe poses in
``result`` (ORB-SLAM2's trajectory output), so a bundle adjustment moves the frames it anchors. Frame 0 is
anchored at its GT pose like the other backbones. No map rendering: ``renders_map = False``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
from scipy.spatial.transform import Rotation

from backbones import Backbone, BackboneResult, BackboneStopped
from rawslam_exp.data.frame import Frame


# --- image and geometry helpers ---------------------------------------------------------------------
def to_gray8(image: np.ndarray, bitdepth: int, white_level: float = 1.0) -> np.ndarray:
    """(3, H, W) normalised image → (H, W) uint8 grey for the feature detector.

    8-bit: the stored 8-bit values (``round(x · 255)``), grey by OpenCV's BT.601 weights as ORB-SLAM2 does.
    16-bit: grey of the linear values, then ``clip(grey / white_level, 0, 1) · 255`` — a linear map by a fixed
    white level (never the LDR curve).
    """
    img = np.asarray(image, dtype=np.float32).transpose(1, 2, 0)
    if int(bitdepth) == 8:
        rgb8 = np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)
        return cv2.cvtColor(rgb8, cv2.COLOR_RGB2GRAY)
    if white_level <= 0:
        raise ValueError(f"backbone.white_level must be > 0, got {white_level}")
    grey = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
    return np.clip(np.rint(np.clip(grey / float(white_level), 0.0, 1.0) * 255.0), 0, 255).astype(np.uint8)


def pose_to_rt(w2c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rvec, _ = cv2.Rodrigues(np.ascontiguousarray(w2c[:3, :3]))
    return rvec.reshape(3, 1), w2c[:3, 3].reshape(3, 1).copy()


def rt_to_pose(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return T


def project(K: np.ndarray, w2c: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (M, 3) → pixels (M, 2) and camera depths (M,)."""
    Xc = X @ w2c[:3, :3].T + w2c[:3, 3]
    z = Xc[:, 2]
    zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
    u = K[0, 0] * Xc[:, 0] / zs + K[0, 2]
    v = K[1, 1] * Xc[:, 1] / zs + K[1, 2]
    return np.stack([u, v], axis=1), z


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, 32) × (N, 32) uint8 descriptors → (M, N) Hamming distances."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)), dtype=np.int32)
    return np.bitwise_count(a[:, None, :] ^ b[None, :, :]).sum(axis=2, dtype=np.int32)


# --- state ------------------------------------------------------------------------------------------
@dataclass
class FrameFeatures:
    uv: np.ndarray  # (N, 2) keypoint pixels
    desc: np.ndarray  # (N, 32) uint8
    depth: np.ndarray  # (N,) metres, 0 invalid


@dataclass
class Keyframe:
    kf_id: int
    frame_index: int
    c2w: np.ndarray
    feats: FrameFeatures
    point_ids: np.ndarray  # (N,) map point of each keypoint, -1 none


@dataclass
class MapPoints:
    """Landmarks: world position, a descriptor, and observations (keyframe id, keypoint index)."""

    xyz: list[np.ndarray] = field(default_factory=list)
    desc: list[np.ndarray] = field(default_factory=list)
    obs: list[dict[int, int]] = field(default_factory=list)

    def add(self, xyz: np.ndarray, desc: np.ndarray, kf_id: int, kp: int) -> int:
        self.xyz.append(np.asarray(xyz, dtype=np.float64))
        self.desc.append(desc)
        self.obs.append({kf_id: kp})
        return len(self.xyz) - 1

    def __len__(self) -> int:
        return len(self.xyz)


class OrbSlam2Backbone(Backbone):
    name = "orbslam2"
    renders_map = False

    def __init__(self, cfg, scene_info, seed):
        super().__init__(cfg, scene_info, seed)
        b = cfg.backbone
        self.b = b
        self.K = np.asarray(scene_info.K, dtype=np.float64)
        self.width, self.height = int(scene_info.width), int(scene_info.height)
        self.bitdepth = int(scene_info.bitdepth)
        self.white_level = float(b.white_level)
        s = self.width / float(b.orb.ref_width)  # ORB-SLAM2's TUM settings are for 640 px
        self.n_features = max(int(b.orb.min_features), int(round(b.orb.n_features * s)))
        patch = max(int(b.orb.min_patch_size), int(round(31 * s)))
        self._orb_args = dict(nfeatures=self.n_features, scaleFactor=float(b.orb.scale_factor),
                              nlevels=int(b.orb.n_levels), edgeThreshold=patch, patchSize=patch,
                              fastThreshold=int(b.orb.ini_fast_threshold))
        self._orb = cv2.ORB_create(**self._orb_args)
        self._orb_low = cv2.ORB_create(**{**self._orb_args, "fastThreshold": int(b.orb.min_fast_threshold)})
        self.bf = float(b.stereo_baseline_m) * self.K[0, 0]  # ORB-SLAM2 RGB-D "mbf": virtual stereo
        self.ba_iters = max(1, int(round(int(b.local_ba.iters) * float(cfg.engine.iteration_scale))))
        cv2.setRNGSeed(int(seed))  # solvePnPRansac samples with OpenCV's RNG: seeded for reproducible runs

        self.keyframes: list[Keyframe] = []
        self.points = MapPoints()
        self.ref_kf: Keyframe | None = None
        self.ref_kf_points = 0
        self._last_c2w: np.ndarray | None = None
        self._velocity = np.eye(4)  # c2w_k = velocity @ c2w_{k-1}
        self._lost = 0
        self._since_kf = 0
        # per processed frame: (reference keyframe id, pose relative to it) → composed in result()
        self._rel: list[tuple[int, np.ndarray]] = []
        self._indices: list[int] = []
        self._log: list[dict[str, Any]] = []
        self._tracking_s = 0.0
        self._mapping_s = 0.0

    # --- features -------------------------------------------------------------------------------------
    def extract(self, frame: Frame) -> tuple[FrameFeatures, np.ndarray]:
        grey = to_gray8(frame.image.detach().cpu().numpy(), self.bitdepth, self.white_level)
        kps, desc = self._orb.detectAndCompute(grey, None)
        if len(kps) < int(self.b.orb.min_features_retry):
            kps, desc = self._orb_low.detectAndCompute(grey, None)
        if desc is None or not kps:
            return FrameFeatures(np.zeros((0, 2)), np.zeros((0, 32), np.uint8), np.zeros(0)), grey
        uv = np.array([k.pt for k in kps], dtype=np.float64)
        d = frame.depth.detach().cpu().numpy()
        ui = np.clip(np.rint(uv[:, 0]).astype(int), 0, d.shape[1] - 1)
        vi = np.clip(np.rint(uv[:, 1]).astype(int), 0, d.shape[0] - 1)
        z = d[vi, ui].astype(np.float64)
        # Corners sit on depth edges, where a coarse depth pixel mixes surfaces: no 3D point where the
        # 3x3 neighbourhood spans more than depth_edge_rel of the depth (or has a hole).
        dd = np.where(d > 0, d, np.nan).astype(np.float32)
        lo = cv2.erode(np.nan_to_num(dd, nan=0.0), np.ones((3, 3), np.uint8))
        hi = cv2.dilate(np.nan_to_num(dd, nan=0.0), np.ones((3, 3), np.uint8))
        edge = (lo[vi, ui] <= 0) | ((hi[vi, ui] - lo[vi, ui]) > float(self.b.depth_edge_rel) * np.maximum(z, 1e-6))
        z[(z <= 0) | (z > float(self.b.max_depth_m)) | ~np.isfinite(z) | edge] = 0.0
        return FrameFeatures(uv, desc, z), grey

    def backproject(self, f: FrameFeatures, c2w: np.ndarray, sel: np.ndarray) -> np.ndarray:
        z = f.depth[sel]
        x = (f.uv[sel, 0] - self.K[0, 2]) * z / self.K[0, 0]
        y = (f.uv[sel, 1] - self.K[1, 2]) * z / self.K[1, 1]
        Xc = np.stack([x, y, z], axis=1)
        return Xc @ c2w[:3, :3].T + c2w[:3, 3]

    # --- matching -------------------------------------------------------------------------------------
    def _local_point_ids(self) -> np.ndarray:
        ids = set()
        for kf in self.keyframes[-int(self.b.local_keyframes):]:
            ids.update(int(p) for p in kf.point_ids if p >= 0)
        return np.array(sorted(ids), dtype=np.int64)

    def match_by_projection(self, f: FrameFeatures, pids: np.ndarray, w2c: np.ndarray, radius: float,
                            max_dist: int) -> tuple[np.ndarray, np.ndarray]:
        """Map points projected with ``w2c``: each takes the best keypoint within ``radius`` px whose
        Hamming distance is below ``max_dist``; one map point per keypoint (the closest descriptor)."""
        if len(pids) == 0 or len(f.uv) == 0:
            return np.zeros(0, int), np.zeros(0, int)
        X = np.asarray([self.points.xyz[p] for p in pids])
        uv, z = project(self.K, w2c, X)
        ok = (z > 0.05) & (uv[:, 0] >= 0) & (uv[:, 0] < self.width) & (uv[:, 1] >= 0) & (uv[:, 1] < self.height)
        if not ok.any():
            return np.zeros(0, int), np.zeros(0, int)
        pids, uv = pids[ok], uv[ok]
        D = hamming(np.asarray([self.points.desc[p] for p in pids]), f.desc).astype(np.float64)
        near = np.linalg.norm(uv[:, None, :] - f.uv[None, :, :], axis=2) <= radius
        D[~near] = np.inf
        return self._mutual_best(D, pids, max_dist)

    def match_brute_force(self, f: FrameFeatures, pids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Descriptor matching without a pose: Lowe's ratio test, one map point per keypoint."""
        if len(pids) < 2 or len(f.uv) == 0:
            return np.zeros(0, int), np.zeros(0, int)
        D = hamming(np.asarray([self.points.desc[p] for p in pids]), f.desc).astype(np.float64)
        part = np.sort(D, axis=0)[:2]  # per keypoint: best and second-best map point
        ratio_ok = part[0] < float(self.b.ratio_test) * part[1]
        D[:, ~ratio_ok] = np.inf
        return self._mutual_best(D, pids, int(self.b.max_descriptor_distance))

    @staticmethod
    def _mutual_best(D: np.ndarray, pids: np.ndarray, max_dist: float) -> tuple[np.ndarray, np.ndarray]:
        if D.size == 0:
            return np.zeros(0, int), np.zeros(0, int)
        best_kp = np.argmin(D, axis=1)
        best_d = D[np.arange(len(D)), best_kp]
        best_pt = np.argmin(D, axis=0)
        rows = np.arange(len(D))
        keep = (best_d <= max_dist) & (best_pt[best_kp] == rows)
        return pids[keep], best_kp[keep]

    # --- pose -----------------------------------------------------------------------------------------
    def solve_pose(self, f: FrameFeatures, pids: np.ndarray, kp: np.ndarray, guess_c2w: np.ndarray | None
                   ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """PnP + RANSAC on matches → (c2w or None, inlier pids, inlier keypoints)."""
        if len(pids) < int(self.b.min_inliers):
            return None, pids[:0], kp[:0]
        obj = np.asarray([self.points.xyz[p] for p in pids], dtype=np.float64)
        img = f.uv[kp].astype(np.float64)
        if guess_c2w is not None:
            rvec, tvec = pose_to_rt(np.linalg.inv(guess_c2w))
            ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, self.K, None, rvec, tvec, useExtrinsicGuess=True,
                                                     iterationsCount=int(self.b.ransac_iters),
                                                     reprojectionError=float(self.b.ransac_px), confidence=0.999)
        else:
            ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, self.K, None, iterationsCount=int(self.b.ransac_iters),
                                                     reprojectionError=float(self.b.ransac_px), confidence=0.999,
                                                     flags=cv2.SOLVEPNP_EPNP)
        if not ok or inl is None or len(inl) < int(self.b.min_inliers):
            return None, pids[:0], kp[:0]
        inl = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        return np.linalg.inv(rt_to_pose(rvec, tvec)), pids[inl], kp[inl]

    def refine(self, f: FrameFeatures, c2w: np.ndarray, local: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ORB-SLAM2's TrackLocalMap: search by projection at the estimated pose, LM refinement, and the
        matches within ``ransac_px`` of their projection are the inliers."""
        pids, kp = self.match_by_projection(f, local, np.linalg.inv(c2w), float(self.b.refine_radius_px),
                                            int(self.b.max_descriptor_distance))
        if len(pids) < int(self.b.min_inliers):
            return c2w, pids[:0], kp[:0]
        obj = np.asarray([self.points.xyz[p] for p in pids], dtype=np.float64)
        img = f.uv[kp].astype(np.float64)
        z = f.depth[kp]
        rvec, tvec = pose_to_rt(np.linalg.inv(c2w))
        for _ in range(2):  # refine, drop outliers, refine again (ORB-SLAM2 runs 4 rounds of this)
            err = self.rgbd_error(rvec, tvec, obj, img, z)
            inl = err <= float(self.b.ransac_px) * 1.5
            if inl.sum() < int(self.b.min_inliers):
                return c2w, pids[:0], kp[:0]
            rvec, tvec = self.refine_pose_rgbd(obj[inl], img[inl], z[inl], rvec, tvec)
        inl = self.rgbd_error(rvec, tvec, obj, img, z) <= float(self.b.ransac_px)
        return np.linalg.inv(rt_to_pose(rvec, tvec)), pids[inl], kp[inl]

    def _rgbd_residual(self, rvec, tvec, obj, img, z) -> np.ndarray:
        """ORB-SLAM2's RGB-D edge: reprojection (u, v) and, where the frame has depth, the virtual right
        image coordinate as the disparity difference ``bf/z_pred − bf/z`` (it pins translation)."""
        R = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]
        Xc = obj @ R.T + np.asarray(tvec, dtype=np.float64).reshape(3)
        zc = np.where(Xc[:, 2] > 1e-3, Xc[:, 2], 1e-3)
        u = self.K[0, 0] * Xc[:, 0] / zc + self.K[0, 2] - img[:, 0]
        v = self.K[1, 1] * Xc[:, 1] / zc + self.K[1, 2] - img[:, 1]
        has = z > 0
        d = np.where(has, self.bf * (1.0 / zc - 1.0 / np.where(has, z, 1.0)), 0.0)
        return np.stack([u, v, d], axis=1)

    def rgbd_error(self, rvec, tvec, obj, img, z) -> np.ndarray:
        return np.linalg.norm(self._rgbd_residual(rvec, tvec, obj, img, z), axis=1)

    def refine_pose_rgbd(self, obj, img, z, rvec, tvec):
        """Pose-only optimisation (ORB-SLAM2 PoseOptimization) on the RGB-D residual, Huber loss."""
        x0 = np.r_[np.ravel(rvec), np.ravel(tvec)]
        sol = least_squares(lambda x: self._rgbd_residual(x[:3], x[3:], obj, img, z).ravel(), x0, loss="huber",
                            f_scale=float(self.b.local_ba.huber_px), max_nfev=20, method="trf")
        x = sol.x if np.isfinite(sol.x).all() else x0
        return x[:3].reshape(3, 1), x[3:].reshape(3, 1)

    def track(self, f: FrameFeatures) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, int]:
        """Track against the local map from the motion-model prediction → (c2w, inlier pids, kps, n_matches)."""
        pred = self._velocity @ self._last_c2w
        local = self._local_point_ids()
        pids, kp = self.match_by_projection(f, local, np.linalg.inv(pred), float(self.b.search_radius_px),
                                            int(self.b.max_descriptor_distance))
        n_matches = len(pids)
        c2w, ip, ik = self.solve_pose(f, pids, kp, pred)
        if c2w is None:  # prediction too far off (sudden motion): match without a pose
            pids, kp = self.match_brute_force(f, local)
            n_matches = len(pids)
            c2w, ip, ik = self.solve_pose(f, pids, kp, self._last_c2w)
        if c2w is None:
            return None, ip, ik, n_matches
        c2w2, ip2, ik2 = self.refine(f, c2w, local)
        if len(ip2) >= len(ip):
            return c2w2, ip2, ik2, max(n_matches, len(ip2))
        return c2w, ip, ik, n_matches

    def relocalise(self, f: FrameFeatures) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, int, Keyframe | None]:
        """Match against every keyframe's map points; the keyframe with the most PnP inliers wins."""
        best = (None, np.zeros(0, int), np.zeros(0, int), 0, None)
        for kf in self.keyframes:
            pids = np.unique(kf.point_ids[kf.point_ids >= 0])
            p, k = self.match_brute_force(f, pids)
            c2w, ip, ik = self.solve_pose(f, p, k, None)
            if c2w is not None and len(ip) > len(best[1]):
                best = (c2w, ip, ik, len(p), kf)
        if best[0] is not None:
            c2w, ip, ik = self.refine(f, best[0], pids_of(best[4]))
            if len(ip) >= int(self.b.min_inliers):
                return c2w, ip, ik, best[3], best[4]
            return best
        return best

    # --- keyframes and local bundle adjustment --------------------------------------------------------
    def add_keyframe(self, frame_index: int, f: FrameFeatures, c2w: np.ndarray, pids: np.ndarray,
                     kp: np.ndarray) -> Keyframe:
        kf = Keyframe(kf_id=len(self.keyframes), frame_index=frame_index, c2w=c2w.copy(), feats=f,
                      point_ids=np.full(len(f.uv), -1, dtype=np.int64))
        for p, k in zip(pids, kp):
            kf.point_ids[k] = p
            self.points.obs[p][kf.kf_id] = int(k)
        new = np.flatnonzero((kf.point_ids < 0) & (f.depth > 0))
        if len(new):
            X = self.backproject(f, c2w, new)
            for k, x in zip(new, X):
                kf.point_ids[k] = self.points.add(x, f.desc[k], kf.kf_id, int(k))
        self.keyframes.append(kf)
        self.set_reference(kf)
        self._since_kf = 0
        return kf

    def set_reference(self, kf: Keyframe) -> None:
        """ORB-SLAM2's nRefMatches: the reference keyframe's map points seen by at least two keyframes
        (fresh single-view points are not yet established); keyframe 0 counts all of its points."""
        self.ref_kf = kf
        pts = [int(p) for p in kf.point_ids if p >= 0]
        shared = sum(1 for p in pts if len(self.points.obs[p]) >= 2)
        self.ref_kf_points = shared if kf.kf_id > 0 else len(pts)

    def local_bundle_adjustment(self) -> None:
        """Poses of the last ``window`` keyframes (the oldest of them, and keyframe 0, fixed) and the map
        points they observe; ORB-SLAM2's RGB-D residual ``(u, v, bf/z)`` under a Huber loss."""
        window = self.keyframes[-int(self.b.local_ba.window):]
        if len(window) < 2:
            return
        free = [kf for kf in window[1:] if kf.kf_id != 0]
        if not free:
            return
        # every keyframe observing a window point constrains it; those outside the window stay fixed
        kf_by_id = {kf.kf_id: kf for kf in self.keyframes}
        pids = sorted({int(p) for kf in window for p in kf.point_ids if p >= 0})
        obs_kf, obs_pt, obs_uv, obs_d = [], [], [], []
        pcol = {p: i for i, p in enumerate(pids)}
        for p in pids:
            for kf_id, k in self.points.obs[p].items():
                kf = kf_by_id.get(kf_id)
                if kf is None:
                    continue
                obs_kf.append(kf_id)
                obs_pt.append(pcol[p])
                obs_uv.append(kf.feats.uv[k])
                obs_d.append(kf.feats.depth[k])
        if not obs_kf:
            return
        free_col = {kf.kf_id: i for i, kf in enumerate(free)}
        n_pose = 6 * len(free)
        x0 = np.zeros(n_pose + 3 * len(pids))
        for kf in free:
            rvec, tvec = pose_to_rt(np.linalg.inv(kf.c2w))
            x0[6 * free_col[kf.kf_id]: 6 * free_col[kf.kf_id] + 6] = np.r_[rvec.ravel(), tvec.ravel()]
        x0[n_pose:] = np.asarray([self.points.xyz[p] for p in pids]).ravel()
        fixed_w2c = {k: np.linalg.inv(kf_by_id[k].c2w) for k in set(obs_kf) if k not in free_col}
        obs_kf = np.asarray(obs_kf)
        obs_pt = np.asarray(obs_pt)
        obs_uv = np.asarray(obs_uv)
        obs_d = np.asarray(obs_d)
        has_d = obs_d > 0
        inv_d = np.where(has_d, 1.0 / np.where(has_d, obs_d, 1.0), 0.0)
        is_free = np.array([k in free_col for k in obs_kf])
        col = np.array([free_col.get(k, -1) for k in obs_kf])
        R_fixed = np.zeros((len(obs_kf), 3, 3))
        t_fixed = np.zeros((len(obs_kf), 3))
        for i, k in enumerate(obs_kf):
            if k in fixed_w2c:
                R_fixed[i], t_fixed[i] = fixed_w2c[k][:3, :3], fixed_w2c[k][:3, 3]
        K, bf = self.K, self.bf

        def residuals(x: np.ndarray) -> np.ndarray:
            poses = x[:n_pose].reshape(-1, 6)
            X = x[n_pose:].reshape(-1, 3)[obs_pt]
            R = R_fixed.copy()
            t = t_fixed.copy()
            if is_free.any():
                pf = poses[col[is_free]]
                R[is_free] = Rotation.from_rotvec(pf[:, :3]).as_matrix()
                t[is_free] = pf[:, 3:]
            Xc = np.einsum("nij,nj->ni", R, X) + t
            z = np.where(Xc[:, 2] > 1e-3, Xc[:, 2], 1e-3)
            u = K[0, 0] * Xc[:, 0] / z + K[0, 2] - obs_uv[:, 0]
            v = K[1, 1] * Xc[:, 1] / z + K[1, 2] - obs_uv[:, 1]
            disp = np.where(has_d, bf * (1.0 / z - inv_d), 0.0)
            return np.concatenate([u, v, disp])

        n_obs = len(obs_kf)
        J = lil_matrix((3 * n_obs, len(x0)), dtype=np.int8)
        rows = np.arange(n_obs)
        for r0 in (0, n_obs, 2 * n_obs):
            for j in range(3):
                J[r0 + rows, n_pose + 3 * obs_pt + j] = 1
            fr = rows[is_free]
            for j in range(6):
                J[r0 + fr, 6 * col[is_free] + j] = 1
        sol = least_squares(residuals, x0, jac_sparsity=J, loss="huber", f_scale=float(self.b.local_ba.huber_px),
                            max_nfev=self.ba_iters, x_scale="jac", method="trf")
        if not np.isfinite(sol.x).all():
            return
        for kf in free:
            c = free_col[kf.kf_id]
            kf.c2w = np.linalg.inv(rt_to_pose(sol.x[6 * c: 6 * c + 3], sol.x[6 * c + 3: 6 * c + 6]))
        X = sol.x[n_pose:].reshape(-1, 3)
        for p, i in pcol.items():
            self.points.xyz[p] = X[i]

    # --- the interface ---------------------------------------------------------------------------------
    def process(self, frame: Frame) -> dict[str, Any]:
        t0 = time.perf_counter()
        f, _ = self.extract(frame)
        row = {"frame": frame.index, "n_features": len(f.uv), "n_matches": 0, "n_inliers": 0, "keyframe": 0,
               "relocalised": 0, "lost": 0}
        mapping = 0.0
        if not self.keyframes:
            # Frame 0 is the world anchor (its GT pose, as the other backbones; never GT beyond it). A first
            # frame without depth cannot map: the next frame with depth starts the map at that same pose.
            if self._last_c2w is None:
                self._last_c2w = frame.pose_c2w.detach().cpu().numpy().astype(np.float64)
            c2w = self._last_c2w
            if int((f.depth > 0).sum()) < int(self.b.min_inliers):
                self._lost += 1
                self._rel.append((-1, c2w))
                self._finish(frame, row, t0, 0.0, lost=True)
                self._stop_if_lost_too_long()
                return row
            self.add_keyframe(frame.index, f, c2w, np.zeros(0, int), np.zeros(0, int))
            self._lost = 0
            self._rel.append((0, np.eye(4)))
            row.update(keyframe=1, n_inliers=self.ref_kf_points)
            return self._finish(frame, row, t0, 0.0)

        c2w = None
        if self._lost == 0:
            c2w, ip, ik, n_matches = self.track(f)
        if c2w is None:
            c2w, ip, ik, n_matches, kf = self.relocalise(f)
            if c2w is not None:
                row["relocalised"] = 1
                self.set_reference(kf)
                self._velocity = np.eye(4)
        row["n_matches"] = int(n_matches)
        if c2w is None:
            self._lost += 1
            self._velocity = np.eye(4)
            self._since_kf += 1
            self._rel.append(self._relative(self._last_c2w))
            self._finish(frame, row, t0, 0.0, lost=True)
            self._stop_if_lost_too_long()
            return row

        row["n_inliers"] = int(len(ip))
        if not row["relocalised"]:
            self._velocity = c2w @ np.linalg.inv(self._last_c2w)
        self._lost = 0
        self._since_kf += 1
        on_ref = int(np.isin(ip, self.ref_kf.point_ids).sum())
        need_kf = (on_ref < float(self.b.keyframes.ratio) * self.ref_kf_points
                   or self._since_kf >= int(self.b.keyframes.max_interval))
        if need_kf and self._since_kf >= int(self.b.keyframes.min_interval) and int((f.depth > 0).sum()) > 0:
            t1 = time.perf_counter()
            kf = self.add_keyframe(frame.index, f, c2w, ip, ik)
            self.local_bundle_adjustment()
            mapping = time.perf_counter() - t1
            c2w = kf.c2w.copy()
            row["keyframe"] = 1
        self._last_c2w = c2w
        self._rel.append(self._relative(c2w))
        return self._finish(frame, row, t0, mapping)

    def _stop_if_lost_too_long(self) -> None:
        # the frame is recorded (at the last pose) before the run ends
        if self._lost >= int(self.b.max_lost_frames):
            raise BackboneStopped(f"orbslam2: tracking lost for {self._lost} frames in a row "
                                  f"(backbone.max_lost_frames={int(self.b.max_lost_frames)})")

    def _relative(self, c2w: np.ndarray) -> tuple[int, np.ndarray]:
        ref = self.ref_kf
        return ref.kf_id, np.linalg.inv(ref.c2w) @ c2w

    def _finish(self, frame: Frame, row: dict, t0: float, mapping_s: float, lost: bool = False) -> dict:
        dt = time.perf_counter() - t0
        self._mapping_s += mapping_s
        self._tracking_s += dt - mapping_s
        row.update(lost=int(lost), n_keyframes=len(self.keyframes), n_map_points=len(self.points),
                   n_gaussians=0, ms=dt * 1e3)
        self._indices.append(frame.index)
        self._log.append(row)
        return row

    def trajectory(self) -> np.ndarray:
        out = []
        for kf_id, rel in self._rel:
            out.append(rel.copy() if kf_id < 0 else self.keyframes[kf_id].c2w @ rel)
        return np.asarray(out) if out else np.zeros((0, 4, 4))

    def result(self, render_indices: Iterable[int] | Callable = ()) -> BackboneResult:
        # no map to render: render_indices is ignored and the rendering metrics are absent
        return BackboneResult(est_c2w=self.trajectory(), frame_indices=list(self._indices),
                              keyframes=[kf.frame_index for kf in self.keyframes], renders={}, n_gaussians=0,
                              tracking_s=self._tracking_s, mapping_s=self._mapping_s, frame_log=self._log,
                              renders_map=False,
                              extra={"n_map_points": len(self.points), "n_features_max": self.n_features})


def pids_of(kf: Keyframe) -> np.ndarray:
    return np.unique(kf.point_ids[kf.point_ids >= 0])
