"""The declarative part of the plant perturbations: drift schedules and randomisation ranges.

Each is a frozen model keyed by its ``schedule`` or ``distribution`` name, as written in TOML.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from robustlab.envs.external import could_be_parameter
from robustlab.envs.params import PARAM_NAMES
from robustlab.wrappers.config import UNION_TAGS, PerturbationConfig
from robustlab.wrappers.horizon import HorizonIssue


def _check_names(parameters: dict, what: str) -> dict:
    # Names of other envs' plants (Pendulum-v1's g, MuJoCo's <body>_mass) are checked by the
    # env they are applied to (robustlab.envs.external).
    unknown = sorted(n for n in set(parameters) - set(PARAM_NAMES) if not could_be_parameter(n))
    if unknown:
        raise ValueError(
            f"unknown cart-pole parameter(s) {unknown} in {what}; known: {', '.join(PARAM_NAMES)}"
        )
    return parameters


class ScheduleBase(PerturbationConfig):
    """What every drift schedule has."""

    relative: bool = True
    """Values are factors of the parameter's value at the episode's start (True), or absolute
    values in the parameter's own SI unit (False)."""


class ConstantSchedule(ScheduleBase):
    """The parameter holds ``value`` for the whole episode."""

    schedule: Literal["constant"]
    value: float = 1.0
    """The value (factor or SI value)."""


class StepSchedule(ScheduleBase):
    """The parameter jumps from ``start`` to ``end`` at ``time``."""

    schedule: Literal["step"]
    start: float = 1.0
    """Value before the jump."""
    end: float
    """Value from ``time`` on."""
    time: float = Field(ge=0.0)
    """When the jump happens, s after the reset."""


class RampSchedule(ScheduleBase):
    """The parameter moves linearly from ``start`` to ``end`` over ``duration``, then stays."""

    schedule: Literal["ramp"]
    start: float = 1.0
    """Value until ``time``."""
    end: float
    """Value from ``time + duration`` on."""
    time: float = Field(0.0, ge=0.0)
    """When the ramp begins, s after the reset."""
    duration: float = Field(gt=0.0)
    """How long the ramp lasts, s."""


class SineSchedule(ScheduleBase):
    """The parameter oscillates: ``mean + amplitude · sin(2π t / period + phase)``."""

    schedule: Literal["sine"]
    mean: float = 1.0
    """Centre value."""
    amplitude: float
    """Half the peak-to-peak swing (same units as ``mean``)."""
    period: float = Field(gt=0.0)
    """Period, s."""
    phase: float = 0.0
    """Phase at t = 0, rad."""


class RandomWalkSchedule(ScheduleBase):
    """A random walk from ``start`` with per-step increments of std ``std``, kept in [low, high]."""

    schedule: Literal["random_walk"]
    start: float = 1.0
    """Value at the reset."""
    std: float = Field(ge=0.0)
    """Standard deviation of each step's increment (same units as ``start``)."""
    low: float
    """Lower bound of the walk."""
    high: float
    """Upper bound of the walk."""

    @model_validator(mode="after")
    def _bounds(self) -> RandomWalkSchedule:
        if not self.low <= self.start <= self.high:
            raise ValueError(
                f"random_walk needs low <= start <= high, got {self.low}, {self.start}, {self.high}"
            )
        return self


Schedule = Annotated[
    ConstantSchedule | StepSchedule | RampSchedule | SineSchedule | RandomWalkSchedule,
    Field(discriminator="schedule"),
]
UNION_TAGS.update({"constant", "step", "ramp", "sine", "random_walk"})


class DriftConfig(PerturbationConfig):
    """Arguments of ``drift``."""

    parameters: dict[str, Schedule] = {}
    """Per cart-pole parameter a schedule table: ``schedule`` = "constant" (value), "step"
    (start, end, time s), "ramp" (start, end, time s, duration s), "sine" (mean, amplitude,
    period s, phase rad) or "random_walk" (start, std per step, low, high); ``relative`` (default
    true) makes values factors of the episode's starting value."""

    @field_validator("parameters", mode="after")
    @classmethod
    def _names(cls, v: dict) -> dict:
        return _check_names(v, "parameters")

    def is_identity(self) -> bool:
        return all(
            isinstance(s, ConstantSchedule) and s.relative and s.value == 1.0
            for s in self.parameters.values()
        )

    def horizon_issues(self, episode_steps: int, time_step: float | None) -> list[HorizonIssue]:
        """A step or ramp that starts after the episode's last step (at ``(episode_steps − 1) ·
        time_step`` s) never changes the plant: legitimate (a sweep of onset times may pass the
        end), so a warning, not an error."""
        if time_step is None:
            return []
        last = (episode_steps - 1) * time_step
        issues = []
        for name, s in self.parameters.items():
            if isinstance(s, StepSchedule):
                never = s.time - 1e-9 > last  # the step applies from t >= time (1e-9 s slack)
            elif isinstance(s, RampSchedule):
                never = s.time >= last  # at t = time the ramp still gives its start value
            else:
                continue
            if never:
                issues.append(
                    HorizonIssue(
                        f"parameters.{name}.time",
                        f"{s.time:g} s is after the episode's last step at {last:g} s "
                        f"({episode_steps} steps of {time_step:g} s): this {s.schedule} never "
                        "changes the plant",
                        error=False,
                    )
                )
        return issues


class DistributionBase(PerturbationConfig):
    """What every randomisation range has."""

    relative: bool = True
    """Values are factors of the nominal value (True) or absolute SI values (False)."""
    coupled: tuple[str, ...] = ()
    """Other parameters scaled by the same drawn factor (relative only), e.g. the pole's mass
    with its length."""


class UniformRange(DistributionBase):
    """Uniform in [low, high]."""

    distribution: Literal["uniform"]
    low: float
    """Lower end."""
    high: float
    """Upper end."""

    @model_validator(mode="after")
    def _order(self) -> UniformRange:
        if self.high < self.low:
            raise ValueError(f"uniform needs low <= high, got low={self.low}, high={self.high}")
        return self


class LogUniformRange(UniformRange):
    """Log-uniform in [low, high] (both > 0): every decade equally likely."""

    distribution: Literal["log_uniform"]  # type: ignore[assignment]
    low: float = Field(gt=0.0)
    """Lower end (> 0)."""
    high: float = Field(gt=0.0)
    """Upper end (> 0)."""


class NormalRange(DistributionBase):
    """Normal with ``mean`` and ``std``."""

    distribution: Literal["normal"]
    mean: float = 1.0
    """Mean."""
    std: float = Field(ge=0.0)
    """Standard deviation."""


Distribution = Annotated[
    UniformRange | LogUniformRange | NormalRange, Field(discriminator="distribution")
]
UNION_TAGS.update({"uniform", "log_uniform", "normal"})


class RandomizeConfig(PerturbationConfig):
    """Arguments of ``randomize``."""

    parameters: dict[str, Distribution] = {}
    """Per cart-pole parameter a table: ``distribution`` = "uniform" (low, high),
    "log_uniform" (low, high > 0) or "normal" (mean, std); ``relative`` (default true) makes
    values factors of the nominal; ``coupled`` lists parameters scaled by the same factor."""

    @field_validator("parameters", mode="after")
    @classmethod
    def _names(cls, v: dict) -> dict:
        _check_names(v, "parameters")
        for name, d in v.items():
            _check_names({c: None for c in d.coupled}, f"parameters.{name}.coupled")
            if d.coupled and not d.relative:
                raise ValueError(f"parameters.{name}: coupled needs relative = true")
        return v

    def is_identity(self) -> bool:
        return all(
            isinstance(d, UniformRange | LogUniformRange) and d.relative and d.low == d.high == 1.0
            for d in self.parameters.values()
        )
