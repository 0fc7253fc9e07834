"""PPO and SAC from Stable-Baselines3, trained on our batched envs and adapted to the protocol.

``config`` holds the configs (pydantic only: validating a study's PPO or SAC table loads
neither SB3 nor torch), ``train`` the trainer, ``policy`` a trained model behind the one policy
protocol, ``vecenv`` the adapter that shows SB3 one gymnasium ``VectorEnv`` and ``rngs`` the
guard that keeps SB3's global seeding from leaking out. The names below are imported from their
module on first use:

    >>> import robustlab
    >>> from robustlab.agents.sb3 import PpoConfig, train_sb3
    >>> config = PpoConfig(timesteps=64, n_envs=2, hyperparams={"n_steps": 32})
    >>> result = train_sb3(config, None, 0, env_id="robustlab/ContinuousCartPole-v1")
    >>> result.policy.algo, list(result.curve.columns)
    ('ppo', ['episode', 'timesteps', 'return'])
"""

from robustlab.agents._lazy import lazy_exports

_EXPORTS = {
    "ACTIVATION_NAMES": "config",
    "MEASURED_TRAIN_RATES": "config",
    "PPO_HYPERPARAMS": "config",
    "PpoConfig": "config",
    "RESERVED": "config",
    "SAC_HYPERPARAMS": "config",
    "SacConfig": "config",
    "ACTIVATIONS": "train",
    "CurveCallback": "train",
    "train_sb3": "train",
    "valid_hyperparams": "train",
    "MODEL_FILE": "policy",
    "SB3_CLASSES": "policy",
    "Sb3Policy": "policy",
    "load_sb3_policy": "policy",
    "confined_global_rngs": "rngs",
    "VectorEnvAdapter": "vecenv",
}
"""Public name -> the submodule of this package that defines it."""

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
