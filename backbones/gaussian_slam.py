"""``backbone=gaussian_slam``: Gaussian-SLAM-style RGB-D SLAM with sub-maps on our engine, with every HDR switch.

Follows VladimirYugay/Gaussian-SLAM (``src/entities/gaussian_slam.py``, ``tracker.py``, ``mapper.py``,
``src/utils/mapper_utils.py``, ``configs/TUM_RGBD/tum_rgbd.yaml``):

- sub-maps: a new, empty sub-map starts when the tracked pose has moved more than 50° or 0.5 m from the first
  frame of the active one (``submap_using_motion_heuristic``, ``exceeds_motion_thresholds``); each sub-map is
  tracked against and optimised on its own keyframes only;
- tracking: constant-speed start (``odometry_type: const_speed``), 200 Adam steps on the pose (rotation 0.002
  on a quaternion, translation 0.01), iterations doubled when the initial loss exceeds 5 × the median of earlier
  frames' (``init_err_ratio``), the lowest-loss pose kept; colour and depth L1 weighted by the rendered alpha³
  (``soft_alpha``), colour masked to valid depth (``mask_invalid_depth``), mixed 0.6 colour (summed over three
  channels) : 0.4 depth (``w_color_loss``);
- mapping every frame (``map_every`` 1) with a fresh Adam (3DGS rates: position 1e-4, scaling 0.005, rotation
  1e-3, opacity 0.05, features 0.0025): a new sub-map is seeded densely (a uniform third of the pixels plus a
  gradient-weighted sixth, ``new_submap_points_num`` / ``new_submap_gradient_points_num`` at 640 × 480), an
  existing one where the rendered alpha < 0.6 or the rendered depth is behind the GT by > 40 × the median error
  (``compute_seeding_mask``), at most ~10 % of the pixels (``new_frame_sample_size``); points at 1.005 × depth,
  anisotropic, scale = RMS distance to the 3 nearest new points, opacity 0.5;
- 100 iterations per mapped frame, 40 % on the current view and the rest spread over the sub-map's other
  keyframes (``compute_opt_views_distribution``); loss colour (0.8 L1 + 0.2 SSIM) + depth L1 + isotropy
  regulariser; Gaussians with opacity < 0.5 pruned halfway and at the end (``pruning_thre``).

Evaluation renders each frame from the sub-map that was active at that frame (the one it was mapped into), as
Gaussian-SLAM renders its sub-maps; ``n_gaussians`` is the total over sub-maps. Every frame is a keyframe
(``map_every`` 1), so the rendering metrics use every 5th frame (MonoGS's protocol skips keyframes and would
score none).

Through the HDR module: photometric terms from ``rawslam_exp.hdr.loss`` (``loss``, ``ssim_term``, ``bitdepth``,
``weighting``, with alpha³ as the opacity factor), colours from the ``param`` switch, the bit depth's alpha
threshold in every render.

Deviations, on purpose: frame 1 is tracked (upstream takes frames 0 and 1 from the GT; we give a backbone no GT
beyond frame 0); sums divided by the pixel count (``loss.normalize``; ratios kept in ``tracking.alpha`` /
``mapping.alpha``); the
kept pose is the one its loss was evaluated at; the doubling test compares total losses (upstream colour and
depth separately); no Canny edge seeding, no statistical outlier filter, no neighbour-radius test
(``new_points_radius`` 1e-4 m rejects almost nothing), scales from neighbours among the new points only;
no visual-odometry fallback; no exposure affine unless ``tracking.exposure=true``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from backbones import BackboneStopped
from backbones.base import GaussianBackboneBase, View, track_keep_best
from rawslam_exp.data.frame import Frame
from rawslam_exp.engine.camera import c2w_to_w2c, w2c_to_c2w
from rawslam_exp.engine.gaussians import GaussianMap
from rawslam_exp.engine.render import RenderOutput
from rawslam_exp.hdr.fused import photometric_target
from rawslam_exp.hdr.loss import mapping_loss, masked_mean, scharr_gradient_magnitude, tracking_photometric_loss


def relative_motion(c2w_a: np.ndarray, c2w_b: np.ndarray) -> tuple[float, float]:
    """(rotation angle in degrees, translation distance in metres) between two camera-to-world poses."""
    R = c2w_a[:3, :3].T @ c2w_b[:3, :3]
    cos = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    return math.degrees(math.acos(cos)), float(np.linalg.norm(c2w_a[:3, 3] - c2w_b[:3, 3]))


def exceeds_motion(c2w_a: np.ndarray, c2w_b: np.ndarray, rot_deg: float, trans_m: float) -> bool:
    """Gaussian-SLAM ``exceeds_motion_thresholds``: rotation > ``rot_deg`` or translation > ``trans_m``."""
    angle, dist = relative_motion(c2w_a, c2w_b)
    return angle > rot_deg or dist > trans_m


def weighted_depth_l1(render_depth: torch.Tensor, gt_depth: torch.Tensor, mask: torch.Tensor,
                      weight: torch.Tensor | None = None, normalize: str = "all_pixels") -> torch.Tensor:
    """``Σ m·w·|D_R − D_GT|`` over the kept pixels ``m`` (GT depth > 0 ∧ ``mask``), ``w`` = 1 when None, divided
    by all pixels or by the kept ones (``loss.normalize``, :func:`rawslam_exp.hdr.loss.masked_mean`).

    Gaussian-SLAM's ``(α³·|D_R − D_GT|·mask).sum()`` (``Tracker.compute_losses``) up to a constant with
    ``all_pixels``: the same normalisation as the weighted photometric term, so the two stay comparable.
    """
    gt = gt_depth.reshape(1, -1)
    m = mask.reshape(1, -1).to(torch.bool) & (gt > 0)
    r = torch.abs(render_depth.reshape(1, -1) - gt)
    if weight is not None:
        r = r * weight.reshape(1, -1)
    return masked_mean(r[None], m[None], normalize)


def view_distribution(n_views: int, current_share: float) -> np.ndarray:
    """Gaussian-SLAM ``compute_opt_views_distribution``: the current view (position 0) gets ``current_share`` of
    the draws, the other keyframes share the rest uniformly."""
    if n_views == 1:
        return np.ones(1)
    p = np.full(n_views, (1.0 - current_share) / (n_views - 1))
    p[0] = current_share
    return p / p.sum()


@dataclass
class SubMap:
    id: int
    map: GaussianMap
    first_frame: int
    keyframes: list[View] = field(default_factory=list)


class GaussianSLAMBackbone(GaussianBackboneBase):
    name = "gaussian_slam"

    def __init__(self, cfg, scene_info, seed):
        super().__init__(cfg, scene_info, seed)
        self.submaps: list[SubMap] = []
        self.frame_submap: dict[int, int] = {}
        self.final_losses: list[float] = []

    @property
    def active(self) -> SubMap:
        return self.submaps[-1]

    def _maps(self) -> list[GaussianMap]:
        return [s.map for s in self.submaps]

    def _map_for(self, index: int) -> GaussianMap:
        return self.submaps[self.frame_submap.get(index, len(self.submaps) - 1)].map

    def _refinement_views(self) -> list[tuple[GaussianMap, View]]:
        return [(sub.map, v) for sub in self.submaps for v in sub.keyframes]

    def _start_submap(self, first_frame: int) -> SubMap:
        sub = SubMap(id=len(self.submaps), map=self._new_map(isotropic=False, lrs=self._lrs(self.bb.mapping)),
                     first_frame=first_frame)
        self.submaps.append(sub)
        return sub

    def should_start_submap(self, c2w: np.ndarray) -> bool:
        """Motion since the active sub-map's first frame above ``submaps.rot_deg`` or ``submaps.trans_m``."""
        first = np.linalg.inv(self.est_w2c[self.active.first_frame])
        return exceeds_motion(c2w, first, float(self.bb.submaps.rot_deg), float(self.bb.submaps.trans_m))

    # ------------------------------------------------------------------------------------------- tracking
    def tracking_objective(self, out: RenderOutput, view: View,
                           base: tuple[torch.Tensor, torch.Tensor | None]) -> tuple[torch.Tensor, dict]:
        """Gaussian-SLAM ``Tracker.compute_losses`` (``soft_alpha``): residuals × alpha³ (not detached, as
        upstream), colour and depth over valid GT depth; ``alpha``·photometric + (1 − ``alpha``)·depth."""
        tr = self.bb.tracking
        weight = out.alpha.reshape(1, self.H, self.W) ** float(tr.alpha_power)
        valid = (view.depth > 0)[None]
        base_mask, w = base
        target = view.target("track", self.pcfg, lambda: photometric_target(view.image, self.pcfg))  # GT half only
        photo, stats = tracking_photometric_loss(out.color, view.image, cfg=self.pcfg, a=view.a, b=view.b,
                                                 opacity=weight, valid=valid, pixel_weights=(base_mask & valid, w),
                                                 target=target)
        l_depth = weighted_depth_l1(out.depth, view.depth, valid, weight, self.pcfg.normalize)
        loss = float(tr.alpha) * photo + (1.0 - float(tr.alpha)) * l_depth
        stats["l_depth"] = float(l_depth.detach())
        stats["mean_alpha_weight"] = float(weight.detach().mean())
        return loss, stats

    def _track(self, view: View) -> dict:
        gmap = self.active.map
        base = self._base_pixel_weights(view.image)
        with torch.no_grad():
            acts = {k: v.detach() for k, v in gmap.activated().items()}
        objective = lambda w2c: self.tracking_objective(self._render(gmap, w2c, acts), view, base)  # noqa: E731
        iters = self._iters(self.bb.tracking.iters)
        with torch.no_grad():
            initial = float(objective(view.w2c)[0])
        doubled = bool(self.final_losses) and \
            initial > float(self.bb.tracking.init_err_ratio) * float(np.median(self.final_losses))
        if doubled:
            iters *= 2
        stats = track_keep_best(view, self._pose_optimizer(view), iters, objective)
        if stats["last_loss"] is not None:  # tracking.iters=0 runs no step
            self.final_losses.append(stats["last_loss"])
        stats.update(initial_loss=initial, doubled=int(doubled))
        return stats

    # -------------------------------------------------------------------------------------------- seeding
    @torch.no_grad()
    def seeding_mask(self, sub: SubMap, view: View) -> torch.Tensor:
        """(H, W) bool: the pixels that get a new Gaussian (valid GT depth only).

        New sub-map: a uniform random ``new_submap_uniform_frac`` of the pixels plus a ``new_submap_gradient_frac``
        drawn with probability ∝ the image gradient (``sample_pixels_based_on_gradient``).
        Existing sub-map: rendered alpha < ``alpha_thre`` or rendered depth behind the GT by more than
        ``depth_error_factor`` × the median error, at most ``new_frame_sample_frac`` of the pixels at random.
        """
        mcfg = self.bb.mapping
        n_pix = self.H * self.W
        valid = view.depth > 0
        chosen = np.zeros(n_pix, dtype=bool)
        if not sub.keyframes:
            n_uni = min(n_pix, int(round(float(mcfg.new_submap_uniform_frac) * n_pix)))
            chosen[self.rng.choice(n_pix, size=n_uni, replace=False)] = True
            grad = scharr_gradient_magnitude(view.image).reshape(-1).double().cpu().numpy()
            n_grad = min(int(np.count_nonzero(grad > 0)), int(round(float(mcfg.new_submap_gradient_frac) * n_pix)))
            if n_grad > 0:
                chosen[self.rng.choice(n_pix, size=n_grad, replace=False, p=grad / grad.sum())] = True
        else:
            out = self._render(sub.map, view.w2c)
            rd = out.depth.reshape(self.H, self.W)
            err = torch.abs(view.depth - rd) * valid
            med = err[valid].median() if bool(valid.any()) else err.new_zeros(())
            behind = (rd > view.depth) & (err > float(mcfg.depth_error_factor) * med)
            cand = ((out.alpha.reshape(self.H, self.W) < float(mcfg.alpha_thre)) | behind) & valid
            ids = torch.nonzero(cand.reshape(-1)).squeeze(1).cpu().numpy()
            limit = int(round(float(mcfg.new_frame_sample_frac) * n_pix))
            if len(ids) > limit:
                ids = self.rng.choice(ids, size=limit, replace=False)
            chosen[ids] = True
        return torch.as_tensor(chosen.reshape(self.H, self.W), device=self.device) & valid

    def _seed(self, sub: SubMap, view: View) -> int:
        mask = self.seeding_mask(sub, view)
        # upstream seeds at 1.005 × depth: just behind the surface, so the new Gaussians do not occlude it
        n = sub.map.add_from_depth(view.image, view.depth * float(self.bb.mapping.depth_push), self.K,
                                   w2c_to_c2w(view.w2c.detach()), downsample=1, mask=mask, sampling="stride",
                                   scale_mode="knn", point_size=1.0, adaptive_point_size=False,
                                   init_opacity=float(self.bb.map.init_opacity), kf_id=view.index)
        self._check_size(sub.map)
        return n

    # -------------------------------------------------------------------------------------------- mapping
    @torch.no_grad()
    def _prune(self, gmap: GaussianMap, opt: torch.optim.Optimizer) -> int:
        drop = gmap.opacities < float(self.bb.mapping.prune_opacity)
        if bool(drop.any()) and bool((~drop).any()):
            return gmap.prune(~drop, optimizer=opt)
        return 0

    def _optimize(self, sub: SubMap, view: View, iters: int) -> int:
        """Gaussian-SLAM ``Mapper.optimize_submap`` over [current view] + the sub-map's keyframes."""
        mcfg = self.bb.mapping
        views = [view] + sub.keyframes
        p = view_distribution(len(views), float(mcfg.current_view_share))
        gmap = sub.map
        opt = gmap.make_optimizer()
        pruned = 0
        for it in range(iters):
            v = views[int(self.rng.choice(len(views), p=p))]
            out = self._render(gmap, v.w2c.detach())
            target = v.target("map", self.pcfg, lambda: photometric_target(  # noqa: B023
                v.image, self.pcfg, mask=(v.depth > 0)[None], ssim_mask=(v.depth > 0)[None]))
            loss, _ = mapping_loss(out.color, out.depth, v.image, v.depth, cfg=self.pcfg, a=v.a.detach(),
                                   b=v.b.detach(), isotropy=gmap.isotropy_loss(), target=target)
            if not torch.isfinite(loss):
                raise BackboneStopped(f"non-finite mapping loss at frame {view.index}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if it == iters // 2:
                pruned += self._prune(gmap, opt)
        return pruned + self._prune(gmap, opt)

    # --------------------------------------------------------------------------------------------- public
    def process(self, frame: Frame) -> dict[str, Any]:
        t_start = time.perf_counter()
        mapping_before = self.mapping_s
        row: dict[str, Any] = {"frame": frame.index}
        if not self.submaps:
            view = self._view(frame, c2w_to_w2c(frame.pose_c2w.to(self.device, self.dtype)))  # anchored at GT
            self.est_w2c[frame.index] = view.w2c.detach().cpu().double().numpy()
            self._start_submap(frame.index)
            row.update(iters=0)
        else:
            view = self._view(frame, self._start_pose(frame.index))
            t0 = time.perf_counter()
            row.update(self._track(view))
            self.tracking_s += time.perf_counter() - t0
            c2w = np.linalg.inv(view.w2c.detach().cpu().double().numpy())
            if self.should_start_submap(c2w):
                self.est_w2c[frame.index] = np.linalg.inv(c2w)
                self._start_submap(frame.index)
        sub = self.active
        self.frame_submap[frame.index] = sub.id
        new_submap = not sub.keyframes
        is_kf = new_submap or (frame.index - sub.first_frame) % max(1, int(self.bb.mapping.every)) == 0
        n_added = pruned = 0
        if is_kf:
            t0 = time.perf_counter()
            n_added = self._seed(sub, view)
            iters = self.bb.mapping.new_submap_iters if new_submap else self.bb.mapping.iters
            pruned = self._optimize(sub, view, self._iters(iters))
            sub.keyframes.append(view)
            self.kf_indices.append(frame.index)
            self.mapping_s += time.perf_counter() - t0
        row.update(keyframe=int(is_kf), submap=sub.id, n_submaps=len(self.submaps), new_submap=int(new_submap),
                   n_added=n_added, n_pruned=pruned)
        return self._record(view, row, t_start, mapping_before, sum(len(m) for m in self._maps()))

    def result(self, render_indices=()):
        """As the base class; with ``mapping.every`` 1 every frame is a keyframe, so MonoGS's protocol (every 5th
        non-keyframe) scores nothing: then every 5th frame is rendered, as Gaussian-SLAM evaluates its
        training frames."""
        if callable(render_indices):
            chosen = list(render_indices(list(self.kf_indices)))
            if not chosen and self.frame_order:
                chosen = list(render_indices([]))
            render_indices = chosen
        return super().result(render_indices)

    def _extra(self) -> dict[str, Any]:
        return {"n_submaps": len(self.submaps),
                "submap_first_frames": [s.first_frame for s in self.submaps]}
