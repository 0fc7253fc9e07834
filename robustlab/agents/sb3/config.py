"""PPO and SAC configs: the agent table's fields, checked without importing SB3 or torch.

The hyper-parameters a table may pass to SB3's constructors are listed here
(:data:`PPO_HYPERPARAMS`, :data:`SAC_HYPERPARAMS`) rather than read from SB3's signatures, so
that validating a study loads neither library; ``tests/agents/sb3/test_config.py`` checks that
they equal the installed SB3's constructor arguments minus :data:`RESERVED`.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import Field, field_validator

from robustlab.agents.competence import StopAtConfig
from robustlab.config import StrictConfig

RESERVED = ("policy", "env", "seed", "policy_kwargs", "_init_setup_model")
"""Constructor arguments set by the config's own fields or by the trainer, not ``hyperparams``."""

PPO_HYPERPARAMS = (
    "batch_size",
    "clip_range",
    "clip_range_vf",
    "device",
    "ent_coef",
    "gae_lambda",
    "gamma",
    "learning_rate",
    "max_grad_norm",
    "n_epochs",
    "n_steps",
    "normalize_advantage",
    "rollout_buffer_class",
    "rollout_buffer_kwargs",
    "sde_sample_freq",
    "stats_window_size",
    "target_kl",
    "tensorboard_log",
    "use_sde",
    "verbose",
    "vf_coef",
)
"""Keyword arguments of SB3 2.9's ``PPO.__init__`` that ``hyperparams`` may set (sorted)."""

SAC_HYPERPARAMS = (
    "action_noise",
    "batch_size",
    "buffer_size",
    "device",
    "ent_coef",
    "gamma",
    "gradient_steps",
    "learning_rate",
    "learning_starts",
    "n_steps",
    "optimize_memory_usage",
    "replay_buffer_class",
    "replay_buffer_kwargs",
    "sde_sample_freq",
    "stats_window_size",
    "target_entropy",
    "target_update_interval",
    "tau",
    "tensorboard_log",
    "train_freq",
    "use_sde",
    "use_sde_at_warmup",
    "verbose",
)
"""Keyword arguments of SB3 2.9's ``SAC.__init__`` that ``hyperparams`` may set (sorted)."""

PPO_N_STEPS = 2048
"""SB3 2.9's default ``n_steps`` of PPO: steps collected from each env per rollout."""
SAC_TRAIN_FREQ = 1
"""SB3 2.9's default ``train_freq`` of SAC: steps of each env collected between updates."""

HYPERPARAMS: dict[str, tuple[str, ...]] = {"ppo": PPO_HYPERPARAMS, "sac": SAC_HYPERPARAMS}
"""Algorithm name -> the hyper-parameters its table may set."""

MEASURED_TRAIN_RATES: tuple[tuple[dict[str, Any], float, str], ...] = (
    (
        {
            "algo": "ppo",
            "n_envs": 8,
            "policy_kwargs": {},
            "hyperparams": {"n_steps": 64, "batch_size": 128, "learning_rate": 0.001},
        },
        2_410,
        "benchmarks/competent_seed, the sweep's PPO: 10 seeds, 157k steps in 65.2 s of process "
        "CPU (one core, one torch thread, stop_at checks included; 2-core AMD EPYC, 2026-12-23)",
    ),
    (
        {
            "algo": "sac",
            "n_envs": 4,
            "policy_kwargs": {"net_arch": [64, 64]},
            "hyperparams": {
                "learning_rate": 0.001,
                "buffer_size": 50000,
                "learning_starts": 1000,
                "batch_size": 256,
                "train_freq": 1,
                "gradient_steps": 2,
            },
        },
        331,
        "benchmarks/competent_seed, the sweep's SAC: 10 seeds, 522k steps in 1578.5 s of process "
        "CPU (one core, one torch thread, stop_at checks included; 2-core AMD EPYC, 2026-12-24)",
    ),
)
"""Training speeds measured for exact settings, ``(settings, env-steps/s of one worker,
source)``: ``settings`` is :meth:`_Sb3Config.rate_key` (algorithm, ``n_envs``,
``policy_kwargs``, ``hyperparams``). ``robustlab run --dry-run`` prices an agent with these
settings at this rate instead of the algorithm's (SB3 SAC's speed varies 5× with its network
size and updates per step); any other setting gets the algorithm's rate."""

ACTIVATION_NAMES = ("elu", "leaky_relu", "relu", "tanh")
"""Names a TOML file may give ``policy_kwargs.activation_fn`` (the trainer maps them to
``torch.nn`` classes)."""


class _Sb3Config(StrictConfig):
    algo: ClassVar[str]

    timesteps: int = Field(100_000, gt=0)
    """Environment steps to train for, summed over the ``n_envs`` training envs (the cap when
    ``stop_at`` is set)."""
    n_envs: int = Field(1, gt=0)
    """Training envs stepped together (one batched env of this many copies)."""
    policy: Literal["MlpPolicy"] = "MlpPolicy"
    """SB3's policy class name."""
    policy_kwargs: dict[str, Any] = Field(default_factory=dict)
    """Passed to the policy, e.g. ``{net_arch = [64, 64], activation_fn = "tanh"}``."""
    hyperparams: dict[str, Any] = Field(default_factory=dict)
    """Keyword arguments of SB3's constructor (``learning_rate``, ``gamma``, ``n_steps``, ...);
    units are SB3's (steps, per-step discount). A name not in its signature is an error. Unset
    ones take SB3 2.9's defaults (PPO ``n_steps`` 2048, SAC ``train_freq`` 1): training runs
    whole rounds of ``n_envs`` × those steps, so study validation warns when ``timesteps`` is
    not a multiple."""
    stop_at: StopAtConfig | None = None
    """Stop training once the deterministic policy succeeds on this share of nominal check
    episodes (:mod:`robustlab.agents.competence`); None trains to ``timesteps``."""

    @field_validator("hyperparams")
    @classmethod
    def _check_hyperparams(cls, value: dict[str, Any]) -> dict[str, Any]:
        valid = HYPERPARAMS[cls.algo]
        reserved = sorted(set(value) & set(RESERVED))
        if reserved:
            raise ValueError(
                f"{reserved} cannot be set in hyperparams: they come from the config's own "
                "fields (policy, policy_kwargs) or from the trainer (env, seed)"
            )
        unknown = sorted(set(value) - set(valid))
        if unknown:
            raise ValueError(
                f"unknown {cls.algo.upper()} hyper-parameter(s) {unknown}; "
                f"valid: {', '.join(valid)}"
            )
        return value

    @field_validator("policy_kwargs")
    @classmethod
    def _check_activation(cls, value: dict[str, Any]) -> dict[str, Any]:
        name = value.get("activation_fn")
        if name is not None and name not in ACTIVATION_NAMES:
            raise ValueError(
                f"activation_fn: expected one of {sorted(ACTIVATION_NAMES)}, got {name!r}"
            )
        return value

    def steps_per_round(self) -> tuple[int, str] | None:
        """SB3's unit of training, env steps, and its wording: ``learn`` collects whole rounds
        until it has ``timesteps``; None where it cannot be told before training."""
        return None

    def trained_timesteps(self) -> tuple[int, str]:
        """The env steps ``learn(total_timesteps=timesteps)`` trains (at most, with
        ``stop_at``): ``timesteps`` rounded up to :meth:`steps_per_round`, and what rounds it
        (``"PPO's 8 envs × 2048 n_steps, rounded up to whole rollouts"``; ``""`` when exact)."""
        unit = self.steps_per_round()
        if unit is None or self.timesteps % unit[0] == 0:
            return self.timesteps, ""
        return -(-self.timesteps // unit[0]) * unit[0], unit[1]

    def saved_fields(self) -> dict[str, Any]:
        """The config as saved in ``policy.json``: JSON, without ``stop_at`` when it is unset,
        so that a model trained without it is saved as before ``stop_at`` existed."""
        return self.model_dump(mode="json", exclude=None if self.stop_at else {"stop_at"})

    def rate_key(self) -> dict[str, Any]:
        """What sets the speed of training: algorithm, ``n_envs``, ``policy_kwargs`` and
        ``hyperparams`` (not the budget, not ``stop_at``)."""
        return {
            "algo": self.algo,
            "n_envs": self.n_envs,
            "policy_kwargs": self.policy_kwargs,
            "hyperparams": self.hyperparams,
        }

    def measured_train_rate(self) -> tuple[float, str] | None:
        """Env-steps per second of one worker and their source, where
        :data:`MEASURED_TRAIN_RATES` has these very settings; else None."""
        key = self.rate_key()
        for settings, rate, source in MEASURED_TRAIN_RATES:
            if settings == key:
                return rate, source
        return None


class PpoConfig(_Sb3Config):
    """PPO (Stable-Baselines3) on ``n_envs`` batched envs."""

    algo: ClassVar[str] = "ppo"
    n_envs: int = Field(8, gt=0)
    """Training envs stepped together; PPO collects ``n_steps`` from each per update."""

    def steps_per_round(self) -> tuple[int, str]:
        n_steps = int(self.hyperparams.get("n_steps", PPO_N_STEPS))
        return self.n_envs * n_steps, (
            f"PPO's {_envs(self.n_envs)} × {n_steps} n_steps, rounded up to whole rollouts"
        )


class SacConfig(_Sb3Config):
    """SAC (Stable-Baselines3); needs a continuous (Box) action space."""

    algo: ClassVar[str] = "sac"

    def steps_per_round(self) -> tuple[int, str] | None:
        freq = self.hyperparams.get("train_freq", SAC_TRAIN_FREQ)
        if isinstance(freq, list | tuple):
            if len(freq) != 2 or freq[1] != "step":
                return None  # counted in episodes: their lengths are not known before training
            freq = freq[0]
        return self.n_envs * int(freq), (
            f"SAC's {_envs(self.n_envs)} × {freq} train_freq steps, rounded up to whole "
            "collection rounds"
        )


def _envs(count: int) -> str:
    return f"{count} env{'s' if count != 1 else ''}"
