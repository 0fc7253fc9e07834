"""The study error texts that issue 16 found off, pinned word for word: a bad swept factor is
named once, at the sweep's ``factor``, with the perturbation's arguments; an unknown key gets a
close-match suggestion; a bad name states its rule as written, not a lowercased pattern."""

from __future__ import annotations

import tomllib

import pytest

from robustlab.config import known_keys
from robustlab.study.errors import StudyError
from robustlab.study.spec import StudySpec, parse_study

STUDY = """
name = "errors"
seeds = [0]

[[agents]]
name = "lqr"
algo = "lqr"
"""

SWEEP = """
[[sweeps]]
perturbation = "action_delay"
factor = "steps"
levels = [0, 1]
"""


def _error(text: str) -> str:
    with pytest.raises(StudyError) as err:
        parse_study(tomllib.loads(text), "s.toml")
    return str(err.value)


def test_a_bad_factor_is_named_once_with_the_known_arguments():
    assert _error(STUDY + SWEEP.replace('"steps"', '"step"')) == (
        "s.toml: sweeps[0].factor: action_delay: unknown key 'step'; did you mean 'steps'? "
        "known: steps, seconds, jitter, jitter_seconds"
    )


def test_a_bad_second_factor_is_located_at_factor_2():
    sweep = SWEEP + 'factor_2 = "jiter"\nlevels_2 = [0, 1]\n'
    assert _error(STUDY + sweep) == (
        "s.toml: sweeps[0].factor_2: action_delay: unknown key 'jiter'; did you mean 'jitter'? "
        "known: steps, seconds, jitter, jitter_seconds"
    )


def test_a_bad_fixed_argument_is_located_once():
    sweep = SWEEP + "arguments = { jitterr = 1 }\n"
    assert _error(STUDY + sweep) == (
        "s.toml: sweeps[0]: action_delay: unknown key 'jitterr'; did you mean 'jitter'? "
        "known: steps, seconds, jitter, jitter_seconds"
    )


def test_a_factor_of_a_profile_names_its_perturbations():
    sweep = '[[sweeps]]\nperturbation = "latency"\nfactor = "steps"\nlevels = [1]\n'
    message = _error(STUDY + sweep)
    assert message.startswith("s.toml: sweeps[0].factor: expected <perturbation>.<argument>")
    assert "sweeps[0].sweeps[0]" not in message


def test_seed_for_seeds_suggests_seeds():
    known = ", ".join(known_keys(StudySpec))
    assert known.startswith("name, description, seeds, env, agents, eval, sweeps, searches")
    assert _error(STUDY.replace("seeds =", "seed =")) == (
        f"s.toml: unknown key 'seed'; did you mean 'seeds'? known: {known}"
    )


def test_an_unknown_key_far_from_every_known_one_gets_no_suggestion():
    message = _error(STUDY + "[eval]\nzzz = 1\n")
    assert message == (
        "s.toml: eval: unknown key 'zzz'; known: episodes, max_batch, seed, deterministic, "
        "nominal, plants"
    )


def test_a_bad_name_states_the_rule_as_written():
    assert _error(STUDY.replace('"errors"', '"My Study"')) == (
        "s.toml: name: a name must be a single path component: 1 to 100 letters, digits, '_', "
        "'-' or '.', not starting with '.'; 'My Study' is not one (it holds ' ')"
    )


def test_an_argument_of_a_profile_perturbation_is_checked_too():
    sweep = '[[sweeps]]\nperturbation = "latency"\nfactor = "obs_delay.stepz"\nlevels = [1]\n'
    assert _error(STUDY + sweep) == (
        "s.toml: sweeps[0].factor: obs_delay: unknown key 'stepz'; did you mean 'steps'? "
        "known: steps, seconds, jitter, jitter_seconds"
    )
