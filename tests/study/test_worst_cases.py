"""Worst cases in a study: validation, a tiny LQR study end to end, resume after SIGKILL."""

import json
import textwrap
import tomllib
from pathlib import Path

import pandas as pd
import pytest

from robustlab import run_study
from robustlab.cli import main
from robustlab.results import WORST_CASE_RESULT_COLUMNS
from robustlab.study import StudyError, parse_study, store
from robustlab.study.cost import estimate_cost
from robustlab.study.runner import verify_run
from robustlab.study.worst_cases import candidate_bound, plan_worst_cases
from tests.study.conftest import kill_mid_eval_and_resume

ROOT = Path(__file__).resolve().parents[2]

STUDY = textwrap.dedent(
    """
    name = "worst"
    seeds = [0]

    [[agents]]
    name = "lqr"
    algo = "lqr"

    [eval]
    episodes = 8

    [[sweeps]]
    perturbation = "obs_delay"
    factor = "steps"
    levels = [0, 4]

    [[worst_case]]
    name = "noise_delay"
    space = [
      { perturbation = "sensor_noise", factor = "std", range = [0.0, 1.0] },
      { perturbation = "obs_delay", factor = "steps", range = [0, 12] },
    ]
    budget = 40
    batch = 5
    method = "cma"
    threshold = 0.5
    """
)


@pytest.fixture
def study(tmp_path: Path) -> Path:
    path = tmp_path / "worst.toml"
    path.write_text(STUDY)
    return path


def _table(run_dir: Path) -> pd.DataFrame:
    return pd.read_parquet(run_dir / "worst_cases.parquet")


def test_a_tiny_lqr_study_runs_end_to_end(study, tmp_path):
    run_dir = run_study(study, runs_root=tmp_path / "runs", reports_root=tmp_path / "reports",
                        workers=1, quiet=True)  # fmt: skip
    found = _table(run_dir)
    assert list(found.columns) == list(WORST_CASE_RESULT_COLUMNS)
    assert found["method"].tolist() == ["cma", "random"], "random runs beside the method"
    assert found["train_seed"].isna().all(), "one design: no seed"
    for row in found.to_dict("records"):
        assert row["nominal_metric"] == 1.0, "LQR holds the nominal plant"
        assert row["distance_status"] == "breaks" and 0 < row["distance"] < 1
        assert row["worst_metric"] == 0.0
        nearest = json.loads(row["nearest"])
        assert float(nearest["obs_delay.steps"]).is_integer(), "integer factors stay integers"
        # LQR alone breaks at 7 steps of delay (tests/study/test_searches.py): the search
        # finds a nearer, combined condition, never a farther one than the delay axis gives
        assert row["distance"] <= 7 / 12 + 1e-9
        candidates = json.loads(row["candidates"])
        assert len(candidates) == row["n_evaluated"] <= row["budget"]
    assert found.loc[0, "beats_random"] in {"yes", "tie", "no"}
    assert found.loc[1, "beats_random"] == ""
    # every candidate is in episodes.parquet as a "worst_case" row, apart from the sweeps
    episodes = pd.read_parquet(run_dir / "episodes.parquet")
    rows = episodes[episodes.kind == "worst_case"]
    assert set(rows.condition) == {"noise_delay"}
    assert set(rows.factor) == {"sensor_noise.std"} and set(rows.factor_2) == {"obs_delay.steps"}
    distinct = {tuple(v) for r in found.candidates for v, _ in json.loads(r)}
    assert len(rows) == 8 * len(distinct)
    assert set(episodes[episodes.kind == "sweep"].condition) == {"nominal", "obs_delay"}
    assert verify_run(run_dir) == [], "a finished run is intact and complete"
    # the report's table and figure
    report = tmp_path / "reports" / "worst"
    table = pd.read_csv(report / "tables" / "worst_case.csv")
    for column in ("agent", "worst_case", "train_seed", "method", "distance", "worst_metric",
                   "worst sensor_noise.std", "worst obs_delay.steps"):  # fmt: skip
        assert column in table.columns
    assert table["distance"].tolist() == pytest.approx(found["distance"].tolist())
    distances = pd.read_csv(report / "tables" / "worst_case_distance.csv")
    assert set(distances["method"]) == {"cma", "random"}
    assert (report / "figures" / "worst_case_noise_delay_lqr.png").exists()
    assert "Worst case and distance to failure" in (report / "index.html").read_text()


def test_the_cost_counts_the_candidates(study):
    spec = parse_study(tomllib.loads(STUDY))
    assert candidate_bound(spec) == 80  # 40 by CMA-ES, 40 by the random search
    cost = estimate_cost(spec)
    assert cost.worst_case_candidates == 80 and cost.worst_case_episodes == 640
    assert "worst case: at most 80 candidates" in cost.describe()


def test_entries_of_one_perturbation_make_one_layer():
    text = STUDY.replace(
        '{ perturbation = "sensor_noise", factor = "std", range = [0.0, 1.0] },',
        '{ perturbation = "obs_delay", factor = "jitter", range = [0, 2] },',
    )
    (plan,) = plan_worst_cases(parse_study(tomllib.loads(text)))
    assert [d.integer for d in plan.dimensions] == [True, True]
    assert plan.perturbations((1.0, 5.0)) == [("obs_delay", {"jitter": 1, "steps": 5})]


def test_sigkill_mid_worst_case_then_resume_gives_the_uninterrupted_result(study, tmp_path):
    reference, resumed, stamps, total = kill_mid_eval_and_resume(
        study, tmp_path, "worst", "*__cand*.parquet", 10, "worst_cases.parquet"
    )
    cells = resumed / "cells"
    for name, stamp in stamps.items():
        assert (cells / name).stat().st_mtime_ns == stamp, "finished candidates are kept"
    assert len(list(cells.glob("*__cand*.parquet"))) == total
    pd.testing.assert_frame_equal(_table(resumed), _table(reference))
    pd.testing.assert_frame_equal(
        pd.read_parquet(resumed / "episodes.parquet"),
        pd.read_parquet(reference / "episodes.parquet"),
    )


def test_a_damaged_candidate_is_quarantined_and_recomputed_to_the_same_result(study, tmp_path):
    run_dir = run_study(study, runs_root=tmp_path / "runs", reports_root=None, workers=1,
                        quiet=True)  # fmt: skip
    before = _table(run_dir)
    victim = sorted((run_dir / "cells").glob("*__cand*.parquet"))[3]
    victim.write_bytes(b"not parquet")
    (run_dir / "worst_cases.parquet").unlink()
    assert any(f.kind == "table" for f in verify_run(run_dir))
    with pytest.warns(store.IntegrityWarning, match="is damaged"):
        run_study(study, runs_root=tmp_path / "runs", reports_root=None, workers=1, quiet=True)
    pd.testing.assert_frame_equal(_table(run_dir), before)
    assert list((run_dir / "quarantine").rglob(victim.name))


BAD = [
    ('name = "noise_delay"', 'name = "obs_delay"', "worst_case[0].name",
     "duplicate name 'obs_delay': a sweep, a search or another worst case has it; give the "
     "worst case its own name"),
    ('name = "noise_delay"', 'name = "nominal"', "worst_case[0].name",
     "duplicate name 'nominal': the nominal condition has it"),
    ('name = "noise_delay"', 'name = "../x"', "worst_case[0].name",
     "a name must be a single path component"),
    ('perturbation = "sensor_noise"', 'perturbation = "nope"',
     "worst_case[0].space[0].perturbation", "unknown perturbation 'nope'; known: "),
    ('factor = "steps", range = [0, 12]', 'factor = "steps", range = [2, 12]',
     "worst_case[0].space[1].range",
     "expected a range that holds steps's nominal value 0 (distances are measured from it), "
     "got [2.0, 12.0]"),
    ('factor = "steps", range = [0, 12]', 'factor = "steps", range = [0, 12.5]',
     "worst_case[0].space[1].range",
     "expected whole steps for steps (an integer), got [0.0, 12.5]"),
    ("range = [0.0, 1.0]", "range = [1.0, 0.0]", "worst_case[0].space[0].range",
     "expected [low, high] with low < high, got [1.0, 0.0]"),
    ('factor = "steps", range = [0, 12]', 'factor = "steps", range = [0, 900]',
     "worst_case[0].space[1].range", "obs_delay: steps: a delay of 900"),
    ('factor = "steps", range = [0, 12]', 'factor = "stepz", range = [0, 12]',
     "worst_case[0].space[1]", "stepz"),
    ('{ perturbation = "obs_delay", factor = "steps", range = [0, 12] },',
     '{ perturbation = "sensor_noise", factor = "std", range = [0.0, 0.5] },',
     "worst_case[0].space[1].factor",
     "sensor_noise.std is already in the space; give each once"),
    ("threshold = 0.5", "threshold = 2.0", "worst_case[0].threshold",
     'expected a success rate in [0, 1] for metric = "success", got 2.0'),
    ("threshold = 0.5", "", "worst_case[0].threshold", "is required"),
    ("budget = 40", "budget = 39", "worst_case[0].budget",
     "expected at least 40 conditions for batch = 5 (two phases, 3 refining batches), got 39"),
    ('method = "cma"', 'method = "grid"', "worst_case[0].method", "'cma', 'tpe' or 'random'"),
    ("space = [", "spaces = [", "worst_case[0]", "unknown key 'spaces'; did you mean 'space'?"),
    ('method = "cma"', 'method = "cma"\nseed = 3', "worst_case[0]", "unknown key 'seed'; known: "),
]  # fmt: skip


@pytest.mark.parametrize(("old", "new", "field", "expected"), BAD)
def test_a_malformed_worst_case_is_one_clear_error_and_leaves_no_run_folder(
    tmp_path, capsys, old, new, field, expected
):
    assert STUDY.count(old) == 1, old
    path = tmp_path / "worst.toml"
    path.write_text(STUDY.replace(old, new))
    with pytest.raises(StudyError) as error:
        parse_study(tomllib.loads(path.read_text()))
    assert error.value.field == field
    assert expected in error.value.expected
    runs = tmp_path / "runs"
    assert main(["run", str(path), "--runs", str(runs), "--no-report", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"robustlab: error: {path}: {field}")
    assert err.count("\n") == 1
    assert not runs.exists()


def test_a_study_without_worst_cases_keeps_its_spec_hash():
    from robustlab.study.plan import stable_hash
    from robustlab.study.runner import spec_hash

    text = STUDY[: STUDY.index("[[worst_case]]")]
    spec = parse_study(tomllib.loads(text))
    resolved = spec.resolved()
    assert resolved.pop("worst_case") == []
    for table in resolved["sweeps"] + resolved["searches"]:  # nor crossed sweeps and searches
        assert table.pop("space") == []
    for table in resolved["searches"]:  # nor splits
        assert table.pop("split") == "even"
    if not resolved["eval"].get("plants"):  # nor [eval] plants or [identify]
        resolved["eval"].pop("plants", None)
    if resolved.get("identify") is None:
        resolved.pop("identify", None)
    for agent in resolved["agents"]:  # nor tuning statements and references' settings
        assert agent.pop("tuning") is None
        if agent.get("reference"):
            assert agent["reference"].pop("setting") is None
    assert spec_hash(spec) == stable_hash(resolved, 20), "as before worst cases existed"
    assert spec_hash(parse_study(tomllib.loads(STUDY))) != spec_hash(spec)
