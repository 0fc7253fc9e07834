"""The report's tables, computed from the tidy episode rows: frames in, frames out.

Every table carries its sample size (``n_seeds``, ``n_episodes``) and where its interval comes
from (``ci_over``). Each cell's bootstrap uses its own Generator seeded from ``(seed, cell key)``,
so a number does not change when other agents or conditions are added to a study.
"""

from __future__ import annotations

import zlib
from itertools import combinations
from typing import Any

import numpy as np
import pandas as pd

from robustlab.report import intervals as iv
from robustlab.report import stats
from robustlab.report.competence import is_one_design
from robustlab.results import NOMINAL

CELL_KEYS = ["agent", "condition", "factor", "level", "factor_2", "level_2"]
BEHAVIOUR = ["rms_x", "rms_x_dot", "rms_theta", "rms_theta_dot", "effort"]


def cell_rng(seed: int, *key: object) -> np.random.Generator:
    """A Generator for one cell, independent of every other cell's."""
    return np.random.default_rng([seed, zlib.crc32(repr(key).encode())])


def agent_order(episodes: pd.DataFrame) -> list[str]:
    """Agents in the order they first appear in the episode rows (the study file's order)."""
    return list(dict.fromkeys(episodes["agent"].astype(str)))


def seed_episode_matrix(cell: pd.DataFrame, value: str = "return") -> np.ndarray:
    """``(n_seeds, n_episodes)`` array of one cell (seeds and episodes in increasing order);
    episodes some seed lacks are dropped.

    A seed's repeated episode counts as the mean of its values, and NaN values are skipped, as
    ``pivot_table(aggfunc="mean")`` does. Where every ``(train_seed, episode)`` pair occurs
    once and no value is NaN (a runner's cells), the matrix is placed with numpy instead, the
    same numbers (the mean of one value is the value) in the same C-ordered layout, in about a
    tenth of the time."""
    matrix = _unique_pairs_matrix(cell, value)
    return _pivot_matrix(cell, value) if matrix is None else matrix


def _pivot_matrix(cell: pd.DataFrame, value: str) -> np.ndarray:
    """:func:`seed_episode_matrix` by pandas' pivot table, for any cell."""
    wide = cell.pivot_table(index="train_seed", columns="episode", values=value, aggfunc="mean")
    return wide.dropna(axis=1).to_numpy(dtype=float)


def _unique_pairs_matrix(cell: pd.DataFrame, value: str) -> np.ndarray | None:
    """:func:`seed_episode_matrix` where each ``(train_seed, episode)`` pair occurs once, the
    keys are integers and the values real numbers without NaN; None elsewhere."""
    seeds, episodes = cell["train_seed"].to_numpy(), cell["episode"].to_numpy()
    values = cell[value].to_numpy()
    if not len(values) or seeds.dtype.kind not in "iu" or episodes.dtype.kind not in "iu":
        return None
    if values.dtype.kind not in "biuf":  # the pivot table's business (or its error)
        return None
    values = values.astype(float)
    if np.isnan(values).any():
        return None
    seed_values, rows = np.unique(seeds, return_inverse=True)
    episode_values, columns = np.unique(episodes, return_inverse=True)
    matrix = np.full((len(seed_values), len(episode_values)), np.nan)
    matrix[rows, columns] = values
    present = ~np.isnan(matrix)
    if np.count_nonzero(present) != len(values):  # some pair repeats
        return None
    complete = present.all(axis=0)
    # C order, as the pivot table's: numpy sums a row of a column-major copy in another order,
    # so the seed means would differ in their last bits.
    return matrix if complete.all() else np.ascontiguousarray(matrix[:, complete])


def sweep_levels(episodes: pd.DataFrame, sweep: dict[str, Any] | None, condition: str) -> list:
    """A sweep's levels in the spec's order (mildest first), else sorted as found."""
    found = episodes.loc[episodes["condition"] == condition, "level"].dropna().unique()
    if sweep and sweep.get("levels") and not sweep.get("factor_2"):
        ordered = []
        for v in sweep["levels"]:
            close = found[np.isclose(found, float(v))]
            if close.size and float(close[0]) not in ordered:
                ordered.append(float(close[0]))
        return ordered
    return sorted(float(v) for v in found)


def _interval_columns(prefix: str, res: dict[str, object]) -> dict[str, object]:
    """The printed result of one interval as ``<prefix>``, ``_low``, ``_high``, ``_text``,
    ``_kind`` (interval | label), ``_reason`` columns."""
    return {
        prefix: res["estimate"],
        f"{prefix}_low": res["low"],
        f"{prefix}_high": res["high"],
        f"{prefix}_text": res["text"],
        f"{prefix}_kind": res["kind"],
        f"{prefix}_reason": res["reason"],
    }


def _one_seed(values: np.ndarray, fmt) -> dict[str, object]:
    """A learned agent with a single seed: its value, and no interval over seeds."""
    v = float(np.nanmean(values))
    return {
        "estimate": v,
        "low": v,
        "high": v,
        "text": f"{fmt(v)} (one seed: no interval over seeds)",
        "kind": "label",
        "reason": "a single training seed says nothing about another training run",
    }


def cell_summary(
    episodes: pd.DataFrame, reps: int = stats.DEFAULT_REPS, seed: int = 0
) -> pd.DataFrame:
    """Per agent x condition x level: mean return and success rate with the intervals a report
    prints (:mod:`robustlab.report.intervals`), IQM, behaviour means.

    ``episodes``: the rows to summarise (a report passes the competent seeds only). A learned
    agent's interval is over its seeds (:func:`intervals.seed_interval`: Student's t on the
    seed means, or a label); its success rate combines per-seed rates
    (:func:`intervals.success_rate_interval`), never pooled episodes. A deterministic design
    (``Algorithm.deterministic_in_seed``) gets intervals over its episodes
    (:func:`intervals.episode_interval`, Wilson for success), labelled ``ci_over ==
    "episodes"``. IQM (25%-trimmed mean of the cell's episodes) keeps the seed bootstrap.
    """
    rows = []
    frame = episodes.assign(level=episodes["level"].fillna(np.nan))
    for key, cell in frame.groupby(CELL_KEYS, dropna=False, sort=False):
        returns = seed_episode_matrix(cell)
        wins = seed_episode_matrix(cell.assign(success=cell["success"].astype(float)), "success")
        algorithm = str(cell["algorithm"].iloc[0])
        n_seeds = returns.shape[0]
        if is_one_design(algorithm):
            mean = iv.episode_interval(returns[0])
            rate = iv.success_rate_interval(wins[:1], cell_rng(seed, "rate", *key), True)
        elif n_seeds == 1:
            mean, rate = _one_seed(returns, iv.fmt_value), _one_seed(wins, iv.fmt_percent)
        else:
            mean = iv.seed_interval(returns, cell_rng(seed, "mean", *key))
            rate = iv.success_rate_interval(wins, cell_rng(seed, "rate", *key))
        iq = stats.bootstrap_ci(returns, reps, cell_rng(seed, "iqm", *key), "iqm")
        row = dict(zip(CELL_KEYS, key, strict=True))
        row.update(
            algorithm=algorithm,
            n_seeds=n_seeds,
            n_episodes=len(cell),
            std=float(cell["return"].std(ddof=0)),
            iqm=iq["estimate"],
            iqm_low=iq["low"],
            iqm_high=iq["high"],
            ci_over="episodes" if is_one_design(algorithm) else "seeds",
        )
        row.update(_interval_columns("mean", mean))
        success = _interval_columns("success", rate)
        success["success_rate"] = success.pop("success")
        row.update(success)
        row.update({m: float(cell[m].mean()) for m in BEHAVIOUR})
        rows.append(row)
    return pd.DataFrame(rows)


def _one_factor_sweeps(run_sweeps: list[dict[str, Any]], episodes: pd.DataFrame) -> list[dict]:
    """The one-factor sweeps present in the episodes (spec entries, or inferred from the rows)."""
    by_name = {s["name"]: s for s in run_sweeps}
    out = []
    sweep_rows = episodes[(episodes["condition"] != NOMINAL) & (episodes["factor_2"] == "")]
    for condition in dict.fromkeys(sweep_rows["condition"].astype(str)):
        spec = by_name.get(condition, {})
        factor = str(sweep_rows.loc[sweep_rows["condition"] == condition, "factor"].iloc[0])
        out.append(
            {
                "name": condition,
                "perturbation": spec.get("perturbation", condition),
                "arguments": spec.get("arguments") or {},
                "factor": factor,
                "levels": sweep_levels(episodes, spec, condition),
            }
        )
    return out


def _share(v: float) -> str:
    return f"{100 * v:.0f}%"


def _over(values: np.ndarray, rng: np.random.Generator, fmt) -> dict[str, object]:
    """The printed interval of per-seed values ``(n_seeds,)``: t on seeds, or a label."""
    if values.size == 1:
        return _one_seed(values, fmt)
    return iv.seed_interval(values[:, None], rng, fmt=fmt)


def sweep_analysis(
    episodes: pd.DataFrame,
    sweeps: list[dict[str, Any]] | None = None,
    reps: int = stats.DEFAULT_REPS,
    seed: int = 0,
    level_labels: dict[str, dict[str, str]] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Shares of nominal kept per level, and per agent x sweep the plain mean over the levels.

    ``episodes``: the competent seeds' sweep-kind rows. Returns ``(curves, robustness)``.
    ``curves``: one row per agent x sweep x level with ``retained``, the mean over seeds of
    each seed's mean return at the level divided by its own nominal mean return, and its
    interval (``retained_low``/``_high``/``_text``). ``robustness``: per agent x sweep,
    ``return_over_levels`` (the mean over seeds of each seed's mean return over the sweep's
    levels, every level weighing the same) and ``kept`` (each seed's mean return over the
    levels divided by its nominal mean return, averaged over seeds), each with the interval a
    report prints: Student's t over seeds or a label (:func:`intervals.seed_interval`), over
    episodes for a deterministic design. Breaking points are brackets: :mod:`breaking`.
    ``reps`` is unused (kept for the signature); ``level_labels`` marks profile sweeps.
    """
    level_labels = level_labels or {}
    curve_rows, rob_rows = [], []
    for sweep in _one_factor_sweeps(sweeps or [], episodes):
        levels = np.asarray(sweep["levels"], dtype=float)
        rows = episodes[episodes["condition"] == sweep["name"]]
        for agent in agent_order(rows):
            mine = rows[rows["agent"] == agent]
            algorithm = str(mine["algorithm"].iloc[0])
            nominal = episodes[(episodes["agent"] == agent) & (episodes["condition"] == NOMINAL)]
            seed_means = mine.pivot_table(
                index="train_seed", columns="level", values="return", aggfunc="mean"
            ).reindex(columns=levels)
            seed_means = seed_means.dropna(axis=1, how="all")
            lv = seed_means.columns.to_numpy(dtype=float)
            by = "nominal" if not nominal.empty else f"{lv[0]:g}"
            ref = (
                nominal.groupby("train_seed")["return"].mean().reindex(seed_means.index)
                if not nominal.empty
                else seed_means.iloc[:, 0]
            ).to_numpy(dtype=float)
            per_level = seed_means.to_numpy(dtype=float)  # (n_seeds, n_levels)
            with np.errstate(divide="ignore", invalid="ignore"):
                shares = per_level / ref[:, None]
            one = is_one_design(algorithm)
            rng = cell_rng(seed, "sweep", agent, sweep["name"])
            if one:  # one design: over its paired episodes, each level its own column
                eps = [seed_episode_matrix(mine[mine["level"] == v])[0] for v in lv]
                n = min(len(e) for e in eps)
                cube = np.vstack([e[:n] for e in eps])  # (n_levels, n_episodes)
                base = float(ref[0])
                level_res = [iv.episode_interval(c / base, fmt=_share) for c in cube]
                ret = iv.episode_interval(cube.mean(axis=0))
                kept = iv.episode_interval(cube.mean(axis=0) / base, fmt=_share)
                over = "episodes"
            else:
                level_res = [_over(shares[:, j], rng, _share) for j in range(lv.size)]
                ret = _over(per_level.mean(axis=1), rng, iv.fmt_value)
                kept = _over(per_level.mean(axis=1) / ref, rng, _share)
                over = "seeds"
            n_seeds = per_level.shape[0]
            n_eps = int(mine.groupby("level").size().min())
            for j, level in enumerate(lv):
                res = level_res[j]
                curve_rows.append(
                    {
                        "agent": agent,
                        "algorithm": algorithm,
                        "condition": sweep["name"],
                        "factor": sweep["factor"],
                        "level": level,
                        "retained": res["estimate"],
                        "retained_low": res["low"],
                        "retained_high": res["high"],
                        "retained_text": res["text"],
                        "normalised_by": by,
                        "ci_over": over,
                        "n_seeds": n_seeds,
                        "n_episodes": n_eps,
                    }
                )
            rob_rows.append(
                {
                    "agent": agent,
                    "algorithm": algorithm,
                    "condition": sweep["name"],
                    "perturbation": sweep["perturbation"],
                    "factor": sweep["factor"],
                    "level_min": float(lv.min()),
                    "level_max": float(lv.max()),
                    "n_levels": len(lv),
                    **_interval_columns("return_over_levels", ret),
                    **_interval_columns("kept", kept),
                    "categorical": sweep["name"] in level_labels,
                    "normalised_by": by,
                    "ci_over": over,
                    "n_seeds": n_seeds,
                    "n_episodes": n_eps,
                }
            )
    return pd.DataFrame(curve_rows), pd.DataFrame(rob_rows)


def overview_table(
    robustness: pd.DataFrame,
    medians: pd.DataFrame,
    level_labels: dict[str, dict[str, str]] | None = None,
) -> pd.DataFrame:
    """One row per agent x one-factor sweep over competent seeds: the share of nominal kept and
    the mean return over the levels (:func:`sweep_analysis`), and the breaking point as the
    median bracket over seeds per side (``bracket``: "holds at 6, breaks at 7", both sides
    named where a sweep straddles nominal)."""
    from robustlab.report.breaking import median_text  # breaking imports this module's peers

    level_labels = level_labels or {}
    texts = []
    for _, row in robustness.iterrows():
        mine = (
            medians[(medians["agent"] == row["agent"]) & (medians["search"] == row["condition"])]
            if not medians.empty
            else medians
        )
        labels = level_labels.get(str(row["condition"]))
        sides = [(str(m["side"]), median_text(m, labels)) for _, m in mine.iterrows()]
        if len(sides) == 1:
            texts.append(sides[0][1])
        else:
            texts.append("; ".join(f"{'below' if s == 'low' else 'above'}: {t}" for s, t in sides))
    keep = [
        "agent", "algorithm", "condition", "factor", "level_min", "level_max", "kept",
        "kept_low", "kept_high", "kept_text", "kept_kind", "return_over_levels",
        "return_over_levels_text",
        "ci_over", "n_seeds", "n_episodes",
    ]  # fmt: skip
    return robustness[keep].assign(bracket=texts)


def _cell_matrices(rows: pd.DataFrame, agent: str) -> tuple[np.ndarray, np.ndarray]:
    """``(n_tasks, n_seeds, n_episodes)`` returns of one agent (tasks: levels) and the episodes."""
    mine = rows[rows["agent"] == agent]
    wide = mine.pivot_table(
        index=["level", "train_seed"], columns="episode", values="return", aggfunc="mean"
    )
    levels = wide.index.get_level_values(0).unique()
    n_seeds = wide.index.get_level_values(1).nunique()
    cube = wide.to_numpy(dtype=float).reshape(len(levels), n_seeds, -1)
    return cube, wide.columns.to_numpy()


def _pair_rows(
    x: str, y: str, cx: np.ndarray, cy: np.ndarray, one_x: bool, one_y: bool, rng, reps: int
) -> pd.DataFrame:
    """The comparisons of one pair: ``(n_seeds, n_paired_episodes)`` cells on both sides."""
    if one_x and one_y:  # two designs: one paired per-episode comparison, over episodes
        return pd.DataFrame([iv.paired_episode_improvement(cx[:1], cy[:1], rng, reps)])
    if one_x or one_y:  # a learned agent against a design: over the learned agent's seeds
        learned, design = (cy, cx[0]) if one_x else (cx, cy[0])
        rows = iv.deterministic_vs_learned(learned, design, rng, reps)
        if one_x:  # the table's X is the design: turn both statistics around
            rows["statistic"] = rows["statistic"].map(_turned)
            p_row = rows["statistic"].str.startswith("P(")
            est, low, high = rows["estimate"], rows["low"], rows["high"]
            rows["estimate"] = np.where(p_row, 1 - est, -est)
            rows["low"], rows["high"] = (
                np.where(p_row, 1 - high, -high),
                np.where(p_row, 1 - low, -low),
            )
        rows["n_seeds_x"] = 1 if one_x else rows.pop("n_seeds")
        rows["n_seeds_y"] = rows.pop("n_seeds") if one_x else 1
        rows = rows.drop(columns=["n_episodes"])
        return rows
    return iv.improvement_both(cx, cy, rng, reps)


def _turned(statistic: str) -> str:
    return {
        "mean difference (learned - deterministic)": "mean difference (deterministic - learned)",
        "P(learned > deterministic on the same episode)": (
            "P(deterministic > learned on the same episode)"
        ),
    }[statistic]


def improvement_table(
    episodes: pd.DataFrame, reps: int = stats.DEFAULT_REPS, seed: int = 0, alpha: float = 0.05
) -> pd.DataFrame:
    """Every agent pair, nominal and per one-factor sweep: the probability of improvement twice,
    each labelled (run level, rliable: seed means compared, Mann–Whitney p; and paired per
    episode, bootstrap p), or, where one side is a deterministic design, the hierarchical
    comparison over the learned agent's seeds with episodes paired. Holm-corrected over the
    whole table per statistic (``p_holm``, ``significant``, ``corrected == "holm"``).

    ``episodes``: the competent seeds' sweep-kind rows. A sweep's levels enter with equal
    weight: each (level, episode) pair is one paired column.
    """
    rows = []
    frame = episodes.assign(level=episodes["level"].fillna(-np.inf))
    frame = frame[frame["factor_2"] == ""]
    agents = agent_order(frame)
    for condition in dict.fromkeys(frame["condition"].astype(str)):
        rows_c = frame[frame["condition"] == condition]
        present = [a for a in agents if (rows_c["agent"] == a).any()]
        cubes = {a: _cell_matrices(rows_c, a) for a in present}
        algos = rows_c.groupby("agent")["algorithm"].first()
        for x, y in combinations(present, 2):
            (cx, ex), (cy, ey) = cubes[x], cubes[y]
            common = np.intersect1d(ex, ey)
            if common.size == 0 or cx.shape[0] != cy.shape[0]:
                continue
            cx = cx[..., np.searchsorted(ex, common)]
            cy = cy[..., np.searchsorted(ey, common)]
            keep = ~(np.isnan(cx).any(axis=(0, 1)) | np.isnan(cy).any(axis=(0, 1)))
            cx, cy = cx[..., keep], cy[..., keep]
            n_levels, n_eps = cx.shape[0], cx.shape[2]
            flat_x = cx.transpose(1, 0, 2).reshape(cx.shape[1], -1)
            flat_y = cy.transpose(1, 0, 2).reshape(cy.shape[1], -1)
            res = _pair_rows(
                x, y, flat_x, flat_y, is_one_design(algos[x]), is_one_design(algos[y]),
                cell_rng(seed, "poi", condition, x, y), reps,
            )  # fmt: skip
            res = res.assign(condition=condition, x=x, y=y, n_levels=n_levels, n_episodes=n_eps)
            rows.append(res)
    if not rows:
        return pd.DataFrame()
    table = pd.concat(rows, ignore_index=True)
    lead = ["condition", "x", "y", "statistic", "estimate", "low", "high", "p_value", "p_from"]
    table = table[lead + [c for c in table.columns if c not in lead]]
    families = [
        iv.holm_table(group.reset_index(), alpha).set_index("index")
        for _, group in table.groupby("statistic", sort=False)
    ]
    return pd.concat(families).sort_index().reset_index(drop=True)


def margins_table(margins: pd.DataFrame) -> pd.DataFrame:
    """Stability margins per agent: the mean over its seeds (classical designs repeat exactly)."""
    if margins.empty:
        return margins
    grouped = margins.groupby("agent", sort=False)
    out = grouped.mean(numeric_only=True).drop(columns="train_seed")
    out.insert(0, "n_seeds", grouped.size())
    return out.reset_index()


def failure_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Share of nominal episodes ending in each failure reason, per agent ('' is success)."""
    nominal = episodes[episodes["condition"] == NOMINAL]
    reason = nominal["failure"].replace("", "success")
    counts = pd.crosstab(nominal["agent"], reason, normalize="index")
    counts = counts.reindex(agent_order(nominal))
    counts.insert(0, "n_episodes", nominal.groupby("agent").size())
    return counts.reset_index()


NOT_RECORDED: dict[str, object] = {
    "estimate": np.nan, "low": np.nan, "high": np.nan, "kind": "not recorded",
    "text": "not recorded", "ci_over": "", "n_seeds": 0, "n_episodes": 0,
}  # fmt: skip
"""A behaviour metric the env does not record (NaN in every episode)."""


def behaviour_table(
    episodes: pd.DataFrame,
    condition: str = NOMINAL,
    reps: int = stats.DEFAULT_REPS,
    seed: int = 0,
    competent: set[tuple[str, int]] | None = None,
) -> pd.DataFrame:
    """Behaviour metrics (RMS x, x_dot, theta, theta_dot, effort) per agent in one condition.

    Long format: one row per agent x metric: the mean of the seeds' episode means and the
    interval a report prints (``text``, ``kind``): :func:`intervals.seed_interval` over seeds (a
    t-interval, or a label such as the seed range below 5 seeds), :func:`intervals.
    episode_interval` over the episodes of a deterministic design (``ci_over == "episodes"``).
    ``competent``: the (agent, train_seed) pairs to keep (None keeps every seed). A metric the
    env does not record (NaN in every row) gives NaN and ``kind == "not recorded"``; NaN episodes
    of a recorded metric are missing, not zero. For a swept condition all levels pool.
    """
    rows = []
    frame = episodes[episodes["condition"] == condition]
    if competent is not None:
        pairs = list(zip(frame["agent"].astype(str), frame["train_seed"].astype(int), strict=True))
        frame = frame[[p in competent for p in pairs]]
    for agent in agent_order(frame):
        mine = frame[frame["agent"] == agent]
        algorithm = str(mine["algorithm"].iloc[0])
        mine = mine.assign(episode=mine.groupby("train_seed").cumcount())
        for metric in BEHAVIOUR:
            wide = mine.pivot_table(
                index="train_seed", columns="episode", values=metric, aggfunc="mean", dropna=False
            ).dropna(axis=0, how="all")
            values = wide.to_numpy(dtype=float)
            res: dict[str, object]
            if values.size == 0 or np.isnan(values).all():
                res = dict(NOT_RECORDED)
            elif is_one_design(algorithm) and np.isfinite(values[0]).sum() >= 2:
                res = iv.episode_interval(values[0])
            elif values.shape[0] == 1:
                res = _one_seed(values, iv.fmt_value)
                res.update(ci_over="seeds", n_seeds=1, n_episodes=int(np.isfinite(values).sum()))
            else:
                rng = cell_rng(seed, "behaviour", condition, agent, metric)
                res = iv.seed_interval(values, rng, reps=reps)
            rows.append(
                {
                    "agent": agent,
                    "algorithm": algorithm,
                    "condition": condition,
                    "metric": metric,
                    "mean": float(res["estimate"]),
                    "low": float(res["low"]),
                    "high": float(res["high"]),
                    "text": res["text"],
                    "kind": res["kind"],
                    "ci_over": res["ci_over"],
                    "n_seeds": int(res["n_seeds"]),
                    "n_episodes": int(res["n_episodes"]),
                }
            )
    return pd.DataFrame(rows)
