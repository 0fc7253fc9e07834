"""Reproduction against a single run: where a published one-run number falls among our seeds.

The lab trained and tested one model per variant, so each of its numbers is one draw from the
distribution of training runs, not a mean. The question a reproduction answers is whether one
new run of ours could plausibly score it: a prediction interval for one new run from our per-seed
test means, next to those means and the share of seeds at or above the reference.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy import stats as sps

from robustlab.agents import ALGORITHMS
from robustlab.envs.registration import ENV_IDS, MAX_EPISODE_STEPS
from robustlab.report.intervals import CONFIDENCE, MIN_SEEDS, fmt_value
from robustlab.results import NOMINAL, SWEEP

UNINFORMATIVE_SHARE = 0.5
"""A prediction interval wider than this share of the metric's range cannot tell a typical run
from an atypical one: its verdict is "uninformative"."""
VERDICTS = ("consistent", "inconsistent", "uninformative")
"""Every verdict :func:`verdict` gives."""

COLUMNS = [
    "agent",
    "algorithm",
    "setting",
    "reference_mean",
    "reference_std",
    "reference_episodes",
    "reference_source",
    "train_seeds",
    "seed_means",
    "n_seeds",
    "n_episodes",
    "mean",
    "seed_sd",
    "seed_min",
    "seed_max",
    "n_at_or_above",
    "share_at_or_above",
    "pi_confidence",
    "pi_low",
    "pi_high",
    "pi_width",
    "pi_method",
    "metric_low",
    "metric_high",
    "reference_inside",
    "verdict",
    "verdict_reason",
]
"""The columns of ``tables/reproduction.csv``, in order."""
SETTING_COLUMNS = [
    "setting",
    "agents",
    "n_references",
    "family_confidence",
    "member_confidence",
    "n_consistent",
    "n_inconsistent",
    "n_uninformative",
    "consistent",
    "inconsistent",
    "uninformative",
    "member_intervals",
    "joint_verdict",
]
"""The columns of ``tables/reproduction_settings.csv``, in order."""


def return_range(env: Mapping[str, Any] | None) -> tuple[float, float] | None:
    """The range of an episode's return on ``env`` (a spec's ``env`` table), or None if unknown.

    robustlab's cart-poles pay +1 per step until termination or the time limit, so a return lies
    in ``[0, max_episode_steps]`` (500 unless the spec sets ``max_episode_steps``). For any other
    id robustlab does not know the reward's bounds and returns None.
    """
    env = dict(env or {})
    env_id = env.get("id") or "robustlab/ContinuousCartPole-v1"
    if env_id not in ENV_IDS:
        return None
    steps = env.get("max_episode_steps") or MAX_EPISODE_STEPS
    return 0.0, float(steps)


def prediction_interval(
    seed_means: npt.ArrayLike,
    bounds: tuple[float, float] | None = None,
    confidence: float = CONFIDENCE,
    min_seeds: int = MIN_SEEDS,
) -> dict[str, Any]:
    """A ``confidence`` prediction interval for the test mean of ONE new training run.

    ``seed_means``: ``(n_seeds,)``, each seed's mean over its test episodes. With ``n >=
    min_seeds`` it is Student's ``mean ± t_{n-1} · s · sqrt(1 + 1/n)`` (``s`` the seeds' standard
    deviation, ddof 1), clipped to ``bounds`` (the metric's range, e.g. ``(0, 500)`` for
    cart-pole returns). Below ``min_seeds`` it is not computed (``low``/``high`` NaN) and
    ``text`` gives the seeds' range instead.

    Why this interval: a new run's seed mean ``Y`` and our ``n`` seed means are draws from one
    distribution; if it is normal, ``(Y - mean) / (s · sqrt(1 + 1/n))`` follows ``t_{n-1}`` exactly,
    so the interval has its nominal coverage at any ``n``. The distribution-free alternative,
    the seeds' range ``[min, max]``, contains a new run with probability ``(n - 1) / (n + 1)``
    only: 67% at 5 seeds, 82% at 10; a 95% distribution-free interval needs 39 seeds. Clipping to
    the metric's range loses no coverage (a new run lies in it anyway) and is why a bimodal
    population (seeds at 500 and seeds near 100) gives an interval over the whole range rather
    than past 500. Below 5 seeds the t quantile explodes (4.30 at 3 seeds) and the seeds cannot
    show whether the normal model fits: the seed range is printed, labelled, with its
    distribution-free coverage ``(n - 1) / (n + 1)``. An interval on the mean (the report's
    95% CI) is the wrong yardstick: it shrinks like ``1/sqrt(n)`` while a single run's spread
    does not (REVIEW finding 3).

    Returns ``{kind: "interval" | "seed range", low, high, width, text, method, n_seeds}``.

    >>> r = prediction_interval([304.82, 500.0, 430.18, 106.25, 500.0], bounds=(0, 500))
    >>> r["text"], round(r["width"])
    ('[0, 500]', 500)
    """
    x = np.asarray(seed_means, dtype=float)
    if x.ndim != 1 or x.size == 0 or not np.isfinite(x).all():
        raise ValueError(f"seed_means must be a non-empty 1-d array of finite values, got {x!r}")
    n = x.size
    lo, hi = fmt_value(float(x.min())), fmt_value(float(x.max()))
    if n < min_seeds:
        if n == 1:
            seen = f"one seed, at {lo}"
        elif np.all(x == x[0]):
            seen = f"all {n} seeds at {lo}"
        else:
            cover = (n - 1) / (n + 1)
            seen = (
                f"the seed range [{lo}, {hi}] ({n} seeds; a new run falls inside with "
                f"probability {cover:.0%} if runs are exchangeable)"
            )
        return {
            "kind": "seed range",
            "low": float("nan"),
            "high": float("nan"),
            "width": float("nan"),
            "text": f"below {min_seeds} seeds: {seen}",
            "method": "seed range (too few seeds for a prediction interval)",
            "n_seeds": n,
        }
    low, high = _t_prediction(x, 1.0, bounds, confidence)
    return _interval_result(
        low,
        high,
        f"[{fmt_value(low)}, {fmt_value(high)}]",
        f"{confidence:.0%} t prediction interval for one new run over {n} seed means"
        + (f", clipped to [{fmt_value(bounds[0])}, {fmt_value(bounds[1])}]" if bounds else ""),
        n,
    )


def _t_prediction(
    x: np.ndarray, new_weight: float, bounds: tuple[float, float] | None, confidence: float
) -> tuple[float, float]:
    """``mean ± t_{k-1} · s · sqrt(new_weight + 1/k)`` over the ``k`` values ``x``, clipped to
    ``bounds``: a prediction for a new value (``new_weight`` 1) or a new mean of ``m`` values
    (``new_weight`` 1/m)."""
    k = x.size
    half = sps.t.ppf(0.5 + confidence / 2, k - 1) * x.std(ddof=1) * np.sqrt(new_weight + 1 / k)
    low, high = float(x.mean() - half), float(x.mean() + half)
    if bounds is not None:
        low, high = max(low, float(bounds[0])), min(high, float(bounds[1]))
    return low, high


def _interval_result(low: float, high: float, text: str, method: str, n_seeds: int) -> dict:
    return {
        "kind": "interval",
        "low": low,
        "high": high,
        "width": high - low,
        "text": text,
        "method": method,
        "n_seeds": n_seeds,
    }


def episode_prediction_interval(
    episodes: npt.ArrayLike,
    new_episodes: int,
    bounds: tuple[float, float] | None = None,
    confidence: float = CONFIDENCE,
) -> dict[str, Any]:
    """A deterministic design's prediction interval for a new test of ``new_episodes`` episodes.

    The design is the same whatever the seed (LQR, LQG: DESIGN decision 9), so a new "run" is the
    same controller tested on fresh episodes: ``mean ± t_{k-1} · s · sqrt(1/new_episodes + 1/k)``
    over our ``k`` episodes, clipped to ``bounds``. All episodes equal gives a zero-width
    interval at that value.
    """
    x = np.asarray(episodes, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 2 or new_episodes < 1:
        raise ValueError(
            f"episodes: a prediction over episodes needs at least 2 episodes and new_episodes "
            f">= 1, got {x.size} and {new_episodes}"
        )
    low, high = _t_prediction(x, 1 / new_episodes, bounds, confidence)
    return _interval_result(
        low,
        high,
        f"[{fmt_value(low)}, {fmt_value(high)}] over episodes",
        f"{confidence:.0%} t prediction interval for a new {new_episodes}-episode test of the "
        f"one design, over {x.size} episodes",
        1,
    )


def verdict(
    reference: float,
    interval: Mapping[str, Any],
    bounds: tuple[float, float] | None,
    uninformative_share: float = UNINFORMATIVE_SHARE,
) -> tuple[str, str]:
    """``(verdict, reason)`` for a reference value against :func:`prediction_interval`'s result.

    "uninformative" when the interval covers more than ``uninformative_share`` of ``bounds``
    (checked first: such an interval holds almost any value) or could not be computed (below 5
    seeds); else "consistent" when the reference lies inside it, "inconsistent" otherwise.
    Without ``bounds`` (a metric whose range is unknown) width is never judged.
    """
    if interval["kind"] != "interval":
        return "uninformative", str(interval["text"])
    low, high, width = float(interval["low"]), float(interval["high"]), float(interval["width"])
    where = f"the reference {reference:g}"
    if bounds is not None:
        span = float(bounds[1]) - float(bounds[0])
        if span > 0 and width > uninformative_share * span:
            return "uninformative", (
                f"the prediction interval [{fmt_value(low)}, {fmt_value(high)}] covers "
                f"{width / span:.0%} of the metric's range [{fmt_value(bounds[0])}, "
                f"{fmt_value(bounds[1])}] (more than {uninformative_share:.0%}): one new run could "
                f"score almost anything; {where} lies "
                + ("inside it" if low - 1e-9 <= reference <= high + 1e-9 else "outside it")
            )
    if low - 1e-9 <= reference <= high + 1e-9:
        return "consistent", f"{where} lies inside the prediction interval for one new run"
    side = "below" if reference < low else "above"
    return "inconsistent", f"{where} lies {side} the prediction interval for one new run"


def _nominal_seed_means(rows: pd.DataFrame) -> pd.Series:
    return rows.groupby("train_seed")["return"].mean().sort_index()


def reproduction_table(
    episodes: pd.DataFrame,
    agents: Sequence[Mapping[str, Any]],
    study_env: Mapping[str, Any] | None = None,
    confidence: float = CONFIDENCE,
) -> pd.DataFrame:
    """Every declared reference value against a prediction interval for one new run of ours.

    ``episodes``: the run's episode rows; ``agents``: the spec's agent tables (those with a
    ``reference`` are reported, competent or not: reproducing a weak result is the point);
    ``study_env``: the spec's ``env`` table, for the metric's range (an agent's own ``env``
    wins). A learned agent's uncertainty is over its training seeds (:func:`prediction_interval`
    on the per-seed nominal test means); a deterministic design's is over its test episodes
    (:func:`episode_prediction_interval`, for a test of the reference's ``episodes``, else ours).
    Columns: :data:`COLUMNS`; ``seed_means`` lists the per-seed test means in ``train_seeds``
    order, separated by "; "; ``setting`` is the reference's ``setting`` ("" if none).
    """
    nominal = _nominal_rows(episodes)
    rows = []
    for spec in agents:
        mine = nominal[nominal["agent"] == spec["name"]]
        if spec.get("reference") and not mine.empty:
            rows.append(_reference_row(spec, mine, study_env, confidence))
    return pd.DataFrame(rows, columns=COLUMNS)


def _nominal_rows(episodes: pd.DataFrame) -> pd.DataFrame:
    nominal = episodes[episodes["condition"] == NOMINAL]
    if "kind" in nominal.columns:
        nominal = nominal[nominal["kind"] == SWEEP]
    return nominal


def _reference_row(
    spec: Mapping[str, Any],
    mine: pd.DataFrame,
    study_env: Mapping[str, Any] | None,
    confidence: float,
) -> dict[str, Any]:
    """One agent's row of :func:`reproduction_table` (``mine``: its nominal episode rows)."""
    ref = spec["reference"]
    algo = str(spec.get("algo") or mine["algorithm"].iloc[0])
    bounds = return_range(spec.get("env") or study_env)
    means = _nominal_seed_means(mine)
    ref_mean = float(ref["return_mean"])
    entry = ALGORITHMS.get(algo)
    if entry is not None and entry.deterministic_in_seed:
        one = mine[mine["train_seed"] == means.index[0]]["return"].to_numpy()
        new = int(ref.get("episodes") or one.size)
        interval = episode_prediction_interval(one, new, bounds, confidence)
    else:
        interval = prediction_interval(means.to_numpy(), bounds, confidence)
    word, reason = verdict(ref_mean, interval, bounds)
    at_or_above = int((means.to_numpy() >= ref_mean - 1e-9).sum())
    inside = interval["kind"] == "interval" and (
        interval["low"] - 1e-9 <= ref_mean <= interval["high"] + 1e-9
    )
    return {
        "agent": spec["name"],
        "algorithm": algo,
        "setting": ref.get("setting") or "",
        "reference_mean": ref_mean,
        "reference_std": ref.get("return_std"),
        "reference_episodes": ref.get("episodes"),
        "reference_source": ref.get("source", ""),
        "train_seeds": "; ".join(str(int(s)) for s in means.index),
        "seed_means": "; ".join(fmt_value(round(float(v), 2)) for v in means),
        "n_seeds": int(means.size),
        "n_episodes": len(mine),
        "mean": float(means.mean()),
        "seed_sd": float(means.std(ddof=1)) if means.size > 1 else float("nan"),
        "seed_min": float(means.min()),
        "seed_max": float(means.max()),
        "n_at_or_above": at_or_above,
        "share_at_or_above": at_or_above / means.size,
        "pi_confidence": confidence,
        "pi_low": interval["low"],
        "pi_high": interval["high"],
        "pi_width": interval["width"],
        "pi_method": interval["method"],
        "metric_low": bounds[0] if bounds else float("nan"),
        "metric_high": bounds[1] if bounds else float("nan"),
        "reference_inside": bool(inside),
        "verdict": word,
        "verdict_reason": reason,
    }


def joint_verdict(verdicts: Sequence[str]) -> str:
    """One verdict for a setting from its references' verdicts: "inconsistent" if any is,
    else "consistent" if all are, else "uninformative" (some could not be judged)."""
    if not verdicts:
        raise ValueError("joint_verdict needs at least one verdict")
    if "inconsistent" in verdicts:
        return "inconsistent"
    return "consistent" if all(v == "consistent" for v in verdicts) else "uninformative"


def setting_table(
    episodes: pd.DataFrame,
    agents: Sequence[Mapping[str, Any]],
    study_env: Mapping[str, Any] | None = None,
    family_confidence: float = CONFIDENCE,
) -> pd.DataFrame:
    """One joint verdict per setting: the references that name the same ``setting`` together.

    A setting (one reading of a published protocol, say) is consistent with the publication when
    every one of its ``k`` references is. Judging ``k`` references each at 95% would call a
    faithful setting inconsistent with probability up to ``1 - 0.95^k`` (23% at ``k`` = 5), so
    each reference is judged here against a prediction interval at ``1 - (1 -
    family_confidence) / k`` (Bonferroni): the chance that a setting which reproduces all its
    references is called inconsistent is then at most ``1 - family_confidence``. Joint verdict:
    :func:`joint_verdict` of the members' verdicts at that level. Columns:
    :data:`SETTING_COLUMNS`. Empty when no reference names a setting.
    """
    nominal = _nominal_rows(episodes)
    members: dict[str, list[tuple[Mapping[str, Any], pd.DataFrame]]] = {}
    for spec in agents:
        setting = (spec.get("reference") or {}).get("setting")
        mine = nominal[nominal["agent"] == spec["name"]]
        if setting and not mine.empty:
            members.setdefault(str(setting), []).append((spec, mine))
    rows = []
    for setting, group in members.items():
        k = len(group)
        level = 1 - (1 - family_confidence) / k
        judged = [_reference_row(spec, mine, study_env, level) for spec, mine in group]
        words = [r["verdict"] for r in judged]
        word = joint_verdict(words)
        rows.append(
            {
                "setting": setting,
                "agents": "; ".join(r["agent"] for r in judged),
                "n_references": k,
                "family_confidence": family_confidence,
                "member_confidence": level,
                "n_consistent": words.count("consistent"),
                "n_inconsistent": words.count("inconsistent"),
                "n_uninformative": words.count("uninformative"),
                "consistent": _agents_with(judged, "consistent"),
                "inconsistent": _agents_with(judged, "inconsistent"),
                "uninformative": _agents_with(judged, "uninformative"),
                "member_intervals": "; ".join(
                    f"{r['agent']} {_interval_text(pd.Series(r))}" for r in judged
                ),
                "joint_verdict": word,
            }
        )
    return pd.DataFrame(rows, columns=SETTING_COLUMNS)


def _agents_with(rows: Sequence[Mapping[str, Any]], verdict_word: str) -> str:
    """The agents of ``rows`` (:func:`reproduction_table`'s rows) with this verdict, joined."""
    return "; ".join(r["agent"] for r in rows if r["verdict"] == verdict_word)


def _interval_text(r: Any) -> str:
    if np.isnan(r.pi_low):
        return str(r.verdict_reason)
    return f"[{fmt_value(r.pi_low)}, {fmt_value(r.pi_high)}] (width {fmt_value(r.pi_width)})"


def reproduction_display(table: pd.DataFrame) -> pd.DataFrame:
    """The reproduction table as the report prints it (one row per declared reference)."""

    def ref(r: Any) -> str:
        std = r.reference_std
        has_std = std is not None and pd.notna(std)
        return f"{r.reference_mean:g}" + (f" ± {std:g}" if has_std else "")

    return pd.DataFrame(
        {
            "agent": table["agent"],
            "reference (one run)": [ref(r) for r in table.itertuples()],
            "source": table["reference_source"],
            "our per-seed test means": table["seed_means"],
            "seeds at or above the reference": [
                f"{r.n_at_or_above} of {r.n_seeds}" for r in table.itertuples()
            ],
            "95% prediction interval for one new run": [
                _interval_text(r) for r in table.itertuples()
            ],
            "verdict": table["verdict"],
            "n": [
                f"{r.n_seeds} seed{'s' if r.n_seeds != 1 else ''} × "
                f"{round(r.n_episodes / max(r.n_seeds, 1))} episodes"
                for r in table.itertuples()
            ],
        }
    )


def reproduction_lines(table: pd.DataFrame) -> list[str]:
    """One sentence per declared reference: our seeds, where the reference falls, the verdict."""
    out = []
    for r in table.itertuples():
        seeds = f"{r.n_seeds} seed{'s' if r.n_seeds != 1 else ''}"
        text = (
            f"{r.agent}: the reference is a single run at {r.reference_mean:g}; our "
            f"{seeds}' test means are {r.seed_means} (range {fmt_value(r.seed_min)} to "
            f"{fmt_value(r.seed_max)}), {r.n_at_or_above} of {r.n_seeds} at or above it. "
        )
        if not np.isnan(r.pi_low):
            text += f"One new run would score in {_interval_text(r)} with 95% probability. "
        out.append(text + f"Verdict: {r.verdict} ({r.verdict_reason}).")
    return out


def reproduction_finding(table: pd.DataFrame) -> list[str]:
    """The summary's sentence: how many single-run references each verdict got."""
    if table.empty:
        return []
    parts = []
    for word in VERDICTS:
        names = list(table.loc[table["verdict"] == word, "agent"])
        if names:
            parts.append(f"{word} for {len(names)} ({', '.join(names)})")
    n = len(table)
    return [
        f"Reproduction of {n} single-run reference value{'s' if n != 1 else ''} against a 95% "
        "prediction interval for one new run of ours: " + "; ".join(parts) + " (an interval "
        f"over more than {UNINFORMATIVE_SHARE:.0%} of the return range is uninformative)."
    ]


def setting_display(table: pd.DataFrame) -> pd.DataFrame:
    """The per-setting table as the report prints it (one row per setting)."""
    return pd.DataFrame(
        {
            "setting": table["setting"],
            "references": table["n_references"],
            "each judged at": [f"{c:.0%}" for c in table["member_confidence"]],
            "consistent": table["n_consistent"],
            "inconsistent": [
                f"{r.n_inconsistent}" + (f" ({r.inconsistent})" if r.inconsistent else "")
                for r in table.itertuples()
            ],
            "uninformative": [
                f"{r.n_uninformative}" + (f" ({r.uninformative})" if r.uninformative else "")
                for r in table.itertuples()
            ],
            "joint verdict": table["joint_verdict"],
        }
    )


def setting_finding(table: pd.DataFrame) -> list[str]:
    """The summary's sentence: which settings are consistent with all their references."""
    if table.empty:
        return []
    parts = []
    for word in VERDICTS:
        names = list(table.loc[table["joint_verdict"] == word, "setting"])
        if names:
            parts.append(f"{word}: {', '.join(names)}")
    family = float(table["family_confidence"].iloc[0])
    return [
        f"One joint verdict per setting ({len(table)} setting{'s' if len(table) != 1 else ''}; "
        "a setting is consistent when "
        f"all its references are, each judged at the Bonferroni level for {family:.0%} over the "
        "setting): " + "; ".join(parts) + "."
    ]
