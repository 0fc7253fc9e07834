"""A stack of A independent MLPs evaluated by one batched matmul, and Adam over such stacks.

Layer ``l`` of agent ``i`` is ``weight[l][i]`` (``(in, out)``) and ``bias[l][i]`` (``(1, out)``);
one ``torch.baddbmm`` per layer serves all agents. Each agent's weights are drawn from its own
``torch.Generator``, in the same order whether it is stacked with others or alone.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch


def init_mlp(
    sizes: Sequence[int], generator: torch.Generator, init: str
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """One agent's ``[(weight (in, out), bias (out,)), ...]`` for layer sizes ``sizes``.

    ``init="normal"``: weights N(0, 1), biases 0 (the lab's ``init_weights``). ``init="torch"``:
    ``nn.Linear``'s default, U(±1/√in) for weights and biases.
    """
    layers = []
    for fan_in, fan_out in itertools.pairwise(sizes):
        if init == "normal":
            w = torch.randn(fan_in, fan_out, generator=generator)
            b = torch.zeros(fan_out)
        elif init == "torch":
            bound = 1.0 / math.sqrt(fan_in)
            w = (torch.rand(fan_in, fan_out, generator=generator) * 2 - 1) * bound
            b = (torch.rand(fan_out, generator=generator) * 2 - 1) * bound
        else:
            raise ValueError(f"init: expected 'normal' or 'torch', got {init!r}")
        layers.append((w, b))
    return layers


class StackedMLP:
    """A independent MLPs with identical layer sizes; parameters carry a leading agent axis.

    Args:
        per_agent: for each agent, its layers from :func:`init_mlp`.
        activation: ``"relu"`` or ``"tanh"`` between layers (none after the last).
    """

    def __init__(
        self, per_agent: Sequence[list[tuple[torch.Tensor, torch.Tensor]]], activation: str
    ):
        if activation not in ("relu", "tanh"):
            raise ValueError(f"activation: expected 'relu' or 'tanh', got {activation!r}")
        self.activation = activation
        n_layers = len(per_agent[0])
        self.weights = [
            torch.stack([layers[j][0] for layers in per_agent]).requires_grad_()
            for j in range(n_layers)
        ]
        self.biases = [
            torch.stack([layers[j][1] for layers in per_agent]).unsqueeze(1).requires_grad_()
            for j in range(n_layers)
        ]

    @property
    def parameters(self) -> list[torch.Tensor]:
        """All parameter tensors, each ``(A, ...)``."""
        return [*self.weights, *self.biases]

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """``(A, B, in)`` inputs → ``(A, B, out)`` outputs, agent ``i`` through network ``i``."""
        act = torch.relu if self.activation == "relu" else torch.tanh
        last = len(self.weights) - 1
        for j, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            if j < last:
                x = act(x)
        return x

    def agent_layers(self, i: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Agent ``i``'s layers, detached, in ``nn.Linear``'s layout ``(W (out, in), b (out,))``."""
        return [
            (w[i].detach().T.contiguous(), b[i, 0].detach().clone())
            for w, b in zip(self.weights, self.biases, strict=True)
        ]


class StackedAdam:
    """Adam on parameters with a leading agent axis: per-agent learning rate and step count.

    Adam is elementwise, so one instance over stacked tensors equals A separate
    ``torch.optim.Adam`` (default betas and eps) on the agents' slices; agents where ``active`` is
    False keep their parameters and moments untouched (they have finished training).

    Agents where ``rmsprop`` is True take ``torch.optim.RMSprop``'s step instead (defaults:
    ``v ← α v + (1 − α) g²``, ``p ← p − lr · g / (√v + ε)``, α = :attr:`RMSPROP_ALPHA`, ε = 1e-8,
    no momentum, not centred), in the same stack.
    """

    RMSPROP_ALPHA = 0.99
    """``torch.optim.RMSprop``'s default smoothing constant α."""

    def __init__(
        self,
        params: Sequence[torch.Tensor],
        lr: torch.Tensor,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        rmsprop: torch.Tensor | None = None,
    ):
        self.params = list(params)
        self.lr = lr.to(torch.float64)
        self.beta1, self.beta2 = betas
        self.eps = eps
        self.rmsprop = (
            torch.zeros(len(lr), dtype=torch.bool) if rmsprop is None else rmsprop.to(torch.bool)
        )
        if self.rmsprop.shape != (len(lr),):
            raise ValueError(f"rmsprop: expected shape ({len(lr)},), got {tuple(rmsprop.shape)}")
        self.steps = torch.zeros(len(lr), dtype=torch.float64)
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]

    @torch.no_grad()
    def step(self, active: torch.Tensor | None = None) -> None:
        """One Adam step with the gradients in ``p.grad`` for the agents where ``active``."""
        n = len(self.steps)
        active = torch.ones(n, dtype=torch.bool) if active is None else active
        self.steps += active.to(torch.float64)
        steps = self.steps.clamp_min(1)
        bc1 = 1 - self.beta1**steps
        bc2_sqrt = (1 - self.beta2**steps).sqrt()
        step_size = (self.lr / bc1).to(torch.float32)
        all_active = bool(active.all())
        any_rmsprop = bool(self.rmsprop.any())
        rms_lr = self.lr.to(torch.float32)
        for p, m, v in zip(self.params, self.exp_avg, self.exp_avg_sq, strict=True):
            if p.grad is None:
                continue
            shape = (n,) + (1,) * (p.dim() - 1)
            g = p.grad
            new_m = m.lerp(g, 1 - self.beta1)
            new_v = v * self.beta2 + (1 - self.beta2) * g * g
            denom = new_v.sqrt() / bc2_sqrt.to(torch.float32).view(shape) + self.eps
            new_p = p - step_size.view(shape) * (new_m / denom)
            if any_rmsprop:  # Adam's arithmetic is untouched for the Adam agents
                rms = self.rmsprop.view(shape)
                rms_v = v * self.RMSPROP_ALPHA + (1 - self.RMSPROP_ALPHA) * g * g
                rms_p = p - rms_lr.view(shape) * (g / (rms_v.sqrt() + self.eps))
                new_m = torch.where(rms, m, new_m)
                new_v = torch.where(rms, rms_v, new_v)
                new_p = torch.where(rms, rms_p, new_p)
            if all_active:
                m.copy_(new_m)
                v.copy_(new_v)
                p.copy_(new_p)
            else:
                keep = active.view(shape)
                m.copy_(torch.where(keep, new_m, m))
                v.copy_(torch.where(keep, new_v, v))
                p.copy_(torch.where(keep, new_p, p))

    def zero_grad(self) -> None:
        """Drop the gradients."""
        for p in self.params:
            p.grad = None


def clip_grad_norm_per_agent(params: Sequence[torch.Tensor], max_norm: torch.Tensor) -> None:
    """Scale each agent's gradients so that its global L2 norm is at most ``max_norm[i]``.

    ``max_norm`` is ``(A,)``; ``inf`` leaves that agent unclipped. Norms are per agent, so one
    agent's large gradient never shrinks another's.
    """
    grads = [p.grad for p in params if p.grad is not None]
    if not grads or bool(torch.isinf(max_norm).all()):
        return
    sq = sum(g.reshape(g.shape[0], -1).pow(2).sum(1) for g in grads)
    scale = (max_norm / (sq.sqrt() + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(scale.view((-1,) + (1,) * (g.dim() - 1)))
