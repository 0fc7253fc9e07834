"""Figures are pure: they return a drawn Figure with its sample size, and write nothing."""

from __future__ import annotations

import re

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from robustlab.report import figures, tables
from robustlab.report.load import read_run


def pixels(fig: Figure) -> np.ndarray:
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3]


def assert_is_plot(fig: Figure) -> None:
    img = pixels(fig)
    colours = np.unique(img.reshape(-1, 3)[::17], axis=0)
    assert len(colours) > 20, "the figure looks empty"


def titles(fig: Figure) -> str:
    parts = [fig.get_suptitle()] + [ax.get_title() for ax in fig.axes]
    return " ".join(parts)


@pytest.fixture(scope="module")
def frames(run_dir):
    run = read_run(run_dir)
    cells = tables.cell_summary(run.episodes, reps=100)
    retained, rob = tables.sweep_analysis(run.episodes, run.sweeps, reps=100)
    sweeps = {s["name"]: s for s in run.sweeps}
    return run, cells, retained, rob, sweeps


def test_figures_leave_pyplot_alone(frames):
    run = frames[0]
    before = plt.get_fignums()
    figures.learning_curve_figure(run.curves[run.curves["agent"] == "ppo"])
    assert plt.get_fignums() == before


def test_learning_curve_figure(frames):
    run = frames[0]
    fig = figures.learning_curve_figure(run.curves[run.curves["agent"] == "sac"])
    assert_is_plot(fig)
    assert "3 seeds" in titles(fig)
    ax = fig.axes[0]
    assert len(ax.lines) == 3 + 1  # one per seed and the mean
    assert ax.collections, "the confidence band is missing"


def test_learning_curve_figure_draws_no_band_of_its_own_where_episodes_end_together():
    # A batched trainer logs several episodes at one step count; seaborn would bootstrap a
    # band over them with an unseeded generator, so the figure changed between builds.
    rows = [
        {"agent": "ppo", "algorithm": "ppo", "train_seed": seed, "episode": e,
         "timesteps": 8 * (e // 4 + 1), "return": float(e + seed + (e % 4))}
        for seed in range(3) for e in range(40)
    ]  # fmt: skip
    curves = pd.DataFrame(rows)
    assert curves.duplicated(["train_seed", "timesteps"]).any()
    fig = figures.learning_curve_figure(curves)
    assert len(fig.axes[0].collections) == 1  # the seeds' band, and nothing from seaborn
    again = figures.learning_curve_figure(curves)
    np.testing.assert_array_equal(pixels(fig), pixels(again))


def test_robustness_figure_marks_the_lqr_delay_margin(frames):
    run, cells, _, _, sweeps = frames
    margins = tables.margins_table(run.margins)
    fig = figures.robustness_figure(
        cells[cells["condition"] == "obs_delay"], sweeps["obs_delay"], margins=margins
    )
    assert_is_plot(fig)
    assert "n = 3 seeds × 20 episodes" in titles(fig)
    vertical = [line for line in fig.axes[0].lines if np.ptp(line.get_xdata()) == 0]
    assert any(np.isclose(line.get_xdata()[0], 2.6) for line in vertical)
    texts = " ".join(t.get_text() for t in fig.axes[0].texts)
    assert "delay margin" in texts


def test_robustness_figure_marks_the_gain_margin_on_gain_sweeps_only(frames):
    run, cells, _, _, sweeps = frames
    margins = tables.margins_table(run.margins)
    gain = figures.robustness_figure(
        cells[cells["condition"] == "actuator_gain"], sweeps["actuator_gain"], margins=margins
    )
    assert "gain margin" in " ".join(t.get_text() for t in gain.axes[0].texts)
    noise = figures.robustness_figure(
        cells[cells["condition"] == "sensor_noise"], sweeps["sensor_noise"], margins=margins
    )
    assert not noise.axes[0].texts


def test_retained_heatmap_breaking_and_behaviour_figures(frames):
    run, cells, retained, _, sweeps = frames
    delay, two = "obs_delay", "noise_x_delay"
    figs = [
        figures.retained_figure(retained[retained["condition"] == delay], sweeps[delay]),
        figures.heatmap_figure(cells[cells["condition"] == two], sweeps[two]),
        figures.behaviour_figure(
            tables.behaviour_table(run.episodes, reps=50), tables.failure_table(run.episodes)
        ),
    ]  # fmt: skip
    for fig in figs:
        assert_is_plot(fig)
        assert re.search(r"n = (1–)?3 seeds × 20 episodes", titles(fig))


def test_palette_draws_classical_controllers_in_grey():
    palette = figures.agent_palette(["a", "lqr", "b"], {"lqr": "lqr", "a": "ppo", "b": "sac"})
    assert palette["lqr"] == "black"
    assert palette["a"] != palette["b"]


def test_sample_size_text():
    assert figures.sample_size([3, 3], [60, 60]) == "n = 3 seeds × 20 episodes"
    assert figures.sample_size([1], [100]) == "n = 1 seed × 100 episodes"
    assert figures.sample_size([2, 5], [20, 50]) == "n = 2–5 seeds × 10 episodes"


def test_brackets_figure_draws_one_segment_per_seed_at_evaluated_levels(frames):
    from robustlab.report import breaking, competence

    run, *_ = frames
    episodes = competence.one_design(run.sweep_episodes)
    judged = competence.competence_table(episodes, competence.DEFAULT_GATE)
    one_factor = tables._one_factor_sweeps(run.sweeps, episodes)
    brackets = breaking.with_competence(breaking.sweep_brackets(episodes, one_factor), judged)
    good = brackets[brackets["competent"] & (brackets["search"] == "obs_delay")]
    fig = figures.brackets_figure(good)
    assert_is_plot(fig)
    ax = fig.axes[0]
    segments = [line for line in ax.lines if len(line.get_xdata()) == 2]
    bracketed = good[good["status"] == "bracketed"]
    assert len(segments) == len(bracketed)  # one segment per seed, from holds to breaks
    levels = {float(v) for v in run.sweeps[1]["levels"]}
    ends = {float(x) for line in segments for x in line.get_xdata()}
    assert ends <= levels  # only evaluated levels, never a midpoint
    overview = figures.overview_figure(
        pd.DataFrame({"agent": ["a", "b"], "condition": ["s", "s"], "kept": [0.5, 0.9],
                      "bracket": ["holds at 1, breaks at 2", "holds at 4, breaks at 8"]})
    )  # fmt: skip
    assert_is_plot(overview)


def test_margin_labels_of_two_classical_agents_do_not_overlap(frames):
    # REVIEW.md finding 8: LQR's and LQG's labels were drawn on top of each other.
    run, cells, _, _, sweeps = frames
    margins = tables.margins_table(run.margins)
    twin = margins.assign(agent="lqg", delay_margin_steps=margins["delay_margin_steps"] + 0.05)
    both = pd.concat([margins, twin.assign(measurement_delay_holds_steps=2.0)], ignore_index=True)
    fig = figures.robustness_figure(
        cells[cells["condition"] == "obs_delay"], sweeps["obs_delay"], margins=both
    )
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    for ax in fig.axes:
        labels = [t for t in ax.texts if "delay margin" in t.get_text()]
        assert len(labels) == 2
        a, b = (t.get_window_extent(renderer) for t in labels)
        assert not a.overlaps(b), [t.get_text() for t in labels]
        assert "(stable to 2 steps)" in labels[1].get_text()
        dashes = {str(line.get_linestyle()) for line in ax.lines if np.ptp(line.get_xdata()) == 0}
        assert len(dashes) == 2
