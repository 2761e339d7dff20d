"""The one frame type every loader yields and every backbone consumes."""
from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class Frame:
    """One RGB-D frame on the engine's grid.

    Images are channel-first ``(3, H, W)`` float32, normalised by 255 (8-bit) or 65535 (16-bit), never
    rescaled otherwise (PSNR-µ relies on the fixed global scale). Depth is ``(H, W)`` float32 in metres,
    0 where invalid. ``pose_c2w`` is the ground-truth camera-to-world ``(4, 4)`` float64 (OpenCV camera
    axes: x right, y down, z forward).
    """

    index: int  # position in the stream after stride / max-frames
    frame_id: str  # stem on disk (RawSLAM) or TUM rgb timestamp string
    timestamp: float  # seconds
    image: torch.Tensor
    depth: torch.Tensor
    K: torch.Tensor  # (3, 3) float32, scaled to the engine grid
    pose_c2w: torch.Tensor
    bitdepth: int
    exposure: float | None = None  # exposure time in seconds when known (synthetic scenes)
    radiance: torch.Tensor | None = None  # noise-free linear radiance (3, H, W), synthetic 16-bit only

    @property
    def height(self) -> int:
        return int(self.image.shape[-2])

    @property
    def width(self) -> int:
        return int(self.image.shape[-1])
