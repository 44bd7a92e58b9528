"""The benchmark's progress line and its per-policy estimate of the time left."""

from __future__ import annotations

import io
import math

from services.bench.progress import Progress, hms


class ClockForTests:
    """A clock the test sets by hand."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_time_left_weighs_each_policy_by_its_own_episode_time():
    """One RANDOM episode of 10 s and one VLM episode of 50 s took 60 s of wall time on one
    cell; 3 RANDOM, 1 VLM and 1 ORACLE (none seen yet: the overall mean, 30 s) remain:
    3 x 10 + 1 x 50 + 1 x 30 = 110 s left, where a plain mean would say 5 x 30 = 150 s."""
    clock = ClockForTests()
    todo = ["random"] * 4 + ["vlm_select"] * 2 + ["oracle"]
    p = Progress(7, 0, todo, cells=1, out=io.StringIO(), clock=clock)
    assert math.isnan(p.time_left_s(0.0))
    clock.now += 10.0
    p.episode("a", True, "random", 10.0)
    clock.now += 50.0
    line = p.episode("b", False, "vlm_select", 50.0)
    assert p.time_left_s(60.0) == 110.0
    assert "2/7" in line and "success 1/2 this run" in line and "~1m50s left" in line


def test_overhead_and_parallel_cells_scale_the_estimate():
    """Two cells; the two 10 s episodes finished after 15 s of wall time: each episode-second
    cost 1.5 wall seconds over 2 cells, so 4 more 10 s episodes need 4 x 10 x 1.5 / 2 = 30 s."""
    p = Progress(6, 0, ["random"] * 6, cells=2, out=io.StringIO(), clock=ClockForTests())
    p.episode("a", True, "random", 10.0)
    p.episode("b", True, "random", 10.0)
    assert p.time_left_s(15.0) == 30.0


def test_an_episode_that_was_not_recorded_stays_to_do():
    out = io.StringIO()
    p = Progress(2, 0, ["random", "random"], out=out, clock=ClockForTests())
    line = p.episode("cell failed", False, "random", error=True)
    assert p.done == 0 and p.left["random"] == 2 and "| 1 errors |" in line
    assert out.getvalue() == line + "\n"


def test_hms():
    assert hms(float("nan")) == "?"
    assert hms(187.9) == "3m07s"
    assert hms(3720.0) == "1h02m"
