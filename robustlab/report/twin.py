"""The sim-to-real section of a study with ``[eval] plants``: reality gap, gap closed by
identification, and breaking points on the twin.

Pure functions of the episode rows (one per evaluation episode). Per agent and seed,
``R_sim`` is the mean return on the nominal condition (the agent's own sim) and ``R_real`` the
mean return on the reference plant (``twin_real``, else the first plant). For a pair of agents
``<base>-datasheet`` / ``<base>-identified`` (and ``-datasheet-dr`` beside them) the gap closed
by identification is the ratio of the agents' means over their seeds,

    (R̄_real,identified − R̄_real,datasheet) / (R̄_sim,datasheet − R̄_real,datasheet),

its interval a percentile bootstrap resampling each agent's seeds on its own (over the common
episodes for one-design agents such as LQR), from an explicit generator. Breaking points: the
plants with the reference plant's id, ordered by their Coulomb friction, are a ladder; per
seed, the last rung whose success rate holds the threshold and the first that breaks (DESIGN
decision 10: brackets).

Only seeds that pass the study's competence gate enter these tables (DESIGN decision 8, as in
the rest of the report); the others are listed apart, with their returns, never compared.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

NOMINAL = "nominal"
REFERENCE_PLANT = "twin_real"
DATASHEET, IDENTIFIED = "-datasheet", "-identified"
HOLDS = 0.9
"""A rung of the ladder holds when this share of its episodes succeeds."""
MIN_SEEDS = 5
"""Fewer competent seeds than this: a reality gap or a gap closed gets no interval (a bootstrap
over so few seeds does not keep its promise; the evidence rules)."""
DEFAULT_COULOMB = 0.5
"""The twin's default Coulomb friction, N (``TwinParams.coulomb_friction``)."""


def reference_plant(plants: dict[str, Any]) -> str | None:
    """The plant ``R_real`` is measured on: ``twin_real`` if there is one, else the first."""
    if not plants:
        return None
    return REFERENCE_PLANT if REFERENCE_PLANT in plants else next(iter(plants))


def seed_returns(episodes: pd.DataFrame, condition: str) -> pd.DataFrame:
    """Mean return per (agent, train_seed) on ``condition``: columns agent, train_seed, R."""
    rows = episodes[episodes["condition"] == condition]
    out = rows.groupby(["agent", "train_seed"], sort=False)["return"].mean()
    return out.rename("R").reset_index()


def _bootstrap(values: np.ndarray, rng: np.random.Generator, reps: int) -> tuple[float, float]:
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return (np.nan, np.nan)
    if len(values) == 1:
        return (float(values[0]), float(values[0]))
    means = rng.choice(values, size=(reps, len(values))).mean(axis=1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def reality_gap(
    episodes: pd.DataFrame, plant: str, reps: int = 2000, seed: int = 0
) -> pd.DataFrame:
    """Per agent: R_sim, R_real and the gap R_sim − R_real (mean over seeds, 95% interval
    over seeds, none below :data:`MIN_SEEDS` seeds, or over the paired episodes when the agent
    has one seed)."""
    rng = np.random.default_rng(seed)
    out = []
    for agent, rows in episodes.groupby("agent", sort=False):
        sim = rows[rows["condition"] == NOMINAL]
        real = rows[rows["condition"] == plant]
        if sim.empty or real.empty:
            continue
        per_seed = (
            sim.groupby("train_seed")["return"].mean() - real.groupby("train_seed")["return"].mean()
        ).dropna()
        if len(per_seed) >= MIN_SEEDS:
            low, high = _bootstrap(per_seed.to_numpy(), rng, reps)
        elif len(per_seed) > 1:  # too few seeds for an interval that keeps its promise
            low, high = np.nan, np.nan
        else:  # one design: paired by the common episode index
            paired = sim.set_index("episode")["return"] - real.set_index("episode")["return"]
            low, high = _bootstrap(paired.dropna().to_numpy(), rng, reps)
        out.append(
            {
                "agent": agent,
                "n_seeds": len(per_seed),
                "R_sim": float(sim["return"].mean()),
                "R_real": float(real["return"].mean()),
                "gap": float(per_seed.mean()),
                "gap_low": low,
                "gap_high": high,
                # a gap in behaviour where returns saturate: the cart's RMS excursion, m
                "rms_x_sim": float(sim["rms_x"].mean()) if "rms_x" in sim else np.nan,
                "rms_x_real": float(real["rms_x"].mean()) if "rms_x" in real else np.nan,
            }
        )
    return pd.DataFrame(out)


def gap_closed(episodes: pd.DataFrame, plant: str, reps: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Per ``<base>-datasheet`` / ``<base>-identified`` pair, the gap closed by identification
    as a ratio of the agents' means over their competent seeds,

        (R̄_real,identified − R̄_real,datasheet) / (R̄_sim,datasheet − R̄_real,datasheet),

    with a 95% percentile bootstrap that resamples each agent's seeds on its own (the two
    agents' seeds are independent training runs: seed i of one has nothing to do with seed i of
    the other). Beside it: the gain on the plant (numerator) and the datasheet agent's gap
    (denominator), each with its interval, and a ``verdict``: ``no gap to close`` where the
    datasheet agent's mean gap is 0, ``gap not distinguishable from 0`` where its interval
    reaches 0 (the ratio then says little), ``fewer than 5 seeds`` (no interval) or empty.
    One-design agents (LQR, LQG): the same ratio over the common episodes."""
    rng = np.random.default_rng(seed)
    agents = list(dict.fromkeys(episodes["agent"]))
    sim, real = seed_returns(episodes, NOMINAL), seed_returns(episodes, plant)
    out = []
    for base in [a.removesuffix(IDENTIFIED) for a in agents if a.endswith(IDENTIFIED)]:
        for reference in (base + DATASHEET, base + DATASHEET + "-dr"):
            if reference not in agents:
                continue
            identified = base + IDENTIFIED
            ds = pd.concat(
                [sim[sim["agent"] == reference].set_index("train_seed")["R"].rename("sim"),
                 real[real["agent"] == reference].set_index("train_seed")["R"].rename("real")],
                axis=1, join="inner",
            ).to_numpy()  # fmt: skip
            idn = real[real["agent"] == identified]["R"].to_numpy()
            if len(ds) == 0 or len(idn) == 0:
                continue
            one_design = len(ds) == 1 and len(idn) == 1
            if one_design:
                ds, idn = _episode_returns(episodes, plant, reference, identified)
                if len(idn) == 0:
                    continue
            closed = _ratio_of_means(ds, idn, rng, reps, one_design)
            out.append({"identified": identified, "reference": reference, **closed})
    return pd.DataFrame(out)


def _episode_returns(episodes, plant, reference, identified) -> tuple[np.ndarray, np.ndarray]:
    """One-design agents: per common episode, the reference's (sim, real) returns and the
    identified agent's real return (the episodes are common random numbers)."""
    rows = episodes[episodes["agent"].isin([reference, identified])]
    table = rows.pivot_table(
        index="episode", columns=["agent", "condition"], values="return", aggfunc="mean"
    )
    try:
        s, r, i = table[(reference, NOMINAL)], table[(reference, plant)], table[(identified, plant)]
    except KeyError:
        return np.empty((0, 2)), np.empty(0)
    return np.column_stack([s, r]), i.to_numpy()


def _ratio_of_means(
    ds: np.ndarray, idn: np.ndarray, rng: np.random.Generator, reps: int, one_design: bool
) -> dict[str, Any]:
    """The gap closed, its parts and their intervals: ``ds`` rows (R_sim, R_real) of the
    datasheet agent, ``idn`` the identified agent's R_real (per seed; per common episode, and
    resampled together, for one design)."""
    gain = idn.mean() - ds[:, 1].mean()
    gap = ds[:, 0].mean() - ds[:, 1].mean()
    if one_design:
        picks = rng.integers(0, len(idn), size=(reps, len(idn)))
        ds_picks = id_picks = picks
    else:
        ds_picks = rng.integers(0, len(ds), size=(reps, len(ds)))
        id_picks = rng.integers(0, len(idn), size=(reps, len(idn)))
    gains = idn[id_picks].mean(axis=1) - ds[ds_picks, 1].mean(axis=1)
    gaps = ds[ds_picks, 0].mean(axis=1) - ds[ds_picks, 1].mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.where(gaps != 0, gains / gaps, np.nan)
    few = not one_design and min(len(ds), len(idn)) < MIN_SEEDS

    def interval(values: np.ndarray) -> tuple[float, float]:
        values = values[np.isfinite(values)]
        if few or len(values) == 0:
            return (np.nan, np.nan)
        return float(np.quantile(values, 0.025)), float(np.quantile(values, 0.975))

    gap_low, gap_high = interval(gaps)
    if gap == 0:
        verdict = "no gap to close"
    elif few:
        verdict = f"fewer than {MIN_SEEDS} seeds: no interval"
    elif gap_low <= 0 <= gap_high:
        verdict = "gap not distinguishable from 0"
    else:
        verdict = ""
    low, high = interval(ratios) if gap != 0 else (np.nan, np.nan)
    return {
        "n_reference": 1 if one_design else len(ds),
        "n_identified": 1 if one_design else len(idn),
        "gap_closed": float(gain / gap) if gap != 0 else np.nan,
        "low": low,
        "high": high,
        "gain": float(gain),
        "gain_low": interval(gains)[0],
        "gain_high": interval(gains)[1],
        "gap": float(gap),
        "gap_low": gap_low,
        "gap_high": gap_high,
        "verdict": verdict,
    }


def ladder(plants: dict[str, Any], plant: str) -> list[tuple[str, float]]:
    """The plants sharing ``plant``'s id, as (name, Coulomb friction N), weakest first."""
    base = plants[plant]
    base_id = base["id"] if isinstance(base, dict) else base.id
    rungs = []
    for name, env in plants.items():
        env_id = env["id"] if isinstance(env, dict) else env.id
        params = env.get("params", {}) if isinstance(env, dict) else env.params
        if env_id == base_id:
            rungs.append((name, float(params.get("coulomb_friction", DEFAULT_COULOMB))))
    return sorted(rungs, key=lambda r: r[1])


def breaking_points(episodes: pd.DataFrame, rungs: list[tuple[str, float]]) -> pd.DataFrame:
    """Per agent and seed: the last rung that holds and the first that breaks (N; NaN where
    none holds, or none breaks)."""
    out = []
    if not rungs:
        return pd.DataFrame(out)
    names = [n for n, _ in rungs]
    rows = episodes[episodes["condition"].isin(names)]
    rates = rows.groupby(["agent", "train_seed", "condition"], sort=False)["success"].mean()
    for (agent, train_seed), group in rates.groupby(level=[0, 1], sort=False):
        by_name = group.droplevel([0, 1])
        holds, breaks = np.nan, np.nan
        for name, coulomb in rungs:
            if name not in by_name:
                continue
            if float(by_name[name]) >= HOLDS:
                holds = coulomb
            else:
                breaks = coulomb
                break
        out.append(
            {"agent": agent, "train_seed": int(train_seed), "holds_N": holds, "breaks_N": breaks}
        )
    return pd.DataFrame(out)


def below_gate(episodes: pd.DataFrame, plant: str, judged: pd.DataFrame) -> pd.DataFrame:
    """The seeds ``judged`` (the report's competence table) puts below the gate, with their
    mean return on the nominal condition and on ``plant``: shown apart, never compared."""
    failed = judged.loc[~judged["competent"].astype(bool), ["agent", "_seed"]]
    out = []
    for agent, train_seed in failed.itertuples(index=False):
        rows = episodes[(episodes["agent"] == agent) & (episodes["train_seed"] == train_seed)]
        if rows.empty:
            continue
        means = rows.groupby("condition")["return"].mean()
        out.append(
            {
                "agent": str(agent),
                "train_seed": int(train_seed),
                "R_sim": float(means.get(NOMINAL, np.nan)),
                "R_real": float(means.get(plant, np.nan)),
            }
        )
    return pd.DataFrame(out)


def twin_tables(
    episodes: pd.DataFrame,
    plants: dict[str, Any],
    reps: int = 2000,
    seed: int = 0,
    judged: pd.DataFrame | None = None,
) -> dict[str, pd.DataFrame]:
    """The section's tables (empty dict without plants): reality gap, gap closed and breaking
    points over the seeds ``judged`` (the report's competence table, columns ``agent``,
    ``_seed``, ``competent``) finds competent, and ``twin_below_gate`` for the others; every
    seed where ``judged`` is None."""
    plant = reference_plant(plants)
    if plant is None:
        return {}
    episodes = episodes.copy()
    episodes["success"] = episodes["success"].astype("Float64")
    below = pd.DataFrame()
    if judged is not None:
        from robustlab.report.competence import competent_episodes

        below = below_gate(episodes, plant, judged)
        episodes = competent_episodes(episodes, judged)
    return {
        "reality_gap": reality_gap(episodes, plant, reps, seed),
        "gap_closed": gap_closed(episodes, plant, reps, seed),
        "twin_breaking_points": breaking_points(episodes, ladder(plants, plant)),
        "twin_below_gate": below,
    }


def identification_table(identified: dict[str, Any], agents: list[dict[str, Any]]) -> pd.DataFrame:
    """Per fitted field: prior, estimate, 95% interval, and the value each ``-identified``
    agent's env uses (so a pasted value that left the interval shows)."""
    rows = []
    for name, (low, high) in identified.get("intervals", {}).items():
        row = {
            "field": name,
            "prior": identified["prior"][name],
            "identified": identified["params"][name],
            "low": low,
            "high": high,
        }
        for agent in agents:
            env = agent.get("env") or {}
            if str(agent.get("name", "")).endswith(IDENTIFIED) or env.get("params_from"):
                params = env.get("params") or {}
                if name in params:
                    row[f"used by {agent['name']}"] = params[name]
        rows.append(row)
    return pd.DataFrame(rows)


def twin_section(
    writer: Any, run: Any, reps: int, seed: int, judged: pd.DataFrame | None = None
) -> Any | None:
    """The report's section for a run with ``[eval] plants`` or ``[identify]``, or None;
    ``judged``: the report's competence table (None: every seed counts)."""
    import tomllib

    from robustlab.report.render import Section, Table

    plants = (run.spec.get("eval") or {}).get("plants") or {}
    from robustlab.report.competence import one_design

    tables = twin_tables(one_design(run.sweep_episodes), plants, reps, seed, judged)
    identified_path = run.run_dir / "identified.toml"
    paragraphs = []
    if identified_path.exists():
        identified = tomllib.loads(identified_path.read_text())
        tables["identification"] = identification_table(identified, run.agents)
        rms = ", ".join(f"{k} {v:.3g}" for k, v in identified.get("residual_rms", {}).items())
        paragraphs.append(
            f"Identified from {identified.get('episodes')} excitation episodes "
            f"({identified.get('steps')} steps) of {identified.get('source', {}).get('env')}; "
            f"delay {identified.get('delay_steps')} step(s). The residual the sim cannot "
            f"explain (RMS per channel, observation units): {rms}."
        )
    if not tables:
        return None
    plant = reference_plant(plants)
    shown = []
    notes = {
        "reality_gap": f"R_sim: nominal condition (the agent's own sim); R_real: {plant}. "
        f"Interval: 95% bootstrap over seeds, none below {MIN_SEEDS} (over episodes for one "
        "design). rms_x: the "
        "cart's RMS excursion, m, a gap in behaviour that saturated returns hide.",
        "gap_closed": "(R̄_real,identified − R̄_real,datasheet) / (R̄_sim,datasheet − "
        "R̄_real,datasheet), means over each agent's competent seeds; 1 closes the gap, 0 "
        "changes nothing. gain: the numerator, gap: the denominator. 95% bootstrap intervals "
        "resampling each agent's seeds on its own (over the common episodes for one design); "
        f"none below {MIN_SEEDS} seeds.",
        "twin_breaking_points": f"Ladder of Coulomb friction on {plant}'s twin; a rung holds "
        f"at a success rate >= {HOLDS}.",
        "identification": "95% intervals from the fit's Jacobian (robustlab.identify); "
        "`used by` columns: the values the identified agents were trained or designed on "
        '(params_from = "identify": the identified values themselves).',
        "twin_below_gate": "Seeds below the competence gate (they did not learn the nominal "
        "task): left out of the tables above, shown here, never compared.",
    }
    for name, frame in tables.items():
        if frame.empty:
            continue
        display = frame.copy()
        for column in display.columns:
            if display[column].dtype.kind == "f":
                display[column] = display[column].map(lambda v: "–" if pd.isna(v) else f"{v:.3g}")
        shown.append(
            Table(name.replace("_", " "), display.astype(str), notes[name], writer.csv(frame, name))
        )
    if plant is not None:
        paragraphs.insert(
            0,
            f"Every policy was also evaluated on the plants of `[eval] plants`; R_real is on "
            f"{plant}. Competent seeds only"
            + ("." if judged is not None else " (no gate applied: every seed counts)."),
        )
    closed = tables.get("gap_closed", pd.DataFrame())
    if not closed.empty and (closed["verdict"] == "no gap to close").any():
        paragraphs.append(
            "Where a datasheet agent shows no reality gap in return (R_sim = R_real), there is "
            "no gap to close: its gap closed is undefined (–)."
        )
    if not closed.empty and (closed["verdict"] == "gap not distinguishable from 0").any():
        paragraphs.append(
            "Where the datasheet agent's gap has an interval that reaches 0, the ratio divides "
            "by a gap that may not exist: read the gain on the plant (its own interval) instead."
        )
    gap = tables.get("reality_gap", pd.DataFrame())
    if not gap.empty and (gap["gap_low"] <= 0).all():
        paragraphs.append(f"No agent shows a reality gap on {plant} whose interval excludes 0.")
    return Section("Sim-to-real on the twin", paragraphs, tables=shown, anchor="twin")
