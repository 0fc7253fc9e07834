"""The algorithm registry: from an agent table's ``algorithm`` name to its config and trainer.

Every algorithm is an :class:`Algorithm`: a typed config class (frozen, unknown keys rejected
with the list of known ones), a ``train(config, make_envs, seed, *, env_id, model_params)``
function that returns a :class:`TrainResult`, a loader of saved folders, and the facts the rest
of robustlab asks about it (classical or learned, deterministic in its seed, lockstep trainer,
learning-curve axis, cost rank, measured speed and memory), so that nothing outside ``agents/``
names an algorithm. Entries name their classes by import path and are resolved on first use, so
the registry imports nothing heavy and works before every algorithm's module exists.

Two entries are not trained here: ``sb3`` (a model SB3 saved elsewhere) and ``policy`` (a
user's ``module:make_policy``), in :mod:`robustlab.agents.external`. Installed packages add
algorithms through the ``robustlab.algorithms`` entry points (:mod:`robustlab.plugins`): a name
maps to an :class:`Algorithm`, imported when the name is first looked up.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import gymnasium as gym
import pandas as pd
from pydantic import BaseModel

from robustlab.agents import protocol
from robustlab.agents.protocol import POLICY_FILE, Policy
from robustlab.config import ConfigError, Problem, parse, unknown_keys_message
from robustlab.envs.params import PARAM_NAMES, CartPoleParams
from robustlab.plugins import ALGORITHM_GROUP, PluginError, PluginRegistry

CurveAxis = Literal["episode", "timesteps"]

MakeEnvs = Callable[[int], gym.vector.VectorEnv]
"""``make_envs(num_envs)``: a fresh gymnasium ``VectorEnv`` of ``num_envs`` training envs."""

CURVE_FIELDS = {"episode": "int64", "timesteps": "int64", "return": "float64"}
"""The columns (and dtypes) of :attr:`TrainResult.curve`."""


@dataclass(frozen=True)
class TrainResult:
    """What training gives back: the policy and its learning curve.

    ``curve`` has one row per finished training episode: ``episode`` (index from 0),
    ``timesteps`` (environment steps seen, over all training envs, by the end of the episode)
    and ``return`` (the training reward's sum). It is empty for LQR and LQG, which do not learn.

    ``train_steps`` is the environment steps the policy was trained on (over all training envs):
    the budget, or fewer where ``stop_at`` stopped training (``stopped``); None for LQR and LQG.
    ``checks`` are the competence checks run on the way (``stop_at`` only), in order.
    """

    policy: Policy
    curve: pd.DataFrame
    train_steps: int | None = None
    stopped: bool = False
    checks: tuple[Any, ...] = ()


def empty_curve() -> pd.DataFrame:
    """A curve with no rows and the right columns."""
    return make_curve([], [], [])


def make_curve(
    episodes: Sequence[int], timesteps: Sequence[int], returns: Sequence[float]
) -> pd.DataFrame:
    """A learning curve frame with the columns of :data:`CURVE_FIELDS`."""
    frame = pd.DataFrame({"episode": episodes, "timesteps": timesteps, "return": returns})
    return frame.astype(CURVE_FIELDS)


def resolve_model_params(
    model_params: CartPoleParams | None,
    env_id: str | None,
    overrides: Mapping[str, float] | None = None,
) -> CartPoleParams:
    """The parameters a model-based controller is designed on.

    ``model_params`` if given, else the nominal parameters of ``env_id`` (its registered
    ``force_max`` included), then the config's ``overrides`` on top.
    """
    if model_params is None:
        if env_id is None:
            raise ValueError("a model-based controller needs model_params= or env_id=")
        from robustlab.envs.registration import ENV_IDS

        if env_id not in ENV_IDS:
            raise ValueError(f"unknown env id {env_id!r}; known: {', '.join(ENV_IDS)}")
        kwargs = {k: v for k, v in ENV_IDS[env_id].items() if k in PARAM_NAMES}
        model_params = CartPoleParams(**kwargs)
    return model_params.replace(**dict(overrides or {}))


@dataclass(frozen=True)
class Rate:
    """A measured throughput of one worker, in env-steps per second, and where it comes from."""

    env_steps_per_s: float
    """Env-steps per second of one worker process."""
    source: str
    """The measurement it was taken from (a benchmark, a timed run), as printed by
    ``robustlab run --dry-run``."""

    def __post_init__(self) -> None:
        if not self.env_steps_per_s > 0:
            raise ValueError(f"env_steps_per_s: expected > 0, got {self.env_steps_per_s!r}")
        if not self.source:
            raise ValueError("source: expected where the rate comes from, got ''")


_EVAL_GRID = "README benchmark table, `eval_grid` (PPO MLP, 100 episodes × 50 levels, batched)"
_RELATIVE = (
    "× {factor} (act + step of 8192 slots with sensor noise, timed against {anchor} in one "
    "process: {ours} {ratio})"
)

REPLAY_BYTES_PER_STEP = 48
"""One transition of an SB3 replay buffer on the cart-pole, in bytes: float32 observation and
next observation (4 values each), action, reward, done and timeout (4 B each)."""
SB3_BUFFER_SIZE = 1_000_000
"""SB3's default ``buffer_size`` of an off-policy algorithm, in transitions."""


def replay_buffer_bytes(config: Any) -> int:
    """Bytes of an SB3 replay buffer at the end of training: ``min(buffer_size, timesteps)``
    transitions of :data:`REPLAY_BYTES_PER_STEP` (``buffer_size`` from ``hyperparams``, else
    :data:`SB3_BUFFER_SIZE`)."""
    buffer = dict(getattr(config, "hyperparams", {})).get("buffer_size", SB3_BUFFER_SIZE)
    return min(int(buffer), int(config.timesteps)) * REPLAY_BYTES_PER_STEP


@dataclass(frozen=True)
class Algorithm:
    """One trainable algorithm, named by import paths (``"module:attribute"``).

    ``train_path`` names ``train(config, make_envs, seed, *, env_id=None, model_params=None)
    -> TrainResult``. ``train_many_path``, if set, names a trainer of several ``(config, seed)``
    pairs at once, ``train_many(configs, seeds, env_id=None, make_envs=None)`` (REINFORCE's
    lockstep training); :meth:`train` then uses it with one pair when ``train_path`` is None,
    and without it :meth:`train_many` calls ``train`` once per pair. ``loader_path`` names
    ``load(directory, meta) -> Policy``, which reads a folder the algorithm's policy saved
    (``meta`` is its ``policy.json``). The other fields are facts about the algorithm that
    planning, running and reporting read instead of naming algorithms.
    """

    name: str
    config_path: str
    train_path: str | None
    train_many_path: str | None = None
    description: str = ""
    classical: bool = False
    """Designed on the cart-pole's linear model, not learned: reports show it as the reference,
    and it needs an env whose model robustlab knows (a ``robustlab/`` id)."""
    deterministic_in_seed: bool = False
    """Training ignores the seed, so every seed gives the same agent (DESIGN decision 9: one
    design, whose uncertainty is over episodes, not over copies)."""
    curve_axis: CurveAxis | None = "timesteps"
    """The x axis of its learning curve: ``"episode"`` (one update per episode) or
    ``"timesteps"`` (env steps); None when it learns nothing and its curve is empty."""
    cost_rank: int = 0
    """Training cost relative to the others, 0 for the costliest: the runner starts costlier
    trainings first so that the longest does not start last."""
    loader_path: str | None = None
    """``"module:function"`` reading a saved folder, ``load(directory, meta) -> Policy``:
    :func:`load_policy` calls it for the folders whose ``policy.json`` names this algorithm."""
    train_rate: Rate | None = None
    """Training speed of one worker (a lockstep task counts all its seeds' steps); None when it
    trains on no env steps or was not measured. ``robustlab.study.cost`` prices training with
    it."""
    eval_rate: Rate | None = None
    """Evaluation speed of one worker, env-steps counted as the episodes' lengths (batched,
    acting included); None if not measured."""
    slot_bytes: int | None = None
    """Memory one env slot of an evaluation batch holds, in bytes (env, rollout accumulators,
    the policy's activations, the batch's rows): the peak-RSS growth of ``evaluate`` at 32768
    slots, rounded up (each entry gives its measurement); None if not measured."""
    training_bytes_path: str | None = None
    """``"module:function"``, ``bytes(config) -> int``: memory that training one seed holds
    beyond a loaded worker and that grows with the config (SAC's replay buffer), in bytes; None
    when there is none. :meth:`training_bytes` calls it."""
    external: bool = False
    """Loaded from elsewhere, never trained here (``sb3``, ``policy``): it takes no training
    perturbations or reward shaping, has no budget, and is one design
    (``deterministic_in_seed``)."""
    check_path: str | None = None
    """``"module:function"``, ``check(config, folder) -> dict``: ``load_study``'s checks of an
    agent table's files against the study file's ``folder`` (they exist; an SB3 zip outside it
    needs ``trusted``); returns the settings to replace (paths made absolute) and raises a
    :class:`~robustlab.config.ConfigError` located inside the table. None: no files."""
    identity_path: str | None = None
    """``"module:function"``, ``identity(config) -> dict``: run when the study is planned, what
    determines the policy where the table alone does not (the SB3 class resolved and the file's
    SHA-256, which stand for its path in the model cache key). None: the table's settings."""

    def __post_init__(self) -> None:
        if self.curve_axis not in ("episode", "timesteps", None):
            raise ValueError(
                f"{self.name}: curve_axis: expected 'episode', 'timesteps' or None, "
                f"got {self.curve_axis!r}"
            )
        if self.cost_rank < 0:
            raise ValueError(f"{self.name}: cost_rank: expected >= 0, got {self.cost_rank}")
        if self.slot_bytes is not None and self.slot_bytes <= 0:
            raise ValueError(f"{self.name}: slot_bytes: expected > 0, got {self.slot_bytes}")
        if self.external and not self.deterministic_in_seed:
            raise ValueError(
                f"{self.name}: an external policy is one design (deterministic_in_seed = True)"
            )

    def check_files(self, config: Any, folder: Path) -> dict[str, Any]:
        """The settings an agent table's files change once checked against the study file's
        ``folder`` (:attr:`check_path`); ``{}`` where the algorithm reads no files."""
        if self.check_path is None:
            return {}
        return dict(_import(self.check_path)(config, Path(folder)))

    def identity(self, config: Any) -> dict[str, Any] | None:
        """What determines the policy besides its table (:attr:`identity_path`), resolved now;
        None where the table's settings are all of it."""
        if self.identity_path is None:
            return None
        return dict(_import(self.identity_path)(config))

    @property
    def lockstep(self) -> bool:
        """True when several agents of this algorithm train at once (``train_many_path`` set)."""
        return self.train_many_path is not None

    def training_bytes(self, config: Any) -> int:
        """Bytes training one seed with ``config`` holds beyond a loaded worker
        (:attr:`training_bytes_path`); 0 when the algorithm names none."""
        if self.training_bytes_path is None:
            return 0
        return int(_import(self.training_bytes_path)(config))

    @property
    def config_class(self) -> type:
        """The config class (imported on first use)."""
        return _import(self.config_path)

    def make_config(self, table: Mapping[str, Any] | None = None) -> Any:
        """Validate an agent table's fields (without ``algorithm``) into the config.

        Raises :class:`~robustlab.config.ConfigError` (a ``ValueError``) whose problems locate
        each error inside the table (``"hyperparams: unknown PPO hyper-parameter(s) …"``).
        ``stop_at`` (:class:`~robustlab.agents.competence.StopAtConfig`) is common to every
        learned algorithm; a classical one refuses it with a sentence saying why.
        """
        table = table or {}
        if self.classical and STOP_AT in table:
            learned = ", ".join(
                sorted(n for n, a in ALGORITHMS.items() if not (a.classical or a.external))
            )
            raise ConfigError(
                [
                    Problem(
                        STOP_AT,
                        f"{self.name.upper()} is designed on the model, not trained: stopping "
                        f"at competence applies to learned algorithms only ({learned})",
                    )
                ]
            )
        return build_config(self.config_class, table)

    def train(
        self,
        config: Any,
        make_envs: MakeEnvs | None,
        seed: int,
        *,
        env_id: str | None = None,
        model_params: CartPoleParams | None = None,
        check_envs: MakeEnvs | None = None,
    ) -> TrainResult:
        """Train one agent (see the class docstring).

        ``check_envs(n)`` builds the nominal envs (no training perturbations, no shaping) of
        the competence checks of a config with ``stop_at``; it reaches the trainer only then.
        """
        if self.train_path is None:
            return self.train_many(
                [config], make_envs, [seed], env_id=env_id, check_envs=check_envs
            )[0]
        return _import(self.train_path)(
            config,
            make_envs,
            seed,
            env_id=env_id,
            model_params=model_params,
            **_check_envs_argument([config], check_envs),
        )

    def train_many(
        self,
        configs: Sequence[Any],
        make_envs: MakeEnvs | None,
        seeds: Sequence[int],
        *,
        env_id: str | None = None,
        model_params: CartPoleParams | None = None,
        check_envs: MakeEnvs | None = None,
    ) -> list[TrainResult]:
        """Train one agent per ``(configs[i], seeds[i])``; lockstep where the algorithm can.

        ``check_envs`` as in :meth:`train`."""
        if len(configs) != len(seeds):
            raise ValueError(f"expected one seed per config, got {len(configs)} and {len(seeds)}")
        if self.train_many_path is None:
            return [
                self.train(
                    c, make_envs, s, env_id=env_id, model_params=model_params, check_envs=check_envs
                )
                for c, s in zip(configs, seeds, strict=True)
            ]
        results = _import(self.train_many_path)(
            list(configs),
            list(seeds),
            env_id=env_id,
            make_envs=make_envs,
            **_check_envs_argument(configs, check_envs),
        )
        return [_as_train_result(r) for r in results]


def build_config(cls: type, table: Mapping[str, Any]) -> Any:
    """``cls`` from a mapping: pydantic models are validated (:func:`robustlab.config.parse`,
    union tags left out of locations: :func:`union_tags`), dataclasses checked for keys;
    either raises :class:`~robustlab.config.ConfigError`."""
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        return parse(cls, table, skip=union_tags(cls))
    if dataclasses.is_dataclass(cls):
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = [key for key in table if key not in known]
        if unknown:
            raise ConfigError([Problem("", unknown_keys_message(unknown, known))])
        return cls(**table)
    raise TypeError(f"{cls!r}: expected a pydantic model or a dataclass config")


@functools.cache
def union_tags(model: type[BaseModel]) -> frozenset[tuple[str, str]]:
    """``(field, tag)`` for each member of every discriminated union in ``model`` and in the
    models it holds. pydantic puts the member's tag after the field in an error's location
    (``baseline.constant``); :func:`build_config` leaves it out, so the location is the
    table's key path (``baseline: unknown key 'vlue'; known: kind, value``)."""
    found: set[tuple[str, str]] = set()
    seen: set[type] = set()

    def visit_model(m: type[BaseModel]) -> None:
        if m not in seen:
            seen.add(m)
            for name, field in m.model_fields.items():
                visit(name, field.annotation, field.discriminator)

    def visit(name: str, annotation: Any, discriminator: Any) -> None:
        if get_origin(annotation) is Annotated:
            base, *extra = get_args(annotation)
            tags = [getattr(x, "discriminator", None) for x in extra]
            visit(name, base, next((t for t in tags if isinstance(t, str)), discriminator))
        elif isinstance(annotation, type) and issubclass(annotation, BaseModel):
            tag_field = annotation.model_fields.get(discriminator or "")
            if isinstance(discriminator, str) and tag_field is not None:
                found.update((name, str(tag)) for tag in get_args(tag_field.annotation))
            visit_model(annotation)
        else:
            union = get_origin(annotation) in (Union, types.UnionType)
            for arg in get_args(annotation):
                visit(name, arg, discriminator if union else None)

    visit_model(model)
    return frozenset(found)


def _as_train_result(result: Any) -> TrainResult:
    # REINFORCE's trainer is written elsewhere: accept a TrainResult, anything with .policy and
    # .curve, or a (policy, curve) pair.
    if isinstance(result, TrainResult):
        return result
    if hasattr(result, "policy") and hasattr(result, "curve"):
        return TrainResult(
            result.policy,
            result.curve,
            getattr(result, "train_steps", None),
            getattr(result, "stopped", False),
            tuple(getattr(result, "checks", ())),
        )
    policy, curve = result
    return TrainResult(policy, curve)


STOP_AT = "stop_at"
"""The agent-table key common to every learned algorithm: stop training at competence
(:class:`robustlab.agents.competence.StopAtConfig`)."""


def _check_envs_argument(configs: Sequence[Any], check_envs: MakeEnvs | None) -> dict[str, Any]:
    # Only trainers of a config with stop_at get check_envs=, so the classical trainers (and
    # any trainer written before stop_at) keep their signature.
    if check_envs is None or all(getattr(c, STOP_AT, None) is None for c in configs):
        return {}
    return {"check_envs": check_envs}


def _import(path: str) -> Any:
    module, _, attribute = path.partition(":")
    return getattr(importlib.import_module(module), attribute)


_EXTERNAL = "robustlab.agents.external"

_BUILTIN: dict[str, Algorithm] = {
    a.name: a
    for a in (
        Algorithm(
            name="reinforce",
            config_path="robustlab.agents.reinforce.config:ReinforceConfig",
            train_path=None,
            train_many_path="robustlab.agents.reinforce.train:train_reinforce",
            description="REINFORCE (ours, torch), many agents in lockstep",
            curve_axis="episode",
            cost_rank=2,
            loader_path="robustlab.agents.reinforce.policy:load_reinforce_policy",
            train_rate=Rate(
                17_028,
                "README benchmark table, `reinforce_grid` (5 variants × 5 seeds in lockstep)",
            ),
            eval_rate=Rate(
                147_000,
                "`eval_grid`'s rate "
                + _RELATIVE.format(
                    factor=2.9, anchor="PPO", ours="REINFORCE's MLP", ratio="5.6M / 1.9M"
                ),
            ),
            slot_bytes=8192,  # measured 6.6 KB
        ),
        Algorithm(
            name="ppo",
            config_path="robustlab.agents.sb3.config:PpoConfig",
            train_path="robustlab.agents.sb3.train:train_sb3",
            description="PPO from Stable-Baselines3",
            curve_axis="timesteps",
            cost_rank=1,
            loader_path="robustlab.agents.sb3.policy:load_sb3_policy",
            train_rate=Rate(
                2_031, "README benchmark table, `sb3_overhead` (PPO on robustlab's VecEnv)"
            ),
            eval_rate=Rate(50_774, _EVAL_GRID),
            slot_bytes=4096,  # measured 3.5 KB
        ),
        Algorithm(
            name="sac",
            config_path="robustlab.agents.sb3.config:SacConfig",
            train_path="robustlab.agents.sb3.train:train_sb3",
            description="SAC from Stable-Baselines3",
            curve_axis="timesteps",
            cost_rank=0,
            loader_path="robustlab.agents.sb3.policy:load_sb3_policy",
            train_rate=Rate(
                27,
                "README, shipped studies: SAC's 3 seeds × 150k steps took about 140 min on 2 "
                "cores (450k steps / 8400 s / 2 workers)",
            ),
            eval_rate=Rate(
                8_600,
                "`eval_grid`'s rate "
                + _RELATIVE.format(factor=0.17, anchor="PPO", ours="SAC", ratio="0.32M / 1.9M"),
            ),
            slot_bytes=4096,  # measured 2.7 KB
            training_bytes_path="robustlab.agents.registry:replay_buffer_bytes",
        ),
        Algorithm(
            name="lqr",
            config_path="robustlab.agents.classical.config:LqrConfig",
            train_path="robustlab.agents.classical.lqr:train_lqr",
            description="LQR on the linearised model",
            classical=True,
            deterministic_in_seed=True,
            curve_axis=None,
            cost_rank=4,
            loader_path="robustlab.agents.classical.lqr:load_lqr",
            eval_rate=Rate(
                1_013_074,
                "README benchmark table, `lqr_sweep` (LQR, 100 episodes × 50 levels, batched)",
            ),
            slot_bytes=1024,  # measured 0.7 KB
        ),
        Algorithm(
            name="lqg",
            config_path="robustlab.agents.classical.config:LqgConfig",
            train_path="robustlab.agents.classical.lqg:train_lqg",
            description="LQR on a Kalman filter's estimate",
            classical=True,
            deterministic_in_seed=True,
            curve_axis=None,
            cost_rank=3,
            loader_path="robustlab.agents.classical.lqg:load_lqg",
            eval_rate=Rate(
                314_000,
                "`lqr_sweep`'s rate "
                + _RELATIVE.format(factor=0.31, anchor="LQR", ours="LQG", ratio="3.0M / 9.6M"),
            ),
            slot_bytes=2048,  # measured 1.0 KB
        ),
        Algorithm(
            name="mujoco_lqr",
            config_path="robustlab.agents.classical.mujoco_lqr:MujocoLqrConfig",
            train_path="robustlab.agents.classical.mujoco_lqr:train_mujoco_lqr",
            description="LQR on a MuJoCo env's model, linearised by finite differences",
            classical=True,
            deterministic_in_seed=True,
            curve_axis=None,
            cost_rank=4,
            loader_path="robustlab.agents.classical.mujoco_lqr:load_mujoco_lqr",
        ),
        Algorithm(
            name="sb3",
            config_path=f"{_EXTERNAL}.config:Sb3FileConfig",
            train_path=f"{_EXTERNAL}.sb3_file:train_sb3_file",
            description="a Stable-Baselines3 (or sb3-contrib) model saved elsewhere: path, class",
            deterministic_in_seed=True,
            curve_axis=None,
            cost_rank=5,
            loader_path=f"{_EXTERNAL}.sb3_file:load_saved",
            external=True,
            check_path=f"{_EXTERNAL}.files:check_sb3_file",
            identity_path=f"{_EXTERNAL}.files:sb3_identity",
        ),
        Algorithm(
            name="policy",
            config_path=f"{_EXTERNAL}.config:PolicyEntryConfig",
            train_path=f"{_EXTERNAL}.entry:train_entry",
            description="your own policy, built by entry = 'package.module:make_policy'",
            deterministic_in_seed=True,
            curve_axis=None,
            cost_rank=5,
            loader_path=f"{_EXTERNAL}.entry:load_saved",
            external=True,
            identity_path=f"{_EXTERNAL}.files:entry_identity",
        ),
    )
}


def _load_plugin(name: str, obj: object) -> Algorithm:
    """Check a plug-in's object: an :class:`Algorithm` named as its entry point."""
    if not isinstance(obj, Algorithm):
        raise PluginError(
            f"{ALGORITHM_GROUP}: plug-in {name!r} gives {obj!r}; expected a "
            "robustlab.agents.Algorithm"
        )
    if obj.name != name:
        raise PluginError(
            f"{ALGORITHM_GROUP}: plug-in {name!r} gives the Algorithm {obj.name!r}; the entry "
            "point's name and the algorithm's name must agree"
        )
    return obj


ALGORITHMS: PluginRegistry[Algorithm] = PluginRegistry(ALGORITHM_GROUP, _BUILTIN, _load_plugin)
"""Algorithm name (as written in a study's agent table) -> :class:`Algorithm`: robustlab's own,
then the plug-ins (imported when first looked up; ``ALGORITHMS.origin(name)`` names the
package)."""


def curve_axis(algo: str) -> CurveAxis | None:
    """The x axis of ``algo``'s learning curve (:attr:`Algorithm.curve_axis`).

    Takes a name as a results table holds it; a name this registry does not know (results
    written elsewhere) gets ``"timesteps"``, the axis every curve has.
    """
    entry = ALGORITHMS.get(algo)
    return "timesteps" if entry is None else entry.curve_axis


def is_classical(algo: str) -> bool:
    """Whether ``algo`` is a classical reference (:attr:`Algorithm.classical`); False if unknown."""
    entry = ALGORITHMS.get(algo)
    return entry is not None and entry.classical


def is_external(algo: str) -> bool:
    """Whether ``algo`` loads a policy made elsewhere (:attr:`Algorithm.external`); False if
    unknown."""
    entry = ALGORITHMS.get(algo)
    return entry is not None and entry.external


def load_policy(directory: str | Path) -> Policy:
    """Load a policy saved by any algorithm's ``save`` (``policy.json``'s ``algo`` picks it).

    Dispatches through :attr:`Algorithm.loader_path`, importing only that algorithm's loader
    module (loading an LQR imports no torch). Raises ``FileNotFoundError`` or ``ValueError``
    naming ``policy.json`` when it is missing, damaged or names an algorithm that cannot be read.
    """
    directory = Path(directory)
    meta = protocol.read_policy_file(directory)
    algo = meta.get("algo")
    entry = ALGORITHMS.get(algo) if isinstance(algo, str) else None
    if entry is None or entry.loader_path is None:
        known = sorted(name for name, a in ALGORITHMS.items() if a.loader_path is not None)
        raise ValueError(
            f"{directory / POLICY_FILE}: unknown algo {algo!r}; known: {', '.join(known)}"
        )
    return _import(entry.loader_path)(directory, meta)
