"""Agents that share network shapes, stacked: one forward for all of them, one batched update.

A :class:`AgentStack` holds, for A agents, the policy networks (a :class:`StackedMLP`), the
log-std parameters, the critics of value baselines and one :class:`StackedAdam` per network, plus
each agent's hyper-parameters as ``(A,)`` tensors, so that mixed variants (baselines,
standardisation, σ, learning rates, discounts) update together with no per-agent Python.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from robustlab.agents.reinforce import losses as rm
from robustlab.agents.reinforce.config import ReinforceConfig
from robustlab.agents.reinforce.networks import (
    StackedAdam,
    StackedMLP,
    clip_grad_norm_per_agent,
    init_mlp,
)
from robustlab.agents.reinforce.policy import ReinforcePolicy

_BASELINE_CODES = {"none": 0, "constant": 1, "average": 2, "value": 3}


def stack_key(config: ReinforceConfig) -> tuple[Any, ...]:
    """Agents with equal keys have equal tensor shapes and can share one stack."""
    critic = config.baseline.hidden_sizes if config.baseline.kind == "value" else None
    return (config.is_gaussian, config.hidden_sizes, config.activation, critic)


class AgentStack:
    """A agents with the same network shapes, acting and learning as one batch.

    Args:
        configs: the agents' configs (equal :func:`stack_key`).
        generators: one seeded ``torch.Generator`` per agent; the networks are drawn from it here
            (policy first, then critic), in the same order for an agent alone or stacked.
        obs_dim: observation size.
        action_space: ``{"kind": "box", "low": [...], "high": [...]}`` or
            ``{"kind": "discrete", "n": K}``.
    """

    def __init__(
        self,
        configs: Sequence[ReinforceConfig],
        generators: Sequence[torch.Generator],
        obs_dim: int,
        action_space: dict[str, Any],
    ):
        if len({stack_key(c) for c in configs}) != 1:
            raise ValueError("AgentStack: all configs must have the same network shapes")
        first = configs[0]
        self.configs = list(configs)
        self.action_space = action_space
        self.gaussian = first.is_gaussian
        out_dim = len(action_space["low"]) if self.gaussian else int(action_space["n"])
        self.out_dim = out_dim
        sizes = [obs_dim, *first.hidden_sizes, out_dim]
        critic_sizes = (
            [obs_dim, *first.baseline.hidden_sizes, 1] if first.baseline.kind == "value" else None
        )
        policy_layers, critic_layers = [], []
        for c, g in zip(configs, generators, strict=True):
            policy_layers.append(init_mlp(sizes, g, c.init))
            if critic_sizes is not None:
                critic_layers.append(init_mlp(critic_sizes, g, c.init))
        self.net = StackedMLP(policy_layers, first.activation)
        self.critic = StackedMLP(critic_layers, first.activation) if critic_sizes else None

        def per_agent(values: list[float], dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.tensor(values, dtype=dtype)

        n = len(configs)
        params = self.net.parameters
        self.log_std = None
        if self.gaussian:
            init_log_std = [0.5 * math.log(c.sigma2) for c in configs]
            self.log_std = (
                per_agent(init_log_std).view(n, 1, 1).repeat(1, 1, out_dim).requires_grad_()
            )
            self.learned_std = per_agent([c.policy == "gaussian_learned" for c in configs], bool)
            self.clipped_log_prob = per_agent([c.log_prob == "clipped" for c in configs], bool)
            self.low = torch.tensor(action_space["low"], dtype=torch.float32)
            self.high = torch.tensor(action_space["high"], dtype=torch.float32)
            params = [*params, self.log_std]
        self.adam = StackedAdam(
            params,
            per_agent([c.lr for c in configs]),
            rmsprop=per_agent([c.optimizer == "rmsprop" for c in configs], bool),
        )
        self.critic_adam = (
            StackedAdam(self.critic.parameters, per_agent([c.baseline.lr for c in configs]))
            if self.critic is not None
            else None
        )
        self.gamma = np.array([c.gamma for c in configs])
        self.standardize = per_agent([c.standardize for c in configs], bool)
        self.reduce_mean = per_agent([c.loss_reduction == "mean" for c in configs], bool)
        self.max_grad_norm = per_agent([c.max_grad_norm or math.inf for c in configs])
        self.baseline_code = per_agent(
            [_BASELINE_CODES[c.baseline.kind] for c in configs], torch.int64
        )
        self.constant = per_agent([getattr(c.baseline, "value", 0.0) for c in configs])
        self.average = per_agent([getattr(c.baseline, "initial", 0.0) for c in configs])
        self.average_rate = per_agent([getattr(c.baseline, "rate", None) or 0.0 for c in configs])
        self.average_count = torch.zeros(n)

    def __len__(self) -> int:
        return len(self.configs)

    def std(self) -> torch.Tensor:
        """``(A, 1, d)`` current standard deviations (Gaussian stacks)."""
        return torch.exp(self.log_std.detach())

    @torch.no_grad()
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``(A, B, obs_dim)`` → ``(A, B, out)`` means (Gaussian) or logits, without gradient."""
        return self.net(obs)

    def _log_std(self) -> torch.Tensor:
        # Fixed-σ agents see their log-std as a constant, so its gradient (and Adam step) is 0.
        keep = self.learned_std.view(-1, 1, 1)
        return torch.where(keep, self.log_std, self.log_std.detach())

    def log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``(A, T)`` log π(a_t | s_t) under the current parameters, with gradient."""
        out = self.net(obs)
        if not self.gaussian:
            return rm.categorical_log_prob(out, actions)
        log_std = self._log_std()
        logp = rm.gaussian_log_prob(actions, out, log_std)
        if bool(self.clipped_log_prob.any()):
            clipped = rm.clipped_gaussian_log_prob(actions, out, log_std, self.low, self.high)
            logp = torch.where(self.clipped_log_prob.view(-1, 1), clipped, logp)
        return logp

    def advantages(
        self, returns: torch.Tensor, mask: torch.Tensor, obs: torch.Tensor, active: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """``(targets, advantages, values)`` for this round; moves the average baselines on.

        ``targets`` are the returns after optional standardisation (what baselines and critics
        are fitted to); ``values`` are the critic's ``(A, T)`` predictions, with gradient.
        """
        targets = torch.where(self.standardize.view(-1, 1), rm.standardize(returns, mask), returns)
        values = None
        if self.critic is not None:
            values = self.critic(obs).squeeze(-1)
            baseline = values.detach()
        else:
            code = self.baseline_code.view(-1, 1)
            baseline = torch.where(code == 1, self.constant.view(-1, 1), 0.0)
            baseline = torch.where(code == 2, self.average.view(-1, 1), baseline)
            self._update_average(targets, mask, active)
        advantages = torch.where(mask, targets - baseline, 0.0)
        return targets, advantages, values

    def _update_average(self, targets: torch.Tensor, mask: torch.Tensor, active: torch.Tensor):
        m = mask.to(targets.dtype)
        episode_mean = (targets * m).sum(1) / m.sum(1).clamp_min(1)
        self.average_count += active.to(torch.float32)
        rate = torch.where(
            self.average_rate > 0, self.average_rate, 1.0 / self.average_count.clamp_min(1)
        )
        moved = self.average + rate * (episode_mean - self.average)
        use = active & (self.baseline_code == 2)
        self.average = torch.where(use, moved, self.average)

    def update(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        rewards: np.ndarray,
        lengths: np.ndarray,
        active: torch.Tensor,
    ) -> None:
        """One REINFORCE update per active agent from its episode.

        Args:
            obs: ``(A, T, obs_dim)`` observations, padded after ``lengths``.
            actions: ``(A, T, d)`` raw sampled actions (Gaussian) or ``(A, T)`` ints.
            rewards: ``(A, T)`` rewards, zero on padding.
            lengths: ``(A,)`` steps of each episode (0 for inactive agents).
            active: ``(A,)`` bool, agents still training.
        """
        t = obs.shape[1]
        mask = torch.arange(t).view(1, -1) < torch.from_numpy(lengths).view(-1, 1)
        returns = torch.from_numpy(rm.discounted_returns(rewards, self.gamma)).float()
        targets, advantages, values = self.advantages(returns, mask, obs, active)
        loss = rm.policy_loss(self.log_prob(obs, actions), advantages, mask, self.reduce_mean)
        total = loss.sum()
        if values is not None:
            total = total + rm.value_loss(values, targets, mask).sum()
        self.adam.zero_grad()
        if self.critic_adam is not None:
            self.critic_adam.zero_grad()
        total.backward()
        clip_grad_norm_per_agent(self.adam.params, self.max_grad_norm)
        self.adam.step(active)
        if self.critic_adam is not None:
            self.critic_adam.step(active)

    def policy(self, i: int) -> ReinforcePolicy:
        """Agent ``i``'s trained policy, detached from the stack."""
        log_std = None if self.log_std is None else self.log_std[i, 0].detach().clone()
        critic = self.critic.agent_layers(i) if self.critic is not None else None
        return ReinforcePolicy(
            self.configs[i], self.net.agent_layers(i), log_std, self.action_space, critic
        )
