"""Bit depth of the input stream (paper, Method: 8-bit LDR vs 16-bit linear HDR input) and what derives from it."""
from __future__ import annotations


def alpha_threshold_for_bits(bits: int) -> float:
    """The paper's rasterizer alpha threshold: the smallest representable increment of the stream."""
    if bits == 8:
        return 1.0 / 255.0
    if bits == 16:
        return 1.0 / 65535.0
    raise ValueError(f"bitdepth.bits: expected 8 or 16, got {bits}")


#: Exponent of the LDR curve MonoGS's thresholds live in (the 8-bit stream: rawpy gamma (2.2, 0), x_lin = x^2.2).
LDR_GAMMA = 2.2


def radiance_matched_threshold(threshold: float, n_channels: int = 1, gamma: float = LDR_GAMMA) -> float:
    """A threshold on a sum of ``n_channels`` gamma-encoded values → the same radiance on the linear stream.

    ``bitdepth.radiance_matched_masks``: MonoGS's ``rgb_boundary_threshold`` (0.01 on the channel sum) and its
    edge-mask ε (0.01 on the grey value) are 8-bit-gamma numbers; on linear input they drop every pixel darker
    than 8-bit code ≈ 19. A grey pixel at the threshold has ``t / n`` per channel in gamma units, i.e.
    ``(t / n)^2.2`` linear, so the linear threshold is ``n · (t / n)^2.2`` (sum, n = 3: 0.01 → 1.07e-5;
    grey value, n = 1: 0.01 → 4.0e-5). Exact for grey pixels; for coloured ones the two sums are not one
    function of each other and the masks differ only for pixels that sit on the threshold.
    """
    n = int(n_channels)
    return n * (float(threshold) / n) ** float(gamma)


def mask_thresholds(bits: int, radiance_matched: bool, rgb_boundary_threshold: float,
                    edge_eps: float) -> tuple[float, float]:
    """(RGB boundary threshold, edge-mask ε) in the stream's units: converted on the 16-bit stream when
    ``radiance_matched``, MonoGS's values otherwise (the 8-bit stream is already in their units)."""
    if radiance_matched and int(bits) == 16:
        return radiance_matched_threshold(rgb_boundary_threshold, 3), radiance_matched_threshold(edge_eps, 1)
    return float(rgb_boundary_threshold), float(edge_eps)
