"""Excitation rollouts: a stabilising state feedback plus a pseudo-random binary sequence.

The feedback (an LQR designed on the model to be identified) keeps the pole up long enough to
learn from; the PRBS on its input makes every mode of the plant show in the data. Each episode
draws its PRBS from its own generator, seeded by (seed, episode), and is reset with
``seed + episode``: the same call gives the same data.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt

from robustlab.agents.classical.config import LqrConfig
from robustlab.envs.params import CartPoleParams

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Episode:
    """One excitation rollout: ``observations`` ``(T + 1, 4)`` and ``actions`` ``(T,)``.

    ``actions[k]`` (in the env's units, [-1, 1]) was taken after ``observations[k]``.
    """

    observations: FloatArray
    actions: FloatArray


@dataclass(frozen=True)
class ExcitationConfig:
    """The excitation signal and the feedback that carries it."""

    amplitude: float = 0.3
    """PRBS amplitude, as a fraction of the action's range (0.3: ±30% of full force)."""
    hold_min: int = 1
    """Shortest hold of one PRBS level, control steps."""
    hold_max: int = 6
    """Longest hold of one PRBS level, control steps."""
    max_steps: int = 500
    """Most steps per episode (the env's own limit may end it sooner)."""
    Q: tuple[float, float, float, float] = (1.0, 1.0, 10.0, 1.0)
    """LQR state weights (robustlab's defaults), 1/m², s²/m², 1/rad², s²/rad²."""
    R: float = 1.0
    """LQR input weight, 1/N²."""

    def __post_init__(self) -> None:
        if not 0 <= self.amplitude <= 1:
            raise ValueError(f"amplitude: expected in [0, 1], got {self.amplitude}")
        if not 1 <= self.hold_min <= self.hold_max:
            raise ValueError(
                f"hold_min, hold_max: expected 1 <= hold_min <= hold_max, got "
                f"{self.hold_min}, {self.hold_max}"
            )
        if self.max_steps < 2:
            raise ValueError(f"max_steps: expected >= 2, got {self.max_steps}")


def prbs(rng: np.random.Generator, steps: int, config: ExcitationConfig) -> FloatArray:
    """``steps`` values of ±``amplitude``, each level held for a random number of steps."""
    out = np.empty(steps)
    k, level = 0, float(rng.choice([-1.0, 1.0]))
    while k < steps:
        hold = int(rng.integers(config.hold_min, config.hold_max + 1))
        out[k : k + hold] = level * config.amplitude
        k += hold
        level = -level
    return out


def collect(
    env: gym.Env[Any, Any],
    model: CartPoleParams,
    episodes: int,
    seed: int,
    config: ExcitationConfig | None = None,
) -> list[Episode]:
    """``episodes`` excitation rollouts of ``env`` (reset with ``seed + i``), LQR on ``model``.

    The feedback reads the observation as the state (whatever the env's sensors do to it); its
    force is turned into the action ``u / model.force_max``, the PRBS added, and the sum
    clipped to [-1, 1].
    """
    if episodes < 1:
        raise ValueError(f"episodes: expected >= 1, got {episodes}")
    # python-control (and matplotlib with it) loads only when a rollout needs its LQR
    from robustlab.agents.classical.lqr import lqr_gain

    config = config or ExcitationConfig()
    K = lqr_gain(LqrConfig(Q=list(config.Q), R=config.R), model)[0]
    out = []
    for i in range(episodes):
        rng = np.random.default_rng([seed, i])
        signal = prbs(rng, config.max_steps, config)
        obs, _ = env.reset(seed=seed + i)
        observations, actions = [np.asarray(obs, dtype=np.float64)], []
        for k in range(config.max_steps):
            u = -float(K @ observations[-1]) / model.force_max
            # float32, as an agent's action reaches the env; the fit sees the same number
            action = np.array([np.clip(u + signal[k], -1.0, 1.0)], dtype=np.float32)
            obs, _, terminated, truncated, _ = env.step(action)
            actions.append(float(action[0]))
            observations.append(np.asarray(obs, dtype=np.float64))
            if terminated or truncated:
                break
        out.append(Episode(np.array(observations), np.array(actions)))
    return out
