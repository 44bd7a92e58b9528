"""Breadth-first search over pick orders on hand-written blocker sets."""

from __future__ import annotations

from services.planner.policies.pick_order import SearchLimits, graspable, plan_pick_order

E: frozenset[int] = frozenset()


def fs(*ids: int) -> frozenset[int]:
    return frozenset(ids)


def test_a_graspable_target_is_picked_first():
    """A target with a free grasp needs one pick, whatever else is in the scene."""
    assert plan_pick_order({1: (E,), 2: (E,)}, target=1) == (1,)


def test_a_target_under_two_blockers_needs_both_removed_first():
    """Target 1's only grasp is blocked by 2 and 3 together: order 2, 3, then 1."""
    options = {1: (fs(2, 3),), 2: (E,), 3: (E,), 4: (E,)}
    assert plan_pick_order(options, target=1) == (2, 3, 1)


def test_the_shortest_of_two_ways_wins():
    """Removing 4 frees the target directly; via 2 needs 3 first: one removal beats two."""
    options = {1: (fs(2), fs(4)), 2: (fs(3),), 3: (E,), 4: (fs(5),), 5: (E,)}
    order = plan_pick_order(options, target=1)
    assert order is not None and len(order) == 3 and order[-1] == 1
    assert order in ((3, 2, 1), (5, 4, 1))
    options[4] = (E,)  # now 4 is graspable right away
    assert plan_pick_order(options, target=1) == (4, 1)


def test_blockers_must_be_removed_in_a_feasible_order():
    """A chain: 3 blocks 2 blocks the target; greedy on the target's blocker (2) is not
    possible first, so the order is 3, 2, 1."""
    options = {1: (fs(2),), 2: (fs(3),), 3: (E,)}
    assert plan_pick_order(options, target=1) == (3, 2, 1)


def test_first_pick_restricted_to_the_given_objects():
    """With 4 excluded from the first pick the longer way through 3 and 2 is taken."""
    options = {1: (fs(2), fs(4)), 2: (fs(3),), 3: (E,), 4: (E,)}
    assert plan_pick_order(options, target=1, first=[3]) == (3, 2, 1)


def test_unsolvable_and_over_limit_give_none():
    """No order exists when a blocker cannot be grasped; a long chain exceeds the limit."""
    assert plan_pick_order({1: (fs(2),), 2: (fs(1),)}, target=1) is None
    assert plan_pick_order({1: ()}, target=1) is None
    chain = {i: (fs(i + 1),) for i in range(1, 6)} | {6: (E,)}
    assert plan_pick_order(chain, target=1) == (6, 5, 4, 3, 2, 1)
    assert plan_pick_order(chain, target=1, limits=SearchLimits(max_removals=3)) is None


def test_graspable_needs_some_set_inside_the_removed_ones():
    """An object is graspable when one of its blocker sets is fully removed."""
    options = {1: (fs(2, 3), fs(4))}
    assert not graspable(options, 1, fs(2))
    assert graspable(options, 1, fs(2, 3)) and graspable(options, 1, fs(4, 9))
    assert not graspable(options, 7, fs(1, 2))  # unknown objects are never graspable


def test_an_unseen_target_waits_for_its_occluder():
    """Graspable now but seen only once 3 is gone: 3 first (lowest-id ties do not matter)."""
    options = {1: (E,), 2: (E,), 3: (E,)}
    assert plan_pick_order(options, target=1, seen=lambda removed: 3 in removed) == (3, 1)
    assert plan_pick_order(options, target=1, seen=lambda removed: False) is None
