"""Study files (``studies/*.toml``) validated into typed, frozen models.

``load_study(path)`` reads a TOML file and returns a :class:`StudySpec` or raises one
:class:`StudyError` naming the file, the field and what was expected (with the valid names where
there is a list). Algorithm-specific agent fields are checked against the algorithm's own config.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic
from pydantic import AfterValidator, Field

from robustlab.config import ConfigError, Problem, StrictConfig, format_errors
from robustlab.paths import check_name
from robustlab.study.errors import StudyError


def _name_or_empty(name: str) -> str:
    return name if name == "" else check_name(name)


Name = Annotated[str, AfterValidator(check_name)]
"""A name that becomes part of a path: one safe path component (see ``robustlab.paths``)."""
NameOrEmpty = Annotated[str, AfterValidator(_name_or_empty)]
"""A :data:`Name`, or the empty string for "derive it"."""


class SuccessSpec(StrictConfig):
    """What a successful episode is (``[env] success``); every condition given must hold."""

    return_at_least: float | None = None
    """The episode's return is >= this, in the env's return units (-200 on ``Pendulum-v1``,
    where a swing-up that holds the pole up scores about -150)."""
    reached_truncation: bool = False
    """The episode reached the time limit without terminating (a survival task)."""

    @pydantic.model_validator(mode="after")
    def _some_condition(self) -> SuccessSpec:
        if self.return_at_least is None and not self.reached_truncation:
            raise ValueError("give return_at_least, or reached_truncation = true")
        if self.return_at_least is not None and not math.isfinite(self.return_at_least):
            raise ValueError(
                f"return_at_least: expected a finite number, got {self.return_at_least}"
            )
        return self


class EnvSpec(StrictConfig):
    """The environment every agent trains and is evaluated on."""

    id: str = "robustlab/ContinuousCartPole-v1"
    """A gymnasium id; robustlab's cart-poles or any id with Box spaces for learned agents."""
    params: dict[str, float] = Field(default_factory=dict)
    """Plant parameter overrides (``CartPoleParams`` fields) for the cart-pole ids."""
    params_from: Literal["identify"] | None = None
    """``"identify"``: the fields the study's ``[identify]`` fits take the identified values
    (``runs/<study>/identified.toml``), so an agent is designed on, or trained on, the
    identified model; identification runs before training, and the values are part of the
    model's cache key. ``params`` may set the other fields."""
    max_episode_steps: int | None = Field(default=None, ge=1)
    """Episode length limit; None keeps the id's own (500 for the cart-poles)."""
    success: SuccessSpec | None = None
    """What a successful episode is (``success = { return_at_least = -200 }``); None: reaching
    the time limit without terminating on robustlab's cart-poles (survival tasks), and no
    success defined (missing in the results, not shown in reports) on any other id."""

    @pydantic.model_serializer(mode="wrap")
    def _drop_unset_success(self, handler: Any) -> dict[str, Any]:
        # A study that declares no success hashes as before the key existed (its run folders
        # and cached cells stay valid).
        data = handler(self)
        if data.get("success", 0) is None:
            data.pop("success")
        if data.get("params_from", 0) is None:
            data.pop("params_from")  # nor one that takes no identified parameters
        return data


class PerturbationSpec(StrictConfig):
    """One perturbation by registry name (or profile, with ``profile``) and its arguments."""

    name: str | None = None
    """A registry name from ``robustlab list perturbations``."""
    profile: Name | None = None
    """Or a profile in ``perturbations/``, by name (``easy`` for ``perturbations/easy.toml``)."""
    arguments: dict[str, Any] = Field(default_factory=dict)
    """The perturbation's arguments (with ``name``)."""


class ReferenceSpec(StrictConfig):
    """A published result to compare with (the lab report's table, for instance)."""

    return_mean: float
    """The published mean return, in the env's return units."""
    return_std: float | None = None
    """Its standard deviation over episodes, if published."""
    episodes: int | None = None
    """Episodes the published mean is over, if stated."""
    source: str = ""
    """Where the number comes from (report, table, page)."""
    setting: Name | None = None
    """A name this reference shares with the others of one setting (one reading of a published
    protocol, say): the report gives each setting one joint verdict (``reproduction_settings``)."""


class TuningSpec(StrictConfig):
    """How much tuning an agent's settings cost: what a reader needs to judge equal effort."""

    settings_tried: int = Field(ge=1)
    """Settings measured on this task before these were kept, these included (1: not tuned)."""
    record: str = ""
    """Where the settings tried and their measurements are written down (a file, a section)."""


class AgentSpec(StrictConfig):
    """One agent: its algorithm, that algorithm's settings, and what it trains under."""

    name: Name
    """The agent's name in results and reports; one safe path component."""
    algo: str
    """The algorithm (``robustlab list agents``); its own keys sit beside the common ones."""
    train_perturbations: tuple[PerturbationSpec, ...] = ()
    """Perturbations applied while training (domain randomisation, noise injection)."""
    reward: dict[str, Any] | None = None
    """Arguments of the ``reward`` shaping wrapper, used while training."""
    reference: ReferenceSpec | None = None
    """A published result this agent is compared with in the report."""
    env: EnvSpec | None = None
    """This agent's own environment (default: the study's), e.g. the discrete cart-pole."""
    seeds: tuple[int, ...] | None = None
    """This agent's own training seeds (default: the study's), e.g. fewer for a costly one."""
    tuning: TuningSpec | None = None
    """The tuning effort behind this agent's settings; the report judges equal effort from it."""
    settings: dict[str, Any] = Field(default_factory=dict)
    """The algorithm's own fields (everything else in the ``[[agents]]`` table)."""


class EvalSpec(StrictConfig):
    """How every trained policy is tested."""

    episodes: int = Field(default=100, ge=1)
    """Episodes per condition and level, evaluated ``max_batch`` at a time."""
    max_batch: int = Field(default=16384, ge=1, le=1_000_000)
    """Most env slots in one batched rollout: a cell's episodes run in batches of at most this
    many (a sweep's levels side by side where they fit), with the same rows whatever its value
    (with the mean/greedy action). It bounds a worker's memory: ~0.5 GB of loaded libraries
    plus, per slot, 1–8 KiB by policy (LQR 1, LQG 2, PPO and SAC 4, REINFORCE 8), 256 B per
    perturbation layer and ``(min(delay, episode) + 1) · width · 4`` bytes per delay line
    (``robustlab run --dry-run`` prints the estimate). The default keeps a worker under 0.9 GB
    even with REINFORCE under 500-step observation and action delays, so two workers take
    under 2 GB of a 2-core, 24 GB machine."""
    seed: int = Field(default=10_000, ge=0)
    """Episode i of every cell is reset with seed ``seed + i`` (common random numbers)."""
    deterministic: bool = True
    """Act with the mean/greedy action (the lab's protocol) rather than sampling."""
    nominal: bool = True
    """Also evaluate on the unperturbed plant (condition "nominal")."""
    plants: dict[Name, EnvSpec] = Field(default_factory=dict)
    """Other plants every policy is also evaluated on, by name: each is a condition of that
    name (level 0, no perturbation) run on its own env, e.g. the hardware twin
    ``{twin_real = {id = "robustlab/LabCartPoleTwinReal-v0"}}`` beside a sim that agents
    train on (:mod:`robustlab.study.plants`)."""


class CrossedFactor(StrictConfig):
    """One factor of a crossed sweep (an entry of a sweep's ``space``)."""

    perturbation: str
    """A registry name from ``robustlab list perturbations``."""
    factor: str
    """The swept argument; a dotted path for nested ones (``parameters.pole_mass.end``)."""
    levels: tuple[float, ...] = Field(min_length=1)
    """The factor's levels, in its units (steps, s, SI units or relative factors), each >= 0."""
    arguments: dict[str, Any] = Field(default_factory=dict)
    """Fixed arguments of the perturbation, besides the factor; entries of one perturbation
    act as one layer, their arguments merged."""


class SweepSpec(StrictConfig):
    """A perturbation swept over levels of one factor, or two factors crossed (a heatmap), or
    several perturbations' factors crossed (``space``)."""

    name: Name | None = None
    """The condition's name in results; default ``<perturbation>`` (or the profile's name)."""
    perturbation: NameOrEmpty = ""
    """A registry name or the name of a profile in ``perturbations/``."""
    arguments: dict[str, Any] = Field(default_factory=dict)
    """Fixed arguments of the perturbation, besides the swept factor(s)."""
    factor: str = ""
    """The swept argument; a dotted path for nested ones (``parameters.pole_half_length.end``);
    for a profile, ``<perturbation name>.<argument>``."""
    levels: tuple[float, ...] = ()
    """The factor's levels, in its units (steps, s, SI units or relative factors), each >= 0."""
    factor_2: str | None = None
    """A second swept argument, crossed with ``factor`` (a heatmap)."""
    levels_2: tuple[float, ...] | None = None
    """The second factor's levels, with ``factor_2``."""
    profiles: tuple[Name, ...] = ()
    """Instead of a factor: profiles compared as levels 1, 2, ... (level 0 is nominal)."""
    space: tuple[CrossedFactor, ...] = ()
    """Instead of ``perturbation``/``factor``: two or more factors, of one or several
    perturbations, crossed (every combination of their levels is a condition); default name
    ``<perturbation>_x_<perturbation>...``."""


class CompetenceSpec(StrictConfig):
    """What solving the nominal task means (DESIGN decision 8): a seed whose nominal
    evaluation falls below the gate is shown apart and never ranked."""

    enabled: bool = True
    """Apply the gate (then nominal evaluation is always on)."""
    metric: Literal["success", "return"] = "success"
    """``"success"``: the share of nominal evaluation episodes that reach the time limit;
    ``"return"``: their mean return, in the env's return units."""
    threshold: float | None = None
    """A seed is competent when its metric is >= this: a rate in [0, 1] for ``success``
    (default 0.9), required for ``return`` (e.g. -200 on Pendulum)."""


_SUCCESS_GATE = 0.9
"""The default competence threshold on the nominal success rate."""


class SearchFactor(StrictConfig):
    """One factor of a crossed search (an entry of a search's ``space``): the searched one
    with ``range``, or one held at each of its ``levels`` in turn."""

    perturbation: str
    """A registry name from ``robustlab list perturbations``."""
    factor: str
    """The argument; a dotted path for nested ones (``parameters.pole_mass.end``)."""
    range: tuple[float, float] | None = None
    """The searched factor's ``[low, high]`` (exactly one entry has a range)."""
    levels: tuple[float, ...] = ()
    """A crossed factor's levels: the search runs once per combination of them."""
    arguments: dict[str, Any] = Field(default_factory=dict)
    """Fixed arguments of the perturbation, besides the factor."""


class SearchSpec(StrictConfig):
    """A breaking-point search over one factor of one perturbation (``[[searches]]``), or of
    one factor with other perturbations' factors held at each combination of their levels
    (``space``)."""

    name: Name | None = None
    """The search's name, its probes' ``condition`` in results; default: the perturbation's
    name. Unique across sweeps and searches."""
    perturbation: str = ""
    """A registry name from ``robustlab list perturbations`` (required without ``space``)."""
    factor: str = ""
    """The searched argument; a dotted path for nested ones (``parameters.pole_mass.end``)."""
    range: tuple[float, float] | None = None
    """``[low, high]`` in the factor's units; it holds the factor's nominal value (0 for noise,
    delay and pushes, 1 for relative plant factors) and may straddle it: then both sides of
    nominal are searched."""
    space: tuple[SearchFactor, ...] = ()
    """Instead of ``perturbation``/``factor``/``range``: the searched factor (the entry with a
    ``range``) and crossed factors (entries with ``levels``); one bracket per policy, side
    and combination of the crossed levels (``searches.parquet``'s ``fixed``)."""
    arguments: dict[str, Any] = Field(default_factory=dict)
    """Fixed arguments of the perturbation, besides the searched factor."""
    metric: Literal["success", "return"] = "success"
    """``"success"`` (success rate) or ``"return"`` (mean return) over the eval episodes."""
    threshold: float
    """A level holds when its metric is >= this (a rate in [0, 1] for ``success``, return
    units for ``return``)."""
    resolution: float | None = Field(default=None, gt=0)
    """Stop once ``|breaks - holds| <= resolution``, in the factor's units: whole steps for an
    integer factor (default 1, exact), else default ``(high - low) / 100``."""
    points_per_round: int = Field(default=1, ge=1, le=64)
    """Levels probed per open bracket and round, side by side (1: bisection)."""
    split: Literal["even", "interpolate"] = "even"
    """Where a round's levels go in an open bracket: ``"even"`` parts, or ``"interpolate"``:
    around the threshold's crossing interpolated from the metric at the bracket's ends
    (``robustlab.search.search_breaking_points``)."""


class WorstCaseFactor(StrictConfig):
    """One factor of a worst case's box (an entry of ``space``)."""

    perturbation: str
    """A registry name from ``robustlab list perturbations``."""
    factor: str
    """The argument varied; a dotted path for nested ones (``parameters.pole_mass.end``)."""
    range: tuple[float, float]
    """``[low, high]`` in the factor's units, holding its nominal value (0 for noise, delay
    and pushes, 1 for relative plant factors)."""
    arguments: dict[str, Any] = Field(default_factory=dict)
    """Fixed arguments of the perturbation, besides the factor."""


class WorstCaseSpec(StrictConfig):
    """A worst-case and distance-to-failure search over a box of factors (``[[worst_case]]``)."""

    name: Name
    """The search's name, its candidates' ``condition`` in results; unique across sweeps,
    searches and worst cases."""
    space: tuple[WorstCaseFactor, ...] = Field(min_length=1)
    """The factors searched together; entries of one perturbation act as one layer."""
    budget: int = Field(default=200, ge=20)
    """Conditions evaluated per agent and design seed by the method, and as many again by the
    random search that always runs beside it."""
    method: Literal["cma", "tpe", "random"] = "cma"
    """``"cma"`` (CMA-ES, the ``cma`` package), ``"tpe"`` (optuna's TPE) or ``"random"``."""
    metric: Literal["success", "return"] = "success"
    """``"success"`` (success rate) or ``"return"`` (mean return) over the eval episodes."""
    threshold: float
    """A condition breaks the agent when its metric is below this."""
    batch: int = Field(default=10, ge=2, le=256)
    """Candidates evaluated side by side per round (CMA-ES's population, TPE's ask batch)."""


class IdentifySpec(StrictConfig):
    """System identification of a plant before training (``[identify]``,
    :func:`robustlab.identify`): its result is written to the run folder as
    ``identified.toml`` and shown in the report beside the values the agents use."""

    env: EnvSpec
    """The plant identified (e.g. ``{id = "robustlab/LabCartPoleTwinReal-v0"}``)."""
    model: str | None = None
    """The robustlab sim id whose registered parameters are the prior; default the study's
    ``[env]`` id."""
    episodes: int = Field(default=20, ge=1)
    """Excitation episodes (LQR on the prior plus a PRBS)."""
    seed: int = Field(default=0, ge=0)
    """Episode i is reset with ``seed + i``."""
    fields: tuple[str, ...] = ("cart_mass", "pole_half_length", "cart_friction")
    """``CartPoleParams`` fields fitted (the rest stay at the prior's values)."""

    @pydantic.field_validator("fields")
    @classmethod
    def _known_fields(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        from robustlab.envs.params import PARAM_NAMES

        unknown = sorted(set(value) - set(PARAM_NAMES))
        if unknown or not value:
            raise ValueError(
                f"expected CartPoleParams fields ({', '.join(PARAM_NAMES)}), got {list(value)}"
            )
        return value


class StudySpec(StrictConfig):
    """A whole study: agents × seeds, trained once, evaluated across perturbation grids."""

    name: Name
    """The study's name: its run folder ``runs/<name>/`` and report ``reports/<name>/``."""
    description: str = ""
    """One paragraph shown at the top of the report."""
    seeds: tuple[int, ...] = Field(min_length=1)
    """Training seeds: every learned agent is trained once per seed."""
    env: EnvSpec = EnvSpec()
    """The environment of every agent (``[env]``)."""
    agents: tuple[AgentSpec, ...] = Field(min_length=1)
    """The agents compared (``[[agents]]``)."""
    eval: EvalSpec = EvalSpec()
    """How every trained policy is tested (``[eval]``)."""
    sweeps: tuple[SweepSpec, ...] = ()
    """Perturbations swept over levels (``[[sweeps]]``)."""
    searches: tuple[SearchSpec, ...] = ()
    """Breaking-point searches (``[[searches]]``)."""
    worst_case: tuple[WorstCaseSpec, ...] = ()
    """Worst-case and distance-to-failure searches over boxes of factors (``[[worst_case]]``)."""
    competence: CompetenceSpec = CompetenceSpec()
    """The competence gate (``[competence]``)."""
    identify: IdentifySpec | None = None
    """Identify a plant before training (``[identify]``); none by default."""

    def env_of(self, agent: AgentSpec) -> EnvSpec:
        """The environment ``agent`` trains and is evaluated on."""
        return agent.env if agent.env is not None else self.env

    def seeds_of(self, agent: AgentSpec) -> tuple[int, ...]:
        """The training seeds of ``agent``."""
        return agent.seeds if agent.seeds is not None else self.seeds

    def agent(self, name: str) -> AgentSpec:
        """The agent called ``name``."""
        return next(a for a in self.agents if a.name == name)

    def resolved(self) -> dict[str, Any]:
        """The spec as plain JSON-able data, every default filled in."""
        return self.model_dump(mode="json")


AGENT_COMMON = {
    "name",
    "algo",
    "train_perturbations",
    "reward",
    "reference",
    "env",
    "seeds",
    "tuning",
}
"""The keys of an ``[[agents]]`` table that every algorithm shares; the others are its own."""


def load_study(path: str | Path) -> StudySpec:
    """Read and validate a study file; raises :class:`StudyError` on any problem."""
    path = Path(path)
    source = str(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise StudyError(source, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as error:
        raise StudyError(source, "", f"cannot be read ({error})") from None
    except tomllib.TOMLDecodeError as error:
        raise StudyError(source, "", f"is not valid TOML ({error})") from None
    return parse_study(data, source)


def parse_study(data: dict[str, Any], source: str = "<study>") -> StudySpec:
    """Validate study data (as read from TOML) into a :class:`StudySpec`."""
    data = dict(data)
    agents = data.get("agents", [])
    if isinstance(agents, list):
        data["agents"] = [_split_agent(a) if isinstance(a, dict) else a for a in agents]
    try:
        spec = StudySpec.model_validate(data)
    except pydantic.ValidationError as error:
        raise _study_error(source, format_errors(error, skip={"settings"})) from None
    spec = _check_agents(spec, source)
    _check_sweeps(spec, source)
    _check_env(spec, source)
    from robustlab.study.plants import check_identified

    check_identified(spec, source)  # params_from = "identify" needs [identify]
    from robustlab.study.environments import check_applicable

    check_applicable(spec, source)  # perturbations an external env cannot take
    _check_horizons(spec, source)
    competence = _check_competence(spec, source)
    named = tuple(s.model_copy(update={"name": condition_name(s)}) for s in spec.sweeps)
    spec = spec.model_copy(update={"sweeps": named, "competence": competence})
    from robustlab.study.searches import check_searches

    spec = spec.model_copy(update={"searches": check_searches(spec, source)})
    from robustlab.study.worst_cases import check_worst_cases

    return spec.model_copy(update={"worst_case": check_worst_cases(spec, source)})


def _split_agent(table: dict[str, Any]) -> dict[str, Any]:
    common = {k: v for k, v in table.items() if k in AGENT_COMMON}
    common["settings"] = {k: v for k, v in table.items() if k not in AGENT_COMMON}
    return common


def _study_error(source: str, problems: list[Problem]) -> StudyError:
    # One message per study, the first problem's (the command line prints one line).
    first = problems[0]
    return StudyError(source, first.loc, first.text)


def _check_agents(spec: StudySpec, source: str) -> StudySpec:
    """The agents checked; returns the spec with their files' paths made absolute."""
    from robustlab.agents import ALGORITHMS

    agents = list(spec.agents)
    seen: set[str] = set()
    for i, agent in enumerate(spec.agents):
        where = f"agents[{i}]"
        if agent.name in seen:
            raise StudyError(source, f"{where}.name", f"duplicate agent name {agent.name!r}")
        seen.add(agent.name)
        if agent.algo not in ALGORITHMS:
            raise StudyError(
                source,
                f"{where}.algo",
                f"unknown algorithm {agent.algo!r}; known: {', '.join(sorted(ALGORITHMS))}",
            )
        try:
            config = algorithm_config(agent, at=where)
        except StudyError as error:
            raise StudyError(source, error.field, error.expected) from None
        _warn_budget(config, source, where)
        agents[i] = _check_external(agent, config, source, where)
        for j, perturbation in enumerate(agent.train_perturbations):
            _check_perturbation(perturbation, source, f"{where}.train_perturbations[{j}]")
        if agent.reward is not None:
            _validate_perturbation("reward", agent.reward, source, f"{where}.reward")
    return spec.model_copy(update={"agents": tuple(agents)})


def _check_external(agent: AgentSpec, config: Any, source: str, where: str) -> AgentSpec:
    """An external policy (``sb3``, ``policy``) is not trained here, and its files exist;
    returns the agent with their paths made absolute (against the study file's folder)."""
    from robustlab.agents import ALGORITHMS

    algorithm = ALGORITHMS[agent.algo]
    if algorithm.external:
        for key in ("train_perturbations", "reward"):
            if getattr(agent, key):
                raise StudyError(
                    source,
                    f"{where}.{key}",
                    f"{agent.algo} agents are loaded, not trained here, so they take no {key}",
                )
    folder = Path(source).parent if Path(source).is_file() else Path.cwd()
    try:
        updates = algorithm.check_files(config, folder)
    except ConfigError as error:
        raise _study_error(source, list(error.within(where).problems)) from None
    if not updates:
        return agent
    return agent.model_copy(update={"settings": {**agent.settings, **updates}})


class BudgetWarning(UserWarning):
    """An agent's budget is not what trains: its algorithm rounds ``timesteps`` up."""


def _warn_budget(config: Any, source: str, where: str) -> None:
    # Budgets are exact or warned about: an algorithm that trains in whole rounds (PPO's
    # rollouts) says, through its config, how many steps will train.
    trained = getattr(config, "trained_timesteps", None)
    if trained is None:
        return
    steps, reason = trained()
    if reason:
        import warnings

        up_to = "at most " if getattr(config, "stop_at", None) is not None else ""
        text = f"timesteps = {config.timesteps} trains {up_to}{steps} steps: {reason}"
        warnings.warn(f"{source}: {where}: {text}", BudgetWarning, stacklevel=4)


def algorithm_config(agent: AgentSpec, at: str = "") -> Any:
    """The agent's settings validated by its algorithm's config class.

    Raises :class:`StudyError` (without a source) whose field starts with ``at``
    (``agents[1]``); an error of the table as a whole names ``at`` itself.
    """
    from robustlab.agents import ALGORITHMS

    try:
        return ALGORITHMS[agent.algo].make_config(agent.settings)
    except ConfigError as error:
        raise _study_error("", list(error.within(at).problems)) from None
    except pydantic.ValidationError as error:
        raise _study_error("", format_errors(error, at=at)) from None
    except (TypeError, ValueError) as error:
        raise StudyError("", at, str(error)) from None


def _check_perturbation(p: PerturbationSpec, source: str, where: str) -> None:
    if (p.name is None) == (p.profile is None):
        raise StudyError(source, where, "give exactly one of name or profile")
    if p.profile is not None:
        _load_profile(p.profile, source, f"{where}.profile")
    else:
        _validate_perturbation(p.name, p.arguments, source, where)


def _validate_perturbation(name: str, arguments: dict[str, Any], source: str, where: str) -> Any:
    from robustlab.wrappers import PERTURBATIONS, validate_arguments

    if name not in PERTURBATIONS:
        raise StudyError(
            source,
            where,
            f"unknown perturbation {name!r}; known: {', '.join(sorted(PERTURBATIONS))}"
            + _profile_hint(),
        )
    try:
        return validate_arguments(name, arguments)
    except ValueError as error:
        raise StudyError(source, where, str(error)) from None


def _profile_hint() -> str:
    from robustlab.wrappers import list_profiles

    names = [getattr(p, "name", str(p)) for p in list_profiles()]
    return f"; or a profile: {', '.join(sorted(names))}" if names else ""


def _load_profile(name: str, source: str, where: str) -> Any:
    from robustlab.wrappers import load_profile

    try:
        return load_profile(name)
    except (FileNotFoundError, ValueError) as error:
        raise StudyError(source, where, str(error)) from None


def _check_sweeps(spec: StudySpec, source: str) -> None:
    from robustlab.study.levels import sweep_perturbations

    names: set[str] = set()
    for i, sweep in enumerate(spec.sweeps):
        where = f"sweeps[{i}]"
        if sweep.space:
            from robustlab.study.levels import check_crossed_sweep

            check_crossed_sweep(sweep, source, where)
        elif sweep.profiles:
            if sweep.factor or sweep.levels:
                raise StudyError(source, where, "give either profiles or factor with levels")
            for j, profile in enumerate(sweep.profiles):
                _load_profile(profile, source, f"{where}.profiles[{j}]")
        else:
            if not sweep.perturbation:
                raise StudyError(source, f"{where}.perturbation", "required but missing")
            if not sweep.factor:
                raise StudyError(source, f"{where}.factor", "required but missing")
            if not sweep.levels:
                raise StudyError(source, f"{where}.levels", "expected at least one level")
            for factor, levels, key in (
                (sweep.factor, sweep.levels, "levels"),
                (sweep.factor_2, sweep.levels_2, "levels_2"),
            ):
                if factor is None:
                    continue
                if not levels:
                    raise StudyError(source, f"{where}.{key}", "expected at least one level")
                for k, level in enumerate(levels):
                    if not math.isfinite(level) or level < 0:
                        raise StudyError(
                            source, f"{where}.{key}[{k}]", f"expected a level >= 0, got {level}"
                        )
            if (sweep.factor_2 is None) != (sweep.levels_2 is None):
                raise StudyError(source, where, "factor_2 and levels_2 go together")
            _check_factors(sweep, source, where)
            try:
                for perturbations in sweep_perturbations(sweep):
                    for name, arguments in perturbations:
                        # located by the except below, once (not sweeps[0].sweeps[0])
                        _validate_perturbation(name, arguments, source, "")
            except StudyError as error:
                field = f"{where}.{error.field}" if error.field else where
                raise StudyError(source, field, error.expected) from None
        name = condition_name(sweep)
        if name in names:
            raise StudyError(source, f"{where}.name", f"duplicate sweep name {name!r}")
        names.add(name)


def _check_factors(sweep: SweepSpec, source: str, where: str) -> None:
    """A swept factor must name an argument of its perturbation: the error is located at the
    sweep's ``factor`` (or ``factor_2``) and lists the perturbation's arguments."""
    from robustlab.config import known_keys, unknown_keys_message
    from robustlab.study.levels import factor_target
    from robustlab.wrappers import PERTURBATIONS

    for key, factor in (("factor", sweep.factor), ("factor_2", sweep.factor_2)):
        target = None if factor is None else factor_target(sweep, factor)
        if target is None:
            continue
        name, argument = target
        config = PERTURBATIONS[name].config
        if argument not in known_keys(config) and argument not in config.model_fields:
            message = unknown_keys_message([argument], known_keys(config))
            raise StudyError(source, f"{where}.{key}", f"{name}: {message}")


def _check_competence(spec: StudySpec, source: str) -> CompetenceSpec:
    """The gate with its threshold filled in; errors where it cannot be applied."""
    gate = spec.competence
    if not gate.enabled:
        return gate
    if not spec.eval.nominal:
        raise StudyError(
            source,
            "eval.nominal",
            "the competence gate needs the nominal evaluation; set eval.nominal = true, or "
            "turn the gate off with [competence] enabled = false",
        )
    threshold = gate.threshold
    if gate.metric == "success":
        threshold = _SUCCESS_GATE if threshold is None else threshold
        if not 0.0 <= threshold <= 1.0:
            raise StudyError(
                source,
                "competence.threshold",
                f'expected a success rate in [0, 1] for metric = "success", got {threshold}',
            )
        from robustlab.study.competence import undefined_metric
        from robustlab.study.environments import success_rule

        for env in [spec.env_of(a) for a in spec.agents]:
            rule = success_rule(env)
            if rule is not None and rule.reached_truncation and episode_horizon(env)[0] is None:
                raise StudyError(
                    source,
                    "competence.metric",
                    f"{env.id!r} has no time limit, so it defines no success (reaching the "
                    'time limit); give metric = "return" with a threshold in return units, or '
                    "set env.max_episode_steps",
                )
            problem = undefined_metric(gate.metric, env)
            if problem is not None:
                raise StudyError(source, "competence.metric", problem)
    elif threshold is None:
        raise StudyError(
            source,
            "competence.threshold",
            'required with metric = "return": the mean nominal return a competent seed '
            "reaches, in return units",
        )
    if not math.isfinite(threshold):
        raise StudyError(
            source, "competence.threshold", f"expected a finite number, got {threshold}"
        )
    return gate.model_copy(update={"threshold": float(threshold)})


def episode_horizon(env: EnvSpec) -> tuple[int | None, float | None]:
    """An env's episode length, steps (``max_episode_steps``, else its id's own: 500 for the
    cart-poles; None where unlimited) and its time step, s (None for other envs)."""
    import gymnasium as gym

    from robustlab.study.environments import nominal_params

    steps = env.max_episode_steps
    if steps is None:
        steps = gym.spec(env.id).max_episode_steps
    params = nominal_params(env)
    return steps, None if params is None else params.time_step


def _check_horizons(spec: StudySpec, source: str) -> None:
    """Delays and losses beyond the episode are errors; schedule times after it, warnings."""
    import warnings

    from robustlab.study.levels import profile_perturbations, sweep_points
    from robustlab.wrappers import validate_arguments
    from robustlab.wrappers.horizon import HorizonWarning, horizon_issues

    warned: set[str] = set()

    def check(perturbations, where: str, horizon: tuple[int | None, float | None]) -> None:
        for name, arguments in perturbations:
            for issue in horizon_issues(validate_arguments(name, arguments), *horizon):
                message = f"{name}: {issue.field}: {issue.message}"
                if issue.error:
                    raise StudyError(source, where, message)
                text = f"{source}: {where}: {message}"
                if text not in warned:
                    warned.add(text)
                    warnings.warn(text, HorizonWarning, stacklevel=4)

    horizons = {}
    for i, agent in enumerate(spec.agents):
        horizon = horizons.setdefault(agent.name, episode_horizon(spec.env_of(agent)))
        for j, p in enumerate(agent.train_perturbations):
            stack = profile_perturbations(p.profile) if p.profile else [(p.name, p.arguments)]
            check(stack, f"agents[{i}].train_perturbations[{j}]", horizon)
    for i, sweep in enumerate(spec.sweeps):
        count_2 = len(sweep.levels_2) if sweep.factor_2 and sweep.levels_2 else 1
        for k, point in enumerate(sweep_points(sweep)):
            if sweep.space:
                where = f"sweeps[{i}].space, point {point.values}"
            elif sweep.profiles:
                where = f"sweeps[{i}].profiles[{k - 1}]"
            elif sweep.factor_2:
                where = f"sweeps[{i}].levels[{k // count_2}], levels_2[{k % count_2}]"
            else:
                where = f"sweeps[{i}].levels[{k}]"
            for horizon in dict.fromkeys(horizons.values()):
                check(point.perturbations, where, horizon)


def condition_name(sweep: SweepSpec) -> str:
    """The sweep's ``condition`` in the results."""
    if sweep.name:
        return sweep.name
    if sweep.profiles:
        return "profiles"
    if sweep.space:
        return "_x_".join(dict.fromkeys(f.perturbation for f in sweep.space))
    return sweep.perturbation


def _check_env(spec: StudySpec, source: str) -> None:
    import gymnasium as gym

    from robustlab.agents import ALGORITHMS
    from robustlab.envs import PARAM_NAMES, CartPoleParams, register_envs

    register_envs()  # idempotent: the ids must be known before they are looked up

    places = [("env", spec.env)] + [
        (f"agents[{i}].env", a.env) for i, a in enumerate(spec.agents) if a.env is not None
    ]
    for where, env in places:
        if env.id not in gym.registry:
            raise StudyError(source, f"{where}.id", f"unknown gymnasium id {env.id!r}")
        if env.params:
            if not env.id.startswith("robustlab/"):
                raise StudyError(
                    source, f"{where}.params", "plant parameters need a robustlab cart-pole id"
                )
            try:
                CartPoleParams().replace(**env.params)
            except (TypeError, ValueError) as error:
                raise StudyError(
                    source, f"{where}.params", f"{error} (known: {', '.join(PARAM_NAMES)})"
                ) from None
    own_check = set()  # algorithms whose config says which envs it takes (env_problem)
    for i, a in enumerate(spec.agents):
        env_problem = getattr(algorithm_config(a), "env_problem", None)
        if env_problem is not None:
            own_check.add(a.name)
            problem = env_problem(spec.env_of(a).id)
            if problem is not None:
                raise StudyError(source, f"agents[{i}].algo", problem)
    needs_model = [
        a.name
        for a in spec.agents
        if ALGORITHMS[a.algo].classical
        and a.name not in own_check
        and not spec.env_of(a).id.startswith("robustlab/")
    ]
    if needs_model:
        raise StudyError(
            source,
            "agents",
            f"{', '.join(needs_model)} need the cart-pole's linear model, which "
            f"{spec.env.id!r} does not provide; use a robustlab/ cart-pole id or drop these agents",
        )
