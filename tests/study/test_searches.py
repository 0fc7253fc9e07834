"""Breaking-point searches in a study: validation, brackets, workers, resume after SIGKILL."""

import json
import textwrap
import tomllib
from pathlib import Path

import pandas as pd
import pytest

from robustlab import run_study
from robustlab.cli import main
from robustlab.results import SEARCH_RESULT_COLUMNS
from robustlab.study import StudyError, parse_study
from robustlab.study.runner import verify_run
from robustlab.study.searches import plan_searches, probe_bound
from tests.study.conftest import kill_mid_eval_and_resume

ROOT = Path(__file__).resolve().parents[2]

STUDY = textwrap.dedent(
    """
    name = "limits"
    seeds = [0, 1]

    [[agents]]
    name = "lqr"
    algo = "lqr"

    [[agents]]
    name = "lqg"
    algo = "lqg"

    [eval]
    episodes = 8

    [[sweeps]]
    perturbation = "obs_delay"
    factor = "steps"
    levels = [0, 4]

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
    resolution = 0.25
    """
)


@pytest.fixture
def study(tmp_path: Path) -> Path:
    path = tmp_path / "limits.toml"
    path.write_text(STUDY)
    return path


def _searches(run_dir: Path) -> pd.DataFrame:
    return pd.read_parquet(run_dir / "searches.parquet")


def test_a_search_brackets_each_policy_exactly(study, tmp_path):
    run_dir = run_study(
        study, runs_root=tmp_path / "runs", reports_root=None, workers=1, quiet=True
    )
    found = _searches(run_dir)
    assert list(found.columns) == list(SEARCH_RESULT_COLUMNS)
    delay = found[found.search == "delay_limit"].set_index("agent")
    assert delay["side"].eq("high").all(), "a range starting at nominal has one side"
    assert (delay["breaks"] - delay["holds"]).eq(1).all(), "an integer factor is exact"
    assert delay.loc["lqr", ["holds", "breaks"]].tolist() == [6, 7], "LQR's known delay bracket"
    assert delay["integer"].all() and delay["train_seed"].isna().all(), "one design: no seed"
    mass = found[found.search == "pole_mass"]
    assert set(mass.side) == {"low", "high"}, "a range straddling nominal is searched both ways"
    bracketed = mass[mass.status == "bracketed"]
    assert len(bracketed) and (bracketed.breaks - bracketed.holds).le(0.25).all()
    assert not mass["integer"].any()
    # each probe is in episodes.parquet as a "search" row, apart from the sweeps
    episodes = pd.read_parquet(run_dir / "episodes.parquet")
    probes = episodes[episodes.kind == "search"]
    assert set(probes.condition) == {"delay_limit", "pole_mass"}
    lqr = probes[(probes.agent == "lqr") & (probes.condition == "delay_limit")]
    listed = [level for level, _ in json.loads(delay.loc["lqr", "probes"])]
    assert sorted(lqr.level.unique()) == sorted(listed)
    assert len(lqr) == 8 * delay.loc["lqr", "n_probes"]
    for level, value in json.loads(delay.loc["lqr", "probes"]):
        assert lqr[lqr.level == level].success.mean() == value
    sweeps = episodes[episodes.kind == "sweep"]
    assert set(sweeps.condition) == {"nominal", "obs_delay"}
    assert verify_run(run_dir) == [], "a finished run is intact and complete"


def test_the_same_brackets_with_one_worker_and_with_two(study, tmp_path):
    one = run_study(study, runs_root=tmp_path / "a", reports_root=None, workers=1, quiet=True)
    two = run_study(study, runs_root=tmp_path / "b", reports_root=None, workers=2, quiet=True)
    pd.testing.assert_frame_equal(_searches(one), _searches(two))
    pd.testing.assert_frame_equal(
        pd.read_parquet(one / "episodes.parquet"), pd.read_parquet(two / "episodes.parquet")
    )


def test_the_probe_bound_holds(study, tmp_path):
    spec = parse_study(tomllib.loads(STUDY))
    run_dir = run_study(spec, runs_root=tmp_path / "runs", reports_root=None, workers=1, quiet=True)
    found = _searches(run_dir)
    for plan in plan_searches(spec):
        rows = found[found.search == plan.name]
        for _, policy in rows.groupby("agent"):
            probed = policy["n_probes"].sum() - (len(policy) - 1)  # nominal once
            assert probed <= probe_bound(plan)


def test_sigkill_mid_search_then_resume_gives_the_uninterrupted_result(study, tmp_path):
    reference, resumed, stamps, total = kill_mid_eval_and_resume(
        study, tmp_path, "limits", "*__probe*.parquet", 4, "searches.parquet"
    )
    cells = resumed / "cells"
    for name, stamp in stamps.items():
        assert (cells / name).stat().st_mtime_ns == stamp, "finished probes are kept"
    assert len(list(cells.glob("*__probe*.parquet"))) == total
    pd.testing.assert_frame_equal(_searches(resumed), _searches(reference))
    pd.testing.assert_frame_equal(
        pd.read_parquet(resumed / "episodes.parquet"),
        pd.read_parquet(reference / "episodes.parquet"),
    )


def test_stale_cells_of_an_earlier_plan_stay_out_of_the_results(study, tmp_path):
    run_dir = run_study(
        study, runs_root=tmp_path / "runs", reports_root=None, workers=1, quiet=True
    )
    cells = run_dir / "cells"
    before = pd.read_parquet(run_dir / "episodes.parquet")
    # an earlier robustlab evaluated LQR's seed 1 too: a copy of its cells under that seed
    for path in sorted(cells.glob("lqr__seed0__*.parquet")):
        rows = pd.read_parquet(path).assign(train_seed=1)
        stale = cells / path.name.replace("seed0", "seed1")
        rows.to_parquet(stale, index=False)
    assert verify_run(run_dir) == []
    run_study(study, runs_root=tmp_path / "runs", reports_root=None, workers=1, quiet=True)
    after = pd.read_parquet(run_dir / "episodes.parquet")
    pd.testing.assert_frame_equal(after, before)
    assert set(after.loc[after.agent == "lqr", "train_seed"]) == {0}
    # a table merged from them is found out by verify
    from robustlab.study import store

    store.write_results(run_dir)
    findings = verify_run(run_dir)
    assert [f.kind for f in findings] == ["table"]
    assert "holds rows of" in findings[0].problem and "outside the study's plan" in (
        findings[0].problem
    )
    assert "lqr seed 1" in findings[0].problem


BAD = [
    ('"delay_limit"\nperturbation = "obs_delay"', '"delay_limit"\nperturbation = "nope"',
     "searches[0].perturbation",
     "unknown perturbation 'nope'; known: "),
    ('name = "delay_limit"', 'name = "obs_delay"', "searches[0].name",
     "duplicate name 'obs_delay': a sweep or another search has it; give the search its own "
     "name"),
    ('name = "pole_mass"', 'name = "delay_limit"', "searches[1].name",
     "duplicate name 'delay_limit': a sweep or another search has it; give the search its own "
     "name"),
    ("range = [0, 20]", "range = [3, 20]", "searches[0].range",
     "expected a range that holds steps's nominal value 0 (searched outwards from it), got "
     "[3.0, 20.0]"),
    ("range = [0, 20]", "range = [0, 20.5]", "searches[0].range",
     "expected whole steps for steps (an integer), got [0.0, 20.5]"),
    ("range = [0, 20]", "range = [20, 0]", "searches[0].range",
     "expected [low, high] with low < high, got [20.0, 0.0]"),
    ("range = [0, 20]", "range = [0, 900]", "searches[0].range",
     "obs_delay: steps: a delay of 900"),
    ("range = [0, 20]", "range = [0, 20]\nresolution = 1.5", "searches[0].resolution",
     "expected a whole number of steps for steps (an integer), got 1.5"),
    ("threshold = 0.5\n\n[[searches]]", "threshold = 2.0\n\n[[searches]]",
     "searches[0].threshold",
     'expected a success rate in [0, 1] for metric = "success", got 2.0'),
    ('factor = "steps"\nrange', 'factor = "stepz"\nrange', "searches[0]", "stepz"),
    ("threshold = 0.5\n\n[[searches]]", "\n[[searches]]", "searches[0].threshold",
     "is required"),
    ('arguments = { parameters = { pole_mass = { schedule = "constant", value = 1.0 } } }',
     'arguments = { parameters = { pole_mass = { schedule = "constant", value = 1.0, '
     "relative = false } } }", "searches[1].factor",
     "'parameters.pole_mass.value' of drift has no nominal level: searches on plant "
     "parameters take relative values (factors of the nominal, 1.0 = nominal; relative = true)"),
]  # fmt: skip


@pytest.mark.parametrize(("old", "new", "field", "expected"), BAD)
def test_a_malformed_search_is_one_clear_error_and_leaves_no_run_folder(
    tmp_path, capsys, old, new, field, expected
):
    assert STUDY.count(old) == 1, old
    path = tmp_path / "limits.toml"
    path.write_text(STUDY.replace(old, new))
    with pytest.raises(StudyError) as error:
        parse_study(tomllib.loads(path.read_text()))
    assert error.value.field == field
    assert expected in error.value.expected
    runs = tmp_path / "runs"
    assert main(["run", str(path), "--runs", str(runs), "--no-report", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"robustlab: error: {path}: {field}") and err.count("\n") == 1
    assert not runs.exists()


def test_a_search_name_defaults_to_the_perturbation():
    text = STUDY.replace('name = "delay_limit"\n', "").replace(
        '[[sweeps]]\nperturbation = "obs_delay"',
        '[[sweeps]]\nname = "delays"\nperturbation = "obs_delay"',
    )
    spec = parse_study(tomllib.loads(text))
    assert [s.name for s in spec.searches] == ["obs_delay", "pole_mass"]
    assert spec.searches[0].resolution == 1.0 and spec.searches[1].resolution == 0.25


CROSSED = STUDY.split('[[searches]]\nname = "pole_mass"')[0] + textwrap.dedent(
    """
    [[searches]]
    name = "delay_by_noise"
    space = [
      { perturbation = "obs_delay", factor = "steps", range = [0, 20] },
      { perturbation = "sensor_noise", factor = "std", levels = [0.0, 0.2] },
    ]
    threshold = 0.5
    """
)


def test_a_crossed_search_brackets_each_combination_of_held_levels(tmp_path):
    path = tmp_path / "crossed.toml"
    path.write_text(CROSSED)
    run_dir = run_study(path, runs_root=tmp_path / "runs", reports_root=None, workers=1, quiet=True)
    found = _searches(run_dir)
    crossed = found[found.search == "delay_by_noise"]
    assert sorted(set(crossed.fixed)) == ['{"sensor_noise.std": 0.0}', '{"sensor_noise.std": 0.2}']
    assert len(crossed) == 2 * 2  # lqr, lqg (one design each) × two held levels, one side
    assert set(crossed.perturbation) == {"obs_delay"} and set(crossed.factor) == {"steps"}
    # with the noise held at 0 the crossed search is the plain one: the same brackets
    plain = found[found.search == "delay_limit"].set_index("agent")
    quiet = crossed[crossed.fixed == '{"sensor_noise.std": 0.0}'].set_index("agent")
    for column in ("holds", "breaks", "status"):
        assert quiet[column].to_dict() == plain[column].to_dict(), column
    # noise on top of the delay can only bring the break nearer, here for both designs
    noisy = crossed[crossed.fixed == '{"sensor_noise.std": 0.2}'].set_index("agent")
    assert (noisy["breaks"] <= quiet["breaks"]).all()
    # every probe's two factors are in conditions.parquet, keyed by condition_id
    episodes = pd.read_parquet(run_dir / "episodes.parquet")
    conditions = pd.read_parquet(run_dir / "conditions.parquet")
    probes = episodes[episodes.condition == "delay_by_noise"]
    mine = conditions[conditions.condition_id.isin(set(probes.condition_id))]
    assert set(mine.groupby("condition_id").size()) == {2}
    assert set(mine.perturbation) == {"obs_delay", "sensor_noise"}
    expected = sum(len(json.loads(p)) for p in crossed.probes)
    assert probes.condition_id.nunique() <= expected  # nominal probes shared by lqr and lqg
    # the report names each combination's bracket
    from robustlab.report.builder import build_report

    out = build_report(run_dir, tmp_path / "reports")
    table = pd.read_csv(Path(out) / "tables" / "breaking_points.csv")
    assert "delay_by_noise @ sensor_noise.std = 0.2" in set(table.search)


CROSSED_BAD = [
    ('  { perturbation = "sensor_noise", factor = "std", levels = [0.0, 0.2] },\n', "",
     "searches[1].space", "expected at least two factors"),
    ('factor = "std", levels = [0.0, 0.2]', 'factor = "std", range = [0.0, 0.2]',
     "searches[1].space", "expected exactly one entry with a range (the searched factor), got 2"),
    ('factor = "std", levels = [0.0, 0.2]', 'factor = "std"', "searches[1].space[1].levels",
     "expected at least one level"),
    ('levels = [0.0, 0.2]', 'levels = [0.0, -0.2]', "searches[1].space[1].levels[1]",
     "expected a level >= 0, got -0.2"),
    ('"sensor_noise", factor = "std"', '"nope", factor = "std"',
     "searches[1].space[1].perturbation", "unknown perturbation 'nope'"),
    ('range = [0, 20] }', 'range = [3, 20] }', "searches[1].space[0].range",
     "expected a range that holds steps's nominal value 0"),
    ('name = "delay_by_noise"\nspace', 'name = "delay_by_noise"\nfactor = "steps"\nspace',
     "searches[1]", "give either space (a crossed search) or perturbation, factor and range"),
]  # fmt: skip


@pytest.mark.parametrize(("old", "new", "field", "expected"), CROSSED_BAD)
def test_a_malformed_crossed_search_is_one_clear_error_and_leaves_no_run_folder(
    tmp_path, capsys, old, new, field, expected
):
    assert CROSSED.count(old) == 1, old
    path = tmp_path / "crossed.toml"
    path.write_text(CROSSED.replace(old, new))
    with pytest.raises(StudyError) as error:
        parse_study(tomllib.loads(path.read_text()))
    assert error.value.field == field
    assert expected in error.value.expected, error.value.expected
    runs = tmp_path / "runs"
    assert main(["run", str(path), "--runs", str(runs), "--no-report", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"robustlab: error: {path}: {field}") and err.count("\n") == 1
    assert not runs.exists()


# -- searches in lockstep ---------------------------------------------------------------------

LOCKSTEP = textwrap.dedent(
    """
    name = "lockstep"
    seeds = [0]

    [[agents]]
    name = "lqr"
    algo = "lqr"

    [[agents]]
    name = "lqg"
    algo = "lqg"

    [eval]
    episodes = 6

    [[searches]]
    name = "noise"
    perturbation = "sensor_noise"
    factor = "std"
    range = [0.0, 0.5]
    threshold = 0.5
    resolution = 0.01
    points_per_round = 2

    [[searches]]
    name = "push"
    perturbation = "push"
    factor = "force"
    arguments = { rate = 2.0 }
    range = [0.0, 200.0]
    threshold = 0.5
    resolution = 5.0

    [[searches]]
    name = "kick"
    perturbation = "action_noise"
    factor = "std"
    range = [0.0, 20.0]
    threshold = 0.5
    resolution = 0.5
    split = "interpolate"
    """
)
"""Two searches whose layers pad each other's stacks (sensor noise, push) and one that runs
apart (action noise rewrites the action), of different lengths in rounds."""


def test_searches_in_one_task_give_the_rows_and_cells_of_each_search_alone(tmp_path):
    from robustlab.study.searches import run_search_task, search_frame, search_tasks

    path = tmp_path / "lockstep.toml"
    path.write_text(LOCKSTEP)
    spec = parse_study(tomllib.loads(LOCKSTEP))
    run_dir = run_study(path, runs_root=tmp_path / "runs", reports_root=None, workers=1,
                        quiet=True)  # fmt: skip
    models = run_dir / "models"
    policies = [(a, 0, str(models / a / "seed_0")) for a in ("lqr", "lqg")]
    grouped = search_tasks(spec, policies, str(run_dir), groups=1)
    assert [t.searches for t in grouped] == [("noise", "push", "kick")], "one run: one task"
    assert len(search_tasks(spec, policies, "x", groups=2)) == 2, "two workers: two tasks"
    alone_dir = tmp_path / "alone"
    (alone_dir / "cells").mkdir(parents=True)
    alone = search_tasks(spec, policies, str(alone_dir), groups=3)
    assert [t.searches for t in alone] == [("noise",), ("push",), ("kick",)]
    rows = [row for task in alone for row in run_search_task(task)]
    pd.testing.assert_frame_equal(search_frame(rows), _searches(run_dir))
    written = sorted(p.name for p in (alone_dir / "cells").glob("*__probe*.parquet"))
    assert written == sorted(p.name for p in (run_dir / "cells").glob("*__probe*.parquet"))
    for name in written:
        pd.testing.assert_frame_equal(
            pd.read_parquet(alone_dir / "cells" / name), pd.read_parquet(run_dir / "cells" / name)
        )
    found = _searches(run_dir)
    assert set(found.status) == {"bracketed"}, "every search closes, in its own rounds"
    assert found.groupby("search").rounds.max().nunique() > 1, "searches of different lengths"


def test_a_round_of_several_searches_shares_an_env_where_layers_pad():
    from robustlab.study.searches import lockstep_batches, padding_layer

    noise, push = ("sensor_noise", {"std": 0.0}), ("push", {"force": 0.0, "rate": 2.0})
    assert padding_layer(*noise) == noise and padding_layer(*push) == push
    assert padding_layer("action_noise", {"std": 0.0}) == ("action_noise", {"std": 0.0})
    assert padding_layer("action_delay", {"steps": 0}) is None, "it casts the action"
    assert padding_layer("sensor_noise", {"std": 0.1}) is None, "not the identity"
    neutral = {"noise": noise, "push": push, "kick": None}
    probes = [
        ("noise", [("sensor_noise", {"std": 0.2})]),
        ("kick", [("action_delay", {"steps": 3})]),
        ("push", [("push", {"force": 50.0, "rate": 2.0})]),
        ("noise", [("sensor_noise", {"std": 0.3})]),
    ]
    assert lockstep_batches(probes, neutral) == [
        (
            [0, 3, 2],
            [
                [("sensor_noise", {"std": 0.2}), push],
                [("sensor_noise", {"std": 0.3}), push],
                [noise, ("push", {"force": 50.0, "rate": 2.0})],
            ],
        ),
        ([1], [[("action_delay", {"steps": 3})]]),
    ]
    # one padded search in the round: nothing to share, its probes as they are
    assert lockstep_batches(probes[:2], neutral) == [
        ([0], [[("sensor_noise", {"std": 0.2})]]),
        ([1], [[("action_delay", {"steps": 3})]]),
    ]


def _relative_pole_mass(value: float) -> dict:
    return {"parameters": {"pole_mass": {"schedule": "constant", "value": value,
                                         "relative": True}}}  # fmt: skip


PADDING = {
    "sensor_noise": ({"std": 0.0}, {"std": 0.2}),
    "obs_bias": ({"offset": 0.0}, {"offset": 0.05, "walk_std": 0.01}),
    "quantize": ({"resolution": 0.0}, {"resolution": 0.05}),
    "dropout": ({"probability": 0.0}, {"probability": 0.3}),
    "obs_delay": ({"steps": 0}, {"steps": 3}),
    "drift": (_relative_pole_mass(1.0), _relative_pole_mass(3.0)),
    "push": ({"force": 0.0, "rate": 2.0}, {"force": 30.0, "rate": 2.0}),
    "reward": ({}, {"x": 1.0}),
    "action_noise": ({"std": 0.0}, {"std": 2.0}),
}
"""Perturbation -> (its nominal arguments, a probe's): the layers that pad other searches'
stacks."""


def test_a_probe_padded_with_every_other_searchs_nominal_layer_gives_its_own_rows():
    from functools import partial

    from robustlab.agents import ALGORITHMS
    from robustlab.study.environments import make_envs
    from robustlab.study.evaluate import evaluate_groups
    from robustlab.study.searches import lockstep_batches, padding_layer
    from robustlab.study.spec import EnvSpec

    env = EnvSpec(id="robustlab/ContinuousCartPole-v1")
    policies = []
    for algo in ("lqr", "lqg"):  # float64 actions; LQG's filter holds per-slot state
        entry = ALGORITHMS[algo]
        policies.append(entry.train(entry.make_config({}), None, seed=0, env_id=env.id).policy)
    neutral = {name: padding_layer(name, nominal) for name, (nominal, _) in PADDING.items()}
    assert all(layer is not None for layer in neutral.values())
    probes = [(name, [(name, probe)]) for name, (_, probe) in PADDING.items()]
    [(indices, stacks)] = lockstep_batches(probes, neutral)  # one env for all of them
    assert indices == list(range(len(PADDING)))
    make = partial(make_envs, env)
    padded = evaluate_groups([(p, s) for s in stacks for p in policies], make, 4, 100)
    for i, (name, stack) in enumerate(probes):
        alone = evaluate_groups([(p, stack) for p in policies], make, 4, 100)
        for j, rows in enumerate(alone):
            pd.testing.assert_frame_equal(padded[2 * i + j], rows, obj=f"{name} probe")
