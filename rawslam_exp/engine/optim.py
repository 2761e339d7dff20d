"""The optimiser every backbone uses: ``torch.optim.Adam``, with torch's fused implementation where it exists.

Why: tracking steps four tiny tensors (rotation, translation, exposure a, b) 50–100 times per frame; the default
per-tensor Adam spends ~0.3 ms of Python and small ops on that, the fused one about 40 % of it. Same algorithm,
hyper-parameters and state layout (``exp_avg``, ``exp_avg_sq``, ``step``: the map's prune / densify state moves
are unchanged); the update rounds differently in the last float bits.

:class:`GroupedFusedAdam` then calls torch's fused kernel once per set of equal hyper-parameters instead of once
per parameter group (a MonoGS tracking step has four groups, three learning rates; a mapping step's keyframe
optimiser up to 22 groups, three learning rates), without ``Adam.step``'s per-group Python. The kernel updates
each tensor from its own gradient, state and step alone, so which call a tensor is in changes no value.
"""
from __future__ import annotations

from itertools import chain

import torch
import torch.optim.optimizer as _optimizer


def _adam_step(hooked: bool):
    """torch's ``Adam.step``, inside ``Optimizer``'s hook and profiler wrapper (``hooked``) or without it. torch
    wraps ``Adam.step`` itself the first time a plain ``Adam`` is built; either way the wrapper runs once."""
    step = torch.optim.Adam.step
    is_wrapped = getattr(step, "hooked", False)
    if hooked:
        return step if is_wrapped else torch.optim.Optimizer.profile_hook_step(step)
    return step.__wrapped__ if is_wrapped else step


class GroupedFusedAdam(torch.optim.Adam):
    """``torch.optim.Adam(fused=True)`` whose :meth:`step` makes the same kernel calls grouped by
    hyper-parameters: one ``torch._foreach_add_`` of the step counters and one ``torch._fused_adam_`` per
    (device, dtype, lr, betas, eps, weight decay, maximize), in place of ``Adam.step``'s loop over parameter
    groups, each with its own state gathering, device grouping and the same two calls.

    The updates are ``torch.optim.Adam``'s bit for bit (``tests/test_optim.py``): ``_fused_adam_`` steps every
    tensor independently. Whatever this path does not cover goes to ``Adam.step`` unchanged: a closure, a
    parameter without state yet (the lazy initialisation), AMSGrad, AdamW's decoupled decay, a tensor learning
    rate or betas, capturable or differentiable groups, a grad scaler's ``grad_scale`` / ``found_inf``, sparse
    gradients. Step hooks run around it as ``Optimizer``'s wrapper runs them; while torch's profiler records,
    torch's own path runs, with its label."""

    def __init__(self, params, **kwargs):
        kwargs["fused"] = True
        super().__init__(params, **kwargs)

    def _grouped_calls(self) -> tuple[dict, dict] | None:
        """({hyper-parameter key: (params, grads, exp_avgs, exp_avg_sqs, steps)}, {device: every step counter
        there}), or None where ``Adam.step`` must run (nothing has been mutated then)."""
        if getattr(self, "grad_scale", None) is not None or getattr(self, "found_inf", None) is not None:
            return None
        calls: dict = {}
        steps_by_device: dict = {}
        for group in self.param_groups:
            lr, (beta1, beta2) = group["lr"], group["betas"]
            if (group["amsgrad"] or group["capturable"] or group["differentiable"]
                    or group.get("decoupled_weight_decay", False) or not group["fused"]
                    or isinstance(lr, torch.Tensor) or isinstance(beta1, torch.Tensor)
                    or isinstance(beta2, torch.Tensor)):
                return None
            for p in group["params"]:
                grad = p.grad
                if grad is None:
                    continue
                state = self.state.get(p)
                if not state or grad.is_sparse:
                    return None
                key = (p.device, p.dtype, lr, beta1, beta2, group["eps"], group["weight_decay"], group["maximize"])
                lists = calls.get(key)
                if lists is None:
                    lists = calls[key] = ([], [], [], [], [])
                lists[0].append(p)
                lists[1].append(grad)
                lists[2].append(state["exp_avg"])
                lists[3].append(state["exp_avg_sq"])
                lists[4].append(state["step"])
                steps_by_device.setdefault(p.device, []).append(state["step"])
        return calls, steps_by_device

    def step(self, closure=None):
        """One Adam step, with ``Optimizer``'s step hooks around it as torch runs them (pre-hooks, which may
        replace the arguments, then the step, then post-hooks). While torch's profiler records: torch's own
        path, with its ``Optimizer.step#…`` label."""
        if torch.autograd._profiler_enabled():
            return _adam_step(hooked=True)(self, closure)
        args, kwargs = ((self,) if closure is None else (self, closure)), {}
        for pre_hook in chain(_optimizer._global_optimizer_pre_hooks.values(), self._optimizer_step_pre_hooks.values()):
            result = pre_hook(self, args, kwargs)
            if result is not None:
                if not (isinstance(result, tuple) and len(result) == 2):
                    raise RuntimeError(f"{pre_hook} must return None or a tuple of (new_args, new_kwargs), "
                                       f"but got {result}.")
                args, kwargs = result
        out = self._step(*args[1:], **kwargs)
        self._optimizer_step_code()
        for post_hook in chain(self._optimizer_step_post_hooks.values(), _optimizer._global_optimizer_post_hooks.values()):
            post_hook(self, args, kwargs)
        return out

    def _step(self, closure=None):
        """The grouped kernel calls where :meth:`_grouped_calls` covers the groups (no-grad mode, as
        ``Adam.step`` runs them), else torch's ``Adam.step``."""
        grouped = None if closure is not None else self._grouped_calls()
        if grouped is None:
            return _adam_step(hooked=False)(self, closure)
        calls, steps_by_device = grouped
        grad_was_enabled = torch.is_grad_enabled()
        torch._C._set_grad_enabled(False)   # in-place updates of leaves that require grad
        try:
            for steps in steps_by_device.values():
                torch._foreach_add_(steps, 1)       # every counter before any kernel reads its own
            for (_, _, lr, beta1, beta2, eps, weight_decay, maximize), (params, grads, avgs, avg_sqs, steps) \
                    in calls.items():
                torch._fused_adam_(params, grads, avgs, avg_sqs, [], steps, amsgrad=False,
                                   lr=lr, beta1=beta1, beta2=beta2, weight_decay=weight_decay, eps=eps,
                                   maximize=maximize, grad_scale=None, found_inf=None)
        finally:
            torch._C._set_grad_enabled(grad_was_enabled)
        return None

    def zero_grad(self, set_to_none: bool = True) -> None:
        """``Optimizer.zero_grad``: with ``set_to_none`` every gradient dropped (its only effect there),
        without the profiler label's overhead; otherwise torch's."""
        if not set_to_none:
            return super().zero_grad(set_to_none=False)
        for group in self.param_groups:
            for p in group["params"]:
                p.grad = None


# Optimizer.__init__ wraps a class's step in its hook and profiler wrapper unless it is marked: this step runs the
# hooks itself, and torch's wrapped step while the profiler records.
GroupedFusedAdam.step.hooked = True


def adam(params, **kwargs) -> torch.optim.Adam:
    """``torch.optim.Adam(params, **kwargs)``: :class:`GroupedFusedAdam` (torch's fused kernels, grouped) when
    every parameter is a floating CPU or CUDA tensor (torch's fused kernels cover both), else the default Adam."""
    groups = list(params)
    tensors = [p for g in groups for p in (g["params"] if isinstance(g, dict) else [g])]
    fusable = bool(tensors) and all(p.is_floating_point() and p.device.type in ("cpu", "cuda") for p in tensors)
    return GroupedFusedAdam(groups, **kwargs) if fusable else torch.optim.Adam(groups, **kwargs)
