"""Replay one evaluation episode of a finished run, step by step (``robustlab replay``).

Episode ``E`` of a cell is reset with seed ``[eval] seed + E`` whatever else ran beside it
(common random numbers), so the same policy on the same perturbation stack in a one-slot env
replays it exactly. The trace holds, per step, the true state, what the agent saw, what it did,
the force applied, the reward and what each perturbation injected; it is checked against the
episode's row in ``episodes.parquet``.
"""

from __future__ import annotations

import dataclasses
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from robustlab.paths import path_inside
from robustlab.results import NOMINAL, SEARCH
from robustlab.study import store
from robustlab.study.errors import StudyError, os_faults
from robustlab.study.plan import EvalCell, design_seeds, plan_study
from robustlab.study.spec import StudySpec

STATE_NAMES = ("x", "x_dot", "theta", "theta_dot")
"""The cart-pole's state and observation components: m, m/s, rad, rad/s."""

COMPARED = ("return", "length", "success", "failure")
"""The measures a replay must reproduce exactly."""

_NOT_PERTURBATIONS = {"force", "failure", "episode_key", "final_obs", "final_info", "final_state"}
"""``info`` keys of the env itself; every other key is what a perturbation recorded."""


@dataclass(frozen=True)
class ReplayResult:
    """A replayed episode: its trace, its measures, the recorded row and the files written."""

    cell: EvalCell
    episode: int
    seed: int
    """The episode's reset seed: ``[eval] seed + episode``."""
    trace: pd.DataFrame
    """One row per step (see :func:`replay_episode`)."""
    measures: dict[str, Any]
    """``return``, ``length``, ``success`` and ``failure`` of the replay (``success`` is None
    on an env that defines no success)."""
    recorded: dict[str, Any] | None
    """The same measures from ``episodes.parquet`` (None where the run holds no such row)."""
    files: dict[str, Path] = field(default_factory=dict)
    """``{"csv": ..., "png": ...}``: where the trace and its plot were written."""

    @property
    def mismatches(self) -> list[str]:
        """``"return: replayed 12.0, recorded 13.0"`` for each measure that differs."""
        if self.recorded is None:
            return []
        return [
            f"{key}: replayed {self.measures[key]!r}, recorded {self.recorded[key]!r}"
            for key in COMPARED
            if self.measures[key] != self.recorded[key]
        ]


# -- the run and the cell ---------------------------------------------------------------------


def read_run(run_dir: str | Path) -> StudySpec:
    """The resolved spec a run folder's manifest holds; :class:`StudyError` where there is
    none or it is damaged."""
    run_dir = Path(run_dir)
    try:
        manifest = store.read_manifest(run_dir)
    except store.DamagedManifest as error:
        raise StudyError(str(run_dir), "", f"damaged run folder ({error})") from None
    if manifest is None:
        raise StudyError(str(run_dir), "", f"not a run folder (no {store.MANIFEST})")
    try:
        return StudySpec.model_validate(manifest.get("spec") or {})
    except ValueError as error:
        first = str(error).splitlines()[0]
        raise StudyError(
            str(run_dir / store.MANIFEST), "spec", f"no longer validates ({first})"
        ) from None


def _listing(values: Sequence[Any]) -> str:
    return ", ".join(_show(v) for v in values) or "none"


def _show(value: Any) -> str:
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return f"{value:g}" if isinstance(value, float) else str(value)


def _recorded_probes(run_dir: Path, agent: str, seed: int) -> dict[str, list[float]]:
    """``{search: sorted probed levels}`` of the policy, from ``episodes.parquet``."""
    path = run_dir / store.EPISODES
    if not path.exists():
        return {}
    rows = pd.read_parquet(
        path,
        columns=["condition", "level"],
        filters=[("kind", "==", SEARCH), ("agent", "==", agent), ("train_seed", "==", seed)],
    )
    return {c: sorted(set(g.level.astype(float))) for c, g in rows.groupby("condition")}


def find_cell(
    spec: StudySpec,
    run_dir: str | Path,
    agent: str,
    condition: str,
    level: float | None = None,
    level_2: float | None = None,
    seed: int | None = None,
    candidate: str | None = None,
) -> EvalCell:
    """The eval cell (a sweep point, the nominal condition, a search probe or a worst case's
    candidate) that the arguments name. A worst case's candidate is its ``worst`` condition
    (default) or its ``nearest`` breaking one, as ``worst_cases.parquet`` lists them for the
    study's method. A bad argument is one :class:`StudyError` whose field is the option
    (``--agent``, ``--seed``, ``--condition``, ``--level``, ``--level-2``, ``--candidate``) and
    whose text lists the valid values."""
    from robustlab.study.searches import plan_searches
    from robustlab.study.worst_cases import plan_worst_cases

    source = str(run_dir)
    names = [a.name for a in spec.agents]
    if agent not in names:
        raise StudyError(source, "--agent", f"unknown agent {agent!r}; known: {_listing(names)}")
    seeds = design_seeds(spec, spec.agent(agent))
    if seed is None:
        seed = seeds[0]
    elif seed not in seeds:
        raise StudyError(
            source,
            "--seed",
            f"agent {agent} was evaluated with no seed {seed}; known: {_listing(seeds)}",
        )
    sweep_cells = [c for c in plan_study(spec).eval if c.agent == agent and c.seed == seed]
    sweeps = list(dict.fromkeys(c.condition for c in sweep_cells))
    searches = {p.name: p for p in plan_searches(spec)}
    worst = {p.name: p for p in plan_worst_cases(spec)}
    if condition not in sweeps and condition not in searches and condition not in worst:
        known = ", ".join(
            part
            for part in (
                sweeps and f"{_listing(sweeps)} (sweeps)",
                searches and f"{_listing(list(searches))} (searches)",
                worst and f"{_listing(list(worst))} (worst cases)",
            )
            if part
        )
        raise StudyError(source, "--condition", f"unknown condition {condition!r}; known: {known}")
    if condition in worst:
        if level is not None or level_2 is not None:
            raise StudyError(
                source, "--level", f"worst case {condition} takes --candidate, not a level"
            )
        return _worst_case_cell(Path(run_dir), worst[condition], agent, seed, candidate)
    if candidate is not None:
        raise StudyError(source, "--candidate", f"only worst cases take it; {condition} is not one")
    if condition in searches:
        return _probe_cell(Path(run_dir), searches[condition], agent, seed, level, level_2)
    cells = [c for c in sweep_cells if c.condition == condition]
    return _sweep_cell(source, cells, condition, level, level_2)


def _probe_cell(
    run_dir: Path, plan: Any, agent: str, seed: int, level: float | None, level_2: float | None
) -> EvalCell:
    """The search's probe at ``level``: one of those recorded for the policy."""
    source, condition = str(run_dir), plan.name
    probed = _recorded_probes(run_dir, agent, seed).get(condition, [])
    if not probed:
        raise StudyError(
            source,
            "--condition",
            f"search {condition} has no recorded probes for {agent} seed {seed} "
            "(run the study's searches first)",
        )
    _check_no_level_2(source, condition, level_2)
    match = [p for p in probed if level is not None and _same(level, p)]
    if not match:
        _bad_level(source, "--level", condition, level, probed, "probed levels")
    return plan.cell(agent, seed, match[0])


def _sweep_cell(
    source: str,
    cells: list[EvalCell],
    condition: str,
    level: float | None,
    level_2: float | None,
) -> EvalCell:
    """The sweep's point at ``level`` (and ``level_2``), or the nominal cell."""
    if condition == NOMINAL:
        if level is not None or level_2 is not None:
            raise StudyError(source, "--level", "the nominal condition takes no level")
        return cells[0]
    levels = list(dict.fromkeys(c.level for c in cells))
    if level is None or not any(_same(level, v) for v in levels):
        _bad_level(source, "--level", condition, level, levels, "levels")
    cells = [c for c in cells if _same(c.level, level)]
    if math.isnan(cells[0].level_2):
        _check_no_level_2(source, condition, level_2)
        return cells[0]
    levels_2 = [c.level_2 for c in cells]
    if level_2 is None or not any(_same(level_2, v) for v in levels_2):
        _bad_level(source, "--level-2", condition, level_2, levels_2, f"{cells[0].factor_2} levels")
    return next(c for c in cells if _same(c.level_2, level_2))


CANDIDATES = ("worst", "nearest")
"""The candidates of a worst case a replay can name: its worst condition, its nearest breaking."""


def _worst_case_cell(run_dir: Path, plan: Any, agent: str, seed: int, candidate: str | None):
    """The worst case's ``candidate`` for the policy, from ``worst_cases.parquet``."""
    import json

    source = str(run_dir)
    candidate = candidate or "worst"
    if candidate not in CANDIDATES:
        raise StudyError(
            source, "--candidate", f"expected one of {', '.join(CANDIDATES)}, got {candidate!r}"
        )
    path = run_dir / store.WORST_CASES
    table = pd.read_parquet(path) if path.exists() else pd.DataFrame()
    rows = (
        table[
            (table.worst_case == plan.name)
            & (table.agent == agent)
            & (table.design_seed == seed)
            & (table.method == plan.spec.method)
        ]
        if len(table)
        else table
    )
    if rows.empty:
        raise StudyError(
            source,
            "--condition",
            f"worst case {plan.name} has no result for {agent} seed {seed} in "
            f"{store.WORST_CASES} (run the study's worst cases first)",
        )
    values = json.loads(rows.iloc[0][candidate])
    if not values:
        raise StudyError(
            source,
            "--candidate",
            f"worst case {plan.name} found no breaking condition for {agent} seed {seed}; "
            "replay --candidate worst",
        )
    point = tuple(float(values[label]) for label in plan.labels)
    return plan.cell(agent, seed, point)


def _same(a: float, b: float) -> bool:
    return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=1e-12)


def _check_no_level_2(source: str, condition: str, level_2: float | None) -> None:
    if level_2 is not None:
        raise StudyError(source, "--level-2", f"{condition} has one factor; give --level only")


def _bad_level(
    source: str, option: str, condition: str, given: float | None, valid: Sequence, what: str
) -> None:
    if given is None:
        text = f"{condition} needs {option}; its {what}: {_listing(valid)}"
    else:
        text = f"{condition} has no level {_show(float(given))}; its {what}: {_listing(valid)}"
    raise StudyError(source, option, text)


# -- the episode ------------------------------------------------------------------------------


def replay_episode(spec: StudySpec, policy: Any, cell: EvalCell, episode: int) -> pd.DataFrame:
    """Run episode ``episode`` of ``cell`` alone and trace it, one row per step.

    Columns: ``step``, ``time_s`` (start of the step, s), the true state at the start of the
    step (``x`` m, ``x_dot`` m/s, ``theta`` rad, ``theta_dot`` rad/s on robustlab's
    cart-poles; NaN on other envs, which get ``state_<i>`` where robustlab can read their
    state: ``Pendulum-v1``'s (θ rad, θ̇ rad/s), a MuJoCo env's ``qpos`` then ``qvel``), the
    observation the agent acted on (``obs_<component>``), the action
    (``action``/``action_<i>``), ``force`` (the force applied, N, as the env's
    ``info["force"]`` reports it; NaN on envs that report none), ``reward``, ``terminated``,
    ``truncated``, ``failure``, then one column per value a perturbation injected, named after
    its ``info`` key (``obs_delay`` steps in force, ``dropout_<component>`` lost readings,
    ``sensor_noise_<component>``, ``push`` N, ``drift_<parameter>`` the true value, ...).
    Observation-side records (those a perturbation also makes at reset) are aligned with the
    observation they shaped: row ``t`` holds those of the observation the agent saw at ``t``.
    """
    from robustlab.study.environments import make_envs, nominal_params

    agent = spec.agent(cell.agent)
    env_spec = spec.env_of(agent)
    params = nominal_params(env_spec)
    seed = spec.eval.seed + episode
    envs = make_envs(env_spec, 1, cell.perturbations)
    try:
        obs, reset_info = envs.reset(seed=[seed])
        policy.reset(np.ones(1, dtype=bool))
        policy.seed(seed)
        base = envs.unwrapped
        state = getattr(base, "state", None)
        has_state = isinstance(state, np.ndarray) and state.shape == (1, 4)
        single = base.envs[0].unwrapped if hasattr(base, "envs") else None
        clock = base if single is None else single  # the twin's batched env has its own dt
        time_step = params.time_step if params is not None else _time_step(clock)
        observed = _records(reset_info, named=has_state)
        obs_side = set(observed)
        rows: list[dict[str, Any]] = []
        step = 0
        while True:
            row: dict[str, Any] = {"step": step, "time_s": step * time_step}
            true = base.state[0] if has_state else np.full(4, np.nan)
            row.update(zip(STATE_NAMES, (float(v) for v in true), strict=True))
            if not has_state:
                row.update(_external_state(single))
            row.update(_components("obs", np.asarray(obs)[0], has_state))
            action = policy.act(obs, deterministic=spec.eval.deterministic)
            row.update(_components("action", np.asarray(action).reshape(1, -1)[0], False))
            obs, reward, terminated, truncated, info = envs.step(action)
            force = info.get("force")  # NaN on envs that do not say what they applied
            row["force"] = np.nan if force is None else float(np.asarray(force, np.float64)[0])
            row["reward"] = float(reward[0])
            row["terminated"] = bool(terminated[0])
            row["truncated"] = bool(truncated[0])
            reason = info.get("failure")
            failure = "" if reason is None else str(np.asarray(reason, dtype=object)[0])
            if terminated[0] and failure == "":
                failure = "terminated"
            row["failure"] = failure if terminated[0] else ""
            records = _records(info, named=has_state)
            # what shaped this row's observation, then what acted during its step; a record
            # named like a trace column (a future perturbation's) is kept as info_<name>
            base_columns = set(row)
            acted = {k: v for k, v in records.items() if k not in obs_side}
            for key, value in {**observed, **acted}.items():
                row[f"info_{key}" if key in base_columns else key] = value
            observed = {k: v for k, v in records.items() if k in obs_side}
            rows.append(row)
            step += 1
            if terminated[0] or truncated[0]:
                break
    finally:
        envs.close()
    return pd.DataFrame(rows)


def _time_step(env: Any) -> float:
    """One control step of an external single env, s (its ``dt``; 1 where it has none, so
    that ``time_s`` counts steps)."""
    dt = getattr(env, "dt", None)
    return float(dt) if isinstance(dt, int | float) and dt > 0 else 1.0


def _external_state(env: Any) -> dict[str, float]:
    """``{state_<i>: ..}``: the true state of an external single env where robustlab can read
    it (a MuJoCo env's ``qpos`` then ``qvel``, a classic-control env's ``state``), else {}."""
    data = getattr(env, "data", None)
    if data is not None and hasattr(data, "qpos") and hasattr(data, "qvel"):
        values = np.concatenate([np.ravel(data.qpos), np.ravel(data.qvel)])
    else:
        state = getattr(env, "state", None)
        if state is None:
            return {}
        values = np.ravel(np.asarray(state, dtype=np.float64))
    return {f"state_{i}": float(v) for i, v in enumerate(values)}


def _components(prefix: str, values: np.ndarray, named: bool) -> dict[str, Any]:
    """``{prefix_x: ..}`` for a cart-pole's 4 components, ``{prefix: v}`` for one value, else
    ``{prefix_0: ..}``."""
    values = np.atleast_1d(values)
    if values.size == 1:
        return {prefix: _scalar(values[0])}
    names = STATE_NAMES if named and values.size == 4 else range(values.size)
    return {f"{prefix}_{n}": _scalar(v) for n, v in zip(names, values.ravel(), strict=True)}


def _scalar(value: Any) -> Any:
    value = np.asarray(value).item()
    return value if isinstance(value, bool | int | str) else float(value)


def _records(info: dict[str, Any], named: bool) -> dict[str, Any]:
    """What the perturbations recorded in a one-slot ``info``, flattened to columns."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if key.startswith("_") or key in _NOT_PERTURBATIONS:
            continue
        if isinstance(value, dict):
            for name, inner in value.items():
                if not name.startswith("_"):
                    out[f"{key}_{name}"] = _scalar(np.asarray(inner).reshape(-1)[0])
        else:
            out.update(_components(key, np.asarray(value)[0], named))
    return out


def episode_measures(trace: pd.DataFrame, env: Any = None) -> dict[str, Any]:
    """``return``, ``length``, ``success`` and ``failure`` of a trace, as the runner measures
    them: the return summed in float64 step by step, then success judged by the env's rule
    (:func:`robustlab.study.environments.judge_success`; ``env`` is the study's env spec, None
    for "reached the time limit without terminating"). ``success`` is None on an env that
    defines no success."""
    total = 0.0
    for reward in trace["reward"]:
        total += reward
    last = trace.iloc[-1]
    reached = bool(last.truncated and not last.terminated)
    measures = {
        "return": float(total),
        "length": len(trace),
        "success": reached,
        "failure": "" if reached else str(last.failure),
    }
    if env is None:
        return measures
    from robustlab.study.environments import judge_success

    judged = judge_success(env, pd.DataFrame([measures]))
    return _measures(judged)


def recorded_measures(run_dir: Path, cell: EvalCell, episode: int) -> dict[str, Any] | None:
    """The episode's measures in ``episodes.parquet`` (None where it has no such row)."""
    from robustlab.results import WORST_CASE

    if cell.kind == WORST_CASE:
        # a candidate's first two factors do not name it: its own cell file does
        cell_file = path_inside(run_dir, "cells", f"{cell.cell_id}.parquet")
        if not cell_file.exists():
            return None
        rows = pd.read_parquet(cell_file)
        return _measures(rows[rows.episode == episode])
    path = run_dir / store.EPISODES
    if not path.exists():
        return None
    rows = pd.read_parquet(
        path,
        filters=[
            ("agent", "==", cell.agent),
            ("train_seed", "==", cell.seed),
            ("kind", "==", cell.kind),
            ("condition", "==", cell.condition),
            ("episode", "==", episode),
        ],
    )
    for column, value in (("level", cell.level), ("level_2", cell.level_2)):
        rows = rows[rows[column].isna()] if math.isnan(value) else rows[rows[column] == value]
    return _measures(rows)


def _measures(rows: pd.DataFrame) -> dict[str, Any] | None:
    if rows.empty:
        return None
    row = rows.iloc[0]
    success = row["success"]
    return {
        "return": float(row["return"]),
        "length": int(row["length"]),
        "success": None if pd.isna(success) else bool(success),  # None: the env defines none
        "failure": str(row["failure"]),
    }


# -- the files --------------------------------------------------------------------------------


def trace_figure(trace: pd.DataFrame, title: str):
    """States (true, and as observed, dashed) and the action/force against time, s."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 7.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    t = trace["time_s"]
    panels = (
        (("x", "cart position x, m"), ("x_dot", "cart velocity ẋ, m/s")),
        (("theta", "pole angle θ, rad"), ("theta_dot", "pole rate θ̇, rad/s")),
    )
    if trace["x"].isna().all():  # not a cart-pole: its own state, and what the agent saw
        _plot_columns(axes[0], t, trace, "state_", "true state")
        _plot_columns(axes[1], t, trace, "obs_", "observation")
        panels = ()
    for ax, pair in zip(axes, panels, strict=False):
        for (column, label), colour in zip(pair, ("C0", "C1"), strict=True):
            ax.plot(t, trace[column], color=colour, label=label)
            if f"obs_{column}" in trace:
                ax.plot(t, trace[f"obs_{column}"], color=colour, ls="--", lw=0.8, label="observed")
        ax.legend(loc="upper left", fontsize="small")
        ax.grid(alpha=0.3)
    actions = [c for c in trace.columns if c == "action" or c.startswith("action_")]
    for column in actions:
        if trace[column].dtype.kind == "f":
            axes[2].plot(t, trace[column], label=column.replace("_", " "))
    if trace["force"].notna().any():
        axes[2].plot(t, trace["force"], color="k", lw=0.8, label="force applied, N")
    if "push" in trace:
        axes[2].plot(t, trace["push"], color="C3", lw=0.8, label="push, N")
    axes[2].legend(loc="upper left", fontsize="small")
    axes[2].grid(alpha=0.3)
    axes[2].set_xlabel("time, s")
    fig.suptitle(title, fontsize="medium")
    return fig


def _plot_columns(ax: Any, t: pd.Series, trace: pd.DataFrame, prefix: str, what: str) -> None:
    """Every ``<prefix>…`` column of the trace on one panel (an env's own units)."""
    columns = [c for c in trace.columns if c.startswith(prefix) or c == prefix.rstrip("_")]
    for column in columns:
        if trace[column].dtype.kind == "f":
            ax.plot(t, trace[column], lw=0.9, label=column.replace("_", " "))
    if columns:
        ax.legend(loc="upper left", fontsize="small")
    ax.set_ylabel(what)
    ax.grid(alpha=0.3)


def _label(cell: EvalCell, episode: int) -> str:
    from robustlab.results import WORST_CASE

    if cell.kind == WORST_CASE:  # its levels do not name a candidate: its cell id does
        return f"{cell.cell_id}__ep{episode}"
    parts = [cell.agent, f"seed{cell.seed}", cell.condition]
    if not math.isnan(cell.level):
        parts.append(_show(float(cell.level)))
    if not math.isnan(cell.level_2):
        parts.append(_show(float(cell.level_2)))
    parts.append(f"ep{episode}")
    return "__".join(parts)


def write_replay(result: ReplayResult, out: str | Path) -> dict[str, Path]:
    """Write the trace as ``<label>.csv`` and its plot as ``<label>.png`` into ``out``."""
    label = _label(result.cell, result.episode)
    out = Path(out)
    csv = path_inside(out, f"{label}.csv")
    png = path_inside(out, f"{label}.png")
    m = result.measures
    title = (
        f"{result.cell.agent} seed {result.cell.seed}, {result.cell.condition} "
        f"{'' if math.isnan(result.cell.level) else _show(float(result.cell.level))}, "
        f"episode {result.episode} (reset seed {result.seed}): return {m['return']:g}, "
        f"{m['length']} steps, {'success' if m['success'] else 'failure: ' + m['failure']}"
    )
    figure = trace_figure(result.trace, title)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    with os_faults("write", out):
        out.mkdir(parents=True, exist_ok=True)
    store.atomic_write_bytes(csv, result.trace.to_csv(index=False).encode())
    store.atomic_write_bytes(png, buffer.getvalue())
    return {"csv": csv, "png": png}


def replay(
    run_dir: str | Path,
    agent: str,
    condition: str,
    episode: int,
    level: float | None = None,
    level_2: float | None = None,
    seed: int | None = None,
    out: str | Path | None = None,
    candidate: str | None = None,
) -> ReplayResult:
    """Replay episode ``episode`` of one cell of the run in ``run_dir`` and write its trace
    (CSV) and plot (PNG) into ``out`` (default ``<run_dir>/replays/``).

    Raises :class:`StudyError` for a bad argument (naming it and its valid values), or where
    the study samples its actions (``[eval] deterministic = false``: a sampled episode depends
    on the batch it ran in, so it cannot be replayed alone).
    """
    from robustlab.agents import load_policy

    run_dir = Path(run_dir)
    spec = read_run(run_dir)
    if level is None and condition in spec.eval.plants:
        level = 0.0  # an [eval] plants condition's one level
    cell = find_cell(spec, run_dir, agent, condition, level, level_2, seed, candidate)
    from robustlab.study.plants import plant_spec

    spec = plant_spec(spec, cell.condition)  # an [eval] plants cell runs on its plant
    episodes = spec.eval.episodes
    if not 0 <= episode < episodes:
        raise StudyError(
            str(run_dir),
            "--episode",
            f"expected an episode from 0 to {episodes - 1} (the study evaluates {episodes} "
            f"per cell), got {episode}",
        )
    if not spec.eval.deterministic:
        raise StudyError(
            str(run_dir),
            "eval.deterministic",
            "the study samples its actions, so an episode depends on the batch it ran in and "
            "cannot be replayed alone; replay needs deterministic = true",
        )
    model_dir = path_inside(run_dir, "models", cell.agent, f"seed_{cell.seed}")
    try:
        policy = load_policy(model_dir)
    except (FileNotFoundError, ValueError) as error:
        raise StudyError(
            str(model_dir), "--agent", f"no usable model ({error}); run the study first"
        ) from None
    trace = replay_episode(spec, policy, cell, episode)
    result = ReplayResult(
        cell,
        episode,
        spec.eval.seed + episode,
        trace,
        episode_measures(trace, spec.env_of(spec.agent(cell.agent))),
        recorded_measures(run_dir, cell, episode),
    )
    target = path_inside(run_dir, "replays") if out is None else Path(out)
    files = write_replay(result, target)
    return dataclasses.replace(result, files=files)
