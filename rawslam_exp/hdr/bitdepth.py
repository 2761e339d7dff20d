"""Bit depth of the input stream (paper, Method: 8-bit LDR vs 16-bit linear HDR input) and what derives from it."""
from __future__ import annotations


def alpha_threshold_for_bits(bits: int) -> float:
    """The paper's rasterizer alpha threshold: the smallest representable increment of the stream."""
    if bits == 8:
        return 1.0 / 255.0
    if bits == 16:
        return 1.0 / 65535.0
    raise ValueError(f"bitdepth.bits: expected 8 or 16, got {bits}")
