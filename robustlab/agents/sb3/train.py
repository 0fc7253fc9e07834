"""PPO and SAC training from Stable-Baselines3 on our batched envs.

The envs are one gymnasium ``VectorEnv`` seen by SB3 through
:class:`~robustlab.agents.sb3.vecenv.VectorEnvAdapter`; the config's hyper-parameters pass
through to SB3's constructor. Every SB3 call runs inside
:func:`~robustlab.agents.sb3.rngs.confined_global_rngs`.

**Stopping at competence** (``stop_at``). The check runs at the start of a rollout, when
training has gone past a multiple of ``every_steps`` since the previous rollout: the policy has
then just been updated on every step collected so far (PPO: after each update; SAC: after the
gradient steps of the last ``train_freq`` steps). If it passes, the next env step is the last:
SB3 discards it (it is neither stored nor trained on, and not in the curve), so the stopped
model is the model a run capped at ``train_steps`` steps would end with. The check neither
steps the training envs nor draws from any generator (deterministic actions on their own envs),
so up to the stop a run with ``stop_at`` trains exactly as one without.

**Optimizer steps** are torch's multi-tensor (``foreach``) form where the config leaves the
choice to torch (:func:`foreach_optimizer_steps`). On the CPU torch picks the per-tensor loop;
the multi-tensor form runs the same operations on each tensor and gives the same bits
(``tests/agents/sb3/test_train.py`` trains PPO and SAC both ways and compares every weight),
so models trained before it are still what a run trains now. Measured on this machine
(2-core AMD EPYC, one torch thread, SAC at ``[64, 64]``, batch 256): the actor's and critic's
Adam steps take 617–674 µs in all instead of 872–880, out of 6.3 ms per gradient step.

**Two more per-step shortcuts, also bit-identical** (the same test covers them): a policy
without dropout or normalisation layers skips SB3's train/eval mode switches
(:func:`skip_mode_switches`), and SAC's target-network update runs as two multi-tensor
operations (:func:`foreach_target_updates`) instead of a Python loop over tensors.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from functools import partial
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecMonitor

from robustlab.agents.competence import (
    CheckResult,
    StopAtConfig,
    check_seeds,
    checks_due,
    run_check,
    training_record,
)
from robustlab.agents.registry import MakeEnvs, TrainResult, make_curve
from robustlab.agents.sb3.config import RESERVED, PpoConfig, SacConfig
from robustlab.agents.sb3.policy import SB3_CLASSES, Sb3Policy
from robustlab.agents.sb3.rngs import confined_global_rngs
from robustlab.agents.sb3.vecenv import VectorEnvAdapter
from robustlab.envs.params import CartPoleParams

ACTIVATIONS: dict[str, type[torch.nn.Module]] = {
    "elu": torch.nn.ELU,
    "leaky_relu": torch.nn.LeakyReLU,
    "relu": torch.nn.ReLU,
    "tanh": torch.nn.Tanh,
}
""":data:`~robustlab.agents.sb3.config.ACTIVATION_NAMES` -> the ``torch.nn`` class."""


def valid_hyperparams(algo: str) -> list[str]:
    """The constructor arguments of the installed SB3's ``algo`` class that ``hyperparams``
    may set, read from its signature (the static lists in ``config`` must equal it)."""
    params = inspect.signature(SB3_CLASSES[algo].__init__).parameters
    return sorted(name for name in params if name not in ("self", *RESERVED))


class CurveCallback(BaseCallback):
    """Collects ``(timesteps, return)`` of every finished episode from ``VecMonitor``'s info,
    and stops training at competence when given a ``stop_at`` and its ``check``.

    ``check(timesteps)`` runs one competence check of the current policy and returns its
    :class:`~robustlab.agents.competence.CheckResult`.
    """

    def __init__(
        self,
        stop_at: StopAtConfig | None = None,
        check: Callable[[int], CheckResult] | None = None,
    ) -> None:
        super().__init__()
        if (stop_at is None) != (check is None):
            raise ValueError("CurveCallback: give both stop_at and check, or neither")
        self.timesteps: list[int] = []
        self.returns: list[float] = []
        self.stop_at = stop_at
        self.check = check
        self.checks: list[CheckResult] = []
        self.stop_steps: int | None = None
        """Training steps at the check that passed; None while training goes on."""
        self._previous_start = 0

    def _on_rollout_start(self) -> None:
        if self.stop_at is None or self.stop_steps is not None:
            return
        steps = self.num_timesteps
        due = checks_due(self._previous_start, steps, self.stop_at.every_steps)
        self._previous_start = steps
        if due:
            result = self.check(steps)
            self.checks.append(result)
            if result.success >= self.stop_at.success:
                self.stop_steps = steps

    def _on_step(self) -> bool:
        if self.stop_steps is not None:
            return False  # SB3 drops this step's transition and stops
        for info in self.locals["infos"]:
            episode = info.get("episode")
            if episode is not None:
                self.timesteps.append(self.num_timesteps)
                self.returns.append(float(episode["r"]))
        return True


def train_sb3(
    config: PpoConfig | SacConfig,
    make_envs: MakeEnvs | None,
    seed: int,
    *,
    env_id: str | None = None,
    model_params: CartPoleParams | None = None,
    check_envs: MakeEnvs | None = None,
) -> TrainResult:
    """Train ``config.algo`` for ``config.timesteps`` steps on ``make_envs(config.n_envs)``.

    ``make_envs`` builds the training envs (or ``env_id`` is made with gymnasium);
    ``model_params`` is accepted for the registry's signature and ignored (PPO and SAC learn
    from the plant, not from a model). With ``config.stop_at``, ``check_envs(n)`` builds the
    nominal envs of the competence checks (default: ``env_id``'s registered envs), and training
    stops at the first check passed (see the module docstring).

    One torch thread (the machines are shared; results do not depend on the thread count).
    The same config, envs and seed give the same model. ``train_steps`` of the result is SB3's
    step count at the end (a PPO budget is rounded up to whole rollouts), or the steps at the
    check that stopped training.
    """
    callback = CurveCallback()
    if config.stop_at is not None:
        nominal = _check_envs(check_envs, env_id)
        seeds = check_seeds(seed, config.stop_at.episodes)
        checked = Sb3Policy(None, config.algo)  # acts with the model being trained

        def check(steps: int) -> CheckResult:
            return run_check(checked, nominal, seeds, steps)

        callback = CurveCallback(config.stop_at, check)
    envs = _make_training_envs(config.n_envs, make_envs, env_id)
    venv = VecMonitor(VectorEnvAdapter(envs))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with confined_global_rngs():
            model = SB3_CLASSES[config.algo](
                config.policy,
                venv,
                seed=seed,
                device="cpu",
                policy_kwargs=_policy_kwargs(config.policy_kwargs),
                **config.hyperparams,
            )
            foreach_optimizer_steps(model)
            skip_mode_switches(model)
            if callback.check is not None:
                checked.model = model
            with foreach_target_updates():
                model.learn(total_timesteps=config.timesteps, callback=callback)
    finally:
        torch.set_num_threads(threads)
        venv.close()
    curve = make_curve(range(len(callback.returns)), callback.timesteps, callback.returns)
    stopped = callback.stop_steps is not None
    train_steps = callback.stop_steps if stopped else int(model.num_timesteps)
    training = None
    if config.stop_at is not None:
        training = training_record(train_steps, stopped, callback.checks)
    policy = Sb3Policy(model, config.algo, config.saved_fields(), training=training)
    return TrainResult(policy, curve, train_steps, stopped, tuple(callback.checks))


def foreach_optimizer_steps(model: Any) -> None:
    """Give every torch optimizer of the SB3 ``model`` the multi-tensor (``foreach``) step
    wherever its parameter group leaves ``foreach`` to torch (None) and is not ``fused``.
    Same operations per tensor, same bits (see the module docstring); an ``optimizer_kwargs``
    that sets ``foreach`` or ``fused`` is kept."""
    holders = [model, *model.policy.modules()]
    optimizers = {
        id(value): value
        for holder in holders
        for value in vars(holder).values()
        if isinstance(value, torch.optim.Optimizer)
    }
    for optimizer in optimizers.values():
        for group in optimizer.param_groups:
            if "foreach" in group and group["foreach"] is None and not group.get("fused"):
                group["foreach"] = True


MODE_DEPENDENT = (
    torch.nn.modules.dropout._DropoutNd,
    torch.nn.modules.batchnorm._NormBase,
    torch.nn.RReLU,
)
"""torch's layers that compute differently in training and in evaluation mode."""


def skip_mode_switches(model: Any) -> bool:
    """Make the SB3 policy's ``set_training_mode`` a no-op where no layer depends on the mode.

    SAC switches the mode twice per env step (evaluation to act, training to learn), and each
    switch walks every module: about 5% of a SAC step at ``[64, 64]``. Without dropout or
    normalisation layers (:data:`MODE_DEPENDENT`) the mode changes no result. Set on this
    policy object only; a saved and reloaded policy is SB3's own. Returns whether it was set.
    """
    policy = model.policy
    if any(isinstance(module, MODE_DEPENDENT) for module in policy.modules()):
        return False
    policy.set_training_mode = _keep_mode
    return True


def _keep_mode(mode: bool) -> None:
    """SB3's ``set_training_mode`` for a policy whose layers ignore the mode."""


@contextmanager
def foreach_target_updates() -> Iterator[None]:
    """SB3 SAC's target-network update (``polyak_update``) as two multi-tensor operations.

    The same scale and add on every tensor, so the same bits (``tests/agents/sb3/
    test_train.py``); SB3's version loops over the tensors in Python. Swapped into SB3's SAC
    module for the ``with`` block only.
    """
    import stable_baselines3.sac.sac as sac_module

    original = sac_module.polyak_update
    sac_module.polyak_update = foreach_polyak_update
    try:
        yield
    finally:
        sac_module.polyak_update = original


def foreach_polyak_update(params: Iterable[Any], target_params: Iterable[Any], tau: float) -> None:
    """``target = (1 - tau) * target + tau * param`` for every pair, in place, as SB3's
    ``polyak_update`` computes it (scale, then add with ``alpha = tau``)."""
    with torch.no_grad():
        sources = [param.data for param in params]
        targets = [param.data for param in target_params]
        if len(sources) != len(targets):
            raise ValueError(f"{len(sources)} parameters for {len(targets)} target parameters")
        if targets:
            torch._foreach_mul_(targets, 1 - tau)
            torch._foreach_add_(targets, sources, alpha=tau)


def _check_envs(check_envs: MakeEnvs | None, env_id: str | None) -> MakeEnvs:
    if check_envs is not None:
        return check_envs
    if env_id is None:
        raise ValueError(
            "stop_at needs check_envs= (the nominal envs of the competence check) or env_id="
        )
    return partial(gym.make_vec, env_id, vectorization_mode="vector_entry_point")


def _make_training_envs(
    n_envs: int, make_envs: MakeEnvs | None, env_id: str | None
) -> gym.vector.VectorEnv:
    if make_envs is not None:
        envs = make_envs(n_envs)
    elif env_id is not None:
        envs = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point")
    else:
        raise ValueError("training needs make_envs= or env_id=")
    if envs.num_envs != n_envs:
        raise ValueError(f"make_envs({n_envs}) returned {envs.num_envs} envs")
    return envs


def _policy_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    kwargs = dict(kwargs)
    if "activation_fn" in kwargs:
        kwargs["activation_fn"] = ACTIVATIONS[kwargs["activation_fn"]]
    return kwargs
