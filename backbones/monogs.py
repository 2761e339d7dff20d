"""``backbone=monogs``: MonoGS-style RGB-D Gaussian SLAM on our engine, single process, with every HDR switch.

Follows muskie82/MonoGS (``utils/slam_frontend.py``, ``utils/slam_backend.py``, ``utils/slam_utils.py``,
``configs/rgbd/tum/base_config.yaml``):

- frame 0 is anchored at its GT pose, seeded from depth and optimised alone (``mapping.init_iters``);
- tracking starts from the previous pose; one Adam over the SE(3) increment (rotation 0.003, translation 0.001)
  and the exposure affine a, b (0.01); the increment is folded into the pose after every step and the loop
  stops when its norm < 1e-4; loss = 0.9 photometric + 0.1 depth (``rawslam_exp.hdr.loss.tracking_loss``);
- keyframes by covisibility (overlap < 0.9 and translation > 0.05 × median depth, or > 0.08 × median depth),
  a window of 8 with MonoGS's overlap cut-off and distance heuristic;
- mapping over the window plus two random older keyframes, refining the first ``pose_window`` window poses
  at half the tracking rate, isotropy regulariser, periodic pruning of low-opacity and oversized Gaussians.

Deviations, on purpose: pruning spares Gaussians younger than ``prune_every`` mapping iterations (on a CPU
budget a new keyframe's Gaussians get far fewer iterations than on MonoGS's concurrent GPU backend, so
MonoGS's opacity threshold would delete them untrained); no clone/split densification and no opacity reset
(MonoGS's RGB-D backend seeds every keyframe from depth, which is what keeps the map complete); MonoGS's
colour refinement before its rendering evaluation (26000 iterations) is off unless
``eval.color_refinement_iters`` > 0 (``GaussianBackboneBase.refine_colors``), since it would dominate a CPU run.
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import torch

from backbones import BackboneStopped
from backbones.base import FusedTrackingStep, GaussianBackboneBase, View
from rawslam_exp.config import choice_str
from rawslam_exp.data.frame import Frame
from rawslam_exp.engine.camera import c2w_to_w2c, w2c_to_c2w
from rawslam_exp.engine.gaussians import GaussianMap
from rawslam_exp.engine.optim import adam
from rawslam_exp.hdr.fused import photometric_target
from rawslam_exp.hdr.loss import mapping_loss, tracking_loss, tracking_pixel_weights


class MonoGSBackbone(GaussianBackboneBase):
    name = "monogs"

    def __init__(self, cfg, scene_info, seed):
        super().__init__(cfg, scene_info, seed)
        self.schedule = choice_str(self.bb.mapping.schedule)
        if self.schedule not in ("per_keyframe", "interleaved"):
            raise ValueError(f"backbone.mapping.schedule: expected per_keyframe or interleaved, got {self.schedule!r}")
        self.map = self._new_map()
        self.opt = self.map.make_optimizer()
        self.birth = torch.zeros(0, dtype=torch.long)  # mapping iteration at which each Gaussian was added
        self.views: dict[int, View] = {}  # keyframes
        self.window: list[int] = []
        self.kf_opt: torch.optim.Optimizer | None = None
        self.map_iters = 0
        self.median_depth = 1.0
        # read once: an OmegaConf attribute lookup costs ~30 µs, and these are read in every mapping iteration
        self.prune_every = int(self.bb.mapping.prune_every)
        self.prune_offset = int(self.bb.mapping.prune_offset)
        self.random_keyframes = int(self.bb.mapping.random_keyframes)

    def _exposure_trainable(self) -> bool:
        """MonoGS always optimises the exposure affine a, b (tracking and the keyframe window)."""
        return True

    def _maps(self) -> list[GaussianMap]:
        return [self.map]

    def _map_for(self, index: int) -> GaussianMap:
        return self.map

    def _refinement_views(self) -> list[tuple[GaussianMap, View]]:
        return [(self.map, v) for v in self.views.values()]

    def _refinement_optimizer(self, gmap: GaussianMap) -> torch.optim.Optimizer:
        return self.opt  # MonoGS steps gaussians.optimizer, the backend's own

    # ------------------------------------------------------------------------------------------------- map
    def _add_gaussians(self, view: View, downsample: int) -> int:
        """Seed from valid depth where the GT passes the RGB boundary mask: MonoGS ``add_new_keyframe`` zeroes the
        depth of pixels whose channel sum is ≤ ``rgb_boundary_threshold`` before seeding (``initial_depth[~valid_rgb]
        = 0``), so the threshold — in the stream's units with ``bitdepth.radiance_matched_masks`` — drops dark
        pixels from seeding as from tracking."""
        valid = view.rgb_mask.reshape(self.H, self.W) & (view.depth > 0)
        n = self.map.add_from_depth(view.image, view.depth, self.K, w2c_to_c2w(view.w2c.detach()),
                                    downsample=downsample, mask=valid,
                                    init_opacity=float(self.bb.map.init_opacity), generator=self.gen,
                                    kf_id=view.index, optimizer=self.opt)
        if n:
            self.birth = torch.cat([self.birth, torch.full((n,), self.map_iters, dtype=torch.long)])
            for v in self.views.values():
                if v.visibility is not None:
                    v.visibility = torch.cat([v.visibility, torch.zeros(n, dtype=torch.bool, device=v.visibility.device)])
        if len(self.map) > int(self.bb.map.max_gaussians):
            raise BackboneStopped(f"map exploded: {len(self.map)} Gaussians > backbone.map.max_gaussians "
                                  f"= {self.bb.map.max_gaussians}")
        return n

    @torch.no_grad()
    def _prune(self) -> None:
        """Low-opacity and oversized Gaussians, sparing the ones too young to have been trained."""
        acts = self.map.activated()
        old = (self.map_iters - self.birth) >= self.prune_every
        weak = acts["opacities"].reshape(-1).cpu() < float(self.bb.mapping.prune_opacity)
        big = acts["scales"].max(dim=1).values.cpu() > float(self.bb.mapping.prune_extent) * self._extent()
        drop = (weak & old) | big
        if drop.any() and int((~drop).sum()) > 0:
            keep = ~drop
            self.map.prune(keep.to(self.device), optimizer=self.opt)
            self.birth = self.birth[keep]
            for v in self.views.values():
                if v.visibility is not None:
                    v.visibility = v.visibility[keep.to(v.visibility.device)]

    def _extent(self) -> float:
        """MonoGS uses a fixed camera extent of 6 (``slam.py``); we take the larger of that and the span of
        keyframe centres, so a long trajectory does not prune its own far walls."""
        centres = np.stack([w2c_to_c2w(v.w2c.detach()).cpu().numpy()[:3, 3] for v in self.views.values()])
        return max(6.0, float(np.linalg.norm(centres - centres.mean(0), axis=1).max()) * 1.1)

    # -------------------------------------------------------------------------------------------- mapping
    def _map_iteration(self, views: list[View], pose_views: set[int], initial: bool = False) -> dict:
        acts = self.map.activated()
        total = 0.0
        stats = {}
        for view in views:
            w2c = view.posed_w2c() if view.index in pose_views else view.w2c
            out = self._render(self.map, w2c, acts)
            a, b = (0.0, 0.0) if initial else (view.a, view.b)  # MonoGS skips the affine in the initial map
            target = view.target("map", self.pcfg, lambda: photometric_target(  # noqa: B023
                view.image, self.pcfg, mask=view.rgb_mask, ssim_mask=view.rgb_mask))
            loss, stats = mapping_loss(out.color, out.depth, view.image, view.depth, cfg=self.pcfg, a=a, b=b,
                                       target=target)
            total = total + loss
            view.visibility = out.visible.detach().clone()
        total = total + self.pcfg.isotropy_weight * self.map.isotropy_loss()
        if not torch.isfinite(total):
            raise BackboneStopped(f"non-finite mapping loss after {self.map_iters} mapping iterations")
        self.opt.zero_grad(set_to_none=True)
        if self.kf_opt is not None:
            self.kf_opt.zero_grad(set_to_none=True)
        total.backward()
        self.opt.step()
        self.map_iters += 1
        if self.kf_opt is not None and not initial:
            self.kf_opt.step()
            for view in views:
                if view.index in pose_views:
                    view.fold_increment()
        if self.map_iters % self.prune_every == self.prune_offset:
            self._prune()
        return stats

    def _make_kf_optimizer(self) -> None:
        """MonoGS backend: a fresh Adam per keyframe over window poses (half rate) and all window exposures."""
        tr = self.bb.tracking
        scale = float(self.bb.mapping.pose_lr_scale)
        groups = []
        for pos, idx in enumerate(self.window):
            v = self.views[idx]
            if idx == self.kf_indices[0]:
                continue  # the anchor frame stays fixed (MonoGS skips uid 0)
            if pos < int(self.bb.mapping.pose_window):
                groups += [{"params": [v.rot], "lr": float(tr.lr_rot) * scale},
                           {"params": [v.trans], "lr": float(tr.lr_trans) * scale}]
            groups += [{"params": [v.a], "lr": float(tr.lr_exposure)}, {"params": [v.b], "lr": float(tr.lr_exposure)}]
        self.kf_opt = adam(groups) if groups else None

    def _pose_views(self) -> set[int]:
        anchor = self.kf_indices[0]
        return {i for i in self.window[: int(self.bb.mapping.pose_window)] if i != anchor}

    def _map(self, iters: int) -> None:
        if not self.window or iters <= 0:
            return
        t0 = time.perf_counter()
        window_views = [self.views[i] for i in self.window]
        older = [i for i in self.views if i not in set(self.window)]
        pose_views = self._pose_views() if not bool(self.bb.tracking.use_gt_poses) else set()
        for _ in range(iters):
            extra = []
            if older:
                pick = self.rng.permutation(len(older))[: self.random_keyframes]
                extra = [self.views[older[k]] for k in pick]
            self._map_iteration(window_views + extra, pose_views)
        for i in self.window:
            self.est_w2c[i] = self.views[i].w2c.detach().cpu().double().numpy()
        self.mapping_s += time.perf_counter() - t0

    # ------------------------------------------------------------------------------------------- keyframes
    def _overlap(self, vis: torch.Tensor, kf: View) -> float:
        other = kf.visibility
        union = (vis | other).sum()
        return float((vis & other).sum()) / max(1, int(union))

    def _is_keyframe(self, idx: int, w2c: torch.Tensor, vis: torch.Tensor) -> bool:
        """MonoGS ``is_keyframe`` (covisibility and translation; while the window fills, ``kf_interval`` and
        overlap). ``engine.max_keyframe_gap`` (None by default; ``debug=smoke``: 4) also makes a keyframe once that
        many frames have passed since the last one — a departure, so a few-frame run scores keyframe ATE."""
        kcfg = self.bb.keyframes
        last = self.views[self.window[0]]
        dist = float(torch.linalg.norm((w2c @ torch.linalg.inv(last.w2c))[:3, 3]))
        ratio = self._overlap(vis, last)
        check_time = (idx - last.index) >= int(kcfg.interval)
        create = (ratio < float(kcfg.overlap) and dist > float(kcfg.min_translation) * self.median_depth) or \
            dist > float(kcfg.translation) * self.median_depth
        if len(self.window) < int(kcfg.window):
            create = check_time and ratio < float(kcfg.overlap)
        if self.schedule == "per_keyframe":  # MonoGS single_thread
            create = check_time and create
        gap = self.cfg.engine.max_keyframe_gap  # debug=smoke: enough keyframes for every metric
        if gap is not None and idx - last.index >= int(gap):
            create = True
        return create

    def _add_to_window(self, idx: int, vis: torch.Tensor) -> None:
        """MonoGS ``add_to_window``: drop the lowest-overlap keyframe below the cut-off, then, if the window is
        still too large, the one that is closest to the others and farthest from the current frame."""
        keep_first = 2
        window = [idx] + self.window
        cur = self.views[idx]
        to_remove = []
        for kf_idx in window[keep_first:]:
            other = self.views[kf_idx].visibility
            inter = float((vis & other).sum())
            denom = max(1, min(int(vis.sum()), int(other.sum())))
            if inter / denom <= float(self.bb.keyframes.cutoff):
                to_remove.append(kf_idx)
        if to_remove:
            window.remove(to_remove[-1])
        if len(window) > int(self.bb.keyframes.window):
            cur_c2w = torch.linalg.inv(cur.w2c)
            scores = []
            for i in window[keep_first:]:
                wi = self.views[i].w2c
                inv = sum(1.0 / (float(torch.linalg.norm((wi @ torch.linalg.inv(self.views[j].w2c))[:3, 3])) + 1e-6)
                          for j in window[keep_first:] if j != i)
                scores.append(float(torch.linalg.norm((wi @ cur_c2w)[:3, 3])) ** 0.5 * inv)
            window.remove(window[keep_first + int(np.argmax(scores))])
        self.window = window

    # ------------------------------------------------------------------------------------------- tracking
    def _median_depth(self, depth: torch.Tensor, alpha: torch.Tensor) -> float:
        d = depth.detach().reshape(-1)
        valid = (d > 0) & (alpha.detach().reshape(-1) > 0.95)
        return float(d[valid].median()) if bool(valid.any()) else self.median_depth

    def _track(self, view: View) -> dict:
        tr = self.bb.tracking
        opt = adam([{"params": [view.rot], "lr": float(tr.lr_rot)},
                                {"params": [view.trans], "lr": float(tr.lr_trans)},
                                {"params": [view.a], "lr": float(tr.lr_exposure)},
                                {"params": [view.b], "lr": float(tr.lr_exposure)}])
        mask, weight = tracking_pixel_weights(view.image, self.pcfg)
        target = view.target("track", self.pcfg,
                             lambda: photometric_target(view.image, self.pcfg, mask=mask, weight=weight))
        with torch.no_grad():
            acts = {k: v.detach() for k, v in self.map.activated().items()}
        # the same iteration with the chain rule by hand where the loss is one kernel node (bit-identical)
        fused = (FusedTrackingStep(acts, self.K, self.W, self.H, self.alpha_threshold, target, view.depth)
                 if FusedTrackingStep.applies(self.impl, acts, target, self.pcfg, view.depth) else None)
        converged = float(tr.converged_threshold)
        stats, out, iters = {}, None, 0
        for iters in range(1, self._iters(tr.iters) + 1):
            opt.zero_grad(set_to_none=True)
            if fused is not None:
                loss, stats = fused.loss_and_grads(view)
            else:
                out = self._render(self.map, view.posed_w2c(), acts)
                loss, stats = tracking_loss(out.color, out.depth, view.image, view.depth, cfg=self.pcfg, a=view.a,
                                            b=view.b, opacity=out.alpha, target=target)
            if not (math.isfinite(loss) if fused is not None else bool(torch.isfinite(loss))):
                raise BackboneStopped(f"non-finite tracking loss at frame {view.index}")
            if fused is None:
                loss.backward()
            opt.step()
            if view.fold_increment() < converged:
                break
        if not bool(torch.isfinite(view.w2c).all()):
            raise BackboneStopped(f"non-finite pose at frame {view.index}")
        with torch.no_grad():
            out = self._render(self.map, view.w2c, acts)
        self.median_depth = self._median_depth(out.depth, out.alpha)
        stats["iters"] = iters
        stats["visible"] = out.visible.detach().clone()
        return stats

    # --------------------------------------------------------------------------------------------- public
    def track_from(self, frame: Frame, w2c_init: torch.Tensor) -> tuple[np.ndarray, dict]:
        """Track ``frame`` against the current map from an arbitrary start (diagnostics: the tracking basin).
        The map and the keyframes are left as they are; returns the camera-to-world result and the stats."""
        view = self._view(frame, w2c_init.to(self.device, self.dtype))
        stats = self._track(view)
        stats.pop("visible", None)
        return np.linalg.inv(view.w2c.detach().cpu().double().numpy()), stats

    def process(self, frame: Frame) -> dict[str, Any]:
        t_start = time.perf_counter()
        gt_w2c = c2w_to_w2c(frame.pose_c2w.to(self.device, self.dtype))
        mapping_before = self.mapping_s
        row: dict[str, Any] = {"frame": frame.index}
        if not self.views:
            view = self._view(frame, gt_w2c)  # MonoGS anchors frame 0 at its GT pose
            self.views[frame.index] = view
            self.kf_indices.append(frame.index)
            self.window = [frame.index]
            t0 = time.perf_counter()
            self._add_gaussians(view, int(self.bb.map.downsample_init))
            for _ in range(self._iters(self.bb.mapping.init_iters)):
                self._map_iteration([view], set(), initial=True)
            self.mapping_s += time.perf_counter() - t0
            row.update(iters=0, keyframe=1)
        else:
            prev = self.frame_order[-1]
            start = gt_w2c if bool(self.bb.tracking.use_gt_poses) else \
                torch.as_tensor(self.est_w2c[prev], dtype=self.dtype, device=self.device)
            view = self._view(frame, start)
            t0 = time.perf_counter()
            if bool(self.bb.tracking.use_gt_poses):
                with torch.no_grad():
                    out = self._render(self.map, view.w2c)
                self.median_depth = self._median_depth(out.depth, out.alpha)
                stats = {"iters": 0, "visible": out.visible.detach().clone()}
            else:
                stats = self._track(view)
            self.tracking_s += time.perf_counter() - t0
            vis = stats.pop("visible")
            is_kf = self._is_keyframe(frame.index, view.w2c, vis)
            if is_kf:
                view.visibility = vis
                self.views[frame.index] = view
                self.kf_indices.append(frame.index)
                self._add_to_window(frame.index, vis)
                t0 = time.perf_counter()
                self._add_gaussians(view, int(self.bb.map.downsample))
                self.mapping_s += time.perf_counter() - t0
                self._make_kf_optimizer()
                self._map(self._iters(self.bb.mapping.iters) if self.schedule == "per_keyframe"
                          else self._iters(self.bb.mapping.keyframe_iters))
            if self.schedule == "interleaved":
                self._map(self._iters(self.bb.mapping.interleaved_iters))
            row.update({k: v for k, v in stats.items() if v is not None})
            row["keyframe"] = int(is_kf)
        return self._record(view, row, t_start, mapping_before, len(self.map))
