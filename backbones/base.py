"""The base of the Gaussian-map backbones (``monogs``, ``splatam``, ``gaussian_slam``): what they share.

- :func:`photometric_config`: the HDR-module switches of the composed config (``loss``, ``param``,
  ``weighting``, ``ssim_term``, ``bitdepth``) as ``rawslam_exp.hdr.loss`` takes them;
- :class:`View`: a frame's pose increment and exposure affine as trainable leaves, its GT and visibility;
- :class:`GaussianBackboneBase`: device/dtype/rasterizer plumbing, rendering at the bit depth's alpha threshold
  (``rawslam_exp.hdr.bitdepth.alpha_threshold_for_bits``), iteration scaling (``engine.iteration_scale``), map
  construction from the ``param`` switch, per-frame bookkeeping, evaluation renders and the result;
- helpers more than one backbone uses: the constant-velocity start and the "best pose kept" tracking loop of
  the SplaTAM- and Gaussian-SLAM-style backbones;
- :class:`FusedTrackingStep`: MonoGS's tracking iteration with the chain rule by hand (bit-identical to the
  autograd loop, faster).

Both of those upstream systems (spla-tam/SplaTAM ``scripts/splatam.py``, VladimirYugay/Gaussian-SLAM
``src/entities/tracker.py``) track the same way: start from a constant-velocity prediction, run a fixed number
of Adam steps on the camera pose alone and return the pose with the lowest loss seen. They differ in what the
loss masks and weights, which the backbones pass in as a closure.

Each backbone file holds only what makes it that backbone; backbones share this module and
``backbones.schemas``, never each other.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import numpy as np
import torch

from backbones import Backbone, BackboneResult, BackboneStopped
from rawslam_exp.config import choice_str
from rawslam_exp.data.frame import Frame
from rawslam_exp.engine.camera import apply_pose_delta, se3_exp_and_jacobian
from rawslam_exp.engine.gaussians import GaussianMap, MapLearningRates
from rawslam_exp.engine.optim import adam
from rawslam_exp.engine.render import RenderOutput, rasterize
from rawslam_exp.engine.render import profile as render_profile
from rawslam_exp.engine.render.fast import FrozenMapRenderer
from rawslam_exp.hdr.bitdepth import alpha_threshold_for_bits, mask_thresholds
from rawslam_exp.hdr.color import make_color_param
from rawslam_exp.hdr.fused import PhotometricTarget, photometric_target, tracking_terms
from rawslam_exp.hdr.loss import PhotometricConfig, mapping_photometric_loss, rgb_boundary_mask, tracking_pixel_weights


def photometric_config(cfg) -> PhotometricConfig:
    """The HDR-module switches of the composed config, as the loss functions take them.

    MonoGS's RGB boundary threshold and edge-mask ε come in the stream's units: on the 16-bit stream with
    ``bitdepth.radiance_matched_masks`` they are converted to the radiance of the 8-bit values
    (``rawslam_exp.hdr.bitdepth.mask_thresholds``), else MonoGS's 0.01 as it is.
    """
    bb = cfg.backbone
    rgb_threshold, edge_eps = mask_thresholds(int(cfg.bitdepth.bits), bool(cfg.bitdepth.radiance_matched_masks),
                                              float(cfg.weighting.rgb_boundary_threshold), PhotometricConfig.edge_eps)
    return PhotometricConfig(
        loss=choice_str(cfg.loss.name), weighting=choice_str(cfg.weighting.name), ssim_term=bool(cfg.ssim_term),
        bitdepth=int(cfg.bitdepth.bits), rgb_boundary_threshold=rgb_threshold, edge_eps=edge_eps,
        edge_threshold=float(cfg.weighting.edge_threshold), scharr_eps=float(cfg.weighting.eps),
        scharr_floor=float(cfg.weighting.floor), tracking_alpha=float(bb.tracking.alpha),
        mapping_alpha=float(bb.mapping.alpha), isotropy_weight=float(bb.mapping.isotropy_weight),
        clamp_render=bool(cfg.loss.clamp_render), normalize=choice_str(cfg.loss.normalize),
        backward=choice_str(cfg.engine.photometric_backward))


def color_param_kwargs(cfg) -> dict:
    """Constructor arguments of the ``param`` switch's colour parameterisation (``param.*``)."""
    kw: dict[str, Any] = {"lr": float(cfg.param.feature_lr)}
    if choice_str(cfg.param.name) == "mlp":
        kw.update(latent_dim=int(cfg.param.mlp.latent_dim), hidden=int(cfg.param.mlp.hidden),
                  module_lr=float(cfg.param.mlp.lr), residual=bool(cfg.param.mlp.residual))
    return kw


@dataclass
class View:
    """A frame the backend may optimise against: its pose and exposure as leaves, its GT, its visibility."""

    index: int
    w2c: torch.Tensor  # (4, 4), updated in place by folding increments
    rot: torch.Tensor  # (3,) SE(3) increment leaves (MonoGS cam_rot_delta / cam_trans_delta)
    trans: torch.Tensor
    a: torch.Tensor  # (1,) exposure affine exp(a)·I + b
    b: torch.Tensor
    image: torch.Tensor
    depth: torch.Tensor
    rgb_mask: torch.Tensor  # MonoGS rgb_boundary mask, (1, H, W) bool
    visibility: torch.Tensor | None = None  # (N,) bool: Gaussians seen from this keyframe
    # GT-side halves of the photometric terms against this frame (``hdr.fused.photometric_target``), with the
    # image (and its version) they were built from
    targets: dict[str, tuple[PhotometricTarget, torch.Tensor, int]] = field(default_factory=dict, repr=False)

    def target(self, key: str, cfg: PhotometricConfig, build: Callable[[], PhotometricTarget]) -> PhotometricTarget:
        """The cached target ``key`` (tracking, mapping, …: each with its own masks), built on first use and
        again whenever the image or the photometric config is no longer the one it was built from."""
        hit = self.targets.get(key)
        if hit is None or hit[1] is not self.image or hit[2] != self.image._version or hit[0].cfg != cfg:
            hit = (build(), self.image, self.image._version)
            self.targets[key] = hit
        return hit[0]

    def tau(self) -> torch.Tensor:
        return torch.cat([self.trans, self.rot])

    def posed_w2c(self) -> torch.Tensor:
        """The pose with the increment applied, differentiable in it (evaluated every iteration: analytic)."""
        return apply_pose_delta(self.w2c, self.tau(), analytic=True)

    @torch.no_grad()
    def fold_increment(self) -> float:
        """MonoGS ``update_pose``: w2c ← exp(tau)·w2c, tau ← 0; returns |tau| for the convergence test."""
        tau = self.tau()
        norm = float(tau.norm())
        self.w2c.copy_(apply_pose_delta(self.w2c, tau, analytic=True))
        self.rot.zero_()
        self.trans.zero_()
        return norm


# ------------------------------------------------------------------------------------------------ tracking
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
    """Engine plumbing and run bookkeeping of the Gaussian-map backbones (not a backbone by itself).

    Subclasses give their maps through :meth:`_maps` / :meth:`_map_for` and implement ``process``, ending it
    with :meth:`_record`.
    """

    def __init__(self, cfg, scene_info, seed):
        super().__init__(cfg, scene_info, seed)
        self.bb = cfg.backbone
        self.device = torch.device(choice_str(cfg.engine.device))
        self.dtype = torch.float64 if choice_str(cfg.engine.dtype) == "float64" else torch.float32
        self.impl = choice_str(cfg.engine.rasterizer)
        self.alpha_threshold = alpha_threshold_for_bits(int(cfg.bitdepth.bits))
        self.pcfg = photometric_config(cfg)
        self.K = scene_info.K.to(self.device, self.dtype)
        self.W, self.H = scene_info.width, scene_info.height
        self.gen = torch.Generator(device="cpu").manual_seed(int(seed))
        self.rng = np.random.default_rng(int(seed))
        torch.manual_seed(int(seed))
        self.iteration_scale = float(cfg.engine.get("iteration_scale", 1.0))
        self.exposure = self._exposure_trainable()
        self.est_w2c: dict[int, np.ndarray] = {}
        self.frame_order: list[int] = []
        self.kf_indices: list[int] = []
        self.tracking_s = 0.0
        self.mapping_s = 0.0
        self.log: list[dict[str, Any]] = []
        self.early_stop: str | None = None
        self.color_refinement_iters = int(cfg.eval.color_refinement_iters)
        self.color_refinement_done = False

    # ---------------------------------------------------------------------------------------------- helpers
    def _exposure_trainable(self) -> bool:
        """Whether the per-frame exposure affine a, b is optimised (``backbone.tracking.exposure``)."""
        return bool(self.bb.tracking.exposure)

    def _iters(self, n) -> int:
        """An iteration count scaled by ``engine.iteration_scale`` (debug=smoke), never below 1 unless 0."""
        n = int(n)
        return 0 if n == 0 else max(1, int(round(n * self.iteration_scale)))

    def _new_map(self, isotropic: bool = False, lrs: MapLearningRates | None = None) -> GaussianMap:
        """An empty map with the ``param`` switch's colours (``lrs`` None: MonoGS's rates)."""
        color_param = make_color_param(choice_str(self.cfg.param.name), **color_param_kwargs(self.cfg))
        return GaussianMap(color_param, device=self.device, dtype=self.dtype, isotropic=isotropic, lrs=lrs)

    @staticmethod
    def _lrs(mcfg) -> MapLearningRates:
        """Map learning rates from ``backbone.mapping.lr_*`` (no spatial scaling: both upstreams use raw rates)."""
        return MapLearningRates(means=float(mcfg.lr_means), log_scales=float(mcfg.lr_log_scales),
                                quats=float(mcfg.lr_quats), opacity_logits=float(mcfg.lr_opacity),
                                spatial_lr_scale=1.0)

    def _render(self, gmap: GaussianMap, w2c: torch.Tensor, acts: dict | None = None) -> RenderOutput:
        """Rasterize ``gmap`` (or its precomputed activations ``acts``) at the run's alpha threshold."""
        acts = acts if acts is not None else gmap.activated()
        return rasterize(acts["means"], acts["quats"], acts["scales"], acts["opacities"], acts["colors"],
                         w2c, self.K, self.W, self.H, alpha_threshold=self.alpha_threshold, impl=self.impl)

    def _view(self, frame: Frame, w2c: torch.Tensor) -> View:
        """A frame's pose increment (trainable) and exposure affine (trainable when :meth:`_exposure_trainable`)."""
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
        return adam(groups)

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

    def _extra(self) -> dict[str, Any]:
        return {}

    def _run_metrics(self) -> dict[str, float]:
        """Run means of the tracking term's per-frame ``mean_weight`` and ``masked_fraction`` (``frames.csv``) as
        ``mean_pixel_weight`` and ``kept_fraction``: with ``loss.normalize=all_pixels`` the photometric term scales
        with both against the depth term. Absent when no frame was tracked."""
        out = {}
        for key, name in (("mean_weight", "mean_pixel_weight"), ("masked_fraction", "kept_fraction")):
            values = [float(r[key]) for r in self.log if r.get(key) is not None]
            if values:
                out[name] = float(np.mean(values))
        return out

    def _refinement_views(self) -> list[tuple[GaussianMap, View]]:
        """(map, keyframe) pairs colour refinement draws from: every keyframe with the map it was mapped into."""
        raise NotImplementedError

    def _refinement_optimizer(self, gmap: GaussianMap) -> torch.optim.Optimizer:
        """The optimiser colour refinement steps (a fresh Adam; MonoGS reuses its map optimiser: it overrides)."""
        return gmap.make_optimizer()

    def refine_colors(self, iters: int) -> int:
        """MonoGS ``BackEnd.color_refinement`` (``utils/slam_backend.py``), run once after the last frame and
        before the evaluation renders when ``eval.color_refinement_iters`` > 0 (MonoGS: 26000; scaled by
        ``engine.iteration_scale``): each iteration maps one keyframe drawn at random, all Gaussian parameters
        trained, the poses fixed, photometric loss only (no depth), the SSIM term always on (MonoGS
        ``(1 − λ)·L1 + λ·(1 − SSIM)``; here the run's ``loss`` / ``bitdepth`` photometric term with the module's
        SSIM) and no exposure affine (MonoGS renders it without). Its time is not in ``mapping_s``: MonoGS
        measures FPS before it. A non-finite loss ends it and the run (``early_stop``). Returns the iterations run."""
        pairs = self._refinement_views()
        if iters <= 0 or not pairs:
            return 0
        pcfg = dataclasses.replace(self.pcfg, ssim_term=True)
        optimizers: dict[int, torch.optim.Optimizer] = {}
        for it in range(iters):
            gmap, view = pairs[int(self.rng.integers(len(pairs)))]
            opt = optimizers.setdefault(id(gmap), self._refinement_optimizer(gmap))
            out = self._render(gmap, view.w2c.detach())
            target = view.target("refine", pcfg, lambda: photometric_target(view.image, pcfg))  # noqa: B023
            loss, _ = mapping_photometric_loss(out.color, view.image, cfg=pcfg, a=0.0, b=0.0, target=target)
            if not torch.isfinite(loss):
                self.early_stop = f"non-finite loss in colour refinement iteration {it}"
                return it
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return iters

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

    def result(self, render_indices: Iterable[int] | Callable[[list[int]], Iterable[int]] = ()) -> BackboneResult:
        if callable(render_indices):
            render_indices = render_indices(list(self.kf_indices))
        est = np.stack([np.linalg.inv(self.est_w2c[i]) for i in self.frame_order]) if self.frame_order \
            else np.zeros((0, 4, 4))
        finite = bool(np.isfinite(est).all()) and all(m.is_finite() for m in self._maps())
        if finite and self.frame_order and not self.color_refinement_done:
            self.color_refinement_done = True
            self.refine_colors(self._iters(self.color_refinement_iters))
            finite = all(m.is_finite() for m in self._maps())
        renders = {}
        if finite and self.frame_order:
            renders = {int(i): self.render(int(i)) for i in render_indices if int(i) in self.est_w2c}
        return BackboneResult(est_c2w=est, frame_indices=list(self.frame_order), keyframes=list(self.kf_indices),
                              renders=renders, n_gaussians=sum(len(m) for m in self._maps()),
                              tracking_s=self.tracking_s, mapping_s=self.mapping_s, frame_log=self.log,
                              early_stop_reason=self.early_stop, finite=finite, extra=self._extra(),
                              metrics=self._run_metrics())


# ------------------------------------------------------------------------------------------------ fused tracking
class FusedTrackingStep:
    """One frame's tracking iterations against a frozen map: :meth:`loss_and_grads` evaluates the loss at the
    view's current pose increment and sets the ``.grad`` of the view's leaves, as ``loss.backward()`` would:
    MonoGS's tracking iteration with the chain rule applied by hand instead of by autograd (issue 14).

    Why: with the map frozen, an iteration is pose → render → loss → pose gradient → Adam step, and every piece
    of it is already one kernel or a handful of float64 NumPy operations; autograd's graph around them (nodes
    for the pose exponential, the product with the pose, the rasterizer and the loss, and the map converted to
    numpy on every render) took 0.3–0.4 ms of a 7 ms iteration (``bench slam --profile``, 2026-12-20). This
    calls the same functions in the same order and forms each gradient as the autograd node it replaces does:

    - the posed camera ``exp(tau)·w2c`` with ``camera.se3_exp_and_jacobian`` (``se3_exp_analytic``'s forward);
    - the render and its pose-only backward with ``engine.render.fast.FrozenMapRenderer`` (``RasterizeFast``'s
      kernels);
    - the loss and its image gradients with ``hdr.fused.tracking_terms`` (``TrackingKernel``'s);
    - the left factor's gradient of the matrix product as torch's ``mm`` backward forms it (``g · w2cᵀ``), then
      the exponential's Jacobian (``_SE3ExpAnalytic.backward``), split into the translation and rotation leaves as
      ``torch.cat``'s backward splits it.

    So the gradients handed to the optimiser, and the trajectory, are the autograd loop's bit for bit
    (``tests/test_fused_tracking.py``). It applies where that loop's loss is ``TrackingKernel`` (a kernel
    photometric target, ``engine.photometric_backward=kernel``) and the renderer is ``impl=fast``; elsewhere the
    backbone keeps the autograd loop.
    """

    def __init__(self, acts: dict, K: torch.Tensor, width: int, height: int, alpha_threshold: float,
                 target: PhotometricTarget, gt_depth: torch.Tensor):
        self.renderer = FrozenMapRenderer(acts["means"], acts["quats"], acts["scales"], acts["opacities"],
                                          acts["colors"], K, width, height, alpha_threshold)
        self.target, self.gt_depth = target, gt_depth
        self.width, self.height = int(width), int(height)
        self._np_dtype = np.float64 if acts["means"].dtype == torch.float64 else np.float32

    @staticmethod
    def applies(impl: str, acts: dict, target: PhotometricTarget, cfg, gt_depth: torch.Tensor) -> bool:
        """Whether the autograd loop's loss would be ``TrackingKernel`` on the fast CPU renderer."""
        means = acts["means"]
        return (impl == "fast" and means.device.type == "cpu" and means.dtype == gt_depth.dtype
                and target.fuses_tracking(cfg, gt_depth, gt_depth))

    def loss_and_grads(self, view) -> tuple[float, dict]:
        """``tracking_loss`` at ``view``'s pose (``exp(tau)·w2c``) and its gradients into ``view.trans``,
        ``view.rot``, ``view.a`` and ``view.b`` (those that require grad). Returns (loss, stats)."""
        tau = torch.cat([view.trans, view.rot])            # View.tau()
        E, jac = se3_exp_and_jacobian(tau)
        w2c = E @ view.w2c
        color, depth, alpha, _ = self.renderer.forward(w2c)
        as_t = torch.from_numpy
        values, (g_color, g_depth, g_alpha, g_a, g_b) = tracking_terms(
            as_t(color), as_t(depth), as_t(alpha), view.a, view.b, self.gt_depth, self.target)
        prof = render_profile.active()
        t0 = time.perf_counter()
        g_w2c = self.renderer.backward_w2c(g_color, g_depth, g_alpha)
        t_raster = time.perf_counter() - t0
        g_E = g_w2c.mm(view.w2c.t())                       # mm's backward for its left factor
        # NumPy's casts (exact to float64, round-to-nearest back), as torch's .to: fewer torch ops per iteration
        g_tau = torch.from_numpy((jac @ g_E.detach().numpy().astype(np.float64).reshape(16)).astype(self._np_dtype))
        for leaf, g in ((view.trans, g_tau[:3]), (view.rot, g_tau[3:]), (view.a, g_a), (view.b, g_b)):
            if leaf.requires_grad:
                leaf.grad = g.reshape(leaf.shape)
        if prof is not None:
            prof.backward_done(t0, t_raster)
        return values[0], self.target.tracking_stats(*values)
