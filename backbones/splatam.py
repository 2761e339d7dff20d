"""``backbone=splatam``: SplaTAM-style RGB-D Gaussian SLAM on our engine, with every HDR switch.

Follows spla-tam/SplaTAM (``scripts/splatam.py``, ``utils/slam_external.py``, ``utils/keyframe_selection.py``,
``configs/tum/splatam.py``):

- isotropic Gaussians (``GaussianMap(isotropic=True)``), radius = depth / mean focal length
  (``mean_sq_dist_method="projective"``), opacity 0.5 (logit 0), one Gaussian per valid depth pixel;
- frame 0 anchored at its GT pose and seeded from every valid depth pixel;
- tracking: constant-velocity start (``forward_prop``), 200 Adam steps on the pose only (lr 0.002 on the
  quaternion and translation), the lowest-loss pose kept; the loss only sees pixels with valid GT depth and
  rendered silhouette > 0.99 (``use_sil_for_loss``, ``sil_thres``), colour and depth L1 weighted 0.5 : 1
  (upstream sums colour over three channels, so per pixel 1.5 : 1);
- densification before mapping every frame (``map_every`` 1): new Gaussians where the silhouette < 0.5 or the
  rendered depth lies behind the GT by more than 50 × the median depth error (``add_new_gaussians``);
- mapping 30 iterations per frame, each on one view drawn at random from the overlap-selected keyframes
  (``keyframe_selection_overlap``, window 20 − 2), the last keyframe and the current frame, with a fresh Adam
  (SplaTAM mapping rates); loss 0.5 · (0.8 L1 + 0.2 SSIM) + 1 · depth L1, the poses fixed;
- pruning during mapping at iterations 0 and 20: opacity < 0.005 and radius > 0.1 × scene radius
  (``prune_gaussians``, scene radius = max first-frame depth / 2);
- a keyframe every 5th frame (``(t + 1) % keyframe_every == 0``), plus frame 0 and the second-to-last frame.

Through the HDR module: the photometric terms are ``rawslam_exp.hdr.loss``'s (``loss``, ``ssim_term``,
``bitdepth``, ``weighting``; tracking adds the silhouette mask to the weighting's mask), colours are the
``param`` switch's, every render uses the bit depth's alpha threshold.

Deviations, on purpose: losses are sums divided by the pixel count (``loss.normalize=all_pixels``, upstream's
sums up to a constant; the colour : depth ratio is kept through ``tracking.alpha`` / ``mapping.alpha``), or
per-kept-pixel means with ``loss.normalize=kept_pixels`` (which do not reward a pose for seeing fewer pixels
when the best pose is picked); the SSIM term is the module's ½(1 − SSIM) on tonemapped
images; the kept pose is the one the lowest loss was evaluated at (upstream keeps the pose after that step);
``weighting=none`` adds no image mask (SplaTAM has none; ``tracking.monogs_masks=true`` adds MonoGS's); no
exposure affine unless ``tracking.exposure=true`` (SplaTAM has none; a, b stay 0 and are logged as such).
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from backbones import BackboneStopped
from backbones.base import GaussianBackboneBase, View, track_keep_best
from rawslam_exp.data.frame import Frame
from rawslam_exp.engine.camera import c2w_to_w2c, w2c_to_c2w
from rawslam_exp.engine.gaussians import GaussianMap, backproject_pixels
from rawslam_exp.engine.render import RenderOutput
from rawslam_exp.hdr.fused import photometric_target
from rawslam_exp.hdr.loss import depth_l1, mapping_loss, tracking_photometric_loss


def overlap_keyframes(depth: torch.Tensor, w2c: torch.Tensor, K: torch.Tensor, keyframes: list[View], k: int,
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


class SplaTAMBackbone(GaussianBackboneBase):
    name = "splatam"

    def __init__(self, cfg, scene_info, seed):
        super().__init__(cfg, scene_info, seed)
        self.map = self._new_map(isotropic=True, lrs=self._lrs(self.bb.mapping))
        self.keyframes: list[View] = []
        self.scene_radius = 1.0

    def _maps(self) -> list[GaussianMap]:
        return [self.map]

    def _map_for(self, index: int) -> GaussianMap:
        return self.map

    def _refinement_views(self) -> list[tuple[GaussianMap, View]]:
        return [(self.map, v) for v in self.keyframes]

    # ------------------------------------------------------------------------------------------- tracking
    def tracking_objective(self, out: RenderOutput, view: View,
                           base: tuple[torch.Tensor, torch.Tensor | None]) -> tuple[torch.Tensor, dict]:
        """SplaTAM ``get_loss(tracking=True)``: pixels with GT depth > 0 and silhouette > ``sil_thres`` only.

        ``alpha``·photometric + (1 − ``alpha``)·depth L1; the photometric term is the HDR module's, with the
        silhouette mask ANDed into the ``weighting`` switch's mask ``base`` (no opacity factor: SplaTAM masks,
        it does not weight). The mask is detached, as upstream.
        """
        tr = self.bb.tracking
        sil = out.alpha.detach().reshape(1, self.H, self.W) > float(tr.sil_thres)
        mask = sil & (view.depth > 0)[None]
        base_mask, w = base
        # GT half only: the masks depend on the render, they come per iteration
        target = view.target("track", self.pcfg, lambda: photometric_target(view.image, self.pcfg))
        photo, stats = tracking_photometric_loss(out.color, view.image, cfg=self.pcfg, a=view.a, b=view.b,
                                                 opacity=None, valid=mask, pixel_weights=(base_mask & mask, w),
                                                 target=target)
        l_depth = depth_l1(out.depth, view.depth, mask[0], self.pcfg.normalize)
        loss = float(tr.alpha) * photo + (1.0 - float(tr.alpha)) * l_depth
        stats["l_depth"] = float(l_depth.detach())
        stats["silhouette_fraction"] = float(sil.to(torch.float32).mean())
        return loss, stats

    def _track(self, view: View) -> dict:
        base = self._base_pixel_weights(view.image)
        with torch.no_grad():
            acts = {k: v.detach() for k, v in self.map.activated().items()}
        opt = self._pose_optimizer(view)
        return track_keep_best(view, opt, self._iters(self.bb.tracking.iters),
                               lambda w2c: self.tracking_objective(self._render(self.map, w2c, acts), view, base))

    # ----------------------------------------------------------------------------------------- densifying
    @torch.no_grad()
    def densify_mask(self, view: View) -> torch.Tensor:
        """SplaTAM ``add_new_gaussians``: silhouette < ``mapping.sil_thres`` (0.5), or rendered depth behind the
        GT by more than ``depth_error_factor`` (50) × the median error; only where GT depth is valid. The median
        is over valid-depth pixels (upstream takes it over the whole image, zeros included)."""
        out = self._render(self.map, view.w2c)
        gt = view.depth
        rd = out.depth.reshape(self.H, self.W)
        valid = gt > 0
        err = torch.abs(gt - rd) * valid
        med = err[valid].median() if bool(valid.any()) else err.new_zeros(())
        behind = (rd > gt) & (err > float(self.bb.mapping.depth_error_factor) * med)
        empty = out.alpha.reshape(self.H, self.W) < float(self.bb.mapping.sil_thres)
        return (empty | behind) & valid

    def _add_gaussians(self, view: View, mask: torch.Tensor) -> int:
        n = self.map.add_from_depth(view.image, view.depth, self.K, w2c_to_c2w(view.w2c.detach()),
                                    downsample=int(self.bb.map.downsample), mask=mask, sampling="stride",
                                    scale_mode="depth", init_opacity=float(self.bb.map.init_opacity),
                                    kf_id=view.index)
        self._check_size(self.map)
        return n

    # -------------------------------------------------------------------------------------------- mapping
    @torch.no_grad()
    def _prune(self, opt: torch.optim.Optimizer) -> int:
        """SplaTAM ``prune_gaussians``: opacity < ``prune_opacity`` or radius > ``prune_big`` × scene radius."""
        mcfg = self.bb.mapping
        drop = self.map.opacities < float(mcfg.prune_opacity)
        drop |= self.map.scales.max(dim=1).values > float(mcfg.prune_big) * self.scene_radius
        if bool(drop.any()) and bool((~drop).any()):
            return self.map.prune(~drop, optimizer=opt)
        return 0

    def _mapping_views(self, view: View) -> list[View]:
        """Overlap-selected keyframes (all but the last), the last keyframe, the current frame."""
        kcfg = self.bb.keyframes
        k = int(kcfg.window) - 2
        edge = float(kcfg.edge_frac) * self.W  # upstream 20 px at 640 px width
        pos = overlap_keyframes(view.depth, view.w2c.detach(), self.K, self.keyframes[:-1], k,
                                pixels=int(kcfg.pixels), edge=edge, rng=self.rng)
        views = [self.keyframes[p] for p in pos]
        if self.keyframes:
            views.append(self.keyframes[-1])
        return views + [view]

    def _map(self, view: View) -> dict:
        mcfg = self.bb.mapping
        views = self._mapping_views(view)
        opt = self.map.make_optimizer()  # SplaTAM resets the optimiser for every mapped frame
        prune_every, stop = self._iters(mcfg.prune_every), self._iters(mcfg.prune_stop_after)
        stats: dict[str, Any] = {}
        for it in range(self._iters(mcfg.iters)):
            if bool(mcfg.prune) and it <= stop and it % prune_every == 0:
                self._prune(opt)
            v = views[int(self.rng.integers(len(views)))]
            out = self._render(self.map, v.w2c.detach())
            target = v.target("map", self.pcfg, lambda: photometric_target(v.image, self.pcfg))  # noqa: B023
            loss, stats = mapping_loss(out.color, out.depth, v.image, v.depth, cfg=self.pcfg, a=v.a.detach(),
                                       b=v.b.detach(), target=target)
            if not torch.isfinite(loss):
                raise BackboneStopped(f"non-finite mapping loss at frame {view.index}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return stats

    # --------------------------------------------------------------------------------------------- public
    def _is_keyframe(self, index: int) -> bool:
        every = int(self.bb.keyframes.every)
        return index == 0 or (index + 1) % every == 0 or index == self.scene_info.n_frames - 2

    def process(self, frame: Frame) -> dict[str, Any]:
        t_start = time.perf_counter()
        mapping_before = self.mapping_s
        row: dict[str, Any] = {"frame": frame.index}
        if not self.frame_order:
            gt_w2c = c2w_to_w2c(frame.pose_c2w.to(self.device, self.dtype))
            view = self._view(frame, gt_w2c)  # SplaTAM poses are relative to frame 0: anchor it at its GT pose
            if bool((view.depth > 0).any()):
                self.scene_radius = float(view.depth.max()) / float(self.bb.mapping.scene_radius_depth_ratio)
            t0 = time.perf_counter()
            n_added = self._add_gaussians(view, view.depth > 0)
            self._map(view)
            self.mapping_s += time.perf_counter() - t0
            row.update(iters=0)
        else:
            view = self._view(frame, self._start_pose(frame.index))
            t0 = time.perf_counter()
            stats = self._track(view)
            self.tracking_s += time.perf_counter() - t0
            t0 = time.perf_counter()
            n_added = self._add_gaussians(view, self.densify_mask(view))
            self._map(view)
            self.mapping_s += time.perf_counter() - t0
            row.update(stats)
        is_kf = self._is_keyframe(frame.index)
        if is_kf:
            self.keyframes.append(view)
            self.kf_indices.append(frame.index)
        row.update(keyframe=int(is_kf), n_added=n_added)
        return self._record(view, row, t_start, mapping_before, len(self.map))

