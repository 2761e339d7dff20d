"""``engine.optim.adam``: torch's fused Adam where it applies, the same updates as the per-tensor Adam."""
from __future__ import annotations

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
