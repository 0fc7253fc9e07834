"""REINFORCE's trainer, in torch: many independent agents trained in lockstep on one batched env.

Each round every agent runs one episode in its own env slot (slots that finish early wait), then
every agent makes one update; agents that share network shapes are stacked so one forward and one
backward serve them all (:mod:`robustlab.agents.reinforce.stack`).

**What the lab did.** The lab report (``seeds/``) is the Politecnico di Torino "Robot Learning"
lab 4, whose ``agent.py`` template (``Policy`` with ``fc1``/``fc2_mean``/``sigma``,
``discount_rewards``, ``Agent.update_policy``/``episode_finished``, ``get_action(evaluation=)``)
descends from Aalto's ELEC-E8125 policy-gradient exercise. Public student copies of that template
(GitHub, found by code search; none is the lab's own solution) show, and robustlab defaults to:

- network ``Linear(4, 64) → ReLU → Linear(64, 1)`` with weights ``N(0, 1)`` and zero biases
  (``init_weights``: ``normal_(m.weight)``, ``zeros_(m.bias)``) — ``init="normal"``;
- ``Adam(lr=5e-3)``, ``gamma = 0.98``, one update per episode (in the earliest copies RMSprop:
  ``optimizer="rmsprop"``);
- returns-to-go ``G_t = Σ_k γ^(k−t) r_k`` per step (``discount_rewards``), baseline subtracted
  from each ``G_t`` (``discounted_rewards - b``), standardisation ``(G − mean) / std`` over the
  episode's ``G_t`` with ``torch.std`` (N − 1);
- loss ``mean_t(−log π(a_t|s_t) · (G_t − b))`` in the copies of this cart-pole template; later
  (Hopper) versions of the course use the sum — ``loss_reduction="mean"`` (``"sum"`` available);
- the action ``Normal(μ, σ).sample()`` is stored and its log-prob taken **before** the env
  clips it (the env clips to [-1, 1]) — ``log_prob="unclipped"``;
- test: ``get_action(evaluation=True)`` returns the mean — ``evaluate_deterministic=True``.

Unknown: whether the lab wrote σ = 5 as the std or the variance (the report says σ² = 5; the
template's ``Normal(mu, sigma)`` takes a std) — ``sigma2`` is the variance, as reported. The 1 N
force limit is the env (``robustlab/CartPoleLab-v0``), not an agent option.

**Reproducibility.** Agent ``i`` draws its networks and all its sampling noise from its own
``torch.Generator(seed_i)`` and runs training episode ``k`` on a slot reset with a seed derived
from ``(seed_i, k)``, so what it learns does not depend on which agents share its batch. The
batched matmuls round differently from an agent alone (``~1e-7`` relative per op); over a few
episodes parameters agree to ``~1e-5``; over long training the difference grows chaotically once
an action near a termination boundary flips an episode's length.

**Stopping at competence** (``stop_at``). After its update of a round, an agent whose env steps
have passed a multiple of ``stop_at.every_steps`` during that round's episode is checked: its
mean-action policy runs ``stop_at.episodes`` nominal episodes on envs of its own
(:mod:`robustlab.agents.competence`). Once a check passes, the agent is done, exactly as if its
``episodes`` had been the rounds it trained: from the next round its slot idles, it draws no
noise and makes no update, while the others go on (training ends when no agent is left). So, in
one lockstep batch, an agent that stops after ``k`` episodes is bit for bit the agent trained with
``episodes = k`` in that batch, and so are the other agents (checks touch neither the training
envs nor any generator). Against a batch where it trained on, the others' draws and episodes are
the same but its episodes set the padded length of the round's tensors, so their sums round
differently (``~1e-9``); against the same seed trained alone, what holds is what holds without
``stop_at``: equal up to the batched matmuls' rounding, and the same stop where no check's
success rate sits on the rounding's edge.

Example:
    >>> import robustlab
    >>> from robustlab.agents.reinforce import ReinforceConfig, train_reinforce
    >>> cfg = ReinforceConfig(episodes=3)
    >>> [r.curve.shape for r in train_reinforce([cfg, cfg], [0, 1], "robustlab/CartPoleLab-v0")]
    [(3, 3), (3, 3)]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import torch

from robustlab import streams
from robustlab.agents.competence import (
    CheckResult,
    check_seeds,
    checks_due,
    run_check,
    training_record,
)
from robustlab.agents.registry import make_curve
from robustlab.agents.reinforce.config import ReinforceConfig
from robustlab.agents.reinforce.policy import ReinforcePolicy
from robustlab.agents.reinforce.stack import AgentStack, stack_key

_SEED_MASK = (1 << 62) - 1


@dataclass(frozen=True)
class ReinforceResult:
    """One trained agent: its policy and its learning curve.

    ``curve`` has one row per training episode: ``episode`` (from 0), ``timesteps`` (env steps
    seen by the end of it) and ``return`` (its undiscounted training return). ``train_steps``
    is the curve's last ``timesteps``; ``stopped`` says that a ``stop_at`` check passed before
    ``episodes`` ran out, and ``checks`` lists the checks run.
    """

    policy: ReinforcePolicy
    curve: pd.DataFrame
    config: ReinforceConfig
    seed: int
    train_steps: int = 0
    stopped: bool = False
    checks: tuple[CheckResult, ...] = ()


def episode_seeds(seeds: Sequence[int] | np.ndarray, episode: int) -> list[int]:
    """The env seed of training episode ``episode`` for each agent seed (62-bit, non-negative)."""
    s = np.asarray(seeds, dtype=np.int64).astype(np.uint64)
    with np.errstate(over="ignore"):
        k = streams.mix64(streams.mix64(s) + np.uint64(episode + 1) * streams.GOLDEN)
    return [int(v) & _SEED_MASK for v in k]


def _action_space(space: gym.Space) -> dict[str, Any]:
    if isinstance(space, gym.spaces.Box):
        return {"kind": "box", "low": space.low.tolist(), "high": space.high.tolist()}
    if isinstance(space, gym.spaces.Discrete):
        return {"kind": "discrete", "n": int(space.n)}
    raise TypeError(f"REINFORCE needs a Box or Discrete action space, got {space}")


def train_reinforce(
    configs: Sequence[ReinforceConfig],
    seeds: Sequence[int],
    env_id: str | None = None,
    make_envs: Callable[[int], gym.vector.VectorEnv] | None = None,
    progress: Callable[[int, int], None] | None = None,
    max_episode_steps: int = 500,
    check_envs: Callable[[int], gym.vector.VectorEnv] | None = None,
) -> list[ReinforceResult]:
    """Train ``A = len(configs)`` independent agents in lockstep, one env slot each.

    Args:
        configs: one config per agent; variants may be mixed (agents with equal network shapes
            are stacked, others run as further stacks in the same rounds). All must fit the
            env's action space (Gaussian: Box; softmax: Discrete).
        seeds: one non-negative seed per agent (networks, noise and training episodes).
        env_id: registered id whose batched env (``vector_entry_point``) is used when
            ``make_envs`` is None (otherwise ignored).
        make_envs: ``make_envs(A)`` returns a ``VectorEnv`` of ``A`` slots (perturbed, shaped...);
            it must accept ``reset(seed=[...])`` with one seed per slot. Any autoreset mode.
        progress: called as ``progress(rounds_done, rounds_total)`` after each round.
        max_episode_steps: an episode is cut after this many steps even if the env does not
            truncate it (the registered ids truncate at 500).
        check_envs: ``check_envs(n)`` returns ``n`` nominal envs (no training perturbations,
            no shaping) for the competence checks of agents with ``stop_at``; default
            ``env_id``'s registered envs.

    Returns:
        One :class:`ReinforceResult` per agent, in order. Agents whose ``episodes`` is smaller,
        or that pass a ``stop_at`` check, stop updating (and their slot idles) after their last
        episode.

    Calls ``torch.set_num_threads(1)``: the matmuls are tiny, threads only add contention, and
    the study's process workers rely on each trainer using one core.
    """
    torch.set_num_threads(1)
    n = len(configs)
    if n == 0 or len(seeds) != n:
        raise ValueError(f"expected as many seeds as configs (>= 1), got {len(seeds)} and {n}")
    if any(int(s) < 0 for s in seeds):
        raise ValueError(f"seeds must be non-negative, got {list(seeds)}")
    if env_id is None and make_envs is None:
        raise ValueError("give env_id or make_envs")
    if check_envs is None and any(c.stop_at is not None for c in configs):
        if env_id is None:
            raise ValueError(
                "stop_at needs check_envs= (the nominal envs of the competence check) or env_id="
            )
        check_envs = partial(gym.make_vec, env_id, vectorization_mode="vector_entry_point")
    own_envs = make_envs is None
    if make_envs is None:
        envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    else:
        envs = make_envs(n)
    try:
        return _train(
            list(configs), [int(s) for s in seeds], envs, progress, max_episode_steps, check_envs
        )
    finally:
        if own_envs:
            envs.close()


def train_one(
    config: ReinforceConfig,
    make_envs: Callable[[int], gym.vector.VectorEnv] | None,
    seed: int,
    *,
    env_id: str | None = None,
    model_params: Any = None,
    check_envs: Callable[[int], gym.vector.VectorEnv] | None = None,
) -> ReinforceResult:
    """One agent (the registry's ``train`` signature; ``model_params`` is ignored)."""
    return train_reinforce(
        [config], [seed], env_id=env_id, make_envs=make_envs, check_envs=check_envs
    )[0]


def _train(
    configs: list[ReinforceConfig],
    seeds: list[int],
    envs: gym.vector.VectorEnv,
    progress: Callable[[int, int], None] | None,
    max_steps: int,
    check_envs: Callable[[int], gym.vector.VectorEnv] | None = None,
) -> list[ReinforceResult]:
    n = len(configs)
    if envs.num_envs != n:
        raise ValueError(f"make_envs({n}) returned {envs.num_envs} slots")
    space = _action_space(envs.single_action_space)
    gaussian = space["kind"] == "box"
    for i, c in enumerate(configs):
        if c.is_gaussian != gaussian:
            raise ValueError(
                f"configs[{i}]: policy {c.policy!r} does not fit action space "
                f"{envs.single_action_space} (Gaussian needs Box, softmax needs Discrete)"
            )
    obs_dim = int(np.prod(envs.single_observation_space.shape))
    generators = [torch.Generator().manual_seed(s) for s in seeds]
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(configs):
        groups.setdefault(stack_key(c), []).append(i)
    stacks = [
        (
            np.array(idx) if len(groups) > 1 else slice(None),
            AgentStack([configs[i] for i in idx], [generators[i] for i in idx], obs_dim, space),
        )
        for idx in groups.values()
    ]
    order = [i for idx in groups.values() for i in idx]
    act_dim = len(space["low"]) if gaussian else 1
    budgets = np.array([c.episodes for c in configs])
    rounds = int(budgets.max())
    obs_buf = np.zeros((n, max_steps, obs_dim), dtype=np.float32)
    act_shape = (n, max_steps, act_dim) if gaussian else (n, max_steps)
    act_buf = np.zeros(act_shape, dtype=np.float32 if gaussian else np.int64)
    returns = np.full((n, rounds), np.nan)
    lengths_all = np.zeros((n, rounds), dtype=np.int64)
    member = {int(i): (stack, j) for idx, stack in stacks for j, i in enumerate(_members(idx, n))}
    stop = _Stopping(configs, seeds, check_envs)

    for k in range(rounds):
        active = (budgets > k) & ~stop.stopped
        if not active.any():
            break
        rewards, lengths = _rollout(
            envs, stacks, generators, episode_seeds(seeds, k), active, obs_buf, act_buf, gaussian
        )
        t = max(int(lengths.max()), 1)
        active_t = torch.from_numpy(active)
        for idx, stack in stacks:
            stack.update(
                torch.from_numpy(obs_buf[idx, :t]),
                torch.from_numpy(act_buf[idx, :t]),
                rewards[idx, :t],
                lengths[idx],
                active_t[idx],
            )
        returns[active, k] = rewards[active].sum(1)
        lengths_all[:, k] = lengths
        stop.check(k, active, lengths, member)
        if progress is not None:
            progress(k + 1, rounds)

    policies: dict[int, ReinforcePolicy] = {}
    for idx, stack in stacks:
        members = range(n) if isinstance(idx, slice) else idx
        for j, i in enumerate(members):
            policies[int(i)] = stack.policy(j)
    assert sorted(policies) == sorted(order)
    results = []
    for i, c in enumerate(configs):
        e = int(stop.episodes[i]) if stop.stopped[i] else c.episodes
        steps = np.cumsum(lengths_all[i, :e])
        curve = make_curve(np.arange(e), steps, returns[i, :e])
        train_steps = int(steps[-1])
        if c.stop_at is not None:
            record = training_record(train_steps, bool(stop.stopped[i]), stop.checks[i])
            policies[i].training = record
        checks = tuple(stop.checks[i])
        results.append(
            ReinforceResult(
                policies[i], curve, c, seeds[i], train_steps, bool(stop.stopped[i]), checks
            )
        )
    return results


class _Stopping:
    """The ``stop_at`` state of a lockstep batch: each agent's steps, checks and stop."""

    def __init__(
        self,
        configs: list[ReinforceConfig],
        seeds: list[int],
        check_envs: Callable[[int], gym.vector.VectorEnv] | None,
    ):
        self.configs = configs
        self.check_envs = check_envs
        n = len(configs)
        self.stopped = np.zeros(n, dtype=bool)
        self.episodes = np.zeros(n, dtype=np.int64)
        """Episodes trained by each stopped agent."""
        self.steps = np.zeros(n, dtype=np.int64)
        self.checks: list[list[CheckResult]] = [[] for _ in configs]
        self.seeds = [
            check_seeds(s, c.stop_at.episodes) if c.stop_at is not None else []
            for c, s in zip(configs, seeds, strict=True)
        ]

    def check(
        self, k: int, active: np.ndarray, lengths: np.ndarray, member: dict[int, tuple]
    ) -> None:
        """After round ``k``'s update: check the agents that are due, mark those that pass."""
        before = self.steps.copy()
        self.steps += np.where(active, lengths, 0)
        for i, c in enumerate(self.configs):
            stop_at = c.stop_at
            if stop_at is None or not active[i] or k + 1 >= c.episodes:
                continue  # nothing to stop after the last episode
            if not checks_due(int(before[i]), int(self.steps[i]), stop_at.every_steps):
                continue
            stack, j = member[i]
            result = run_check(stack.policy(j), self.check_envs, self.seeds[i], self.steps[i])
            self.checks[i].append(result)
            if result.success >= stop_at.success:
                self.stopped[i] = True
                self.episodes[i] = k + 1


def _rollout(
    envs: gym.vector.VectorEnv,
    stacks: list[tuple[Any, AgentStack]],
    generators: list[torch.Generator],
    slot_seeds: list[int],
    active: np.ndarray,
    obs_buf: np.ndarray,
    act_buf: np.ndarray,
    gaussian: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """One episode per active slot; fills the buffers, returns ``(rewards (A, T), lengths)``."""
    n, max_steps = obs_buf.shape[:2]
    # Each agent's noise for the whole episode, drawn from its own generator up front.
    shape = (max_steps, act_buf.shape[-1]) if gaussian else (max_steps,)
    draw = torch.randn if gaussian else torch.rand
    zeros = torch.zeros(shape)
    noise = torch.stack(
        [draw(shape, generator=g) if a else zeros for g, a in zip(generators, active, strict=True)]
    ).numpy()
    if gaussian:
        noise = noise * np.concatenate([stack.std()[:, 0].numpy() for _, stack in stacks])[
            np.argsort(np.concatenate([_members(idx, n) for idx, _ in stacks]))
        ].reshape(n, 1, -1)
    rewards = np.zeros((n, max_steps))
    lengths = np.zeros(n, dtype=np.int64)
    alive = active.copy()
    obs, _ = envs.reset(seed=slot_seeds)
    single = len(stacks) == 1
    with torch.no_grad():
        for t in range(max_steps):
            x = np.asarray(obs, dtype=np.float32).reshape(n, -1)
            obs_buf[:, t] = x
            xt = torch.from_numpy(x).unsqueeze(1)
            if single:
                out = stacks[0][1].forward(xt)[:, 0].numpy()
            else:
                out = np.empty((n, stacks[0][1].out_dim), dtype=np.float32)
                for idx, stack in stacks:
                    out[idx] = stack.forward(xt[idx])[:, 0].numpy()
            if gaussian:
                action = out + noise[:, t]
            else:
                z = out - out.max(-1, keepdims=True)
                probs = np.exp(z)
                cdf = np.cumsum(probs, -1)
                below = cdf[:, :-1] < noise[:, t, None] * cdf[:, -1:]
                action = below.sum(-1)
            act_buf[:, t] = action
            action[~alive] = 0
            obs, reward, terminated, truncated, _ = envs.step(action)
            rewards[alive, t] = np.asarray(reward, dtype=np.float64)[alive]
            lengths += alive
            alive &= ~(np.asarray(terminated) | np.asarray(truncated))
            if not alive.any():
                break
    return rewards, lengths


def _members(idx: Any, n: int) -> np.ndarray:
    return np.arange(n) if isinstance(idx, slice) else np.asarray(idx)
