"""Colour parameterisations of the Gaussian map (paper, Method: "HDR Gaussian Splatting module").

A Gaussian stores a feature vector ``f`` (N, D); a :class:`ColorParam` says what it means: how a pixel
colour becomes a feature (``init_features``) and how a feature becomes the linear colour the rasterizer
composites (``colors``). Selected by name through :data:`COLOR_PARAMS` / :func:`make_color_param`.

- ``linear``: MonoGS's view-independent SH-DC colour, ``c = max(0.5 + C0·f, 0)``.
- ``log``: the paper's direct logarithmic parameterisation, ``c = exp(f)``, ``f = log(max(c, 1e-6))``.
- ``mlp``: an LE3D-style three-layer colour MLP with exponential activation, ``c = exp(mlp(f))`` (supplementary
  ablation; ``param.mlp.residual`` restores the older skip form ``exp(f[:3] + mlp(f))``).
"""
from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor, nn

#: Zeroth-order real spherical-harmonics constant, 1 / (2·sqrt(pi)) (3DGS ``sh_utils.C0``).
C0 = 0.28209479177387814

#: Feature learning rate of MonoGS (``opt_params.feature_lr`` in ``configs/rgbd/*/base_config.yaml``).
FEATURE_LR = 0.0025

#: Floor of the log initialisation (paper, Method: epsilon = 1e-6).
LOG_EPS = 1e-6


def rgb_to_sh(rgb: Tensor) -> Tensor:
    """RGB → SH-DC feature, ``f = (c − 0.5) / C0`` (3DGS/MonoGS ``RGB2SH``)."""
    return (rgb - 0.5) / C0


def sh_to_rgb(sh: Tensor) -> Tensor:
    """SH-DC feature → RGB, ``c = 0.5 + C0·f`` (3DGS/MonoGS ``SH2RGB``, degree 0 with the +0.5 offset)."""
    return sh * C0 + 0.5


def log_color_init(rgb: Tensor, eps: float = LOG_EPS) -> Tensor:
    """Paper, Method (HDR GS module): ``f_i = log(max(c_p^k, ε))``, ε = 1e-6."""
    return torch.log(torch.clamp_min(rgb, eps))


def log_color_activation(features: Tensor) -> Tensor:
    """Paper, Method, eq. (exp_param): ``c_i = exp(f_i)``, so ∂L/∂f_i = ∂L/∂c_i · c_i and c_i > 0."""
    return torch.exp(features)


class ColorParam(nn.Module):
    """Interface of a colour parameterisation.

    ``name``: registry key; ``dim``: feature width D; ``lr``: Adam learning rate of the per-Gaussian
    features; ``module_lr``: learning rate of the module's own parameters (only ``mlp`` has any, so
    ``parameters()`` is empty for ``linear`` and ``log``).
    """

    name: str = ""
    dim: int = 3
    lr: float = FEATURE_LR
    module_lr: float = 0.0

    def __init__(self, lr: float = FEATURE_LR):
        """``lr``: the per-Gaussian feature learning rate (``param.feature_lr``; MonoGS 0.0025)."""
        super().__init__()
        self.lr = float(lr)

    def init_features(self, rgb: Tensor) -> Tensor:
        """(N, 3) linear pixel colours → (N, D) features."""
        raise NotImplementedError

    def colors(self, features: Tensor, **ctx) -> Tensor:
        """(N, D) features → (N, 3) activated colour the rasterizer composites."""
        raise NotImplementedError

    def forward(self, features: Tensor, **ctx) -> Tensor:  # nn.Module call syntax
        return self.colors(features, **ctx)


class LinearColor(ColorParam):
    """MonoGS colour (``param=linear``): ``c = max(0.5 + C0·f, 0)``, initialised by ``rgb_to_sh``.

    The clamp is ``torch.clamp_min``: a colour driven below 0 gets no gradient (dead), exactly as the
    3DGS/MonoGS rasterizer's ``computeColorFromSH`` clamp. That is the baseline's behaviour, kept on purpose.
    """

    name = "linear"

    def init_features(self, rgb: Tensor) -> Tensor:
        return rgb_to_sh(rgb)

    def colors(self, features: Tensor, **ctx) -> Tensor:
        return torch.clamp_min(sh_to_rgb(features), 0.0)


class LogColor(ColorParam):
    """Paper's log parameterisation (``param=log``): ``f = log(max(c, 1e-6))``, ``c = exp(f)``."""

    name = "log"

    def init_features(self, rgb: Tensor) -> Tensor:
        return log_color_init(rgb)

    def colors(self, features: Tensor, **ctx) -> Tensor:
        return log_color_activation(features)


class MLPColor(ColorParam):
    """LE3D-style colour MLP with exponential activation (``param=mlp``; paper, supplementary "MLP-based color
    parameterization": "a lightweight three-layer color MLP with exponential activation").

    Default (``param.mlp.residual=false``, the paper's form): ``c = exp(g(f ⊕ d))``, no skip to the log colour;
    ``f`` a per-Gaussian latent of width ``latent_dim`` (default 8), ``g`` a three-layer MLP (``hidden`` = 32,
    ReLU) and ``d`` the optional unit view direction (``use_view_dir=False`` by default; pass
    ``view_dirs=(N, 3)`` to :meth:`colors` when on). Without pre-training the colours must start right, so the
    latent starts as ``[log(max(c, 1e-6)), 0, …]`` and ``g`` starts as the identity on its first three inputs,
    carried through six hidden units as ``relu(x) − relu(−x)`` (exact in floating point); the other hidden
    units start at the default initialisation with a zero output weight, so they get gradient from the first
    step. Any layer can then move the colour: no path bypasses the MLP.

    ``residual=true`` (the old form, a knob): ``c = exp(f[:, :3] + g(f ⊕ d))`` with a zero-initialised last
    layer, the skip connection carrying log c.
    """

    name = "mlp"
    module_lr = 1e-3

    def __init__(self, latent_dim: int = 8, hidden: int = 32, use_view_dir: bool = False, module_lr: float = 1e-3,
                 lr: float = FEATURE_LR, residual: bool = False):
        super().__init__(lr=lr)
        if latent_dim < 3:
            raise ValueError(f"param=mlp: latent_dim must be ≥ 3 (the first three carry log c), got {latent_dim}")
        if not residual and hidden < 6:
            raise ValueError(f"param=mlp: hidden must be ≥ 6 (the identity start uses six units), got {hidden}")
        self.dim = int(latent_dim)
        self.use_view_dir = bool(use_view_dir)
        self.residual = bool(residual)
        self.module_lr = float(module_lr)
        n_in = self.dim + (3 if self.use_view_dir else 0)
        self.mlp = nn.Sequential(
            nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 3)
        )
        if self.residual:
            nn.init.zeros_(self.mlp[-1].weight)
            nn.init.zeros_(self.mlp[-1].bias)
        else:
            self._identity_start()

    @torch.no_grad()
    def _identity_start(self) -> None:
        """g(x)[:3] = x[:3] at initialisation: units 0–2 carry relu(x), 3–5 relu(−x), the output their
        difference."""
        first, mid, last = self.mlp[0], self.mlp[2], self.mlp[4]
        eye = torch.eye(3)
        first.weight[:6].zero_()
        first.weight[:3, :3] = eye
        first.weight[3:6, :3] = -eye
        first.bias[:6].zero_()
        mid.weight[:6].zero_()
        mid.weight[:6, :6] = torch.eye(6)
        mid.bias[:6].zero_()
        last.weight.zero_()
        last.weight[:, :3] = eye
        last.weight[:, 3:6] = -eye
        last.bias.zero_()

    def init_features(self, rgb: Tensor) -> Tensor:
        f = torch.zeros(rgb.shape[0], self.dim, dtype=rgb.dtype, device=rgb.device)
        f[:, :3] = log_color_init(rgb)
        return f

    def colors(self, features: Tensor, view_dirs: Tensor | None = None, **ctx) -> Tensor:
        x = features
        if self.use_view_dir:
            if view_dirs is None:
                raise ValueError("param=mlp with use_view_dir=True: colors() needs view_dirs=(N, 3)")
            x = torch.cat([x, view_dirs.to(x)], dim=-1)
        if self.residual:
            return torch.exp(features[:, :3] + self.mlp(x))
        return torch.exp(self.mlp(x))


#: Registry of colour parameterisations by config name (``param=<name>``).
COLOR_PARAMS: dict[str, Callable[..., ColorParam]] = {
    "linear": LinearColor,
    "log": LogColor,
    "mlp": MLPColor,
}


def make_color_param(name: str, **kw) -> ColorParam:
    """Build the colour parameterisation named ``name`` (``linear`` | ``log`` | ``mlp``)."""
    try:
        cls = COLOR_PARAMS[name]
    except KeyError:
        raise ValueError(f"param: unknown colour parameterisation {name!r}; expected one of "
                         f"{sorted(COLOR_PARAMS)}") from None
    return cls(**kw)

