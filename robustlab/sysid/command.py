"""``robustlab identify``: identify a plant from the command line and write its model.

robustlab identify robustlab/LabCartPoleTwin-v0 --env-arg preset=real --out twin.toml
robustlab identify --plant 127.0.0.1:5555 --out rig.toml    # a plant served over a socket
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from robustlab.envs.params import PARAM_NAMES, CartPoleParams
from robustlab.envs.registration import ENV_IDS
from robustlab.plant.server import env_arguments
from robustlab.sysid.identify import DEFAULT_FIELDS, identify, write_identified

PLANT_MODEL = "robustlab/LabCartPoleTwinSim-v0"
"""The prior of a plant behind a socket: the IP02's datasheet sim."""


class IdentifyInputError(ValueError):
    """Bad ``robustlab identify`` arguments (the CLI's exit status 2)."""


def add_parser(sub: Any, common: list[argparse.ArgumentParser]) -> None:
    """Add the ``identify`` subcommand to ``sub`` (argparse's subparsers)."""
    p = sub.add_parser(
        "identify",
        help="excite a plant (an env id or a plant server), fit the sim's parameters by least "
        "squares and write the identified model with 95%% intervals",
        parents=common,
    )
    p.add_argument(
        "env",
        nargs="?",
        default="robustlab/LabCartPoleTwinReal-v0",
        help="a gymnasium id (default: robustlab/LabCartPoleTwinReal-v0, the twin's real preset)",
    )
    p.add_argument(
        "--env-arg",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an argument of the env (repeatable), e.g. preset=real or cart_mass=1.3",
    )
    p.add_argument(
        "--plant",
        default=None,
        metavar="HOST:PORT",
        help="identify the plant served there (robustlab.plant) instead of an env id",
    )
    p.add_argument(
        "--model",
        default=None,
        metavar="ENV_ID",
        help="the sim whose registered parameters the fit starts from (default: the env's own; "
        "with --plant, robustlab/LabCartPoleTwinSim-v0, the IP02's datasheet sim)",
    )
    p.add_argument("--episodes", type=int, default=20, help="excitation episodes (default 20)")
    p.add_argument("--seed", type=int, default=0, help="first episode's seed (default 0)")
    p.add_argument(
        "--fields",
        default=",".join(DEFAULT_FIELDS),
        help=f"CartPoleParams fields to fit, comma-separated (default {','.join(DEFAULT_FIELDS)})",
    )
    p.add_argument(
        "--out", default=None, metavar="FILE", help="write the model here (.toml or .json)"
    )


def run(args: argparse.Namespace) -> int:
    """Run ``robustlab identify``; prints the estimates and returns 0."""
    import gymnasium as gym

    fields = tuple(f.strip() for f in args.fields.split(",") if f.strip())
    try:
        kwargs = env_arguments(args.env_arg)
    except ValueError as error:
        raise IdentifyInputError(str(error)) from None
    if args.plant is not None:
        from robustlab.plant.client import RemotePlantEnv

        host, _, port = args.plant.rpartition(":")
        if not host or not port.isdigit():
            raise IdentifyInputError(f"--plant: expected HOST:PORT, got {args.plant!r}")
        env = gym.wrappers.TimeLimit(RemotePlantEnv(host, int(port), **kwargs), 500)
    else:
        try:
            env = gym.make(args.env, **kwargs)
        except (gym.error.Error, TypeError) as error:
            raise IdentifyInputError(f"env {args.env!r}: {error}") from None
    model_id = args.model or (PLANT_MODEL if args.plant is not None else None)
    model = None
    if model_id is not None:
        if model_id not in ENV_IDS:
            raise IdentifyInputError(f"--model: expected one of {', '.join(ENV_IDS)}")
        registered = ENV_IDS[model_id]
        model = CartPoleParams(**{k: v for k, v in registered.items() if k in PARAM_NAMES})
    try:
        result = identify(env, episodes=args.episodes, seed=args.seed, fields=fields, model=model)
    finally:
        env.close()
    print(
        f"identified {result.source['env']} from {result.episodes} episodes, {result.steps} steps"
    )
    print(f"observation (or action) delay: {result.delay_steps} step(s)")
    for name, (low, high) in result.intervals.items():
        prior, value = getattr(result.prior, name), getattr(result.params, name)
        print(f"  {name:18s} {value:12.6g}  95% [{low:.6g}, {high:.6g}]  (prior {prior:.6g})")
    rms = ", ".join(f"{k} {v:.3g}" for k, v in result.residual_rms.items())
    print(f"residual the sim cannot explain (RMS per channel): {rms}")
    if args.out:
        print(f"wrote {write_identified(result, Path(args.out))}")
    return 0
