"""Per-phase timing of optimiser iterations around the rasterizer (``bench slam --profile``).

``with profiling() as prof:`` records, for tracking and mapping iterations separately, wall time in:
rasterizer forward (``rasterize`` calls), loss forward (from a render's end to the next render or to the
backward: the loss and the graph building around it), rasterizer backward (the fast kernel's autograd
backward; 0 for ``impl="reference"``, whose backward is autograd's own), the rest of the backward
(autograd and the loss's backward), and optimiser steps. Nothing is changed in what is computed: the hooks
are ``perf_counter`` reads installed only inside the context (``torch.Tensor.backward`` wrapped, torch's
global optimiser step hooks) and removed on exit.

The phase is inferred from the render, so backbones need no change: a render under autograd whose map
tensors (means, quats, scales, opacities, colours) do not require grad is a tracking render (the map is
frozen, only the pose is optimised); one where they do is a mapping render; a render without autograd is
counted apart (``no_grad``). A backward belongs to the phase of the renders before it, a step to the phase
of the backward before it. An iteration is one backward. ``kernels`` splits the fast rasterizer's part
further, per numba kernel (forward: projection, tile binning, compositing; backward: compositing backward,
pair reduction, projection backward), so the kernels can be told from the Python and torch around them.
Everything else in a phase (pose folding, convergence tests, densification, pruning, no-grad renders) is the
caller's "bookkeeping": the phase's total minus the parts above.
"""
from __future__ import annotations

import time
from contextlib import contextmanager

import torch

__all__ = ["PhaseProfile", "profiling", "active", "PHASES", "PARTS"]

PHASES = ("tracking", "mapping", "no_grad")
PARTS = ("raster_fwd", "loss_fwd", "raster_bwd", "backward_rest", "optimizer_step")

_ACTIVE: "PhaseProfile | None" = None


def active() -> "PhaseProfile | None":
    """The profile being recorded, or None (the rasterizer's hooks cost one global read when off)."""
    return _ACTIVE


class PhaseProfile:
    """Accumulated seconds per (phase, part), iterations (backwards) and renders per phase."""

    def __init__(self) -> None:
        self.seconds = {ph: dict.fromkeys(PARTS, 0.0) for ph in PHASES}
        self.iterations = dict.fromkeys(PHASES, 0)
        self.renders = dict.fromkeys(PHASES, 0)
        self.kernels: dict[str, dict[str, float]] = {ph: {} for ph in PHASES}   # seconds per numba kernel
        self._render_phase = "tracking"           # phase of the render in progress
        self._loss_since: float | None = None     # end of the last grad render, while its loss is built
        self._grad_phase = "tracking"             # phase of the last grad render
        self._bwd_phase = "tracking"              # phase of the last backward (for the step after it)
        self._raster_bwd = 0.0                    # rasterizer backward inside the current backward
        self._step_t0 = 0.0

    # ---- hooks called by the rasterizer
    @staticmethod
    def phase_of(map_tensors, w2c) -> str:
        if not torch.is_grad_enabled():
            return "no_grad"
        if any(t.requires_grad for t in map_tensors):
            return "mapping"
        return "tracking" if w2c.requires_grad else "no_grad"

    def render_start(self, phase: str = "tracking") -> float:
        t = time.perf_counter()
        self._render_phase = phase
        self._close_loss(t)
        return t

    def render_end(self, phase: str, t0: float) -> None:
        t = time.perf_counter()
        self.seconds[phase]["raster_fwd"] += t - t0
        self.renders[phase] += 1
        if phase != "no_grad":
            self._grad_phase = phase
            self._loss_since = t

    def add_raster_backward(self, seconds: float) -> None:
        self._raster_bwd += seconds

    def add_kernel(self, name: str, seconds: float, *, backward: bool = False) -> None:
        """A numba kernel's wall time, in the phase of the render in progress (forward) or of the backward."""
        kern = self.kernels[self._grad_phase if backward else self._render_phase]
        kern[name] = kern.get(name, 0.0) + seconds

    # ---- hooks on torch
    def _close_loss(self, t: float) -> None:
        if self._loss_since is not None:
            self.seconds[self._grad_phase]["loss_fwd"] += t - self._loss_since
            self._loss_since = None

    def backward(self, original, tensor, *args, **kwargs):
        t0 = time.perf_counter()
        self._close_loss(t0)
        phase = self._grad_phase
        self._raster_bwd = 0.0
        try:
            return original(tensor, *args, **kwargs)
        finally:
            total = time.perf_counter() - t0
            self.seconds[phase]["raster_bwd"] += self._raster_bwd
            self.seconds[phase]["backward_rest"] += total - self._raster_bwd
            self.iterations[phase] += 1
            self._bwd_phase = phase

    def backward_done(self, t0: float, raster_seconds: float) -> None:
        """A backward formed without autograd (the fused tracking step) that began at ``t0``, of which
        ``raster_seconds`` in the rasterizer: counted as :meth:`backward` counts one."""
        t = time.perf_counter()
        self._close_loss(t0)
        phase = self._grad_phase
        self.seconds[phase]["raster_bwd"] += raster_seconds
        self.seconds[phase]["backward_rest"] += (t - t0) - raster_seconds
        self.iterations[phase] += 1
        self._bwd_phase = phase

    def step_pre(self, *_args) -> None:
        self._step_t0 = time.perf_counter()

    def step_post(self, *_args) -> None:
        self.seconds[self._bwd_phase]["optimizer_step"] += time.perf_counter() - self._step_t0

    # ---- report
    def per_iteration_ms(self, phase: str, phase_total_s: float | None = None) -> dict:
        """ms per iteration of each part; with the phase's total wall time also ``bookkeeping`` (the rest)."""
        n = max(1, self.iterations[phase])
        out = {part: 1e3 * s / n for part, s in self.seconds[phase].items()}
        if phase_total_s is not None:
            out["bookkeeping"] = 1e3 * (phase_total_s - sum(self.seconds[phase].values())) / n
            out["total"] = 1e3 * phase_total_s / n
        return out

    def kernels_per_iteration_ms(self, phase: str) -> dict:
        """ms per iteration of each numba kernel of the fast rasterizer in ``phase`` (no-grad renders: per render)."""
        n = max(1, self.renders[phase] if phase == "no_grad" else self.iterations[phase])
        return {name: 1e3 * s / n for name, s in sorted(self.kernels[phase].items())}


@contextmanager
def profiling(prof: PhaseProfile | None = None):
    """Record a :class:`PhaseProfile` while the block runs (not reentrant); ``prof``: go on recording into
    that one (``bench slam --interleave`` keeps one per method and records each only during its frames)."""
    global _ACTIVE
    if _ACTIVE is not None:
        raise RuntimeError("engine.render.profile.profiling() is already active")
    from torch.optim.optimizer import register_optimizer_step_post_hook, register_optimizer_step_pre_hook

    prof = PhaseProfile() if prof is None else prof
    original = torch.Tensor.backward

    def backward(tensor, *args, **kwargs):
        return prof.backward(original, tensor, *args, **kwargs)

    handles = [register_optimizer_step_pre_hook(prof.step_pre), register_optimizer_step_post_hook(prof.step_post)]
    torch.Tensor.backward = backward
    _ACTIVE = prof
    try:
        yield prof
    finally:
        prof._close_loss(time.perf_counter())  # a loss still being built when recording stops ends here
        _ACTIVE = None
        torch.Tensor.backward = original
        for h in handles:
            h.remove()
