"""``algo = "policy"``: a policy your own Python function builds, behind robustlab's protocol.

The entry ``package.module:make_policy`` is called with no arguments. What it returns is used as
it is where it has the ``Policy`` protocol (``act(obs, deterministic)``, ``reset``, ``seed``),
or adapted where it is a plain ``act(observations) -> actions`` callable (or has only an ``act``
method). The model cache holds only ``policy.json`` (the entry and its module's SHA-256): every
load imports the module again and refuses it if its source changed since the study was planned.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from robustlab.agents.external.config import PolicyEntryConfig
from robustlab.agents.external.files import ExternalPolicyError, entry_source, sha256_of
from robustlab.agents.protocol import write_policy_file
from robustlab.agents.registry import MakeEnvs, TrainResult, empty_curve

ALGO = "policy"


def _is_protocol(obj: Any) -> bool:
    return all(callable(getattr(obj, n, None)) for n in ("act", "reset", "seed"))


class EntryPolicy:
    """The object an entry returns, behind the policy protocol (``algo = "policy"``).

    A protocol object is called as it is (its ``act``, ``reset`` and ``seed``); a plain callable
    gets ``act(obs)`` only: it decides alone whether to sample, and ``reset``/``seed`` do
    nothing for it. Actions are returned as a numpy array with one row per observation.
    """

    algo = ALGO

    def __init__(self, entry: str, inner: Any, sha256: str):
        self.entry = entry
        self.sha256 = sha256
        self.inner = inner
        if _is_protocol(inner):
            self._act: Callable[..., Any] = inner.act
            self.adapted = False
        elif callable(getattr(inner, "act", None)) or callable(inner):
            plain = inner.act if callable(getattr(inner, "act", None)) else inner
            self._act = lambda obs, deterministic: plain(obs)
            self.adapted = True
        else:
            raise ExternalPolicyError(
                f"{entry} returned {type(inner).__name__}; expected an object with the Policy "
                "protocol (act, reset, seed) or a callable act(observations) -> actions"
            )

    def act(self, obs: npt.NDArray[np.floating], deterministic: bool = True) -> np.ndarray:
        obs = np.asarray(obs)
        actions = np.asarray(self._act(obs, deterministic=deterministic))
        if actions.ndim == 0 or len(actions) != len(obs):
            raise ExternalPolicyError(
                f"{self.entry}: act on {len(obs)} observations returned actions of shape "
                f"{actions.shape}; expected one action per observation, (N, act_dim) or (N,)"
            )
        return actions

    def reset(self, mask: npt.NDArray[np.bool_] | None = None) -> None:
        if not self.adapted:
            self.inner.reset(mask)

    def seed(self, seed: int) -> None:
        if not self.adapted:
            self.inner.seed(seed)

    def save(self, directory: str | Path) -> None:
        """Write ``policy.json`` (the entry and its module's SHA-256); the code stays yours."""
        write_policy_file(directory, ALGO, entry=self.entry, sha256=self.sha256)


def build_entry_policy(entry: str, expected_sha256: str | None = None) -> EntryPolicy:
    """Import ``entry``'s module, call it, and adapt what it returns.

    With ``expected_sha256``, a module whose source no longer has that hash is refused (the
    cache entry was made from other code).
    """
    digest = sha256_of(_source(entry))
    if expected_sha256 and digest != expected_sha256:
        raise ExternalPolicyError(
            f"{entry}: its module changed since the study was planned (SHA-256 "
            f"{expected_sha256[:12]}…, now {digest[:12]}…); rerun the study to evaluate the new "
            "code"
        )
    module_name, _, attribute = entry.partition(":")
    try:
        target: Any = importlib.import_module(module_name)
        for part in attribute.split("."):
            target = getattr(target, part)
    except Exception as error:  # the user's import can fail in any way
        raise ExternalPolicyError(
            f"{entry}: cannot be imported ({type(error).__name__}: {error})"
        ) from None
    if not callable(target):
        raise ExternalPolicyError(f"{entry}: is {type(target).__name__}, not a callable")
    return EntryPolicy(entry, target(), digest)


def _source(entry: str) -> Path:
    from robustlab.config import ConfigError

    try:
        return entry_source(entry)
    except ConfigError as error:
        raise ExternalPolicyError(f"{entry}: {error.problems[0].text}") from None


def train_entry(
    config: PolicyEntryConfig,
    make_envs: MakeEnvs | None,
    seed: int,
    *,
    env_id: str | None = None,
    model_params: Any = None,
) -> TrainResult:
    """Build the policy (nothing is trained) and act once on the study's env, so that a policy
    that does not fit the env fails here, with its entry named; the curve is empty."""
    policy = build_entry_policy(config.entry)
    if make_envs is not None:
        envs = make_envs(1)
        try:
            obs, _ = envs.reset(seed=seed)
            policy.reset(np.ones(1, dtype=bool))
            actions = policy.act(obs)
            space = envs.single_action_space
            expected = tuple(getattr(space, "shape", None) or ())
            if actions.shape[1:] != expected and not (expected == (1,) and actions.ndim == 1):
                raise ExternalPolicyError(
                    f"{config.entry}: act returned actions of shape {actions.shape} for one "
                    f"observation; the env's action space is {space}"
                )
        finally:
            envs.close()
    return TrainResult(policy, empty_curve())


def load_saved(directory: Path, meta: dict[str, Any]) -> EntryPolicy:
    """Rebuild the policy a ``policy.json`` names (the loader of
    :func:`~robustlab.agents.load_policy`)."""
    entry = meta.get("entry")
    if not isinstance(entry, str):
        raise ValueError(f"{directory / 'policy.json'}: names no entry")
    return build_entry_policy(entry, str(meta.get("sha256") or "") or None)
