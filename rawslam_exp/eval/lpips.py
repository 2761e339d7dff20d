"""LPIPS (AlexNet, v0.1), computed only when the weights are on disk; never downloaded, never faked.

Zhang et al. 2018, as MonoGS evaluates it (torchmetrics ``LearnedPerceptualImagePatchSimilarity(net_type="alex",
normalize=True)``). torchvision is not available here, so the AlexNet trunk is defined below with the same
layer indices as ``torchvision.models.alexnet().features``, and its state dict loads unchanged.

``LPIPS(x, y) = Σ_l mean_hw( w_l · (x̂_l − ŷ_l)² )``, ``x̂_l`` the unit-normalised (over channels) ReLU
output of AlexNet layer l on ``(2x − 1 − shift) / scale``, ``w_l`` the learned 1×1 linear head.

Weight files, looked for in this order by ``load_lpips``:

1. ``weights_path`` (config ``eval.lpips_weights``): either a combined file or a directory holding
   ``alexnet-owt-7be5be79.pth`` and ``alex.pth``.
2. the torch hub cache ``torch.hub.get_dir()/checkpoints`` (``$TORCH_HOME/hub/checkpoints``): a combined file
   named ``COMBINED_NAME``, or torchvision's ``alexnet-owt-7be5be79.pth`` plus the linear heads ``alex.pth``
   (from that folder or from an installed ``lpips`` / ``torchmetrics`` package, found without importing it).

Combined file (our format): one ``torch.save``'d flat state dict holding torchvision's trunk keys
``features.{0,3,6,8,10}.{weight,bias}`` and the lpips head keys ``lin{0..4}.model.1.weight`` — i.e.
``{**alexnet_state_dict, **alex_pth}`` without the classifier; extra keys are ignored.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import torch
from torch import nn

ALEXNET_FILE = "alexnet-owt-7be5be79.pth"
HEADS_FILE = "alex.pth"
COMBINED_NAME = "rawslam_lpips_alex.pth"
CHANNELS = (64, 192, 384, 256, 256)
# Ends (exclusive) of the five slices of ``features`` whose outputs LPIPS compares (relu1..relu5).
SLICE_ENDS = (2, 5, 8, 10, 12)
# lpips ScalingLayer constants (ImageNet statistics in [-1, 1] units).
SHIFT = (-0.030, -0.088, -0.188)
SCALE = (0.458, 0.448, 0.450)


class _NetLin(nn.Module):
    """lpips ``NetLinLayer``: dropout + 1×1 conv without bias; the ``model.1`` key layout of ``alex.pth``."""

    def __init__(self, chn_in: int):
        super().__init__()
        self.model = nn.Sequential(nn.Dropout(), nn.Conv2d(chn_in, 1, 1, stride=1, padding=0, bias=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)


def _alexnet_features() -> nn.Sequential:
    """torchvision ``alexnet().features``, same indices (conv at 0, 3, 6, 8, 10)."""
    return nn.Sequential(
        nn.Conv2d(3, 64, kernel_size=11, stride=4, padding=2), nn.ReLU(inplace=False),
        nn.MaxPool2d(kernel_size=3, stride=2),
        nn.Conv2d(64, 192, kernel_size=5, padding=2), nn.ReLU(inplace=False),
        nn.MaxPool2d(kernel_size=3, stride=2),
        nn.Conv2d(192, 384, kernel_size=3, padding=1), nn.ReLU(inplace=False),
        nn.Conv2d(384, 256, kernel_size=3, padding=1), nn.ReLU(inplace=False),
        nn.Conv2d(256, 256, kernel_size=3, padding=1), nn.ReLU(inplace=False),
        nn.MaxPool2d(kernel_size=3, stride=2),
    )


def _unit_normalise(x: torch.Tensor, eps: float = 1e-10) -> torch.Tensor:
    return x / (torch.sqrt((x * x).sum(dim=1, keepdim=True)) + eps)


class LpipsAlex(nn.Module):
    """LPIPS-Alex scorer. ``forward(a, b)``: images in [0, 1], ``(3, H, W)`` or ``(B, 3, H, W)`` → ``(B,)``.

    Differentiable; frozen (``eval()``, no parameter gradients) once loaded by ``load_lpips``.
    """

    def __init__(self):
        super().__init__()
        self.features = _alexnet_features()
        for i, c in enumerate(CHANNELS):
            self.add_module(f"lin{i}", _NetLin(c))
        # Non-persistent: the constants are not part of any weight file.
        self.register_buffer("shift", torch.tensor(SHIFT).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("scale", torch.tensor(SCALE).view(1, 3, 1, 1), persistent=False)

    def _feats(self, x: torch.Tensor) -> list[torch.Tensor]:
        h = (x - self.shift) / self.scale
        out, start = [], 0
        for end in SLICE_ENDS:
            for layer in self.features[start:end]:
                h = layer(h)
            out.append(h)
            start = end
        return out

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        if a.shape != b.shape:
            raise ValueError(f"lpips: shapes differ {tuple(a.shape)} vs {tuple(b.shape)}")
        if a.ndim == 3:
            a, b = a[None], b[None]
        dev, dt = self.shift.device, self.shift.dtype
        # normalize=True in torchmetrics: [0, 1] → [-1, 1].
        fa = self._feats(a.to(dev, dt) * 2.0 - 1.0)
        fb = self._feats(b.to(dev, dt) * 2.0 - 1.0)
        total = 0.0
        for i, (x, y) in enumerate(zip(fa, fb)):
            d = (_unit_normalise(x) - _unit_normalise(y)) ** 2
            total = total + getattr(self, f"lin{i}")(d).mean(dim=(2, 3))
        return total.view(-1)

    def score(self, a, b) -> float:
        """Mean LPIPS of a pair (or batch) as a float, without gradients."""
        with torch.no_grad():
            return float(self(torch.as_tensor(a), torch.as_tensor(b)).mean())


def _package_heads(package: str, rel: str) -> Path | None:
    """``alex.pth`` inside an installed package, located without importing it (lpips imports torchvision)."""
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for loc in spec.submodule_search_locations:
        p = Path(loc) / rel
        if p.is_file():
            return p
    return None


def _candidates(weights_path: str | Path | None) -> tuple[list[tuple[Path, Path | None]], list[str]]:
    """(trunk file, heads file or None when the trunk file is combined) pairs to try, and the places looked."""
    looked: list[str] = []
    cands: list[tuple[Path, Path | None]] = []
    if weights_path is not None:
        p = Path(weights_path).expanduser()
        looked.append(str(p))
        if p.is_file():
            cands.append((p, None))
        elif p.is_dir() and (p / ALEXNET_FILE).is_file() and (p / HEADS_FILE).is_file():
            cands.append((p / ALEXNET_FILE, p / HEADS_FILE))
    hub = Path(torch.hub.get_dir()) / "checkpoints"
    looked.append(str(hub))
    if (hub / COMBINED_NAME).is_file():
        cands.append((hub / COMBINED_NAME, None))
    if (hub / ALEXNET_FILE).is_file():
        heads = next((h for h in (hub / HEADS_FILE,
                                  _package_heads("lpips", "weights/v0.1/alex.pth"),
                                  _package_heads("torchmetrics", "functional/image/lpips_models/alex.pth"))
                      if h is not None and h.is_file()), None)
        if heads is not None:
            cands.append((hub / ALEXNET_FILE, heads))
    return cands, looked


def _load_state(path: Path) -> dict:
    sd = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(sd, dict):
        raise ValueError(f"{path}: expected a state dict, got {type(sd).__name__}")
    return sd


def _build(trunk: Path, heads: Path | None) -> LpipsAlex:
    sd = dict(_load_state(trunk))
    if heads is not None:
        sd.update(_load_state(heads))
    net = LpipsAlex()
    want = net.state_dict()
    missing = [k for k in want if k not in sd]
    if missing:
        src = trunk if heads is None else f"{trunk} + {heads}"
        raise ValueError(f"{src}: missing LPIPS-Alex keys {missing[:4]}{' …' if len(missing) > 4 else ''}")
    net.load_state_dict({k: sd[k] for k in want}, strict=True)
    net.eval()
    net.requires_grad_(False)
    return net


def load_lpips(weights_path: str | Path | None = None, device: str | torch.device = "cpu"
               ) -> tuple[LpipsAlex | None, str | None]:
    """Find LPIPS-Alex weights on disk and build the scorer → ``(scorer, None)`` or ``(None, reason)``.

    The reason (for the ``rawslam.lpips_unavailable`` tag) says where it looked, or which file failed to
    load. Nothing is downloaded.
    """
    cands, looked = _candidates(weights_path)
    errors = []
    for trunk, heads in cands:
        try:
            return _build(trunk, heads).to(device), None
        except Exception as exc:  # a corrupt or foreign file: report it, try the next place
            errors.append(str(exc) if str(trunk) in str(exc) else f"{trunk}: {exc}")
    if errors:
        return None, "LPIPS weights found but unusable: " + "; ".join(errors)
    hub = looked[-1]
    where = f"at {looked[0]} or in" if weights_path is not None else "in"
    return None, (f"no AlexNet weights found {where} the torch hub cache ({hub}: needs {COMBINED_NAME}, "
                  f"or {ALEXNET_FILE} with the lpips heads {HEADS_FILE}); LPIPS needs them locally")
