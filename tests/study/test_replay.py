"""``robustlab replay``: one episode re-run alone equals its row in episodes.parquet, with its
trace (states, observations, actions, injected perturbations) written as CSV and PNG."""

import dataclasses
import json
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from robustlab import run_study
from robustlab.cli import main
from robustlab.study import StudyError
from robustlab.study import replay as replay_module
from robustlab.study.replay import COMPARED, replay

STUDY = textwrap.dedent(
    """
    name = "replays"
    seeds = [0, 1]

    [[agents]]
    name = "lqr"
    algo = "lqr"

    [eval]
    episodes = 4

    [[sweeps]]
    perturbation = "obs_delay"
    factor = "steps"
    levels = [0, 8]

    [[sweeps]]
    name = "noisy"
    perturbation = "sensor_noise"
    factor = "std"
    levels = [0.0, 0.3]

    [[sweeps]]
    name = "pushes"
    perturbation = "push"
    arguments = { rate = 2.0, duration = 0.1 }
    factor = "force"
    levels = [0.0, 20.0]
    factor_2 = "duration"
    levels_2 = [0.1, 0.2]

    [[searches]]
    name = "delay_limit"
    perturbation = "obs_delay"
    factor = "steps"
    range = [0, 20]
    threshold = 0.5

    [[searches]]
    name = "pole_mass"
    perturbation = "drift"
    factor = "parameters.pole_mass.value"
    arguments = { parameters = { pole_mass = { schedule = "constant", value = 1.0 } } }
    range = [0.5, 30.0]
    threshold = 0.5
    resolution = 2.0

    [[worst_case]]
    name = "noise_delay"
    space = [
      { perturbation = "sensor_noise", factor = "std", range = [0.0, 1.0] },
      { perturbation = "obs_delay", factor = "steps", range = [0, 12] },
    ]
    budget = 40
    batch = 5
    method = "random"
    threshold = 0.5
    """
)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("replay")
    path = folder / "replays.toml"
    path.write_text(STUDY)
    return run_study(path, runs_root=folder / "runs", reports_root=None, workers=1, quiet=True)


def _episodes(run_dir: Path) -> pd.DataFrame:
    return pd.read_parquet(run_dir / "episodes.parquet")


def _row(run_dir: Path, condition: str, level: float, episode: int, level_2=None) -> dict:
    rows = _episodes(run_dir)
    rows = rows[(rows.condition == condition) & (rows.level == level) & (rows.episode == episode)]
    if level_2 is not None:
        rows = rows[rows.level_2 == level_2]
    assert len(rows) == 1
    row = rows.iloc[0]
    return {
        "return": float(row["return"]),
        "length": int(row["length"]),
        "success": bool(row["success"]),
        "failure": str(row["failure"]),
    }


def test_every_episode_of_a_sweep_cell_replays_exactly(run_dir, tmp_path):
    outcomes = set()
    for episode in range(4):
        result = replay(run_dir, "lqr", "obs_delay", episode, level=8, out=tmp_path)
        assert result.measures == _row(run_dir, "obs_delay", 8.0, episode)
        assert result.recorded == result.measures and result.mismatches == []
        assert result.seed == 10_000 + episode, "episode E is reset with [eval] seed + E"
        trace = result.trace
        assert len(trace) == result.measures["length"]
        # the delay in force grows from 0 at reset to the 8 steps of the sweep level
        assert trace["obs_delay"].tolist() == [min(t, 8) for t in range(len(trace))]
        assert trace["time_s"].iloc[1] == pytest.approx(0.02)
        outcomes.add(result.measures["failure"])
    assert outcomes - {""}, "a delay of 8 steps breaks LQR in some episode: a failure replayed"


def test_a_search_probe_replays_exactly(run_dir, tmp_path):
    searches = pd.read_parquet(run_dir / "searches.parquet")
    delay = searches[(searches.search == "delay_limit") & (searches.agent == "lqr")].iloc[0]
    for level in (delay.holds, delay.breaks):
        for episode in range(4):
            result = replay(run_dir, "lqr", "delay_limit", episode, level=level, out=tmp_path)
            assert result.cell.kind == "search"
            assert result.measures == _row(run_dir, "delay_limit", level, episode)
    # a fractional probe of a drifted plant parameter: the drifted value is in the trace
    mass = searches[searches.search == "pole_mass"]
    levels = [lv for probes in mass.probes for lv, _ in json.loads(probes) if lv != 1.0]
    level = max(levels)
    result = replay(run_dir, "lqr", "pole_mass", 0, level=level, out=tmp_path)
    assert result.measures == _row(run_dir, "pole_mass", level, 0)
    assert np.allclose(result.trace["drift_pole_mass"], 0.1 * level), "nominal pole mass 0.1 kg"


def test_a_two_factor_sweep_point_replays_and_records_the_pushes(run_dir, tmp_path):
    result = replay(run_dir, "lqr", "pushes", 1, level=20, level_2=0.2, out=tmp_path)
    assert result.measures == _row(run_dir, "pushes", 20.0, 1, level_2=0.2)
    pushes = result.trace["push"]
    assert set(np.abs(pushes.unique())) <= {0.0, 20.0} and pushes.abs().max() == 20.0


def test_the_trace_holds_what_the_agent_saw_and_the_noise_that_made_it(run_dir, tmp_path):
    trace = replay(run_dir, "lqr", "noisy", 2, level=0.3, out=tmp_path).trace
    for c in ("x", "x_dot", "theta", "theta_dot"):
        # row t: the reading the agent acted on, and the noise drawn into that very reading
        seen = trace[f"obs_{c}"].to_numpy()
        assert np.allclose(seen, trace[c] + trace[f"sensor_noise_{c}"], atol=1e-6)
        assert not np.allclose(seen, trace[c], atol=1e-3)
    assert trace["force"].to_numpy() == pytest.approx(10 * trace["action"].clip(-1, 1).to_numpy())


def test_the_trace_and_its_plot_are_written_into_the_run_folder_by_default(run_dir):
    result = replay(run_dir, "lqr", "nominal", 3)
    assert result.files == {
        "csv": run_dir / "replays" / "lqr__seed0__nominal__ep3.csv",
        "png": run_dir / "replays" / "lqr__seed0__nominal__ep3.png",
    }
    written = pd.read_csv(result.files["csv"], keep_default_na=False)
    assert list(written.columns) == list(result.trace.columns)
    assert np.array_equal(written["theta"], result.trace["theta"])
    assert result.files["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_command_replays_and_reports_the_match(run_dir, tmp_path, capsys):
    out = tmp_path / "out"
    command = (
        f"replay {run_dir} --agent lqr --condition obs_delay --level 8 --episode 0 --out {out}"
    )
    status = main(command.split())
    assert status == 0
    printed = capsys.readouterr().out
    assert "recorded: equal to episodes.parquet (return, length, success, failure)" in printed
    assert (out / "lqr__seed0__obs_delay__8__ep0.csv").exists()


def test_a_replay_that_differs_from_the_recorded_row_exits_1(
    run_dir, tmp_path, monkeypatch, capsys
):
    real = replay_module.recorded_measures

    def altered(*args):
        return {**real(*args), "return": -1.0}

    monkeypatch.setattr(replay_module, "recorded_measures", altered)
    command = f"replay {run_dir} --agent lqr --condition nominal --episode 0 --out {tmp_path}"
    status = main(command.split())
    assert status == 1
    assert "the replay differs from episodes.parquet (return: replayed 500.0, recorded -1.0)" in (
        capsys.readouterr().err
    )


@pytest.mark.parametrize("candidate", ["worst", "nearest"])
def test_a_worst_case_candidate_replays_exactly(run_dir, tmp_path, candidate):
    table = pd.read_parquet(run_dir / "worst_cases.parquet").iloc[0]
    point = json.loads(table[candidate])
    noise, delay = point["sensor_noise.std"], point["obs_delay.steps"]
    results = [
        replay(run_dir, "lqr", "noise_delay", e, candidate=candidate, out=tmp_path)
        for e in range(4)
    ]
    rows = _episodes(run_dir)
    rows = rows[(rows.kind == "worst_case") & (rows.level == noise) & (rows.level_2 == delay)]
    for episode, result in enumerate(results):
        assert result.cell.kind == "worst_case"
        assert result.measures == result.recorded
        row = rows[rows.episode == episode].iloc[0]
        assert result.measures["return"] == row["return"]
        assert result.measures["failure"] == row["failure"]
        assert result.trace["obs_delay"].max() == min(delay, len(result.trace) - 1)
    success = np.mean([r.measures["success"] for r in results])
    if candidate == "worst":
        assert success == table["worst_metric"], "the worst condition's metric, replayed"
    else:
        assert success < 0.5, "the nearest breaking condition breaks the agent"
    assert results[0].files["csv"].name.startswith("lqr__seed0__noise_delay__cand")


BAD = [
    (["--agent", "ppo", "--condition", "nominal", "--episode", "0"],
     "--agent: unknown agent 'ppo'; known: lqr"),
    (["--agent", "lqr", "--seed", "1", "--condition", "nominal", "--episode", "0"],
     "--seed: agent lqr was evaluated with no seed 1; known: 0"),
    (["--agent", "lqr", "--condition", "wind", "--episode", "0"],
     "--condition: unknown condition 'wind'; known: nominal, obs_delay, noisy, pushes "
     "(sweeps), delay_limit, pole_mass (searches), noise_delay (worst cases)"),
    (["--agent", "lqr", "--condition", "obs_delay", "--level", "3", "--episode", "0"],
     "--level: obs_delay has no level 3; its levels: 0, 8"),
    (["--agent", "lqr", "--condition", "obs_delay", "--episode", "0"],
     "--level: obs_delay needs --level; its levels: 0, 8"),
    (["--agent", "lqr", "--condition", "pushes", "--level", "20", "--level-2", "0.5",
      "--episode", "0"],
     "--level-2: pushes has no level 0.5; its duration levels: 0.1, 0.2"),
    (["--agent", "lqr", "--condition", "obs_delay", "--level", "8", "--level-2", "1",
      "--episode", "0"],
     "--level-2: obs_delay has one factor; give --level only"),
    (["--agent", "lqr", "--condition", "nominal", "--level", "1", "--episode", "0"],
     "--level: the nominal condition takes no level"),
    (["--agent", "lqr", "--condition", "delay_limit", "--level", "3", "--episode", "0"],
     "--level: delay_limit has no level 3; its probed levels: "),
    (["--agent", "lqr", "--condition", "noise_delay", "--candidate", "best", "--episode", "0"],
     "--candidate: expected one of worst, nearest, got 'best'"),
    (["--agent", "lqr", "--condition", "noise_delay", "--level", "1", "--episode", "0"],
     "--level: worst case noise_delay takes --candidate, not a level"),
    (["--agent", "lqr", "--condition", "nominal", "--candidate", "worst", "--episode", "0"],
     "--candidate: only worst cases take it; nominal is not one"),
    (["--agent", "lqr", "--condition", "nominal", "--episode", "4"],
     "--episode: expected an episode from 0 to 3 (the study evaluates 4 per cell), got 4"),
]  # fmt: skip


@pytest.mark.parametrize(("arguments", "message"), BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_a_bad_argument_is_one_clear_error_naming_it_and_the_valid_values(
    run_dir, tmp_path, capsys, arguments, message
):
    out = tmp_path / "out"
    status = main(["replay", str(run_dir), *arguments, "--out", str(out)])
    assert status == 2
    err = capsys.readouterr().err
    assert err.startswith(f"robustlab: error: {run_dir}: {message}")
    assert len(err.strip().splitlines()) == 1
    assert not out.exists(), "nothing written"


def test_a_folder_without_a_run_is_an_error(tmp_path, capsys):
    status = main(["replay", str(tmp_path), "--agent", "a", "--condition", "c", "--episode", "0"])
    assert status == 2
    assert capsys.readouterr().err == (
        f"robustlab: error: {tmp_path}: not a run folder (no manifest.json)\n"
    )


def test_a_study_that_samples_its_actions_cannot_be_replayed(run_dir, tmp_path):
    manifest = json.loads((run_dir / "manifest.json").read_text())
    manifest["spec"]["eval"]["deterministic"] = False
    copy = tmp_path / "replays"
    copy.mkdir()
    (copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(StudyError, match="replay needs deterministic = true"):
        replay(copy, "lqr", "nominal", 0)


def test_mismatches_name_each_measure_that_differs(run_dir, tmp_path):
    result = replay(run_dir, "lqr", "nominal", 0, out=tmp_path)
    assert set(COMPARED) == set(result.measures)
    changed = dataclasses.replace(result, recorded={**result.recorded, "length": 7})
    assert changed.mismatches == ["length: replayed 500, recorded 7"]


PENDULUM_POLICY = textwrap.dedent(
    '''
    """A hand-written PD torque on Pendulum-v1: holds the pendulum up from a start near it."""

    import numpy as np


    def act(observations):  # (cos θ, sin θ, θ̇) -> torque, N·m
        torque = -8.0 * observations[:, 1:2] - 1.5 * observations[:, 2:3]
        return np.clip(torque, -2.0, 2.0).astype(np.float32)


    def make():
        return act
    '''
)

PENDULUM_STUDY = textwrap.dedent(
    """
    name = "pendulum_replays"
    seeds = [0]
    env = {env}

    [competence]
    metric = "return"
    threshold = -2000

    [[agents]]
    name = "pd"
    algo = "policy"
    entry = "replay_pendulum_pd:make"

    [eval]
    episodes = 4

    [[sweeps]]
    perturbation = "action_noise"
    factor = "std"
    levels = [0.5]

    [[sweeps]]
    perturbation = "drift"
    factor = "parameters.m.value"
    arguments = {{ parameters = {{ m = {{ schedule = "constant", value = 1.0 }} }} }}
    levels = [1.5]
    """
)


@pytest.mark.parametrize(
    "env",
    ['{ id = "Pendulum-v1", success = { return_at_least = -200 } }', '{ id = "Pendulum-v1" }'],
    ids=["return_at_least", "no_success"],
)
def test_an_external_env_episode_replays_exactly_with_its_success_rule(
    env, tmp_path, monkeypatch, capsys
):
    code = tmp_path / "code"
    code.mkdir()
    (code / "replay_pendulum_pd.py").write_text(PENDULUM_POLICY)
    monkeypatch.syspath_prepend(str(code))
    study = tmp_path / "pendulum.toml"
    study.write_text(PENDULUM_STUDY.format(env=env))
    run_dir = run_study(
        study, runs_root=tmp_path / "runs", reports_root=None, workers=1, quiet=True
    )
    episodes = _episodes(run_dir)
    judged = "return_at_least" in env
    outcomes = set()
    cases = [("action_noise", 0.5, e) for e in range(4)] + [("drift", 1.5, 2), ("nominal", None, 3)]
    for condition, level, episode in cases:
        result = replay(run_dir, "pd", condition, episode, level=level, out=tmp_path / "out")
        rows = episodes[(episodes.condition == condition) & (episodes.episode == episode)]
        row = rows.iloc[0]
        assert len(rows) == 1 and result.mismatches == []
        assert result.measures["return"] == float(row["return"])
        assert result.measures["length"] == int(row["length"]) == 200
        assert result.measures["failure"] == str(row["failure"])
        if judged:
            assert result.measures["success"] is bool(row["success"])
        else:  # the env defines no success: missing on both sides, never True
            assert pd.isna(row["success"]) and result.measures["success"] is None
        outcomes.add(result.measures["failure"])
        trace = result.trace
        assert trace["time_s"].iloc[1] == pytest.approx(0.05), "Pendulum-v1's dt"
        # the true state is Pendulum-v1's (θ, θ̇), and the agent saw (cos θ, sin θ, θ̇)
        np.testing.assert_allclose(trace["obs_0"], np.cos(trace["state_0"]), atol=1e-6)
        np.testing.assert_allclose(trace["obs_2"], trace["state_1"], atol=1e-6)
    if judged:  # the PD holds some starts and not others: both outcomes replayed
        assert outcomes == {"", "return_below_threshold"}
    from robustlab.cli import main

    args = ["replay", str(run_dir), "--agent", "pd", "--condition", "nominal", "--episode", "3"]
    assert main([*args, "--out", str(tmp_path / "cli")]) == 0
    printed = capsys.readouterr().out
    if judged:
        assert "steps, success" in printed or "steps, failure (return_below_threshold)" in printed
    else:
        assert "steps, no success defined for this env" in printed


MUJOCO_STUDY = textwrap.dedent(
    """
    name = "mujoco_replays"
    seeds = [0]
    env = { id = "InvertedPendulum-v5", success = { reached_truncation = true } }

    [[agents]]
    name = "lqr"
    algo = "mujoco_lqr"

    [eval]
    episodes = 3

    [[sweeps]]
    perturbation = "push"
    factor = "force"
    arguments = { rate = 1.0, duration = 0.08 }
    levels = [400.0]
    """
)


def test_a_pushed_mujoco_episode_replays_exactly(tmp_path):
    pytest.importorskip("mujoco")
    study = tmp_path / "mujoco.toml"
    study.write_text(MUJOCO_STUDY)
    run_dir = run_study(
        study, runs_root=tmp_path / "runs", reports_root=None, workers=1, quiet=True
    )
    for episode in range(3):
        result = replay(run_dir, "lqr", "push", episode, level=400.0, out=tmp_path / "out")
        assert result.recorded is not None and result.mismatches == []
        trace = result.trace
        # pushes of 400 N along the rail, recorded per step; they topple the LQR's pole
        assert set(trace["push"]) <= {-400.0, 0.0, 400.0} and (trace["push"] != 0).any()
        assert result.measures["failure"] == "terminated"
        # the true state is MuJoCo's qpos then qvel, as the agent observes it undisturbed
        np.testing.assert_allclose(trace["obs_0"], trace["state_0"], rtol=1e-6, atol=1e-9)
        assert trace["time_s"].iloc[1] == pytest.approx(0.04), "InvertedPendulum-v5's dt"
