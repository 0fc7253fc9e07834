"""What a study will cost before it runs: cells, episodes, env-steps, wall time, peak memory.

``estimate_cost(spec)`` reads the plan only (and, given the runs folder, which models are cached
and which cells are done); it writes nothing. Each algorithm's registry entry
(:class:`robustlab.agents.Algorithm`) carries its measured rates and memory: the README's
benchmark table, measured on the 2-core reference machine while it was loaded, so the times are
rough upper estimates; each rate says where it comes from. The memory figure is the bound that
``[eval] max_batch`` enforces: a worker never holds more than one batch of slots.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from robustlab.agents import ALGORITHMS
from robustlab.agents.registry import Rate
from robustlab.study.plan import EvalCell, Plan, plan_study, trains_in_lockstep
from robustlab.study.spec import StudySpec, algorithm_config, episode_horizon
from robustlab.study.tasks import ROW_GROUP_ROWS
from robustlab.wrappers.latency import DelayConfig

TRAIN_RATES: dict[str, Rate] = {
    name: a.train_rate for name, a in ALGORITHMS.items() if a.train_rate is not None
}
"""Training env-steps per second per worker, by algorithm (:attr:`Algorithm.train_rate`)."""

EVAL_RATES: dict[str, Rate] = {
    name: a.eval_rate for name, a in ALGORITHMS.items() if a.eval_rate is not None
}
"""Evaluation env-steps per second per worker, by algorithm (:attr:`Algorithm.eval_rate`)."""

BASE_BYTES = 576 * 2**20
"""A worker before its first batch: Python with robustlab, numpy, torch, Stable-Baselines3 and
numba's compiled kernels loaded and a policy in memory. Measured peak RSS 440 MB after import and
ten batched steps (LQR, PPO, SAC alike), and 561 MB after 200,000 short LQR episodes in batches
of 1024 (``tests/study/test_runner_memory.py``; 404–496 MB before the numba kernels)."""

DEFAULT_SLOT_BYTES = 8192
"""Per slot for a policy whose entry states no :attr:`Algorithm.slot_bytes` (the largest
measured)."""
LAYER_SLOT_BYTES = 256
"""Per slot and perturbation layer (keys, step counters, per-slot arguments, draws); measured
about 135 B with noise, delay, drift and dropout stacked."""
SAMPLE_BYTES = 4
"""One float32 value in a delay line (the cart-poles' observations and actions)."""
ROW_BYTES = 512
"""One result row while it is buffered and written (pandas, then Arrow)."""


def delay_line_bytes(
    perturbations,
    episode_steps: int | None,
    widths: tuple[int, int],
    time_step: float | None = None,
) -> int:
    """Bytes per slot of the delay lines of a perturbation stack: ``(min(steps + jitter,
    episode) + 1) · width · 4`` for each ``obs_delay`` (observation width) and
    ``action_delay`` (action width). A delay or jitter given in seconds is converted with the
    env's control step ``time_step`` (s), as the wrapper does."""
    total = 0
    for name, arguments in perturbations:
        if name not in ("obs_delay", "action_delay"):
            continue
        steps, jitter = DelayConfig.model_validate(dict(arguments)).in_steps(time_step)
        longest = steps + jitter
        if episode_steps is not None:
            longest = min(longest, episode_steps)
        width = widths[0] if name == "obs_delay" else widths[1]
        total += (longest + 1) * width * SAMPLE_BYTES
    return total


@dataclass
class StudyCost:
    """The plan's cost; times in seconds, memory in bytes."""

    study: str
    workers: int
    max_batch: int
    models: int
    """Train cells in the plan."""
    models_to_train: int
    """Those not in the model cache."""
    cells: int
    """Eval cells in the plan."""
    cells_to_evaluate: int
    """Those without a result in the run folder."""
    episodes: int
    """Episodes to evaluate (cells to evaluate × episodes per cell)."""
    train_env_steps: int
    """Training env-steps at most: SB3 budgets rounded up to whole rollouts, REINFORCE at
    full-length episodes, and no early stop (`stop_at`) assumed."""
    eval_env_steps: int
    """Evaluation env-steps at most (every episode at its time limit)."""
    train_s: float
    eval_s: float
    peak_bytes: int
    """Peak memory per worker (the larger of training and evaluation)."""
    largest_batch: int
    """Most env slots one evaluation batch holds."""
    rates: dict[str, Rate] = field(default_factory=dict)
    """The rates used, by ``"train <algo>"`` / ``"eval <algo>"``."""
    search_probes: int = 0
    """Probes the ``[[searches]]`` evaluate at most (per policy and search, rounds × points
    per round on each side, nominal once): an upper bound, since a search stops early."""
    search_episodes: int = 0
    """Episodes of those probes (probes × episodes per cell), at most."""
    worst_case_candidates: int = 0
    """Candidates the ``[[worst_case]]`` evaluate at most (per policy and worst case, its
    budget for the method and as many for the random search beside it)."""
    worst_case_episodes: int = 0
    """Episodes of those candidates (candidates × episodes per cell), at most."""

    def summary(self) -> str:
        """The one-line summary ``robustlab run`` prints before it starts."""
        return (
            f"{self.study}: train {self.models_to_train} of {self.models} models, evaluate "
            f"{self.cells_to_evaluate} of {self.cells} cells ({self.episodes:,} episodes); "
            f"~{_steps(self.train_env_steps + self.eval_env_steps)} env-steps, "
            f"~{_duration(self.train_s + self.eval_s)} on {self.workers} worker(s), "
            f"peak ~{_bytes(self.peak_bytes)} per worker"
        )

    def describe(self) -> str:
        """The ``--dry-run`` report: the summary, then the parts and where each rate is from."""
        lines = [
            self.summary(),
            f"  train:    {self.models_to_train} of {self.models} models, "
            f"~{_steps(self.train_env_steps)} env-steps, ~{_duration(self.train_s)}",
            f"  evaluate: {self.cells_to_evaluate} of {self.cells} cells, "
            f"{self.episodes:,} episodes, at most {_steps(self.eval_env_steps)} env-steps, "
            f"~{_duration(self.eval_s)}",
            *(
                [
                    f"  search:   at most {self.search_probes} probes "
                    f"({self.search_episodes:,} episodes; rounds × points, an upper bound)"
                ]
                if self.search_probes
                else []
            ),
            *(
                [
                    f"  worst case: at most {self.worst_case_candidates} candidates "
                    f"({self.worst_case_episodes:,} episodes; method and random, the budgets)"
                ]
                if self.worst_case_candidates
                else []
            ),
            f"  memory:   peak ~{_bytes(self.peak_bytes)} per worker ({_bytes(BASE_BYTES)} "
            f"loaded libraries + batches of at most {self.largest_batch:,} slots; "
            f"[eval] max_batch = {self.max_batch:,})",
            "  rates (env-steps/s per worker; times are rough, from a loaded 2-core machine):",
        ]
        for key, rate in sorted(self.rates.items()):
            lines.append(f"    {key}: {rate.env_steps_per_s:,.0f} ({rate.source})")
        return "\n".join(lines)


def estimate_cost(
    spec: StudySpec, runs_root: str | Path | None = None, workers: int = 1
) -> StudyCost:
    """The cost of running ``spec`` with ``workers`` workers; with ``runs_root``, cached models
    and finished cells (of the same spec) are left out. Reads files, never writes any."""
    plan = plan_study(spec)
    cached, done = _existing(spec, plan, runs_root)
    to_train = [c for c in plan.train if c.key not in cached]
    to_eval = [c for c in plan.eval if c.cell_id not in done]
    episodes = spec.eval.episodes
    horizons = {a.name: episode_horizon(spec.env_of(a)) for a in spec.agents}
    rates: dict[str, Rate] = {}

    train_tasks: dict[tuple, float] = defaultdict(float)
    train_steps, train_peak = 0, 0
    for cell in to_train:
        agent = spec.agent(cell.agent)
        steps, peak = _training(agent, horizons[agent.name][0])
        train_steps += steps
        train_peak = max(train_peak, peak)
        rate = _train_rate(agent)
        if rate is not None and steps:
            rates[_rate_label(agent, rate)] = rate
            task = (cell.agent,) if trains_in_lockstep(agent.algo) else (cell.agent, cell.seed)
            train_tasks[task] += steps / rate.env_steps_per_s

    eval_tasks: dict[tuple, list[EvalCell]] = defaultdict(list)
    for cell in to_eval:
        eval_tasks[(cell.agent, cell.seed, cell.condition)].append(cell)
    eval_steps, eval_peak, largest = 0, 0, 0
    eval_times = []
    for (name, _, _), cells in eval_tasks.items():
        agent = spec.agent(name)
        limit, time_step = horizons[name]
        steps = len(cells) * episodes * (limit if limit is not None else 1)
        eval_steps += steps
        rate = ALGORITHMS[agent.algo].eval_rate
        if rate is not None:
            rates[f"eval {agent.algo}"] = rate
            eval_times.append(steps / rate.env_steps_per_s)
        slots, peak = _eval_batch(spec, agent, cells, limit, time_step)
        largest, eval_peak = max(largest, slots), max(eval_peak, peak)

    from robustlab.study.searches import search_probe_bound
    from robustlab.study.worst_cases import candidate_bound

    probes = search_probe_bound(spec)
    candidates = candidate_bound(spec)
    return StudyCost(
        worst_case_candidates=candidates,
        worst_case_episodes=candidates * episodes,
        search_probes=probes,
        search_episodes=probes * episodes,
        study=spec.name,
        workers=workers,
        max_batch=spec.eval.max_batch,
        models=len(plan.train),
        models_to_train=len(to_train),
        cells=len(plan.eval),
        cells_to_evaluate=len(to_eval),
        episodes=len(to_eval) * episodes,
        train_env_steps=train_steps,
        eval_env_steps=eval_steps,
        train_s=_makespan(list(train_tasks.values()), workers),
        eval_s=_makespan(eval_times, workers),
        peak_bytes=BASE_BYTES + max(train_peak, eval_peak),
        largest_batch=largest,
        rates=rates,
    )


def eval_batch_bytes(algo: str, slots: int, layers: int, delay_bytes: int, rows: int) -> int:
    """Memory one evaluation batch adds to a worker: ``slots`` env slots of policy ``algo``
    under ``layers`` perturbation layers with ``delay_bytes`` of delay line per slot, and
    ``rows`` result rows buffered for writing."""
    entry = ALGORITHMS.get(algo)
    slot = entry.slot_bytes if entry is not None else None
    per_slot = (slot or DEFAULT_SLOT_BYTES) + layers * LAYER_SLOT_BYTES + delay_bytes
    return slots * per_slot + rows * ROW_BYTES


def _eval_batch(
    spec: StudySpec, agent, cells: list[EvalCell], limit: int | None, time_step: float | None
):
    """The largest batch of an eval task (the runner's grouping) and the memory it takes."""
    episodes, max_batch = spec.eval.episodes, spec.eval.max_batch
    if episodes > max_batch:
        slots, rows = max_batch, min(episodes, max_batch + ROW_GROUP_ROWS)
    else:
        together = all(c.perturbations for c in cells)
        slots = episodes * (min(len(cells), max_batch // episodes) if together else 1)
        rows = slots
    widths = _widths(spec.env_of(agent).id)
    layers = max(len(c.perturbations) for c in cells)
    delays = max(delay_line_bytes(c.perturbations, limit, widths, time_step) for c in cells)
    return slots, eval_batch_bytes(agent.algo, slots, layers, delays, rows)


def _training(agent, limit: int | None) -> tuple[int, int]:
    """Env-steps of training one seed of ``agent``, and the memory it adds beyond the base.

    A step budget is priced as the steps training will take at most: ``trained_timesteps()``
    where the config has it (SB3 rounds ``timesteps`` up to whole rollouts: PPO's 50000 at 8
    envs × 64 ``n_steps`` trains 50176), else ``timesteps``; an episode budget at full-length
    episodes. Both are upper bounds when ``stop_at`` may stop training earlier."""
    entry = ALGORITHMS[agent.algo]
    if entry.classical:  # designed from the model: no env-steps
        return 0, 0
    config = algorithm_config(agent)
    trained = getattr(config, "trained_timesteps", None)
    steps = trained()[0] if callable(trained) else getattr(config, "timesteps", None)
    if steps is None:
        steps = getattr(config, "episodes", 0) * (limit or 1)
    return int(steps), entry.training_bytes(config)


def _train_rate(agent) -> Rate | None:
    """The training speed of ``agent``: the one measured for its very settings where its config
    has one (``measured_train_rate()``), else its algorithm's."""
    measured = getattr(algorithm_config(agent), "measured_train_rate", None)
    found = measured() if callable(measured) else None
    if found is not None:
        return Rate(*found)
    return ALGORITHMS[agent.algo].train_rate


def _rate_label(agent, rate: Rate) -> str:
    """``train <algo>``, or ``train <algo> (<agent>'s settings)`` for a rate measured for an
    agent's settings."""
    if rate == ALGORITHMS[agent.algo].train_rate:
        return f"train {agent.algo}"
    return f"train {agent.algo} ({agent.name}'s settings)"


def _widths(env_id: str) -> tuple[int, int]:
    """Observation and action widths of an env (4 and 1 on the cart-poles)."""
    import gymnasium as gym

    env = gym.make(env_id)
    try:
        obs, act = env.observation_space.shape, env.action_space.shape
        return (int(math.prod(obs)) if obs else 1), (int(math.prod(act)) if act else 1)
    finally:
        env.close()


def _existing(spec: StudySpec, plan: Plan, runs_root: str | Path | None) -> tuple[set, set]:
    """Keys of cached models and ids of finished cells that a run would reuse (of this spec,
    or of an earlier version whose cells it keeps, as the runner decides), read only."""
    if runs_root is None:
        return set(), set()
    from robustlab.study import incremental
    from robustlab.study.runner import spec_hash

    root = Path(runs_root)
    cache = root / ".cache" / "models"
    cached = {c.key for c in plan.train if (cache / c.key / "policy.json").exists()}
    run_dir = root / spec.name
    try:
        manifest = json.loads((run_dir / "manifest.json").read_text())
    except (OSError, ValueError):
        return cached, set()
    if not isinstance(manifest, dict):
        return cached, set()
    if manifest.get("spec_hash") != spec_hash(spec):
        if incremental.folder_conflict(spec, plan, manifest) is not None:
            return cached, set()
    cells = run_dir / "cells"
    return cached, {c.cell_id for c in plan.eval if (cells / f"{c.cell_id}.parquet").exists()}


def _makespan(durations: list[float], workers: int) -> float:
    """Wall time of independent tasks on ``workers`` workers: the longest task, or the total
    shared out, whichever is larger."""
    if not durations:
        return 0.0
    return max(max(durations), sum(durations) / max(1, workers))


def _steps(n: float) -> str:
    for unit, size in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if n >= size:
            return f"{n / size:.3g}{unit}"
    return f"{n:.0f}"


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def _bytes(n: float) -> str:
    for unit, size in (("GB", 2**30), ("MB", 2**20), ("kB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"
