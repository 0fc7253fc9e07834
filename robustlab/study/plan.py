"""A study expanded into cells: train cells (agent × seed) and eval cells (policy × sweep × level).

Train cells are named by a hash of everything that determines the trained model, so a model
trained by one study is found again by any other that asks for the same one. An agent whose
algorithm ignores the training seed (LQR, LQG: ``Algorithm.deterministic_in_seed``) is one
design: one train cell, with the first of its seeds, and one set of eval cells (DESIGN
decision 9).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any

from robustlab._version import __version__
from robustlab.results import NOMINAL, SWEEP, WORST_CASE
from robustlab.study.levels import Perturbations, profile_perturbations, sweep_points
from robustlab.study.spec import AgentSpec, StudySpec, condition_name


def stable_hash(data: Any, length: int = 16) -> str:
    """A short hex digest of JSON-able ``data`` (key order does not matter)."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:length]


@dataclass(frozen=True)
class TrainCell:
    """One agent trained with one seed."""

    agent: str
    algo: str
    seed: int
    key: str
    """The model cache key: a hash of algorithm, settings, env, training conditions and seed."""


@dataclass(frozen=True)
class EvalCell:
    """One trained policy evaluated at one point of one sweep (or on the nominal plant)."""

    agent: str
    seed: int
    condition: str
    factor: str
    level: float
    factor_2: str
    level_2: float
    perturbations: Perturbations = field(hash=False, compare=False)
    kind: str = SWEEP
    """The rows' ``kind``: ``"sweep"`` (nominal and sweep levels), ``"search"`` (a probe) or
    ``"worst_case"`` (a candidate)."""
    factors: tuple[tuple[str, str, float], ...] = ()
    """Every factor of the condition, ``(perturbation, factor, value)`` (``conditions.parquet``;
    none for nominal)."""
    plant: str = ""
    """An ``[eval] plants`` condition's plant, hashed (its env spec): part of its id."""

    @property
    def condition_id(self) -> str:
        """The condition's id, the same for every policy (the episodes' ``condition_id``)."""
        if self.kind == WORST_CASE:
            return candidate_condition_id(self.condition, self.perturbations)
        if self.kind != SWEEP:
            return probe_condition_id(self.condition, self.level, self.factors[1:])
        # The perturbations' content is part of the name: a changed profile or argument is a
        # new cell, never a stale one reused under the same name.
        key = [self.condition, self.level, self.level_2, self.perturbations]
        point = stable_hash([*key, self.plant] if self.plant else key, 8)
        return f"{self.condition}__{point}"

    @property
    def cell_id(self) -> str:
        """File-safe name of the cell's result: ``<agent>__seed<s>__<condition id>``."""
        return f"{self.agent}__seed{self.seed}__{self.condition_id}"


def probe_condition_id(search: str, level: float, fixed: tuple = ()) -> str:
    """A search probe's condition id: ``<search>__probe<hash>`` (the level hashed as a float,
    so 6 and 6.0 name one probe; a crossed search's ``fixed`` factors, ``(perturbation,
    factor, value)`` each, hashed too)."""
    if fixed:
        crossed = [[p, f, float(v)] for p, f, v in fixed]
        return f"{search}__probe{stable_hash([search, float(level), crossed], 8)}"
    return f"{search}__probe{stable_hash([search, float(level)], 8)}"


def candidate_condition_id(worst_case: str, perturbations: Perturbations) -> str:
    """A worst-case candidate's condition id: ``<worst case>__cand<hash>``, the hash of the
    stack that realises it (every factor's value)."""
    return f"{worst_case}__cand{stable_hash([worst_case, perturbations], 10)}"


def probe_cell_id(agent: str, seed: int, search: str, level: float, fixed: tuple = ()) -> str:
    """File-safe name of a search probe's result: ``<agent>__seed<s>__<search>__probe<hash>``
    (the level hashed as a float, so 6 and 6.0 name one probe)."""
    return f"{agent}__seed{seed}__{probe_condition_id(search, level, fixed)}"


def candidate_cell_id(agent: str, seed: int, worst_case: str, perturbations: Perturbations) -> str:
    """File-safe name of a worst-case candidate's result: ``<agent>__seed<s>__<worst case>__
    cand<hash>``, the hash of the stack that realises the candidate (every factor's value)."""
    return f"{agent}__seed{seed}__{candidate_condition_id(worst_case, perturbations)}"


@dataclass(frozen=True)
class Plan:
    """Every cell of a study."""

    train: list[TrainCell]
    eval: list[EvalCell]


def training_perturbations(agent: AgentSpec) -> Perturbations:
    """The perturbations an agent trains under, reward shaping last."""
    out: Perturbations = []
    for p in agent.train_perturbations:
        if p.profile is not None:
            out.extend(profile_perturbations(p.profile))
        else:
            out.append((p.name, dict(p.arguments)))
    if agent.reward is not None:
        out.append(("reward", dict(agent.reward)))
    return out


def trains_in_lockstep(algo: str) -> bool:
    """True for algorithms that train all seeds of an agent together (``Algorithm.lockstep``)."""
    from robustlab.agents import ALGORITHMS

    return ALGORITHMS[algo].lockstep


def model_key(spec: StudySpec, agent: AgentSpec, seed: int) -> str:
    """The cache key of the model ``agent`` trains with ``seed`` in this study's env.

    Agents trained in lockstep share batched tensors whose rounding can depend on how many
    agents are stacked, so their key also names the seeds trained together. An external
    policy's key holds its file's SHA-256 in place of its path (``Algorithm.identity``,
    resolved here: a class or module that cannot be found is a :class:`StudyError`).
    """
    identity = policy_identity(spec, agent)
    determining = {
        "robustlab": __version__,
        "algo": agent.algo,
        "settings": agent.settings if identity is None else identity,
        "env": spec.env_of(agent).model_dump(mode="json"),
        "training": training_perturbations(agent),
        "seed": seed,
    }
    if trains_in_lockstep(agent.algo):
        determining["lockstep_seeds"] = list(spec.seeds_of(agent))
    return stable_hash(determining)


def policy_identity(spec: StudySpec, agent: AgentSpec) -> dict[str, Any] | None:
    """What determines ``agent``'s policy besides its table (an external file's class and
    SHA-256), resolved now; None for the algorithms whose table says it all."""
    from robustlab.agents import ALGORITHMS
    from robustlab.config import ConfigError
    from robustlab.study.errors import StudyError
    from robustlab.study.spec import algorithm_config

    algorithm = ALGORITHMS[agent.algo]
    if algorithm.identity_path is None:
        return None
    where = f"agents[{spec.agents.index(agent)}]"
    try:
        return algorithm.identity(algorithm_config(agent, at=where))
    except ConfigError as error:
        problem = error.within(where).problems[0]
        raise StudyError(f"study {spec.name!r}", problem.loc, problem.text) from None


def is_one_design(algo: str) -> bool:
    """True for algorithms whose training ignores the seed (``Algorithm.deterministic_in_seed``):
    their agents are designed and evaluated once."""
    from robustlab.agents import ALGORITHMS

    return ALGORITHMS[algo].deterministic_in_seed


def design_seeds(spec: StudySpec, agent: AgentSpec) -> tuple[int, ...]:
    """The seeds ``agent`` is trained and evaluated with: all of its seeds, or only the first
    for a deterministic design (its other seeds would give copies of the same agent)."""
    seeds = spec.seeds_of(agent)
    return seeds[:1] if is_one_design(agent.algo) else seeds


def plan_study(spec: StudySpec) -> Plan:
    """Expand the study into its train and eval cells, in a stable order."""
    train = [
        TrainCell(agent.name, agent.algo, seed, model_key(spec, agent, seed))
        for agent in spec.agents
        for seed in design_seeds(spec, agent)
    ]
    points: list[tuple[str, str, float, str, float, Perturbations, str, tuple]] = []
    if spec.eval.nominal:
        points.append((NOMINAL, "", math.nan, "", math.nan, [], SWEEP, ()))
    for sweep in spec.sweeps:
        name = condition_name(sweep)
        factor = "severity" if sweep.profiles else sweep.factor
        factor_2 = sweep.factor_2 or ""
        if sweep.space:  # crossed: its first two factors in factor/level, factor_2/level_2
            factor, factor_2 = (f"{f.perturbation}.{f.factor}" for f in sweep.space[:2])
        for point in sweep_points(sweep):
            level_2 = math.nan if point.level_2 is None else point.level_2
            points.append(
                (name, factor, point.level, factor_2, level_2, point.perturbations, SWEEP,
                 point.factors)
            )  # fmt: skip
    evals = [EvalCell(cell.agent, cell.seed, *point) for cell in train for point in points]
    from robustlab.study.plants import with_plant_cells  # [eval] plants: a condition each

    return with_plant_cells(spec, Plan(train=train, eval=evals))


def level_labels(spec: StudySpec) -> dict[str, dict[str, str]]:
    """For profile sweeps: level -> profile name (level 0 is the nominal plant)."""
    labels = {}
    for sweep in spec.sweeps:
        if sweep.profiles:
            labels[condition_name(sweep)] = {
                "0": NOMINAL,
                **{str(i): p for i, p in enumerate(sweep.profiles, start=1)},
            }
    return labels
