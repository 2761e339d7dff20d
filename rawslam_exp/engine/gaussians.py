"""The Gaussian map: per-Gaussian parameters, insertion from depth, pruning, densification, optimiser sync.

Parameters (each an ``nn.Parameter`` on the map's device and dtype, named as the Adam param groups are):

=================  ============  ==============================================================
``means``          (N, 3)        world positions
``log_scales``     (N, 3)        log standard deviations ((N, 1) for an ``isotropic`` map)
``quats``          (N, 4)        rotations, w x y z (normalised when activated)
``opacity_logits`` (N,)          opacity before the sigmoid
``features``       (N, D)        colour features, meaning set by the map's :class:`ColorParam`
=================  ============  ==============================================================

Per-Gaussian bookkeeping that prune / extend keep aligned (not trained): ``kf_id`` (keyframe that inserted
it, MonoGS ``unique_kfIDs``), ``n_obs``, ``grad_accum`` / ``grad_denom`` (view-space gradient statistics for
densification, MonoGS ``xyz_gradient_accum`` / ``denom``) and ``max_radii2d``.

MonoGS references (github.com/muskie82/MonoGS): ``gaussian_splatting/scene/gaussian_model.py``
(insertion, ``_prune_optimizer``, ``cat_tensors_to_optimizer``, ``densify_and_clone`` / ``_split`` /
``_prune``), ``utils/slam_backend.py`` (isotropy regulariser), ``slam.py`` (``init_lr(6.0)``) and
``configs/rgbd/tum/base_config.yaml`` (learning rates, ``pcd_downsample`` 128 / ``pcd_downsample_init`` 32,
``point_size`` 0.01 with ``adaptive_pointsize``, ``percent_dense`` 0.01, ``densify_grad_threshold`` 2e-4).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn

from rawslam_exp.hdr.color import ColorParam, make_color_param

from .optim import adam

#: Names of the trained per-Gaussian tensors, also the Adam param-group names.
PARAM_NAMES = ("means", "log_scales", "quats", "opacity_logits", "features")

#: Per-Gaussian bookkeeping buffers: name → (dtype or None for the map dtype, fill value of new rows).
EXTRA_BUFFERS = {
    "kf_id": (torch.long, -1),
    "n_obs": (torch.long, 0),
    "grad_accum": (None, 0.0),
    "grad_denom": (None, 0.0),
    "max_radii2d": (None, 0.0),
}

#: Param-group name of the colour module's own parameters (``param=mlp``); not per-Gaussian.
COLOR_MODULE_GROUP = "color_module"


@dataclass
class MapLearningRates:
    """Adam learning rates, MonoGS defaults (``configs/rgbd/tum/base_config.yaml`` ``opt_params``).

    ``means`` = ``position_lr_init`` 1.6e-4 and ``log_scales`` = ``scaling_lr`` 1e-3 are both multiplied by
    ``spatial_lr_scale`` (MonoGS ``slam.py``: ``gaussians.init_lr(6.0)``; ``training_setup`` scales both),
    giving 9.6e-4 and 6e-3. ``opacity_logits`` 0.05, ``quats`` 1e-3. ``features`` None → the colour
    parameterisation's ``lr`` (0.0025, MonoGS ``feature_lr``); ``color_module`` None → its ``module_lr``.
    MonoGS decays the position rate log-linearly to ``position_lr_final`` 1.6e-6 (× 6) over 30000 backend
    iterations: :func:`position_lr` gives that schedule.
    """

    means: float = 0.00016
    log_scales: float = 0.001
    quats: float = 0.001
    opacity_logits: float = 0.05
    features: float | None = None
    color_module: float | None = None
    spatial_lr_scale: float = 6.0
    means_final: float = 0.0000016
    means_max_steps: int = 30000


def position_lr(step: int, lrs: MapLearningRates = MapLearningRates()) -> float:
    """MonoGS ``update_learning_rate`` (3DGS ``get_expon_lr_func`` without delay): log-linear from
    ``means·s`` to ``means_final·s`` over ``means_max_steps`` steps, s = ``spatial_lr_scale``."""
    t = min(max(step / lrs.means_max_steps, 0.0), 1.0)
    lo, hi = lrs.means * lrs.spatial_lr_scale, lrs.means_final * lrs.spatial_lr_scale
    return math.exp((1 - t) * math.log(lo) + t * math.log(hi))


def inverse_sigmoid(x: Tensor) -> Tensor:
    """logit: ``log(x / (1 − x))``."""
    return torch.log(x / (1.0 - x))


def quat_to_rotmat(q: Tensor) -> Tensor:
    """(N, 4) w x y z quaternions (normalised here) → (N, 3, 3) rotation matrices."""
    q = nn.functional.normalize(q, dim=-1)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).view(*q.shape[:-1], 3, 3)


def knn_mean_sq_dist(points: Tensor, k: int = 3, chunk: int = 2048) -> Tensor:
    """(N, 3) → (N,) mean squared distance of each point to its ``k`` nearest other points.

    What MonoGS's ``simple_knn.distCUDA2`` returns (k = 3), computed exactly with chunked ``torch.cdist``.
    With fewer than k + 1 points the available neighbours are used; a lone point gets 0.
    """
    n = points.shape[0]
    kk = min(k, n - 1)
    if kk <= 0:
        return torch.zeros(n, dtype=points.dtype, device=points.device)
    out = []
    for s in range(0, n, chunk):
        d2 = torch.cdist(points[s:s + chunk], points).square()
        # the self-distance is 0 and always the smallest: take k + 1 and drop it
        vals = torch.topk(d2, kk + 1, dim=1, largest=False).values[:, 1:]
        out.append(vals.mean(dim=1))
    return torch.cat(out)


def backproject_pixels(u: Tensor, v: Tensor, z: Tensor, K: Tensor, c2w: Tensor) -> Tensor:
    """Pixel coordinates (u right, v down) at camera depth z → (N, 3) world points.

    ``p_cam = z·((u − cx)/fx, (v − cy)/fy, 1)`` (OpenCV camera axes), ``p_world = R·p_cam + t`` with
    ``c2w = [R t]``. Pixel (row i, column j) is at (u, v) = (j, i): integer pixel coordinates, as Open3D's
    ``create_from_rgbd_image`` (MonoGS's insertion) uses.
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    p = torch.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], dim=-1)
    R, t = c2w[:3, :3].to(p), c2w[:3, 3].to(p)
    return p @ R.T + t


class GaussianMap:
    """Gaussian map on ``device`` / ``dtype`` with colour features interpreted by ``color_param``.

    ``color_param``: a :class:`ColorParam` or its registry name (``linear`` | ``log`` | ``mlp``).
    ``isotropic``: one scale per Gaussian (SplaTAM-style); ``log_scales`` is then (N, 1).

    Optimiser: build it with :meth:`make_optimizer` (or ``torch.optim.Adam(map.param_groups())``); every
    method that changes N (``extend``, ``add_from_depth``, ``prune``, ``densify_*``) takes it as
    ``optimizer=`` and keeps its Adam moments row-aligned (3DGS ``_prune_optimizer`` /
    ``cat_tensors_to_optimizer``: kept rows keep their state, new rows start at zero). An optimiser not
    passed is left holding stale tensors.
    """

    def __init__(
        self,
        color_param: ColorParam | str = "log",
        *,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
        isotropic: bool = False,
        lrs: MapLearningRates | None = None,
    ):
        self.color_param = make_color_param(color_param) if isinstance(color_param, str) else color_param
        self.device = torch.device(device)
        self.dtype = dtype
        self.isotropic = bool(isotropic)
        self.lrs = lrs or MapLearningRates()
        self.color_param.to(device=self.device, dtype=self.dtype)
        D = self.color_param.dim
        shapes = {"means": (0, 3), "log_scales": (0, 1 if self.isotropic else 3), "quats": (0, 4),
                  "opacity_logits": (0,), "features": (0, D)}
        self._params: dict[str, nn.Parameter] = {
            k: nn.Parameter(torch.zeros(s, device=self.device, dtype=self.dtype)) for k, s in shapes.items()
        }
        self.extras: dict[str, Tensor] = {
            k: torch.zeros(0, device=self.device, dtype=dt or self.dtype) for k, (dt, _) in EXTRA_BUFFERS.items()
        }

    # ---------------------------------------------------------------------------------------------------
    # access

    means = property(lambda self: self._params["means"])
    log_scales = property(lambda self: self._params["log_scales"])
    quats = property(lambda self: self._params["quats"])
    opacity_logits = property(lambda self: self._params["opacity_logits"])
    features = property(lambda self: self._params["features"])

    def __len__(self) -> int:
        return int(self._params["means"].shape[0])

    def parameters(self) -> list[nn.Parameter]:
        """The per-Gaussian parameters followed by the colour module's (if any)."""
        return [self._params[k] for k in PARAM_NAMES] + list(self.color_param.parameters())

    @property
    def scales(self) -> Tensor:
        """Activated scales ``exp(log_scales)``, (N, 3) (an isotropic scale broadcast to three axes)."""
        s = torch.exp(self._params["log_scales"])
        return s.expand(-1, 3) if self.isotropic else s

    @property
    def opacities(self) -> Tensor:
        """``sigmoid(opacity_logits)``, (N,)."""
        return torch.sigmoid(self._params["opacity_logits"])

    def activated(self, **ctx) -> dict[str, Tensor]:
        """What the rasterizer consumes: ``means``, unit ``quats``, ``scales = exp(log_scales)``,
        ``opacities = sigmoid(logits)``, ``colors = color_param.colors(features, **ctx)``."""
        return {
            "means": self._params["means"],
            "quats": nn.functional.normalize(self._params["quats"], dim=-1),
            "scales": self.scales,
            "opacities": self.opacities,
            "colors": self.color_param.colors(self._params["features"], **ctx),
        }

    def is_finite(self) -> bool:
        """True when every parameter (and colour-module weight) is finite."""
        return all(bool(torch.isfinite(p).all()) for p in self.parameters())

    # ---------------------------------------------------------------------------------------------------
    # optimiser

    def param_groups(self, lrs: MapLearningRates | None = None) -> list[dict]:
        """Adam param groups, one per tensor, named as :data:`PARAM_NAMES` (+ ``color_module``)."""
        lrs = lrs or self.lrs
        s = lrs.spatial_lr_scale
        lr = {"means": lrs.means * s, "log_scales": lrs.log_scales * s, "quats": lrs.quats,
              "opacity_logits": lrs.opacity_logits,
              "features": self.color_param.lr if lrs.features is None else lrs.features}
        groups = [{"params": [self._params[k]], "lr": lr[k], "name": k} for k in PARAM_NAMES]
        extra = list(self.color_param.parameters())
        if extra:
            mlr = self.color_param.module_lr if lrs.color_module is None else lrs.color_module
            groups.append({"params": extra, "lr": mlr, "name": COLOR_MODULE_GROUP})
        return groups

    def make_optimizer(self, lrs: MapLearningRates | None = None) -> torch.optim.Adam:
        """Adam over :meth:`param_groups` with MonoGS's ``eps=1e-15``."""
        return adam(self.param_groups(lrs), lr=0.0, eps=1e-15)

    def _replace(self, optimizer: torch.optim.Optimizer | None, new_param, new_state) -> None:
        """Swap every per-Gaussian tensor for ``new_param(name, old)``; in ``optimizer``, move its state and
        map each row-indexed state tensor through ``new_state(name, tensor)``."""
        in_opt = {}
        if optimizer is not None:
            for g in optimizer.param_groups:
                if g.get("name") in PARAM_NAMES:
                    if len(g["params"]) != 1:
                        raise ValueError(f"optimizer group {g['name']!r}: expected one tensor, got {len(g['params'])}")
                    in_opt[g["name"]] = g
        for name in PARAM_NAMES:
            old = self._params[name]
            p = nn.Parameter(new_param(name, old.detach()))
            g = in_opt.get(name)
            if g is not None:
                if g["params"][0] is not old:
                    raise ValueError(f"optimizer group {name!r} does not hold this map's tensor (stale optimiser?)")
                state = optimizer.state.pop(old, None)
                if state:
                    for k, v in list(state.items()):
                        if torch.is_tensor(v) and v.ndim > 0 and v.shape[0] == old.shape[0]:
                            state[k] = new_state(name, v)
                    optimizer.state[p] = state
                g["params"][0] = p
            self._params[name] = p

    def prune_optimizer(self, optimizer: torch.optim.Optimizer | None, keep: Tensor) -> None:
        """Keep rows ``keep`` (bool (N,)) of every tensor and of its Adam state (3DGS ``_prune_optimizer``)."""
        self._replace(optimizer, lambda n, t: t[keep].clone(), lambda n, s: s[keep].clone())

    def extend_optimizer(self, optimizer: torch.optim.Optimizer | None, new_tensors: dict[str, Tensor]) -> None:
        """Append ``new_tensors[name]`` rows to every tensor; their Adam state starts at zero
        (3DGS ``cat_tensors_to_optimizer``)."""
        missing = set(PARAM_NAMES) - set(new_tensors)
        if missing:
            raise ValueError(f"extend: new_tensors lacks {sorted(missing)}")
        new = {k: new_tensors[k].to(device=self.device, dtype=self.dtype).detach() for k in PARAM_NAMES}
        self._replace(optimizer, lambda n, t: torch.cat([t, new[n]], 0),
                      lambda n, s: torch.cat([s, torch.zeros((new[n].shape[0],) + s.shape[1:], dtype=s.dtype,
                                                             device=s.device)], 0))

    # ---------------------------------------------------------------------------------------------------
    # changing N

    def extend(self, new_tensors: dict[str, Tensor], optimizer=None, extras: dict[str, Tensor] | None = None) -> int:
        """Append Gaussians given raw tensors (``PARAM_NAMES``); bookkeeping rows get ``extras`` or defaults.
        Returns the number added."""
        m = int(new_tensors["means"].shape[0])
        self.extend_optimizer(optimizer, new_tensors)
        extras = extras or {}
        for k, (dt, fill) in EXTRA_BUFFERS.items():
            row = extras.get(k)
            if row is None:
                row = torch.full((m,), fill, dtype=dt or self.dtype, device=self.device)
            self.extras[k] = torch.cat([self.extras[k], row.to(self.extras[k])])
        return m

    def prune(self, keep_mask: Tensor, optimizer=None) -> int:
        """Keep only the Gaussians where ``keep_mask`` (bool (N,)) holds, optimiser state included.
        Returns the number removed."""
        keep = keep_mask.to(device=self.device, dtype=torch.bool).reshape(-1)
        if keep.numel() != len(self):
            raise ValueError(f"prune: keep_mask has {keep.numel()} entries for {len(self)} Gaussians")
        self.prune_optimizer(optimizer, keep)
        for k in self.extras:
            self.extras[k] = self.extras[k][keep]
        return int((~keep).sum())

    def add_from_depth(
        self,
        image: Tensor,
        depth: Tensor,
        K: Tensor,
        c2w: Tensor,
        *,
        downsample: int,
        mask: Tensor | None = None,
        init_opacity: float = 0.5,
        scale_mode: str = "knn",
        point_size: float = 0.01,
        adaptive_point_size: bool = True,
        sampling: str = "random",
        generator: torch.Generator | None = None,
        kf_id: int = -1,
        optimizer=None,
    ) -> int:
        """Insert Gaussians back-projected from valid depth pixels (MonoGS ``create_pcd_from_image_and_depth``).

        Pixels: valid depth (``> 0``, ∧ ``mask``). ``sampling="random"`` keeps ``int(n_valid / downsample)``
        of them chosen by ``torch.randperm`` with ``generator`` (a CPU ``torch.Generator``; MonoGS: Open3D ``random_down_sample(1 /
        pcd_downsample)``; 128 per keyframe, 32 for the first frame); ``"stride"`` keeps every
        ``downsample``-th valid pixel in raster order (deterministic without a generator).
        Colour: the pixel's linear value through ``color_param.init_features`` (MonoGS quantises the
        exposure-corrected image to 8 bits first; not here — that would destroy the HDR signal; pass the
        exposure-corrected image if wanted). Rotation identity, opacity ``logit(init_opacity)``.

        Scales, isotropic at insertion:
        - ``"knn"`` (MonoGS): ``s = sqrt(max(d̄², 1e-7) · point_size)`` with d̄² the mean squared distance to
          the 3 nearest new points (``distCUDA2``) and, with ``adaptive_point_size``, ``point_size =
          min(0.05, point_size · median(depth))`` over the whole depth map, invalid zeros included, as
          MonoGS takes ``np.median`` of the depth image. ``point_size=1, adaptive_point_size=False`` gives
          the plain RMS 3-NN distance.
        - ``"depth"`` (SplaTAM): ``s = z / ((fx + fy) / 2)``, one pixel's footprint at depth z.
        Returns the number added.
        """
        if downsample < 1:
            raise ValueError(f"add_from_depth: downsample must be ≥ 1, got {downsample}")
        dev, dt = self.device, self.dtype
        image = image.to(device=dev, dtype=dt)
        depth = depth.to(device=dev, dtype=dt).reshape(image.shape[-2:])
        K = K.to(device=dev, dtype=dt)
        c2w = c2w.to(device=dev, dtype=dt)
        valid = depth > 0
        if mask is not None:
            valid = valid & mask.to(device=dev, dtype=torch.bool).reshape(valid.shape)
        idx = torch.nonzero(valid.reshape(-1)).squeeze(1)
        if sampling == "random":
            n_keep = int(idx.numel() / downsample)
            perm = torch.randperm(idx.numel(), generator=generator, device="cpu")[:n_keep].to(dev)
            idx = idx[perm.sort().values]
        elif sampling == "stride":
            idx = idx[::downsample]
        else:
            raise ValueError(f"add_from_depth: sampling must be 'random' or 'stride', got {sampling!r}")
        if idx.numel() == 0:
            return 0
        W = image.shape[-1]
        v, u = (idx // W).to(dt), (idx % W).to(dt)
        z = depth.reshape(-1)[idx]
        means = backproject_pixels(u, v, z, K, c2w)
        rgb = image.reshape(image.shape[0], -1)[:, idx].T.contiguous()

        if scale_mode == "knn":
            ps = point_size
            if adaptive_point_size:
                ps = min(0.05, point_size * float(depth.median()))
            scale = torch.sqrt(torch.clamp_min(knn_mean_sq_dist(means), 1e-7) * ps)
        elif scale_mode == "depth":
            scale = z / ((K[0, 0] + K[1, 1]) / 2)
        else:
            raise ValueError(f"add_from_depth: scale_mode must be 'knn' or 'depth', got {scale_mode!r}")
        n = means.shape[0]
        log_s = torch.log(scale)[:, None]
        if not self.isotropic:
            log_s = log_s.repeat(1, 3)
        quats = torch.zeros(n, 4, device=dev, dtype=dt)
        quats[:, 0] = 1.0
        logits = inverse_sigmoid(torch.full((n,), float(init_opacity), device=dev, dtype=dt))
        with torch.no_grad():
            feats = self.color_param.init_features(rgb)
        new = {"means": means, "log_scales": log_s, "quats": quats, "opacity_logits": logits, "features": feats}
        return self.extend(new, optimizer, extras={"kf_id": torch.full((n,), int(kf_id), dtype=torch.long)})

    # ---------------------------------------------------------------------------------------------------
    # densification (3DGS / MonoGS)

    def add_densification_stats(self, viewspace_grad: Tensor, visible: Tensor) -> None:
        """MonoGS ``add_densification_stats``: accumulate ``‖∂L/∂(x, y)_screen‖`` of visible Gaussians.
        ``viewspace_grad`` (N, ≥2), ``visible`` bool (N,)."""
        g = torch.linalg.vector_norm(viewspace_grad[:, :2].to(self.extras["grad_accum"]), dim=-1)
        vis = visible.to(device=self.device, dtype=torch.bool)
        self.extras["grad_accum"][vis] += g[vis]
        self.extras["grad_denom"][vis] += 1

    def densification_grads(self) -> Tensor:
        """Mean accumulated view-space gradient norm per Gaussian (0 where never visible)."""
        return torch.nan_to_num(self.extras["grad_accum"] / self.extras["grad_denom"], nan=0.0)

    def _pad(self, grads: Tensor) -> Tensor:
        g = torch.zeros(len(self), dtype=self.dtype, device=self.device)
        grads = grads.reshape(-1).to(g)
        g[: grads.numel()] = grads[: len(self)]
        return g

    def densify_clone(self, grads: Tensor, grad_threshold: float, scene_extent: float, *,
                      percent_dense: float = 0.01, optimizer=None) -> int:
        """3DGS ``densify_and_clone``: copy the Gaussians with ``grad ≥ grad_threshold`` whose largest scale
        is ``≤ percent_dense · scene_extent`` (small, under-reconstructed). Returns the number cloned."""
        sel = (self._pad(grads) >= grad_threshold) & (self.scales.max(dim=1).values <= percent_dense * scene_extent)
        new = {k: self._params[k].detach()[sel] for k in PARAM_NAMES}
        return self.extend(new, optimizer, extras={k: self.extras[k][sel] for k in ("kf_id", "n_obs")})

    def densify_split(self, grads: Tensor, grad_threshold: float, scene_extent: float, *,
                      percent_dense: float = 0.01, n_split: int = 2, generator: torch.Generator | None = None,
                      optimizer=None) -> int:
        """3DGS ``densify_and_split``: replace each Gaussian with ``grad ≥ grad_threshold`` and largest scale
        ``> percent_dense · scene_extent`` by ``n_split`` children sampled from it (positions
        ``R·N(0, diag(s²)) + μ``, scales ``s / (0.8·n_split)``, same rotation, opacity, colour).
        Gaussians past ``len(grads)`` (e.g. fresh clones) count as zero gradient. Returns the number split."""
        sel = (self._pad(grads) >= grad_threshold) & (self.scales.max(dim=1).values > percent_dense * scene_extent)
        n_sel = int(sel.sum())
        if n_sel == 0:
            return 0
        with torch.no_grad():
            stds = self.scales[sel].repeat(n_split, 1)
            noise = torch.randn(stds.shape, generator=generator, dtype=self.dtype, device="cpu").to(self.device)
            R = quat_to_rotmat(self.quats[sel]).repeat(n_split, 1, 1)
            means = torch.bmm(R, (noise * stds)[..., None])[..., 0] + self.means[sel].repeat(n_split, 1)
            log_s = self.log_scales[sel].repeat(n_split, 1) - math.log(0.8 * n_split)
            new = {"means": means, "log_scales": log_s}
            for k in ("quats", "opacity_logits", "features"):
                t = self._params[k].detach()[sel]
                new[k] = t.repeat(n_split, *([1] * (t.ndim - 1)))
        n_before = len(self)
        self.extend(new, optimizer, extras={k: self.extras[k][sel].repeat(n_split) for k in ("kf_id", "n_obs")})
        keep = torch.ones(len(self), dtype=torch.bool, device=self.device)
        keep[:n_before] = ~sel
        self.prune(keep, optimizer)
        return n_sel

    def densify_and_prune(self, max_grad: float, min_opacity: float, scene_extent: float,
                          max_screen_size: float | None = None, *, percent_dense: float = 0.01,
                          generator: torch.Generator | None = None, optimizer=None) -> dict[str, int]:
        """MonoGS ``densify_and_prune``: clone, split, then prune ``opacity < min_opacity`` (and, with
        ``max_screen_size``, screen radius > it or world scale > 0.1·extent). Resets the gradient stats."""
        grads = self.densification_grads()
        n_clone = self.densify_clone(grads, max_grad, scene_extent, percent_dense=percent_dense, optimizer=optimizer)
        n_split = self.densify_split(grads, max_grad, scene_extent, percent_dense=percent_dense,
                                     generator=generator, optimizer=optimizer)
        with torch.no_grad():
            drop = self.opacities < min_opacity
            if max_screen_size:
                drop |= self.extras["max_radii2d"] > max_screen_size
                drop |= self.scales.max(dim=1).values > 0.1 * scene_extent
        n_pruned = self.prune(~drop, optimizer)
        for k in ("grad_accum", "grad_denom", "max_radii2d"):
            self.extras[k].zero_()
        return {"cloned": n_clone, "split": n_split, "pruned": n_pruned}

    # ---------------------------------------------------------------------------------------------------
    # regulariser

    def isotropy_loss(self) -> Tensor:
        """MonoGS backend (``utils/slam_backend.py``): ``mean |s − mean_axes(s)|`` on ``s = exp(log_scales)``;
        the mapping loss adds it with weight 10. Zero for an empty or isotropic map."""
        s = torch.exp(self._params["log_scales"])
        if s.numel() == 0:
            return s.sum()
        return torch.abs(s - s.mean(dim=1, keepdim=True)).mean()

    # ---------------------------------------------------------------------------------------------------
    # state

    def state_dict(self) -> dict:
        """Tensors (detached, on their device), bookkeeping, colour-module state and the map's settings.
        Restore into a map built with the same colour parameterisation via :meth:`load_state_dict`."""
        return {
            "color_param": self.color_param.name,
            "isotropic": self.isotropic,
            "params": {k: v.detach().clone() for k, v in self._params.items()},
            "extras": {k: v.clone() for k, v in self.extras.items()},
            "color_state": {k: v.detach().clone() for k, v in self.color_param.state_dict().items()},
            "lrs": asdict(self.lrs),
        }

    def load_state_dict(self, sd: dict) -> "GaussianMap":
        """Load :meth:`state_dict` output onto this map's device and dtype. Rebuild any optimiser after."""
        if sd["color_param"] != self.color_param.name:
            raise ValueError(f"load_state_dict: state has color_param {sd['color_param']!r}, map has "
                             f"{self.color_param.name!r}")
        if bool(sd.get("isotropic", False)) != self.isotropic:
            raise ValueError("load_state_dict: isotropic flag differs between state and map")
        self._params = {k: nn.Parameter(sd["params"][k].to(device=self.device, dtype=self.dtype)) for k in PARAM_NAMES}
        self.extras = {k: sd["extras"][k].to(device=self.device, dtype=dt or self.dtype)
                       for k, (dt, _) in EXTRA_BUFFERS.items()}
        self.color_param.load_state_dict(sd["color_state"])
        self.color_param.to(device=self.device, dtype=self.dtype)
        if "lrs" in sd:
            self.lrs = MapLearningRates(**sd["lrs"])
        return self

    def to(self, device: str | torch.device | None = None, dtype: torch.dtype | None = None) -> "GaussianMap":
        """Move every tensor (and the colour module) in place; returns self. Rebuild any optimiser after."""
        self.device = torch.device(device) if device is not None else self.device
        self.dtype = dtype or self.dtype
        self._params = {k: nn.Parameter(v.detach().to(device=self.device, dtype=self.dtype))
                        for k, v in self._params.items()}
        self.extras = {k: v.to(device=self.device, dtype=EXTRA_BUFFERS[k][0] or self.dtype)
                       for k, v in self.extras.items()}
        self.color_param.to(device=self.device, dtype=self.dtype)
        return self

    def __repr__(self) -> str:
        return (f"GaussianMap(n={len(self)}, color_param={self.color_param.name!r}, device={self.device}, "
                f"dtype={self.dtype}, isotropic={self.isotropic})")
