"""``identify(env)``: excite a plant, fit the sim's parameters, and say how sure the fit is.

The result is a :class:`~robustlab.envs.params.CartPoleParams` (what LQR and LQG are designed
on and what robustlab's sim env trains agents on) with 95% intervals per fitted field, the
observation delay the data showed, and the residual the sim cannot explain. It is written as
TOML whose ``[params]`` table pastes into a study as an LQR ``model`` or an ``[env] params``.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym

from robustlab.envs.dynamics import STATE_NAMES
from robustlab.envs.params import PARAM_NAMES, CartPoleParams
from robustlab.envs.registration import ENV_IDS
from robustlab.envs.twin import TwinParams, twin_sim_params
from robustlab.sysid.excitation import ExcitationConfig, collect
from robustlab.sysid.fit import Z95, fit, initial_weights, segment

DEFAULT_FIELDS = ("cart_mass", "pole_half_length", "cart_friction")
"""Fitted by default: the pole's mass (weighed) and the force per action (known) are held, which
removes the model's one scale invariance (all masses, frictions and the force scaled alike)."""


@dataclass(frozen=True)
class IdentificationResult:
    """What :func:`identify` found."""

    params: CartPoleParams
    """The identified model: the prior with the fitted fields replaced."""
    intervals: dict[str, tuple[float, float]]
    """95% interval (low, high) per fitted field, in the field's units."""
    prior: CartPoleParams
    """The model the fit started from (and the excitation's LQR was designed on)."""
    delay_steps: int
    """Observation delay of the best fit, control steps."""
    residual_rms: dict[str, float]
    """RMS of what the fitted sim cannot predict, per observation channel, in its units: the
    sensors' noise where the sim is the plant's model, more where it is not."""
    cost: float
    """Mean squared residual, each channel weighted by its own noise estimate."""
    episodes: int
    """Excitation episodes fitted."""
    steps: int
    """Observations fitted."""
    source: dict[str, Any] = field(default_factory=dict)
    """How it was made: env id, seed, fields, horizon."""

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-able data (read back by :func:`load_identified`)."""
        return {
            "params": asdict(self.params),
            "intervals": {k: list(v) for k, v in self.intervals.items()},
            "prior": asdict(self.prior),
            "delay_steps": self.delay_steps,
            "residual_rms": dict(self.residual_rms),
            "cost": self.cost,
            "episodes": self.episodes,
            "steps": self.steps,
            "source": dict(self.source),
        }


def default_model(env: gym.Env[Any, Any]) -> CartPoleParams:
    """The model to identify from when none is given: the env id's registered nominal plant
    (never the plant the env runs: that is what identification is to find)."""
    spec = env.spec
    base = env.unwrapped
    if spec is not None and spec.id in ENV_IDS:
        return CartPoleParams(**{k: v for k, v in ENV_IDS[spec.id].items() if k in PARAM_NAMES})
    twin = getattr(base, "twin", None)
    if isinstance(twin, TwinParams):
        pole = spec.kwargs.get("pole", "long") if spec is not None else "long"
        step = getattr(base.plant, "time_step", 0.02)
        return twin_sim_params(pole, time_step=step)
    raise ValueError(
        f"identify: cannot tell the nominal model of {spec.id if spec else type(base).__name__!r}; "
        "pass model=CartPoleParams(...)"
    )


def identify(
    env: gym.Env[Any, Any],
    episodes: int = 20,
    seed: int = 0,
    *,
    model: CartPoleParams | None = None,
    fields: Sequence[str] = DEFAULT_FIELDS,
    horizon: int = 20,
    delays: Sequence[int] = (0, 1, 2),
    excitation: ExcitationConfig | None = None,
) -> IdentificationResult:
    """Identify the sim's parameters of ``env`` (a gymnasium env, wrapped or not).

    Args:
        env: the plant; observations ``[x, x_dot, θ, θ_dot]``, actions in [-1, 1] times the
            model's ``force_max``.
        episodes: excitation rollouts (reset with ``seed + i``).
        seed: first episode's seed; each episode's PRBS is seeded by ``(seed, i)``.
        model: the prior model (default :func:`default_model`); fields not fitted stay as here.
        fields: ``CartPoleParams`` fields to fit.
        horizon: observations per multiple-shooting segment (20: 0.4 s at 50 Hz).
        delays: observation delays (steps) tried; the best fit's is kept.
        excitation: the PRBS and the LQR that carries it.

    Example:
        >>> import gymnasium as gym, robustlab
        >>> env = gym.make("robustlab/ContinuousCartPole-v1", cart_mass=1.3)
        >>> result = robustlab.identify(env, episodes=2, seed=0)
        >>> round(result.params.cart_mass, 2)
        1.3
    """
    fields = tuple(fields)
    unknown = sorted(set(fields) - set(PARAM_NAMES))
    if unknown or not fields:
        raise ValueError(
            f"fields: unknown parameter(s) {unknown}; known: {', '.join(PARAM_NAMES)}"
            if unknown
            else "fields: expected at least one field to fit"
        )
    if not delays or min(delays) < 0:
        raise ValueError(f"delays: expected delays >= 0 steps to try, got {list(delays)}")
    prior = model if model is not None else default_model(env)
    data = collect(env, prior, episodes, seed, excitation)
    # The delay (of the observation, or equally of the action: the fit pairs observation
    # k + d with action k either way): the one whose fit on a few episodes, every delay's
    # residuals weighted alike, is best.
    trial = data[: min(len(data), 4)]
    weights = initial_weights(segment(trial, horizon, 0))
    scores = {}
    for d in delays:
        try:
            scores[d] = fit(segment(trial, horizon, d), prior, fields, weights).cost
        except ValueError:
            continue
    if not scores:
        raise ValueError("the episodes are too short for any delay tried")
    delay = min(scores, key=scores.__getitem__)
    segments = segment(data, horizon, delay)
    result = fit(segments, prior, fields)
    params = prior.replace(**result.values)
    intervals = {
        f: (result.values[f] - Z95 * result.std[f], result.values[f] + Z95 * result.std[f])
        for f in fields
    }
    return IdentificationResult(
        params=params,
        intervals=intervals,
        prior=prior,
        delay_steps=delay,
        residual_rms=dict(zip(STATE_NAMES, map(float, result.residual_rms), strict=True)),
        cost=result.cost,
        episodes=len(data),
        steps=sum(len(e.actions) for e in data),
        source={
            "env": env.spec.id if env.spec is not None else type(env.unwrapped).__name__,
            "seed": seed,
            "fields": list(fields),
            "horizon": horizon,
        },
    )


def write_identified(result: IdentificationResult, path: str | Path) -> Path:
    """Write ``result`` as TOML (``.toml``) or JSON (any other suffix), atomically."""
    path = Path(path)
    data = result.to_dict()
    text = json.dumps(data, indent=2) + "\n" if path.suffix != ".toml" else _toml(data)
    tmp = path.with_name(path.name + ".tmp")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_text(text)
    tmp.replace(path)
    return path


def _toml(data: dict[str, Any]) -> str:
    lines = [
        "# Identified by robustlab.identify: paste [params] as an LQR/LQG `model` or an",
        "# `[env] params` of robustlab/LabCartPoleTwinSim-v0 (or the env it was identified on).",
    ]
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict)}
    lines += [f"{k} = {json.dumps(v)}" for k, v in scalars.items()]
    for table in ("params", "intervals", "residual_rms", "prior", "source"):
        lines.append(f"\n[{table}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in data[table].items()]
    return "\n".join(lines) + "\n"


def load_identified(path: str | Path) -> IdentificationResult:
    """Read back what :func:`write_identified` wrote (TOML or JSON)."""
    path = Path(path)
    text = path.read_text()
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
        return IdentificationResult(
            params=CartPoleParams(**data["params"]),
            intervals={k: (float(v[0]), float(v[1])) for k, v in data["intervals"].items()},
            prior=CartPoleParams(**data["prior"]),
            delay_steps=int(data["delay_steps"]),
            residual_rms={k: float(v) for k, v in data["residual_rms"].items()},
            cost=float(data["cost"]),
            episodes=int(data["episodes"]),
            steps=int(data["steps"]),
            source=dict(data.get("source", {})),
        )
    except (KeyError, TypeError, ValueError, tomllib.TOMLDecodeError) as error:
        raise ValueError(f"{path}: not an identified model ({error})") from None
