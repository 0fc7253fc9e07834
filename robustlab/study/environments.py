"""Builds the batched environments a study trains and evaluates on, perturbations applied."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd

from robustlab.envs import ENV_IDS, PARAM_NAMES, TWIN_IDS, CartPoleParams
from robustlab.study.errors import StudyError
from robustlab.study.levels import Perturbations


def nominal_params(env: Any) -> CartPoleParams | None:
    """The nominal plant of a study's env spec (None for envs that are not robustlab's)."""
    if env.id not in ENV_IDS:
        return None
    registered = {k: v for k, v in ENV_IDS[env.id].items() if k in PARAM_NAMES}
    return CartPoleParams(**registered).replace(**env.params)


def is_mujoco(env: Any) -> bool:
    """Whether a study's env spec names a MuJoCo env (its entry point is in gymnasium's
    ``mujoco`` package or a ``mujoco`` one), without making it."""
    if env.id in ENV_IDS:
        return False
    entry = str(gym.spec(env.id).entry_point)
    return ".mujoco" in entry or entry.startswith("mujoco")


def success_rule(env: Any) -> Any | None:
    """What a successful episode is in ``env`` (a study's env spec): its ``success`` table, or
    reaching the time limit without terminating on robustlab's cart-poles and the hardware twin
    (survival tasks); None where the env defines no success."""
    from robustlab.study.spec import SuccessSpec

    if env.success is not None:
        return env.success
    if env.id in ENV_IDS or env.id in TWIN_IDS:
        return SuccessSpec(reached_truncation=True)
    return None


RETURN_BELOW = "return_below_threshold"
"""``failure`` of an episode that ran to its end with a return below ``return_at_least``."""


def judge_success(env: Any, rows: pd.DataFrame) -> pd.DataFrame:
    """Evaluation rows with ``success`` by the env's :func:`success_rule`.

    ``rows`` come from a rollout, whose ``success`` says "reached the time limit without
    terminating". Where the env defines no success, ``success`` is missing (``pd.NA``) in every
    row, never True; an episode that misses ``return_at_least`` but ran to its end gets
    ``failure = "return_below_threshold"``.
    """
    rule = success_rule(env)
    rows = rows.copy()
    reached = rows["success"].astype(bool).to_numpy()
    if rule is None:
        rows["success"] = pd.array([pd.NA] * len(rows), dtype="boolean")
        return rows
    success = reached.copy() if rule.reached_truncation else np.ones(len(rows), dtype=bool)
    if rule.return_at_least is not None:
        low = rows["return"].to_numpy(dtype=float) < rule.return_at_least
        success &= ~low
        below = low & (rows["failure"].astype(str).to_numpy() == "")
        rows.loc[below, "failure"] = RETURN_BELOW
    rows["success"] = pd.array(success, dtype="boolean")
    return rows


def make_envs(
    env: Any, num_envs: int, perturbations: Perturbations = (), autoreset_mode: str | None = None
) -> gym.vector.VectorEnv:
    """``num_envs`` copies of the study's env in one batched env, with ``perturbations`` applied.

    robustlab's cart-poles use their own batched env, and so does the hardware twin where the
    next-step autoreset it implements is asked for; any other gymnasium id runs in a
    ``SyncVectorEnv``.
    """
    kwargs: dict[str, Any] = dict(env.params)
    if env.max_episode_steps is not None:
        kwargs["max_episode_steps"] = env.max_episode_steps
    if env.id in ENV_IDS:
        if autoreset_mode is not None:
            kwargs["autoreset_mode"] = autoreset_mode
        envs = gym.make_vec(
            env.id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
        )
    elif env.id in TWIN_IDS and autoreset_mode in (None, gym.vector.AutoresetMode.NEXT_STEP):
        envs = gym.make_vec(
            env.id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
        )
    else:
        vector_kwargs = {} if autoreset_mode is None else {"autoreset_mode": autoreset_mode}
        envs = gym.make_vec(
            env.id,
            num_envs=num_envs,
            vectorization_mode="sync",
            vector_kwargs=vector_kwargs,
            **kwargs,
        )
    if perturbations:
        from robustlab.wrappers import apply_perturbations

        envs = apply_perturbations(envs, list(perturbations))
    return envs


_CART_POLE_ONLY = {
    "push": "it pushes through an external force input: robustlab's cart-poles have one, and "
    "MuJoCo envs whose actuator drives a slide joint (a cart)",
    "reward": "it shapes the reward on the cart-pole's true state and force",
}
"""Why these perturbations need one of robustlab's cart-poles."""


def applicability_problem(env: Any, perturbations: Perturbations) -> str | None:
    """Why this stack cannot be applied to ``env`` (a study's env spec), or None.

    The stack is applied to one copy of the env, so the answer is the wrappers' own: sensor and
    latency perturbations need a 1-D Box observation, actuator ones a 1-D Box action, plant
    ones parameters robustlab can change (:mod:`robustlab.envs.external`), ``push`` an
    external force input (robustlab's cart-poles, a MuJoCo env's actuated slide joint:
    :mod:`robustlab.wrappers.disturbance`) and ``reward`` the cart-pole's true state
    (robustlab's cart-poles only).
    """
    from robustlab.wrappers import PerturbationError, apply_perturbations

    envs = make_envs(env, 1)  # an env that cannot be made is refused before: check_makeable
    try:
        apply_perturbations(envs, list(perturbations))
    except (PerturbationError, ValueError, TypeError) as error:
        names = [name for name, _ in perturbations if name in _CART_POLE_ONLY]
        why = f" ({names[0]}: {_CART_POLE_ONLY[names[0]]})" if names else ""
        return f"cannot be applied to {env.id!r}: {error}{why}"
    finally:
        envs.close()
    return None


def makeable_problem(env: Any) -> str | None:
    """Why a study's env (not one of robustlab's cart-poles) cannot be made, or None: an
    optional dependency missing (``gymnasium[mujoco]``), or arguments its id refuses."""
    if env.id in ENV_IDS:
        return None
    try:
        make_envs(env, 1).close()
    except gym.error.DependencyNotInstalled as error:
        extra = ' (pip install -e ".[mujoco]")' if is_mujoco(env) else ""
        return f"{env.id!r} needs a package that is not installed: {error}{extra}"
    except ImportError as error:
        return f"{env.id!r} cannot be made: {error}"
    except (TypeError, ValueError, gym.error.Error) as error:
        return f"{env.id!r} cannot be made with these settings: {error}"
    return None


def check_applicable(spec: Any, source: str) -> None:
    """Refuse, naming the field, every perturbation of a study on an env other than
    robustlab's cart-poles that its env cannot take (see :func:`applicability_problem`)."""
    from robustlab.study.levels import profile_perturbations, sweep_points

    seen: dict[tuple[str, str], str | None] = {}
    places = [("env", spec.env)] + [
        (f"agents[{i}].env", a.env) for i, a in enumerate(spec.agents) if a.env is not None
    ]
    for where, env in places:
        problem = makeable_problem(env)
        if problem is not None:
            raise StudyError(source, f"{where}.id", problem)

    def check(env: Any, stack: Perturbations, where: str) -> None:
        if env.id in ENV_IDS or not stack:
            return
        key = (env.model_dump_json(), repr(stack))
        if key not in seen:
            seen[key] = applicability_problem(env, stack)
        if seen[key] is not None:
            raise StudyError(source, where, seen[key])

    from robustlab.study.competence import undefined_metric

    for key, tables in (("searches", spec.searches), ("worst_case", spec.worst_case)):
        for i, table in enumerate(tables):
            for agent in spec.agents:
                problem = undefined_metric(table.metric, spec.env_of(agent))
                if problem is not None:
                    raise StudyError(source, f"{key}[{i}].metric", problem)
    for i, agent in enumerate(spec.agents):
        env = spec.env_of(agent)
        rule = success_rule(env)
        survival = rule is not None and rule.reached_truncation and rule.return_at_least is None
        if agent.settings.get("stop_at") is not None and not survival:
            raise StudyError(
                source,
                f"agents[{i}].stop_at",
                "stops when check episodes reach the time limit, which is not what success "
                f"means on {env.id!r}; remove stop_at, or declare success = "
                "{ reached_truncation = true } for a survival task",
            )
        for j, p in enumerate(agent.train_perturbations):
            stack = profile_perturbations(p.profile) if p.profile else [(p.name, p.arguments)]
            check(env, stack, f"agents[{i}].train_perturbations[{j}]")
        if agent.reward is not None:
            check(env, [("reward", agent.reward)], f"agents[{i}].reward")
    envs = list({e.model_dump_json(): e for e in (spec.env_of(a) for a in spec.agents)}.values())
    for i, sweep in enumerate(spec.sweeps):
        for point in sweep_points(sweep):
            for env in envs:
                check(env, point.perturbations, f"sweeps[{i}]")
