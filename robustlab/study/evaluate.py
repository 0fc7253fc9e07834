"""Batched evaluation in bounded memory: a cell's episodes in batches of at most ``max_batch``
slots, one row per episode.

Episode ``i`` is reset with seed ``seed + i`` whatever the agent, the level or the batch it
runs in, so every agent and every level of a sweep faces the same initial states and the same
perturbation draws, and a cell's rows do not depend on ``max_batch`` (with the mean/greedy
action; a sampling policy draws from its own generator, seeded per batch).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

import gymnasium as gym
import numpy as np
import pandas as pd

from robustlab.agents.protocol import Policy
from robustlab.envs import compiled
from robustlab.study import tally
from robustlab.study.levels import Perturbations
from robustlab.study.spec import EvalSpec

DEFAULT_MAX_BATCH: int = EvalSpec.model_fields["max_batch"].default
"""Most env slots in one batched rollout (``[eval] max_batch``'s default); see
:mod:`robustlab.study.cost` for the memory it bounds."""


def batches(episodes: int, max_batch: int) -> Iterator[tuple[int, int]]:
    """``(first episode, count)`` of each batch: ``episodes`` split into runs of ``max_batch``."""
    if max_batch < 1:
        raise ValueError(f"max_batch: expected >= 1, got {max_batch}")
    for start in range(0, episodes, max_batch):
        yield start, min(max_batch, episodes - start)


def iter_evaluate(
    policy: Policy,
    make_envs: Callable[[int], gym.vector.VectorEnv],
    episodes: int,
    seed: int,
    deterministic: bool = True,
    max_batch: int = DEFAULT_MAX_BATCH,
) -> Iterator[pd.DataFrame]:
    """The rows of :func:`evaluate`, one frame per batch of at most ``max_batch`` episodes.

    Each batch is a fresh batched env of its own size, closed before the next one is made, so
    memory is bounded by ``max_batch`` slots whatever ``episodes`` is.
    """
    for start, count in batches(episodes, max_batch):
        envs = make_envs(count)
        try:
            rows = rollout(policy, envs, [seed + start + i for i in range(count)], deterministic)
        finally:
            envs.close()
        rows["episode"] += start
        yield rows


def evaluate(
    policy: Policy,
    make_envs: Callable[[int], gym.vector.VectorEnv],
    episodes: int,
    seed: int,
    deterministic: bool = True,
    max_batch: int = DEFAULT_MAX_BATCH,
) -> pd.DataFrame:
    """Run ``episodes`` episodes, ``max_batch`` at a time, and measure each.

    Returns one row per episode: ``episode``, ``return``, ``length``, ``success`` (reached the
    time limit without terminating), ``failure`` ("" on success, else the env's reason or
    "terminated"), ``rms_x``, ``rms_x_dot``, ``rms_theta``, ``rms_theta_dot`` (of the true
    state, NaN for envs without one), ``effort`` (RMS force in N, or RMS action) and, from a
    plant behind :mod:`robustlab.plant` (its step infos), ``deadline_misses`` (count),
    ``latency_mean_s`` and ``latency_max_s`` (the measured step round trip, s; 0 and NaN for
    envs that measure none). The table
    is the same for every ``max_batch`` (deterministic policies); use :func:`iter_evaluate` to
    hold only one batch of rows at a time.
    """
    frames = list(iter_evaluate(policy, make_envs, episodes, seed, deterministic, max_batch))
    return pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]


def evaluate_levels(
    policy: Policy,
    make_base: Callable[[int], gym.vector.VectorEnv],
    stacks: Sequence[Perturbations],
    episodes: int,
    seed: int,
    deterministic: bool = True,
) -> list[pd.DataFrame]:
    """Every level of a sweep side by side in one batched env of ``len(stacks) · episodes``.

    Level ``g`` runs in slots ``[g·episodes, (g+1)·episodes)`` with its own perturbation
    values; its episode ``i`` is seeded ``seed + i`` like everywhere else, and the wrappers
    guarantee that each group behaves exactly as its own env would, so the rows equal those of
    :func:`evaluate` level by level. Call it where ``robustlab.wrappers.can_share_env(stacks)``
    holds (else evaluate level by level). The caller keeps ``len(stacks) · episodes``
    within its batch bound (the runner groups levels by ``max_batch``).
    """
    from robustlab.wrappers import apply_perturbation_groups

    envs = apply_perturbation_groups(make_base(len(stacks) * episodes), stacks, episodes)
    try:
        seeds = [seed + i for _ in stacks for i in range(episodes)]
        rows = rollout(policy, envs, seeds, deterministic)
    finally:
        envs.close()
    rows["episode"] = rows["episode"] % episodes
    return [
        rows.iloc[g * episodes : (g + 1) * episodes].reset_index(drop=True)
        for g in range(len(stacks))
    ]


class PolicyGroups:
    """Several policies side by side in one batched env, each acting on its own slots.

    ``slots[i]`` (ascending slot indices) are policy ``i``'s: ``act`` passes each policy its
    slots' observations only and ``reset`` its slots' mask, so a stateful policy (LQG's
    filter) holds exactly the state it would hold alone in an env of its slots. Slots that are
    one run (``k, k + 1, …``) are read and written through a slice: the policy gets a view of
    the observations, not a copy.
    """

    algo = "policy_groups"

    def __init__(self, policies: Sequence[Policy], slots: Sequence[np.ndarray]):
        self.policies = list(policies)
        self.slots = [np.asarray(s, dtype=np.int64) for s in slots]
        self._index = [_as_slice(s) for s in self.slots]

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        parts = [p.act(obs[s], deterministic=deterministic) for p, s in self._pairs()]
        parts = [np.asarray(a) for a in parts]
        out = np.empty((len(obs), *parts[0].shape[1:]), dtype=np.result_type(*parts))
        for (_, s), actions in zip(self._pairs(), parts, strict=True):
            out[s] = actions
        return out

    def reset(self, mask: np.ndarray | None = None) -> None:
        for policy, s in self._pairs():
            policy.reset(None if mask is None else np.asarray(mask)[s])

    def seed(self, seed: int) -> None:
        for policy in self.policies:
            policy.seed(seed)

    def save(self, directory) -> None:
        raise TypeError("PolicyGroups is an evaluation view of several policies; save each")

    def _pairs(self):
        return zip(self.policies, self._index, strict=True)


def _as_slice(slots: np.ndarray) -> slice | np.ndarray:
    """``slots`` as a slice where they are one run of consecutive slots, else themselves."""
    if len(slots) and slots[-1] - slots[0] + 1 == len(slots) and (np.diff(slots) == 1).all():
        return slice(int(slots[0]), int(slots[-1]) + 1)
    return slots


def evaluate_groups(
    groups: Sequence[tuple[Policy, Perturbations]],
    make_base: Callable[[int], gym.vector.VectorEnv],
    episodes: int,
    seed: int,
    deterministic: bool = True,
) -> list[pd.DataFrame]:
    """Groups of (policy, perturbation stack) side by side in one batched env: as
    :func:`evaluate_levels`, but each group may drive its own policy (the probes of every
    agent and seed at one search round). The groups of each policy run next to each other, the
    policies in the order they first appear, so that each policy acts on one run of slots (a
    view of the observations, not a copy); group ``g``'s episode ``i`` is seeded ``seed + i``
    wherever it runs, and a policy named by several groups acts once a step on all of their
    slots, in the groups' order. Returns one frame per group, in the order of ``groups``, as
    :func:`evaluate_levels` does; the same rows where every group has one policy (with the
    mean/greedy action). Call it where ``can_share_env`` holds for the stacks and all the
    policies act in the env ``make_base`` builds.
    """
    from robustlab.wrappers import apply_perturbation_groups

    order: dict[int, int] = {}
    policies: list[Policy] = []
    for policy, _ in groups:
        if order.setdefault(id(policy), len(policies)) == len(policies):
            policies.append(policy)
    # slot block b holds group layout[b]: each policy's groups side by side (a stable sort)
    layout = sorted(range(len(groups)), key=lambda g: order[id(groups[g][0])])
    block = {g: b for b, g in enumerate(layout)}
    counts = np.bincount([order[id(groups[g][0])] for g in layout], minlength=len(policies))
    starts = np.concatenate([[0], np.cumsum(counts)]) * episodes
    slots = [np.arange(starts[i], starts[i + 1]) for i in range(len(policies))]
    acting = PolicyGroups(policies, slots)
    stacks = [groups[g][1] for g in layout]
    envs = apply_perturbation_groups(make_base(len(stacks) * episodes), stacks, episodes)
    try:
        seeds = [seed + i for _ in stacks for i in range(episodes)]
        rows = rollout(acting, envs, seeds, deterministic)
    finally:
        envs.close()
    rows["episode"] = rows["episode"] % episodes
    return [
        rows.iloc[block[g] * episodes : (block[g] + 1) * episodes].reset_index(drop=True)
        for g in range(len(groups))
    ]


def rollout(
    policy: Policy, envs: gym.vector.VectorEnv, seeds: Sequence[int], deterministic: bool = True
) -> pd.DataFrame:
    """One episode in every slot of ``envs``, reset with ``seeds``; one row per slot."""
    episodes = envs.num_envs
    obs, _ = envs.reset(seed=list(seeds))
    policy.reset(np.ones(episodes, dtype=bool))
    policy.seed(int(seeds[0]))
    base = envs.unwrapped
    true_state = getattr(base, "state", None)
    has_state = isinstance(true_state, np.ndarray) and true_state.shape == (episodes, 4)

    active = np.ones(episodes, dtype=bool)
    returns = np.zeros(episodes)
    lengths = np.zeros(episodes, dtype=np.int64)
    success = np.zeros(episodes, dtype=bool)
    failure = np.full(episodes, "", dtype=object)
    state_sq = np.zeros((4, episodes)).T  # slot-major, as the cart-pole's own state view
    effort_sq = np.zeros(episodes)
    timing = _PlantTiming(episodes)
    no_state = np.zeros((0, 4))
    add_step = tally.kernels().add_step
    while active.any():
        actions = policy.act(obs, deterministic=deterministic)
        obs, rewards, terminated, truncated, info = envs.step(actions)
        force = info.get("force")
        if force is None:
            force = np.asarray(actions, dtype=np.float64).reshape(episodes, -1)[:, 0]
        compiled.call(
            add_step,
            active,
            np.asarray(rewards).reshape(episodes),
            np.asarray(force, dtype=np.float64).reshape(episodes),
            base.state if has_state else no_state,
            returns,
            lengths,
            effort_sq,
            state_sq,
        )
        timing.add(info, active)
        ended = active & (terminated | truncated)
        if ended.any():
            success[ended] = truncated[ended] & ~terminated[ended]
            failed = ended & terminated
            reasons = info.get("failure")
            if reasons is None:
                failure[failed] = "terminated"
            else:
                # only the failed slots' names become Python strings (all N cost ~0.1 ms)
                given = np.asarray(reasons)[failed].astype(object)
                failure[failed] = np.where(given == "", "terminated", given)
            active &= ~ended
    steps = np.maximum(lengths, 1)[:, None]
    rms_state = np.sqrt(state_sq / steps) if has_state else np.full((episodes, 4), np.nan)
    return pd.DataFrame(
        {
            "episode": np.arange(episodes, dtype=np.int64),
            "return": returns,
            "length": lengths,
            "success": success,
            "failure": failure.astype(str),
            "rms_x": rms_state[:, 0],
            "rms_x_dot": rms_state[:, 1],
            "rms_theta": rms_state[:, 2],
            "rms_theta_dot": rms_state[:, 3],
            "effort": np.sqrt(effort_sq / steps[:, 0]),
            **timing.columns(),
        }
    )


class _PlantTiming:
    """Per-slot deadline misses and step latencies from a plant's step infos
    (:class:`robustlab.plant.RemotePlantEnv`: ``missed_deadline``, ``latency_s``), counted
    on the slots that step and report them; a slot that reports none keeps 0 misses and NaN
    latencies."""

    def __init__(self, episodes: int):
        self.misses = np.zeros(episodes, dtype=np.int64)
        self.total = np.zeros(episodes)
        self.count = np.zeros(episodes, dtype=np.int64)
        self.largest = np.full(episodes, -np.inf)

    @staticmethod
    def _reported(info: dict, key: str, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # a vector env's info holds the key's values and a "_key" mask of the slots that gave it
        values = np.asarray(info[key]).reshape(-1)
        given = np.asarray(info.get(f"_{key}", np.ones(len(active), dtype=bool))).reshape(-1)
        return values, active & given.astype(bool)

    def add(self, info: dict, active: np.ndarray) -> None:
        if "missed_deadline" in info:
            missed, where = self._reported(info, "missed_deadline", active)
            self.misses[where] += missed[where].astype(bool)
        if "latency_s" in info:
            latency, where = self._reported(info, "latency_s", active)
            latency = latency.astype(np.float64)
            self.total[where] += latency[where]
            self.count[where] += 1
            self.largest[where] = np.maximum(self.largest[where], latency[where])

    def columns(self) -> dict[str, np.ndarray]:
        measured = self.count > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(measured, self.total / np.maximum(self.count, 1), np.nan)
        return {
            "deadline_misses": self.misses,
            "latency_mean_s": mean,
            "latency_max_s": np.where(measured, self.largest, np.nan),
        }
