"""The fewest picks that make a target graspable, searched over pick orders.

Input is each object's minimal blocker sets (`privileged.Options`): object i can be grasped
once any one of its sets has been removed; the empty set means it can be grasped now. The
target must also be seen by the camera (an optional test on the removed set), since the
pipeline grasps only what perception sees.
Removing objects only ever frees grasps in this model, so the state of the search is the
*set* of objects removed so far, and breadth-first search over those sets finds an order with
the fewest removals: every object in it is graspable when its turn comes, and the target is
graspable at the end. The scene's pick count is that number of removals plus the target's own
pick.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from services.planner.policies.privileged import Options


@dataclass(frozen=True)
class SearchLimits:
    """Bounds on the breadth-first search."""

    max_removals: int = 8  # orders longer than this are not searched
    max_states: int = 200_000  # removal sets expanded before giving up


def graspable(options: Options, oid: int, removed: frozenset[int]) -> bool:
    """Whether object `oid` has a grasp once `removed` are gone (unknown objects: no)."""
    return any(s <= removed for s in options.get(oid, ()))


def plan_pick_order(
    options: Options,
    target: int,
    first: Iterable[int] | None = None,
    limits: SearchLimits | None = None,
    seen: Callable[[frozenset[int]], bool] | None = None,
) -> tuple[int, ...] | None:
    """The shortest pick order that ends with the target, or None within the limits.

    Args:
        options: minimal blocker sets per object (objects absent here are never moved).
        target: the object to retrieve.
        first: when given, the first pick must be one of these (e.g. the objects the
            pipeline can grasp now); the target itself is always allowed first.
        limits: search bounds.
        seen: whether the camera sees the target once a set of objects is gone; the
            target counts as reachable only when graspable and seen. Always seen if None.

    Returns:
        Object ids in pick order, the target last; ties go to the lowest ids.
    """
    lim = limits or SearchLimits()

    def reachable(removed: frozenset[int]) -> bool:
        return graspable(options, target, removed) and (seen is None or seen(removed))

    start: frozenset[int] = frozenset()
    if reachable(start):
        return (target,)
    movable = sorted(oid for oid in options if oid != target)
    allowed_first = set(movable if first is None else first)
    parent: dict[frozenset[int], tuple[frozenset[int], int]] = {}
    level = [start]
    expanded = 0
    for depth in range(lim.max_removals):
        nxt: list[frozenset[int]] = []
        for removed in level:
            expanded += 1
            if expanded > lim.max_states:
                return None
            for oid in movable:
                if oid in removed or (depth == 0 and oid not in allowed_first):
                    continue
                if not graspable(options, oid, removed):
                    continue
                after = removed | {oid}
                if after in parent:
                    continue
                parent[after] = (removed, oid)
                if reachable(after):
                    return (*_order(parent, after), target)
                nxt.append(after)
        if not nxt:
            return None
        level = nxt
    return None


def _order(parent: dict[frozenset[int], tuple[frozenset[int], int]], state: frozenset[int]):
    """The removals that led to `state`, first to last."""
    out: list[int] = []
    while state:
        state, oid = parent[state]
        out.append(oid)
    return tuple(reversed(out))
