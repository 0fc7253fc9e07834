"""Cart-pole physics, its parameters, and the single and batched environments."""

from robustlab.envs.cartpole import CartPoleEnv
from robustlab.envs.dynamics import STATE_NAMES, accelerations, outside_limits, step_dynamics
from robustlab.envs.params import PARAM_NAMES, CartPoleParams, ParamBatch
from robustlab.envs.registration import ENV_IDS, TWIN_IDS, register_envs
from robustlab.envs.twin import (
    LabCartPoleTwinEnv,
    LabCartPoleTwinVectorEnv,
    TwinExtras,
    TwinParams,
    twin_sim_params,
)
from robustlab.envs.vector import CartPoleVectorEnv

__all__ = [
    "ENV_IDS",
    "PARAM_NAMES",
    "STATE_NAMES",
    "TWIN_IDS",
    "CartPoleEnv",
    "CartPoleParams",
    "CartPoleVectorEnv",
    "LabCartPoleTwinEnv",
    "LabCartPoleTwinVectorEnv",
    "ParamBatch",
    "TwinExtras",
    "TwinParams",
    "accelerations",
    "outside_limits",
    "register_envs",
    "step_dynamics",
    "twin_sim_params",
]
