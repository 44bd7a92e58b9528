"""The RANDOM selection policy."""

from __future__ import annotations

import pytest

from protocol import messages as m
from protocol.errors import InvalidRequest
from services.planner.policies.random import RandomPolicy


def request(ids, seed=0, step=0):
    return m.SelectRequest(
        episode_id="e", step=step, target_id=1, target_description="t", target_visible=False,
        candidates=[m.Candidate(object_id=i, name="", best_score=0.5, n_grasps=1, pixel_count=9)
                    for i in ids],
        visible_ids=list(ids), blocked_by=[], seed=seed,
    )  # fmt: skip


def test_choice_is_a_candidate_and_reproducible():
    """Every choice is a candidate; the same seed and step give the same choice."""
    policy = RandomPolicy()
    choices = [policy.select(request([2, 5, 9], seed=s)).object_id for s in range(50)]
    assert set(choices) <= {2, 5, 9}
    assert choices == [policy.select(request([2, 5, 9], seed=s)).object_id for s in range(50)]


def test_choice_is_roughly_uniform():
    """Over 3000 seeds each of three candidates is chosen about a third of the time."""
    policy = RandomPolicy()
    choices = [policy.select(request([2, 5, 9], seed=s)).object_id for s in range(3000)]
    for oid in (2, 5, 9):
        assert 0.28 < choices.count(oid) / 3000 < 0.39


def test_empty_candidates_is_an_invalid_request():
    """A request without candidates is rejected with InvalidRequest."""
    with pytest.raises(InvalidRequest):
        RandomPolicy().select(request([]))


def test_policy_serves_under_its_own_key():
    """The service name puts its select endpoint under policy/random."""
    assert RandomPolicy().name == "policy/random"
