"""The agents — REINFORCE, PPO, SAC, LQR, LQG — behind one policy protocol and one registry.

A study's agent table names an algorithm; :data:`ALGORITHMS` maps that name to an
:class:`Algorithm`, which validates the table's other fields into the algorithm's typed config
and trains it::

    entry = ALGORITHMS["ppo"]
    config = entry.make_config({"timesteps": 20_000, "hyperparams": {"n_steps": 64}})
    result = entry.train(config, make_envs, seed=0, env_id="robustlab/ContinuousCartPole-v1")
    result.policy.act(obs)            # the protocol: (N, 4) observations -> (N, act_dim) actions
    result.policy.save("runs/x/ppo")  # load_policy("runs/x/ppo") reads it back
    result.curve                      # DataFrame[episode, timesteps, return]; empty for LQR/LQG

``make_envs(num_envs)`` returns a fresh gymnasium ``VectorEnv`` (any autoreset mode; wrappers
for training perturbations or reward shaping may be applied). ``env_id`` and ``model_params``
tell model-based controllers (LQR, LQG) what they are designed on: ``model_params`` if given,
else the env id's nominal parameters, then the config's ``model`` overrides. The learners
ignore them, except that PPO/SAC make ``env_id``'s envs when ``make_envs`` is None.
``entry.train_many(configs, make_envs, seeds)`` trains several agents, in lockstep for
REINFORCE (``entry.lockstep``). The entry also says what the rest of robustlab needs to know
(``classical``, ``deterministic_in_seed``, ``curve_axis``, ``cost_rank``); :func:`curve_axis`
and :func:`is_classical` answer for a name read from a results table. Every config is a
:class:`robustlab.config.StrictConfig` (frozen, unknown keys an error listing the known ones);
its fields' docstrings give the units, and :meth:`Algorithm.make_config` raises one
:class:`robustlab.config.ConfigError` for a bad table.

Importing this package loads no algorithm: ``reinforce/``, ``sb3`` and ``classical/`` (and torch,
Stable-Baselines3, python-control, filterpy behind them) are imported when an entry's config,
trainer or loader is first used, so validating a study stays light.
"""

from robustlab.agents.protocol import Policy, write_policy_file
from robustlab.agents.registry import (
    ALGORITHMS,
    CURVE_FIELDS,
    Algorithm,
    MakeEnvs,
    TrainResult,
    build_config,
    curve_axis,
    is_classical,
    is_external,
    load_policy,
    resolve_model_params,
)

__all__ = [
    "ALGORITHMS",
    "CURVE_FIELDS",
    "Algorithm",
    "MakeEnvs",
    "Policy",
    "TrainResult",
    "build_config",
    "curve_axis",
    "is_classical",
    "is_external",
    "load_policy",
    "resolve_model_params",
    "write_policy_file",
]
