"""``algo = "sb3"``: a model saved by Stable-Baselines3, copied into the model cache and swept.

"Training" loads the zip once (checking its spaces against the study's env) and saves a copy of
its bytes with ``policy.json`` (the class and the file's SHA-256); the loader reads that copy
back with SB3's own ``load``. Acting is one batched ``model.predict``; a recurrent model
(sb3-contrib's ``RecurrentPPO``) gets its state carried between steps and cleared at resets.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from robustlab.agents.external.config import Sb3FileConfig
from robustlab.agents.external.files import ExternalPolicyError, sb3_class, sha256_of
from robustlab.agents.protocol import write_policy_file
from robustlab.agents.registry import MakeEnvs, TrainResult, empty_curve

ALGO = "sb3"
MODEL_FILE = "model.zip"


class ExternalSb3Policy:
    """A loaded SB3 model behind the policy protocol (``algo = "sb3"``).

    ``act`` calls ``model.predict`` on the whole batch, passing the recurrent state and episode
    starts (ignored by feed-forward models). Sampled actions (``deterministic=False``) draw from
    this policy's own torch generator state, set by :meth:`seed`.
    """

    algo = ALGO

    def __init__(self, model: Any, class_name: str, source: Path, sha256: str):
        self.model = model
        self.class_name = class_name
        self.source = Path(source)
        """The zip the model was read from (copied byte for byte by :meth:`save`)."""
        self.sha256 = sha256
        self._state: Any = None
        self._starts: np.ndarray | None = None
        self.seed(0)

    def act(self, obs: npt.NDArray[np.floating], deterministic: bool = True) -> np.ndarray:
        import torch

        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim < 2:
            raise ValueError(f"obs: expected shape (N, obs_dim), got {obs.shape}")
        if self._starts is None or len(self._starts) != len(obs):
            self._state, self._starts = None, np.ones(len(obs), dtype=bool)
        with torch.random.fork_rng(devices=[]):
            torch.set_rng_state(self._sample_state)
            actions, self._state = self.model.predict(
                obs, state=self._state, episode_start=self._starts, deterministic=deterministic
            )
            self._sample_state = torch.get_rng_state()
        self._starts = np.zeros(len(obs), dtype=bool)
        return actions

    def reset(self, mask: npt.NDArray[np.bool_] | None = None) -> None:
        """Start new episodes where ``mask`` is True (a recurrent model's state is cleared)."""
        if mask is None or self._starts is None or len(mask) != len(self._starts):
            self._state, self._starts = None, None
        else:
            self._starts = self._starts | np.asarray(mask, dtype=bool)

    def seed(self, seed: int) -> None:
        import torch

        self._sample_state = torch.Generator().manual_seed(seed).get_state()

    def save(self, directory: str | Path) -> None:
        """Copy the zip's bytes (not a re-save: the cached file is the file that was hashed)
        and write ``policy.json``."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(self.source, directory / MODEL_FILE)
        write_policy_file(
            directory,
            ALGO,
            model_file=MODEL_FILE,
            sb3_class=self.class_name,
            sha256=self.sha256,
            source=str(self.source),
        )


def _load(cls: type, path: Path) -> Any:
    from robustlab.agents.sb3.rngs import confined_global_rngs

    with confined_global_rngs():  # SB3's load re-seeds the global generators
        return cls.load(path, device="cpu")


def load_sb3_file(config: Sb3FileConfig) -> ExternalSb3Policy:
    """The policy of ``config``'s zip, read with its class's own ``load``."""
    cls = sb3_class(config.class_)
    path = Path(config.path)
    digest = sha256_of(path)
    try:
        model = _load(cls, path)
    except Exception as error:  # an unpickled file can fail in any way
        raise ExternalPolicyError(
            f"{path}: {cls.__name__}.load failed ({type(error).__name__}: {error}); is it a "
            f"model saved by {cls.__name__}.save?"
        ) from None
    return ExternalSb3Policy(model, config.class_, path, digest)


def train_sb3_file(
    config: Sb3FileConfig,
    make_envs: MakeEnvs | None,
    seed: int,
    *,
    env_id: str | None = None,
    model_params: Any = None,
) -> TrainResult:
    """Load the zip (nothing is trained) and check its spaces against the study's env; the
    curve is empty and ``train_steps`` None."""
    policy = load_sb3_file(config)
    if make_envs is not None:
        envs = make_envs(1)
        try:
            check_spaces(policy.model, envs, Path(config.path))
        finally:
            envs.close()
    return TrainResult(policy, empty_curve())


def check_spaces(model: Any, envs: Any, path: Path) -> None:
    """SB3's rule: the model's observation and action spaces equal the env's."""
    for what, mine, theirs in (
        ("observation", model.observation_space, envs.single_observation_space),
        ("action", model.action_space, envs.single_action_space),
    ):
        if mine != theirs:
            raise ExternalPolicyError(
                f"{path}: the model's {what} space is {mine}, the study's env has {theirs}; "
                "evaluate it on the env it was trained on"
            )


def load_saved(directory: Path, meta: dict[str, Any]) -> ExternalSb3Policy:
    """Read a folder written by :meth:`ExternalSb3Policy.save` (the loader of
    :func:`~robustlab.agents.load_policy`)."""
    name = str(meta.get("sb3_class", ""))
    cls = sb3_class(name)
    path = directory / str(meta.get("model_file", MODEL_FILE))
    return ExternalSb3Policy(_load(cls, path), name, path, str(meta.get("sha256", "")))
