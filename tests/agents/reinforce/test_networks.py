"""Stacked networks' optimiser: Adam over a stack equals one torch Adam per agent; clipping."""

from __future__ import annotations

import torch

from robustlab.agents.reinforce.networks import StackedAdam, clip_grad_norm_per_agent


def test_stacked_adam_equals_separate_torch_adams():
    g = torch.Generator().manual_seed(0)
    lrs = [1e-3, 5e-3, 2e-2]
    stacked = torch.randn(3, 4, 5, generator=g).requires_grad_()
    singles = [stacked[i].detach().clone().requires_grad_() for i in range(3)]
    opts = [torch.optim.Adam([p], lr=lr) for p, lr in zip(singles, lrs, strict=True)]
    adam = StackedAdam([stacked], torch.tensor(lrs))
    for step in range(20):
        grads = torch.randn(3, 4, 5, generator=g)
        active = torch.tensor([True, step % 3 != 0, True])  # agent 1 skips some updates
        stacked.grad = grads.clone()
        adam.step(active)
        for i, (p, opt) in enumerate(zip(singles, opts, strict=True)):
            if active[i]:
                p.grad = grads[i].clone()
                opt.step()
    for i in range(3):
        torch.testing.assert_close(stacked[i].detach(), singles[i].detach(), rtol=1e-6, atol=1e-7)


def test_gradient_clipping_is_per_agent():
    p = torch.zeros(2, 3, requires_grad=True)
    p.grad = torch.tensor([[30.0, 40.0, 0.0], [0.3, 0.4, 0.0]])
    clip_grad_norm_per_agent([p], torch.tensor([5.0, 5.0]))
    torch.testing.assert_close(
        p.grad, torch.tensor([[3.0, 4.0, 0.0], [0.3, 0.4, 0.0]]), rtol=1e-5, atol=0
    )


def test_stacked_rmsprop_agents_equal_torch_rmsprop_beside_adam_agents():
    g = torch.Generator().manual_seed(1)
    lrs = [5e-3, 5e-3, 1e-2]
    rmsprop = torch.tensor([True, False, True])
    stacked = torch.randn(3, 4, 5, generator=g).requires_grad_()
    singles = [stacked[i].detach().clone().requires_grad_() for i in range(3)]
    opts = [
        (torch.optim.RMSprop if rmsprop[i] else torch.optim.Adam)([p], lr=lrs[i])
        for i, p in enumerate(singles)
    ]
    adam = StackedAdam([stacked], torch.tensor(lrs), rmsprop=rmsprop)
    for step in range(20):
        grads = torch.randn(3, 4, 5, generator=g)
        active = torch.tensor([step % 4 != 1, True, True])  # agent 0 skips some updates
        stacked.grad = grads.clone()
        adam.step(active)
        for i, (p, opt) in enumerate(zip(singles, opts, strict=True)):
            if active[i]:
                p.grad = grads[i].clone()
                opt.step()
    for i in range(3):
        torch.testing.assert_close(stacked[i].detach(), singles[i].detach(), rtol=1e-6, atol=1e-7)


def test_adam_only_stack_is_bitwise_unchanged_by_the_rmsprop_option():
    g = torch.Generator().manual_seed(2)
    a = torch.randn(2, 3, generator=g).requires_grad_()
    b = a.detach().clone().requires_grad_()
    plain = StackedAdam([a], torch.tensor([1e-3, 2e-3]))
    flagged = StackedAdam([b], torch.tensor([1e-3, 2e-3]), rmsprop=torch.tensor([False, False]))
    for _ in range(5):
        grads = torch.randn(2, 3, generator=g)
        a.grad, b.grad = grads.clone(), grads.clone()
        plain.step()
        flagged.step()
    assert torch.equal(a.detach(), b.detach())
