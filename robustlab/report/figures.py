"""Report figures: pure functions of result frames returning a matplotlib ``Figure``.

Nothing here saves a file or touches pyplot's global state: figures are built with
``matplotlib.figure.Figure`` under a local seaborn style, and every title states its sample size.
Intervals are computed by :mod:`robustlab.report.stats`, not by seaborn's own bootstrap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd
import seaborn as sns
from matplotlib.figure import Figure
from scipy import stats as sps

from robustlab.agents import is_classical
from robustlab.report.tables import BEHAVIOUR

STYLE = "whitegrid"
DELAY_FACTORS = {"steps", "delay", "delay_steps"}
DELAY_PERTURBATIONS = ("delay", "latency")
GAIN_FACTORS = {"gain", "scale", "force_scale", "action_scale", "actuator_gain"}
METRIC_LABELS = {
    "rms_x": "RMS cart position (m)",
    "rms_x_dot": "RMS cart velocity (m/s)",
    "rms_theta": "RMS pole angle (rad)",
    "rms_theta_dot": "RMS pole rate (rad/s)",
    "effort": "RMS force (N)",
}


def agent_palette(agents: list[str], algorithms: Mapping[str, str] | None = None) -> dict:
    """One colour per agent, stable across figures; classical controllers in black and grey."""
    algorithms = algorithms or {}
    learned = [a for a in agents if not is_classical(algorithms.get(a, ""))]
    name = "colorblind" if len(learned) <= 10 else "husl"  # colorblind has ten colours
    colours = dict(zip(learned, sns.color_palette(name, max(len(learned), 1)), strict=False))
    greys = iter(["black", "dimgray", "gray", "darkgray"])
    for a in agents:
        if a not in colours:
            colours[a] = next(greys, "gray")
    return colours


def _palette(frame: pd.DataFrame) -> dict:
    """The default palette for a frame with ``agent`` (and maybe ``algorithm``) columns."""
    agents = list(dict.fromkeys(frame["agent"].astype(str)))
    algos = {}
    if "algorithm" in frame:
        algos = dict(zip(frame["agent"].astype(str), frame["algorithm"].astype(str), strict=True))
    return agent_palette(agents, algos)


def sample_size(n_seeds: pd.Series, n_episodes: pd.Series) -> str:
    """``"3 seeds × 20 episodes"`` (per seed), or a range when agents differ."""
    seeds = pd.Series(n_seeds).astype(int)
    per_seed = (pd.Series(n_episodes).to_numpy() / seeds.to_numpy()).round().astype(int)

    def span(values) -> str:
        lo, hi = int(np.min(values)), int(np.max(values))
        return f"{lo}" if lo == hi else f"{lo}–{hi}"

    s, e = span(seeds), span(per_seed)
    return f"n = {s} seed{'s' if s != '1' else ''} × {e} episodes"


def _new_figure(ncols: int = 1, nrows: int = 1, width: float = 6.0, height: float = 4.0):
    fig = Figure(figsize=(width * ncols, height * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _err(centre, low, high) -> np.ndarray:
    """Error-bar lengths; rounding can put a degenerate interval a hair past its estimate."""
    c, lo, hi = (np.asarray(v, dtype=float) for v in (centre, low, high))
    return np.clip(np.vstack([c - lo, hi - c]), 0, None)


def _dash(algorithm: str) -> str:
    return "--" if is_classical(algorithm) else "-"


def _seed_band(on_grid: np.ndarray, min_seeds: int = 5) -> tuple[np.ndarray, np.ndarray, str]:
    """Pointwise band over seeds of ``(n_seeds, n_points)``: a 95% t-interval of the mean from
    ``min_seeds`` seeds (the interval the report's coverage study chose), else the seeds' range."""
    n = on_grid.shape[0]
    if n < min_seeds:
        return on_grid.min(axis=0), on_grid.max(axis=0), f"range over {n} seeds"
    half = sps.t.ppf(0.975, n - 1) * on_grid.std(axis=0, ddof=1) / np.sqrt(n)
    mean = on_grid.mean(axis=0)
    return mean - half, mean + half, "95% t-interval over seeds"


def _on_grid(curves: pd.DataFrame, x: str, points: int, smooth: int | None):
    """Each seed's smoothed returns and their interpolation onto a grid every seed reached."""
    grids, series = [], []
    for _, one in curves.sort_values(["episode"]).groupby("train_seed", sort=True):
        window = smooth or max(1, len(one) // 100)
        series.append(one["return"].rolling(window, min_periods=1).mean().to_numpy())
        grids.append(one[x].to_numpy(dtype=float))
    grid = np.linspace(max(g[0] for g in grids), min(g[-1] for g in grids), points)
    on_grid = np.vstack([np.interp(grid, g, y) for g, y in zip(grids, series, strict=True)])
    return grids, series, grid, on_grid


def learning_curve_figure(
    curves: pd.DataFrame,
    x: str = "timesteps",
    points: int = 200,
    smooth: int | None = None,
    colour=None,
    palette: Mapping | None = None,
) -> Figure:
    """Learning curves against environment steps (default) or training episodes.

    ``curves``: rows of ``curves.parquet``; ``x``: ``"timesteps"`` (every algorithm's curve has
    it: one axis for all agents) or ``"episode"``. Each seed's returns are smoothed with a
    trailing mean over ``smooth`` episodes (default 1% of its episodes, at least 1) and
    interpolated onto a grid of ``points`` values that every seed of the agent reached. One
    agent: each seed a thin line, the mean over seeds bold, with a band (:func:`_seed_band`: a
    95% t-interval over seeds from 5 seeds, else the seeds' range). Several agents: each agent's
    mean and band on the same axis, coloured by ``palette``.
    """
    agents = list(dict.fromkeys(curves["agent"].astype(str)))
    palette = dict(palette or _palette(curves))
    with sns.axes_style(STYLE):
        fig, axes = _new_figure(width=7.0 if len(agents) == 1 else 8.0)
        ax = axes[0, 0]
        seeds = []
        for agent in agents:
            mine = curves[curves["agent"] == agent]
            c = colour if (colour is not None and len(agents) == 1) else palette.get(agent)
            grids, series, grid, on_grid = _on_grid(mine, x, points, smooth)
            seeds.append(len(series))
            # errorbar=None: several episodes can end at one step count (one log row per env of
            # a batched trainer), and seaborn would draw a bootstrap band over them from an
            # unseeded generator, a figure that changes from one build to the next
            if len(agents) == 1:
                for xs, y in zip(grids, series, strict=True):
                    sns.lineplot(
                        x=xs, y=y, ax=ax, color=c, alpha=0.35, linewidth=0.8, errorbar=None
                    )
            label = "mean over seeds" if len(agents) == 1 else agent
            sns.lineplot(
                x=grid, y=on_grid.mean(axis=0), ax=ax, color=c, linewidth=2.2, label=label,
                errorbar=None,
            )  # fmt: skip
            if len(series) > 1:
                lo, hi, what = _seed_band(on_grid)
                ax.fill_between(
                    grid, lo, hi, color=c, alpha=0.2, label=what if len(agents) == 1 else None
                )
        n = f"{min(seeds)}" if min(seeds) == max(seeds) else f"{min(seeds)}–{max(seeds)}"
        axis = "environment steps" if x == "timesteps" else "training episode"
        title = (
            f"{agents[0]}: learning curves ({n} seeds)"
            if len(agents) == 1
            else f"Learning curves of {len(agents)} agents against {axis} ({n} seeds each)"
        )
        ax.set(xlabel=axis, ylabel="training return", title=title)
        ax.legend(loc="lower right", fontsize=8 if len(agents) > 4 else None)
    return fig


def _margin_lines(ax, sweep: Mapping, margins: pd.DataFrame | None) -> list[str]:
    """Draw LQR/LQG margins that belong on this sweep's axis; return their captions.

    A delay sweep gets the continuous-phase delay margin (steps, or seconds on a ``seconds``
    factor) with the exact whole-step limit of the linear loop (``obs_delay``: the measurement
    one, otherwise the input one); a gain sweep the gain margins. Each agent's line has its own
    dash and its label its own row from the top, horizontal, so two agents never overlap.
    """
    if margins is None or margins.empty:
        return []
    full = str(sweep.get("factor", ""))
    factor = full.split(".")[-1]  # profiles and nested arguments: "obs_delay.steps"
    perturbation = f"{sweep.get('perturbation', '')} {sweep.get('name', '')} {full}"
    is_delay = (factor in DELAY_FACTORS or factor == "seconds") and any(
        p in perturbation for p in DELAY_PERTURBATIONS
    )
    where = "measurement" if "obs" in perturbation else "input"
    notes: list[str] = []
    low, high = ax.get_xlim()  # the swept range: a margin beyond it is named, not drawn
    for _, row in margins.iterrows():
        holds = row.get(f"{where}_delay_holds_steps") if is_delay else None
        if is_delay:
            key = "delay_margin_s" if factor == "seconds" else "delay_margin_steps"
            candidates = [("delay margin", row.get(key))]
        elif factor in GAIN_FACTORS or "gain" in factor:
            candidates = [
                ("gain margin", row.get("gain_margin")),
                ("lower gain margin", row.get("lower_gain_margin")),
            ]
        else:
            continue
        for what, value in candidates:
            if value is None or not math.isfinite(float(value)):
                continue
            value = float(value)
            label = f"{row['agent']} {what} {value:.4g}"
            if holds is not None and math.isfinite(float(holds)):
                label += f" (stable to {int(holds)} steps)"
            if not low <= value <= high:
                notes.append(f"{label}, beyond the swept range")
                continue
            drawn = sum(not n.endswith("beyond the swept range") for n in notes)
            dash = (":", "--", "-.", (0, (1, 3)))[drawn % 4]
            ax.axvline(value, color="crimson", linestyle=dash, linewidth=1.5)
            right_half = value > (low + high) / 2
            ax.annotate(
                label,
                (value, 0.97 - 0.08 * drawn),
                xycoords=("data", "axes fraction"),
                xytext=(-3 if right_half else 3, 0),
                textcoords="offset points",
                ha="right" if right_half else "left",
                va="top",
                fontsize=8,
                color="crimson",
                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.8, "lw": 0},
            )
            notes.append(label)
    return notes


def robustness_figure(
    summary: pd.DataFrame,
    sweep: Mapping,
    palette: Mapping[str, object] | None = None,
    margins: pd.DataFrame | None = None,
    labels: Mapping[str, str] | None = None,
) -> Figure:
    """Mean return and success rate against the swept level, one line per agent.

    ``summary``: rows of :func:`tables.cell_summary` for one one-factor sweep. Bars are the
    bootstrap 95% interval over seeds (return) and Wilson's interval (success). Classical
    controllers are dashed; analytic margins (``margins``: :func:`tables.margins_table`) that
    match the factor are drawn as dotted vertical lines. ``labels``: level -> profile name.
    """
    palette = palette or _palette(summary)
    with sns.axes_style(STYLE):
        fig, axes = _new_figure(ncols=2, width=5.5)
        for ax, (col, lo, hi, ylabel) in zip(
            axes[0],
            [
                ("mean", "mean_low", "mean_high", "mean return"),
                ("success_rate", "success_low", "success_high", "success rate"),
            ],
            strict=True,
        ):
            for agent, rows in summary.groupby("agent", sort=False):
                rows = rows.sort_values("level")
                algo = str(rows["algorithm"].iloc[0])
                ax.errorbar(
                    rows["level"],
                    rows[col],
                    yerr=_err(rows[col], rows[lo], rows[hi]),
                    color=palette[agent],
                    linestyle=_dash(algo),
                    marker="o",
                    markersize=4,
                    capsize=3,
                    label=f"{agent} (reference)" if is_classical(algo) else agent,
                )
            ax.set(xlabel=f"{sweep.get('factor', '')}", ylabel=ylabel)
            if col == "success_rate":
                ax.axhline(0.5, color="gray", linewidth=0.8, linestyle="--")
                ax.set_ylim(-0.03, 1.03)
            _margin_lines(ax, sweep, margins)
            _categorical_axis(ax, labels)
        axes[0, 0].legend(fontsize=8)
        fig.suptitle(
            f"{sweep['name']}: robustness ({sample_size(summary['n_seeds'], summary['n_episodes'])}"
            " per level; 95% intervals)"
        )
    return fig


def retained_figure(curves: pd.DataFrame, sweep: Mapping, palette=None, labels=None) -> Figure:
    """Mean return divided by the agent's nominal mean return, against the level.

    ``curves``: rows of the first frame of :func:`tables.sweep_analysis` for one sweep.
    """
    palette = palette or _palette(curves)
    with sns.axes_style(STYLE):
        fig, axes = _new_figure(width=6.5)
        ax = axes[0, 0]
        for agent, rows in curves.groupby("agent", sort=False):
            rows = rows.sort_values("level")
            sns.lineplot(
                data=rows, x="level", y="retained", ax=ax, color=palette[agent], marker="o",
                label=agent, errorbar=None,
            )  # fmt: skip
            ax.fill_between(
                rows["level"], rows["retained_low"], rows["retained_high"],
                color=palette[agent], alpha=0.15,
            )  # fmt: skip
        ax.axhline(1.0, color="gray", linewidth=0.8)
        _categorical_axis(ax, labels)
        n = sample_size(curves["n_seeds"], curves["n_episodes"])
        by = str(curves["normalised_by"].iloc[0]) if "normalised_by" in curves else "nominal"
        ax.set(
            xlabel=str(sweep.get("factor", "")),
            ylabel="return / " + ("nominal return" if by == "nominal" else f"return at {by}"),
            title=f"{sweep['name']}: share of nominal return kept\n({n} per level)",
        )
        ax.legend(fontsize=8)
    return fig


def heatmap_figure(summary: pd.DataFrame, sweep: Mapping, value: str = "mean") -> Figure:
    """Two-factor sweep: one annotated heatmap of ``value`` per agent (rows: factor_2)."""
    agents = list(dict.fromkeys(summary["agent"]))
    vmax = 1.0 if value == "success_rate" else float(summary[value].max())
    with sns.axes_style("white"):
        fig, axes = _new_figure(ncols=len(agents), width=3.6, height=3.4)
        for ax, agent in zip(axes[0], agents, strict=True):
            grid = summary[summary["agent"] == agent].pivot_table(
                index="level_2", columns="level", values=value
            )
            sns.heatmap(
                grid.sort_index(ascending=False), ax=ax, annot=True, fmt=".0f" if vmax > 5 else
                ".2f", vmin=0, vmax=vmax, cmap="viridis", cbar=ax is axes[0, -1],
                annot_kws={"fontsize": 8},
            )  # fmt: skip
            ax.set(title=agent, xlabel=str(sweep.get("factor", "")),
                   ylabel=str(sweep.get("factor_2", "")))  # fmt: skip
        n = sample_size(summary["n_seeds"], summary["n_episodes"])
        fig.suptitle(f"{sweep['name']}: {value.replace('_', ' ')} ({n} per cell)")
    return fig


def _categorical_axis(ax, labels: Mapping[str, str] | None) -> None:
    """Profile sweeps: tick every level with its profile's name."""
    if not labels:
        return
    ticks = sorted(int(k) for k in labels)
    ax.set_xticks(ticks, [labels[str(t)] for t in ticks], rotation=20)


def brackets_figure(
    brackets: pd.DataFrame,
    palette=None,
    level_labels: Mapping[str, Mapping[str, str]] | None = None,
) -> Figure:
    """Each competent seed's bracket: a segment from the last level that holds to the first
    that breaks, per agent (one row each, seeds stacked within it), per sweep or search.

    ``brackets``: rows of ``tables/breaking_points.csv`` (:mod:`robustlab.report.breaking`),
    competent seeds only. A seed that holds to the end of the range is a right-pointing
    triangle at its last level; one that breaks at nominal a cross at nominal. Only evaluated
    levels are drawn.
    """
    level_labels = level_labels or {}
    panels = list(dict.fromkeys(zip(brackets["search"], brackets["side"], strict=True)))
    palette = palette or _palette(brackets)
    agents = list(dict.fromkeys(brackets["agent"]))
    with sns.axes_style(STYLE):
        ncols = min(3, len(panels))
        nrows = math.ceil(len(panels) / ncols)
        fig, grid = _new_figure(ncols, nrows, width=4.4, height=1.2 + 0.55 * len(agents))
        axes = grid.ravel()
        for spare in axes[len(panels) :]:
            spare.set_axis_off()
        for ax, (name, side) in zip(axes, panels, strict=False):
            rows = brackets[(brackets["search"] == name) & (brackets["side"] == side)]
            mine_agents = list(dict.fromkeys(rows["agent"]))
            for i, agent in enumerate(mine_agents):
                seeds = rows[rows["agent"] == agent].reset_index(drop=True)
                colour = palette[agent]
                for j, r in seeds.iterrows():
                    y = i + (j - (len(seeds) - 1) / 2) * min(0.6 / max(len(seeds), 1), 0.15)
                    holds, breaks = r["holds"], r["breaks"]
                    if pd.isna(holds):
                        ax.scatter([r["nominal"]], [y], color=colour, marker="X", s=40)
                    elif pd.isna(breaks):
                        ax.scatter([holds], [y], color=colour, marker=">" if side == "high"
                                   else "<", s=40)  # fmt: skip
                    else:
                        ax.plot([holds, breaks], [y, y], color=colour, linewidth=2.5)
                        ax.scatter([holds], [y], color=colour, marker="o", s=14)
                        ax.scatter([breaks], [y], color=colour, marker="|", s=60)
            ax.set_yticks(range(len(mine_agents)), mine_agents)
            ax.set_ylim(len(mine_agents) - 0.5, -0.6)
            _categorical_axis(ax, level_labels.get(str(name)))
            where = "below nominal" if side == "low" else "above nominal"
            ax.set(xlabel=f"level ({where})", title=f"{name} ({rows['source'].iloc[0]})")
        fig.suptitle(
            "Breaking points per competent seed\nlast level that holds (dot) to first that "
            "breaks (tick); triangle: holds to the end; cross: breaks at nominal",
            fontsize=10,
        )
    return fig


def overview_figure(overview: pd.DataFrame) -> Figure:
    """Agents x sweeps heatmap of the share of nominal return kept (competent seeds),
    annotated with the share and the median breaking point."""
    agents = list(dict.fromkeys(overview["agent"]))
    sweeps = list(dict.fromkeys(overview["condition"]))
    kept = overview.pivot(index="agent", columns="condition", values="kept")
    kept = kept.reindex(index=agents, columns=sweeps)
    notes = overview.assign(
        note=[
            f"{100 * k:.0f}%\n{_short_bracket(b)}"
            for k, b in zip(overview["kept"], overview["bracket"], strict=True)
        ]
    ).pivot(index="agent", columns="condition", values="note")
    notes = notes.reindex(index=agents, columns=sweeps).fillna("")
    with sns.axes_style("white"):
        fig, axes = _new_figure(width=max(5.0, 2.8 * len(sweeps)), height=1.4 + 0.7 * len(agents))
        ax = axes[0, 0]
        sns.heatmap(
            kept, ax=ax, annot=notes.to_numpy(), fmt="", vmin=0, vmax=max(1.0, float(
            np.nanmax(kept.to_numpy()))), cmap="viridis", annot_kws={"fontsize": 7},
            cbar_kws={"label": "share of nominal return kept"},
        )  # fmt: skip
        ax.set(xlabel="", ylabel="")
        ax.set_title("Share of nominal kept and breaking point\n(competent seeds)", fontsize=10)
    return fig


def _short_bracket(text: str) -> str:
    """A bracket sentence without its parenthesis, for a heatmap cell."""
    short = str(text).split(" (")[0].replace("; ", "\n").replace(" at ", " ")
    return short.replace(", the end of the range", " to the end").replace(", the last", " to the")


def behaviour_figure(behaviour: pd.DataFrame, failures: pd.DataFrame, palette=None) -> Figure:
    """Behaviour metrics per agent (means with 95% intervals over seeds) and failure reasons.

    ``behaviour``: :func:`tables.behaviour_table`; ``failures``: :func:`tables.failure_table`.
    """
    metrics = [m for m in BEHAVIOUR if m != "rms_theta_dot"]
    agents = list(dict.fromkeys(behaviour["agent"]))
    palette = palette or _palette(behaviour)
    with sns.axes_style(STYLE):
        fig, grid = _new_figure(ncols=3, nrows=2, width=4.0, height=0.9 + 0.4 * len(agents))
        axes = grid.reshape(1, -1)
        for ax, metric in zip(axes[0], metrics, strict=False):
            rows = behaviour[behaviour["metric"] == metric].set_index("agent").reindex(agents)
            sns.barplot(
                x=rows["mean"].to_numpy(), y=agents, hue=agents, palette=palette, ax=ax,
                errorbar=None, legend=False, orient="h",
            )  # fmt: skip
            ax.errorbar(
                rows["mean"], range(len(agents)), fmt="none", ecolor="black", capsize=3,
                xerr=_err(rows["mean"], rows["low"], rows["high"]),
            )  # fmt: skip
            ax.set(xlabel=METRIC_LABELS[metric], ylabel="")
        ax = axes[0, len(metrics)]
        for spare in axes[0, len(metrics) + 1 :]:
            spare.set_axis_off()
        shares = failures.set_index("agent").drop(columns="n_episodes").reindex(agents)
        left = np.zeros(len(agents))
        reasons = sns.color_palette("Set2", len(shares.columns))
        for colour, reason in zip(reasons, shares.columns, strict=True):
            values = shares[reason].fillna(0).to_numpy()
            ax.barh(agents, values, left=left, color=colour, label=reason)
            left += values
        ax.invert_yaxis()
        ax.set(xlabel="share of episodes", xlim=(0, 1), title="how episodes end")
        ax.legend(fontsize=7, loc="lower right")
        condition = str(behaviour["condition"].iloc[0])
        n = sample_size(behaviour["n_seeds"], behaviour["n_episodes"])
        fig.suptitle(f"Behaviour in condition '{condition}' ({n}; 95% intervals over seeds)")
    return fig
