"""Per-policy statistics: scene-bootstrap intervals beside Wilson's, disturbances, tables."""

from __future__ import annotations

import dataclasses

import pytest

from services.bench.records import SCHEMA_V1, EpisodeRecord
from services.bench.stats import (
    COLUMNS,
    HARM_COLUMNS,
    MISSING,
    harm_rows,
    markdown_table,
    summarize,
    wilson_ci95,
)


def episode(
    scene: str,
    trial: int,
    success: bool,
    policy: str = "random",
    picks: int = 3,
    drops: int = 0,
    disturbances: int = 0,
) -> EpisodeRecord:
    return EpisodeRecord(
        scene=scene, policy=policy, trial=trial, seed=trial, success=success,
        reason="target_picked" if success else "budget", detail="", picks=picks, drops=drops,
        oracle_picks=None, episode_s=1.0, steps=(), disturbances=disturbances,
    )  # fmt: skip


def run(outcome, scenes: int = 40, trials: int = 10, **fields) -> list[EpisodeRecord]:
    """`scenes` x `trials` episodes; `outcome(scene, trial)` says whether one succeeds."""
    return [
        episode(f"s{s:02d}", t, outcome(s, t), **fields)
        for s in range(scenes)
        for t in range(trials)
    ]


def width(interval: tuple[float, float]) -> float:
    return interval[1] - interval[0]


def test_scene_clustered_outcomes_widen_the_bootstrap_interval() -> None:
    """20 scenes always succeed, 20 always fail: 50 % either way, but only 40 independent
    scenes, so the bootstrap interval is about sqrt(10) times Wilson's (n = 400)."""
    (s,) = summarize(run(lambda scene, trial: scene < 20))
    assert s.success_rate == 0.5
    assert s.success_ci95 == pytest.approx((0.451, 0.549), abs=1e-3)
    lo, hi = s.success_boot95
    assert lo < 0.5 < hi
    assert width(s.success_boot95) > 2.5 * width(s.success_ci95)
    assert lo == pytest.approx(0.5 - 1.96 * 0.5 / 40**0.5, abs=0.04)  # ~0.345


def test_independent_trials_give_about_wilsons_width() -> None:
    """Every scene succeeds on 5 of its 10 trials: nothing clusters, and the bootstrap
    interval is no wider than Wilson's by more than the double-counted trial spread."""
    (s,) = summarize(run(lambda scene, trial: (scene + trial) % 2 == 0))
    assert 0.8 * width(s.success_ci95) < width(s.success_boot95) < 1.6 * width(s.success_ci95)


def test_all_success_and_no_drop_collapse() -> None:
    """All episodes succeed without a drop: bootstrap intervals are exactly [1, 1] and
    [0, 0], while Wilson's keep a width."""
    (s,) = summarize(run(lambda scene, trial: True, scenes=5))
    assert s.success_boot95 == (1.0, 1.0)
    assert s.drop_boot95 == (0.0, 0.0) and s.drops_boot95 == (0.0, 0.0)
    assert s.success_ci95[0] < 1.0


def test_same_seed_same_intervals() -> None:
    """The same records and seed give equal summaries; another seed moves the bounds."""
    records = run(lambda scene, trial: (scene * 7 + trial) % 3 != 0, scenes=12)
    assert summarize(records) == summarize(list(reversed(records)))
    other = summarize(records, seed=1)[0]
    assert other.success_boot95 != summarize(records)[0].success_boot95
    assert summarize(records, resamples=50)[0].success_rate == other.success_rate


def test_picks_mean_is_over_successful_episodes() -> None:
    """Mean picks and its interval count successes only; no success gives None."""
    records = [episode("a", 0, True, picks=2), episode("b", 0, True, picks=4)]
    records += [episode("c", 0, False, picks=50)]
    (s,) = summarize(records)
    assert s.picks_mean == pytest.approx(3.0)
    assert s.picks_boot95 is not None and 2.0 <= s.picks_boot95[0] <= s.picks_boot95[1] <= 4.0
    (none,) = summarize([episode("c", 0, False)])
    assert (none.picks_mean, none.picks_boot95) == (None, None)


def test_disturbance_statistics() -> None:
    """Share of episodes with a disturbance, with Wilson and bootstrap intervals, and the
    mean per episode: 2 of 4 episodes disturbed, 6 disturbances in all."""
    records = [
        episode("a", 0, True, disturbances=0),
        episode("a", 1, True, disturbances=5),
        episode("b", 0, True, disturbances=1),
        episode("b", 1, True, disturbances=0),
    ]
    (s,) = summarize(records)
    assert (s.disturbance_episodes, s.disturbed_rate) == (4, 0.5)
    assert s.disturbed_ci95 == wilson_ci95(2, 4)
    assert s.disturbances_mean == pytest.approx(1.5)
    assert s.disturbed_boot95 is not None and s.disturbances_boot95 is not None
    assert 0.0 <= s.disturbances_boot95[0] < 1.5 < s.disturbances_boot95[1] <= 5.0


def test_v1_records_show_disturbances_as_not_measured() -> None:
    """Records of schema /1 never measured disturbances: the statistics are None and the
    table prints dashes, not a misleading 0; mixed runs use the measured episodes only."""
    old = [dataclasses.replace(episode("a", t, True), schema=SCHEMA_V1) for t in range(3)]
    (s,) = summarize(old)
    assert (s.disturbance_episodes, s.disturbed_rate, s.disturbances_mean) == (0, None, None)
    row = harm_rows([s])[0]
    assert row[5:] == [MISSING] * 4 and row[1] == "0.0%"
    (mixed,) = summarize([*old, episode("b", 0, True, disturbances=2)])
    assert (mixed.disturbance_episodes, mixed.disturbances_mean) == (1, 2.0)


def test_markdown_shows_both_intervals_labelled() -> None:
    """The summary and harm tables name each interval, with one cell per column."""
    text = markdown_table(summarize(run(lambda scene, trial: scene < 20, scenes=4)))
    summary, harm = text.split("\n\n")
    assert "scene bootstrap" in summary and "Wilson, episodes as independent" in summary
    assert "disturbances/episode" in harm and "drops/episode" in harm
    for table, columns in ((summary, COLUMNS), (harm, HARM_COLUMNS)):
        assert all(row.count("|") == len(columns) + 1 for row in table.splitlines())
