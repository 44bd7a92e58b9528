"""The demo benchmark's leak check tells warm-up from growth that goes on."""

from __future__ import annotations

from benchmarks.demo_episodes import leak_check


def test_warm_up_that_levels_off_is_over_the_limit_but_not_growing():
    # planner: +15 % over the first 3 episodes, then flat; sim: flat.
    after = [{"planner": 100.0, "sim": 400.0}]
    after += [{"planner": 115.0, "sim": 401.0} for _ in range(9)]
    over, growing = leak_check(after)
    assert over == "leak check, episodes 1 -> 10: above 10 %: planner (+15.0 %)"
    assert growing.startswith("leak check, episodes 5 -> 10 (after the warm-up): no service")


def test_growth_that_goes_on_is_named_as_a_leak():
    after = [{"console": 80.0 + 2.0 * k, "grasp": 150.0} for k in range(10)]
    over, growing = leak_check(after)
    assert "console (+22.5 %)" in over and "grasp" not in over
    assert growing.endswith("still growing by more than 2 %: console (+11.4 %)")


def test_every_service_within_the_limit():
    after = [{"motion": 280.0}, {"motion": 290.0}, {"motion": 290.0}]
    assert leak_check(after)[0] == "leak check, episodes 1 -> 3: every service within 10 %"
    assert leak_check(after[:1]) == ["leak check: needs 2 episodes or more"]
