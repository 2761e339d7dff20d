"""``engine.optim.adam``: torch's fused Adam where it applies, the same updates as the per-tensor Adam."""
from __future__ import annotations

import pytest
import torch

from rawslam_exp.engine.optim import adam


def _run(opt_factory, steps=50):
    g = torch.Generator().manual_seed(0)
    params = [torch.randn(n, generator=g, dtype=torch.float64, requires_grad=True) for n in (3, 3, 1, 1)]
    opt = opt_factory([{"params": [p], "lr": lr} for p, lr in zip(params, (0.003, 0.001, 0.01, 0.01))])
    target = [torch.randn(p.shape, generator=g, dtype=torch.float64) for p in params]
    for _ in range(steps):
        opt.zero_grad(set_to_none=True)
        sum(((p - t) ** 4).sum() for p, t in zip(params, target)).backward()
        opt.step()
    return [p.detach() for p in params], opt


def test_adam_is_fused_on_cpu_and_matches_the_per_tensor_adam():
    fused, opt = _run(adam)
    plain, _ = _run(lambda groups: torch.optim.Adam(groups, fused=False))
    assert opt.defaults["fused"] is True
    for a, b in zip(fused, plain):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-14)


def test_adam_keeps_its_keyword_arguments():
    p = torch.zeros(4, requires_grad=True)
    opt = adam([p], lr=0.5, eps=1e-15)
    assert opt.defaults["lr"] == 0.5 and opt.defaults["eps"] == 1e-15


def test_adam_takes_a_plain_parameter_list():
    p = torch.zeros(2, requires_grad=True)
    assert adam([p]).defaults["fused"] is True


# ------------------------------------------------------------------ GroupedFusedAdam against torch's fused Adam
def _groups(dtype_of, g, device="cpu"):
    """Parameters and groups like a tracking step (four groups, three learning rates) plus a mapping-like
    group of two float32 tensors, one group with weight decay and one maximising."""
    shapes = [(3,), (3,), (1,), (1,), (50, 3), (50, 4), (7,), (5,)]
    params = [torch.randn(s, generator=g, dtype=dtype_of(i)).to(device).requires_grad_(True) for i, s in enumerate(shapes)]
    groups = [{"params": [params[0]], "lr": 0.003}, {"params": [params[1]], "lr": 0.001},
              {"params": [params[2]], "lr": 0.01}, {"params": [params[3]], "lr": 0.01},
              {"params": [params[4], params[5]], "lr": 0.001, "eps": 1e-15},
              {"params": [params[6]], "lr": 0.01, "weight_decay": 0.1},
              {"params": [params[7]], "lr": 0.003, "maximize": True}]
    return params, groups


def _trajectory(make_opt, steps=60, dtype_of=lambda i: torch.float64 if i % 3 == 0 else torch.float32,
                surgery_at=None, device="cpu"):
    """Params after ``steps`` steps on a quartic loss; param 1 gets no gradient every fifth step, the rates of
    group 0 change halfway (a schedule), and at ``surgery_at`` param 4 is replaced by its first 40 rows with
    its state moved (``GaussianMap.prune_optimizer``)."""
    g = torch.Generator().manual_seed(3)
    params, groups = _groups(dtype_of, g, device)
    targets = [torch.randn(p.shape, generator=g, dtype=p.dtype).to(device) for p in params]
    opt = make_opt(groups)
    for k in range(steps):
        if k == steps // 2:
            opt.param_groups[0]["lr"] = 0.0005
        if k == surgery_at:
            old = opt.param_groups[4]["params"][0]
            new = old.detach()[:40].clone().requires_grad_(True)
            state = opt.state.pop(old)
            opt.state[new] = {"step": state["step"], "exp_avg": state["exp_avg"][:40].clone(),
                              "exp_avg_sq": state["exp_avg_sq"][:40].clone()}
            opt.param_groups[4]["params"][0] = new
            params[4], targets[4] = new, targets[4][:40]
        opt.zero_grad(set_to_none=True)
        loss = sum(((p - t) ** 4).sum() for i, (p, t) in enumerate(zip(params, targets)) if not (i == 1 and k % 5 == 0))
        loss.backward()
        opt.step()
    return [p.detach().clone() for p in params], opt


def _torch_fused(groups):
    return torch.optim.Adam(groups, fused=True)


def test_grouped_adam_steps_exactly_as_torch_fused_adam():
    from rawslam_exp.engine.optim import GroupedFusedAdam

    for surgery in (None, 25):
        ours, opt = _trajectory(GroupedFusedAdam, surgery_at=surgery)
        ref, ref_opt = _trajectory(_torch_fused, surgery_at=surgery)
        for a, b in zip(ours, ref):
            assert a.dtype == b.dtype and torch.equal(a, b)
        for p, q in zip([p for gr in opt.param_groups for p in gr["params"]],
                        [p for gr in ref_opt.param_groups for p in gr["params"]]):
            for key in ("step", "exp_avg", "exp_avg_sq"):
                assert torch.equal(opt.state[p][key], ref_opt.state[q][key])


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_grouped_adam_steps_exactly_as_torch_fused_adam_on_cuda():
    from rawslam_exp.engine.optim import GroupedFusedAdam

    ours, _ = _trajectory(GroupedFusedAdam, surgery_at=25, device="cuda")
    ref, _ = _trajectory(_torch_fused, surgery_at=25, device="cuda")
    assert all(a.device.type == "cuda" and torch.equal(a, b) for a, b in zip(ours, ref))


def test_grouped_adam_makes_one_kernel_call_per_hyper_parameter_set(monkeypatch):
    from rawslam_exp.engine.optim import GroupedFusedAdam

    calls = []
    real = torch._fused_adam_
    monkeypatch.setattr(torch, "_fused_adam_", lambda params, *a, **kw: calls.append(len(params)) or real(params, *a, **kw))
    g = torch.Generator().manual_seed(0)
    params = [torch.randn(3, generator=g, requires_grad=True) for _ in range(4)]
    opt = GroupedFusedAdam([{"params": [params[0]], "lr": 0.003}, {"params": [params[1]], "lr": 0.001},
                            {"params": [params[2]], "lr": 0.01}, {"params": [params[3]], "lr": 0.01}])
    for _ in range(3):
        opt.zero_grad()
        sum((p ** 2).sum() for p in params).backward()
        opt.step()
    # the first step initialises the state on torch's path (one call per group), later ones are grouped by lr
    assert calls == [1, 1, 1, 1, 1, 1, 2, 1, 1, 2]


def test_grouped_adam_falls_back_to_torch_for_amsgrad_and_closures():
    from rawslam_exp.engine.optim import GroupedFusedAdam

    ours, _ = _trajectory(lambda groups: GroupedFusedAdam(groups, amsgrad=True), steps=20)
    ref, _ = _trajectory(lambda groups: torch.optim.Adam(groups, fused=True, amsgrad=True), steps=20)
    assert all(torch.equal(a, b) for a, b in zip(ours, ref))
    p = torch.ones(3, requires_grad=True)
    opt = GroupedFusedAdam([p], lr=0.1)

    def closure():
        opt.zero_grad()
        loss = (p ** 2).sum()
        loss.backward()
        return loss

    assert float(opt.step(closure).detach()) == 3.0 and float(opt.step(closure).detach()) < 3.0


def test_grouped_adam_runs_step_hooks_once_each_and_takes_a_pre_hooks_arguments():
    from torch.optim.optimizer import register_optimizer_step_post_hook, register_optimizer_step_pre_hook

    from rawslam_exp.engine.optim import GroupedFusedAdam

    p = torch.ones(3, requires_grad=True)
    opt = GroupedFusedAdam([p], lr=0.1)
    seen = []
    handles = [register_optimizer_step_pre_hook(lambda o, a, k: seen.append("global pre")),
               register_optimizer_step_post_hook(lambda o, a, k: seen.append("global post")),
               opt.register_step_pre_hook(lambda o, a, k: seen.append("pre")),
               opt.register_step_post_hook(lambda o, a, k: seen.append("post"))]
    try:
        for _ in range(2):
            opt.zero_grad()
            (p ** 2).sum().backward()
            opt.step()
    finally:
        for h in handles:
            h.remove()
    assert seen == ["global pre", "pre", "post", "global post"] * 2
    # a pre-hook may hand the step new arguments (here a closure), as in torch's wrapper
    losses = []

    def closure():
        opt.zero_grad()
        loss = (p ** 2).sum()
        loss.backward()
        losses.append(float(loss.detach()))
        return loss

    h = opt.register_step_pre_hook(lambda o, a, k: ((o, closure), {}))
    try:
        opt.step()
    finally:
        h.remove()
    assert len(losses) == 1


def test_grouped_adam_is_labelled_for_torch_profiler_and_zero_grad_keeps_torch_semantics():
    from rawslam_exp.engine.optim import GroupedFusedAdam

    p = torch.ones(3, requires_grad=True)
    opt = GroupedFusedAdam([p], lr=0.1)
    for _ in range(2):
        opt.zero_grad()
        (p ** 2).sum().backward()
        with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
            opt.step()
    assert any(e.name == "Optimizer.step#GroupedFusedAdam.step" for e in prof.events())
    opt.zero_grad(set_to_none=False)
    assert p.grad is not None and not p.grad.any()
    opt.zero_grad()
    assert p.grad is None
