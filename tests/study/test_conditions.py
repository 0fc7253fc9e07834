"""Crossed sweeps (``space``) and ``conditions.parquet``: validation, planning, results."""

import textwrap
import tomllib
from pathlib import Path

import pandas as pd
import pytest

from robustlab import run_study
from robustlab.cli import main
from robustlab.results import CONDITION_COLUMNS, SWEEP
from robustlab.study import StudyError, parse_study
from robustlab.study.conditions import conditions_frame
from robustlab.study.plan import plan_study

MASS = (
    '{ perturbation = "drift", factor = "parameters.pole_mass.value", levels = [1.0, 2.0], '
    'arguments = { parameters = { pole_mass = { schedule = "constant", value = 1.0 } } } }'
)

STUDY = textwrap.dedent(
    f"""
    name = "crossed"
    seeds = [0]

    [[agents]]
    name = "lqr"
    algo = "lqr"

    [eval]
    episodes = 4

    [[sweeps]]
    perturbation = "obs_delay"
    factor = "steps"
    levels = [0, 4]

    [[sweeps]]
    space = [
      {{ perturbation = "sensor_noise", factor = "std", levels = [0.0, 0.1] }},
      {{ perturbation = "obs_delay", factor = "steps", levels = [0, 3, 6] }},
      {MASS},
    ]
    """
)


def _spec(text: str = STUDY):
    return parse_study(tomllib.loads(text))


def test_a_crossed_sweep_plans_every_combination_with_its_factors():
    spec = _spec()
    assert spec.sweeps[1].name == "sensor_noise_x_obs_delay_x_drift"
    cells = [c for c in plan_study(spec).eval if c.condition == spec.sweeps[1].name]
    assert len(cells) == 2 * 3 * 2
    assert len({c.condition_id for c in cells}) == 12
    first = cells[0]
    assert (first.factor, first.factor_2) == ("sensor_noise.std", "obs_delay.steps")
    assert [f[:2] for f in first.factors] == [
        ("sensor_noise", "std"),
        ("obs_delay", "steps"),
        ("drift", "parameters.pole_mass.value"),
    ]
    # one layer per perturbation, in order of first appearance, each factor set
    last = cells[-1]
    assert [name for name, _ in last.perturbations] == ["sensor_noise", "obs_delay", "drift"]
    assert last.perturbations[1][1]["steps"] == 6 and isinstance(
        last.perturbations[1][1]["steps"], int
    )
    assert last.perturbations[2][1]["parameters"]["pole_mass"]["value"] == 2
    assert last.cell_id == f"lqr__seed0__{last.condition_id}"


def test_conditions_frame_is_long_one_row_per_condition_and_factor():
    spec = _spec()
    frame = conditions_frame(plan_study(spec).eval)
    assert list(frame.columns) == list(CONDITION_COLUMNS)
    crossed = frame[frame.condition == spec.sweeps[1].name]
    assert len(crossed) == 12 * 3 and set(crossed.position) == {0, 1, 2}
    one = frame[frame.condition == "obs_delay"]
    assert len(one) == 2 and set(one.factor) == {"steps"} and set(one.value) == {0.0, 4.0}
    assert "nominal" not in set(frame.condition)  # nominal has no factors
    assert set(frame.kind) == {SWEEP}


def test_two_entries_of_one_perturbation_act_as_one_layer():
    text = STUDY.replace(
        f"  {MASS},\n",
        '  { perturbation = "obs_delay", factor = "jitter", levels = [0, 1] },\n',
    )
    spec = _spec(text)
    cell = [c for c in plan_study(spec).eval if c.condition == spec.sweeps[1].name][-1]
    assert [name for name, _ in cell.perturbations] == ["sensor_noise", "obs_delay"]
    assert cell.perturbations[1][1] == {"steps": 6, "jitter": 1}


BAD = [
    ('space = [', 'perturbation = "obs_delay"\nspace = [', "sweeps[1]",
     "give either space (a crossed sweep) or perturbation with factor and levels; got space "
     "and perturbation"),
    (f"  {MASS},\n", "", None, None),  # placeholder: replaced below
    ('"sensor_noise", factor = "std"', '"nope", factor = "std"', "sweeps[1].space[0].perturbation",
     "unknown perturbation 'nope'; known: "),
    ('"obs_delay", factor = "steps", levels = [0, 3, 6]',
     '"sensor_noise", factor = "std", levels = [0, 3, 6]', "sweeps[1].space[1].factor",
     "sensor_noise.std is already in the space; give each once"),
    ('levels = [0, 3, 6]', 'levels = [0, -3, 6]', "sweeps[1].space[1].levels[1]",
     "expected a level >= 0, got -3.0"),
    ('factor = "steps", levels = [0, 3, 6]', 'factor = "stepz", levels = [0, 3, 6]',
     "sweeps[1].space[1].factor", "obs_delay: unknown key 'stepz'"),
    ('levels = [0, 3, 6]', 'levels = []', "sweeps[1].space[1].levels", "at least 1"),
    ('levels = [0, 3, 6]', 'levels = [0, 3.5, 6]', "sweeps[1].space[1]", "steps = 3.5"),
]  # fmt: skip
BAD[1] = (
    f'  {{ perturbation = "obs_delay", factor = "steps", levels = [0, 3, 6] }},\n  {MASS},\n',
    "",
    "sweeps[1].space",
    "expected at least two factors to cross; sweep one factor with perturbation, factor and levels",
)


@pytest.mark.parametrize(("old", "new", "field", "expected"), BAD)
def test_a_malformed_crossed_sweep_is_one_clear_error_and_leaves_no_run_folder(
    tmp_path, capsys, old, new, field, expected
):
    assert STUDY.count(old) == 1, old
    path = tmp_path / "crossed.toml"
    path.write_text(STUDY.replace(old, new))
    with pytest.raises(StudyError) as error:
        parse_study(tomllib.loads(path.read_text()))
    assert error.value.field == field
    assert expected in error.value.expected, error.value.expected
    runs = tmp_path / "runs"
    assert main(["run", str(path), "--runs", str(runs), "--no-report", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"robustlab: error: {path}: {field}") and err.count("\n") == 1
    assert not runs.exists()


def test_a_crossed_run_writes_conditions_keyed_by_condition_id(tmp_path: Path):
    path = tmp_path / "crossed.toml"
    path.write_text(STUDY)
    run_dir = run_study(path, runs_root=tmp_path / "runs", reports_root=None, workers=1, quiet=True)
    episodes = pd.read_parquet(run_dir / "episodes.parquet")
    conditions = pd.read_parquet(run_dir / "conditions.parquet")
    assert set(episodes.kind) == {SWEEP}
    name = "sensor_noise_x_obs_delay_x_drift"
    crossed = episodes[episodes.condition == name]
    assert crossed.condition_id.nunique() == 12 and len(crossed) == 12 * 4
    # every factor of every crossed condition is found by the join
    joined = crossed.merge(conditions, on="condition_id", suffixes=("", "_c"))
    assert len(joined) == len(crossed) * 3
    wide = conditions[conditions.condition == name].pivot(
        index="condition_id", columns="position", values="value"
    )
    assert len(wide.drop_duplicates()) == 12
    # the first two factors are also in factor/level and factor_2/level_2
    row = crossed.iloc[0]
    assert wide.loc[row.condition_id, 0] == row.level and wide.loc[row.condition_id, 1] == (
        row.level_2
    )
    # a report draws a heatmap for every pair of the three factors
    from robustlab.report.builder import build_report

    out = build_report(run_dir, tmp_path / "reports")
    figures = sorted(p.name for p in (Path(out) / "figures").glob("crossed_*"))
    assert len(figures) == 3, figures
    assert (Path(out) / "tables" / f"crossed_{name}.csv").exists()
