"""Paired comparisons: exact McNemar on per-scene majorities, paired scene bootstrap."""

from __future__ import annotations

import dataclasses
import math

import pytest

from services.bench.paired import (
    COMPARISON_COLUMNS,
    compare,
    compare_all,
    comparison_rows,
    mcnemar_exact,
)
from services.bench.records import EpisodeRecord


def episode(policy: str, scene: int, trial: int, success: bool) -> EpisodeRecord:
    return EpisodeRecord(
        scene=f"s{scene:02d}", policy=policy, trial=trial, seed=trial, success=success,
        reason="target_picked" if success else "budget", detail="", picks=3, drops=0,
        oracle_picks=None, episode_s=1.0, steps=(),
    )  # fmt: skip


def policy_run(policy: str, wins, scenes: int, trials: int = 10) -> list[EpisodeRecord]:
    """Every trial of scene s succeeds exactly when `wins(s)`."""
    return [episode(policy, s, t, wins(s)) for s in range(scenes) for t in range(trials)]


def test_mcnemar_matches_hand_computed_binomial_tails() -> None:
    """p = 2 P(X <= min(b, c)) for X ~ Bin(b + c, 1/2), capped at 1."""
    assert mcnemar_exact(9, 3) == pytest.approx(2 * (1 + 12 + 66 + 220) / 2**12)
    assert mcnemar_exact(3, 9) == mcnemar_exact(9, 3)
    assert mcnemar_exact(5, 0) == pytest.approx(2 / 32)
    assert mcnemar_exact(0, 0) == 1.0 and mcnemar_exact(4, 4) == 1.0
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)


def test_complementary_scenes_give_the_binomial_p_value() -> None:
    """A wins scenes 0-8, B exactly the others (9-11): 9 against 3 discordant scenes,
    p = 2 * sum(C(12, k), k <= 3) / 2**12 = 0.146; the difference is 50 pp."""
    a = policy_run("a", lambda s: s < 9, scenes=12)
    b = policy_run("b", lambda s: s >= 9, scenes=12)
    c = compare(a, b)
    assert (c.policy, c.baseline, c.scenes, c.pairs) == ("a", "b", 12, 120)
    assert (c.policy_only, c.baseline_only) == (9, 3)
    expected = 2 * sum(math.comb(12, k) for k in range(4)) / 2**12
    assert c.mcnemar_p == pytest.approx(expected) and c.mcnemar_p == pytest.approx(0.1460, 1e-3)
    assert c.success_diff == pytest.approx(0.5)
    assert c.diff_boot95[0] < 0.5 < c.diff_boot95[1]


def test_a_clear_difference_excludes_zero() -> None:
    """A always succeeds, B fails every trial of half the 20 scenes: the difference is
    +50 pp, its interval lies above 0, and McNemar gives 2 / 2**10."""
    a = policy_run("a", lambda s: True, scenes=20)
    b = policy_run("b", lambda s: s % 2 == 0, scenes=20)
    c = compare(a, b)
    assert c.success_diff == pytest.approx(0.5)
    assert 0.0 < c.diff_boot95[0] < 0.5 < c.diff_boot95[1] <= 1.0
    assert c.mcnemar_p == pytest.approx(2 / 2**10)
    assert compare(a, b) == c  # fixed seed: the same interval every time
    assert compare(b, a).diff_boot95 == pytest.approx((-c.diff_boot95[1], -c.diff_boot95[0]))


def test_only_shared_scene_trials_are_paired() -> None:
    """Pairs are (scene, trial) both ran: a scene or a trial only one policy ran is left out."""
    a = policy_run("a", lambda s: True, scenes=4, trials=3)
    b = policy_run("b", lambda s: False, scenes=3, trials=2)  # scene 3 and trial 2 missing
    c = compare(a, b)
    assert (c.scenes, c.pairs, c.success_diff) == (3, 6, 1.0)
    with pytest.raises(ValueError, match="share no"):
        compare(a, [episode("b", 9, 0, True)])


def test_a_tied_scene_is_not_a_majority_success() -> None:
    """5 of 10 trials is no majority: a scene split evenly counts as a failure."""
    a = [episode("a", 0, t, t < 5) for t in range(10)]
    b = [episode("b", 0, t, t < 6) for t in range(10)]
    c = compare(a, b)
    assert (c.policy_only, c.baseline_only, c.mcnemar_p) == (0, 1, 1.0)


def test_differing_initial_states_are_counted() -> None:
    """Pairs whose recorded initial-state hashes differ are counted; unrecorded ones not."""
    a = [dataclasses.replace(episode("a", s, 0, True), initial_state="ab") for s in range(3)]
    b = [
        dataclasses.replace(episode("b", 0, 0, True), initial_state="ab"),
        dataclasses.replace(episode("b", 1, 0, True), initial_state="cd"),
        episode("b", 2, 0, True),
    ]
    assert compare(a, b).state_mismatches == 1


def test_compare_all_pairs_each_policy_with_those_before_it() -> None:
    """Three policies give three comparisons, ORACLE last and labelled a reference bound."""
    records = [
        *policy_run("oracle", lambda s: True, scenes=3),
        *policy_run("random", lambda s: s == 0, scenes=3),
        *policy_run("dg_select", lambda s: s < 2, scenes=3),
    ]
    comparisons = compare_all(records, resamples=200)
    assert [(c.policy, c.baseline) for c in comparisons] == [
        ("dg_select", "random"),
        ("oracle", "random"),
        ("oracle", "dg_select"),
    ]
    rows = comparison_rows(comparisons)
    assert all(len(row) == len(COMPARISON_COLUMNS) for row in rows)
    assert rows[0][:4] == ["dg_select vs random", "3", "30", "+33.3 pp"]
    assert rows[2][0] == "oracle (reference bound) vs dg_select"
    assert compare_all(policy_run("random", lambda s: True, scenes=2)) == []
