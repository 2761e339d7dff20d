"""Rasterizer benchmark: ``python -m rawslam_exp.bench raster [--json FILE] [--quick]``.

Times forward and forward+backward (projection included) of the PyTorch reference and the fast numba
kernel on random SLAM-like scenes (see :func:`make_scene`), side by side in one process, and one
tracking and one mapping iteration (render + ours-HDR loss + backward + Adam) at 160×120 / 10k.

Peak memory (``peak_mb``): the rise of the process's resident-set high-water mark (``VmHWM``) over its
resident size during one forward+backward, after resetting the mark through ``/proc/self/clear_refs``;
this sees numba's and torch's allocations alike (tracemalloc would see neither). Buffers that reuse
memory freed by the previous call do not raise it, so for the fast kernel the field is the larger of
that rise and the bytes of the numpy buffers one call allocates (``fast.LAST_BUFFER_BYTES``,
forward + backward, all alive during the backward).
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

from rawslam_exp.engine.camera import apply_pose_delta, se3_exp
from rawslam_exp.engine.render import rasterize
from rawslam_exp.threads import openmp_wait

SIZES = ((80, 60), (160, 120), (320, 240))
COUNTS = (2000, 10000, 30000)
THRESHOLDS = (1 / 255, 1 / 65535)
# The reference takes seconds per call at these sizes; ≥ 10 repetitions of each would take many minutes.
REFERENCE_SKIP = {(160, 120, 30000), (320, 240, 10000), (320, 240, 30000)}


def make_scene(n: int, width: int, height: int, dtype: torch.dtype = torch.float32, seed: int = 0,
               px_sigma: float = 1.0):
    """A SLAM-like random map: Gaussians seeded from a depth map in front of the camera.

    Pixel positions uniform over the view (10 % margin each side), depths 1–4 m, per-axis pixel
    footprint σ ≈ ``px_sigma``·exp(0.3·N(0, 1)) (≈ the nearest-neighbour spacing of 10k seeds at
    160×120, as MonoGS's initial scales), random rotations and unnormalised quaternions, opacity
    U(0.05, 0.99), linear colours U(−0.1, 1.4). The camera is a generic pose (not identity).
    Returns [means, quats, scales, opacities, colors, w2c] in ``dtype`` and K (float64).
    """
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    f = 0.81 * width
    K = torch.tensor([[f, 0, width / 2 - 0.3], [0, f, height / 2 + 0.2], [0, 0, 1]], dtype=f64)
    z = 1.0 + 3.0 * torch.rand(n, generator=g, dtype=f64)
    u = (torch.rand(n, generator=g, dtype=f64) * 1.2 - 0.1) * width
    v = (torch.rand(n, generator=g, dtype=f64) * 1.2 - 0.1) * height
    means_c = torch.stack([(u - K[0, 2]) / f * z, (v - K[1, 2]) / f * z, z], 1)
    w2c = se3_exp(torch.tensor([0.05, -0.03, 0.02, 0.02, -0.03, 0.01], dtype=f64))
    c2w = torch.linalg.inv(w2c)
    means = means_c @ c2w[:3, :3].T + c2w[:3, 3]
    sig_px = px_sigma * torch.exp(0.3 * torch.randn(n, 3, generator=g, dtype=f64))
    scales = sig_px * z[:, None] / f
    quats = torch.randn(n, 4, generator=g, dtype=f64)
    quats = quats * (0.5 + torch.rand(n, 1, generator=g, dtype=f64))
    opac = 0.05 + 0.94 * torch.rand(n, generator=g, dtype=f64)
    colors = torch.rand(n, 3, generator=g, dtype=f64) * 1.5 - 0.1
    return [t.to(dtype) for t in (means, quats, scales, opac, colors, w2c)] + [K]


# ------------------------------------------------------------------------------------------------------
# memory


def _proc_status_kb(key: str) -> int | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


class PeakRSS:
    """Context manager: ``.mb`` = rise of the RSS high-water mark over the RSS at entry (MB)."""

    def __enter__(self):
        try:
            Path("/proc/self/clear_refs").write_text("5")      # resets VmHWM to the current RSS
            self.reset = True
        except OSError:
            self.reset = False
        self.rss0 = _proc_status_kb("VmRSS") or 0
        self.hwm0 = _proc_status_kb("VmHWM") or 0
        return self

    def __exit__(self, *exc):
        hwm = _proc_status_kb("VmHWM") or 0
        base = self.rss0 if self.reset else self.hwm0
        self.mb = max(0, hwm - base) / 1024
        return False


# ------------------------------------------------------------------------------------------------------
# timing


def _median_ms(fn, reps: int, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _interleaved_medians_ms(fns: dict, reps: int) -> dict:
    """Median ms of each callable, timed in alternation (a, b, a, b, …) so that a change in the machine's
    load during the measurement affects all of them alike: the ratio is what the speed-up reports."""
    times = {k: [] for k in fns}
    for _ in range(reps):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: 1e3 * statistics.median(v) for k, v in times.items()}


def time_cases(impls, width: int, height: int, n: int, thr: float, dtype=torch.float32,
               reps: int = 10, warmup: int = 2) -> list[dict]:
    """Median forward and forward+backward ms of one scene for each implementation (timed side by side,
    interleaved), and each one's peak extra memory."""
    *inputs, K = make_scene(n, width, height, dtype)
    fwd, fwd_bwd, peak = {}, {}, {}
    for impl in impls:
        leaves = [t.clone().requires_grad_(True) for t in inputs]

        def f(impl=impl, leaves=leaves):
            with torch.no_grad():
                rasterize(*leaves, K, width, height, alpha_threshold=thr, impl=impl)

        def fb(impl=impl, leaves=leaves):
            out = rasterize(*leaves, K, width, height, alpha_threshold=thr, impl=impl)
            (out.color.sum() + out.depth.sum() + out.alpha.sum()).backward()
            for t in leaves:
                t.grad = None

        fb()                                   # compile / warm caches outside the memory window
        with PeakRSS() as mem:
            fb()
        peak[impl] = mem.mb
        if impl == "fast":
            from rawslam_exp.engine.render import fast
            peak[impl] = max(peak[impl], sum(fast.LAST_BUFFER_BYTES.values()) / 2**20)
        for _ in range(warmup):
            f()
            fb()
        fwd[impl], fwd_bwd[impl] = f, fb
    fwd_ms = _interleaved_medians_ms(fwd, reps)
    fb_ms = _interleaved_medians_ms(fwd_bwd, reps)
    return [{"impl": impl, "dtype": str(dtype).replace("torch.", ""), "width": width, "height": height,
             "n_gaussians": n, "alpha_threshold": thr, "fwd_ms": round(fwd_ms[impl], 3),
             "fwd_bwd_ms": round(fb_ms[impl], 3), "peak_mb": round(peak[impl], 2)} for impl in impls]


def slam_loop(reps: int = 10, warmup: int = 3, impl: str = "fast") -> dict:
    """One tracking and one mapping iteration at 160×120 / 10k, threshold 1/65535 (ours-HDR loss)."""
    from rawslam_exp.hdr import loss as hl

    width, height, n, thr = 160, 120, 10000, 1 / 65535
    means, quats, scales, opac, colors, w2c, K = make_scene(n, width, height, torch.float32, seed=3)
    cfg = hl.PhotometricConfig()           # reinhard + scharr + SSIM term, 16-bit: ours_hdr
    with torch.no_grad():
        gt_out = rasterize(means, quats, scales, opac, colors, w2c, K, width, height,
                           alpha_threshold=thr, impl=impl)
    gt = gt_out.color.clamp(0, 1)
    gt_depth = gt_out.depth[0]
    weights = hl.tracking_pixel_weights(gt, cfg)
    w2c_start = apply_pose_delta(w2c, torch.tensor([0.01, -0.01, 0.005, 0.004, 0.003, -0.002]))

    # tracking: pose increment + exposure (a, b), MonoGS learning rates
    tau = torch.zeros(6, requires_grad=True)
    a = torch.zeros(1, requires_grad=True)
    b = torch.zeros(1, requires_grad=True)
    opt_t = torch.optim.Adam([{"params": [tau], "lr": 0.002}, {"params": [a, b], "lr": 0.01}])

    def tracking_iter():
        opt_t.zero_grad(set_to_none=True)
        out = rasterize(means, quats, scales, opac, colors, apply_pose_delta(w2c_start, tau), K, width,
                        height, alpha_threshold=thr, impl=impl)
        loss, _ = hl.tracking_loss(out.color, out.depth, gt, gt_depth, cfg=cfg, a=a, b=b, opacity=out.alpha,
                                   pixel_weights=weights)
        loss.backward()
        opt_t.step()

    # mapping: all Gaussian parameters (log colour parameterisation), fixed pose
    p_means = means.clone().requires_grad_(True)
    p_quats = quats.clone().requires_grad_(True)
    p_logs = scales.log().requires_grad_(True)
    p_logit = torch.logit(opac).requires_grad_(True)
    p_feat = torch.log(colors.clamp_min(1e-6)).requires_grad_(True)
    opt_m = torch.optim.Adam([p_means, p_quats, p_logs, p_logit, p_feat], lr=1e-3)
    a0, b0 = torch.zeros(1), torch.zeros(1)

    def mapping_iter():
        opt_m.zero_grad(set_to_none=True)
        out = rasterize(p_means, p_quats, p_logs.exp(), torch.sigmoid(p_logit), p_feat.exp(), w2c, K,
                        width, height, alpha_threshold=thr, impl=impl)
        loss, _ = hl.mapping_loss(out.color, out.depth, gt, gt_depth, cfg=cfg, a=a0, b=b0)
        loss.backward()
        opt_m.step()

    return {"tracking_iter_ms": round(_median_ms(tracking_iter, reps, warmup), 3),
            "mapping_iter_ms": round(_median_ms(mapping_iter, reps, warmup), 3),
            "loss": "rawslam_exp.hdr.loss tracking_loss / mapping_loss, PhotometricConfig() "
                    "(reinhard, scharr, SSIM term, 16-bit)"}


# ------------------------------------------------------------------------------------------------------
# CLI


def run(quick: bool = False, reference: bool = True, progress=None) -> dict:
    """Run all cases; ``quick`` uses fewer sizes and repetitions (a smoke check, not for reporting)."""
    sizes = SIZES[:2] if quick else SIZES
    counts = COUNTS[:2] if quick else COUNTS
    reps = 3 if quick else 10
    cases = []
    for (w, h) in sizes:
        for n in counts:
            for thr in THRESHOLDS:
                impls = ["fast"]
                if reference and (w, h, n) not in REFERENCE_SKIP:
                    impls.insert(0, "reference")
                for r in time_cases(impls, w, h, n, thr, reps=reps, warmup=1 if quick else 2):
                    cases.append(r)
                    if progress:
                        progress(r)
    speedup = {}
    for c in cases:
        if c["impl"] != "fast" or c["alpha_threshold"] != 1 / 255:
            continue
        ref = [r for r in cases if r["impl"] == "reference" and r["alpha_threshold"] == 1 / 255
               and (r["width"], r["height"], r["n_gaussians"]) == (c["width"], c["height"], c["n_gaussians"])]
        if ref:
            speedup[f"{c['width']}x{c['height']}/{c['n_gaussians']}"] = round(ref[0]["fwd_bwd_ms"]
                                                                             / c["fwd_bwd_ms"], 2)
    import numba
    return {"threads": numba.get_num_threads(),
            "torch_threads": torch.get_num_threads(),
            "numba_threading_layer": _threading_layer(),
            **openmp_wait(),
            "cases": cases, "speedup_fwd_bwd": speedup,
            "reference_skipped": sorted(f"{w}x{h}/{n}" for (w, h, n) in REFERENCE_SKIP),
            "slam_loop": slam_loop(reps=3 if quick else 10)}


def _threading_layer() -> str:
    import numba
    try:
        return numba.threading_layer()
    except ValueError:
        return "not initialised"


def _print_table(result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    t = Table(title=f"rasterizer benchmark (median ms; {result['threads']} numba threads, "
                    f"{result['torch_threads']} torch threads, layer {result['numba_threading_layer']})")
    for col in ("impl", "dtype", "size", "N", "threshold", "fwd ms", "fwd+bwd ms", "peak MB"):
        t.add_column(col, justify="right")
    for c in result["cases"]:
        t.add_row(c["impl"], c["dtype"], f"{c['width']}x{c['height']}", str(c["n_gaussians"]),
                  "1/255" if c["alpha_threshold"] == 1 / 255 else "1/65535", f"{c['fwd_ms']:.2f}",
                  f"{c['fwd_bwd_ms']:.2f}", f"{c['peak_mb']:.1f}")
    console.print(t)
    console.print("speed-up fast over reference, fwd+bwd, float32, 1/255:", result["speedup_fwd_bwd"])
    console.print("reference skipped (too slow for ≥ 10 repetitions):", result["reference_skipped"])
    console.print("SLAM loop (160x120/10k, 1/65535):", result["slam_loop"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rawslam_exp.bench raster", description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the results as JSON here")
    ap.add_argument("--quick", action="store_true", help="fewer sizes and repetitions (smoke check)")
    ap.add_argument("--no-reference", action="store_true", help="time the fast kernel only")
    args = ap.parse_args(argv)
    from rich.console import Console
    console = Console()

    def progress(r):
        console.log(f"{r['impl']:9s} {r['width']}x{r['height']} N={r['n_gaussians']} "
                    f"thr={r['alpha_threshold']:.2e}: fwd {r['fwd_ms']:.2f} ms, fwd+bwd {r['fwd_bwd_ms']:.2f} ms")

    result = run(quick=args.quick, reference=not args.no_reference, progress=progress)
    _print_table(result)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
        console.print(f"wrote {args.json}")
    return 0
