"""How long the bench waits for an episode."""

from __future__ import annotations

from pathlib import Path

from services.bench.cells import EPISODE_TIMEOUT_S, EpisodeJob, episode_timeout_s
from services.planner.config import Timeouts


def test_a_human_episode_gets_the_persons_time_at_every_pick():
    """A slow expert at the console (every answer near HUMAN's limit) is never cut off by
    the bench's own wait; other policies keep the plain limit."""
    job = EpisodeJob("s", Path("s.json"), "human", 0, 1, 10)
    assert episode_timeout_s(job) >= 10 * Timeouts().human_select_s + EPISODE_TIMEOUT_S
    assert episode_timeout_s(EpisodeJob("s", Path("s.json"), "random", 0, 1, 10)) == (
        EPISODE_TIMEOUT_S
    )
