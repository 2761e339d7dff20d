"""One seed of one configuration, start to finish: frames → backbone → evaluation → run directory.

``run_seed`` never raises for a failed run: a crash, an early stop or a failure by the rule becomes the
``failed`` status with its reason, and the run directory (the contract in DESIGN.md) is written before anything
is sent to MLflow. The job level (``rawslam_exp.app``) runs each seed in its own process and logs the result.
"""
from __future__ import annotations

import os
import platform
import signal
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from rich.progress import TextColumn

from backbones import BackboneStopped, SceneInfo, make_backbone
from rawslam_exp.config import choice_str
from rawslam_exp.console import progress_bar
from rawslam_exp.data.poses import write_tum_trajectory
from rawslam_exp.eval.evaluate import EvalOutcome, evaluate_result, render_indices_for
from rawslam_exp.records.rundir import (PROGRESS_FILE, system_metrics, utc_now, write_frames, write_json,
                                        write_status)

#: frame at which on-demand faults fire (fault=backbone_exception | nan_map | kill), clamped to the stream
FAULT_FRAME = 3


def set_threads(cfg: DictConfig) -> int:
    """Torch and numba threads for this process (``engine.threads``; default: leave the library's choice)."""
    n = cfg.engine.threads
    if n:
        torch.set_num_threads(int(n))
        try:
            import numba

            numba.set_num_threads(min(int(n), numba.config.NUMBA_NUM_THREADS))
        except Exception:  # numba absent or its layer refuses: torch threads still apply
            pass
    return torch.get_num_threads()


@dataclass
class SeedOutcome:
    seed: int
    status: str
    reason: str | None
    metrics: dict[str, float] = field(default_factory=dict)
    reasons: dict[str, str] = field(default_factory=dict)
    seed_dir: Path | None = None


def open_configured_scene(cfg: DictConfig):
    from rawslam_exp.data.scene import open_scene

    return open_scene(cfg.scene, bitdepth=int(cfg.bitdepth.bits), width=int(cfg.engine.width),
                      height=cfg.engine.height, cache_dir=cfg.engine.cache_dir)


def scene_info(scene) -> SceneInfo:
    return SceneInfo(width=scene.width, height=scene.height, K=torch.as_tensor(scene.K, dtype=torch.float32),
                     bitdepth=scene.bitdepth, n_frames=len(scene.frames), dataset=scene.dataset, name=scene.name)


#: set (to the prepared dtypes, e.g. ``float32``) once numba's cache holds every kernel, compiled in a child
#: process; spawned seeds inherit it and only load
KERNEL_CACHE_ENV = "RAWSLAM_KERNELS_CACHED"


def _compile_kernels_child(dtypes: tuple[str, ...]) -> None:
    from rawslam_exp.engine.render import fast
    from rawslam_exp.hdr import fused

    fast.warm_up(dtypes=dtypes)
    fused.warm_up(dtypes=dtypes)


def _compile_forward_and_mapping_child(dtypes: tuple[str, ...], forward_ready) -> None:
    """One of two compiling children: each dtype's forward (then ``forward_ready[i]`` is set), then the full
    backward of every dtype."""
    from rawslam_exp.engine.render import fast

    for dtype, ready in zip(dtypes, forward_ready):
        fast.warm_up(dtypes=(dtype,), paths=("forward",))
        ready.set()
    fast.warm_up(dtypes=dtypes, paths=("mapping",))


def _compile_photometric_and_tracking_child(dtypes: tuple[str, ...], forward_ready) -> None:
    """The other child: the photometric term's kernels, then, once the other child has cached a dtype's
    forward (which this one then only loads), that dtype's pose-only backward."""
    from rawslam_exp.engine.render import fast
    from rawslam_exp.hdr import fused

    fused.warm_up(dtypes=dtypes)
    for dtype, ready in zip(dtypes, forward_ready):
        ready.wait()
        fast.warm_up(dtypes=(dtype,), paths=("tracking",))


def _compile_in_children(ctx, dtypes: tuple[str, ...], split: bool | None = None) -> bool:
    """Compile every kernel of ``dtypes`` into numba's cache in spawned children; whether all succeeded.

    With ``split`` (None: two or more usable cores) the work is split between two children that run at once (a
    cold float32 cache: 42.4 s in two against 49.2 s in one, both dtypes 74.1 against 97.5 s; ``bench compile``,
    2-core VM, 2026-12-25). They never compile the same function at the same time: numba's per-function cache
    index is read, extended and rewritten by whoever compiles, so two processes adding signatures of one function
    at once can lose one of them, and a run would then compile that kernel for itself (see
    :func:`prepare_kernel_cache` for why that matters). So the forward kernels are compiled by the first child
    only, and the second waits for each dtype's forward before it touches the rasterizer; the two backwards and
    the photometric kernels are distinct functions."""
    from rawslam_exp.threads import usable_cores

    if split is None:
        split = usable_cores() >= 2
    if not split:
        jobs = [ctx.Process(target=_compile_kernels_child, args=(dtypes,), name="kernel-cache")]
        forward_ready = []
    else:
        forward_ready = [ctx.Event() for _ in dtypes]
        jobs = [ctx.Process(target=_compile_forward_and_mapping_child, args=(dtypes, forward_ready),
                            name="kernel-cache-mapping"),
                ctx.Process(target=_compile_photometric_and_tracking_child, args=(dtypes, forward_ready),
                            name="kernel-cache-tracking")]
    for job in jobs:
        job.start()
    jobs[0].join()
    for ready in forward_ready:  # the first child may have died before its forward: the second then compiles it
        ready.set()
    for job in jobs[1:]:
        job.join()
    return all(job.exitcode == 0 for job in jobs)


def prepare_kernel_cache(dtypes=("float32",), split: bool | None = None) -> bool:
    """Have numba's cache hold every kernel signature of ``dtypes`` (the fast rasterizer's and the photometric
    term's), compiled in spawned children, so that this process and every seed it starts *load* them.

    Why not compile here: numba's freshly JIT-compiled code and the same kernels loaded from its cache round
    the rasterizer backward's float32 sums differently (numba/numba#10617 reports the two optimise
    differently). Measured on 2026-12-23: identical forward renders, pose gradients apart by up to 2.3e-3, and a
    60-frame ``bench slam`` ``ours_hdr`` ATE of 0.391 cm compiled against 0.407 cm loaded. So a run on a cold
    cache (a fresh install, the first seed) followed another trajectory than every later run of its config.
    A cache that is already warm costs a few seconds (the children import and load). Returns whether
    the children succeeded; if not (a crash, a script without a ``__main__`` guard), the kernels compile
    in-process as before. Where numba cannot write its cache, every process compiles for itself, as before.
    ``split``: compile in two children at once (:func:`_compile_in_children`; None: where two cores are usable).
    """
    from rawslam_exp.threads import spawn_context

    dtypes = tuple(sorted({str(d).replace("torch.", "") for d in dtypes}))
    ready = set(filter(None, os.environ.get(KERNEL_CACHE_ENV, "").split(",")))
    if set(dtypes) <= ready:
        return True
    if not _compile_in_children(spawn_context(), dtypes, split):
        return False
    os.environ[KERNEL_CACHE_ENV] = ",".join(sorted(ready | set(dtypes)))
    return True


def uses_numba_kernels(cfg: DictConfig) -> bool:
    """Whether a run of ``cfg`` renders or evaluates its loss with our numba kernels (CPU, the fast rasterizer
    or the kernel photometric backward)."""
    return choice_str(cfg.engine.device) == "cpu" and (choice_str(cfg.engine.rasterizer) == "fast" or
                                                       choice_str(cfg.engine.photometric_backward) == "kernel")


def warm_up_kernels(cfg: DictConfig) -> None:
    """Load the numba kernels outside the timed loop: FPS excludes JIT. Every kernel signature of the run's
    dtype is covered: the fast rasterizer's (forward, mapping and tracking backward) and, with
    ``engine.photometric_backward=kernel``, the photometric term's. The kernels are compiled into numba's cache
    by a child process first (:func:`prepare_kernel_cache`), so every run computes with cache-loaded code."""
    if not uses_numba_kernels(cfg):
        return
    dtypes = (choice_str(cfg.engine.dtype),)
    prepare_kernel_cache(dtypes)
    if choice_str(cfg.engine.photometric_backward) == "kernel":
        from rawslam_exp.hdr import fused

        fused.warm_up(dtypes=dtypes)
    if choice_str(cfg.engine.rasterizer) == "fast":
        from rawslam_exp.engine.render import fast

        fast.warm_up(dtypes=dtypes)


def run_frames(cfg: DictConfig, scene, backbone, *, progress: bool = True, label: str = "",
               progress_dir: Path | None = None) -> str | None:
    """Feed every frame to the backbone; returns the early-stop reason, if any. Faults fire here.

    ``progress_dir``: write the frame count to ``<progress_dir>/progress.json`` after each frame instead of
    drawing a bar (a seed running beside others; the job draws the bars)."""
    fault = choice_str(cfg.fault)
    n = len(scene.frames)
    fault_at = min(FAULT_FRAME, max(0, n - 1))
    t0 = time.perf_counter()
    bar = progress_bar(TextColumn("{task.fields[info]}")) if progress and progress_dir is None else None
    task = bar.add_task(label or "frames", total=n, info="") if bar else None
    try:
        if bar:
            bar.start()
        for i, frame in enumerate(scene.frames):
            if i == fault_at and fault == "backbone_exception":
                raise RuntimeError(f"injected fault: exception inside the backbone at frame {i}")
            if i == fault_at and fault == "kill":
                os.kill(os.getpid(), signal.SIGKILL)
            try:
                row = backbone.process(frame)
            except BackboneStopped as stop:
                return str(stop)
            if i == fault_at and fault == "nan_map":
                backbone.poison_map()
            if bar or progress_dir is not None:
                fps = (i + 1) / max(1e-9, time.perf_counter() - t0)
                loss = row.get("loss")
                info = (f"{fps:5.2f} fps  loss {loss if loss is None else f'{loss:.4f}'}  "
                        f"G {row.get('n_gaussians', 0)}  KF {row.get('n_keyframes', 1)}")
                if bar:
                    bar.update(task, advance=1, info=info)
                else:
                    write_json(progress_dir, PROGRESS_FILE, {"done": i + 1, "total": n, "info": info})
    finally:
        if bar:
            bar.stop()
    return None


def save_render_png(path: Path, color: np.ndarray, bitdepth: int) -> None:
    """A linear render as PNG at the run's bit depth (16-bit runs keep 16 bits; the paper's render saving)."""
    img = np.clip(np.asarray(color, dtype=np.float64).transpose(1, 2, 0), 0.0, 1.0)
    scale, dtype = (65535.0, np.uint16) if bitdepth == 16 else (255.0, np.uint8)
    cv2.imwrite(str(path), cv2.cvtColor((img * scale + 0.5).astype(dtype), cv2.COLOR_RGB2BGR))


def write_outputs(seed_dir: Path, scene, result, outcome: EvalOutcome, *, max_renders: int = 3) -> None:
    """Trajectories (TUM, all processed frames), keyframes, per-frame log, renders and figures."""
    idx = list(result.frame_indices)
    ts = np.asarray(scene.timestamps)[idx]
    if idx:
        write_tum_trajectory(seed_dir / "traj_est.txt", ts, result.est_c2w)
        write_tum_trajectory(seed_dir / "traj_gt.txt", ts, np.asarray(scene.gt_c2w)[idx])
    (seed_dir / "keyframes.txt").write_text("".join(f"{k}\n" for k in result.keyframes))
    write_frames(seed_dir, result.frame_log)
    if result.renders:
        (seed_dir / "renders").mkdir(exist_ok=True)
        ids = sorted(result.renders)
        for i in ids[:: max(1, len(ids) // max_renders)][:max_renders]:
            save_render_png(seed_dir / "renders" / f"{i:06d}.png", result.renders[i]["color"], scene.bitdepth)
    try:
        from rawslam_exp.run_figures import exposure_sweep_figure, trajectory_figure

        (seed_dir / "figures").mkdir(exist_ok=True)
        if idx and np.isfinite(result.est_c2w).all():
            trajectory_figure(seed_dir / "figures" / "trajectory.png", np.asarray(scene.gt_c2w)[idx],
                              result.est_c2w, title=f"{scene.dataset}/{scene.name}")
        if result.renders and scene.bitdepth == 16:
            i = sorted(result.renders)[len(result.renders) // 2]
            exposure_sweep_figure(seed_dir / "figures" / "exposure_sweep.png", result.renders[i]["color"],
                                  scene.frames[i].image.numpy())
    except Exception as exc:  # a figure never costs a result
        (seed_dir / "figures_error.txt").write_text(f"{type(exc).__name__}: {exc}\n")


def _numba_target() -> str:
    """The CPU numba compiles the kernels for: runs on different targets round differently in the last bits."""
    try:
        import llvmlite.binding as ll

        return f" (numba target {ll.get_host_cpu_name()})"
    except Exception:  # noqa: BLE001 - provenance only
        return ""


def environment_text(threads: int) -> str:
    """What ran it: interpreter, CPU, threads and the installed packages (pip freeze)."""
    from importlib import metadata

    pkgs = sorted(f"{d.metadata['Name']}=={d.version}" for d in metadata.distributions() if d.metadata["Name"])
    return "\n".join([f"python {platform.python_version()}", f"platform {platform.platform()}",
                      f"cpu {platform.processor() or platform.machine()} x{os.cpu_count()}{_numba_target()}",
                      f"torch_threads {threads}", f"torch {torch.__version__}", "", *pkgs]) + "\n"


def run_seed(cfg: DictConfig, seed: int, seed_dir: str | Path, *, progress: bool | str = True) -> SeedOutcome:
    """Run one seed into ``seed_dir``; never raises for a failed run. ``progress``: True a bar, False none,
    ``"file"`` the frame count in ``<seed_dir>/progress.json`` (seeds side by side, app.run_job)."""
    seed_dir = Path(seed_dir)
    seed_dir.mkdir(parents=True, exist_ok=True)
    (seed_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    write_status(seed_dir, status="running", reason=None, seed=seed, finished=None)
    threads = set_threads(cfg)
    (seed_dir / "env.txt").write_text(environment_text(threads))
    torch.manual_seed(seed)
    np.random.seed(seed)
    scene = result = None
    crashed = None
    try:
        scene = open_configured_scene(cfg)
        backbone = make_backbone(str(cfg.backbone.name), cfg, scene_info(scene), seed)
        warm_up_kernels(cfg)
        with system_metrics(seed_dir, bool(cfg.mlflow.system_metrics)):
            early = run_frames(cfg, scene, backbone, progress=bool(progress), label=f"seed {seed}",
                               progress_dir=seed_dir if progress == "file" else None)
        if progress == "file":
            n = len(scene.frames)
            write_json(seed_dir, PROGRESS_FILE, {"done": n, "total": n, "info": "evaluating"})
        result = backbone.result(render_indices_for(len(scene.frames), int(cfg.eval.every)))
        if early:
            result.early_stop_reason = early
    except Exception as exc:
        crashed = f"{type(exc).__name__}: {exc}"
        (seed_dir / "traceback.txt").write_text(traceback.format_exc())
    reasons: dict[str, str] = {}
    if result is not None and scene is not None:
        lpips_scorer, why = _lpips(cfg)
        if why:
            reasons["lpips"] = why
        outcome = evaluate_result(result, scene, fail_ate_m=cfg.scene.fail_ate_m, eval_every=int(cfg.eval.every),
                                  lpips=lpips_scorer, crashed_reason=crashed, backbone=str(cfg.backbone.name))
        outcome.reasons.update(reasons)
        write_outputs(seed_dir, scene, result, outcome)
    else:
        outcome = EvalOutcome(metrics={}, status="failed", reason=f"crashed: {crashed}", reasons=reasons)
    outcome.metrics["torch_threads"] = float(threads)
    write_json(seed_dir, "metrics.json", outcome.metrics)
    write_json(seed_dir, "absent_metrics.json", outcome.reasons)
    write_status(seed_dir, status=outcome.status, reason=outcome.reason, seed=seed,
                 finished=utc_now())
    return SeedOutcome(seed=seed, status=outcome.status, reason=outcome.reason, metrics=outcome.metrics,
                       reasons=outcome.reasons, seed_dir=seed_dir)


def _lpips(cfg: DictConfig):
    from rawslam_exp.eval.lpips import load_lpips

    return load_lpips(cfg.eval.lpips_weights)
