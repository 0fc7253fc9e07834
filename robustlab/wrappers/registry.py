"""The registry: perturbation names used in TOML files → their configs, kernels and wrappers.

:data:`KERNELS` lists every perturbation's kernel once; :func:`register` builds its two public
classes (``X`` and ``XVector`` for ``XKernel``) and its :class:`PerturbationEntry`.
``wrap(env, name, **arguments)`` picks the single-env or the batched wrapper from the env's
type; the study runner validates study files with :func:`validate_arguments`. Installed
packages add perturbations through the ``robustlab.perturbations`` entry points
(:mod:`robustlab.plugins`): a name maps to a :class:`Kernel` subclass, registered like the
built-in ones when the name is first looked up.
"""

from __future__ import annotations

import sys
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, get_origin

import gymnasium as gym
from gymnasium.vector import VectorEnv

from robustlab.plugins import PERTURBATION_GROUP, PluginError, PluginRegistry
from robustlab.wrappers import actuator, disturbance, latency, plant, reward, sensor
from robustlab.wrappers.adapter import (
    PerturbationVectorWrapper,
    PerturbationWrapper,
    wrapper_classes,
)
from robustlab.wrappers.config import PerturbationConfig, PerturbationError, parse_config
from robustlab.wrappers.kernel import Kernel

KERNELS: tuple[type[Kernel], ...] = (
    sensor.GaussianObservationNoiseKernel,
    sensor.BiasObservationKernel,
    sensor.QuantizeObservationKernel,
    sensor.DropObservationKernel,
    latency.DelayObservationKernel,
    latency.DelayActionKernel,
    plant.DriftParametersKernel,
    plant.RandomizeParametersKernel,
    actuator.GaussianActionNoiseKernel,
    actuator.SaturateActionKernel,
    disturbance.PushCartKernel,
    reward.ShapedRewardKernel,
)
"""Every perturbation's kernel, in the order of the documentation's table: adding a
perturbation is its config and kernel in a family module, plus one line here."""


@dataclass(frozen=True)
class PerturbationEntry:
    """One registered perturbation."""

    name: str
    """Registry name, as written in TOML files."""
    family: str
    """sensor, latency, plant, actuator, disturbance or reward."""
    summary: str
    """One line saying what it does."""
    config: type[PerturbationConfig]
    """Its arguments' model."""
    kernel: type[Kernel]
    """The batched maths (internal)."""
    wrapper: type[PerturbationWrapper]
    """The single-env ``gymnasium.Wrapper`` (public, in ``robustlab.wrappers``)."""
    vector_wrapper: type[PerturbationVectorWrapper]
    """The batched ``gymnasium.vector.VectorWrapper`` (public, in ``robustlab.wrappers``)."""


def _load_plugin(name: str, obj: object) -> PerturbationEntry:
    """Register a plug-in's kernel class under its entry point's ``name``."""
    if not (isinstance(obj, type) and issubclass(obj, Kernel)):
        raise PluginError(
            f"{PERTURBATION_GROUP}: plug-in {name!r} gives {obj!r}; expected a subclass of "
            "robustlab.wrappers.kernel.Kernel"
        )
    if obj.name != name:
        raise PluginError(
            f"{PERTURBATION_GROUP}: plug-in {name!r} gives {obj.__name__}, whose name is "
            f"{obj.name!r}; the entry point's name and the kernel's name must agree"
        )
    return register(obj)


PERTURBATIONS: PluginRegistry[PerturbationEntry] = PluginRegistry(
    PERTURBATION_GROUP, {}, _load_plugin
)
"""Every perturbation by registry name, in the order of :data:`KERNELS`, then the plug-ins
(imported when first looked up; :meth:`~robustlab.plugins.PluginRegistry.origin` names their
package)."""

WRAPPERS: dict[str, type] = {}
"""Every public wrapper class by class name (``"DelayObservation"``, ``"DelayObservationVector"``):
what ``robustlab.wrappers`` exports."""


def register(kernel_class: type[Kernel]) -> PerturbationEntry:
    """Build the wrapper classes of ``kernel_class`` and add its entry to :data:`PERTURBATIONS`
    and its classes to :data:`WRAPPERS` (a name already taken is a :class:`ValueError`).

    The classes are put into the ``robustlab.wrappers`` namespace, where their ``__module__``
    says they are: ``from robustlab.wrappers import X`` finds them, and so do gymnasium's
    ``env.spec.make()`` and pickle.
    """
    single, vector = wrapper_classes(kernel_class)
    name = kernel_class.name
    if not name:
        raise ValueError(f"{kernel_class.__name__}: a kernel needs a registry name")
    if name in PERTURBATIONS.loaded():
        raise ValueError(f"perturbation {name!r} is registered already")
    for cls in (single, vector):
        if cls.__name__ in WRAPPERS:
            raise ValueError(f"wrapper class {cls.__name__!r} is registered already")
    entry = PerturbationEntry(
        name,
        kernel_class.family,
        kernel_class.summary,
        kernel_class.config_class,
        kernel_class,
        single,
        vector,
    )
    PERTURBATIONS[name] = entry
    package = sys.modules.get("robustlab.wrappers")
    for cls in (single, vector):
        WRAPPERS[cls.__name__] = cls
        if package is not None:  # where __module__ says it is (gymnasium, pickle look there)
            setattr(package, cls.__name__, cls)
    return entry


for _kernel in KERNELS:
    register(_kernel)


def get_entry(name: str) -> PerturbationEntry:
    """The entry of ``name``; an unknown name is an error listing the valid ones."""
    try:
        return PERTURBATIONS[name]
    except (KeyError, TypeError):
        raise PerturbationError(
            f"unknown perturbation {name!r}; known: {', '.join(PERTURBATIONS)}"
        ) from None


def validate_arguments(
    name: str, arguments: Mapping[str, Any] | PerturbationConfig
) -> PerturbationConfig:
    """The validated config of perturbation ``name`` (raises :class:`PerturbationError`)."""
    entry = get_entry(name)
    return parse_config(name, entry.config, arguments)


def wrap(
    env: gym.Env | VectorEnv,
    name: str,
    config: PerturbationConfig | None = None,
    *,
    stream: str | None = None,
    **arguments: Any,
) -> gym.Env | VectorEnv:
    """``env`` with perturbation ``name`` applied (single env or batched vector env).

    Example:
        >>> import gymnasium as gym, robustlab
        >>> from robustlab.wrappers import wrap
        >>> env = wrap(gym.make("robustlab/ContinuousCartPole-v1"), "obs_delay", steps=2)
        >>> obs, info = env.reset(seed=0)
    """
    entry = get_entry(name)
    cfg = parse_config(name, entry.config, config if config is not None else arguments)
    if config is not None and arguments:
        raise PerturbationError(f"{name}: give a config or arguments, not both")
    if isinstance(env, VectorEnv):
        return entry.vector_wrapper(env, cfg, stream=stream)
    if isinstance(env, gym.Env):
        return entry.wrapper(env, cfg, stream=stream)
    raise PerturbationError(
        f"{name}: expected a gymnasium Env or VectorEnv, got {type(env).__name__}"
    )


def apply_perturbations(
    env: gym.Env | VectorEnv,
    perturbations: Iterable[tuple[str, Mapping[str, Any] | PerturbationConfig]],
) -> gym.Env | VectorEnv:
    """Apply ``(name, arguments)`` pairs in order, the first innermost.

    A name used twice gets its own random stream for each use (``"dropout"``, ``"dropout#2"``).
    """
    seen: Counter[str] = Counter()
    for name, arguments in perturbations:
        seen[name] += 1
        stream = None if seen[name] == 1 else f"{name}#{seen[name]}"
        cfg = validate_arguments(name, arguments)
        env = wrap(env, name, cfg, stream=stream)
    return env


def describe_perturbations() -> list[dict[str, Any]]:
    """Every perturbation with its family, summary, public wrapper class, arguments (type,
    default, doc) and ``package``: the plug-in's package, None for robustlab's own."""
    out = []
    for name in PERTURBATIONS:
        origin = PERTURBATIONS.origin(name)
        try:
            entry = PERTURBATIONS[name]
        except PluginError as error:  # one broken package does not hide the others
            failed = {"family": "plug-in", "summary": f"(failed to load: {error})"}
            out.append({"name": name, **failed, "wrapper": "", "arguments": []})
            out[-1]["package"] = None if origin is None else origin.describe()
            continue
        arguments = []
        for field_name, field in entry.config.model_fields.items():
            annotation = field.annotation
            if get_origin(annotation) is dict:
                type_name = "table of parameter name -> table"
            else:
                type_name = str(annotation).replace("typing.", "")
                type_name = getattr(annotation, "__name__", None) or type_name
            default = None if field.is_required() else field.get_default(call_default_factory=True)
            arguments.append(
                {
                    "name": field_name,
                    "type": type_name,
                    "default": default,
                    "required": field.is_required(),
                    "doc": " ".join((field.description or "").split()),
                }
            )
        out.append(
            {
                "name": entry.name,
                "family": entry.family,
                "summary": entry.summary,
                "wrapper": entry.wrapper.__name__,
                "arguments": arguments,
                "package": None if origin is None else origin.describe(),
            }
        )
    return out
