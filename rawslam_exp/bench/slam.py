"""``python -m rawslam_exp.bench slam [--json FILE] [--profile]``: end-to-end SLAM throughput of ours-HDR vs
vanilla-HDR.

FPS = frames / (tracking + mapping wall time), JIT excluded (the kernels are compiled or loaded from numba's
cache before the clock starts), measured for both methods in one invocation so their ratio is fair.

``--repeats N``: each method N times, in ABBA order (methods forward in even rounds, reversed in odd ones, so a
machine that speeds up or slows down over the invocation affects both alike); the summary is each method's
median FPS and the median of the per-round ours/vanilla ratios (each round's two runs are adjacent in time).
On a shared VM a single run's FPS moved by up to 2.5× within minutes (0.76–1.86 FPS for one commit on
2026-12-20; `docs/benchmarks.md`).

``--interleave``: the methods in lockstep instead, one frame each in turn (:func:`measure_interleaved`), so the
host's drift reaches both within a frame of each other; each round is one interleaved pair, and ``--repeats``
still alternates which method starts.

Trailing ``key=value`` arguments are Hydra overrides applied to every method's run after ``method=`` and
``scene=`` (e.g. the round base's fidelity knobs, to time this engine on the computation an older commit ran);
they are recorded in the JSON.

``--profile``: also the per-phase table (``engine.render.profile``): for tracking and mapping iterations
separately, ms per iteration in rasterizer forward, loss forward, rasterizer backward, the rest of the
backward, optimiser step and bookkeeping (the phase's wall time minus those), iterations per frame and the
thread setup; and a second table with the rasterizer's numba kernels inside those parts (ms per iteration), so
the kernels can be told from the Python and torch around them. The hooks are perf_counter reads; FPS with
``--profile`` is within noise of FPS without.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from rich.table import Table

from rawslam_exp.console import console
from rawslam_exp.threads import openmp_wait

METHODS = ("ours_hdr", "vanilla_hdr")
SIZES = {"smoke": ["debug=smoke"], "default": []}


def threads_info() -> dict:
    import numba

    try:
        layer = numba.threading_layer()
    except ValueError:
        layer = "not initialised"
    return {"torch_threads": torch.get_num_threads(), "numba_threads": numba.get_num_threads(),
            "numba_threading_layer": layer, **openmp_wait()}


def phase_table(prof, res, n_frames: int) -> dict:
    """The per-phase profile of one run: ms per iteration of each part, iterations and renders per frame."""
    totals = {"tracking": res.tracking_s, "mapping": res.mapping_s}
    out = {}
    for phase, total in totals.items():
        row = {k: round(v, 3) for k, v in prof.per_iteration_ms(phase, total).items()}
        row["iterations"] = prof.iterations[phase]
        row["iterations_per_frame"] = round(prof.iterations[phase] / max(1, n_frames), 2)
        row["renders_per_iteration"] = round(prof.renders[phase] / max(1, prof.iterations[phase]), 2)
        row["kernels"] = {k: round(v, 3) for k, v in prof.kernels_per_iteration_ms(phase).items()}
        out[phase] = row
    out["no_grad_renders"] = {"count": prof.renders["no_grad"],
                              "ms_each": round(1e3 * prof.seconds["no_grad"]["raster_fwd"]
                                               / max(1, prof.renders["no_grad"]), 3)}
    return out


def run_overrides(method: str, size: str, *, scene: str, frames: int | None, extra: tuple[str, ...] = ()) -> list[str]:
    """The Hydra overrides of one method's run: method, scene, the size preset, the frame cap, then ``extra``
    (the command line's own, so they win over the preset)."""
    overrides = [f"method={method}", f"scene={scene}", *SIZES[size]]
    if frames:
        overrides.append(f"scene.max_frames={frames}")
    return [*overrides, *extra]


def _prepared(method: str, size: str, *, scene: str, frames: int | None, seed: int = 0,
              extra: tuple[str, ...] = ()):
    """A method's configured scene (decoded outside the clock), warm kernels and a fresh backbone."""
    from backbones import make_backbone
    from rawslam_exp.compose import compose
    from rawslam_exp.runner import open_configured_scene, scene_info, set_threads, warm_up_kernels

    cfg = compose(run_overrides(method, size, scene=scene, frames=frames, extra=extra))
    set_threads(cfg)
    sc = open_configured_scene(cfg)
    if hasattr(sc, "preload"):
        sc.preload()  # decode (or map the cache) outside the timed loop
    warm_up_kernels(cfg)
    return cfg, sc, make_backbone(str(cfg.backbone.name), cfg, scene_info(sc), seed)


def _case(method: str, scene: str, size: str, sc, backbone, wall: float, early, prof) -> dict:
    """One run's row: FPS from the backbone's own tracking + mapping clocks, ATE, map size, threads, profile."""
    from rawslam_exp.eval.trajectory import ate

    res = backbone.result()
    n = res.n_frames
    err = ate(np.asarray(sc.gt_c2w)[res.frame_indices], res.est_c2w).rmse_cm if n >= 3 and res.finite else None
    case = {"method": method, "scene": scene, "size": size, "width": sc.width, "height": sc.height, "n_frames": n,
            "fps": n / max(1e-9, res.tracking_s + res.mapping_s), "wall_fps": n / max(1e-9, wall),
            "tracking_ms_per_frame": 1e3 * res.tracking_s / max(1, n),
            "mapping_ms_per_frame": 1e3 * res.mapping_s / max(1, n), "ate_rmse_cm": err,
            "n_gaussians": res.n_gaussians, "n_keyframes": len(res.keyframes), "early_stop": early,
            **threads_info()}
    if prof is not None:
        case["profile"] = phase_table(prof, res, n)
    return case


def measure(method: str, size: str, *, scene: str, frames: int | None, seed: int = 0,
            profile: bool = False, extra: tuple[str, ...] = ()) -> dict:
    """One method's run on its own."""
    from contextlib import nullcontext

    from rawslam_exp.engine.render.profile import profiling
    from rawslam_exp.runner import run_frames

    cfg, sc, backbone = _prepared(method, size, scene=scene, frames=frames, seed=seed, extra=extra)
    with profiling() if profile else nullcontext() as prof:
        t0 = time.perf_counter()
        early = run_frames(cfg, sc, backbone, progress=True, label=f"{method}/{size}")
        wall = time.perf_counter() - t0
    return _case(method, scene, size, sc, backbone, wall, early, prof)


def measure_interleaved(methods: list[str], size: str, *, scene: str, frames: int | None, seed: int = 0,
                        profile: bool = False, extra: tuple[str, ...] = ()) -> list[dict]:
    """The methods' runs in lockstep, one frame each in turn: frame i of every method before frame i + 1 of any,
    the order alternating per frame (A B, B A, …). Each method's FPS is still its own tracking + mapping time,
    but a host that speeds up or slows down (this VM: 1.5× within 40 minutes) now affects both methods within
    a frame of each other instead of a run apart, so their ratio is the code's and not the host's.

    Each backbone keeps its own state and RNG (``backbones.base``: a seeded generator per backbone), so a run
    computes what it computes alone (``tests/test_bench_slam.py`` checks the trajectories); with ``profile``
    each has its own :class:`~rawslam_exp.engine.render.profile.PhaseProfile`, recording only during its
    frames."""
    from contextlib import nullcontext

    from backbones import BackboneStopped
    from rawslam_exp.console import progress_bar
    from rawslam_exp.engine.render.profile import PhaseProfile, profiling

    runs = {m: _prepared(m, size, scene=scene, frames=frames, seed=seed, extra=extra) for m in methods}
    profs = {m: PhaseProfile() if profile else None for m in methods}
    wall = dict.fromkeys(methods, 0.0)
    early: dict[str, str | None] = dict.fromkeys(methods)
    n = max(len(sc.frames) for _, sc, _ in runs.values())
    with progress_bar() as bar:
        tasks = {m: bar.add_task(f"{m}/{size} (interleaved)", total=len(runs[m][1].frames)) for m in methods}
        for i in range(n):
            for m in abba_order(methods, i):
                _, sc, backbone = runs[m]
                if early[m] is not None or i >= len(sc.frames):
                    continue
                frame = sc.frames[i]
                with profiling(profs[m]) if profile else nullcontext():
                    t0 = time.perf_counter()
                    try:
                        backbone.process(frame)
                    except BackboneStopped as stop:
                        early[m] = str(stop)
                    wall[m] += time.perf_counter() - t0
                bar.update(tasks[m], advance=1)
    return [_case(m, scene, size, runs[m][1], runs[m][2], wall[m], early[m], profs[m]) for m in methods]


PROFILE_COLS = (("raster_fwd", "r.fwd"), ("loss_fwd", "loss"), ("raster_bwd", "r.bwd"),
                ("backward_rest", "bwd rest"), ("optimizer_step", "step"), ("bookkeeping", "other"),
                ("total", "total"))


#: the rasterizer's kernels in data-flow order, the pose-only backward variants in their full kernel's column
KERNEL_COL_OF = {"project_fwd": "proj fwd", "isect_tiles": "isect", "raster_fwd": "raster fwd",
                 "raster_bwd": "raster bwd", "raster_bwd_pose": "raster bwd", "reduce_pairs": "reduce",
                 "project_bwd": "proj bwd", "project_bwd_pose": "proj bwd"}
KERNEL_COLS = tuple(dict.fromkeys(KERNEL_COL_OF.values()))


def print_profile(cases) -> None:
    table = Table(title="per-phase profile, ms per iteration (r. = rasterizer, loss = loss forward, "
                        "other = bookkeeping)")
    for col in ("method", "size", "phase", *(c for _, c in PROFILE_COLS), "it/frame", "renders/it"):
        table.add_column(col, justify="left" if col in ("method", "size", "phase") else "right")
    for c in cases:
        for phase in ("tracking", "mapping"):
            row = c["profile"][phase]
            table.add_row(c["method"], c["size"], phase, *(f"{row[k]:.2f}" for k, _ in PROFILE_COLS),
                          f"{row['iterations_per_frame']:.1f}", f"{row['renders_per_iteration']:.1f}")
    console.print(table)
    if any(c["profile"][ph].get("kernels") for c in cases for ph in ("tracking", "mapping")):
        kt = Table(title="numba kernels of the fast rasterizer, ms per iteration (inside r.fwd and r.bwd; "
                         "tracking runs the pose-only backward kernels)")
        for col in ("method", "phase", *KERNEL_COLS):
            kt.add_column(col, justify="left" if col in ("method", "phase") else "right")
        for c in cases:
            for phase in ("tracking", "mapping"):
                kern = c["profile"][phase].get("kernels", {})
                cells = {col: sum(v for k, v in kern.items() if KERNEL_COL_OF[k] == col) for col in KERNEL_COLS}
                kt.add_row(c["method"], phase, *(f"{cells[col]:.2f}" if any(KERNEL_COL_OF[k] == col for k in kern)
                                                 else "–" for col in KERNEL_COLS))
        console.print(kt)
    c = cases[0]
    console.print(f"threads: torch {c['torch_threads']}, numba {c['numba_threads']} "
                  f"(layer {c['numba_threading_layer']}), OMP_WAIT_POLICY={c['omp_wait_policy'] or 'unset'}, "
                  f"GOMP_SPINCOUNT={c.get('gomp_spincount') or 'unset'}; "
                  "bookkeeping = phase wall time minus the other parts (pose folding, convergence tests, "
                  "densification, pruning, no-grad renders)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rawslam_exp.bench slam", description=__doc__)
    ap.add_argument("--json", help="write the results as JSON here")
    ap.add_argument("--scene", default="synthetic/standard")
    ap.add_argument("--sizes", default="smoke,default", help="comma list of: smoke, default")
    ap.add_argument("--frames", type=int, default=None,
                    help="cap the default-size run at this many frames (default: the whole scene)")
    ap.add_argument("--profile", action="store_true",
                    help="also time each part of the tracking and mapping iterations (per-phase table)")
    ap.add_argument("--methods", default=",".join(METHODS), help=f"comma list of methods (default {','.join(METHODS)})")
    ap.add_argument("--repeats", type=int, default=1,
                    help="run each method this many times in ABBA order; report medians (default 1)")
    ap.add_argument("--interleave", action="store_true",
                    help="run the methods in lockstep, one frame each in turn (order alternating per frame), so a "
                         "host whose speed drifts affects both alike; each round is one interleaved pair")
    ap.add_argument("overrides", nargs="*", metavar="key=value",
                    help="Hydra overrides for every method's run (e.g. loss.clamp_render=true)")
    args = ap.parse_args(argv)
    bad = [o for o in args.overrides if "=" not in o]
    if bad:
        ap.error(f"overrides must be key=value, got {bad}")
    extra = tuple(args.overrides)
    if args.repeats < 1:
        ap.error(f"--repeats must be at least 1, got {args.repeats}")
    methods = args.methods.split(",")
    cases = []
    for size in args.sizes.split(","):
        frames = args.frames if size == "default" else None
        for rnd in range(args.repeats):
            if args.interleave:
                run = measure_interleaved(abba_order(methods, rnd), size, scene=args.scene, frames=frames,
                                          profile=args.profile, extra=extra)
            else:
                run = [measure(m, size, scene=args.scene, frames=frames, profile=args.profile, extra=extra)
                       for m in abba_order(methods, rnd)]
            cases.extend({**case, "repeat": rnd, "interleaved": args.interleave} for case in run)
    table = Table(title=f"SLAM throughput ({torch.get_num_threads()} threads)")
    for col in ("method", "size", "round", "WxH", "frames", "fps", "track ms/f", "map ms/f", "ATE cm"):
        table.add_column(col)
    for c in cases:
        table.add_row(c["method"], c["size"], str(c["repeat"]), f"{c['width']}x{c['height']}", str(c["n_frames"]),
                      f"{c['fps']:.2f}", f"{c['tracking_ms_per_frame']:.0f}", f"{c['mapping_ms_per_frame']:.0f}",
                      "-" if c["ate_rmse_cm"] is None else f"{c['ate_rmse_cm']:.2f}")
    console.print(table)
    if args.profile:
        print_profile(cases)
    summary = summarise(cases)
    if extra:
        console.print(f"overrides for every run: {' '.join(extra)}")
    for size, row in summary.items():
        fps = ", ".join(f"{m} {v['median_fps']:.2f}" for m, v in row["methods"].items())
        console.print(f"{size}: median FPS over {args.repeats} round(s): {fps}")
        if row.get("ratio_median") is not None:
            console.print(f"{size}: FPS ours_hdr / vanilla_hdr = {row['ratio_median']:.2f} (median of the rounds: "
                          f"{', '.join(f'{r:.2f}' for r in row['ratios'])}; paper: 1.22 / 1.08 = 1.13)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"threads": torch.get_num_threads(), **threads_info(), "repeats": args.repeats,
                       "interleaved": args.interleave, "overrides": list(extra),
                       "summary": summary, "cases": cases}, fh, indent=2)
    return 0


def abba_order(methods: list[str], rnd: int) -> list[str]:
    """The methods in round ``rnd``: as given in even rounds, reversed in odd ones (A B, B A, A B, …)."""
    return list(methods) if rnd % 2 == 0 else list(reversed(methods))


def summarise(cases: list[dict]) -> dict:
    """Per size: each method's FPS per round and their median, and (with both ``ours_hdr`` and ``vanilla_hdr``)
    the ours/vanilla ratio of each round and the median of those ratios."""
    out = {}
    for size in dict.fromkeys(c["size"] for c in cases):
        rows = [c for c in cases if c["size"] == size]
        methods = {m: [c["fps"] for c in rows if c["method"] == m] for m in dict.fromkeys(c["method"] for c in rows)}
        entry = {"methods": {m: {"fps": v, "median_fps": float(np.median(v))} for m, v in methods.items()}}
        if {"ours_hdr", "vanilla_hdr"} <= set(methods):
            by_round = {}
            for c in rows:
                by_round.setdefault(c["repeat"], {})[c["method"]] = c["fps"]
            ratios = [r["ours_hdr"] / r["vanilla_hdr"] for _, r in sorted(by_round.items())
                      if {"ours_hdr", "vanilla_hdr"} <= set(r)]
            entry.update(ratios=ratios, ratio_median=float(np.median(ratios)))
        out[size] = entry
    return out
