"""robustlab: how much of a learned controller's simulated performance survives a real machine."""

from robustlab._version import __version__
from robustlab.envs import CartPoleParams, register_envs
from robustlab.pipeline import run_study
from robustlab.study import load_study
from robustlab.sysid import identify

register_envs()

__all__ = [
    "CartPoleParams",
    "__version__",
    "identify",
    "load_study",
    "register_envs",
    "run_study",
]
