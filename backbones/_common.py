"""Pieces shared by the SplaTAM-style and Gaussian-SLAM-style backbones (``backbones/splatam.py``,
``backbones/gaussian_slam.py``): frame views, constant-velocity pose initialisation, the "best pose kept"
tracking loop, motion tests, overlap keyframe selection and the run bookkeeping both expose.

Both upstream systems (spla-tam/SplaTAM ``scripts/splatam.py``, VladimirYugay/Gaussian-SLAM
``src/entities/tracker.py``) track the same way: start from a constant-velocity prediction, run a fixed number of
Adam steps on the camera pose alone and return the pose with the lowest loss seen. They differ in what the loss
masks and weights, which the backbones pass in as a closure.

The photometric part of every loss is the HDR module's (``rawslam_exp.hdr.loss``) with the run's ``loss``,
``param``, ``weighting``, ``ssim_term`` and ``bitdepth`` switches, built by :func:`backbones.monogs.photometric_config`;
renders use the bit depth's alpha threshold (``rawslam_exp.config.alpha_threshold_for_bits``).
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable, Iterable

import numpy as np
import torch

from backbones import Backbone, BackboneResult, BackboneStopped
from backbones.monogs import MonoGSBackbone, View, _s, photometric_config
from rawslam_exp.config import alpha_threshold_for_bits
from rawslam_exp.data.frame import Frame
from rawslam_exp.engine.gaussians import GaussianMap, MapLearningRates, backproject_pixels
from rawslam_exp.engine.render import RenderOutput, rasterize
from rawslam_exp.hdr.color import make_color_param
from rawslam_exp.hdr.loss import rgb_boundary_mask, tracking_pixel_weights


# ------------------------------------------------------------------------------------------------ geometry
def constant_velocity_w2c(w2c_prev: np.ndarray, w2c_prev2: np.ndarray) -> np.ndarray:
    """Constant-velocity prediction: repeat the last relative motion, ``w2c_t = (w2c_{t-1} w2c_{t-2}⁻¹) w2c_{t-1}``.

    SplaTAM (``initialize_camera_pose``, ``forward_prop``) extrapolates quaternion and translation linearly;
    Gaussian-SLAM (``interpolate_poses``, ``const_speed``) repeats the relative transform. For the small
    per-frame motions of a SLAM stream the two agree; the rigid form stays on SE(3).
    """
    delta = w2c_prev @ np.linalg.inv(w2c_prev2)
    out = delta @ w2c_prev
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


def relative_motion(c2w_a: np.ndarray, c2w_b: np.ndarray) -> tuple[float, float]:
    """(rotation angle in degrees, translation distance in metres) between two camera-to-world poses."""
    R = c2w_a[:3, :3].T @ c2w_b[:3, :3]
    cos = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    return math.degrees(math.acos(cos)), float(np.linalg.norm(c2w_a[:3, 3] - c2w_b[:3, 3]))


def exceeds_motion(c2w_a: np.ndarray, c2w_b: np.ndarray, rot_deg: float, trans_m: float) -> bool:
    """Gaussian-SLAM ``exceeds_motion_thresholds``: rotation > ``rot_deg`` or translation > ``trans_m``."""
    angle, dist = relative_motion(c2w_a, c2w_b)
    return angle > rot_deg or dist > trans_m


def overlap_keyframes(depth: torch.Tensor, w2c: torch.Tensor, K: torch.Tensor, keyframes: list["View"], k: int,
                      *, pixels: int, edge: float, rng: np.random.Generator) -> list[int]:
    """SplaTAM ``keyframe_selection_overlap``: back-project ``pixels`` random valid-depth pixels of the current
    frame, project them into every keyframe, keep the keyframes that see any of them (more than ``edge`` px inside
    the border, in front of the camera) and return ``k`` of those, in random order (positions in ``keyframes``)."""
    H, W = depth.shape[-2:]
    d = depth.reshape(H, W)
    valid = torch.nonzero(d > 0)
    if valid.numel() == 0 or not keyframes or k <= 0:
        return []
    pick = torch.as_tensor(rng.integers(0, valid.shape[0], size=int(pixels)), device=valid.device)
    vu = valid[pick]
    v, u = vu[:, 0].to(d.dtype), vu[:, 1].to(d.dtype)
    pts = backproject_pixels(u, v, d[vu[:, 0], vu[:, 1]], K, torch.linalg.inv(w2c))
    seen = []
    for pos, kf in enumerate(keyframes):
        cam = pts @ kf.w2c[:3, :3].T + kf.w2c[:3, 3]
        z = cam[:, 2]
        proj = cam @ K.T
        x, y = proj[:, 0] / (z + 1e-5), proj[:, 1] / (z + 1e-5)
        inside = (x > edge) & (x < W - edge) & (y > edge) & (y < H - edge) & (z > 0)
        if float(inside.to(d.dtype).mean()) > 0.0:
            seen.append(pos)
    return [int(i) for i in rng.permutation(np.asarray(seen, dtype=int))[:k]]


# ------------------------------------------------------------------------------------------------- losses
def weighted_depth_l1(render_depth: torch.Tensor, gt_depth: torch.Tensor, mask: torch.Tensor,
                      weight: torch.Tensor | None = None) -> torch.Tensor:
    """``Σ m·w·|D_R − D_GT| / Σ m`` over the kept pixels ``m`` (GT depth > 0 ∧ ``mask``), ``w`` = 1 when None.

    The per-pixel mean of Gaussian-SLAM's ``(α³·|D_R − D_GT|·mask).sum()`` (``Tracker.compute_losses``): the same
    normalisation as the weighted photometric term of ``rawslam_exp.hdr.loss``, so the two stay comparable.
    """
    gt = gt_depth.reshape(-1)
    m = (mask.reshape(-1).to(torch.bool) & (gt > 0)).to(gt.dtype)
    r = torch.abs(render_depth.reshape(-1) - gt)
    if weight is not None:
        r = r * weight.reshape(-1)
    return (r * m).sum() / m.sum().clamp_min(1.0)


def track_keep_best(view: View, optimizer: torch.optim.Optimizer, iters: int,
                    objective: Callable[[torch.Tensor], tuple[torch.Tensor, dict]]) -> dict:
    """Adam on the pose increment for ``iters`` steps; the pose with the lowest loss is kept.

    SplaTAM (``rgbd_slam``, ``candidate_cam_unnorm_rot``) and Gaussian-SLAM (``Tracker.track``, ``best_w2c``) both
    keep the lowest-loss candidate. Upstream stores the pose *after* the step that followed the loss evaluation;
    here the stored pose is the one the loss was evaluated at, so the returned pose's loss is the reported
    minimum (≤ the last iteration's). ``objective(w2c)`` → (loss, stats). Returns the stats of the kept pose plus
    ``loss`` (its loss), ``last_loss`` and ``iters``.
    """
    best, best_stats, last = math.inf, {}, None
    best_w2c = view.w2c.detach().clone()
    best_ab = (view.a.detach().clone(), view.b.detach().clone())
    for _ in range(iters):
        loss, stats = objective(view.posed_w2c())
        if not torch.isfinite(loss):
            raise BackboneStopped(f"non-finite tracking loss at frame {view.index}")
        value = float(loss.detach())
        if value < best:
            # the increment is zero here (folded after every step), so view.w2c is the evaluated pose
            best, best_stats = value, stats
            best_w2c = view.w2c.detach().clone()
            best_ab = (view.a.detach().clone(), view.b.detach().clone())
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        view.fold_increment()
        last = value
    with torch.no_grad():
        view.w2c.copy_(best_w2c)
        view.a.copy_(best_ab[0])
        view.b.copy_(best_ab[1])
    if not bool(torch.isfinite(view.w2c).all()):
        raise BackboneStopped(f"non-finite pose at frame {view.index}")
    return {**best_stats, "loss": None if last is None else best, "last_loss": last, "iters": iters}


# -------------------------------------------------------------------------------------------- base class
class GaussianBackboneBase(Backbone):
    """Engine plumbing and run bookkeeping of the two backbones (not a backbone by itself).

    Subclasses set ``self.maps`` access through :meth:`_map_for` and implement ``process``.
    """

    def __init__(self, cfg, scene_info, seed):
        super().__init__(cfg, scene_info, seed)
        self.bb = cfg.backbone
        self.device = torch.device(_s(cfg.engine.device))
        self.dtype = torch.float64 if _s(cfg.engine.dtype) == "float64" else torch.float32
        self.impl = _s(cfg.engine.rasterizer)
        self.alpha_threshold = alpha_threshold_for_bits(int(cfg.bitdepth.bits))
        self.pcfg = photometric_config(cfg)
        self.K = scene_info.K.to(self.device, self.dtype)
        self.W, self.H = scene_info.width, scene_info.height
        self.gen = torch.Generator(device="cpu").manual_seed(int(seed))
        self.rng = np.random.default_rng(int(seed))
        torch.manual_seed(int(seed))
        self.iteration_scale = float(cfg.engine.get("iteration_scale", 1.0))
        self.exposure = bool(self.bb.tracking.exposure)
        self.est_w2c: dict[int, np.ndarray] = {}
        self.frame_order: list[int] = []
        self.kf_indices: list[int] = []
        self.tracking_s = 0.0
        self.mapping_s = 0.0
        self.log: list[dict[str, Any]] = []
        self.early_stop: str | None = None

    # ---------------------------------------------------------------------------------------------- helpers
    def _iters(self, n) -> int:
        """An iteration count scaled by ``engine.iteration_scale`` (debug=smoke), never below 1 unless 0."""
        n = int(n)
        return 0 if n == 0 else max(1, int(round(n * self.iteration_scale)))

    def _new_map(self, isotropic: bool, lrs: MapLearningRates) -> GaussianMap:
        color_param = make_color_param(_s(self.cfg.param.name), **MonoGSBackbone._color_param_kwargs(self.cfg))
        return GaussianMap(color_param, device=self.device, dtype=self.dtype, isotropic=isotropic, lrs=lrs)

    @staticmethod
    def _lrs(mcfg) -> MapLearningRates:
        """Map learning rates from ``backbone.mapping.lr_*`` (no spatial scaling: both upstreams use raw rates)."""
        return MapLearningRates(means=float(mcfg.lr_means), log_scales=float(mcfg.lr_log_scales),
                                quats=float(mcfg.lr_quats), opacity_logits=float(mcfg.lr_opacity),
                                spatial_lr_scale=1.0)

    def _render(self, gmap: GaussianMap, w2c: torch.Tensor, acts: dict | None = None) -> RenderOutput:
        acts = acts if acts is not None else gmap.activated()
        return rasterize(acts["means"], acts["quats"], acts["scales"], acts["opacities"], acts["colors"],
                         w2c, self.K, self.W, self.H, alpha_threshold=self.alpha_threshold, impl=self.impl)

    def _view(self, frame: Frame, w2c: torch.Tensor) -> View:
        """A frame's pose increment (trainable) and exposure affine (trainable only with ``tracking.exposure``)."""
        leaf = lambda n, grad: torch.zeros(n, dtype=self.dtype, device=self.device, requires_grad=grad)  # noqa: E731
        image = frame.image.to(self.device, self.dtype)
        return View(index=frame.index, w2c=w2c.clone(), rot=leaf(3, True), trans=leaf(3, True),
                    a=leaf(1, self.exposure), b=leaf(1, self.exposure), image=image,
                    depth=frame.depth.to(self.device, self.dtype).reshape(self.H, self.W),
                    rgb_mask=rgb_boundary_mask(image, self.pcfg.rgb_boundary_threshold))

    def _pose_optimizer(self, view: View) -> torch.optim.Adam:
        tr = self.bb.tracking
        groups = [{"params": [view.rot], "lr": float(tr.lr_rot)}, {"params": [view.trans], "lr": float(tr.lr_trans)}]
        if self.exposure:
            groups += [{"params": [view.a], "lr": float(tr.lr_exposure)}, {"params": [view.b], "lr": float(tr.lr_exposure)}]
        return torch.optim.Adam(groups)

    def _base_pixel_weights(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Mask and weight of the ``weighting`` switch for one GT frame.

        ``weighting=scharr``: the paper's soft weight and RGB boundary mask (``tracking_pixel_weights``).
        ``weighting=none``: the backbone's own tracking, which has no image mask (neither SplaTAM nor Gaussian-SLAM
        uses MonoGS's edge or boundary masks) — unless ``backbone.tracking.monogs_masks`` asks for MonoGS's.
        """
        if self.pcfg.weighting == "none" and not bool(self.bb.tracking.monogs_masks):
            return torch.ones((1, self.H, self.W), dtype=torch.bool, device=self.device), None
        return tracking_pixel_weights(image, self.pcfg)

    def _start_pose(self, index: int) -> torch.Tensor:
        """Constant-velocity prediction from the last two estimates (the previous pose after one frame)."""
        prev = self.frame_order[-1]
        w2c = self.est_w2c[prev]
        if bool(self.bb.tracking.const_velocity) and len(self.frame_order) >= 2:
            w2c = constant_velocity_w2c(w2c, self.est_w2c[self.frame_order[-2]])
        return torch.as_tensor(w2c, dtype=self.dtype, device=self.device)

    def _record(self, view: View, row: dict, t_start: float, mapping_before: float, n_gaussians: int) -> dict:
        """Store the frame's pose, finish its log row and stop the run on a non-finite state."""
        self.est_w2c[view.index] = view.w2c.detach().cpu().double().numpy()
        if view.index not in self.frame_order:
            self.frame_order.append(view.index)
        if not all(m.is_finite() for m in self._maps()):
            raise BackboneStopped(f"non-finite map state after frame {view.index}")
        if not np.isfinite(self.est_w2c[view.index]).all():
            raise BackboneStopped(f"non-finite pose at frame {view.index}")
        row = {k: v for k, v in row.items() if v is not None}
        row.update(exposure_a=float(view.a.detach()), exposure_b=float(view.b.detach()), n_gaussians=n_gaussians,
                   n_keyframes=len(self.kf_indices), mapping_ms=(self.mapping_s - mapping_before) * 1e3,
                   ms=(time.perf_counter() - t_start) * 1e3)
        self.log.append(row)
        return row

    def _check_size(self, gmap: GaussianMap) -> None:
        limit = int(self.bb.map.max_gaussians)
        if len(gmap) > limit:
            raise BackboneStopped(f"map exploded: {len(gmap)} Gaussians > backbone.map.max_gaussians = {limit}")

    # ----------------------------------------------------------------------------------------- subclass API
    def _maps(self) -> list[GaussianMap]:
        raise NotImplementedError

    def _map_for(self, index: int) -> GaussianMap:
        raise NotImplementedError

    # ------------------------------------------------------------------------------------------------ public
    def poison_map(self) -> None:
        with torch.no_grad():
            self._map_for(self.frame_order[-1] if self.frame_order else 0).means[0, 0] = float("nan")

    @torch.no_grad()
    def render(self, index: int) -> dict[str, np.ndarray]:
        """The final map at frame ``index``'s estimated pose, without the exposure affine (evaluation)."""
        w2c = torch.as_tensor(self.est_w2c[index], dtype=self.dtype, device=self.device)
        out = self._render(self._map_for(index), w2c)
        return {"color": out.color.float().cpu().numpy(),
                "depth": out.depth.float().cpu().numpy().reshape(self.H, self.W)}

    def _extra(self) -> dict[str, Any]:
        return {}

    def result(self, render_indices: Iterable[int] | Callable[[list[int]], Iterable[int]] = ()) -> BackboneResult:
        if callable(render_indices):
            render_indices = render_indices(list(self.kf_indices))
        est = np.stack([np.linalg.inv(self.est_w2c[i]) for i in self.frame_order]) if self.frame_order \
            else np.zeros((0, 4, 4))
        finite = bool(np.isfinite(est).all()) and all(m.is_finite() for m in self._maps())
        renders = {}
        if finite and self.frame_order:
            renders = {int(i): self.render(int(i)) for i in render_indices if int(i) in self.est_w2c}
        return BackboneResult(est_c2w=est, frame_indices=list(self.frame_order), keyframes=list(self.kf_indices),
                              renders=renders, n_gaussians=sum(len(m) for m in self._maps()),
                              tracking_s=self.tracking_s, mapping_s=self.mapping_s, frame_log=self.log,
                              early_stop_reason=self.early_stop, finite=finite, extra=self._extra())
