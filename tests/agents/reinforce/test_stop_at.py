"""REINFORCE stopping at competence: each agent of a lockstep batch stops on its own, and
stopping changes nothing before the stop."""

from __future__ import annotations

import hashlib
import json
from functools import partial

import gymnasium as gym
import pandas as pd
import pytest
import torch

import robustlab  # noqa: F401  (registers the env ids)
from robustlab.agents import ALGORITHMS, load_policy
from robustlab.agents.reinforce.config import ReinforceConfig
from robustlab.agents.reinforce.train import train_reinforce

CONT = "robustlab/ContinuousCartPole-v1"
SHORT = partial(gym.make_vec, CONT, vectorization_mode="vector_entry_point", max_episode_steps=3)
"""Check envs whose 3-step episodes any policy survives: a check passes at once."""

EASY = {"success": 0.5, "episodes": 4, "every_steps": 60}


def _same(a, b) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_a_stopped_agent_is_the_agent_capped_at_its_stop_and_the_others_go_on_unchanged():
    rounds = []
    stopper = ReinforceConfig(episodes=20, stop_at=EASY)
    other = ReinforceConfig(episodes=20, baseline={"kind": "constant", "value": 20})
    a, b = train_reinforce(
        [stopper, other], [3, 4], CONT, check_envs=SHORT, progress=lambda k, n: rounds.append(k)
    )
    assert a.stopped and not b.stopped and len(b.curve) == 20 and rounds[-1] == 20
    k = len(a.curve)
    assert k < 20 and a.train_steps == a.curve["timesteps"].iloc[-1] >= 60
    assert a.curve["timesteps"].iloc[-2] < 60  # stopped at the first check, when it was due
    assert [c.timesteps for c in a.checks] == [a.train_steps] and a.checks[0].success == 1.0

    # The same batch with the stopped agent's budget cut to k episodes, and with no stop at all.
    capped, b_capped = train_reinforce([ReinforceConfig(episodes=k), other], [3, 4], CONT)
    full, b_full = train_reinforce([ReinforceConfig(episodes=20), other], [3, 4], CONT)
    assert _same(a.policy, capped.policy)
    pd.testing.assert_frame_equal(a.curve, capped.curve)
    pd.testing.assert_frame_equal(a.curve, full.curve.iloc[:k])
    assert _same(b.policy, b_capped.policy)
    pd.testing.assert_frame_equal(b.curve, b_capped.curve)
    # Where the agent trains on, its episodes set the batch's padded length, and the others'
    # sums round differently: equal within rounding, which 20 Adam steps amplify by an amount
    # that depends on the CPU's BLAS (1.8e-5 at most on an AVX2 AMD EPYC). A real leak between
    # the agents would move weights by the order of lr × steps (5e-3 × 20 = 0.1).
    sb, sf = b.policy.state_dict(), b_full.policy.state_dict()
    for key in sb:
        torch.testing.assert_close(sb[key], sf[key], rtol=1e-3, atol=1e-4)
    assert not _same(a.policy, full.policy)


def test_training_ends_when_every_agent_has_stopped():
    rounds = []
    results = train_reinforce(
        [ReinforceConfig(episodes=50, stop_at=EASY)] * 2,
        [0, 1],
        CONT,
        check_envs=SHORT,
        progress=lambda k, n: rounds.append(k),
    )
    assert all(r.stopped for r in results)
    assert rounds[-1] == max(len(r.curve) for r in results) < 50


def test_alone_and_in_lockstep_stop_alike_within_rounding():
    configs = [ReinforceConfig(episodes=20, stop_at=EASY), ReinforceConfig(episodes=20)]
    together = train_reinforce(configs, [3, 4], CONT, check_envs=SHORT)[0]
    alone = train_reinforce(configs[:1], [3], CONT, check_envs=SHORT)[0]
    assert alone.stopped and len(alone.curve) == len(together.curve)
    sa, sb = alone.policy.state_dict(), together.policy.state_dict()
    for key in sa:
        torch.testing.assert_close(sa[key], sb[key], rtol=1e-4, atol=1e-5)


def _hashes(folder) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_a_check_that_never_passes_trains_to_the_cap_with_the_same_files(tmp_path):
    # On the 500-step nominal plant, 10 episodes of training never succeed on all 8 episodes.
    never = {"success": 1.0, "episodes": 8, "every_steps": 50}
    entry = ALGORITHMS["reinforce"]
    checked = entry.train_many(
        [entry.make_config({"episodes": 10, "stop_at": never})] * 2, None, [5, 6], env_id=CONT
    )
    plain = entry.train_many([entry.make_config({"episodes": 10})] * 2, None, [5, 6], env_id=CONT)
    for i, (c, p) in enumerate(zip(checked, plain, strict=True)):
        assert not c.stopped and c.checks and all(check.success < 1.0 for check in c.checks)
        assert c.train_steps == p.train_steps == p.curve["timesteps"].iloc[-1]
        for name, result in (("checked", c), ("plain", p)):
            result.policy.save(tmp_path / f"{name}{i}")
            result.curve.to_parquet(tmp_path / f"{name}{i}" / "curve.parquet", index=False)
        hc, hp = _hashes(tmp_path / f"checked{i}"), _hashes(tmp_path / f"plain{i}")
        assert hc["model.mdl"] == hp["model.mdl"] and hc["curve.parquet"] == hp["curve.parquet"]
        meta_c = json.loads((tmp_path / f"checked{i}" / "policy.json").read_text())
        meta_p = json.loads((tmp_path / f"plain{i}" / "policy.json").read_text())
        assert "stop_at" not in meta_p["config"] and "training" not in meta_p
        assert meta_c["config"].pop("stop_at") == never
        training = meta_c.pop("training")
        assert meta_c == meta_p
        assert training == {
            "train_steps": c.train_steps,
            "stopped": False,
            "checks": [[x.timesteps, x.success, x.mean_return] for x in c.checks],
        }
        assert load_policy(tmp_path / f"checked{i}").training == training


def test_stop_at_without_nominal_envs_is_an_error():
    with pytest.raises(ValueError, match=r"stop_at needs check_envs= \(the nominal envs"):
        train_reinforce([ReinforceConfig(episodes=2, stop_at=EASY)], [0], make_envs=partial(SHORT))
