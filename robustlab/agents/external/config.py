"""The agent tables of ``algo = "sb3"`` and ``algo = "policy"``, checked without importing SB3.

``load_study`` validates the keys, that the files exist and that an SB3 zip outside the study's
folder is marked ``trusted``; the SB3 class and the user's module are resolved when the study is
planned (:mod:`robustlab.agents.external.files`).
"""

from __future__ import annotations

import re

from pydantic import Field, field_validator

from robustlab.config import StrictConfig

_DOTTED = r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*"
ENTRY_PATTERN = re.compile(rf"^{_DOTTED}:{_DOTTED}$")
"""``package.module:attribute`` (the attribute may be dotted: ``module:Class.make``)."""


class Sb3FileConfig(StrictConfig):
    """An SB3 model saved by ``model.save("model.zip")``, swept as it is (``algo = "sb3"``)."""

    path: str = Field(min_length=1)
    """The model's ``.zip``: relative to the study file's folder, or absolute. SB3 zips hold
    pickles, which run code when loaded: load only files you trust."""
    class_: str = Field(alias="class", pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")
    """The class that saved it: any Stable-Baselines3 class (``PPO``, ``SAC``, ``TD3``, ``A2C``,
    ``DQN``, ``DDPG``) or sb3-contrib's (``TQC``, ``RecurrentPPO``, …); looked up when the
    study is planned, in ``stable_baselines3`` then ``sb3_contrib``."""
    trusted: bool = False
    """Allow a ``path`` outside the study file's folder: say so only for a file you trust, since
    loading it runs the pickles inside."""


class PolicyEntryConfig(StrictConfig):
    """A policy built by a Python function of yours (``algo = "policy"``)."""

    entry: str
    """``package.module:make_policy``, importable (on ``sys.path``: installed, or its folder in
    ``PYTHONPATH``). Called with no arguments, it returns an object with robustlab's ``Policy``
    protocol, or a plain ``act(observations) -> actions`` callable (batches: ``(N, obs_dim)``
    in, ``(N, act_dim)`` or ``(N,)`` out), which robustlab adapts. The module's source file is
    hashed into the cache key, so an edit is a new policy."""

    @field_validator("entry")
    @classmethod
    def _entry_form(cls, value: str) -> str:
        if not ENTRY_PATTERN.match(value):
            raise ValueError(
                f"expected 'package.module:function' (dotted names, one ':'), got {value!r}"
            )
        return value
